"""Long-range analysis: period averages and window-averaged fits recover planted tails."""

import numpy as np
import pytest

from warpgran.measure.analysis import long_range as lr

D = np.arange(3.0, 10.0001, 0.25)  # the campaign's grid


def _planted(F2, n=2.0, osc=3.0, rel=0.0, seed=0):
    # a tail F2/d^n plus the grain-layering oscillation, period 1, decaying as 1/d
    F = F2 / D**n + osc * np.sin(2 * np.pi * D + 0.3) / D
    rng = np.random.default_rng(seed)
    err = np.full_like(D, 0.05)
    return F + err * rng.normal(size=D.size) * rel, err


def test_trapezoid_average_over_whole_periods_removes_the_oscillation():
    # sin(2 pi d + c) sampled 4 times a period averages to 0 over whole periods exactly (the
    # trapezoid rule is exact for trigonometric polynomials of degree < samples per period)
    d = D
    w = lr.trapezoid_weights(d, 4.0, 8.0)
    assert np.isclose(w.sum(), 1.0, rtol=1e-14) and np.count_nonzero(w) == 17
    assert abs(w @ np.sin(2 * np.pi * d + 0.3)) < 1e-14
    with pytest.raises(ValueError, match="both ends"):
        lr.trapezoid_weights(d, 4.1, 8.0)


def test_window_averaged_inverse_square_fit_recovers_F2_despite_the_oscillation():
    F, e = _planted(F2=-6.0, osc=0.0)
    fit = lr.averaged_power_fit(D, F, e, 3.5, 9.5, n=2.0)
    assert abs(fit["A"] + 6.0) < 1e-10 and fit["chi2"] < 1e-16  # noiseless, exact model
    # with the oscillation: the window averages damp it (a 1/d-decaying sine is not exactly
    # periodic, so a residual of order osc/d^3 stays); planted noise 0.05 per point
    F, e = _planted(F2=-6.0, osc=3.0, rel=1.0, seed=3)
    fit = lr.averaged_power_fit(D, F, e, 3.5, 9.5, n=2.0)
    assert abs(fit["A"] + 6.0) < 4 * fit["A_err"] + 0.05 * 6.0, fit
    raw = np.polyfit(1 / D**2, F, 1)  # the unaveraged fit the issue criticises, for contrast
    assert abs(raw[0] + 6.0) > abs(fit["A"] + 6.0)


def test_free_power_recovers_the_planted_exponent():
    F, e = _planted(F2=-8.0, n=1.5, osc=0.0, rel=1.0, seed=5)
    fit = lr.averaged_power_fit(D, F, e, 3.5, 9.5, n=None)
    # planted noise 0.05 per point: n within 4 standard errors of 1.5, chi^2 near its dof
    assert abs(fit["n"] - 1.5) < 4 * fit["n_err"] and fit["n_err"] < 0.5
    assert fit["chi2"] < fit["dof"] + 5 * np.sqrt(2 * fit["dof"])


def test_condition_summary_recovers_B2_and_B0_and_states_the_sign():
    curves = {}
    B2, B0 = -4.0, 1.0
    for k, a in enumerate((0.0, np.pi / 4, np.pi / 2)):
        F, e = _planted(F2=B2 * np.cos(a) ** 2 + B0, osc=2.0, rel=1.0, seed=10 + k)
        curves[a] = {"d": D, "F_r": F, "F_r_err": e}
    s = lr.condition_summary(curves)
    assert abs(s["B_2"] - B2) < 4 * s["B_2_err"] + 0.05 * abs(B2)
    assert abs(s["B_0"] - B0) < 4 * s["B_0_err"] + 0.05 * abs(B2)
    assert s["verdict"].startswith("B_2 < 0 at")
    ta = s["alpha"][0.0]
    assert ta["F_r_by_d"].shape == (D.size, 3)
    # the tail average of (B2 + B0)/d^2 over [4, 8] is (B2 + B0)/32 (the mean of 1/d^2 is 1/32);
    # besides the noise, 0.01 allows for the planted 2 sin(2 pi d)/d, which is not periodic: its
    # average over [4, 8] is of order 2 (1/4 - 1/8) / (2 pi 4) = 0.01
    assert abs(ta["F_r_tail"] - (B2 + B0) / 32) < 4 * ta["F_r_tail_err"] + 0.01
    assert lr.sign_verdict(0.01, 0.1).startswith("B_2 consistent with 0")
    # the Birge scaling only widens: by sqrt(chi^2/dof) of the window fits where that exceeds 1
    widest = max(np.sqrt(max(1.0, p["F_2_chi2"] / p["F_2_dof"])) for p in s["alpha"].values())
    assert s["B_2_err"] <= s["B_2_err_scaled"] <= widest * s["B_2_err"] * (1 + 1e-12)
    assert s["cos2_dof"] == 1 and s["cos2_chi2"] >= 0
    # along minus across: the planted B2 / 32 (the tail averages' difference, as above)
    d0 = s["alpha"][0.0]["F_r_tail"] - s["alpha"][np.pi / 2]["F_r_tail"]
    assert s["along_minus_across"] == d0 and abs(d0 - B2 / 32) < 4 * s["along_minus_across_err"] + 0.02


