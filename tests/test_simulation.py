"""The batched simulation: batch independence, intruders, scenes, numerical safety, bed energetics."""

import math

import numpy as np
import pytest

from conftest import tiny
from warpgran.engine.simulation import Simulation
from warpgran.engine.faults import SimulationError, intruder_collision_note, soft_contact_cause
from warpgran.engine import options, reference
from warpgran.engine.scene import build_scene, max_overlap_np


def _run(cfg, indices, device, steps=400):
    sim = Simulation(cfg, realisations=indices, device=device)
    sim.run(steps=steps)
    return sim


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_trajectory_does_not_depend_on_batch(device, precision):
    cfg = tiny("inclusions.mode=free", "inclusions.d_min=0.5", "inclusions.d_max=2.0", f"run.precision={precision}",
               "grains.phi=0.7", L=9.0)
    alone = _run(cfg, [3], device)
    batch = _run(cfg, [0, 1, 2, 3, 4], device)
    other = _run(cfg, [3, 1], device)
    x = alone.positions()[0]
    np.testing.assert_array_equal(batch.positions()[3], x)  # bitwise, slot 3 of 5
    np.testing.assert_array_equal(other.positions()[0], x)  # slot 0 of another batch
    np.testing.assert_array_equal(other.velocities()[0], alone.velocities()[0])
    assert not np.array_equal(batch.positions()[2], x)  # and realisations do differ


@pytest.mark.parametrize("mode", ["none", "fixed", "free"])
def test_grouped_neighbour_gathering_is_bitwise_the_same(device, mode, monkeypatch):
    # StepVariant.gather = 4 only reorders loads; the terms are summed in list order, so the
    # relaxation and the dynamics agree bit for bit with one slot at a time (300 steps of a
    # chaotic bed would amplify any difference in the last bit)
    from warpgran.engine import simulation

    extra = {"fixed": ["inclusions.d=0.25"], "free": ["inclusions.d_min=0.5", "inclusions.d_max=2.0"]}.get(mode, [])
    cfg = tiny(f"inclusions.mode={mode}", *extra, "grains.phi=0.75", L=9.0)
    runs = []
    for gather in (1, 4):
        monkeypatch.setattr(simulation, "DEFAULT_OPTIONS", options.EngineOptions(gather=gather))
        runs.append(_run(cfg, [0, 1], device, steps=300))
    a, b = runs
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(a.contact_forces(), b.contact_forces())
    np.testing.assert_array_equal(a.inclusion_grain_forces(), b.inclusion_grain_forces())


@pytest.mark.parametrize("mode", ["none", "fixed"])
def test_trajectory_does_not_depend_on_the_rebuild_schedule(device, mode, monkeypatch):
    # each neighbour list is in index order, so the forces are summed in the same order whenever
    # the list was built: the overlapped rebuild (each list built half an interval ahead, on a
    # side stream on CUDA, in order on the CPU), a shorter rebuild interval and a wider skin
    # (longer lists, rebuilt every 25 steps here: what the wide step may take for one realisation) give the
    # same trajectory bit for bit as the plain schedule (320 steps of a chaotic bed would amplify
    # any difference in the last bit)
    from warpgran.engine import simulation

    extra = ["inclusions.d=0.25"] if mode == "fixed" else []
    cfg = tiny(f"inclusions.mode={mode}", *extra, "grains.phi=0.75", L=9.0)
    state = Simulation(cfg, realisations=[0, 1], device=device).state_dict()
    runs = []
    for overlap, every, skin in ((False, 0, 0.6), (True, 0, 0.6), (False, 4, 0.6), (False, 0, 1.2)):
        monkeypatch.setattr(simulation, "DEFAULT_OPTIONS", options.EngineOptions(overlap=overlap))
        c = cfg.replace([f"neighbors.rebuild_every={every}"] if every else [f"neighbors.skin={skin}"])
        sim = Simulation(c, realisations=[0, 1], device=device, relax=False)
        assert sim.overlap == overlap and len(sim.lists) == 1 + overlap
        assert sim.rebuild_every == (every or {0.6: 16, 1.2: 25}[skin])
        sim.load_state_dict(state)
        sim.run(steps=320)
        runs.append(sim)
    a = runs[0]
    for b in runs[1:]:
        np.testing.assert_array_equal(a.positions(), b.positions())
        np.testing.assert_array_equal(a.velocities(), b.velocities())
        np.testing.assert_array_equal(a.contact_forces(), b.contact_forces())
        np.testing.assert_array_equal(a.inclusion_grain_forces(), b.inclusion_grain_forces())
    assert not np.array_equal(a.x.numpy(), state["x"])  # the grains did move


