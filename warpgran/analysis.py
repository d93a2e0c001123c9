"""From accumulated results to the paper's numbers, each with an uncertainty (numpy and scipy only).

Input is a mapping of result names to arrays, laid out as :meth:`warpgran.observables.Measurement.results`
returns them (see :data:`warpgran.schema.REDUCTIONS` and ``docs/observables.md``): "stack"
results with one row per realisation (leading axis R, concatenated over all realisations of a
condition), "sum" results summed over realisations. The same functions therefore serve one
batch's ``results()`` and an ensemble read back from HDF5. The layouts (columns and bins) are
:mod:`warpgran.schema`'s; this module never imports warp.

Errors: a statistic of a time series is correlated in time, so its error comes from independent
realisations (delete-one-group jackknife over realisations, :func:`jackknife`) or from block
averages (:func:`block_mean_error`); fits are weighted least squares with absolute sigma
(:func:`weighted_lstsq`), so a parameter's error is the square root of the diagonal of
``(X^T C^-1 X)^-1``. Units: sigma_g, m0, tau (one tray period).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Mapping

import numpy as np

# ------------------------------------------------------------------ result layouts (warpgran.schema)

from .statistics import realisation_mean_error  # noqa: E402,F401
from .schema import (BED_COLUMNS, INCLUSION_DIAMETER, JUMP_COLUMNS, MSD_COLUMNS, PAIR_BLOCK_COLUMNS,  # noqa: E402,F401
                     PAIR_COLUMNS, PROFILE_COLUMNS, jump_geometry, landscape_geometry, msd_lags, profile_geometry)


def config_value(cfg: Any, key: str):
    """``cfg`` field ``"section.name"`` from a Config, its ``to_dict()``, or a flat {"section.name": v}."""
    sec, name = key.split(".")
    if hasattr(cfg, sec):
        return getattr(getattr(cfg, sec), name)
    if isinstance(cfg, Mapping):
        if key in cfg:
            return cfg[key]
        return cfg[sec][name]
    raise KeyError(key)


def condition(cfg: Any) -> dict:
    """The numbers that label a run and the bins needed to read its results, from its config."""
    keys = ("box.L", "grains.phi", "drive.A0", "inclusions.mode", "inclusions.d", "inclusions.alpha",
            "inclusions.diameter", "measure.landscape_bin", "measure.profile_cell", "measure.profile_width",
            "measure.jump_range", "measure.jump_bin", "measure.msd_max_lag", "run.cycles")
    out = {}
    for k in keys:
        try:
            out[k.split(".")[1]] = config_value(cfg, k)
        except (KeyError, AttributeError, TypeError):
            pass
    return out


# ------------------------------------------------------------------ statistics


def weighted_lstsq(X: np.ndarray, y: np.ndarray, sigma=None, cov=None) -> dict:
    """Generalised least squares y = X beta with absolute errors.

    ``sigma`` (n,) independent standard errors, or ``cov`` (n, n) their covariance. Returns
    ``beta``, ``cov`` = (X^T C^-1 X)^-1 (absolute: not rescaled by chi^2), ``err`` = sqrt(diag),
    ``chi2`` = r^T C^-1 r and ``dof`` = n - p.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    y = np.asarray(y, dtype=np.float64)
    C = np.diag(np.asarray(sigma, dtype=np.float64) ** 2) if cov is None else np.asarray(cov, dtype=np.float64)
    Ci = np.linalg.inv(C)
    A = X.T @ Ci @ X
    Acov = np.linalg.inv(A)
    beta = Acov @ (X.T @ Ci @ y)
    r = y - X @ beta
    return {"beta": beta, "cov": Acov, "err": np.sqrt(np.diag(Acov)), "chi2": float(r @ Ci @ r),
            "dof": len(y) - X.shape[1]}


