"""TOML text in and out: a file's or a text's table, an override's ``key=value``, a value written
back."""

from __future__ import annotations

import math
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .limits import MAX_NESTING, PATH_ECHO_MAX
from .sections import ConfigError, clipped


def nesting_depth(value, limit: int = MAX_NESTING) -> int:
    """Levels of tables and arrays in ``value`` (a scalar is 0), counted without recursion and
    stopped once past ``limit``."""
    depth, level = 0, [value]
    while level and depth <= limit:
        level = [x for v in level for x in (v.values() if isinstance(v, dict) else v)
                 if isinstance(x, (dict, list))] if depth else [v for v in level if isinstance(v, (dict, list))]
        depth += bool(level)
    return depth


def toml_loads(text: str, what: str = "config text") -> dict:
    """The TOML table of a text (``tomllib.loads``; ``tomli`` before Python 3.11); a text nested
    deeper than :data:`~warpgran.config.limits.MAX_NESTING` levels is a :class:`ConfigError`
    naming ``what``, as is one the parser cannot descend (its RecursionError) or an integer too
    long to convert."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        raise
    except RecursionError:
        data = None
    except ValueError as e:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        raise ConfigError(f"{what} holds a number too long to read: {clipped(str(e))}") from None
    if data is None or nesting_depth(data) > MAX_NESTING:
        raise ConfigError(f"{what} is nested deeper than {MAX_NESTING} levels of tables and arrays "
                          f"(a warpgran config needs 4)")
    return data


def toml_value(v):
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf") if not math.isnan(v) else "nan"
    return repr(v)


def parse_value(text: str):
    """Parse the right-hand side of a ``key=value`` override as a TOML value (bare words are strings)."""
    try:
        return toml_loads(f"v = {text}", what=f"override value {clipped(text)!r}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def split_override(text: str):
    if "=" not in text:
        raise ConfigError(f"override '{clipped(text)}': expected section.key=value, for example drive.A0=0.75")
    k, v = text.split("=", 1)
    return k.strip(), v.strip()


def _names_a_file(text: str) -> bool:
    try:
        return Path(text).exists()
    except (OSError, ValueError):  # too long for a file name, or a NUL in it: text, not a name
        return False


def read_toml(source: str | Path) -> dict:
    """The TOML table of a file, or of TOML text given as a string (one that is no existing file
    and holds a newline or a ``=``: ``"[drive]\nA0 = 0.75"``, ``"drive.A0 = 0.75"``); else a
    :class:`ConfigError` saying why it cannot be read."""
    if isinstance(source, str) and ("\n" in source or "=" in source) and not _names_a_file(source):
        try:
            return toml_loads(source)
        except tomllib.TOMLDecodeError as e:
            if "\n" in source:
                raise ConfigError(f"config text is not valid TOML: {e}") from None
            # one line that is no TOML: a file name with '=' in it, which does not exist
    path = Path(source)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file '{clipped(path, PATH_ECHO_MAX)}' does not exist") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(f"config file '{clipped(path, PATH_ECHO_MAX)}' cannot be read: {e.__class__.__name__}: "
                          f"{clipped(str(e))}") from None
    try:
        return toml_loads(text, what=f"config file '{clipped(path, PATH_ECHO_MAX)}'")
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file '{clipped(path, PATH_ECHO_MAX)}' is not valid TOML: {e}") from None