def test_first_step_of_an_overlapped_half_checks_its_own_list(monkeypatch):
    # in the overlapped schedule x(n) at a half's start was compared only with the previous
    # list's reference (by the step before): the first step of a half compares it with its own.
    # A grain 0.002 beyond skin/2 from that reference, which the step carries back inside
    # (0.005 towards it), is flagged now and was not before (the control below)
    from warpgran.engine import simulation
    from warpgran.engine import options
    from warpgran.engine.contact import STATUS_SKIN

    monkeypatch.setattr(simulation, "DEFAULT_OPTIONS", options.EngineOptions(overlap=True))
    cfg = tiny("inclusions.mode=none", "grains.phi=0.3", "noise.Lambda_x=0", "noise.Lambda_y=0", "drive.A0=0",
               L=9.0)
    for snap, flagged in ((0, True), (None, False)):
        sim = Simulation(cfg, realisations=[0], device="cpu")
        assert sim.overlap
        v = np.zeros((1, sim.n, 2))
        v[0, 0, 0] = 10.0 / (1.0 - cfg.substrate.gamma_s * cfg.run.dt)  # about 0.005 in one step
        sim.set_state(v=v)
        lst = sim.lists[1]
        lst.rebuild(sim.x)
        xr = lst.x_ref.numpy()
        xr[0, 0] += 0.5 * cfg.neighbors.skin + 0.002
        lst.x_ref.assign(xr)
        sim.status.zero_()
        sim.step_with(lst, snapshot=None if snap is None else sim.lists[snap])
        st = sim.status.numpy()
        assert (st[0] == STATUS_SKIN and st[2] == 0) == flagged, st


def test_initial_state_depends_on_seed_and_index_only():
    cfg = tiny("inclusions.mode=free", "inclusions.d_min=0.5", "inclusions.d_max=2.0")
    a, b = build_scene(cfg, 7), build_scene(cfg, 7)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, build_scene(cfg, 8).x)
    assert not np.array_equal(a.x, build_scene(cfg.replace(["run.seed=9"]), 7).x)


@pytest.mark.parametrize("start", ["gap", "area"])
def test_free_pair_start_follows_its_closed_form(start):
    # r = X_a - X_b (minimum image) of 4000 starts against the exact CDF of |r|: "gap", d uniform
    # in [d_min, d_max]; "area", r uniform over the L x L minimum-image square outside the disc
    # |r| < r0 = diameter + d_min, whose CDF for r0 <= rho <= L/2 is pi (rho^2 - r0^2) / (L^2 - pi r0^2).
    # The Kolmogorov-Smirnov p-value of a correct sampler is uniform: p < 1e-3 is a false alarm once
    # in a thousand runs (the seeds are fixed, so this one is decided once). The angle (folded
    # into [0, pi/2)) must be uniform in both within |r| <= L/2 (the square's corners lie at 45
    # degrees), tested the same way
    from scipy import stats

    from warpgran.engine.scene import inclusion_positions, scene_rng
    from warpgran.engine.space import minimum_image_np

    L, diameter, d_min, d_max = 12.0, 1.5, 0.5, 3.0
    cfg = tiny("inclusions.mode=free", f"inclusions.start={start}", f"inclusions.d_min={d_min}",
               f"inclusions.d_max={d_max}", L=L)
    X = np.stack([inclusion_positions(cfg, scene_rng(5, i)) for i in range(4000)])
    assert X.min() >= 0.0 and X.max() < L
    r = minimum_image_np(X[:, 0] - X[:, 1], L)
    rho, ang = np.hypot(r[:, 0], r[:, 1]), np.mod(np.arctan2(r[:, 1], r[:, 0]), np.pi / 2)
    r0 = diameter + d_min
    if start == "gap":
        cdf = lambda q: np.clip((q - r0) / (d_max - d_min), 0.0, 1.0)  # noqa: E731
        inside = np.ones(rho.size, dtype=bool)
    else:
        inside = rho <= L / 2  # the disc of radius L/2: beyond it the square's corners
        frac = (np.pi * ((L / 2) ** 2 - r0**2)) / (L**2 - np.pi * r0**2)  # P(|r| <= L/2)
        cdf = lambda q: np.pi * (np.clip(q, r0, L / 2) ** 2 - r0**2) / (L**2 - np.pi * r0**2) / frac  # noqa: E731
        assert abs(inside.mean() - frac) < 4 * np.sqrt(frac * (1 - frac) / rho.size)  # binomial, 4 sigma
    assert rho.min() >= r0 - 1e-9
    assert stats.kstest(rho[inside], cdf).pvalue > 1e-3
    assert stats.kstest(ang[inside], "uniform", args=(0.0, np.pi / 2)).pvalue > 1e-3


