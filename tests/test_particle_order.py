"""validation/particle_order.py (issue 29 item 4): the grains renumbered in the HashGrid's cell
order are the same particles, inclusions first, and the probe runs and records both orders.
Its speeds are measured by running it, never asserted here."""

import json

import numpy as np
import pytest
from conftest import load_script

from warpgran.config.loading import load_config
from warpgran.engine.neighbors import GridLayout
from warpgran.engine.scene import build_scene

po = load_script("validation/particle_order.py")


def test_cell_order_is_row_major_over_cells():
    # one point in each cell of a 4 x 4 grid of width 2.5, shuffled: the order is cell row y,
    # then cell column x, exactly (integers: no rounding question)
    layout = GridLayout(cells=4, cell_width=2.5, layers=2)
    w = layout.cell_width
    cy, cx = np.divmod(np.arange(16), 4)
    x = np.column_stack([(cx + 0.5) * w, (cy + 0.5) * w])
    perm = np.random.default_rng(3).permutation(16)
    order = po.cell_order(x[perm], layout)
    np.testing.assert_array_equal(perm[order], np.arange(16))
    # within one cell, by x
    y = np.array([[1.2, 0.3], [0.4, 0.9], [0.8, 0.1]])
    np.testing.assert_array_equal(po.cell_order(y, layout), [1, 2, 0])


def test_spatially_numbered_scene_is_the_same_particles_inclusions_first():
    cfg = load_config(None, ["box.L=16", "inclusions.mode=fixed", "inclusions.d=2.0", "grains.polydispersity=0.1"])
    scene = build_scene(cfg, 0)
    layout = GridLayout.of(cfg)
    w = layout.cell_width
    ordered = po.spatially_numbered(scene, layout)
    assert po.same_particles(scene, ordered) and ordered.n_incl == scene.n_incl
    np.testing.assert_array_equal(ordered.x[: scene.n_incl], scene.x[: scene.n_incl])
    # the grains now run through the cells in row-major order
    g = ordered.x[scene.n_incl:]
    cell = np.minimum((g / w).astype(int), layout.cells - 1)
    key = cell[:, 1] * 10_000 + cell[:, 0]
    assert np.all(np.diff(key) >= 0)
    # a scene with one particle changed is not the same
    other = po.spatially_numbered(scene, layout)
    other.x[-1] += 0.01
    assert not po.same_particles(scene, other)


