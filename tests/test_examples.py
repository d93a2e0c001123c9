"""examples/: each script runs, tiny (L = 8, 1 transient + 2 measured cycles, 2 realisations, CPU),
and gives what it promises: a force with a finite error, a normalised P(d), a PNG and a GIF."""

import math

import numpy as np
import pytest

from conftest import load_script

TINY = ["--L", "8", "--transient", "1", "--dt", "5e-4", "--device", "cpu"]


def _capturing(mod):
    """Make ``mod``'s Measurement keep its results in the returned list (the example returns only
    its summary), so that the test can recompute the summary from the raw sums."""
    kept = []

    class Kept(mod.Measurement):
        def results(self):
            kept.append(super().results())
            return kept[-1]

    mod.Measurement = Kept
    return kept


def test_fixed_pair_force():
    mod = load_script("examples/fixed_pair_force.py")
    kept = _capturing(mod)
    s = mod.main(TINY + ["--realisations", "2", "--cycles", "2"])
    assert s["R"] == 2 and math.isfinite(s["F_r"]) and s["F_r_err"] > 0 and math.isfinite(s["F_t_err"])
    # the time average over every step after the transient: 2 cycles of 1/dt = 2000 steps per realisation
    (res,) = kept
    pf = res["pair_forces"]  # per realisation: count, Fa_x, Fa_y, Fb_x, Fb_y, F_r, F_t, F_r2, F_t2 (sums)
    assert pf[:, 0].tolist() == [4000, 4000] and s["samples"] == 8000
    for col, q in ((5, "F_r"), (6, "F_t")):
        m = pf[:, col] / pf[:, 0]  # each realisation's time average
        # brute force: the mean of all samples, and with equal counts the standard error across the
        # two realisations, |m_1 - m_2| / 2; the same sums in another order, so 1e-12 relative
        assert s[q] == pytest.approx(pf[:, col].sum() / pf[:, 0].sum(), rel=1e-12)
        assert s[q + "_err_real"] == pytest.approx(abs(m[0] - m[1]) / 2, rel=1e-12)
        # fewer than 4 realisations: the reported error is the block error (analysis.pair_force_stats)
        assert s[q + "_err"] == s[q + "_err_block"]


def test_free_pair_landscape(tmp_path):
    from PIL import Image

    mod = load_script("examples/free_pair_landscape.py")
    kept = _capturing(mod)
    rad = mod.main(
        TINY + ["--realisations", "2", "--cycles", "2", "--d-min", "1", "--d-max", "2", "--out", str(tmp_path / "l.png")])
    assert rad["samples"] == 2 * 2  # one sample per measured cycle and realisation
    assert np.all(rad["P"] >= 0) and (tmp_path / "l.png").stat().st_size > 0
    # P(d) is counts / (samples x annulus area): times the annuli of the L/2 / n_r wide radial bins it
    # gives back pair_polar's counts at r < L/2 (1e-12: one division undone by a multiplication)
    (res,) = kept
    pol = res["pair_polar"]
    assert pol.sum() == res["pair_landscape"].sum() == 4  # both histograms hold the same 4 samples
    n_r = pol.shape[1] - 1
    edges = 8.0 / 2 / n_r * np.arange(n_r + 1)
    area = np.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    np.testing.assert_allclose(rad["P"] * 4 * area, pol[:, :-1].sum(axis=(0, 2)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rad["d"], 0.5 * (edges[1:] + edges[:-1]) - 1.5, rtol=0, atol=1e-12)
    # the drawing: fig_landscape's 3.2 x 3.0 inch figure at the example's 120 dpi
    assert Image.open(tmp_path / "l.png").size == (384, 360)


def test_snapshot_and_movie(tmp_path):
    from PIL import Image

    png, gif = load_script("examples/snapshot_and_movie.py").main(
        TINY + ["--movie-cycles", "1", "--frames-per-cycle", "2", "--out-dir", str(tmp_path)])
    assert Image.open(png).size[0] > 100 and Image.open(gif).n_frames == 3
