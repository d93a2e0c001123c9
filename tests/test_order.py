"""Order among intruders (warpgran.measure.analysis.order) against closed forms: an ideal gas,
perfect lattices, planted bands and planted chains."""

import math

import numpy as np
import pytest

from warpgran.measure.analysis.order import (axis_spectrum, band_order, band_series, band_spacing,
                                             cluster_alignment, cluster_series, contact_clusters, growth,
                                             pair_correlation, size_distribution, spanning, structure_factor)

L = 24.0


def _square_lattice(m: int, L: float = L) -> np.ndarray:
    a = L / m
    g = (np.arange(m) + 0.25) * a
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def test_ideal_gas_structure_factor_is_one():
    # N uniform points: <S(k)> = 1 at every reciprocal k != 0 and Var S = 1 - 1/N (the fourth
    # moment of rho_k is 2 N^2 - N), so the mean over F frames has standard error sqrt((1 - 1/N)/F)
    rng = np.random.default_rng(1)
    F, N = 4000, 50
    n, S = structure_factor(rng.uniform(0, L, (F, N, 2)), L, n_max=3)
    mean = S.mean(axis=0)
    se = math.sqrt((1 - 1 / N) / F)
    c = len(n) // 2
    assert mean[c, c] == pytest.approx(N)  # k = 0
    off = np.delete(mean.ravel(), c * len(n) + c)
    # 48 k-vectors at 4.5 standard errors: a false alarm once in ~3000 runs of this test
    assert np.all(np.abs(off - 1.0) < 4.5 * se), (off.min(), off.max(), se)
    # and no band order on average: B is odd under x <-> y, which leaves the gas unchanged
    B = band_order(rng.uniform(0, L, (F, N, 2)), L)
    assert abs(B.mean()) < 4.5 * B.std() / math.sqrt(F)


def test_square_lattice_has_bragg_peaks_only():
    # m x m lattice of spacing a = L / m: S = N on the reciprocal lattice (n a multiple of m), 0
    # elsewhere (float64 sums of unit phasors: 1e-20 relative)
    m = 6
    x = _square_lattice(m)
    n, S = structure_factor(x, L, n_max=m)
    on = (n[:, None] % m == 0) & (n[None, :] % m == 0)
    np.testing.assert_allclose(S[0][on], len(x), rtol=1e-12)
    assert np.all(S[0][~on] < 1e-18 * len(x) ** 2)


def _stripes(n_bands: int, per_band: int, along_x: bool = True) -> np.ndarray:
    # bands of constant x (perpendicular to the shaking), members evenly spaced in y
    xs = np.repeat(np.arange(n_bands) * L / n_bands + 1.0, per_band)
    ys = np.tile((np.arange(per_band) + 0.5) * L / per_band, n_bands)
    pts = np.stack([xs, ys], axis=-1)
    return pts if along_x else pts[:, ::-1]


def test_planted_bands_give_their_order_and_spacing():
    # one band of constant x: S(k1 e_x) = N and S(k1 e_y) = 0 (members evenly spaced), so B = 1;
    # the same band turned (constant y) gives B = -1
    assert band_order(_stripes(1, 40), L)[0] == pytest.approx(1.0, abs=1e-12)
    assert band_order(_stripes(1, 40, along_x=False), L)[0] == pytest.approx(-1.0, abs=1e-12)
    # three bands of spacing L / 3: S(k_n e_x) = N at n = 3, 6 only, so n* = 3
    for k in (1, 2, 3, 4):
        assert band_spacing(_stripes(k, 30), L)[0] == pytest.approx(L / k)


def test_ideal_gas_pair_correlation_is_one():
    # uniform points: the pair count of a bin is Poisson to a good approximation (pairs of one
    # frame share points, a correction of order N p, small for these bins), so |g - 1| stays
    # within 5 Poisson errors in each of the 60 bins, and their weighted mean within 3 of its error
    rng = np.random.default_rng(2)
    res = pair_correlation(rng.uniform(0, L, (400, 60, 2)), L, r_max=L / 2, dr=1.2, n_alpha=6)
    g, err = res["g"], res["g_err"]
    assert np.all(np.abs(g - 1) < 5 * err)
    w = 1 / err ** 2
    assert abs((w * g).sum() / w.sum() - 1) < 3 / math.sqrt(w.sum())


