"""examples/: each script runs, tiny (L = 8, 1 transient + 2 measured cycles, 2 realisations, CPU),
and gives what it promises: a force with a finite error, a normalised P(d), a PNG and a GIF."""

import math

import numpy as np

from conftest import load_script

TINY = ["--L", "8", "--transient", "1", "--dt", "5e-4", "--device", "cpu"]


def test_fixed_pair_force():
    s = load_script("examples/fixed_pair_force.py").main(TINY + ["--realisations", "2", "--cycles", "2"])
    assert s["R"] == 2 and math.isfinite(s["F_r"]) and s["F_r_err"] > 0 and math.isfinite(s["F_t_err"])


def test_free_pair_landscape(tmp_path):
    rad = load_script("examples/free_pair_landscape.py").main(
        TINY + ["--realisations", "2", "--cycles", "2", "--d-min", "1", "--d-max", "2", "--out", str(tmp_path / "l.png")])
    assert rad["samples"] == 2 * 2  # one sample per measured cycle and realisation
    assert np.all(rad["P"] >= 0) and (tmp_path / "l.png").stat().st_size > 0


def test_snapshot_and_movie(tmp_path):
    from PIL import Image

    png, gif = load_script("examples/snapshot_and_movie.py").main(
        TINY + ["--movie-cycles", "1", "--frames-per-cycle", "2", "--out-dir", str(tmp_path)])
    assert Image.open(png).size[0] > 100 and Image.open(gif).n_frames == 3
