"""The neighbour module's grid and rebuild policy (warpgran.engine.neighbors): the periodic grid's
cells hold every grain query, each realisation's z layers keep its queries to itself, and the
rebuild interval divides the cycle within the skin's bound. The Verlet list built on this grid
is tested in tests/test_neighbor_list.py."""

import numpy as np
import pytest

from conftest import tiny
from warpgran.engine.neighbors import (LAYER_EPS, MAX_REBUILD_EVERY, GridLayout, default_rebuild_every, grid_dim,
                                       speed_bound)

LAYOUTS = {
    "bed": ([], 8.0),
    "fixed pair": (["inclusions.mode=fixed", "inclusions.d=1.0"], 9.0),
    "large intruder": (["inclusions.mode=single", "inclusions.diameter=6.0"], 32.0),
    "wide skin": (["neighbors.skin=1.5"], 10.0),
}


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_grid_cells_hold_a_grain_query_and_layers_keep_realisations_apart(name):
    over, L = LAYOUTS[name]
    cfg = tiny(*over, L=L)
    lay = GridLayout.of(cfg)
    r_g, skin = 0.5 * (1.0 + cfg.grains.polydispersity), cfg.neighbors.skin
    # periodic: the cells tile the box (Warp folds cell indices modulo their count); float64
    # L / cells * cells is L to a rounding or two
    assert lay.cells >= 3 and lay.cells * lay.cell_width == pytest.approx(L, rel=4e-16)
    # a grain's query radius r_i + r_g,max + skin fits one cell: it spans at most three per axis
    assert 2 * r_g + skin <= lay.cell_width
    # the widest query (the largest particle's) from realisation g's particles, in the float32
    # the grid holds, reaches no other realisation's particle layer m g' + 1 (the layers between
    # are empty; the grid folds layer -1 onto the last one, as it does x and y)
    R = 10**5
    z = lay.z(R, 1).astype(np.float32).astype(np.float64)
    r_max = 0.5 * cfg.sigma_max + r_g + skin
    g = np.arange(R)
    assert np.all(np.floor((z - r_max) / lay.cell_width) > lay.layers * (g - 1) + 1)
    assert np.all(np.floor((z + r_max) / lay.cell_width) < lay.layers * (g + 1) + 1)
    # the module's claim: float32 z / w within 2e-2 of m g + 1 + eps up to 1e5 realisations
    assert np.max(np.abs(z / lay.cell_width - (lay.layers * g + 1 + LAYER_EPS))) < 2e-2


def test_a_box_of_fewer_than_three_cells_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"box.L = 4.5: fewer than 3 grid cells of width sigma_max \+ skin = 1.7"):
        grid_dim(4.5, 1.1, 0.6)
    assert grid_dim(5.2, 1.1, 0.6) == 3


@pytest.mark.parametrize("over", [[], ["run.dt=1e-3"], ["drive.A0=3.0"], ["neighbors.skin=0.2", "run.dt=2e-4"]])
def test_default_rebuild_interval_is_the_largest_safe_divisor_of_the_cycle(over):
    cfg = tiny(*over)
    S, spc, dt = default_rebuild_every(cfg), cfg.steps_per_cycle, cfg.run.dt
    tray, thermal = speed_bound(cfg)
    v_bound = tray + 6.0 * thermal + 1.0
    # safe: a grain at the bound moves at most skin/2 over S steps, with the factor 1.5 of margin
    limit = max(1, min(MAX_REBUILD_EVERY, int(0.5 * cfg.neighbors.skin / (1.5 * v_bound * dt))))
    assert spc % S == 0 and 1 <= S <= limit
    assert S == 1 or 1.5 * v_bound * dt * S <= 0.5 * cfg.neighbors.skin
    assert not [d for d in range(S + 1, limit + 1) if spc % d == 0]