def test_square_lattice_pair_correlation_counts_its_neighbours():
    # each site has 4 neighbours at a (alpha 0 or pi/2 folded) and 4 at a sqrt 2 (alpha pi/4):
    # 2 N pairs at each distance
    m = 6
    a = L / m
    x = _square_lattice(m)
    res = pair_correlation(x, L, r_max=L / 2, dr=0.1 * a, n_alpha=4)
    r_lo = res["r_edges"][:-1]
    counts = res["counts"]
    near = (r_lo <= a) & (a < r_lo + 0.1 * a)
    diag = (r_lo <= a * math.sqrt(2)) & (a * math.sqrt(2) < r_lo + 0.1 * a)
    assert counts[near].sum() == 2 * len(x) and counts[near][0][[0, 3]].sum() == 2 * len(x)
    assert counts[diag].sum() == 2 * len(x) and counts[diag][0][[1, 2]].sum() == 2 * len(x)
    assert counts[r_lo + 0.1 * a <= a].sum() == 0  # nothing closer than a


@pytest.mark.parametrize("angle", [0.0, math.pi / 4, math.pi / 2, 2 * math.pi / 3])
def test_a_straight_chain_is_one_cluster_along_its_own_axis(angle):
    # five touching intruders (spacing 1.5 < contact 1.6) in a line through the periodic edge
    u = np.array([math.cos(angle), math.sin(angle)])
    chain = (np.array([L - 1.0, L - 1.0]) + np.arange(5)[:, None] * 1.5 * u) % L
    lone = np.array([[8.0, 8.0], [14.0, 17.0]])
    c = contact_clusters(np.concatenate([chain, lone]), L, contact=1.6)[0]
    assert list(c["sizes"]) == [5, 1, 1]
    folded = math.atan2(abs(u[1]), abs(u[0]))
    assert c["orientation"][0] == pytest.approx(folded, abs=1e-9)
    assert c["anisotropy"][0] == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(size_distribution([c]), [2 / 7, 0, 0, 0, 5 / 7])


def _chain(angle: float, start, n: int = 5) -> np.ndarray:
    u = np.array([math.cos(angle), math.sin(angle)])
    return (np.asarray(start, dtype=float) + np.arange(n)[:, None] * 1.5 * u) % L


def test_cluster_alignment_of_planted_chains():
    # chains along e_x give cos 2 theta = +1, across -1, at 45 degrees 0 (float64 eigenvectors:
    # 1e-9); a pair (size 2) and a lone intruder are below min_size 3 and do not count
    along = np.concatenate([_chain(0.0, [1.0, 2.0]), _chain(0.0, [1.0, 12.0], n=2), [[18.0, 20.0]]])
    across = np.concatenate([_chain(math.pi / 2, [3.0, 1.0]), _chain(math.pi / 2, [13.0, 1.0], n=4)])
    diag = _chain(math.pi / 4, [2.0, 2.0])
    a = cluster_alignment(contact_clusters(np.stack([along, along[::-1]]), L, contact=1.6))
    np.testing.assert_allclose(a, [1.0, 1.0], atol=1e-9)
    assert cluster_alignment(contact_clusters(across, L, contact=1.6))[0] == pytest.approx(-1.0, abs=1e-9)
    assert cluster_alignment(contact_clusters(diag, L, contact=1.6))[0] == pytest.approx(0.0, abs=1e-9)
    # half of each: their mean
    both = np.concatenate([_chain(0.0, [1.0, 2.0]), _chain(math.pi / 2, [13.0, 6.0])])
    assert cluster_alignment(contact_clusters(both, L, contact=1.6))[0] == pytest.approx(0.0, abs=1e-9)
    # no cluster of 3: NaN, not a made-up 0
    assert math.isnan(cluster_alignment(contact_clusters(np.array([[1.0, 1.0], [9.0, 9.0]]), L, 1.6))[0])


