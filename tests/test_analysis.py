"""Analysis on synthetic data with planted answers; every tolerance says where it comes from."""

import ast
import pathlib

import numpy as np
import pytest
from scipy.signal import lfilter

from warpgran.measure import analysis as an
from warpgran.measure import schema

L = 10.0


def polar_counts(r_xy_per_real, L, n_r, n_alpha):
    """Per-realisation (r, folded alpha) counts with the accumulator's binning."""
    out = np.zeros((len(r_xy_per_real), n_r + 1, n_alpha), dtype=np.int64)
    for g, r in enumerate(r_xy_per_real):
        rn = np.hypot(r[:, 0], r[:, 1])
        ir = np.minimum(np.floor(rn / (L / (2 * n_r))).astype(int), n_r)  # bin n_r: r >= L/2
        ia = np.clip(np.floor(np.arctan2(np.abs(r[:, 1]), np.abs(r[:, 0])) / (np.pi / 2) * n_alpha).astype(int),
                     0, n_alpha - 1)
        np.add.at(out[g], (ir, ia), 1)
    return out


def hist2d(r, L, nb):
    e = np.linspace(-L / 2, L / 2, nb + 1)
    return np.histogram2d(r[:, 0], r[:, 1], bins=[e, e])[0].astype(np.int64)


def test_analysis_never_imports_warp():
    # every module of the package: no warp, and relative imports only of its own modules or of
    # the warp-free result side (tests/test_architecture.py imports the package itself)
    pkg = pathlib.Path(an.__file__).parent
    own = {p.stem for p in pkg.glob("*.py")}
    for path in pkg.glob("*.py"):
        tree = ast.parse(path.read_text())
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not any("warp" == m.split(".")[0] for m in names), path.name
        rel = {(n.level, n.module) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level > 0}
        assert all((lvl == 1 and m in own) or (lvl == 2 and m in ("schema", "statistics")) for lvl, m in rel), \
            (path.name, rel)


# ------------------------------------------------------------------ landscape, folding, P(d), P_<, P_>


