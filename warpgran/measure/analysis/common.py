"""The analysis' common tools: config lookups and the statistics every family uses.

Weighted least squares with absolute errors, the jackknife over realisations, block errors.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from ..statistics import realisation_mean_error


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
