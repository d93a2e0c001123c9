"""Strip profiles: area fraction, e_k and t_k against the distance to an inclusion surface.

Measurement 7 of docs/model.md, with the additivity test.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..schema import INCLUSION_DIAMETER
from .common import jackknife


# ------------------------------------------------------------------ profiles


def profile_strip(profile: np.ndarray, profile_samples: np.ndarray, L: float, groups: int = 64) -> dict:
    """Time-averaged strip profiles along the axis, integrated across it (Measurement 7).

    From ``profile`` (R, ns, nu, 4) sums and ``profile_samples`` (R,): per cell along the axis,
    area fraction phi(s) = sum of grain areas / (samples * cell * width), e_k(s) = sum m|v|^2/2
    / grain-samples, t_k(s) likewise with v - V_cm, all with jackknife errors over realisations.
    ``s`` is the cell centre along rhat from the strip origin [sigma_g].
    """
    pr = np.asarray(profile, dtype=np.float64).sum(axis=2)  # integrate across: (R, ns, 4)
    ns, nu = profile.shape[1], profile.shape[2]
    cell = L / ns
    width = nu * cell
    ns_ = np.asarray(profile_samples, dtype=np.float64)
    s = -L / 2 + cell * (np.arange(ns) + 0.5)
    out = {"s": s, "cell": cell, "width": width}
    with np.errstate(divide="ignore", invalid="ignore"):
        out["phi"], out["phi_err"] = jackknife(lambda a, n: a / (n * cell * width), pr[..., 1], ns_, groups=groups)
        for k, name in ((2, "e_k"), (3, "t_k")):
            out[name], out[name + "_err"] = jackknife(lambda a, c: a / c, pr[..., k], pr[..., 0], groups=groups)
        out["grains"] = pr[..., 0].sum(axis=0) / ns_.sum()
    return out


def surface_distance(s: np.ndarray, d: float | None, diameter: float = INCLUSION_DIAMETER) -> np.ndarray:
    """Distance h from the nearest inclusion surface along the axis, the paper's sign convention.

    Pair (gap ``d``, centres at s = -/+ (d + diameter)/2): outside h = |s| - (d/2 + diameter) > 0;
    between, h = s - d/2 in (-d, 0) (measured from the surface of b, so -d < h < 0 spans the gap
    from surface to surface). Single inclusion (``d`` None, centre at s = 0): h = |s| - diameter/2.
    Cells whose centre lies inside an inclusion get NaN.
    """
    s = np.asarray(s, dtype=np.float64)
    if d is None:
        h = np.abs(s) - 0.5 * diameter
        return np.where(h >= 0, h, np.nan)
    out = np.full_like(s, np.nan)
    outer = np.abs(s) >= 0.5 * d + diameter
    inner = np.abs(s) <= 0.5 * d
    out[outer] = np.abs(s[outer]) - (0.5 * d + diameter)
    out[inner] = s[inner] - 0.5 * d
    return out


def profile_excess(strip: dict, bulk: Mapping[str, float], d: float | None, diameter: float = INCLUSION_DIAMETER) -> dict:
    """Relative excesses delta p(h) = (p(h) - <p>) / <p> for p in phi, e_k, t_k (Measurement 7).

    ``bulk`` gives <phi>, <e_k>, <t_k> (e.g. from :func:`bed_energy_stats` and the realised phi).
    Returns ``h`` (see :func:`surface_distance`), ``delta_<p>`` and ``delta_<p>_err`` (the
    profile's error / <p>; the bulk mean's own error is much smaller and ignored).
    """
    h = surface_distance(strip["s"], d, diameter)
    out = {"h": h, "s": strip["s"]}
    for p in ("phi", "e_k", "t_k"):
        if p in bulk and bulk[p] is not None:
            out["delta_" + p] = (strip[p] - bulk[p]) / bulk[p]
            out["delta_" + p + "_err"] = strip[p + "_err"] / abs(bulk[p])
    return out


def fold_outer(excess: dict, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average a profile over the two sides (h > 0 cells with equal h): (h, value, error)."""
    h = excess["h"]
    v, e = excess[key], excess[key + "_err"]
    m = np.isfinite(h) & (h >= 0) & np.isfinite(v)
    hr = np.round(h[m], 9)
    uh = np.unique(hr)
    val = np.array([v[m][hr == x].mean() for x in uh])
    err = np.array([np.sqrt(np.sum(e[m][hr == x] ** 2)) / np.sum(hr == x) for x in uh])
    return uh, val, err


def additivity(single: dict, key: str, d: float, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Superposition of single-inclusion excesses in the gap: delta p(-h) + delta p(d + h), -d < h < 0.

    -h and d + h are the distances from the two surfaces (written delta p(d - h), it is this
    with h read as |h|: docs/model.md). ``single`` is :func:`profile_excess` of a one-inclusion run, folded
    over both sides and interpolated linearly; errors add in quadrature.
    """
    hs, v, e = fold_outer(single, key)
    h = np.asarray(h, dtype=np.float64)
    a = np.interp(-h, hs, v, left=np.nan, right=np.nan)
    b = np.interp(d + h, hs, v, left=np.nan, right=np.nan)
    ea = np.interp(-h, hs, e, left=np.nan, right=np.nan)
    eb = np.interp(d + h, hs, e, left=np.nan, right=np.nan)
    return a + b, np.sqrt(ea**2 + eb**2)
