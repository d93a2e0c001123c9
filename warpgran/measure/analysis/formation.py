"""Formation energy U(d) from the forces, its angular average, and the effective temperature.

Measurement 6 of docs/model.md and the paper's Table I.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .common import weighted_lstsq
from .forces import inverse_square_fit
from .landscape import density_at_angle, radial_density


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