def test_cluster_series_of_a_planted_rotation_and_growth():
    # two realisations whose clusters turn from along the shaking to across it while they grow:
    # frame 0 two chains of 3 along e_x and a lone intruder, frame 1 one chain of 5 across and two
    # lone ones, frame 2 only lone intruders (7 each frame). The alignment is +1, -1 and NaN (no
    # cluster of 3; float64 eigenvectors: 1e-9), the intruder-weighted mean size sum s^2 / sum s
    # (2 x 9 + 1) / 7, (25 + 2) / 7 and 1, exactly
    f0 = np.concatenate([_chain(0.0, [1.0, 2.0], n=3), _chain(0.0, [1.0, 12.0], n=3), [[18.0, 20.0]]])
    f1 = np.concatenate([_chain(math.pi / 2, [3.0, 1.0]), [[18.0, 20.0], [12.0, 16.0]]])
    f2 = np.array([[1.0 + 3.2 * i, 1.0 + 3.1 * i] for i in range(7)])
    frames = np.stack([np.stack([f0, f1, f2]), np.stack([f0[::-1], f1[::-1], f2[::-1]])])
    s = cluster_series(frames, L, contact=1.6)
    np.testing.assert_allclose(s["alignment"][:, :2], [[1.0, -1.0]] * 2, atol=1e-9)
    assert np.isnan(s["alignment"][:, 2]).all()
    np.testing.assert_allclose(s["mean_size"], [[19 / 7, 27 / 7, 1.0]] * 2, rtol=1e-12)
    with pytest.raises(ValueError, match="expected"):
        cluster_series(frames[0], L, contact=1.6)


def test_axis_spectrum_of_planted_bands_and_an_ideal_gas():
    # three bands of constant x (spacing L / 3), members evenly spaced in y: S(k_n e_x) = N at
    # n = 3, 6 and 0 elsewhere on that axis; on the other axis S = N at n = per_band only (here
    # 30 > n_max), else 0 (sums of unit phasors in float64: 1e-18 N^2)
    x = _stripes(3, 30)
    s = axis_spectrum(x, L, n_max=8)
    assert list(s["n"]) == list(range(1, 9)) and s["k_along"].shape == s["k_across"].shape == (1, 8)
    peak = np.isin(s["n"], [3, 6])
    np.testing.assert_allclose(s["k_along"][0][peak], len(x), rtol=1e-12)
    assert np.all(s["k_along"][0][~peak] < 1e-18 * len(x) ** 2)
    assert np.all(s["k_across"][0] < 1e-18 * len(x) ** 2)
    # turned bands swap the axes exactly
    t = axis_spectrum(_stripes(3, 30, along_x=False), L, n_max=8)
    np.testing.assert_allclose(t["k_across"], s["k_along"], rtol=1e-12, atol=1e-12)
    # the axes of the full k grid, computed alone: the same sums in another order (float64
    # round-off of sums of N unit phasors, far below 1e-10 relative)
    y = np.random.default_rng(3).uniform(0, L, (5, 40, 2))
    n_grid, S = structure_factor(y, L, n_max=8)
    a = axis_spectrum(y, L, n_max=8)
    np.testing.assert_allclose(a["k_along"], S[:, 9:, 8], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a["k_across"], S[:, 8, 9:], rtol=1e-10, atol=1e-12)
    # an ideal gas: 1 on both axes; each mean over F frames has standard error sqrt((1 - 1/N) / F)
    # (test_ideal_gas_structure_factor_is_one); 16 values at 4.5 s.e.
    rng = np.random.default_rng(7)
    F, N = 3000, 40
    g = axis_spectrum(rng.uniform(0, L, (F, N, 2)), L, n_max=8)
    se = math.sqrt((1 - 1 / N) / F)
    for key in ("k_along", "k_across"):
        assert np.all(np.abs(g[key].mean(axis=0) - 1.0) < 4.5 * se), key


