"""The command-line conventions every warpgran command shares (``warpgran run | plot | ...``, the
ensemble's ``python -m warpgran.ensemble``, the scripts of validation/ and mpi/).

* ``--help`` shows every option's default (:class:`HelpFormatter`);
* a list is space-separated values after its option, ``--batches 1 16 128``; the older comma
  form ``1,16,128`` is still read (:class:`ListAction`, :func:`add_list`);
* a mistake is one line on stderr, ``<prog>: error: <message> (see --help)``, and exit code
  :data:`EXIT_USAGE` (:class:`OneLineParser`, :func:`parser`); ``<prog>`` is the command as
  invoked (``warpgran run``, ``python -m warpgran.ensemble``);
* ``--version`` prints warpgran's and warp-lang's versions (:func:`version_text`);
* Warp's own output (its start-up banner and module-load lines, which Warp writes to stdout)
  is kept off stdout unless ``--verbose`` asks for it (:func:`quiet_warp`), so that stdout holds
  only what the command prints (a table, a path) and ``--quiet`` means nothing there.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import Sequence

#: exit codes of every command: a user mistake (bad input, found before any work), a failure
EXIT_USAGE, EXIT_FAILURE = 2, 1


class OneLineParser(argparse.ArgumentParser):
    """argparse for warpgran's command-line tools: a mistake is one line on stderr,
    ``<prog>: error: <message> (see --help)``, with no usage block, and exit code EXIT_USAGE (2)."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message.replace(chr(10), ' ')} (see --help)\n")
        sys.stderr.flush()
        raise SystemExit(EXIT_USAGE)


#: a help text that already names its default ("default: the run's ..."); "default.toml" is a file name
_SAYS_DEFAULT = re.compile(r"\bdefault\b(?![./])", re.IGNORECASE)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Help with every option's default (argparse's ArgumentDefaultsHelpFormatter; a list's as
    it is typed, ``1 16 128``) and the description's line breaks kept. A help text that names
    its default itself, or an option whose default is None (it says what None means, or has
    none), gets no second ``(default: ...)``."""

    def _get_help_string(self, action):
        text = action.help or ""
        if _SAYS_DEFAULT.search(text) or action.default is None:
            return text
        if isinstance(action, ListAction) and action.default:
            return text + " (default: " + " ".join(str(x) for x in action.default) + ")"
        return super()._get_help_string(action)


class ListAction(argparse.Action):
    """A list option: ``--batches 1 16 128`` (``nargs="+"``). Each value may also be an older
    comma list (``1,16,128``), which is split; items are converted by ``item_type``."""

    def __init__(self, option_strings, dest, item_type=str, **kw):
        kw.setdefault("nargs", "+")
        super().__init__(option_strings, dest, **kw)
        self.item_type = item_type

    def __call__(self, parser, namespace, values, option_string=None):
        out = []
        for v in values:
            for item in (x for x in str(v).split(",") if x != ""):
                try:
                    out.append(self.item_type(item))
                except ValueError:
                    parser.error(f"{option_string}: {item!r} is not a valid {self.item_type.__name__}")
        if not out:
            parser.error(f"{option_string}: expected at least one value")
        setattr(namespace, self.dest, out)


def add_list(ap: argparse.ArgumentParser, flag: str, item_type, default: Sequence, help: str, **kw):
    """Add a :class:`ListAction` option (space-separated values) with its default."""
    ap.add_argument(flag, action=ListAction, item_type=item_type, default=list(default), help=help, **kw)


def version_text() -> str:
    """``warpgran 0.1.0 (warp-lang 1.x.y, Python 3.x.y)``: the package's version and the Warp it
    runs on, read from the installed metadata (Warp is not imported, so this is instant)."""
    import platform
    from importlib import metadata

    from .. import __version__

    try:
        warp = metadata.version("warp-lang")
    except metadata.PackageNotFoundError:
        warp = "not installed"
    return f"warpgran {__version__} (warp-lang {warp}, Python {platform.python_version()})"


def quiet_warp(verbose: bool = False):
    """Warp's info-level output (its start-up banner, "Module ... load" lines: on stdout) only
    with ``verbose`` (``--verbose``, which also turns on ``wp.config.verbose``); its warnings and
    errors (stderr) always. Call before the first ``wp.init()`` of the command."""
    import warp as wp

    if hasattr(wp.config, "log_level"):  # warp >= 1.10
        wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    else:  # older warp: one switch for the banner and the module lines
        wp.config.quiet = not verbose
    wp.config.verbose = bool(verbose)


def add_version(ap: argparse.ArgumentParser):
    """Add ``--version`` (:func:`version_text`, on stdout, exit 0)."""
    ap.add_argument("--version", action="version", version=version_text(),
                    help="print warpgran's and warp-lang's versions and exit")


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The argument parser of a warpgran command: one-line errors, defaults in the help,
    ``--version``."""
    ap = OneLineParser(prog=prog, description=description, formatter_class=HelpFormatter)
    add_version(ap)
    return ap
