"""Particle frames: GSD files that gsd.hoomd reads back, matching Simulation's state, written
without changing a bit of the run, once each across a restart, and from the ensemble.

Tiny runs: a fixed pair in an 8 x 8 box at phi = 0.5, one transient and two measured cycles, on
the CPU.
"""

import numpy as np
import pytest

gsd_hoomd = pytest.importorskip("gsd.hoomd")

from warpgran.ensemble import run as ens  # noqa: E402
from warpgran.config.loading import load_config
from warpgran.ensemble import trajectory  # noqa: E402
from warpgran.measure.observables.measurement import Measurement  # noqa: E402

BASE = ["box.L=8.0", "grains.phi=0.5", "inclusions.mode=fixed", "run.dt=5e-4", "run.transient_cycles=1",
        "run.cycles=2", "run.realisations=2", "run.device=cpu"]


def test_frames_read_back_equal_the_simulation_and_change_nothing(tmp_path):
    cfg = load_config(None, BASE + ["trajectory.every=1", "trajectory.realisations=[1]"])
    m = Measurement(cfg, range(2))
    writer = trajectory.attach(m, tmp_path / "r.h5")
    assert writer is not None
    m.advance()
    path = trajectory.trajectory_path(tmp_path / "r.h5", 0, 1)
    assert path.name == "r.h5.p0000.r000001.gsd" and not trajectory.trajectory_path(tmp_path / "r.h5", 0, 0).exists()
    L, spc = cfg.box.L, cfg.steps_per_cycle
    with gsd_hoomd.open(path, mode="r") as f:
        assert [fr.configuration.step for fr in f] == [0, spc, 2 * spc, 3 * spc]  # initial state, 3 cycle ends
        last = f[-1]
    sim = m.sim
    assert list(last.configuration.box) == [L, L, 0, 0, 0, 0] and last.configuration.dimensions == 2
    assert last.particles.N == sim.n and last.particles.types == ["grain", "intruder"]
    assert list(last.particles.typeid[:2]) == [1, 1] and not last.particles.typeid[2:].any()
    # tolerance: GSD stores float32 positions centred on the box; |x - L/2| <= L/2 = 4, so the
    # rounding is at most 4 x 2^-24 ~ 2.4e-7
    tol = 0.5 * L * 2.0 ** -23
    np.testing.assert_allclose(last.particles.position[:, :2] + L / 2, sim.positions()[1], rtol=0, atol=tol)
    np.testing.assert_allclose(last.particles.position[:, :2] + L / 2 + L * last.particles.image[:, :2],
                               sim.positions(unwrapped=True)[1], rtol=0, atol=tol * 4)
    np.testing.assert_array_equal(last.particles.velocity[:, :2], sim.velocities()[1].astype(np.float32))
    np.testing.assert_array_equal(last.particles.diameter, sim.diameter.reshape(2, -1)[1].astype(np.float32))
    assert last.log["warpgran/realisation"][0] == 1 and last.log["warpgran/tray_phase"][0] == pytest.approx(0.0)
    # the same run without frames: bitwise the same results
    plain = Measurement(load_config(None, BASE), range(2)).advance().results()
    for name, arr in m.results().items():
        assert np.array_equal(arr, plain[name]), name
    # a restart at step 2 spc: its first frame drops the leftovers from that step on
    trajectory._truncate_from(path, 2 * spc)
    with gsd_hoomd.open(path, mode="r") as f:
        assert [fr.configuration.step for fr in f] == [0, spc]


def test_off_by_default_and_outside_the_batch(tmp_path):
    m = Measurement(load_config(None, BASE), range(2))
    assert trajectory.attach(m, tmp_path / "r.h5") is None
    m2 = Measurement(load_config(None, BASE + ["trajectory.every=1", "trajectory.realisations=[5]"]), range(2))
    assert trajectory.attach(m2, tmp_path / "r.h5") is None


def test_ensemble_writes_frames_beside_the_result(tmp_path):
    (tmp_path / "c.toml").write_text("\n".join(
        ["[box]", "L = 8.0", "[grains]", "phi = 0.5", "[inclusions]", 'mode = "fixed"', "[run]", "dt = 5e-4",
         "transient_cycles = 0", "cycles = 2", "realisations = 2", 'device = "cpu"',
         "[trajectory]", "every = 2", "realisations = [0, 1]", "[sweep]", '"inclusions.d" = [0.5, 1.0]']))
    out = tmp_path / "r.h5"
    assert ens.main([str(tmp_path / "c.toml"), "--out", str(out), "--no-figure", "--quiet"]) == 0
    files = sorted(p.name for p in tmp_path.glob("*.gsd"))
    assert files == [f"r.h5.p{p:04d}.r{r:06d}.gsd" for p in range(2) for r in range(2)]
    with gsd_hoomd.open(tmp_path / files[-1], mode="r") as f:
        assert len(f) == 2 and f[-1].log["warpgran/point"][0] == 1
