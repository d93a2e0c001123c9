"""The angular dependence of the tail force, and whether it follows the bed's hexatic lattice.

Issue 32 item 4 (docs/reproduction.md, "The pi/4 anomaly"). The paper writes the tail force as
F_2(alpha) = B_2 cos^2(alpha) + B_0, the lowest term of what the symmetry allows: with the
shaking along e_x, a pair's F_r is even in alpha and unchanged by alpha -> alpha + pi (the two
intruders swapped), so F(alpha) = sum_n c_n cos(2 n alpha) in general. :func:`harmonic_fit` fits
any set of those harmonics (cos^2 alpha = (1 + cos 2 alpha)/2 is the paper's); a triangular
lattice of director theta_6 would add terms in cos 6 (alpha - theta_6).

The lattice test does not need a model of the force: a bed whose bonds are turned by theta_6
sees a pair at alpha as one at alpha - theta_6 would be seen by a bed at theta_6 = 0. If the
force's angular dependence rides on the lattice, then at fixed alpha the realisations' F_r
follows their directors with the slope -dF/dalpha (:func:`director_slope`,
:func:`riding_test`); if it is set by the shaking axis alone, the slope is 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def harmonic_fit(alpha: Sequence[float], F: Sequence[float], F_err: Sequence[float],
                 harmonics: Sequence[int] = (0, 2)) -> dict:
    """Weighted least squares of F(alpha) = sum_k c_k cos(k alpha) over ``harmonics`` (k = 0 the constant).

    ``alpha`` in radians; F and its standard errors in any one unit (the tail force [m0 sigma_g /
    tau^2]). Returns the coefficients ``c`` and their errors ``c_err`` (from the weighted normal
    equations' inverse, not scaled by chi^2), ``chi2``, ``dof`` = points - harmonics and ``p``
    (the chi^2 distribution's upper tail: the chance of a chi^2 this large were the model right
    and the errors honest), and ``model`` (the fitted F at ``alpha``).
    """
    from scipy.stats import chi2 as chi2_dist

    a, y, e = (np.asarray(v, dtype=np.float64) for v in (alpha, F, F_err))
    if len(harmonics) >= len(a):
        raise ValueError(f"harmonic_fit: {len(harmonics)} harmonics need more than {len(a)} angles")
    if not (e > 0).all():
        raise ValueError("harmonic_fit: every error must be positive")
    X = np.stack([np.cos(k * a) for k in harmonics], axis=1)
    c, cov, chi2 = _weighted_lstsq(X, y, e)
    dof = len(a) - len(harmonics)
    return {"harmonics": [int(k) for k in harmonics], "c": c.tolist(), "c_err": np.sqrt(np.diag(cov)).tolist(),
            "chi2": chi2, "dof": dof, "p": float(chi2_dist.sf(chi2, dof)), "model": (X @ c).tolist()}


def harmonic_slope(alpha: float, fit: dict) -> float:
    """dF/dalpha of a :func:`harmonic_fit` at ``alpha`` [F's unit per radian]."""
    return float(sum(-k * c * math.sin(k * alpha) for k, c in zip(fit["harmonics"], fit["c"])))


def hexatic_director(series: np.ndarray, from_step: float) -> dict:
    """Each realisation's hexatic director and order over the samples at steps >= ``from_step``.

    ``series`` is a ``bond_order_series`` (R, S, 4): step, |Psi_6|, <|psi_6|>, theta_6 [rad]. The
    director is averaged as a hexatic one must be, through Psi_6 = |Psi_6| exp(6 i theta_6):
    theta = arg(<Psi_6>_t) / 6 in (-pi/6, pi/6], so that -29 and +29 degrees average to 30, not
    to 0. Returns ``theta`` [rad] and ``order`` (<|Psi_6|>_t), one per realisation, and
    ``wander``, the rms angle [rad] of each realisation's director about its mean over those
    samples (how far the lattice turns during the measurement).
    """
    s = np.asarray(series, dtype=np.float64)
    keep = s[0, :, 0] >= from_step
    if not keep.any():
        raise ValueError(f"hexatic_director: no sample at step >= {from_step}")
    mag, th = s[:, keep, 1], s[:, keep, 3]
    theta = np.angle(np.mean(mag * np.exp(6j * th), axis=1)) / 6.0
    turn = (th - theta[:, None] + math.pi / 6) % (math.pi / 3) - math.pi / 6  # each sample's offset, unwrapped
    return {"theta": theta, "order": mag.mean(axis=1), "wander": np.sqrt(np.mean(turn ** 2, axis=1))}


def director_slope(F: Sequence[float], theta: Sequence[float], group: Sequence) -> dict:
    """The slope dF/dtheta of realisations' F on their directors, within groups (one per sweep point).

    Each group's means are removed from F and from theta (the points differ in d and so in F),
    then ordinary least squares through the origin: slope = sum x y / sum x^2, its standard error
    from the residuals with dof = realisations - groups - 1. ``theta`` in radians; the slope in
    F's unit per radian.
    """
    y, x = np.array(F, dtype=np.float64), np.array(theta, dtype=np.float64)
    g = np.asarray(group)
    labels = list(dict.fromkeys(g.tolist()))
    for lab in labels:
        m = g == lab
        y[m] -= y[m].mean()
        x[m] -= x[m].mean()
    sxx = float(np.sum(x * x))
    dof = len(y) - len(labels) - 1
    if sxx == 0.0 or dof < 1:
        raise ValueError("director_slope: the directors do not vary within the groups, or too few realisations")
    slope = float(np.sum(x * y)) / sxx
    resid = y - slope * x
    return {"slope": slope, "slope_err": math.sqrt(float(np.sum(resid ** 2)) / dof / sxx), "n": len(y), "dof": dof}


def riding_test(slopes: Sequence[float], errs: Sequence[float], predicted: Sequence[float]) -> dict:
    """Fit the measured slopes as s = s_0 + k * predicted (weighted least squares).

    ``predicted`` is the slope each angle would show if the angular dependence rode on the lattice
    (-dF/dalpha of that part of F). k = 1: it does; k = 0: the shaking axis alone sets it. Returns
    k, s_0 with errors, the fit's chi^2 and dof, and ``k_z`` = (k - 1)/k_err (how many errors k
    lies from riding) and ``k_zero_z`` = k / k_err.
    """
    x, y, e = (np.asarray(v, dtype=np.float64) for v in (predicted, slopes, errs))
    (s0, k), cov, chi2 = _weighted_lstsq(np.stack([np.ones_like(x), x], axis=1), y, e)
    k_err = math.sqrt(cov[1, 1])
    return {"k": float(k), "k_err": k_err, "s0": float(s0), "s0_err": math.sqrt(cov[0, 0]), "chi2": chi2,
            "dof": len(x) - 2, "k_z": (k - 1.0) / k_err, "k_zero_z": k / k_err}


def _weighted_lstsq(X: np.ndarray, y: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    # the coefficients minimising sum ((y - X c) / e)^2, their covariance and that chi^2
    Xw, yw = X / e[:, None], y / e
    cov = np.linalg.inv(Xw.T @ Xw)
    c = cov @ Xw.T @ yw
    return c, cov, float(np.sum((yw - Xw @ c) ** 2))