def test_a_band_that_closes_around_the_box_spans_it_and_islands_do_not():
    # L = 24 holds 16 intruders 1.5 apart in a closed ring: a column at x = 5 wraps along e_y
    # (a band perpendicular to the shaking), a row at y = 9 along e_x, and both together make one
    # cluster that wraps both ways
    ring = np.arange(16) * 1.5
    column = np.stack([np.full(16, 5.0), ring], axis=1)
    row = np.stack([ring + 0.5, np.full(16, 9.0)], axis=1)
    # the column less one intruder: an open chain of 15 across the periodic edge, 22.5 long, is
    # one cluster but no loop; two such islands in a row at the same x neither
    island = column[1:]
    islands = np.concatenate([column[1:7], column[9:15]])
    got = [contact_clusters(x, L, contact=1.6)[0] for x in (column, row, island, islands)]
    assert [list(c["spans"][0]) for c in got[:3]] == [[False, True], [True, False], [False, False]]
    assert list(got[2]["sizes"]) == [15] and list(got[3]["sizes"]) == [6, 6]
    np.testing.assert_array_equal(spanning(got), [[False, True], [True, False], [False, False], [False, False]])
    # the row through the column's intruder at (5, 9): a cross of 31, closed both ways
    cross = contact_clusters(np.concatenate([column, row[np.abs(row[:, 0] - 5.0) > 0.1]]), L, contact=1.6)[0]
    assert list(cross["sizes"]) == [31] and list(cross["spans"][0]) == [True, True]
    # no cluster of two: nothing spans
    assert spanning(contact_clusters(np.array([[1.0, 1.0], [9.0, 9.0]]), L, contact=1.6)).tolist() == [[False, False]]


def test_a_compact_cluster_is_isotropic():
    # a 3 x 3 square of spacing 1.5: the gyration tensor is a multiple of the identity
    x = _square_lattice(3, 4.5) + 5.0
    c = contact_clusters(x, L, contact=1.6)[0]
    assert list(c["sizes"]) == [9] and c["anisotropy"][0] == pytest.approx(0.0, abs=1e-12)


def test_bad_shapes_and_ranges_are_refused():
    with pytest.raises(ValueError, match="expected"):
        structure_factor(np.zeros((3, 3)), L)
    with pytest.raises(ValueError, match="r_max"):
        pair_correlation(np.zeros((2, 2)), L, r_max=L)


