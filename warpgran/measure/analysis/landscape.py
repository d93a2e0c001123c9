"""Free pairs: the landscape P(r), the radial and angular densities, the 1/d fit.

Measurements 1 to 3 of docs/model.md, from the histograms of warpgran.observables.landscape.
"""

from __future__ import annotations

import math

import numpy as np

from ..schema import INCLUSION_DIAMETER
from .common import jackknife, weighted_lstsq


# ------------------------------------------------------------------ free pair: landscape


def landscape_density(hist: np.ndarray, L: float) -> dict:
    """P(r_x, r_y) [sigma_g^-2] from the raw ``pair_landscape`` counts (Measurement 1).

    P = counts / (N_samples * bin^2), so sum P bin^2 = 1. Returns ``centres`` (nb,), ``edges``
    (nb+1,), ``P`` (nb, nb) indexed [i_x, i_y], ``P_err`` (Poisson, ignores time correlation:
    use for display only), ``samples``.
    """
    h = np.asarray(hist, dtype=np.float64)
    nb = h.shape[0]
    bw = L / nb
    N = h.sum()
    edges = -L / 2 + bw * np.arange(nb + 1)
    P = h / (N * bw * bw)
    return {"edges": edges, "centres": 0.5 * (edges[1:] + edges[:-1]), "P": P,
            "P_err": np.sqrt(h) / (N * bw * bw), "samples": N, "bin": bw}


def coarsen_landscape(hist: np.ndarray, factor: int) -> np.ndarray:
    """Sum raw landscape counts (nb, nb) over ``factor`` x ``factor`` blocks: (nb/factor, nb/factor).

    Counts stay counts, so :func:`landscape_density` and :func:`fold_landscape` apply unchanged
    with the bin ``factor`` times wider. ``factor`` must divide nb.
    """
    h = np.asarray(hist)
    nb = h.shape[0]
    if factor < 1 or nb % factor or h.shape[1] != nb:
        raise ValueError(f"coarsen_landscape: factor {factor} does not divide the {h.shape} histogram")
    m = nb // factor
    return h.reshape(m, factor, m, factor).sum(axis=(1, 3))


