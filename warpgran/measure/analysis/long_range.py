"""The long-range force between fixed intruders: period averages and fair tail fits (issue 17).

F_r(d) between two fixed intruders oscillates with the grain layering (period about one grain
diameter) on top of a slow tail. A fit of F_2 / d^2 to the raw points gives most weight to the
smallest gaps, where the oscillation dominates. Here the oscillation is averaged out first:

* :func:`tail_average`: <F_r> over d in [d_lo, d_hi] (whole grain periods) by the trapezoid rule,
  which averages a sampled periodic function exactly over whole periods;
* :func:`window_averages`: one-period running averages over [d - 1/2, d + 1/2] (trapezoid),
  with their covariance (neighbouring windows share points);
* :func:`averaged_power_fit`: F_2 / d^n fitted to the window averages with the *same window
  average of the model* and the full covariance (generalised least squares), n fixed at 2
  (``inverse_square``) or free (``power``);
* :func:`anisotropy_fit`: F_2(alpha) = B_2 cos^2(alpha) + B_0 (the paper's Eq. for Fig. 7).

Forces in [m0 sigma_g / tau^2], gaps in [sigma_g]. Pure numpy/scipy: no Warp.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from .forces import cos2_fit
from .common import weighted_lstsq


def trapezoid_weights(d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Weights w_i with sum_i w_i F_i = (1/(hi - lo)) integral_lo^hi F dd (trapezoid), zero
    outside [lo, hi]. ``lo`` and ``hi`` must be grid points of the sorted ``d`` (1e-9 tolerance:
    grid values are sums of 0.25 steps, exact in float64)."""
    d = np.asarray(d, dtype=np.float64)
    i0 = int(np.argmin(np.abs(d - lo)))
    i1 = int(np.argmin(np.abs(d - hi)))
    if abs(d[i0] - lo) > 1e-9 or abs(d[i1] - hi) > 1e-9 or i1 <= i0:
        raise ValueError(f"average over d in [{lo}, {hi}]: both ends must be measured gaps (d = {d.min()} .. "
                         f"{d.max()})")
    w = np.zeros_like(d)
    for k in range(i0, i1):
        h = d[k + 1] - d[k]
        w[k] += 0.5 * h
        w[k + 1] += 0.5 * h
    return w / (d[i1] - d[i0])


def tail_average(d: np.ndarray, F: np.ndarray, F_err: np.ndarray, lo: float = 4.0, hi: float = 8.0) -> dict:
    """<F> over d in [lo, hi] (trapezoid) and its standard error, the points independent (each
    gap is its own set of realisations). Returns ``F``, ``F_err``, ``range``, ``points``."""
    d, F, e = _sorted(d, F, F_err)
    w = trapezoid_weights(d, lo, hi)
    return {"F": float(w @ F), "F_err": float(math.sqrt(np.sum((w * e) ** 2))), "range": (lo, hi),
            "points": int(np.count_nonzero(w))}


def window_averages(d: np.ndarray, F: np.ndarray, F_err: np.ndarray, period: float = 1.0) -> dict:
    """One-period running averages <F>(c) over [c - period/2, c + period/2] at every grid point c
    whose window lies inside the grid. Returns ``d`` (centres), ``F``, ``cov`` and ``W`` (the
    weights: F_avg = W F; cov = W diag(F_err^2) W^T)."""
    d, F, e = _sorted(d, F, F_err)
    centres = [c for c in d if c - period / 2 >= d[0] - 1e-9 and c + period / 2 <= d[-1] + 1e-9]
    W = np.stack([trapezoid_weights(d, c - period / 2, c + period / 2) for c in centres])
    return {"d": np.asarray(centres), "F": W @ F, "cov": W @ np.diag(e**2) @ W.T, "W": W, "grid": d}