def jackknife(stat: Callable[..., np.ndarray], *per_real: np.ndarray, groups: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Delete-one-group jackknife over realisations of a statistic of summed data.

    ``per_real`` are arrays with leading axis R (one row per realisation); ``stat(*sums)``
    maps their sums over realisations to an estimate. Realisations are split into
    ``G = min(R, groups)`` contiguous groups; the variance is ``(G-1)/G sum_g (theta_-g - mean)^2``.
    Returns (``stat`` of the full sums, its standard error); the error is NaN for R < 2.
    """
    arrs = [np.asarray(a, dtype=np.float64) for a in per_real]
    R = arrs[0].shape[0]
    full = [a.sum(axis=0) for a in arrs]
    est = np.asarray(stat(*full), dtype=np.float64)
    if R < 2:
        return est, np.full_like(est, np.nan)
    G = min(R, groups)
    edges = np.linspace(0, R, G + 1).astype(int)
    thetas = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for g in range(G):
            sl = slice(edges[g], edges[g + 1])
            thetas.append(np.asarray(stat(*[f - a[sl].sum(axis=0) for f, a in zip(full, arrs)]), dtype=np.float64))
    th = np.stack(thetas)
    err = np.sqrt((G - 1) / G * np.sum((th - th.mean(axis=0)) ** 2, axis=0))
    return est, err


def block_mean_error(block_sums: np.ndarray, block_counts: np.ndarray) -> tuple[float, float]:
    """Mean and standard error from block averages (blocks of all realisations pooled).

    Each non-empty block's mean is one sample; the error is their count-weighted spread as in
    :func:`realisation_mean_error`. Honest when a block is much longer than the correlation
    time (check: the error stops growing with block length).
    """
    return realisation_mean_error(np.ravel(block_sums), np.ravel(block_counts))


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


def _polar_bins(polar: np.ndarray, L: float):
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
    r_edges, _ = _polar_bins(pol, L)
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
    edges, _ = _polar_bins(pol, L)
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
    r_edges, a_edges = _polar_bins(pol, L)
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
    r_edges, a_edges = _polar_bins(pol, L)
    k0, k1 = angle_window(a_edges, alpha)
    area = 2.0 * (a_edges[k1] - a_edges[k0]) * (r_edges[1:] ** 2 - r_edges[:-1] ** 2)
    n_per = pol.sum(axis=(1, 2))

    def stat(c, n):
        return c / (n * area)

    P, err = jackknife(stat, pol[:, :-1, k0:k1].sum(axis=2), n_per, groups=groups)
    r = 0.5 * (r_edges[1:] + r_edges[:-1])
    return {"r": r, "d": r - diameter, "P": P, "P_err": err, "alpha_bin": (a_edges[k0], a_edges[k1])}


# ------------------------------------------------------------------ fixed pair: forces


def pair_force_stats(pair_forces: np.ndarray, pair_force_blocks: np.ndarray | None = None,
                     min_realisations: int = 4) -> dict:
    """F_r and F_t of one fixed-pair condition with time-correlation-honest errors (Measurement 4).

    Means over all samples of all realisations. Errors: ``*_err_real`` across independent
    realisations (:func:`realisation_mean_error`), ``*_err_block`` from the time blocks of all
    realisations pooled (:func:`block_mean_error`), ``*_err_naive`` sqrt(var / N_samples) which
    ignores correlation (for comparison only). ``F_r_err`` / ``F_t_err`` is the realisation
    error when R >= ``min_realisations``, else the block error. Units [m0 sigma_g / tau^2].
    """
    pf = np.asarray(pair_forces, dtype=np.float64)
    c = {k: i for i, k in enumerate(PAIR_COLUMNS)}
    n = pf[:, c["count"]]
    out: dict = {"R": pf.shape[0], "samples": float(n.sum())}
    for name in ("F_r", "F_t", "Fa_x", "Fa_y", "Fb_x", "Fb_y"):
        m, e = realisation_mean_error(pf[:, c[name]], n)
        out[name] = m
        out[name + "_err_real"] = e
    for name in ("F_r", "F_t"):
        N = n.sum()
        var = pf[:, c[name + "2"]].sum() / N - out[name] ** 2
        out[name + "_err_naive"] = float(np.sqrt(max(var, 0.0) / N))
        if pair_force_blocks is not None:
            b = np.asarray(pair_force_blocks, dtype=np.float64)
            _, eb = block_mean_error(b[..., PAIR_BLOCK_COLUMNS.index(name)], b[..., 0])
            out[name + "_err_block"] = eb
        use_real = out["R"] >= min_realisations or pair_force_blocks is None
        out[name + "_err"] = out[name + "_err_real"] if use_real else out[name + "_err_block"]
    return out


def force_curves(records: Iterable[Mapping]) -> dict:
    """Group fixed-pair conditions into curves F_r(d), F_t(d) per (A0, phi, alpha).

    Each record maps ``pair_forces`` (and optionally ``pair_force_blocks``) to arrays and gives
    its condition either as keys ``d``, ``alpha``, ``A0``, ``phi`` or through ``config``.
    Returns {(A0, phi, alpha): {"d", "F_r", "F_r_err", "F_t", "F_t_err", "R"} sorted by d}; ``R``
    is the number of realisations behind each point (with ``R >= 4`` the errors are standard
    errors across them, else block errors: :func:`pair_force_stats`).
    """
    rows: dict = {}
    for rec in records:
        cond = dict(condition(rec["config"])) if "config" in rec else {}
        cond.update({k: rec[k] for k in ("d", "alpha", "A0", "phi") if k in rec})
        st = pair_force_stats(rec["pair_forces"], rec.get("pair_force_blocks"))
        key = (float(cond["A0"]), float(cond["phi"]), float(cond["alpha"]))
        rows.setdefault(key, []).append((float(cond["d"]), st))
    out = {}
    for key, lst in rows.items():
        lst.sort(key=lambda t: t[0])
        out[key] = {"d": np.array([t[0] for t in lst]),
                    **{k: np.array([t[1][k] for t in lst]) for k in ("F_r", "F_r_err", "F_t", "F_t_err")},
                    "R": np.array([t[1]["R"] for t in lst], dtype=np.int64)}
    return out


# ------------------------------------------------------------------ long range


def inverse_square_fit(d: np.ndarray, F: np.ndarray, F_err: np.ndarray, d_min: float, d_max: float = np.inf) -> dict:
    """Fit F_r = F_2 (1/d)^2 on d_min <= d <= d_max (Measurement 5); weighted, absolute sigma.

    Returns ``F_2``, ``F_2_err``, ``chi2``, ``dof`` and ``weights`` (dF_2/dF_i on every input
    point, zero outside the range: F_2 is linear in the data, used for error propagation).
    """
    d, F, F_err = (np.asarray(a, dtype=np.float64) for a in (d, F, F_err))
    m = (d >= d_min) & (d <= d_max)
    x = 1.0 / d[m] ** 2
    w = 1.0 / F_err[m] ** 2
    S = np.sum(w * x * x)
    F2 = np.sum(w * x * F[m]) / S
    grad = np.zeros_like(d)
    grad[m] = w * x / S
    r = F[m] - F2 * x
    return {"F_2": float(F2), "F_2_err": float(1.0 / np.sqrt(S)), "chi2": float(np.sum(w * r * r)),
            "dof": int(m.sum() - 1), "weights": grad}


def cos2_fit(alpha: np.ndarray, F2: np.ndarray, F2_err: np.ndarray) -> dict:
    """Fit F_2(alpha) = B_2 cos^2(alpha) + B_0 (Measurement 5). Returns values, errors, cov, chi2."""
    c2 = np.cos(np.asarray(alpha, dtype=np.float64)) ** 2
    fit = weighted_lstsq(np.stack([c2, np.ones_like(c2)], axis=1), F2, sigma=F2_err)
    return {"B_2": float(fit["beta"][0]), "B_2_err": float(fit["err"][0]), "B_0": float(fit["beta"][1]),
            "B_0_err": float(fit["err"][1]), "cov": fit["cov"], "chi2": fit["chi2"], "dof": fit["dof"]}


def threshold_linear_fit(A0: np.ndarray, B2: np.ndarray, B2_err: np.ndarray, grid: np.ndarray | None = None) -> dict:
    """Fit B_2(A0) = F (B_0 + max(0, A0 - A0^c)): constant F B_0 below A0^c, slope F above.

    This is the paper's F_r = F [theta(A0 - A0^c)(A0 - A0^c) + B_0] (1/r)^2 cos^2(alpha) read as
    a threshold-linear B_2. For each A0^c on ``grid`` the model is linear in (c0 = F B_0, F):
    weighted least squares gives chi^2(A0^c); the best A0^c minimises it and its error is the
    half width of {chi^2 <= chi^2_min + 1} (profile likelihood). F and B_0 = c0/F get their
    errors from the linear covariance at the best A0^c (B_0 by first-order propagation).
    """
    A0, B2, B2_err = (np.asarray(a, dtype=np.float64) for a in (A0, B2, B2_err))
    if grid is None:
        grid = np.linspace(A0.min(), A0.max(), 401)
    chi = np.full(len(grid), np.inf)
    fits = []
    for k, ac in enumerate(grid):
        X = np.stack([np.ones_like(A0), np.maximum(0.0, A0 - ac)], axis=1)
        if np.linalg.matrix_rank(X) < 2:
            fits.append(None)
            continue
        f = weighted_lstsq(X, B2, sigma=B2_err)
        fits.append(f)
        chi[k] = f["chi2"]
    k = int(np.argmin(chi))
    f = fits[k]
    inside = grid[chi <= chi[k] + 1.0]
    c0, F = f["beta"]
    cov = f["cov"]
    B0 = c0 / F
    g = np.array([1.0 / F, -c0 / F**2])
    return {"A0c": float(grid[k]), "A0c_err": float(0.5 * (inside.max() - inside.min())),
            "A0c_interval": (float(inside.min()), float(inside.max())),
            "F": float(F), "F_err": float(np.sqrt(cov[1, 1])), "B_0": float(B0), "B_0_err": float(np.sqrt(g @ cov @ g)),
            "c0": float(c0), "chi2": float(chi[k]), "dof": len(A0) - 3, "grid": grid, "chi2_profile": chi}


def ratio_error(a: float, a_err: float, b: float, b_err: float) -> tuple[float, float]:
    """a / b with first-order error (independent a, b), e.g. the prefactor F / <t_k>."""
    q = a / b
    return q, abs(q) * math.sqrt((a_err / a) ** 2 + (b_err / b) ** 2)


# ------------------------------------------------------------------ formation energy and T_eff


def formation_energy(d: np.ndarray, F_r: np.ndarray, F_r_err: np.ndarray, tail_d_min: float,
                     F_2: float | None = None, F_2_err: float | None = None) -> dict:
    """U(d_i) = integral_{d_i}^inf F_r dr on the measured grid plus the fitted tail (Measurement 6).

    U(d_i) = trapezoid of F_r from d_i to d_max (the last grid point) + F_2 / d_max, the integral
    of F_2 / r^2 beyond it. Without ``F_2`` it is fitted on d >= ``tail_d_min`` from the same
    data (:func:`inverse_square_fit`). U is linear in the F_r's (and F_2), so its covariance
    ``cov`` = J diag(err^2) J^T (+ F_2_err^2 / d_max^2 if F_2 is given) is exact. Negative U =
    bound (attractive) pair. Units [m0 sigma_g^2 / tau^2].
    """
    d, F, e = (np.asarray(a, dtype=np.float64) for a in (d, F_r, F_r_err))
    o = np.argsort(d)
    d, F, e = d[o], F[o], e[o]
    n = len(d)
    J = np.zeros((n, n))
    for i in range(n):
        for k in range(i, n - 1):
            h = d[k + 1] - d[k]
            J[i, k] += 0.5 * h
            J[i, k + 1] += 0.5 * h
    extra_var = 0.0
    if F_2 is None:
        tail = inverse_square_fit(d, F, e, tail_d_min)
        F2 = tail["F_2"]
        J += np.outer(np.ones(n), tail["weights"]) / d[-1]
        F2_err = tail["F_2_err"]
    else:
        F2, F2_err = float(F_2), float(F_2_err or 0.0)
        extra_var = (F2_err / d[-1]) ** 2
    U = J @ F + (0.0 if F_2 is None else F2 / d[-1])
    cov = J @ np.diag(e**2) @ J.T + extra_var
    return {"d": d, "U": U, "U_err": np.sqrt(np.diag(cov)), "cov": cov, "F_2": F2, "F_2_err": F2_err}


def angle_average(alpha: np.ndarray, F: np.ndarray, F_err: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """<F>_alpha = (2/pi) integral_0^{pi/2} F dalpha by the trapezoid rule over the measured angles.

    ``F``, ``F_err`` are (n_alpha, n_d); the integral is divided by the covered range
    (alpha_max - alpha_min), which is pi/2 for a grid from 0 to pi/2. Errors are propagated
    assuming independent conditions.
    """
    a = np.asarray(alpha, dtype=np.float64)
    o = np.argsort(a)
    a = a[o]
    F = np.asarray(F, dtype=np.float64)[o]
    E = np.asarray(F_err, dtype=np.float64)[o]
    if len(a) == 1:
        return F[0], E[0]
    w = np.zeros(len(a))
    h = np.diff(a)
    w[:-1] += 0.5 * h
    w[1:] += 0.5 * h
    w /= a[-1] - a[0]
    return w @ F, np.sqrt((w**2) @ (E**2))


def effective_temperature(U: np.ndarray, U_cov: np.ndarray, lnP: np.ndarray, lnP_err: np.ndarray,
                          iterations: int = 50) -> dict:
    """Least squares of U(d_i) = -kT_eff ln P(d_i) + U_0 (Measurement 6, the paper's Table I).

    Errors in both variables: the residual covariance is C = C_U + kT^2 diag(sigma_lnP^2)
    (effective variance), iterated to a fixed point; ``U_cov`` is (n, n) or the (n,) errors.
    Returns ``kT``, ``kT_err``, ``U0``, ``U0_err``, ``chi2``, ``dof``.
    """
    U = np.asarray(U, dtype=np.float64)
    lnP = np.asarray(lnP, dtype=np.float64)
    s = np.asarray(lnP_err, dtype=np.float64)
    CU = np.asarray(U_cov, dtype=np.float64)
    if CU.ndim == 1:
        CU = np.diag(CU**2)
    X = np.stack([-lnP, np.ones_like(lnP)], axis=1)
    kT = 0.0
    fit = None
    for _ in range(iterations):
        fit = weighted_lstsq(X, U, cov=CU + kT**2 * np.diag(s**2))
        new = float(fit["beta"][0])
        if abs(new - kT) <= 1e-12 * max(1.0, abs(new)):
            kT = new
            break
        kT = new
    return {"kT": kT, "kT_err": float(fit["err"][0]), "U0": float(fit["beta"][1]), "U0_err": float(fit["err"][1]),
            "chi2": fit["chi2"], "dof": fit["dof"]}


def log_density_at(d_query: np.ndarray, dens: dict) -> tuple[np.ndarray, np.ndarray]:
    """ln P and its error at surface gaps ``d_query``, interpolated linearly between bin centres."""
    d, P, e = dens["d"], dens["P"], dens["P_err"]
    ok = P > 0
    lnP = np.interp(d_query, d[ok], np.log(P[ok]), left=np.nan, right=np.nan)
    err = np.interp(d_query, d[ok], (e / np.where(ok, P, 1.0))[ok], left=np.nan, right=np.nan)
    return lnP, err


def effective_temperature_table(curves: Mapping, landscapes: Mapping, tail_d_min: float,
                                d_fit: tuple[float, float] = (0.0, np.inf), L: float | None = None) -> list[dict]:
    """Table I: kT_eff for each (A0, phi, alpha) and for the angle averages (alpha = None).

    ``curves`` from :func:`force_curves`; ``landscapes`` maps (A0, phi) to the free-pair
    ``pair_polar`` array (R, n_r + 1, n_alpha) with ``L`` its box side (or to a dict with keys
    ``pair_polar`` and ``L``). Each fit uses the fixed-pair grid points in ``d_fit``; U comes
    from :func:`formation_energy` with the tail fitted on d >= ``tail_d_min``; the angle average
    uses <F_r>_alpha (:func:`angle_average`) over the angles measured at that (A0, phi).
    """
    rows = []
    by_cond: dict = {}
    for (A0, phi, alpha), c in curves.items():
        by_cond.setdefault((A0, phi), {})[alpha] = c
    for (A0, phi), per_alpha in sorted(by_cond.items()):
        land = landscapes.get((A0, phi))
        if land is None:
            continue
        polar = land["pair_polar"] if isinstance(land, Mapping) else land
        Lb = land.get("L", L) if isinstance(land, Mapping) else L
        entries = [(alpha, c) for alpha, c in sorted(per_alpha.items())]
        for alpha, c in entries:
            rows.append(_teff_row(A0, phi, alpha, c["d"], c["F_r"], c["F_r_err"], tail_d_min, d_fit,
                                  density_at_angle(polar, Lb, alpha)))
        if len(entries) > 1:
            d_common = entries[0][1]["d"]
            for _, c in entries[1:]:
                d_common = np.intersect1d(d_common, c["d"])
            alphas = np.array([a for a, _ in entries])
            F = np.array([c["F_r"][np.searchsorted(c["d"], d_common)] for _, c in entries])
            E = np.array([c["F_r_err"][np.searchsorted(c["d"], d_common)] for _, c in entries])
            Fm, Em = angle_average(alphas, F, E)
            rows.append(_teff_row(A0, phi, None, d_common, Fm, Em, tail_d_min, d_fit, radial_density(polar, Lb)))
    return rows


def _teff_row(A0, phi, alpha, d, F, E, tail_d_min, d_fit, dens):
    U = formation_energy(d, F, E, tail_d_min)
    m = (U["d"] >= d_fit[0]) & (U["d"] <= d_fit[1])
    lnP, lnP_err = log_density_at(U["d"][m], dens)
    ok = np.isfinite(lnP) & np.isfinite(lnP_err)
    idx = np.flatnonzero(m)[ok]
    fit = effective_temperature(U["U"][idx], U["cov"][np.ix_(idx, idx)], lnP[ok], lnP_err[ok])
    return {"A0": A0, "phi": phi, "alpha": alpha, **fit, "d": U["d"], "U": U["U"], "U_err": U["U_err"],
            "d_fit": U["d"][idx], "lnP_fit": lnP[ok]}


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


# ------------------------------------------------------------------ bed


def bed_energy_stats(bed_energies: np.ndarray) -> dict:
    """<e_k>, <t_k> and <e_k - t_k> with errors across realisations (Measurement 8).

    Units [m0 sigma_g^2 / tau^2]; compare e_k - t_k with pi^2 A0^2 (the tray's kinetic energy per
    unit mass averaged over a period is (A0 omega)^2/4 = pi^2 A0^2 for a unit mass).
    """
    b = np.asarray(bed_energies, dtype=np.float64)
    n = b[:, 0]
    ek, eke = realisation_mean_error(b[:, 1], n)
    tk, tke = realisation_mean_error(b[:, 2], n)
    dk, dke = realisation_mean_error(b[:, 1] - b[:, 2], n)
    return {"e_k": ek, "e_k_err": eke, "t_k": tk, "t_k_err": tke, "e_k_minus_t_k": dk, "e_k_minus_t_k_err": dke}


def _series_realisations(series) -> list[np.ndarray]:
    """One (S, 3) float64 array per realisation of one ``bed_energy_series`` or of several (other S)."""
    runs = [series] if isinstance(series, np.ndarray) else list(series)
    return [np.asarray(r, dtype=np.float64) for run in runs for r in np.asarray(run)]


def bed_relaxation(series: np.ndarray | Iterable[np.ndarray], steps_per_cycle: int,
                   edges: Iterable[float], column: int = 2, name: str = "t_k") -> list[dict]:
    """<t_k> in bins of tray cycles from the coarse bed series, transient included.

    ``series`` is ``bed_energy_series`` (R, S, (step, e_k, t_k)), or several of them (runs of one
    bed with other seeds or lengths, so other S) whose realisations are pooled; unwritten points
    have step 0 and are skipped. Bin j holds the samples with
    edges[j] < step / steps_per_cycle <= edges[j+1]. Per realisation the samples of a bin are
    averaged, then the mean and standard error are taken across the realisations that have a
    sample in it (each realisation is independent; samples of one realisation are not assumed to
    be). A bin with fewer than two realisations is left out. This is the curve docs/model.md
    ("Transients") asks for to choose ``run.transient_cycles``. ``column`` / ``name`` pick another
    column of a series of that layout, e.g. 1 / "psi6_global" and 2 / "psi6_local" of
    ``bond_order_series`` (the hexatic order, :class:`warpgran.observables.BondOrder`).

    Only t_k of the bed series: each series point is one instant, at one tray phase, and e_k - t_k (the mean flow's
    kinetic energy) follows the tray, from near 0 to about 2 pi^2 A0^2 over a cycle, so its bin
    means would alias with the phases a bin happens to hold; :func:`bed_by_phase` shows how much
    each quantity depends on the phase (for the soak run of docs/reliability.md section 5, t_k
    not beyond its errors). Units [m0 sigma_g^2 / tau^2]; cycles in tray periods.
    """
    reals = _series_realisations(series)
    edges = np.asarray(list(edges), dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError("edges: need at least two strictly increasing cycle numbers")
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        per = []
        for r in reals:
            cyc = r[:, 0] / steps_per_cycle
            sel = (r[:, 0] > 0) & (cyc > lo) & (cyc <= hi)
            if sel.any():
                per.append(r[sel, column].mean())
        if len(per) < 2:
            continue
        m, e = realisation_mean_error(per, np.ones(len(per)))  # one sample per realisation
        rows.append({"cycles_from": float(lo), "cycles_to": float(hi), "realisations": len(per),
                     name: m, name + "_err": e})
    return rows


def bed_by_phase(series: np.ndarray | Iterable[np.ndarray], steps_per_cycle: int,
                 after_cycles: float = 0.0) -> list[dict]:
    """<t_k> and <e_k - t_k> at each tray phase the coarse bed series sampled, after ``after_cycles``.

    The phase of a sample at step n is (n mod steps_per_cycle) / steps_per_cycle, in [0, 1). Per
    realisation the samples at one phase are averaged, then the mean and standard error are taken
    across the realisations that sampled it (phases sampled by fewer than two are left out), as in
    :func:`bed_relaxation`, whose pooling of several series this shares. A t_k flat in the phase
    (within its errors) makes the series' t_k usable as a relaxation curve; e_k - t_k follows the
    tray. Units [m0 sigma_g^2 / tau^2].
    """
    reals = _series_realisations(series)
    by: dict = {}
    for r in reals:
        sel = (r[:, 0] > 0) & (r[:, 0] / steps_per_cycle > after_cycles)
        for n in np.unique(np.mod(r[sel, 0], steps_per_cycle)):
            m = sel & (np.mod(r[:, 0], steps_per_cycle) == n)
            by.setdefault(float(n), []).append((r[m, 2].mean(), (r[m, 1] - r[m, 2]).mean()))
    rows = []
    for n, v in sorted(by.items()):
        if len(v) < 2:
            continue
        a = np.array(v)
        row = {"phase": n / steps_per_cycle, "realisations": len(v)}
        for j, name in enumerate(("t_k", "e_k_minus_t_k")):
            row[name], row[name + "_err"] = realisation_mean_error(a[:, j], np.ones(len(v)))
        rows.append(row)
    return rows


def jump_statistics(jump_moments: np.ndarray, groups: int = 64) -> dict:
    """Mean, variance and excess kurtosis of the one-cycle jump components (Measurement 8).

    kappa = <(D - <D>)^4> / <(D - <D>)^2>^2 - 3, zero for a Gaussian; computed from the raw
    moment sums of all grains and cycles, jackknife errors over realisations.
    """
    m = np.asarray(jump_moments, dtype=np.float64)
    out = {}
    for ax, o in (("x", 1), ("y", 5)):
        cols = m[:, [0, o, o + 1, o + 2, o + 3]]

        def stat(c, kind=None):
            n, s1, s2, s3, s4 = c
            mu = s1 / n
            m2 = s2 / n - mu**2
            m4 = s4 / n - 4 * mu * s3 / n + 6 * mu**2 * s2 / n - 3 * mu**4
            return np.array([mu, m2, m4 / m2**2 - 3.0])

        est, err = jackknife(stat, cols, groups=groups)
        for k, name in enumerate(("mean", "var", "kurtosis")):
            out[f"{name}_{ax}"] = float(est[k])
            out[f"{name}_{ax}_err"] = float(err[k])
    out["count"] = float(m[:, 0].sum())
    return out


def jump_distribution(jump_hist_xy: np.ndarray, jump_hist_abs: np.ndarray, jump_bin: float) -> dict:
    """P(Delta_x), P(Delta_y) [sigma_g^-1] on [-J, J] and P(|Delta|) on [0, J], normalised over
    the histogram range (sum P bin = 1), with Poisson errors (jumps of different grains and
    cycles are nearly independent at one-cycle lag; for display)."""
    hxy = np.asarray(jump_hist_xy, dtype=np.float64)
    ha = np.asarray(jump_hist_abs, dtype=np.float64)
    nbin = hxy.shape[1]
    J = nbin * jump_bin / 2
    c = -J + jump_bin * (np.arange(nbin) + 0.5)
    ca = jump_bin * (np.arange(len(ha)) + 0.5)
    nx = hxy.sum(axis=1, keepdims=True)
    return {"centres": c, "P_xy": hxy / (nx * jump_bin), "P_xy_err": np.sqrt(hxy) / (nx * jump_bin),
            "centres_abs": ca, "P_abs": ha / (ha.sum() * jump_bin), "P_abs_err": np.sqrt(ha) / (ha.sum() * jump_bin)}


def msd_curve(msd: np.ndarray) -> dict:
    """MSD(lag) [sigma_g^2] with errors across realisations; ``msd`` is (R, n_lags, 3)."""
    m = np.asarray(msd, dtype=np.float64)
    lags = m[0, :, 0]
    val = np.empty(len(lags))
    err = np.empty(len(lags))
    for k in range(len(lags)):
        val[k], err[k] = realisation_mean_error(m[:, k, 2], m[:, k, 1])
    return {"lag": lags, "msd": val, "msd_err": err}


def msd_exponent(curve: dict, lag_min: float = 1.0, lag_max: float = np.inf) -> dict:
    """Fit MSD = D lag^beta on lag_min <= lag <= lag_max: weighted line in log-log (sigma = err/MSD).

    beta = 1 diffusive, < 1 caged/subdiffusive. Points at different lags share time origins and
    are positively correlated, so the fitted error is a lower bound.
    """
    lag, v, e = curve["lag"], curve["msd"], curve["msd_err"]
    m = (lag >= lag_min) & (lag <= lag_max) & (v > 0) & np.isfinite(e) & (e > 0)
    X = np.stack([np.ones(m.sum()), np.log(lag[m])], axis=1)
    fit = weighted_lstsq(X, np.log(v[m]), sigma=e[m] / v[m])
    return {"beta": float(fit["beta"][1]), "beta_err": float(fit["err"][1]), "D": float(np.exp(fit["beta"][0])),
            "chi2": fit["chi2"], "dof": fit["dof"]}
