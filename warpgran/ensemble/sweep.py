"""Ensemble configs: a scene config plus a ``[sweep]`` table, expanded into validated points.

An ensemble config is an ordinary config (see :mod:`warpgran.config`) with one extra table::

    [sweep]
    "inclusions.d" = [0.0, 1.0, 2.0]       # dotted keys, quoted ...
    inclusions.alpha = [0.0, 0.785]        # ... or as a nested TOML table: same meaning

Every key names a config field; every value is a non-empty list. The points are the Cartesian
product of the lists, the first key varying slowest (the order of the keys in the file, then of
the values in each list), so the point order is a pure function of the text. Each point is
validated by :func:`warpgran.config.load_config` before any work starts.

Seeds (see ``docs/output.md``): without a sweep the point keeps ``run.seed``. With a sweep,
point ``p`` runs with the seed

    SeedSequence(run.seed, spawn_key=(h,)).generate_state(2, uint32) as a 63-bit integer,

where ``h`` is the first 8 bytes of the SHA-256 of the point's swept values, written
``key=repr(value)`` in key order after validation. Different points therefore get independent
noise and initial states (their errors are independent, which least-squares fits across points
assume), while a point's seed does not depend on the other points or the order of the lists.
The seed is stored in the point's resolved config, so that config alone reproduces the point.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..config.limits import MAX_SWEEP_POINTS
from ..config.sections import SECTIONS, ConfigError, clipped, shown
from ..config.loading import Config, load_config
from ..config.toml import parse_value as _parse_value, split_override as _split_override, read_toml

#: keys that cannot vary between points (one device per rank)
UNSWEEPABLE = ("run.device",)


@dataclass(frozen=True)
class Point:
    """One sweep point: its index, swept values (dotted key -> value) and validated config."""

    index: int
    values: Mapping[str, Any]
    cfg: Config

    @property
    def label(self) -> str:
        """``inclusions.d=1.0, inclusions.alpha=0.0`` (empty without a sweep)."""
        return ", ".join(f"{k}={v!r}" for k, v in self.values.items())


@dataclass(frozen=True)
class Ensemble:
    """An expanded ensemble config: the base config text, the sweep and the points."""

    text: str  # the ensemble config as TOML after --set overrides, [sweep] included
    sweep: Mapping[str, list]  # dotted key -> list of values, in file order
    points: tuple[Point, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.sweep)


def _known_keys() -> list[str]:
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls)]


def _flatten(table: Mapping, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _check_sweep(sweep: Mapping[str, Any]) -> dict[str, list]:
    known = _known_keys()
    out: dict[str, list] = {}
    for key, values in sweep.items():
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ConfigError(f"[sweep] unknown key '{clipped(key)}'{hint}; sweep keys are section.key config fields")
        if key in UNSWEEPABLE:
            raise ConfigError(f"[sweep] '{key}' cannot be swept: all points of a run use one device per rank")
        if not isinstance(values, list):
            raise ConfigError(f"[sweep] '{key}' = {shown(values)}: expected a non-empty list of values")
        if not values:
            raise ConfigError(f"[sweep] '{key}' = []: expected a non-empty list of values")
        out[key] = list(values)
    return out


def _sweep_toml(sweep: Mapping[str, list]) -> str:
    from ..config.toml import toml_value as _toml_value

    if not sweep:
        return ""
    lines = ["[sweep]"] + [f'"{k}" = [{", ".join(_toml_value(v) for v in vals)}]' for k, vals in sweep.items()]
    return "\n".join(lines) + "\n"


def point_seed(root: int, values: Mapping[str, Any]) -> int:
    """The seed of a swept point: a 63-bit integer from ``SeedSequence(root, spawn_key=(h,))``.

    ``h`` = first 8 bytes (little endian) of SHA-256 of ``"k1=repr(v1);k2=repr(v2)..."`` over the
    point's swept keys in sorted order (values as validated, e.g. ``1`` becomes ``1.0`` for a float
    field). Independent of the rank count, the batch layout and the other points.
    """
    text = ";".join(f"{k}={values[k]!r}" for k in sorted(values))
    h = int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")
    w = np.random.SeedSequence(int(root), spawn_key=(h,)).generate_state(2, np.uint32)
    return (int(w[0]) | (int(w[1]) << 32)) & ((1 << 63) - 1)


def load_ensemble(source: str | Path | Mapping | None, overrides: Sequence[str] = ()) -> Ensemble:
    """Read an ensemble config, apply ``--set`` overrides, expand and validate every point.

    ``source`` is a TOML path, a mapping, or None (docs/model.md defaults, no sweep). ``overrides``
    are ``section.key=value`` strings; ``sweep.section.key=[v1, v2]`` replaces (or adds) a sweep
    list. Setting a swept key directly is an error. Raises :class:`ConfigError` (one line).
    """
    if source is None:
        data: dict = {}
    elif isinstance(source, Mapping):
        data = copy.deepcopy(dict(source))
    else:
        data = read_toml(source)
    raw_sweep = data.pop("sweep", {})
    if not isinstance(raw_sweep, Mapping):
        raise ConfigError(f"[sweep] must be a table of \"section.key\" = [values], got {shown(raw_sweep)}")
    sweep = _flatten(raw_sweep)
    base_overrides = []
    for o in overrides:
        key, value = _split_override(o)
        if key.startswith("sweep."):
            sweep[key[len("sweep."):]] = _parse_value(value)
        else:
            base_overrides.append((key, value))
    sweep = _check_sweep(sweep)
    for key, _ in base_overrides:
        if key in sweep:
            raise ConfigError(f"--set {key}: this key is swept by [sweep]; use --set sweep.{key}=[...] instead")
    base = load_config(data, overrides=[f"{k}={v}" for k, v in base_overrides])
    keys = list(sweep)
    size = math.prod(len(sweep[k]) for k in keys)
    if size > MAX_SWEEP_POINTS:  # refused before the product is formed (limits.MAX_SWEEP_POINTS says why)
        lengths = " x ".join(f"{len(sweep[k])} ({k})" for k in keys)
        raise ConfigError(f"[sweep] {lengths} = {size:.4g} points, expected at most {MAX_SWEEP_POINTS} "
                          f"(each is validated and stored before any work); split the sweep into several runs")
    points = []
    for p, combo in enumerate(itertools.product(*(sweep[k] for k in keys))):
        values = dict(zip(keys, combo))
        try:
            cfg = load_config(base.to_dict(), overrides=dict(values))
        except ConfigError as e:
            label = ", ".join(f"{k}={v!r}" for k, v in values.items())
            raise ConfigError(f"[sweep] point {p} ({clipped(label)}): {e}") from None
        resolved = {k: getattr(getattr(cfg, k.split(".")[0]), k.split(".")[1]) for k in keys}
        if keys:
            cfg = cfg.replace({"run.seed": point_seed(cfg.run.seed, resolved)})
        points.append(Point(index=p, values=resolved, cfg=cfg))
    seen: dict[str, int] = {}
    for pt in points:
        if pt.label in seen:
            raise ConfigError(f"[sweep] points {seen[pt.label]} and {pt.index} are the same ({pt.label}): "
                              f"remove the repeated value")
        seen[pt.label] = pt.index
    if len({pt.cfg.run.device for pt in points}) > 1:  # pragma: no cover - guarded by UNSWEEPABLE
        raise ConfigError("run.device must be the same for every sweep point")
    text = base.to_toml() + _sweep_toml(sweep)
    return Ensemble(text=text, sweep=sweep, points=tuple(points))