def averaged_power_fit(d: np.ndarray, F: np.ndarray, F_err: np.ndarray, d_min: float, d_max: float,
                       n: float | None = 2.0, period: float = 1.0) -> dict:
    """Fit A / d^n to the one-period window averages with centres in [d_min, d_max].

    The model is window-averaged exactly as the data (the same trapezoid weights applied to
    A / d_i^n on the grid), and the fit uses the averages' full covariance. ``n = 2``: the
    paper's F_r = F_2 / d^2, linear in A = F_2. ``n = None``: n free too (Gauss-Newton from
    n = 2 with scipy's least_squares on the whitened residuals; errors from the Jacobian).
    Returns ``A``, ``A_err``, ``n``, ``n_err`` (0 when fixed), ``cov``, ``chi2``, ``dof``, ``range``.
    """
    wa = window_averages(d, F, F_err, period)
    m = (wa["d"] >= d_min - 1e-9) & (wa["d"] <= d_max + 1e-9)
    if m.sum() < (2 if n is not None else 3):
        raise ValueError(f"averaged_power_fit: {int(m.sum())} windows in d = [{d_min}, {d_max}]")
    W, y, C, grid = wa["W"][m], wa["F"][m], wa["cov"][np.ix_(m, m)], wa["grid"]
    if n is not None:
        fit = weighted_lstsq((W @ grid ** (-float(n)))[:, None], y, cov=C)
        return {"A": float(fit["beta"][0]), "A_err": float(fit["err"][0]), "n": float(n), "n_err": 0.0,
                "cov": fit["cov"], "chi2": fit["chi2"], "dof": fit["dof"], "range": (d_min, d_max)}
    from scipy.optimize import least_squares

    Lc = np.linalg.cholesky(np.linalg.inv(C))  # whitening: r_w = Lc^T (y - model)

    def resid(p):
        return Lc.T @ (y - W @ (p[0] * grid ** (-p[1])))

    lin = averaged_power_fit(d, F, F_err, d_min, d_max, n=2.0, period=period)
    sol = least_squares(resid, x0=[lin["A"], 2.0], method="lm")
    J = sol.jac
    cov = np.linalg.inv(J.T @ J)
    chi2 = float(np.sum(sol.fun**2))
    return {"A": float(sol.x[0]), "A_err": float(math.sqrt(cov[0, 0])), "n": float(sol.x[1]),
            "n_err": float(math.sqrt(cov[1, 1])), "cov": cov, "chi2": chi2, "dof": int(m.sum() - 2),
            "range": (d_min, d_max)}


def anisotropy_fit(alpha: Sequence[float], F2: Sequence[float], F2_err: Sequence[float]) -> dict:
    """F_2(alpha) = B_2 cos^2(alpha) + B_0 (weighted; see :func:`warpgran.analysis.cos2_fit`)."""
    return cos2_fit(np.asarray(alpha), np.asarray(F2), np.asarray(F2_err))


def sign_verdict(value: float, err: float, name: str = "B_2", z_decisive: float = 3.0) -> str:
    """"B_2 > 0 at 4.1 standard errors", or "consistent with 0, |B_2| < X" (X = |value| + 2 err)."""
    z = value / err if err > 0 else math.inf
    if abs(z) >= z_decisive:
        return f"{name} {'>' if value > 0 else '<'} 0 at {abs(z):.1f} standard errors"
    return f"{name} consistent with 0 ({value:+.3g} +- {err:.2g}), |{name}| < {abs(value) + 2 * err:.2g}"


