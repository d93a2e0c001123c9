"""validation/segregation.py's verdict of a point against planted bands: one band a box is
"box-spanning", three are bands at their spacing, and three unequal bands, whose box mode is
ordered but weaker than their own, are not called box-spanning (the phi = 0.75 rows of
docs/segregation.md, where S(k e_y) at n = 1 is small and B at the smallest k large)."""

import numpy as np
import pytest
from conftest import load_script

seg = load_script("validation/segregation.py")
L, T, R = 24.0, 6, 16
CFG = {"box": {"L": L}, "inclusions": {"diameter": 1.5, "area_fraction": 0.1, "mass": 50.0},
       "run": {"transient_cycles": 0, "cycles": T, "seed": 1}, "measure": {"intruder_every": 1},
       "grains": {"phi": 0.6}, "drive": {"A0": 1.5}, "noise": {"Lambda_y": 25.0}}


def _bands(counts, rng):
    """R realisations x T frames of bands at x = x0 + i L / len(counts) holding ``counts``
    intruders each, evenly spaced in y from a random offset, jittered by 0.3 sigma_g in x."""
    out = np.empty((R, T, sum(counts), 2))
    for r in range(R):
        x0 = rng.uniform(0, L)
        for t in range(T):
            rows = []
            for i, c in enumerate(counts):
                y = (rng.uniform(0, L) + np.arange(c) * L / c) % L
                x = (x0 + i * L / len(counts) + rng.normal(0, 0.3, c)) % L
                rows.append(np.column_stack([x, y]))
            out[r, t] = np.concatenate(rows)
    return out


@pytest.mark.parametrize("counts, peak, start", [
    ((36,), 1, "box-spanning bands perpendicular to the shaking"),
    ((12, 12, 12), 3, "bands perpendicular to the shaking at spacing 8 "),
    # unequal bands: S(k_1 e_x) is well above S(k_1 e_y) (~0: every band is even in y), so B at
    # the smallest k is large, yet n = 3 is the strongest mode: not one band a box
    ((20, 10, 6), 3, "bands perpendicular to the shaking at spacing 8 "),
])
def test_verdict_of_planted_bands(counts, peak, start):
    row = seg.point_summary(_bands(counts, np.random.default_rng(11)), CFG)
    assert row["peak_n"] == peak and row["verdict"].startswith(start), row["verdict"]
    if counts == (20, 10, 6):
        assert row["B_z"] > 3 and "the box's mode ordered too" in row["verdict"]
    # the same bands turned by 90 degrees (x <-> y) are bands along the shaking
    turned = seg.point_summary(_bands(counts, np.random.default_rng(11))[..., ::-1], CFG)
    assert turned["peak_n"] == peak and "along the shaking" in turned["verdict"], turned["verdict"]


def test_a_closed_band_is_counted_as_spanning_the_box():
    # one band of 36 intruders 24/36 = 0.67 apart in y (x jitter 0.3) closes around the box across
    # the shaking in every realisation; three bands of 8, 3.0 apart in y, leave room for a grain
    # between neighbours (linked below 1.5 + BAND_GAP = 2.5) and span nothing; turned, along
    one = seg.point_summary(_bands((36,), np.random.default_rng(5)), CFG)["clusters"]
    assert (one["spanning_across"], one["spanning_along"]) == (R, 0)
    # closed at every one of the T frames (cycles 1 to T): from the first, in all R
    assert one["closed_across_t"] == [R] * T and one["closed_from"] == 1
    three = seg.point_summary(_bands((8, 8, 8), np.random.default_rng(5)), CFG)["clusters"]
    assert (three["spanning_across"], three["spanning_along"]) == (0, 0) and three["closed_from"] is None
    turned = seg.point_summary(_bands((36,), np.random.default_rng(5))[..., ::-1], CFG)["clusters"]
    assert (turned["spanning_across"], turned["spanning_along"]) == (0, R)


def test_band_closure_counts_from_when_half_the_realisations_stay_closed():
    # 16 realisations x 6 frames; realisation r holds the closed band of 36 from frame r // 3 on
    # and before it a square lattice of 36 intruders 4.0 apart (nothing linked below 2.5), so
    # min(16, 3 (t + 1)) are closed at frame t, and half of them (8) from frame 2 on: cycle 3
    band = _bands((36,), np.random.default_rng(2))
    g = (np.arange(6) + 0.5) * 4.0
    lattice = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    frames = np.array([[band[r, t] if t >= r // 3 else lattice for t in range(T)] for r in range(R)])
    got = seg.band_closure(frames, L, 2.5, np.arange(1, T + 1))
    assert got["closed_across_t"] == [min(R, 3 * (t + 1)) for t in range(T)]
    assert got["closed_along_t"] == [0] * T and got["closed_from"] == 3