def test_folded_and_raw_landscape_agree():
    rng = np.random.default_rng(10)
    # an anisotropic density symmetric under x -> -x and y -> -y: Gaussian, wider along y
    r = rng.normal(scale=[1.0, 2.0], size=(200000, 2))
    r = r[np.all(np.abs(r) < L / 2, axis=1)]
    nb = 40
    raw = hist2d(r, L, nb)
    fold = an.fold_landscape(raw)
    # exact: folding the raw histogram = histogramming the folded samples (edges symmetric about 0)
    e = np.linspace(0, L / 2, nb // 2 + 1)
    np.testing.assert_array_equal(fold, np.histogram2d(np.abs(r[:, 0]), np.abs(r[:, 1]), bins=[e, e])[0])
    assert fold.sum() == raw.sum()
    # statistically: each raw quadrant agrees with the folded density (Poisson counts, chi^2 test)
    dens = an.landscape_density(raw, L)
    Pf = fold / (raw.sum() * 4 * dens["bin"] ** 2)
    q = dens["P"][nb // 2:, nb // 2:]
    n_q = raw[nb // 2:, nb // 2:]
    m = n_q > 20
    # Var(P_q - P_f) = P_q^2 / n_q (1 - 1/4) for a cell that contributes a quarter of the folded one
    z = (q[m] - Pf[m]) / (q[m] / np.sqrt(n_q[m]) * np.sqrt(0.75))
    assert abs(np.mean(z**2) - 1) < 5 * np.sqrt(2 / m.sum())


def test_landscape_density_normalised_and_minus_log():
    rng = np.random.default_rng(11)
    raw = hist2d(rng.uniform(-L / 2, L / 2, size=(5000, 2)), L, 20)
    d = an.landscape_density(raw, L)
    assert np.isclose(np.sum(d["P"]) * d["bin"] ** 2, 1.0, rtol=1e-12)
    raw[0, 0] = 0
    ml = an.minus_log(an.landscape_density(raw, L)["P"])
    assert np.isnan(ml[0, 0]) and np.all(np.isfinite(ml[1:, 1:]))


def test_isotropic_pair_gives_flat_radial_density_and_two_over_pi():
    rng = np.random.default_rng(12)
    R, n, n_r, n_a = 40, 3000, 10, 6
    samples = [rng.uniform(-L / 2, L / 2, size=(n, 2)) for _ in range(R)]
    pol = polar_counts(samples, L, n_r, n_a)
    rad = an.radial_density(pol, L)
    # normalisation: sum P * annulus area = fraction of samples with r < L/2 (= pi/4 for a uniform square)
    edges = np.linspace(0, L / 2, n_r + 1)
    frac = np.sum(rad["P"] * np.pi * np.diff(edges**2))
    assert pol.sum() == R * n
    assert np.isclose(frac, pol[:, :-1].sum() / (R * n), rtol=1e-12)
    # flat at 1/L^2; jackknife errors over 40 independent realisations; chi^2 within 5 sd of dof
    z = (rad["P"] - 1 / L**2) / rad["P_err"]
    assert np.sum(z**2) < n_r + 5 * np.sqrt(2 * n_r)
    ang = an.conditional_angular(pol, L, r_star=2.0)
    da = np.pi / 2 / n_a
    # each conditional density integrates to 1 over [0, pi/2] exactly, so isotropy means 2/pi
    assert np.isclose(ang["P_lt"].sum() * da, 1.0) and np.isclose(ang["P_gt"].sum() * da, 1.0)
    for k in ("P_lt", "P_gt"):
        z = (ang[k] - 2 / np.pi) / ang[k + "_err"]
        assert np.sum(z**2) < n_a + 5 * np.sqrt(2 * n_a)
    # P(d, alpha) of an isotropic density equals P(d) in expectation (also 1/L^2)
    pa = an.density_at_angle(pol, L, np.pi / 3)
    z = (pa["P"] - 1 / L**2) / pa["P_err"]
    assert np.sum(z**2) < n_r + 5 * np.sqrt(2 * n_r)


def test_inverse_distance_fit_recovers_planted_tail():
    rng = np.random.default_rng(13)
    d = np.arange(0.5, 12.0, 0.25)
    a_true, P_inf = 0.8, 1e-3
    rel = 0.01  # 1% relative error per bin, as a jackknife over many realisations would give
    P = P_inf * np.exp(-a_true / d) * (1 + rel * rng.normal(size=d.size))
    rad = {"d": d, "P": P, "P_err": rel * P}
    fit = an.inverse_distance_fit(rad, d_min=2.0)
    # planted values within 4 standard errors of the fit (errors from the planted noise)
    assert abs(fit["a"] - a_true) < 4 * fit["a_err"]
    assert abs(fit["P_inf"] - P_inf) < 4 * fit["P_inf_err"]
    assert fit["chi2"] < fit["dof"] + 5 * np.sqrt(2 * fit["dof"])
    m = d >= 2.0
    np.testing.assert_allclose(fit["minus_log_ratio"][m], a_true / d[m], atol=4 * rel + 4 * fit["P_inf_err"] / P_inf)


# ------------------------------------------------------------------ forces and their errors


def ar1(rng, shape, rho):
    """AR(1) series along the last axis, unit innovations, stationary start."""
    e = rng.normal(size=shape)
    e[..., 0] /= np.sqrt(1 - rho**2)
    return lfilter([1.0], [1.0, -rho], e, axis=-1)


def synthetic_pair_forces(series_r, series_t, blocks):
    R, T = series_r.shape
    pf = np.zeros((R, len(schema.PAIR_COLUMNS)))
    c = {k: i for i, k in enumerate(schema.PAIR_COLUMNS)}
    pf[:, c["count"]] = T
    pf[:, c["F_r"]] = series_r.sum(1)
    pf[:, c["F_t"]] = series_t.sum(1)
    pf[:, c["F_r2"]] = (series_r**2).sum(1)
    pf[:, c["F_t2"]] = (series_t**2).sum(1)
    blk = np.zeros((R, blocks, 3))
    blk[..., 0] = T // blocks
    blk[..., 1] = series_r.reshape(R, blocks, -1).sum(-1)
    blk[..., 2] = series_t.reshape(R, blocks, -1).sum(-1)
    return pf, blk


def test_realisation_and_block_errors_agree_on_correlated_data():
    rng = np.random.default_rng(14)
    R, T, rho, blocks = 64, 16000, 0.95, 16
    Fr = -0.5 + ar1(rng, (R, T), rho)
    Ft = 0.2 + ar1(rng, (R, T), rho)
    pf, blk = synthetic_pair_forces(Fr, Ft, blocks)
    st = an.pair_force_stats(pf, blk)
    # true standard error of the mean of AR(1): sqrt(var * tau_int / N), var = 1/(1-rho^2),
    # tau_int = (1+rho)/(1-rho) = 39 samples, much shorter than a block (1000 samples)
    true = np.sqrt(1 / (1 - rho**2) * (1 + rho) / (1 - rho) / (R * T))
    for k in ("F_r", "F_t"):
        er, eb = st[k + "_err_real"], st[k + "_err_block"]
        # relative scatter of an error estimate from n samples ~ 1/sqrt(2(n-1)): 9% for R = 64,
        # 2.2% for 1024 blocks; block bias ~ tau_int/block length ~ 4%: allow 3 sd of the worse one
        assert abs(er / true - 1) < 3 * 0.09
        assert abs(eb / true - 1) < 3 * 0.022 + 0.04
        assert abs(er / eb - 1) < 3 * 0.09
        # the naive error, blind to correlation, is sqrt(tau_int) ~ 6 times too small
        assert st[k + "_err_naive"] < 0.25 * eb
    assert abs(st["F_r"] + 0.5) < 4 * st["F_r_err"] and abs(st["F_t"] - 0.2) < 4 * st["F_t_err"]


def test_force_curves_group_and_sort_records():
    rng = np.random.default_rng(15)
    recs = []
    for alpha in (0.0, np.pi / 2):
        for d in (3.0, 1.0, 2.0):
            pf, blk = synthetic_pair_forces(-d + rng.normal(size=(4, 64)), alpha + rng.normal(size=(4, 64)), 4)
            recs.append({"d": d, "alpha": alpha, "A0": 1.5, "phi": 0.75, "pair_forces": pf, "pair_force_blocks": blk})
    curves = an.force_curves(recs)
    assert set(curves) == {(1.5, 0.75, 0.0), (1.5, 0.75, np.pi / 2)}
    c = curves[(1.5, 0.75, 0.0)]
    np.testing.assert_array_equal(c["d"], [1.0, 2.0, 3.0])
    assert np.all(np.abs(c["F_r"] + c["d"]) < 4 * c["F_r_err"])


# ------------------------------------------------------------------ long range fits


def test_inverse_square_and_cos2_fits_recover_planted_values():
    rng = np.random.default_rng(16)
    d = np.arange(0.0, 8.01, 0.25)
    alphas = np.linspace(0, np.pi / 2, 7)
    B2, B0, sig = -3.0, -0.4, 0.02
    F2s, F2e = [], []
    for a in alphas:
        F2 = B2 * np.cos(a) ** 2 + B0
        F = np.where(d > 0, F2 / np.maximum(d, 1e-9) ** 2, 0.0) + sig * rng.normal(size=d.size)
        fit = an.inverse_square_fit(d, F, np.full(d.size, sig), d_min=2.0)
        x = 1 / d[d >= 2.0] ** 2
        # the fit's error is the weighted least-squares one for the planted sigma
        assert np.isclose(fit["F_2_err"], sig / np.sqrt(np.sum(x * x)), rtol=1e-12)
        assert abs(fit["F_2"] - F2) < 4 * fit["F_2_err"]
        F2s.append(fit["F_2"])
        F2e.append(fit["F_2_err"])
    c = an.cos2_fit(alphas, F2s, F2e)
    assert abs(c["B_2"] - B2) < 4 * c["B_2_err"] and abs(c["B_0"] - B0) < 4 * c["B_0_err"]


def test_threshold_linear_fit_recovers_planted_threshold():
    rng = np.random.default_rng(17)
    A0 = np.linspace(0.25, 2.0, 15)
    F, B0, A0c, sig = -2.0, 0.3, 0.6, 0.02
    B2 = F * (B0 + np.maximum(0.0, A0 - A0c)) + sig * rng.normal(size=A0.size)
    fit = an.threshold_linear_fit(A0, B2, np.full(A0.size, sig), grid=np.linspace(0.25, 1.8, 1551))
    assert abs(fit["A0c"] - A0c) < 4 * fit["A0c_err"] + 1e-3  # 1e-3: grid spacing
    assert abs(fit["F"] - F) < 4 * fit["F_err"]
    assert abs(fit["B_0"] - B0) < 4 * fit["B_0_err"]
    q, qe = an.ratio_error(fit["F"], fit["F_err"], 0.03, 0.0003)
    assert np.isclose(q, fit["F"] / 0.03) and qe > 0


# ------------------------------------------------------------------ formation energy, T_eff


def test_formation_energy_of_inverse_square_force():
    d = np.arange(1.0, 8.01, 0.1)
    F2 = -2.0
    F = F2 / d**2
    err = np.full(d.size, 1e-3)
    U = an.formation_energy(d, F, err, tail_d_min=3.0)
    # exact U = F2 / d; trapezoid error <= (h^2/12) integral |F''| = (h^2/12) |F'(d)| = h^2 |F2| / (6 d^3)
    bound = 0.1**2 * abs(F2) / (6 * d**3)
    assert np.all(np.abs(U["U"] - F2 / d) <= bound + 1e-12)
    assert np.isclose(U["F_2"], F2)
    # the propagated covariance matches the scatter of U over noisy replicas (400 replicas: 3.5%
    # relative precision of a standard deviation, 4 sd allowed)
    rng = np.random.default_rng(18)
    reps = np.array([an.formation_energy(d, F + err * rng.normal(size=d.size), err, 3.0)["U"] for _ in range(400)])
    np.testing.assert_allclose(reps.std(axis=0, ddof=1), U["U_err"], rtol=4 * 0.035)


def test_angle_average_is_two_over_pi_integral():
    alpha = np.linspace(0, np.pi / 2, 7)
    F = np.outer(np.cos(alpha) ** 2, np.ones(3)) * 4.0
    m, e = an.angle_average(alpha, F, np.full_like(F, 0.1))
    # (2/pi) int_0^{pi/2} 4 cos^2 = 2; the trapezoid rule is exact here (cos 2a is odd about pi/4)
    np.testing.assert_allclose(m, 2.0, rtol=1e-12)
    assert np.all(e < 0.1)


def test_effective_temperature_recovers_planted_temperature():
    rng = np.random.default_rng(19)
    d = np.arange(0.2, 6.0, 0.2)
    lnP_true = -6.0 + 1.2 / d + 0.3 * np.cos(2 * np.pi * d)
    kT, U0 = 0.42, 0.15
    sU, sP = 0.005, 0.01
    U = -kT * lnP_true + U0 + sU * rng.normal(size=d.size)
    lnP = lnP_true + sP * rng.normal(size=d.size)
    fit = an.effective_temperature(U, np.full(d.size, sU), lnP, np.full(d.size, sP))
    # errors in both variables enter through the effective variance; 4 sd
    assert abs(fit["kT"] - kT) < 4 * fit["kT_err"]
    assert abs(fit["U0"] - U0) < 4 * fit["U0_err"]
    assert fit["chi2"] < fit["dof"] + 5 * np.sqrt(2 * fit["dof"])


def test_effective_temperature_table_end_to_end():
    """Forces from a planted potential U(d) and free-pair samples drawn from exp(-U/kT)."""
    rng = np.random.default_rng(20)
    kT, L_, diam = 0.5, 20.0, 1.5
    d_grid = np.arange(0.0, 8.01, 0.25)

    def U_of(d, alpha):
        return -1.0 * (1 + np.cos(alpha) ** 2) / (d + 1.0)

    def F_of(d, alpha):  # F_r = -dU/dd
        return -1.0 * (1 + np.cos(alpha) ** 2) / (d + 1.0) ** 2

    alphas = [0.0, np.pi / 4, np.pi / 2]
    curves = {(1.5, 0.75, a): {"d": d_grid, "F_r": F_of(d_grid, a), "F_r_err": np.full(d_grid.size, 1e-3),
                               "F_t": 0 * d_grid, "F_t_err": 0 * d_grid + 1e-3} for a in alphas}
    # rejection-sample r uniform in the disc r < L/2 with weight exp(-U/kT) outside contact
    R, n = 32, 40000
    n_r, n_a = 100, 18
    polar = np.zeros((R, n_r + 1, n_a), dtype=np.int64)
    for g in range(R):
        p = rng.uniform(-L_ / 2, L_ / 2, size=(4 * n, 2))
        r = np.hypot(p[:, 0], p[:, 1])
        a = np.arctan2(np.abs(p[:, 1]), np.abs(p[:, 0]))
        w = np.where(r > diam, np.exp(-U_of(np.maximum(r - diam, 0.0), a) / kT), 0.0)
        keep = rng.uniform(size=w.size) < w / np.exp(2.0 / kT)
        polar[g] = polar_counts([p[keep][:n]], L_, n_r, n_a)[0]
    rows = an.effective_temperature_table(curves, {(1.5, 0.75): {"pair_polar": polar, "L": L_}},
                                          tail_d_min=5.0, d_fit=(0.5, 6.0))
    assert len(rows) == len(alphas) + 1 and rows[-1]["alpha"] is None
    for row in rows[:-1]:
        # the force's U is exact up to the tail model (fit of 1/d^2 to 1/(d+1)^2 beyond d = 5) and the
        # trapezoid rule; the free-pair density is exp(-U/kT) within the angle bin: kT within
        # 4 fit errors plus the systematic of the tail model, about 10% here
        assert abs(row["kT"] - kT) < 4 * row["kT_err"] + 0.1 * kT, row


# ------------------------------------------------------------------ profiles


def test_profile_strip_and_surface_distance():
    rng = np.random.default_rng(21)
    R, ns, nu = 8, 50, 5
    Lb = 10.0
    cell = Lb / ns
    grains = rng.poisson(3.0, size=(R, ns, nu)).astype(float) + 1
    e_true = 2.0 + np.linspace(-1, 1, ns)
    prof = np.zeros((R, ns, nu, 4))
    prof[..., 0] = grains
    prof[..., 1] = grains * np.pi / 4
    prof[..., 2] = grains * e_true[None, :, None]
    prof[..., 3] = grains * 0.5 * e_true[None, :, None]
    samples = np.full(R, 10.0)
    st = an.profile_strip(prof, samples, Lb)
    np.testing.assert_allclose(st["e_k"], e_true, rtol=1e-12)
    np.testing.assert_allclose(st["t_k"], 0.5 * e_true, rtol=1e-12)
    np.testing.assert_allclose(st["phi"], grains.sum(axis=(0, 2)) * np.pi / 4 / (samples.sum() * cell * nu * cell))
    np.testing.assert_allclose(st["s"][[0, -1]], [-Lb / 2 + cell / 2, Lb / 2 - cell / 2])
    # surface distances: pair of gap 2 (centres at -/+1.75), single at 0
    s = np.array([-4.0, -2.6, -1.0, 0.0, 0.9, 1.75, 2.5, 3.0])
    h = an.surface_distance(s, 2.0)
    np.testing.assert_allclose(h, [1.5, 0.1, -2.0, -1.0, -0.1, np.nan, 0.0, 0.5])
    np.testing.assert_allclose(an.surface_distance(np.array([-2.0, 0.5, 1.0]), None), [1.25, np.nan, 0.25])


def test_additivity_of_single_inclusion_profiles():
    s = -8 + 0.1 * (np.arange(160) + 0.5)
    A, lam, d = 0.3, 0.8, 2.0
    h1 = an.surface_distance(s, None)
    single = {"h": h1, "delta_t_k": A * np.exp(-h1 / lam), "delta_t_k_err": np.full(s.size, 0.01)}
    h = np.linspace(-1.8, -0.2, 9)
    v, e = an.additivity(single, "delta_t_k", d, h)
    expect = A * np.exp(h / lam) + A * np.exp(-(d + h) / lam)
    # linear interpolation on a 0.1 grid: error <= (0.1^2/8) max|f''| = 0.01/8 * A/lam^2 per term
    np.testing.assert_allclose(v, expect, atol=2 * 0.01 / 8 * A / lam**2)
    np.testing.assert_allclose(e, np.sqrt(2) * 0.01 / np.sqrt(2), rtol=1e-9)  # two sides averaged, two terms


# ------------------------------------------------------------------ bed: energies, jumps, MSD


def moments_of(samples_per_real):
    out = np.zeros((len(samples_per_real), 9))
    for g, D in enumerate(samples_per_real):
        out[g, 0] = len(D)
        for j in range(4):
            out[g, 1 + j] = np.sum(D[:, 0] ** (j + 1))
            out[g, 5 + j] = np.sum(D[:, 1] ** (j + 1))
    return out


def test_jump_kurtosis_gaussian_and_laplace():
    rng = np.random.default_rng(22)
    gauss = moments_of([rng.normal(scale=[0.3, 0.2], size=(5000, 2)) for _ in range(20)])
    lap = moments_of([rng.laplace(scale=0.2, size=(5000, 2)) for _ in range(20)])
    g, l = an.jump_statistics(gauss), an.jump_statistics(lap)
    for ax in "xy":
        # excess kurtosis 0 (Gaussian) and 3 (Laplace) within 4 jackknife errors over 20 realisations
        assert abs(g["kurtosis_" + ax]) < 4 * g["kurtosis_" + ax + "_err"]
        assert abs(l["kurtosis_" + ax] - 3.0) < 4 * l["kurtosis_" + ax + "_err"]
    assert abs(g["var_x"] - 0.09) < 4 * g["var_x_err"]


def test_jump_distribution_normalised():
    rng = np.random.default_rng(23)
    D = rng.normal(scale=0.3, size=(20000, 2))
    geo = schema.jump_geometry(2.0, 0.05)
    e = np.linspace(-geo["J"], geo["J"], geo["nbin"] + 1)
    hxy = np.stack([np.histogram(D[:, k], bins=e)[0] for k in range(2)])
    ha = np.histogram(np.linalg.norm(D, axis=1), bins=geo["nbin"] // 2, range=(0, geo["J"]))[0]
    jd = an.jump_distribution(hxy, ha, 0.05)
    np.testing.assert_allclose(jd["P_xy"].sum(axis=1) * 0.05, 1.0)
    assert np.isclose(jd["P_abs"].sum() * 0.05, 1.0)
    # the Gaussian density at 0 is 1/sqrt(2 pi 0.09); Poisson error of the central bins
    c = np.abs(jd["centres"]) < 0.06
    assert np.all(np.abs(jd["P_xy"][0, c] - 1 / np.sqrt(2 * np.pi * 0.09)) < 4 * jd["P_xy_err"][0, c] + 0.05 * 0.05 / 0.09)


def test_msd_exponent_recovers_planted_power():
    rng = np.random.default_rng(24)
    lags = schema.msd_lags(1000, 512).astype(float)
    D0, beta = 0.3, 0.7
    R = 16
    msd = np.zeros((R, lags.size, 3))
    msd[:, :, 0] = lags
    msd[:, :, 1] = 100.0
    truth = D0 * lags**beta
    msd[:, :, 2] = 100.0 * truth * (1 + 0.05 * rng.normal(size=(R, lags.size)))
    cur = an.msd_curve(msd)
    fit = an.msd_exponent(cur)
    assert abs(fit["beta"] - beta) < 4 * fit["beta_err"]
    assert abs(fit["D"] / D0 - 1) < 0.05


def test_bed_energy_stats():
    rng = np.random.default_rng(25)
    R, n = 16, 100
    ek = 3.0 + 0.1 * rng.normal(size=(R, n))
    tk = 1.0 + 0.1 * rng.normal(size=(R, n))
    be = np.stack([np.full(R, n), ek.sum(1), tk.sum(1), (ek**2).sum(1), (tk**2).sum(1)], axis=1)
    st = an.bed_energy_stats(be)
    assert abs(st["e_k"] - 3.0) < 4 * st["e_k_err"] and abs(st["e_k_minus_t_k"] - 2.0) < 4 * st["e_k_minus_t_k_err"]
    # 1600 independent samples of sd 0.1: error 0.0025, estimated from 16 realisations (18% scatter)
    assert abs(st["e_k_err"] / 0.0025 - 1) < 3 * 0.18


def test_bed_relaxation_bins_by_cycle_and_errs_across_realisations():
    # exact: realisation r has t_k = 1 + 0.01 r + 0.001 cycle, sampled every
    # 10 cycles of 100 steps; point 0 unwritten (step 0), as the engine leaves it
    R, S, spc = 4, 11, 100
    cyc = np.arange(S) * 10.0
    tk = 1.0 + 0.01 * np.arange(R)[:, None] + 0.001 * cyc[None, :]
    series = np.stack([np.broadcast_to(cyc * spc, (R, S)), tk + 2.0, tk], axis=-1)
    rows = an.bed_relaxation(series, spc, [0, 50, 100])
    assert [(r["cycles_from"], r["cycles_to"], r["realisations"]) for r in rows] == [(0, 50, R), (50, 100, R)]
    # bin (0, 50] holds cycles 10..50 (mean 30), bin (50, 100] cycles 60..100 (mean 80)
    per = 1.0 + 0.01 * np.arange(R)
    for row, c in zip(rows, (30.0, 80.0)):
        assert row["t_k"] == pytest.approx(per.mean() + 0.001 * c, rel=1e-12)
        assert row["t_k_err"] == pytest.approx(per.std(ddof=1) / 2.0, rel=1e-9)  # sqrt(R) = 2
    # the unwritten point (step 0, cycle 0) is skipped even in a bin that reaches below cycle 0
    assert an.bed_relaxation(series, spc, [-10, 50]) == [dict(rows[0], cycles_from=-10.0)]
    # a bin no realisation reaches, or only one, is left out; bad edges are refused
    assert len(an.bed_relaxation(series, spc, [100, 200])) == 0
    assert len(an.bed_relaxation([series[:1]], spc, [0, 50])) == 0
    # two runs of other lengths pool by realisation: a 6-point run of 2 more realisations
    # (t_k = 2 and 4, no drift) adds two per-realisation means to bin (0, 50] and none to (50, 100]
    short = np.stack([np.broadcast_to(cyc[:6] * spc, (2, 6)), np.zeros((2, 6)), np.array([[2.0] * 6, [4.0] * 6])], -1)
    pooled = an.bed_relaxation([series, short], spc, [0, 50, 100])
    means = np.concatenate([per + 0.001 * 30.0, [2.0, 4.0]])
    assert pooled[0]["realisations"] == R + 2 and pooled[1] == rows[1]
    assert pooled[0]["t_k"] == pytest.approx(means.mean(), rel=1e-12)
    assert pooled[0]["t_k_err"] == pytest.approx(means.std(ddof=1) / np.sqrt(R + 2), rel=1e-9)
    with pytest.raises(ValueError, match="edges"):
        an.bed_relaxation(series, spc, [50, 50])


def test_bed_by_phase_groups_the_sampled_tray_phases():
    # exact: samples every 250 steps of a 1000-step cycle, so phases 0, 1/4, 1/2, 3/4; realisation r
    # has t_k = 1 + 0.1 r at every phase and e_k - t_k = phase index (the tray's share); the first
    # cycle is excluded by after_cycles = 1
    R, S, spc = 3, 17, 1000
    steps = np.arange(S) * 250.0
    phase_index = (steps % spc) / 250.0
    tk = np.broadcast_to(1.0 + 0.1 * np.arange(R)[:, None], (R, S))
    series = np.stack([np.broadcast_to(steps, (R, S)), tk + phase_index, tk], axis=-1)
    rows = an.bed_by_phase(series, spc, after_cycles=1.0)
    assert [r["phase"] for r in rows] == [0.0, 0.25, 0.5, 0.75] and all(r["realisations"] == R for r in rows)
    for r, q in zip(rows, range(4)):
        assert r["t_k"] == pytest.approx(1.1, rel=1e-12) and r["t_k_err"] == pytest.approx(0.1 / np.sqrt(R), rel=1e-9)
        assert r["e_k_minus_t_k"] == pytest.approx(q, abs=1e-12) and r["e_k_minus_t_k_err"] < 1e-12


def test_contact_density_counts_the_contact_annulus_only():
    L, diameter = 32.0, 1.5
    geo = schema.landscape_geometry(L, 0.05)
    pol = np.zeros((2, geo["n_r"] + 1, 6), dtype=np.int64)
    edges = 0.05 * np.arange(geo["n_r"] + 1)
    k = int(round(1.45 / 0.05))  # the bin [1.45, 1.5): inside d in [-0.1, 0.1)
    pol[0, k, 2] = 5
    pol[0, k - 2, 0] = 7  # [1.35, 1.4): d < -0.1, outside
    pol[0, k + 3, 5] = 7  # [1.6, 1.65): d >= 0.1, outside
    pol[0, -1, 0] = 5  # r >= L/2: counts toward the samples only
    pol[1, 100, 3] = 10  # far apart: density 0 at contact
    area = np.pi * (1.6 ** 2 - 1.4 ** 2)
    assert edges[k] == pytest.approx(1.45)
    np.testing.assert_allclose(an.contact_density(pol, L, diameter), [5 / (24 * area), 0.0], rtol=1e-12)


def test_contact_density_refuses_an_empty_annulus_and_marks_empty_realisations():
    L = 32.0
    geo = schema.landscape_geometry(L, 0.05)
    pol = np.zeros((2, geo["n_r"] + 1, 6), dtype=np.int64)
    pol[0, 29, 0] = 3
    with pytest.raises(ValueError, match="half_width"):
        an.contact_density(pol, L, 1.5, half_width=0.0)
    p0 = an.contact_density(pol, L, 1.5)
    assert p0[0] > 0 and np.isnan(p0[1])  # realisation 1 has no samples: NaN, not 0/0 warnings


def test_coarsen_landscape_keeps_counts_and_display_factor_is_smallest():
    rng = np.random.default_rng(3)
    h = rng.integers(0, 5, size=(12, 12))
    c = an.coarsen_landscape(h, 3)
    assert c.shape == (4, 4) and c.sum() == h.sum() and c[1, 2] == h[3:6, 6:9].sum()
    with pytest.raises(ValueError, match="does not divide"):
        an.coarsen_landscape(h, 5)
    # mean count per raw cell 2 (exactly): factor 1 meets 2, factor 2 (36 cells) meets 8, and an
    # odd cell count (factor 4: 3 x 3) is skipped when folding needs an even one
    flat = np.full((12, 12), 2)
    assert an.display_factor(flat, 2.0) == 1
    assert an.display_factor(flat, 8.0) == 2
    assert an.display_factor(flat, 9.0) == 3  # 4 x 4 cells of 18
    assert an.display_factor(flat, 20.0) == 6  # 4: 3 x 3 cells, odd, skipped; 6: 2 x 2 of 72
    assert an.display_factor(flat, 20.0, even=False) == 4


def test_density_at_angle_windows_are_centred_on_the_paper_angles():
    # the density rows of Table I and Fig. 8 are at alpha = 0, pi/8, pi/4, 3 pi/8, pi/2: each
    # window must be centred on its angle (pi/4 with an even bin count fell in [45, 50) degrees)
    import math

    L = 32.0
    for n_a in (18, 16, 9):
        pol = np.ones((2, 11, n_a), dtype=np.int64)
        edges = np.linspace(0.0, np.pi / 2, n_a + 1)
        for alpha in (0.0, np.pi / 8, np.pi / 4, 3 * np.pi / 8, np.pi / 2, -np.pi / 4, 3 * np.pi / 4):
            lo, hi = an.density_at_angle(pol, L, alpha)["alpha_bin"]
            folded = min(abs(alpha) % np.pi, np.pi - abs(alpha) % np.pi)
            if folded in (0.0, np.pi / 2):  # an end bin stands for the sector mirrored about the axis
                assert (lo == 0.0 and hi == edges[1]) or (hi == np.pi / 2 and lo == edges[-2])
                continue
            centre = 0.5 * (lo + hi)
            w = edges[1] - edges[0]
            # exactly centred where alpha is a bin centre or an edge; otherwise within half a bin
            on_grid = min(abs(folded / w - round(folded / w)), abs(folded / w - 0.5 - math.floor(folded / w))) < 1e-9
            assert abs(centre - folded) < (1e-12 if on_grid else 0.5 * w), (n_a, alpha, lo, hi)
    # a uniform histogram gives the same density in a two-bin window as in one bin
    pol = np.ones((2, 11, 18), dtype=np.int64)
    one = an.density_at_angle(pol, L, np.pi / 8 + np.pi / 72)["P"]  # 25 deg: an edge, window [20, 30) deg
    two = an.density_at_angle(pol, L, np.pi / 4)["P"]
    assert np.allclose(one, two, rtol=1e-12)