def test_a_window_fit_that_misses_scales_the_B_errors():
    # a tail of d^-1 fitted as F_2 / d^2, with errors far below the miss: chi^2 / dof >> 1, so the
    # scaled errors exceed the unscaled ones by about sqrt(chi^2 / dof)
    curves = {}
    for k, a in enumerate((0.0, np.pi / 4, np.pi / 2)):
        F, e = _planted(F2=-4.0 * np.cos(a) ** 2 - 3.0, n=1.0, osc=0.0, rel=1.0, seed=20 + k)
        curves[a] = {"d": D, "F_r": F, "F_r_err": e}
    s = lr.condition_summary(curves)
    birge = [np.sqrt(p["F_2_chi2"] / p["F_2_dof"]) for p in s["alpha"].values()]
    assert min(birge) > 3 and s["B_2_err_scaled"] > 3 * s["B_2_err"]


def _two_angle_curves(sign, err, seed):
    # constant tails +sign (alpha = 0) and -sign (pi/2) on the sensitivity grid d in [4, 8]
    d = np.arange(4.0, 8.0001, 0.25)
    rng = np.random.default_rng(seed)
    out = {}
    for a, F in ((0.0, sign), (np.pi / 2, -sign)):
        e = np.full_like(d, err)
        out[a] = {"d": d, "F_r": F + e * rng.normal(size=d.size), "F_r_err": e}
    return out


def test_sensitivity_row_against_its_reference_at_the_same_points():
    # the reference on the campaign's wider grid (d 3..10, three angles); the row at its own points
    ref = {}
    for k, a in enumerate((0.0, np.pi / 4, np.pi / 2)):
        F = np.full_like(D, np.cos(2 * a))  # +1, 0, -1: along minus across = 2
        ref[a] = {"d": D, "F_r": F, "F_r_err": np.full_like(D, 0.01)}
    same = lr.sensitivity_row(_two_angle_curves(1.0, 0.01, 1), ref)
    # 17 points of noise 0.01 in each tail average (the trapezoid weights' root sum of squares is
    # 0.25, so an error of 0.0025): along minus across near 2 at hundreds of standard errors,
    # within 4 of the reference
    assert same["sign"] == "holds" and same["sign_z"] > 100
    assert abs(same["along_minus_across_size_z"]) < 4 and [r["alpha"] for r in same["alpha"]] == [0.0, np.pi / 2]
    r0 = same["alpha"][0]
    assert r0["reference_F_r_tail"] == lr.tail_average(D[4:21], ref[0.0]["F_r"][4:21], ref[0.0]["F_r_err"][4:21])["F"]
    assert r0["difference"] == r0["F_r_tail"] - r0["reference_F_r_tail"]
    assert "B_2" in same and abs(same["B_2"] - same["reference_B_2"]) < 4 * np.hypot(same["B_2_err"],
                                                                                   same["reference_B_2_err"])
    # point by point: the row's noise 0.01 against the reference's exact curve, errors 0.01 each,
    # so each term is (0.01 Z)^2 / 2e-4 = Z^2 / 2: about 17 for 34 points
    assert same["points"] == 34 and 3 < same["chi2_points"] < 40
    flipped = lr.sensitivity_row(_two_angle_curves(-1.0, 0.01, 2), ref)
    assert flipped["sign"] == "flips" and flipped["chi2_points"] > 1e4  # (2 / 0.014)^2 a point
    # errors of 3 per point: along minus across 2 +- about 1, not decided at 3 standard errors
    assert lr.sensitivity_row(_two_angle_curves(1.0, 3.0, 3), ref)["sign"] == "undecided"
    short = {a: {k: v[:-4] for k, v in c.items()} for a, c in ref.items()}  # reference ends at d = 9
    assert lr.restrict(short, [0.0], [4.0, 9.0])[0.0]["d"].tolist() == [4.0, 9.0]
    with pytest.raises(ValueError, match="no point at d = 9.5"):
        lr.restrict(short, [0.0], [4.0, 9.5])
    with pytest.raises(ValueError, match="no curve at alpha"):
        lr.restrict(ref, [0.3], [4.0])