@pytest.mark.parametrize("phi,tolerance", [(0.6, 0.01), (0.8, 0.01), (0.85, 0.05)])
def test_scenes_start_without_overlaps(phi, tolerance):
    # below phi ~ 0.8 the quench removes overlaps to any small tolerance; at 0.85 the packing jams
    # and the default tolerance 0.05 (the dynamics' own overlap scale) applies
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=0.5", f"grains.phi={phi}", "run.realisations=3",
               f"scene.overlap_tolerance={tolerance}", "scene.relax_time=8", L=12.0)
    sim = Simulation(cfg)
    x = sim.positions()
    D = sim.diameter.reshape(sim.R, sim.n)
    for g in range(sim.R):
        # the last chunk's final update is not measured on the device: allow its 1% change
        assert max_overlap_np(x[g], D[g], cfg.box.L) < 1.01 * tolerance
    # the inclusions stayed where the scene put them
    np.testing.assert_allclose(x[:, :2], np.stack([s.x[:2] for s in sim.scenes]), atol=1e-5)


def test_dense_packing_relaxes_within_the_default_relax_time():
    # phi = 0.85 jams after the lattice melt and needs a growth retry; the melt (3 tau) used to
    # count against scene.relax_time = 4 and left no time for it (realisation 2 of these 4 failed
    # with delta = 0.055 > 0.05, found by the stability map)
    cfg = tiny("grains.phi=0.85", "run.dt=1e-3", "run.realisations=4", L=10.0)
    sim = Simulation(cfg)
    D = sim.diameter.reshape(sim.R, sim.n)
    x = sim.positions()
    for g in range(sim.R):
        # the last chunk's final update is not measured on the device: allow its 1% change
        assert max_overlap_np(x[g], D[g], cfg.box.L) < 1.01 * cfg.scene.overlap_tolerance


@pytest.mark.parametrize("fixed_velocity", ["evolve", "zero"])
def test_fixed_inclusions_never_move_free_ones_do(device, fixed_velocity):
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=1.0", f"inclusions.fixed_velocity={fixed_velocity}")
    sim = Simulation(cfg, device=device)
    x0 = sim.positions()[:, :2].copy()
    sim.run(steps=500)
    np.testing.assert_array_equal(sim.positions()[:, :2], x0)
    v = sim.velocities()[:, :2]
    if fixed_velocity == "zero":
        assert np.all(v == 0)
    else:
        assert np.all(np.abs(v) > 0)  # noise and contacts move the velocity, not the position
    free = Simulation(cfg.replace(["inclusions.mode=free", "inclusions.d_min=0.5", "inclusions.d_max=2.0"]), device=device)
    y0 = free.positions()[:, :2].copy()
    free.run(steps=500)
    assert np.all(np.linalg.norm(free.positions()[:, :2] - y0, axis=-1) > 0)
    assert np.all(free.positions()[:, 2:] != 0)


@pytest.mark.parametrize("engine", ["hashgrid", "onchip"])
def test_unstable_runs_stop_with_a_clear_error(device, engine):
    # the on-chip path flags faults from inside its launch with the same code: the same messages
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=1.0", f"run.engine={engine}")
    sim = Simulation(cfg, device=device)
    v = sim.velocities()
    v[1, 17] = [np.nan, 0.0]
    sim.set_state(v=v)
    with pytest.raises(SimulationError, match=r"non-finite velocity at realisation 1 \(batch slot 1\), "
                                              r"particle 17 \(grain\), step 0 .*likely cause: run.dt"):
        sim.run(steps=10)
    with pytest.raises(SimulationError, match="failed earlier"):
        sim.positions()  # no garbage handed back

    sim = Simulation(cfg, device=device)
    v = sim.velocities()
    v[0, 5] = [4000.0, 0.0]  # 2 sigma per step: beyond the skin, or deep into a neighbour
    sim.set_state(v=v)
    with pytest.raises(SimulationError, match=r"(moved farther than neighbors.skin|overlap above contact.max_overlap)"
                                              r".*realisation 0 .*step [0-9]"):
        sim.run(steps=50)

    sim = Simulation(cfg, device=device)
    x = sim.positions()
    x[1, 9] = x[1, 10] + [0.3, 0.0]  # two grains 0.3 apart: overlap ~0.7 of a contact
    sim.set_state(x=x)
    with pytest.raises(SimulationError, match=r"overlap above contact.max_overlap = 0.2 .*realisation 1 .*"
                                              r"particle (9|10) \(grain\), step 0"):
        sim.run(steps=1)


