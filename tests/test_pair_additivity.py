"""warpgran.measure.analysis.pair_additivity: the free pair's g_2 on the mixture's grid, and where a
mixture's g parts from it, against closed forms and ideal gases."""

import math

import numpy as np
import pytest

from warpgran.measure.analysis.order import pair_correlation
from warpgran.measure.analysis.pair_additivity import compare, pair_g

L = 16.0
BR, N_A = 0.05, 18  # the free pair's default histogram: measure.landscape_bin, measure.angle_bins


def _polar(r: np.ndarray) -> np.ndarray:
    # pair_polar counts of separations r (R, S, 2), as the landscape kernel bins them
    n_r = round(L / (2 * BR))
    R = r.shape[0]
    pol = np.zeros((R, n_r + 1, N_A), dtype=np.int64)
    dist = np.hypot(r[..., 0], r[..., 1])
    ir = np.minimum(np.floor(dist / BR).astype(int), n_r)
    ia = np.minimum(np.floor(np.arctan2(abs(r[..., 1]), abs(r[..., 0])) / (0.5 * math.pi / N_A)).astype(int), N_A - 1)
    for g in range(R):
        np.add.at(pol[g], (ir[g], ia[g]), 1)
    return pol


def test_one_bins_counts_give_the_ideal_normalisation_exactly():
    # every sample of one realisation in the bin r in [1.5, 1.75), alpha in [0, 30) deg: g there is
    # L^2 / A with A = 2 (1.75^2 - 1.5^2) (pi/6), elsewhere 0
    pol = np.zeros((1, 161, N_A), dtype=np.int64)
    pol[0, 30:35, 0:6] = 1  # 5 radial x 6 angle polar bins = 30 samples
    g = pair_g(pol, L, dr=0.25, n_alpha=3, r_max=4.0)
    area = 2 * (1.75 ** 2 - 1.5 ** 2) * math.pi / 6
    assert g["g"][6, 0] == pytest.approx(L ** 2 / area, rel=1e-12)
    assert np.count_nonzero(g["g"]) == 1 and g["r_edges"][6] == 1.5


def test_an_ideal_pair_has_g_one_within_its_errors():
    # 16 realisations of 20000 uniform separations: chi^2 of g - 1 over the 72 bins against its
    # dof, within 4 standard deviations sqrt(2 * 72) = 12 (the errors are across realisations)
    rng = np.random.default_rng(11)
    r = rng.uniform(-L / 2, L / 2, size=(16, 20000, 2))
    g = pair_g(_polar(r), L, dr=0.25, n_alpha=3, r_max=6.0)
    assert g["g"].shape == (24, 3) and g["realisations"] == 16
    z = (g["g"] - 1.0) / g["g_err"]
    ok = np.isfinite(z)
    assert ok.sum() >= 69  # the innermost bins may hold no sample
    assert abs(np.sum(z[ok] ** 2) - ok.sum()) < 4 * math.sqrt(2 * ok.sum())


def test_grids_that_do_not_fit_the_histogram_are_refused():
    pol = np.zeros((2, 161, N_A), dtype=np.int64)
    with pytest.raises(ValueError, match="whole number of the pair histogram"):
        pair_g(pol, L, dr=0.375, n_alpha=3, r_max=6.0)
    with pytest.raises(ValueError, match="does not divide"):
        pair_g(pol, L, dr=0.25, n_alpha=4, r_max=6.0)
    with pytest.raises(ValueError, match="r_max"):
        pair_g(pol, L, dr=0.25, n_alpha=3, r_max=9.0)


def test_compare_finds_a_planted_parting_and_none_in_equal_maps():
    rng = np.random.default_rng(5)
    r_edges = 0.25 * np.arange(25)
    g = 1.0 + 0.1 * rng.normal(size=(24, 3))
    e = np.full((24, 3), 0.05)
    same = compare(g, e, g, e, r_edges)
    assert same["chi2"] == 0.0 and same["dof"] == 72 and same["parting_r"] is None
    # noise at the stated errors everywhere, and a planted excess of 0.5 (7 combined errors) from ring 10 on
    mix = g + rng.normal(0.0, 0.05, size=g.shape) * math.sqrt(2.0)
    mix[10:] += 0.5
    got = compare(mix, e, g, e, r_edges)
    assert got["parting_r"] == r_edges[10] and got["p"] < 1e-6


def test_an_ideal_mixture_matches_an_ideal_pair():
    # an ideal gas of 40 intruders (16 realisations x 20 frames) against the ideal pair: no ring
    # parts at p < 1e-3 (a false parting somewhere has a chance of about 2 %; the seed is fixed)
    rng = np.random.default_rng(8)
    mix = [pair_correlation(rng.uniform(0, L, size=(20, 40, 2)), L, r_max=6.0, dr=0.25, n_alpha=3)["g"]
           for _ in range(16)]
    gm, em = np.mean(mix, axis=0), np.std(mix, axis=0, ddof=1) / 4.0
    gp = pair_g(_polar(rng.uniform(-L / 2, L / 2, size=(16, 20000, 2))), L, dr=0.25, n_alpha=3, r_max=6.0)
    got = compare(gm, em, gp["g"], gp["g_err"], gp["r_edges"])
    assert got["parting_r"] is None and got["p"] > 1e-3