def test_band_series_and_growth_of_a_planted_coarsening():
    # realisations whose bands merge from spacing L/4 to L/2 to L (36 intruders, at least 9 a band
    # evenly spaced in y, so no y peak up to n_max = 8): the spacing series is exact;
    # a series that ramps up is still growing, one that is flat apart from noise is not
    frames = np.stack([np.stack([_stripes(k, 36 // k) for k in (4, 4, 2, 2, 1, 1)]) for _ in range(3)])
    s = band_series(frames, L)
    np.testing.assert_allclose(s["spacing"], np.tile([L / 4, L / 4, L / 2, L / 2, L, L], (3, 1)))
    np.testing.assert_allclose(s["B_max"], 1.0, atol=1e-12)  # every spacing seen up to n_max = 8
    # the smallest k sees only the box-scale band: S(k_1 e_x) = 0 for 2 or 4 evenly spaced bands
    np.testing.assert_allclose(s["B"][:, 4:], 1.0, atol=1e-12)
    assert np.all(np.abs(s["B"][:, :4]) < 1.0)
    rng = np.random.default_rng(7)
    ramp = np.linspace(0, 1, 30)[None, :] + 0.01 * rng.standard_normal((16, 30))
    g = growth(ramp)
    # first and last 10 of 30 points of a ramp from 0 to 1: means 4.5/29 and 24.5/29
    assert g["still_growing"] and g["late_minus_early"] == pytest.approx(20 / 29, abs=0.01)
    flat = 0.5 + 0.01 * rng.standard_normal((64, 30))
    g = growth(flat)
    # the difference of two means of 10 N(0, 0.01^2) samples has sd 0.01 sqrt(0.2); its error
    # across 64 realisations estimates sd / 8, itself with a relative sd 1 / sqrt(2 x 63) = 9 %:
    # 4 of those
    assert not g["still_growing"]
    assert g["late_minus_early_err"] == pytest.approx(0.01 * math.sqrt(0.2) / 8, rel=0.36)


def test_coarsening_law_recovers_exact_power_and_logarithmic_growth():
    # closed forms: l = A t^alpha and l = a + b ln t, every realisation alike, recovered to
    # float64 rounding (1e-9 relative: polyfit's least squares on 50 points), their reach times
    # (target / A)^(1 / alpha) and exp((target - a) / b), and jackknife errors of zero
    from warpgran.measure.analysis.order import coarsening_law

    t = np.linspace(20.0, 4000.0, 200)
    power = np.tile(3.0 * t ** 0.25, (8, 1))
    fit = coarsening_law(t, power, t_min=1000.0, targets=[32.0, 64.0])
    assert fit["alpha"] == pytest.approx(0.25, rel=1e-9) and fit["A"] == pytest.approx(3.0, rel=1e-9)
    assert fit["power_reach"] == pytest.approx([(32.0 / 3.0) ** 4, (64.0 / 3.0) ** 4], rel=1e-9)
    assert fit["alpha_err"] == pytest.approx(0.0, abs=1e-12) and fit["t_min"] >= 1000.0
    log = np.tile(5.0 + 2.0 * np.log(t), (8, 1))
    fit = coarsening_law(t, log, t_min=1000.0, targets=[32.0])
    assert fit["a"] == pytest.approx(5.0, rel=1e-9) and fit["b"] == pytest.approx(2.0, rel=1e-9)
    assert fit["log_reach"] == pytest.approx([math.exp(13.5)], rel=1e-9)


def test_coarsening_law_errors_come_from_the_spread_of_realisations():
    # each realisation its own exponent alpha_r ~ N(0.2, 0.05): the fitted exponent of the mean
    # curve is within 4 jackknife errors of 0.2, and the error is about 0.05 / sqrt(R) (within a
    # factor 2: the jackknife's own scatter at R = 64 is ~1/sqrt(2 R) = 9 %, and the mean curve's
    # exponent is not exactly the mean exponent); a shrinking length never reaches a larger one
    from warpgran.measure.analysis.order import coarsening_law

    rng = np.random.default_rng(28)
    t = np.linspace(20.0, 4000.0, 200)
    R, sd = 64, 0.05
    y = 10.0 * t[None, :] ** rng.normal(0.2, sd, size=(R, 1))
    fit = coarsening_law(t, y, t_min=400.0, targets=[100.0])  # 10 t^0.2 = 100 at t = 1e5: past the data
    assert abs(fit["alpha"] - 0.2) < 4 * fit["alpha_err"]
    assert 0.5 < fit["alpha_err"] / (sd / math.sqrt(R)) < 2.0
    assert np.isfinite(fit["ln_power_reach_err"][0]) and fit["power_reach"][0] > 4000.0
    shrinking = coarsening_law(t, 50.0 * t[None, :] ** -0.1 * np.ones((4, 1)), t_min=400.0, targets=[60.0])
    assert math.isnan(shrinking["power_reach"][0]) and math.isnan(shrinking["log_reach"][0])
    # a target so far that the time overflows float64 reads as infinite, not as an error
    far = coarsening_law(t, y, t_min=400.0, targets=[1e300])
    assert far["power_reach"][0] == math.inf and math.isnan(far["ln_power_reach_err"][0])
    with pytest.raises(ValueError, match="t_min"):
        coarsening_law(t, y, t_min=5000.0)
