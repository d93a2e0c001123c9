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

from .sections import ConfigError


def toml_loads(text: str) -> dict:
    """The TOML table of a text (``tomllib.loads``; ``tomli`` before Python 3.11)."""
    return tomllib.loads(text)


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
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def split_override(text: str):
    if "=" not in text:
        raise ConfigError(f"override '{text}': expected section.key=value, for example drive.A0=0.75")
    k, v = text.split("=", 1)
    return k.strip(), v.strip()


def read_toml(source: str | Path) -> dict:
    """The TOML table of a file, or of TOML text given as a string (one that is no existing file
    and holds a newline or a ``=``: ``"[drive]\nA0 = 0.75"``, ``"drive.A0 = 0.75"``); else a
    :class:`ConfigError` saying why it cannot be read."""
    if isinstance(source, str) and ("\n" in source or "=" in source) and not Path(source).exists():
        try:
            return tomllib.loads(source)
        except tomllib.TOMLDecodeError as e:
            if "\n" in source:
                raise ConfigError(f"config text is not valid TOML: {e}") from None
            # one line that is no TOML: a file name with '=' in it, which does not exist
    path = Path(source)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file '{path}' does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file '{path}' cannot be read: {e.__class__.__name__}: {e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file '{path}' is not valid TOML: {e}") from None