def display_factor(hist: np.ndarray, min_mean_counts: float, even: bool = True) -> int:
    """The smallest block factor f dividing nb (with nb/f even if ``even``, as
    :func:`fold_landscape` needs; nb itself must then be even) at which the mean count per
    coarsened cell is at least ``min_mean_counts`` (1 if the raw bins already are). If no factor
    reaches it, the coarsest allowed one: nb/2 (two cells a side), or nb if not ``even``."""
    h = np.asarray(hist)
    nb = h.shape[0]
    if even and nb % 2:
        raise ValueError("display_factor: an even number of bins is needed for folding")
    total = float(h.sum())
    for f in range(1, nb + 1):
        if nb % f or (even and (nb // f) % 2):
            continue
        if total / (nb // f) ** 2 >= min_mean_counts:
            return f
    return nb // 2 if even and nb >= 2 else nb


def fold_landscape(hist: np.ndarray) -> np.ndarray:
    """Fold raw counts (nb, nb) into the first quadrant (nb/2, nb/2) using r -> -r and y -> -y.

    Bin [i, j] of the result holds the counts of (|r_x|, |r_y|) in the i-th, j-th bin from 0;
    its density is counts / (N * 4 * bin^2) (four mirror cells).
    """
    h = np.asarray(hist)
    nb = h.shape[0]
    if nb % 2 or h.shape[1] != nb:
        raise ValueError("fold_landscape needs a square histogram with an even number of bins")
    m = nb // 2
    q = h[m:, m:]
    return q + h[m - 1::-1, m:] + h[m:, m - 1::-1] + h[m - 1::-1, m - 1::-1]


def minus_log(P: np.ndarray) -> np.ndarray:
    """-ln P, NaN where P = 0 (never sampled)."""
    P = np.asarray(P, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(P > 0, -np.log(np.where(P > 0, P, 1.0)), np.nan)


def polar_bins(polar: np.ndarray, L: float):
    # the last radial bin of ``pair_polar`` holds r >= L/2: n_r proper bins on [0, L/2)
    n_r, n_a = polar.shape[-2] - 1, polar.shape[-1]
    br = L / (2.0 * n_r)
    r_edges = br * np.arange(n_r + 1)
    a_edges = 0.5 * np.pi / n_a * np.arange(n_a + 1)
    return r_edges, a_edges


def radial_density(polar: np.ndarray, L: float, diameter: float = INCLUSION_DIAMETER, groups: int = 64) -> dict:
    """Angle-averaged 2D density P(d) [sigma_g^-2] of the free pair (Measurement 2).

    P(r) = counts in the annulus [r1, r2) / (N_samples * pi (r2^2 - r1^2)), the average over alpha
    of P(r_x, r_y) at fixed r, for r < L/2 where the annulus lies in the minimum-image square.
    An ideal gas gives P = 1/L^2 (flat). ``polar`` is ``pair_polar`` (R, n_r, n_alpha); the error
    is the jackknife over realisations (honest about time correlation). Returns ``r``, ``d`` = r - diameter,
    ``P``, ``P_err``, ``samples``. The last radial bin of ``polar`` (r >= L/2) counts toward the
    normalisation only.
    """
    pol = np.asarray(polar, dtype=np.float64)
    r_edges, _ = polar_bins(pol, L)
    area = np.pi * (r_edges[1:] ** 2 - r_edges[:-1] ** 2)
    per_r = pol[:, :-1].sum(axis=-1)  # (R, n_r)
    n_per = pol.sum(axis=(1, 2))  # (R,): every sample, corners included

    def stat(c, n):
        return c / (n * area)

    P, err = jackknife(stat, per_r, n_per, groups=groups)
    r = 0.5 * (r_edges[1:] + r_edges[:-1])
    return {"r": r, "d": r - diameter, "P": P, "P_err": err, "samples": float(n_per.sum())}


def contact_density(polar: np.ndarray, L: float, diameter: float = INCLUSION_DIAMETER,
                    half_width: float = 0.1) -> np.ndarray:
    """Per realisation density at contact P(d = 0) [sigma_g^-2] of the free pair, shape (R,).

    Counts of ``pair_polar`` (R, n_r + 1, n_alpha) with r in [diameter - w, diameter + w), w =
    ``half_width`` [sigma_g] rounded out to whole radial bins (overlapping contacts included),
    over (the realisation's samples x the annulus area); averaged over the angle.
    """
    pol = np.asarray(polar, dtype=np.float64)
    edges, _ = polar_bins(pol, L)
    tol = 1e-6 * (edges[1] - edges[0])  # an edge within rounding of d -/+ w is that edge
    lo = max(int(np.searchsorted(edges, diameter - half_width + tol, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(edges, diameter + half_width - tol, side="left")), len(edges) - 1)
    if hi <= lo:
        raise ValueError(f"contact_density: half_width = {half_width} spans no radial bin of width {edges[1] - edges[0]}")
    area = np.pi * (edges[hi] ** 2 - edges[lo] ** 2)
    samples = pol.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):  # a realisation without samples: NaN
        return np.where(samples > 0, pol[:, lo:hi].sum(axis=(1, 2)) / (samples * area), np.nan)


def radial_density_from_landscape(hist: np.ndarray, L: float, r_edges: np.ndarray) -> np.ndarray:
    """Angle average of the 2D landscape density over the cells whose centres fall in each annulus."""
    dens = landscape_density(hist, L)
    c = dens["centres"]
    rr = np.hypot(c[:, None], c[None, :])
    idx = np.digitize(rr, r_edges) - 1
    out = np.full(len(r_edges) - 1, np.nan)
    for k in range(len(out)):
        m = idx == k
        if m.any():
            out[k] = dens["P"][m].mean()
    return out


def inverse_distance_fit(rad: dict, d_min: float, d_max: float | None = None) -> dict:
    """Fit -ln P(d) = -ln P(inf) + a/d on the tail d_min <= d <= d_max (Measurement 2).

    Linear weighted least squares in 1/d with sigma(-ln P) = P_err / P. Returns ``a``, ``a_err``,
    ``P_inf``, ``P_inf_err``, ``cov`` of (-ln P_inf, a), ``chi2``, ``dof``, and
    ``minus_log_ratio`` = -ln(P(d)/P(inf)) with its error on every d of ``rad``.
    """
    d, P, e = rad["d"], rad["P"], rad["P_err"]
    dm = d_max if d_max is not None else np.inf
    m = (d >= d_min) & (d <= dm) & (P > 0) & np.isfinite(e) & (e > 0)
    if m.sum() < 3:
        raise ValueError(f"inverse_distance_fit: {int(m.sum())} usable bins in d = [{d_min}, {d_max}], need 3")
    y = -np.log(P[m])
    s = e[m] / P[m]
    X = np.stack([np.ones(m.sum()), 1.0 / d[m]], axis=1)
    fit = weighted_lstsq(X, y, sigma=s)
    c, a = fit["beta"]
    P_inf = math.exp(-c)
    with np.errstate(divide="ignore", invalid="ignore"):
        mlr = minus_log(P) + np.log(P_inf)
        mlr_err = e / P
    return {"a": float(a), "a_err": float(fit["err"][1]), "P_inf": P_inf, "P_inf_err": P_inf * float(fit["err"][0]),
            "cov": fit["cov"], "chi2": fit["chi2"], "dof": fit["dof"], "d": d,
            "minus_log_ratio": mlr, "minus_log_ratio_err": mlr_err, "range": (d_min, d_max)}


def conditional_angular(polar: np.ndarray, L: float, r_star: float = 2.0, diameter: float = INCLUSION_DIAMETER,
                        groups: int = 64) -> dict:
    """P_<(r*; alpha) and P_>(r*; alpha), alpha folded into [0, pi/2] (Measurement 3).

    P_<: samples with surface gap d < r* (r < diameter + r*), P_>: r* <= d and r < L/2 (the full
    circle fits the minimum-image square, so no corner bias toward pi/4). Each is the fraction of
    its samples per alpha bin divided by the bin width: an isotropic pair gives 2/pi.
    Radial bin edges are used as they are (bin r is in P_< when its upper edge <= diameter + r*).
    Errors: jackknife over realisations. Returns ``alpha`` (bin centres), ``P_lt``, ``P_lt_err``,
    ``P_gt``, ``P_gt_err``, ``r_star``.
    """
    pol = np.asarray(polar, dtype=np.float64)
    r_edges, a_edges = polar_bins(pol, L)
    da = a_edges[1] - a_edges[0]
    cut = diameter + r_star
    lt = r_edges[1:] <= cut + 1e-9
    c_lt = pol[:, :-1][:, lt, :].sum(axis=1)
    c_gt = pol[:, :-1][:, ~lt, :].sum(axis=1)  # r < L/2 only: the corner bin is left out

    def stat(c):
        with np.errstate(divide="ignore", invalid="ignore"):  # no sample beyond r*: NaN, not a warning
            return c / (c.sum() * da)

    P_lt, e_lt = jackknife(stat, c_lt, groups=groups)
    P_gt, e_gt = jackknife(stat, c_gt, groups=groups)
    return {"alpha": 0.5 * (a_edges[1:] + a_edges[:-1]), "P_lt": P_lt, "P_lt_err": e_lt,
            "P_gt": P_gt, "P_gt_err": e_gt, "r_star": r_star}


def angle_window(a_edges: np.ndarray, alpha: float) -> tuple[int, int]:
    """Folded angle bins ``[k0, k1)`` of ``a_edges`` (on [0, pi/2]) centred on ``alpha``.

    ``alpha`` is folded into [0, pi/2] first. A fold edge (0 or pi/2) is the centre of its
    end bin (the bin stands for the sector mirrored about the axis); an angle at a bin's centre
    takes that bin; an angle on an inner bin edge (pi/4 with an even bin count) takes the two
    bins that meet there. Any other angle takes whichever of the two windows has its centre
    nearest. Tolerance 1e-9 rad: far below any bin width, far above float64 rounding of pi/n.
    """
    a = abs(math.atan2(math.sin(alpha), math.cos(alpha)))
    a = min(a, math.pi - a)
    n = len(a_edges) - 1
    w = (a_edges[-1] - a_edges[0]) / n
    if a < 0.5 * w:
        return 0, 1
    if a > a_edges[-1] - 0.5 * w:
        return n - 1, n
    k = min(int(a / w), n - 1)  # the bin holding a
    e = int(round(a / w))  # the nearest inner edge
    if abs(a - 0.5 * (a_edges[k] + a_edges[k + 1])) <= abs(a - a_edges[e]) + 1e-9:
        return k, k + 1
    return e - 1, e + 1


def density_at_angle(polar: np.ndarray, L: float, alpha: float, diameter: float = INCLUSION_DIAMETER,
                     groups: int = 64) -> dict:
    """P(d, alpha) [sigma_g^-2]: the 2D density in the folded angle bins centred on ``alpha``.

    The window [a1, a2) of [0, pi/2] (:func:`angle_window`: one bin, or the two bins meeting at
    ``alpha``) stands for four mirror sectors, area 4 (a2 - a1)/2 (r2^2 - r1^2), so an
    isotropic density gives the same value as :func:`radial_density`. Jackknife errors.
    """
    pol = np.asarray(polar, dtype=np.float64)
    r_edges, a_edges = polar_bins(pol, L)
    k0, k1 = angle_window(a_edges, alpha)
    area = 2.0 * (a_edges[k1] - a_edges[k0]) * (r_edges[1:] ** 2 - r_edges[:-1] ** 2)
    n_per = pol.sum(axis=(1, 2))

    def stat(c, n):
        return c / (n * area)

    P, err = jackknife(stat, pol[:, :-1, k0:k1].sum(axis=2), n_per, groups=groups)
    r = 0.5 * (r_edges[1:] + r_edges[:-1])
    return {"r": r, "d": r - diameter, "P": P, "P_err": err, "alpha_bin": (a_edges[k0], a_edges[k1])}
