"""``python -m warpgran.ensemble`` with test hooks, for tests that need a real process (a signal,
an exit code, mpirun): ``python tests/hooked_ensemble.py [HOOKS] -- [ENSEMBLE ARGUMENTS]``.

HOOKS build the run's :class:`warpgran.ensemble.context.TestHooks`: ``--fail-rank R``,
``--interrupt-after K`` (checkpoints), ``--signal-after K`` (cycles), ``--signal NAME``
(SIGTERM by default), ``--stall S`` (seconds asleep after that signal),
``--signal-after-result`` and ``--fail-write KIND``. Everything after ``--`` goes to :func:`warpgran.ensemble.run.main` as
``python -m warpgran.ensemble`` would pass it, figure included. The production code reads no
test switch of its own. :func:`command` is the argv prefix for ``subprocess``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

HERE = Path(__file__).resolve()


def command(*hooks: str) -> list[str]:
    """The argv of this script with ``hooks`` (e.g. ``"--fail-rank", "1"``), up to and with ``--``."""
    return [sys.executable, str(HERE), *hooks, "--"]


def parse(argv: list[str]):
    """(the TestHooks of the arguments before ``--``, the ensemble's arguments after it)."""
    from warpgran.ensemble.context import TestHooks

    cut = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(prog=HERE.name)
    ap.add_argument("--fail-rank", type=int, default=None)
    ap.add_argument("--interrupt-after", type=int, default=0)
    ap.add_argument("--signal-after", type=int, default=0)
    ap.add_argument("--signal", default="SIGTERM", choices=["SIGTERM", "SIGINT", "SIGUSR1"])
    ap.add_argument("--stall", type=float, default=0.0)
    ap.add_argument("--signal-after-result", action="store_true")
    ap.add_argument("--fail-write", default="", choices=["", "result", "done", "checkpoint", "frames"])
    a = ap.parse_args(argv[:cut])
    hooks = TestHooks(fail_rank=a.fail_rank, interrupt_after=a.interrupt_after, signal_after=a.signal_after,
                      signal=getattr(signal, a.signal), stall_s=a.stall, signal_after_result=a.signal_after_result,
                      fail_write=a.fail_write)
    return hooks, argv[cut + 1:]


if __name__ == "__main__":
    from warpgran.ensemble.run import main
    from warpgran.tools.cli import result_figure

    hooks, rest = parse(sys.argv[1:])
    sys.exit(main(rest, hooks=hooks, figure=result_figure))