def condition_summary(curves: Mapping[float, Mapping[str, np.ndarray]], lo: float = 4.0, hi: float = 8.0,
                      fit_range: tuple[float, float] = (3.5, 9.5)) -> dict:
    """Every long-range number of one (phi, A0) from its curves {alpha: {"d", "F_r", "F_r_err"}}.

    Per alpha: the tail average over [lo, hi] and F_2 from :func:`averaged_power_fit` (n = 2) and
    the free power n; over alpha: B_2, B_0 from :func:`anisotropy_fit` of the F_2's, with the
    combined chi^2 (window fits plus the cos^2 fit) and dof, and the pooled free power.

    Where a window fit misses its data (chi^2 / dof > 1: F_r's tail is not exactly F_2 / d^2),
    its F_2 error is scaled by the Birge ratio sqrt(chi^2 / dof) in a second cos^2 fit, which gives
    ``B_2_err_scaled``, ``B_0_err_scaled`` and the ``verdict`` on B_2 (the conservative one; ``B_2_err``
    is the unscaled error). ``cos2_chi2`` / ``cos2_dof`` is that cos^2 fit's own chi^2 (three
    angles, one dof): large means F_2(alpha) is not B_2 cos^2 alpha + B_0 at all. With alpha = 0
    and pi/2 both present, ``along_minus_across`` is the model-free F_r_tail(0) - F_r_tail(pi/2),
    with its error from the two independent tail averages (> 0: the aligned pair is the more
    repulsed, or the less attracted). Units [m0 sigma_g / tau^2]; B's [m0 sigma_g^3 / tau^2].
    """
    alphas = sorted(curves)
    per_alpha, F2, F2e, F2s, chi2, dof = {}, [], [], [], 0.0, 0
    for a in alphas:
        c = curves[a]
        ta = tail_average(c["d"], c["F_r"], c["F_r_err"], lo, hi)
        f2 = averaged_power_fit(c["d"], c["F_r"], c["F_r_err"], *fit_range, n=2.0)
        fp = averaged_power_fit(c["d"], c["F_r"], c["F_r_err"], *fit_range, n=None)
        per_alpha[a] = {"F_r_tail": ta["F"], "F_r_tail_err": ta["F_err"], "F_2": f2["A"], "F_2_err": f2["A_err"],
                        "F_2_chi2": f2["chi2"], "F_2_dof": f2["dof"], "n_power": fp["n"], "n_power_err": fp["n_err"],
                        "F_r_by_d": np.stack([c["d"], c["F_r"], c["F_r_err"]], axis=1)}
        F2.append(f2["A"])
        F2e.append(f2["A_err"])
        F2s.append(f2["A_err"] * math.sqrt(max(1.0, f2["chi2"] / f2["dof"])) if f2["dof"] > 0 else f2["A_err"])
        chi2 += f2["chi2"]
        dof += f2["dof"]
    out = {"alpha": per_alpha}
    if len(alphas) >= 2:
        an = anisotropy_fit(alphas, F2, F2e)
        sc = anisotropy_fit(alphas, F2, F2s)
        out.update(B_2=an["B_2"], B_2_err=an["B_2_err"], B_0=an["B_0"], B_0_err=an["B_0_err"],
                   chi2=chi2 + an["chi2"], dof=dof + an["dof"], B_2_err_scaled=sc["B_2_err"],
                   B_0_err_scaled=sc["B_0_err"], cos2_chi2=an["chi2"], cos2_dof=an["dof"],
                   verdict=sign_verdict(an["B_2"], sc["B_2_err"]))
    along = [a for a in alphas if abs(a) < 1e-9]
    across = [a for a in alphas if abs(a - math.pi / 2) < 1e-9]
    if along and across:
        p0, p1 = per_alpha[along[0]], per_alpha[across[0]]
        out.update(along_minus_across=p0["F_r_tail"] - p1["F_r_tail"],
                   along_minus_across_err=math.hypot(p0["F_r_tail_err"], p1["F_r_tail_err"]))
    # one free power for the condition: the inverse-variance mean of the per-angle n
    ns = np.array([per_alpha[a]["n_power"] for a in alphas])
    ne = np.array([per_alpha[a]["n_power_err"] for a in alphas])
    w = 1.0 / ne**2
    out.update(n_power=float(np.sum(w * ns) / np.sum(w)), n_power_err=float(1.0 / math.sqrt(np.sum(w))))
    return out


def restrict(curves: Mapping[float, Mapping[str, np.ndarray]], alphas: Sequence[float],
             d: Sequence[float]) -> dict:
    """The curves {alpha: {"d", "F_r", "F_r_err", ...}} at the given angles and gaps only (1e-9
    tolerance on both; grid values are sums of 0.25 steps, exact in float64). A gap or angle the
    curves lack is an error naming it: a comparison must use the same points on both sides."""
    out = {}
    for a in alphas:
        ka = next((k for k in curves if abs(k - a) < 1e-9), None)
        if ka is None:
            raise ValueError(f"no curve at alpha = {a}")
        c = curves[ka]
        idx = []
        for x in d:
            i = np.flatnonzero(np.abs(np.asarray(c["d"]) - x) < 1e-9)
            if not len(i):
                raise ValueError(f"no point at d = {x} for alpha = {a}")
            idx.append(int(i[0]))
        out[ka] = {k: np.asarray(v)[idx] for k, v in c.items()}
    return out


