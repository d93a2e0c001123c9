"""One-cycle jumps: moments, distributions, the mean squared displacement and its exponent.

Measurement 8 of docs/model.md (the bed's caging at high phi).
"""

from __future__ import annotations


import numpy as np

from ..statistics import realisation_mean_error
from .common import jackknife, weighted_lstsq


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