def test_probe_runs_both_orders_and_records_them(tmp_path, capsys):
    out = tmp_path / "o.json"
    assert po.main(["--L", "12", "--steps", "8", "--repeats", "1", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    (row,) = rec["rows"]
    assert rec["creator"] == "validation/particle_order.py" and row["L"] == 12.0
    rate = row["particle_steps_per_s"]
    assert set(rate) == {"random", "cell", "lattice"} and row["steps"] >= 8
    assert row["ratio"] == pytest.approx(rate["cell"] / rate["random"])
    assert row["ratio_lattice"] == pytest.approx(rate["lattice"] / rate["random"])
    assert "lattice / random" in capsys.readouterr().out


def test_a_start_that_stops_is_recorded_and_the_next_box_still_runs(tmp_path, capsys, monkeypatch):
    # on an H200 one of the three L = 512 starts stopped on an overlap and took the stage's later
    # boxes with it (2026-12-24): now the row names the order that stopped, and the next L runs
    from warpgran.engine.faults import SimulationError

    real = po.timed

    def timed(sim, steps):
        if sim.cfg.box.L == 12.0 and sim.grid_order_probe == "cell":
            raise SimulationError("overlap above contact.max_overlap at step 8")
        return real(sim, steps)

    made = po.prepared

    def prepared(cfg, scene, device, steps, relax=True):
        sim, steps = made(cfg, scene, device, steps, relax)
        sim.grid_order_probe = "cell" if scene is labels.get("cell") else "other"
        return sim, steps

    labels = {}
    spatial = po.spatially_numbered

    def spatially_numbered(scene, layout):
        labels["cell"] = spatial(scene, layout)
        return labels["cell"]

    monkeypatch.setattr(po, "timed", timed)
    monkeypatch.setattr(po, "prepared", prepared)
    monkeypatch.setattr(po, "spatially_numbered", spatially_numbered)
    out = tmp_path / "o.json"
    assert po.main(["--L", "12", "14", "--steps", "8", "--repeats", "1", "--json", str(out)]) == 0
    first, second = json.loads(out.read_text())["rows"]
    assert first["L"] == 12.0 and first["stopped"].startswith("the cell order: overlap")
    assert second["L"] == 14.0 and set(second["particle_steps_per_s"]) == {"random", "cell", "lattice"}
    assert "stopped: the cell order" in capsys.readouterr().out


def test_lattice_numbering_renumbers_the_same_grains_row_by_row():
    # scene.numbering = "lattice" is a permutation of the random numbering's grains (diameters and
    # jitter move with their sites), inclusions untouched, and its grains run through the
    # lattice's rows in y order (the jitter, 5 % of a spacing, keeps rows apart)
    cfg = load_config(None, ["box.L=16", "inclusions.mode=mixture", "inclusions.number=4", "grains.phi=0.6",
                             "scene.numbering=random"])
    scene = build_scene(cfg, 3)
    lattice = build_scene(load_config(None, ["box.L=16", "inclusions.mode=mixture", "inclusions.number=4",
                                             "grains.phi=0.6", "scene.numbering=lattice"]), 3)
    assert po.same_particles(scene, lattice) and lattice.n_incl == scene.n_incl == 4
    np.testing.assert_array_equal(lattice.x[:4], scene.x[:4])
    assert not np.array_equal(lattice.x, scene.x)
    y = lattice.x[4:, 1]
    # within a row y varies by the jitter, +-0.05 of the site spacing L / sqrt(sites) <= L / sqrt(N):
    # never back by more than twice that, so the rows come in order
    assert np.all(np.diff(y) > -0.1 * 16 / np.sqrt(scene.n - 4))
    assert np.any(np.diff(scene.x[4:, 1]) < -1.0)  # which the random numbering does not


@pytest.mark.parametrize("argv, needle", [(["--steps", "0"], "--steps 0"), (["--L", "1"], "box.L")])
def test_bad_input_is_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        po.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert needle in err[-1] and "Traceback" not in "".join(err)


def test_probe_ages_a_lattice_numbered_realisation(tmp_path):
    # --age: one row per age, in increasing order, lattice beside its own state renumbered
    out = tmp_path / "a.json"
    assert po.main(["--L", "12", "--phi", "0.6", "--age", "1", "0", "--steps", "8", "--repeats", "1",
                    "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["age_cycles"] for r in rows] == [0, 1]
    for r in rows:
        assert set(r["particle_steps_per_s"]) == {"lattice", "cell"}
        assert r["ratio"] == pytest.approx(r["particle_steps_per_s"]["lattice"] / r["particle_steps_per_s"]["cell"])
    with pytest.raises(SystemExit):
        po.main(["--L", "12", "--age", "-1"])


def test_aged_batch_of_a_production_config_carries_each_realisations_state(tmp_path, monkeypatch):
    # --config: a batch of a segregation config's first sweep point, aged; the renumbered copy is
    # handed, realisation by realisation, the running batch's particles with their velocities
    # (as rows (x, v, diameter), in another order), inclusions first and unmoved, grains in cell order
    made = po.prepared
    checked = []

    def prepared(cfg, scene, device, steps, relax=True, v=None):
        if v is not None:  # the copy: compare with the running batch before anything steps
            run = checked[0]
            rx = run.x.numpy()[:, :2].astype(np.float64).reshape(len(scene), -1, 2)
            rv, rd = run.velocities(), run.diameter.reshape(len(scene), -1)
            for r, s in enumerate(scene):
                mine = np.column_stack([s.x, v[r], s.diameter])
                theirs = np.column_stack([rx[r], rv[r], rd[r]])
                np.testing.assert_array_equal(mine[: s.n_incl], theirs[: s.n_incl])
                np.testing.assert_array_equal(mine[np.lexsort(mine.T[::-1])], theirs[np.lexsort(theirs.T[::-1])])
                np.testing.assert_array_equal(po.cell_permutation(s, GridLayout.of(cfg)), np.arange(s.n))
            checked.append(len(scene))
        sim, steps = made(cfg, scene, device, steps, relax, v)
        if v is None:
            checked.insert(0, sim)
        return sim, steps

    monkeypatch.setattr(po, "prepared", prepared)
    out = tmp_path / "c.json"
    assert po.main(["--config", "configs/segregation/bands_L128_decisive.toml", "--set", "box.L=16",
                    "--realisations", "2", "--age", "0", "1", "--steps", "8", "--repeats", "1",
                    "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["age_cycles"], r["realisations"], r["L"]) for r in rows] == [(0, 2, 16.0), (1, 2, 16.0)]
    assert checked[1:] == [2, 2] and checked[0].n_incl > 0  # a mixture: inclusions kept first
    with pytest.raises(SystemExit):
        po.main(["--config", "configs/segregation/bands_L128_decisive.toml", "--realisations", "2"])  # no --age


def test_gather_census_of_a_square_lattice_in_row_order_and_shuffled():
    # unit diameters on a square lattice of spacing 1 with skin 0.5: the neighbours are the 4
    # nearest (1) and the 4 diagonal (1.414 < 1.5), exactly 8 each. In row order (L = 32) a warp is
    # one row, whose neighbours are 3 whole rows: 96 positions x 12 bytes = 36 sectors of 32 bytes
    L = 32
    g = np.arange(L) + 0.5
    X, Y = np.meshgrid(g, g)
    x = np.column_stack([X.ravel(), Y.ravel()])
    d = np.ones(len(x))
    c = po.gather_census(x, d, L, 0.5)
    assert c["neighbours_mean"] == 8.0 and c["warp_longest_mean"] == 8.0 and c["warp_sectors_mean"] == 36.0
    assert c["sectors_per_neighbour"] == 36.0 / (32 * 8)
    # shuffled, the same lists touch sectors all over the array: 256 neighbours of a warp in at
    # most 256 of the 384 sectors, and no fewer than 4 times the row order's (a shuffle that
    # kept rows would be a 1e-100 chance)
    perm = np.random.default_rng(1).permutation(len(x))
    s = po.gather_census(x[perm], d, L, 0.5)
    assert s["neighbours_mean"] == 8.0 and 4 * 36.0 < s["warp_sectors_mean"] <= 256


def test_census_mode_counts_an_aged_batch_in_both_orders(tmp_path):
    out = tmp_path / "n.json"
    assert po.main(["--config", "configs/segregation/bands_L128_decisive.toml", "--set", "box.L=16", "--age", "0", "1",
                    "--census", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["age_cycles"] for r in rows] == [0, 1]
    for r in rows:
        for order in ("lattice", "cell"):
            c = r[order]
            assert 0 < c["neighbours_mean"] <= c["warp_longest_mean"] and c["warp_sectors_mean"] > 0
        # re-sorting permutes the particles: the lists' lengths are the same, only their places move
        assert r["lattice"]["neighbours_mean"] == pytest.approx(r["cell"]["neighbours_mean"], rel=1e-12)
    with pytest.raises(SystemExit):
        po.main(["--L", "12", "--census"])  # --census needs --config and --age