@pytest.mark.parametrize("engine", ["hashgrid", "onchip"])
def test_state_dict_roundtrip_continues_exactly(device, engine):
    cfg = tiny("inclusions.mode=free", "inclusions.d_min=0.5", "inclusions.d_max=2.0", f"run.engine={engine}")
    a = Simulation(cfg, device=device)
    a.run(steps=200)
    s = a.state_dict()
    a.run(steps=300)
    b = Simulation(cfg, device=device)
    b.load_state_dict(s)
    b.run(steps=300)
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    assert a.step == b.step == 500


@pytest.mark.slow
def test_dense_bed_ek_minus_tk_near_pi2_A0_squared():
    per_real, expected = reference.dense_bed_ek_minus_tk()
    se = per_real.std(ddof=1) / math.sqrt(len(per_real))
    # 4 standard errors across realisations, plus 1% for the first-order phase lag of the
    # integrator (w dt / 2 = 1.6e-3 rad changes |V|^2 by less than 1e-5) and collisional
    # momentum exchange with the noise, which the rigid-body estimate leaves out
    assert per_real.mean() == pytest.approx(expected, abs=4 * se + 0.01 * expected)


def test_a_blow_up_from_soft_contacts_names_the_stiffness():
    # contact.k = 10 (t_c = 0.6 tau, so dt = 5e-4 is t_c/1200: not the time step's fault) in a
    # dense shaken bed: grains overlap by several diameters; the error must name contact.k,
    # while the default stiffness keeps blaming run.dt (the soft-contact estimate stays below
    # the bound there: 0.13 against 0.18)
    cfg = tiny("inclusions.mode=none", "grains.phi=0.75", "contact.k=10.0", "contact.gamma=1.0", L=9.0)
    sim = Simulation(cfg, realisations=[0], device="cpu", relax=False)
    with pytest.raises(SimulationError) as e:
        sim.run(cycles=1)
    assert "likely cause: contact.k = 10.0 too soft" in str(e.value), str(e.value)
    assert soft_contact_cause(tiny("inclusions.mode=none")) is None


def test_an_overlap_at_a_heavy_intruder_names_the_intruders_collision_overlap():
    # closed form: two intruders meeting at v_rel = A0 omega + 12 sqrt(Lambda_x / (gamma_I M)) + 1
    # overlap by v_rel sqrt(M / (2 k)) of an intruder diameter (the undamped spring, mu = M / 2);
    # at the defaults (A0 = 1.5, M = 50, k = 2.5e4) 0.276 against contact.max_overlap = 0.2, and
    # under it at k = 1e5 (the k^-1/2 law docs/segregation.md measured at phi = 0.75)
    v_rel = 1.5 * 2 * math.pi + 12 * math.sqrt(50.0 / (20.0 * 50.0)) + 1.0
    delta = v_rel * math.sqrt(25.0 / 2.5e4) / 1.5
    mix = tiny("inclusions.mode=mixture", "inclusions.number=4", L=12.0)
    assert f"overlap by {delta:.3g} of their contact distance" in soft_contact_cause(mix, intruder=True)
    assert soft_contact_cause(mix) is None  # a grain's overlap keeps the grains' estimate (and dt)
    assert soft_contact_cause(tiny("inclusions.mode=mixture", "inclusions.number=4", "contact.k=1e5",
                                   "contact.gamma=66.0", L=12.0), intruder=True) is None
    assert soft_contact_cause(tiny("inclusions.mode=fixed"), intruder=True) is None  # pinned: they do not meet


def test_an_intruder_overlap_below_the_collision_estimate_names_both_causes():
    # the estimate is no bound (phi = 0.75, f = 0.2, A0 = 1.5 crossed 0.35 where it gives 0.276,
    # docs/segregation.md): where run.dt is named at a moving intruder, the estimate comes with
    # it, the same closed form as above; pinned intruders and grains get the time step alone
    v_rel = 1.5 * 2 * math.pi + 12 * math.sqrt(50.0 / (20.0 * 50.0)) + 1.0
    delta = v_rel * math.sqrt(25.0 / 2.5e4) / 1.5
    mix = tiny("inclusions.mode=mixture", "inclusions.number=4", "contact.max_overlap=0.35", L=12.0)
    assert soft_contact_cause(mix, intruder=True) is None
    note = intruder_collision_note(mix)
    assert note.startswith("; or an intruder collision") and f"overlap by {delta:.3g} of their" in note
    assert intruder_collision_note(tiny("inclusions.mode=fixed")) == ""
    assert intruder_collision_note(tiny("inclusions.mode=none")) == ""
