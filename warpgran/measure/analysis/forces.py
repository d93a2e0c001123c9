"""Fixed pairs: F_r and F_t with honest errors, curves against d, the tail fits.

Measurements 4 and 5 of docs/model.md (the window-averaged fits are warpgran.long_range).
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

from ..schema import PAIR_BLOCK_COLUMNS, PAIR_COLUMNS
from ..statistics import realisation_mean_error
from .common import block_mean_error, condition, weighted_lstsq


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