def sensitivity_row(curves: Mapping[float, Mapping[str, np.ndarray]],
                    reference: Mapping[float, Mapping[str, np.ndarray]], lo: float = 4.0, hi: float = 8.0,
                    z_decisive: float = 3.0) -> dict:
    """One sensitivity row of issue 17 item 2: a run with one physics key changed against the
    reference run, at the same (alpha, d) points (the reference is :func:`restrict`-ed to them).

    Both sides go through :func:`condition_summary` with the same range. Per alpha: the tail
    averages over [lo, hi], their difference (row - reference) and its error (the two runs
    independent). Over alpha: ``B_2`` (from the F_2 fits of the angles present; with alpha = 0
    and pi/2 alone, F_2(0) - F_2(pi/2)) and the model-free ``along_minus_across``, each beside
    the reference's. ``sign`` is "holds" when the row's along-minus-across has the reference's
    sign at ``z_decisive`` standard errors or more, "flips" when it has the opposite sign at as
    many, else "undecided"; ``B_2_size_z`` and ``along_minus_across_size_z`` are (row - reference)
    / the error of that difference;
    ``chi2_points`` over ``points`` compares the two F_r(d) point by point. Units
    [m0 sigma_g / tau^2]; B's [m0 sigma_g^3 / tau^2].
    """
    alphas = sorted(curves)
    d = sorted({float(x) for c in curves.values() for x in c["d"]})
    fit_range = (d[0], d[-1])
    same_points = restrict(reference, alphas, d)
    mine = condition_summary(curves, lo, hi, fit_range=fit_range)
    ref = condition_summary(same_points, lo, hi, fit_range=fit_range)
    # point by point: sum over (alpha, d) of (F_r - F_r,ref)^2 / (err^2 + err_ref^2), chi^2 with
    # one dof per point when the change leaves F_r(d) as it was and both errors are honest
    mine_points = restrict(curves, alphas, d)  # both sorted by d, the same gaps
    chi2 = sum(float(np.sum((c["F_r"] - r["F_r"]) ** 2 / (c["F_r_err"] ** 2 + r["F_r_err"] ** 2)))
               for c, r in zip(mine_points.values(), same_points.values()))
    rows = []
    for a in alphas:
        p, q = mine["alpha"][a], ref["alpha"][min(ref["alpha"], key=lambda k: abs(k - a))]
        diff, err = p["F_r_tail"] - q["F_r_tail"], math.hypot(p["F_r_tail_err"], q["F_r_tail_err"])
        rows.append({"alpha": a, "F_r_tail": p["F_r_tail"], "F_r_tail_err": p["F_r_tail_err"],
                     "reference_F_r_tail": q["F_r_tail"], "reference_F_r_tail_err": q["F_r_tail_err"],
                     "difference": diff, "difference_err": err, "F_2": p["F_2"], "F_2_err": p["F_2_err"],
                     "reference_F_2": q["F_2"], "reference_F_2_err": q["F_2_err"]})
    out = {"alpha": rows, "range": (lo, hi), "d": d, "chi2_points": chi2, "points": len(alphas) * len(d)}
    for k in ("B_2", "along_minus_across"):
        if k in mine:
            v, e, rv, re_ = mine[k], mine[f"{k}_err"], ref[k], ref[f"{k}_err"]
            out.update({k: v, f"{k}_err": e, f"reference_{k}": rv, f"reference_{k}_err": re_,
                        f"{k}_size_z": (v - rv) / math.hypot(e, re_)})
    if "along_minus_across" in out:
        v, e, rv = out["along_minus_across"], out["along_minus_across_err"], out["reference_along_minus_across"]
        z = v / e if e > 0 else math.inf
        out["sign"] = ("holds" if abs(z) >= z_decisive and v * rv > 0 else
                       "flips" if abs(z) >= z_decisive else "undecided")
        out["sign_z"] = z
    return out


def _sorted(d, F, e):
    d, F, e = (np.asarray(a, dtype=np.float64) for a in (d, F, _checked_errors(e)))
    o = np.argsort(d)
    return d[o], F[o], e[o]


def _checked_errors(e):
    e = np.asarray(e, dtype=np.float64)
    if np.any(~np.isfinite(e)) or np.any(e <= 0):
        raise ValueError("force errors must be finite and positive (at least 2 realisations per gap)")
    return e
