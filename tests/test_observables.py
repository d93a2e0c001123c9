"""On-device accumulators against numpy on the same synthetic states, and the measurement protocol."""

import numpy as np
import pytest

from warpgran.config import loading
from warpgran.config import sections
from warpgran.measure import analysis as an
from warpgran.measure import schema
from warpgran.measure.schema import REDUCTIONS
from warpgran.measure.observables.bed import BedEnergies
from warpgran.measure.observables.jumps import Jumps
from warpgran.measure.observables.measurement import Measurement, enabled_accumulators
from warpgran.measure.observables.pair_forces import PairForces
from warpgran.measure.observables.landscape import PairLandscape
from warpgran.measure.observables.profiles import Profiles
from warpgran.measure.observables.base import cycle_window, sample_step
from warpgran.engine.scene import SceneState
from conftest import tiny
from warpgran.engine.simulation import Simulation
from warpgran.engine.space import minimum_image_np

BASE = {"box.L": 10.0, "grains.phi": 0.2, "run.dt": 5e-4, "run.cycles": 4, "run.transient_cycles": 1,
        "run.realisations": 2, "run.device": "cpu", "run.precision": "float64",
        "inclusions.d_min": 1.0, "inclusions.d_max": 2.0}


def make_cfg(**over):
    o = dict(BASE)
    o.update({k.replace("__", "."): v for k, v in over.items()})
    return loading.load_config(None, overrides=o)


def set_clock(sim, step):
    sim.clock.assign(np.array([step], dtype=np.int64))


# ------------------------------------------------------------------ free-pair landscape


def landscape_np(x, L, nb, n_r, n_alpha):
    """Reference histograms of r = X_a - X_b from host positions (R, n, 2)."""
    r = minimum_image_np(x[:, 0] - x[:, 1], L)
    bw = L / nb
    ix = np.clip(np.floor((r[:, 0] + L / 2) / bw).astype(int), 0, nb - 1)
    iy = np.clip(np.floor((r[:, 1] + L / 2) / bw).astype(int), 0, nb - 1)
    hist = np.zeros((nb, nb), dtype=np.int64)
    np.add.at(hist, (ix, iy), 1)
    rn = np.hypot(r[:, 0], r[:, 1])
    ir = np.floor(rn / (L / (2 * n_r))).astype(int)
    a = np.arctan2(np.abs(r[:, 1]), np.abs(r[:, 0]))
    ia = np.clip(np.floor(a / (np.pi / 2) * n_alpha).astype(int), 0, n_alpha - 1)
    polar = np.zeros((len(r), n_r + 1, n_alpha), dtype=np.int64)
    for g in range(len(r)):
        polar[g, min(ir[g], n_r), ia[g]] += 1  # radial bin n_r: r >= L/2
    return hist, polar


def test_landscape_matches_numpy_and_is_gated():
    cfg = make_cfg(inclusions__mode="free", run__realisations=32, measure__landscape_bin=0.25,
                   measure__angle_bins=6, measure__sample_phase=0.3)
    sim = Simulation(cfg, relax=False)
    L = cfg.box.L
    rng = np.random.default_rng(1)
    x = sim.positions()
    x[:, :2] = rng.uniform(0.0, L, size=(sim.R, 2, 2))  # many pairs straddle the periodic edges
    sim.set_state(x=x)
    acc = PairLandscape(sim)
    s = sample_step(cfg, sim.rebuild_every)
    # the realised phase is the chunk end nearest the requested one (a tie is exactly half a chunk
    # away: compare in integer steps, where no rounding enters)
    assert abs(s - round(0.3 * sim.spc)) * 2 <= sim.rebuild_every
    first, end, s2 = cycle_window(cfg, sim.rebuild_every)
    assert s2 == s and first == cfg.run.transient_cycles * sim.spc + s and end == first + cfg.run.cycles * sim.spc
    for step in (s, first + sim.rebuild_every, end):
        set_clock(sim, step)  # transient, wrong phase, after the protocol: no sample
        acc.launch_chunk(sim)
    assert acc.results()["pair_landscape"].sum() == 0
    set_clock(sim, first)
    acc.launch_chunk(sim)
    geo = schema.landscape_geometry(L, 0.25)
    h_ref, p_ref = landscape_np(sim.positions(), L, geo["nb"], geo["n_r"], 6)
    res = acc.results()
    assert res["pair_landscape"].dtype == np.int64
    np.testing.assert_array_equal(res["pair_landscape"], h_ref)
    np.testing.assert_array_equal(res["pair_polar"], p_ref)
    assert res["pair_landscape"].sum() == sim.R and res["pair_polar"].sum() == sim.R


def test_landscape_every_samples_each_chunk_multiple_of_the_measured_cycles():
    cfg = make_cfg(inclusions__mode="free", run__realisations=3, run__cycles=2)
    S = Simulation(cfg, relax=False).rebuild_every
    spc = cfg.steps_per_cycle
    every = next(k * S for k in range(2, spc) if spc % (k * S) == 0)  # 80 at dt = 5e-4: a multiple of S dividing the cycle
    cfg = cfg.replace([f"measure.landscape_every={every}"])
    sim = Simulation(cfg, relax=False)
    acc = PairLandscape(sim)
    t0 = cfg.run.transient_cycles * sim.spc
    t1 = t0 + cfg.run.cycles * sim.spc
    sampled = [step for step in range(0, t1 + 3 * S, S) if t0 < step <= t1 and (step - t0) % every == 0]
    for step in range(0, t1 + 3 * S, S):  # every chunk end, transient and after the end included
        set_clock(sim, step)
        acc.launch_chunk(sim)
    assert len(sampled) == cfg.run.cycles * sim.spc // every
    assert acc.results()["pair_polar"].sum() == len(sampled) * sim.R
    with pytest.raises(sections.ConfigError, match="measure.landscape_every"):
        PairLandscape(Simulation(cfg.replace([f"measure.landscape_every={S + 1}"]), relax=False))


# ------------------------------------------------------------------ strip profiles


def profile_np(sim, ns, nu, cell, alpha):
    """Reference strip sums (R, ns, nu, 4) from host state."""
    L = sim.cfg.box.L
    x, v = sim.positions(), sim.velocities()
    m = sim.mass.reshape(sim.R, sim.n)
    area = np.pi * sim.diameter.reshape(sim.R, sim.n) ** 2 / 4
    k = sim.n_incl
    out = np.zeros((sim.R, ns, nu, 4))
    for g in range(sim.R):
        if k == 2:
            r = minimum_image_np(x[g, 1] - x[g, 0], L)
            e = r / np.linalg.norm(r)
            o = x[g, 0] + r / 2
        else:
            e = np.array([np.cos(alpha), np.sin(alpha)])
            o = x[g, 0]
        vg, mg = v[g, k:], m[g, k:]
        vcm = (mg[:, None] * vg).sum(0) / mg.sum()
        dx = minimum_image_np(x[g, k:] - o, L)
        s = dx @ e
        u = -dx[:, 0] * e[1] + dx[:, 1] * e[0]
        a = np.floor((s + ns * cell / 2) / cell).astype(int)
        b = np.floor((u + nu * cell / 2) / cell).astype(int)
        ok = (a >= 0) & (a < ns) & (b >= 0) & (b < nu)
        vals = np.stack([np.ones(len(s)), area[g, k:], 0.5 * mg * (vg**2).sum(1),
                         0.5 * mg * ((vg - vcm) ** 2).sum(1)], axis=1)
        np.add.at(out[g], (a[ok], b[ok]), vals[ok])
    return out


@pytest.mark.parametrize("mode", ["fixed", "single"])
def test_profiles_match_numpy(mode):
    cfg = make_cfg(inclusions__mode=mode, inclusions__d=1.0, inclusions__alpha=0.6, grains__phi=0.4,
                   measure__profile_cell=0.5, measure__profile_width=1.0)
    sim = Simulation(cfg, relax=False)
    rng = np.random.default_rng(2)
    x = sim.positions()
    x[:, sim.n_incl:] = rng.uniform(0, cfg.box.L, size=x[:, sim.n_incl:].shape)
    v = rng.normal(size=x.shape) * 2.0 + np.array([1.0, 0.0])
    sim.set_state(x=x, v=v)
    acc = Profiles(sim)
    start = cfg.run.transient_cycles * sim.spc
    set_clock(sim, start - sim.rebuild_every)  # transient: not sampled
    acc.launch_chunk(sim)
    set_clock(sim, start)
    acc.launch_chunk(sim)
    geo = schema.profile_geometry(cfg.box.L, 0.5, 1.0)
    ref = profile_np(sim, geo["ns"], geo["nu"], geo["cell"], 0.6)
    res = acc.results()
    np.testing.assert_allclose(res["profile"], ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(res["profile_samples"], np.ones(sim.R))
    assert ref[..., 0].sum() > 0  # the strip did catch grains


# ------------------------------------------------------------------ jumps and MSD


def test_jumps_and_msd_match_numpy():
    cfg = make_cfg(run__cycles=6, measure__jumps="on", measure__jump_range=1.0, measure__jump_bin=0.1,
                   measure__msd_max_lag=3)
    sim = Simulation(cfg, relax=False)
    L, R, k = cfg.box.L, sim.R, sim.n_incl
    acc = Jumps(sim)
    lags = schema.msd_lags(6, 3)
    np.testing.assert_array_equal(lags, [1, 2, 3])
    rng = np.random.default_rng(3)
    u = rng.uniform(0, L, size=(R, sim.n, 2)) + L * rng.integers(-3, 4, size=(R, sim.n, 2))
    first, _, s = cycle_window(cfg, sim.rebuild_every)
    assert s == 0 and first == (cfg.run.transient_cycles + 1) * sim.spc  # phase 0: end of each measured cycle
    U = []
    for c in range(cfg.run.cycles):
        if c:
            u = u + rng.normal(scale=0.4, size=u.shape)
        U.append(u.copy())
        img = np.floor(u / L)
        sim.set_state(x=u - L * img)
        sim.image.assign(img.reshape(-1, 2).astype(np.int32))
        set_clock(sim, first + c * sim.spc)
        acc.launch_chunk(sim)
        set_clock(sim, first + c * sim.spc + sim.rebuild_every)  # off-phase chunk end: ignored
        acc.launch_chunk(sim)
    U = np.stack(U)[:, :, k:]  # (cycles, R, N, 2)
    D = np.diff(U, axis=0)
    mom = np.zeros((R, 9))
    mom[:, 0] = D.shape[0] * D.shape[2]
    for j in range(4):
        mom[:, 1 + j] = (D[..., 0] ** (j + 1)).sum(axis=(0, 2))
        mom[:, 5 + j] = (D[..., 1] ** (j + 1)).sum(axis=(0, 2))
    geo = schema.jump_geometry(1.0, 0.1)
    J, nb = geo["J"], geo["nbin"]
    hxy = np.stack([np.histogram(D[..., a].ravel(), bins=nb, range=(-J, J))[0] for a in range(2)])
    habs = np.histogram(np.linalg.norm(D, axis=-1).ravel(), bins=nb // 2, range=(0, J))[0]
    # MSD with time origins at multiples of the longest lag T: origin(c) = floor((c - 1)/T) T
    T = 3
    msd = np.zeros((R, len(lags), 3))
    msd[:, :, 0] = lags
    for c in range(1, cfg.run.cycles):
        o = (c - 1) // T * T
        li = np.searchsorted(lags, c - o)
        msd[:, li, 1] += U.shape[2]
        msd[:, li, 2] += ((U[c] - U[o]) ** 2).sum(axis=(1, 2))
    res = acc.results()
    np.testing.assert_allclose(res["jump_moments"], mom, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(res["jump_hist_xy"], hxy)
    np.testing.assert_array_equal(res["jump_hist_abs"], habs)
    np.testing.assert_allclose(res["msd"], msd, rtol=1e-10)


# ------------------------------------------------------------------ scenes without grains


def inclusions_only(cfg, X):
    """A scene of two inclusions and no grains (not reachable through grains.phi)."""
    inc = cfg.inclusions
    return SceneState(x=np.asarray(X, dtype=np.float64), diameter=np.full(2, inc.diameter),
                      mass=np.full(2, inc.mass), gamma=np.full(2, inc.gamma), tray=np.zeros(2), n_incl=2)


def test_fixed_pair_without_grains_feels_no_force():
    cfg = make_cfg(inclusions__mode="fixed", inclusions__d=0.5, run__cycles=2, run__transient_cycles=0)
    c = cfg.box.L / 2
    sim = Simulation(cfg, scenes=[inclusions_only(cfg, [[c + 1.0, c], [c - 1.0, c]])] * 2, relax=False)
    accs = [PairForces(sim), BedEnergies(sim), Profiles(sim)]
    sim.observers.extend(accs)
    sim.run(cycles=2)
    pf = accs[0].results()["pair_forces"]
    assert np.all(pf[:, 0] == 2 * sim.spc)  # every step was sampled
    np.testing.assert_array_equal(pf[:, 1:], 0.0)  # no grains, no grain force, exactly
    assert np.all(np.isfinite(accs[1].results()["bed_energies"]))
    np.testing.assert_array_equal(accs[2].results()["profile"], 0.0)


def test_free_pair_without_grains_has_flat_landscape():
    """Two independent Brownian inclusions, started uniformly outside contact, stay uniform."""
    cycles, R = 12, 48
    cfg = make_cfg(inclusions__mode="free", inclusions__d_min=1.0, inclusions__d_max=2.0, run__cycles=cycles,
                   run__transient_cycles=0, run__realisations=R, measure__landscape_bin=0.5, measure__angle_bins=4)
    L = cfg.box.L
    rng = np.random.default_rng(4)
    scenes = []
    while len(scenes) < R:
        X = rng.uniform(0, L, size=(2, 2))
        if np.linalg.norm(minimum_image_np(X[0] - X[1], L)) > 1.6:
            scenes.append(inclusions_only(cfg, X))
    sim = Simulation(cfg, scenes=scenes, relax=False)
    acc = PairLandscape(sim)
    sim.observers.append(acc)
    sim.run(cycles=cycles)
    res = acc.results()
    assert res["pair_landscape"].sum() == R * cycles  # one sample per realisation and cycle
    rad = an.radial_density(res["pair_polar"], L, groups=R)
    m = rad["r"] > 2.0  # beyond contact (r = 1.5) and its bin
    # uniform relative position on the torus minus the excluded disc
    P0 = 1.0 / (L * L - np.pi * 1.5**2)
    z = (rad["P"][m] - P0) / rad["P_err"][m]
    # errors are jackknife over 48 independent realisations: chi^2 with dof = bins, within 5 sd
    dof = m.sum()
    assert np.sum(z**2) < dof + 5 * np.sqrt(2 * dof)
    ang = an.conditional_angular(res["pair_polar"], L, groups=R)
    zg = (ang["P_gt"] - 2 / np.pi) / ang["P_gt_err"]
    assert np.sum(zg**2) < 4 + 5 * np.sqrt(8)


# ------------------------------------------------------------------ protocol


def test_enabled_accumulators_follow_config():
    assert enabled_accumulators(make_cfg()) == [BedEnergies, Jumps]
    assert enabled_accumulators(make_cfg(inclusions__mode="free")) == [BedEnergies, PairLandscape]
    assert enabled_accumulators(make_cfg(inclusions__mode="fixed")) == [BedEnergies, PairForces, Profiles]
    assert enabled_accumulators(make_cfg(inclusions__mode="single", measure__profiles="off")) == [BedEnergies, PairForces]
    assert Jumps in enabled_accumulators(make_cfg(inclusions__mode="fixed", measure__jumps="on"))


def test_measurement_checkpoint_resumes_exactly_with_all_accumulators():
    cfg = make_cfg(box__L=8.0, grains__phi=0.3, run__cycles=4, inclusions__mode="free", inclusions__d_min=1.0,
                   inclusions__d_max=2.0, measure__jumps="on", measure__profiles="on", run__precision="float32")
    a = Measurement(cfg, [0, 1], device="cpu").advance()
    b = Measurement(cfg, [0, 1], device="cpu").advance(2)
    state = b.state_dict()
    c = Measurement(cfg, [0, 1], device="cpu")
    c.load_state_dict(state)
    c.advance()
    assert a.finished and c.finished
    ra, rc = a.results(), c.results()
    assert set(ra) == set(rc) and set(ra) <= set(REDUCTIONS)
    for k in ra:
        np.testing.assert_array_equal(ra[k], rc[k], err_msg=k)
        if REDUCTIONS[k] == "sum":
            assert ra[k].dtype == np.int64
        else:
            assert ra[k].shape[0] == 2
    assert ra["pair_landscape"].sum() == 2 * cfg.run.cycles
    assert ra["jump_moments"][:, 0].sum() == 2 * (cfg.run.cycles - 1) * cfg.n_grains


def test_pair_forces_read_once_per_chunk_equal_per_step_sums():
    """The chunk-end accumulator sums exactly the per-step forces the step kernel wrote.

    Host reference: after every chunk the ring holds that chunk's S steps (row = step % S);
    F_r and F_t are recomputed in float64 from them and summed in step order. The sums agree to
    1e-12 relative (float64 round-off of the same terms; the device may fuse multiply-adds).
    A partial chunk at the end (3 steps) checks that only its own rows are read.
    """
    cfg = make_cfg(inclusions__mode="fixed", inclusions__d=0.25, run__transient_cycles=0, run__cycles=1,
                   measure__blocks=4)
    sim = Simulation(cfg)
    acc = PairForces(sim)
    sim.observers.append(acc)
    S, L = sim.rebuild_every, cfg.box.L
    X = sim.positions()[:, :2]  # fixed inclusions: rhat constant
    rhat = minimum_image_np(X[:, 1] - X[:, 0], L)
    rhat /= np.linalg.norm(rhat, axis=-1, keepdims=True)
    that = np.stack([-rhat[:, 1], rhat[:, 0]], axis=-1)
    ref = np.zeros((sim.R, 5))  # count, F_r, F_t, F_r^2, F_t^2
    for steps in [S] * 5 + [3]:
        start = sim.step
        sim.run(steps=steps)
        ring = sim.force_grains_on_incl.numpy().astype(np.float64).reshape(S, sim.R, 2, 2)
        for step in range(start, start + steps):
            f = ring[step % S]
            df = f[:, 1] - f[:, 0]
            fr, ft = 0.5 * np.sum(df * rhat, axis=-1), np.sum(df * that, axis=-1)
            ref += np.stack([np.ones(sim.R), fr, ft, fr * fr, ft * ft], axis=-1)
        np.testing.assert_allclose(sim.inclusion_grain_forces(), ring[(sim.step - 1) % S].reshape(sim.R, 2, 2))
    pf = acc.results()["pair_forces"]
    assert np.all(pf[:, 0] == 5 * S + 3)
    np.testing.assert_allclose(pf[:, [5, 6, 7, 8]], ref[:, 1:], rtol=1e-12, atol=1e-9)
    assert np.all(np.abs(ref[:, 1]) > 0)  # grains did push on the pair


def test_field_every_samples_every_phase_alike_even_for_a_prime_chunk_count():
    from warpgran.measure.observables.base import field_every

    cfg = make_cfg()
    assert field_every(cfg, 16) == 80  # spc 2000 = 125 chunks of 16: 25 samples a cycle
    # spc 5080 = 127 chunks of 40 (a prime): the only divisor with <= 32 samples is the whole cycle,
    # which would sample phase 0 only (the stability map met it at k = 1e4, dt = t_c/100)
    cfg = make_cfg(run__dt=1.0 / 5080)
    assert field_every(cfg, 40) == 40


def test_inclusion_forces_after_evaluate_then_run_are_the_last_steps(device):
    # a graph replay runs no Python, so run() itself must forget that evaluate_forces came last
    cfg = make_cfg(inclusions__mode="fixed", inclusions__d=0.25, run__transient_cycles=0, run__cycles=1,
                   run__device=device)
    sim = Simulation(cfg, device=device)
    sim.observers.append(PairForces(sim))
    S = sim.rebuild_every
    sim.run(steps=2 * S)  # warm: captures the chunk graph on CUDA
    sim.evaluate_forces()
    sim.run(steps=2 * S)  # full chunks only: graph replays on CUDA
    ring = sim.force_grains_on_incl.numpy().astype(np.float64)
    np.testing.assert_array_equal(sim.inclusion_grain_forces(), ring[(sim.step - 1) % S].reshape(sim.R, 2, 2))



def _psi6_reference(x, sigma, L, reach):
    # brute force in float64: psi_6 per grain over the grains within reach (s_j + s_k)/2
    d = x[None, :, :] - x[:, None, :]
    d -= L * np.round(d / L)
    r = np.linalg.norm(d, axis=-1)
    nb = (r < reach * 0.5 * (sigma[:, None] + sigma[None, :])) & ~np.eye(len(x), dtype=bool)
    z = np.where(nb, np.exp(6j * np.arctan2(d[..., 1], d[..., 0])), 0.0).sum(axis=1)
    cnt = nb.sum(axis=1)
    psi = np.where(cnt > 0, z / np.maximum(cnt, 1), 0.0)
    return abs(psi.mean()), np.abs(psi).mean(), np.angle(psi.mean()) / 6.0


def test_bond_order_of_a_lattice_and_of_a_gas_against_brute_force():
    # realisation 0: a 7 x 8 triangular lattice in a box of side 8 (row spacing 1, columns 8/7
    # apart: 1 % from an undistorted lattice, bond angles 60.3 instead of 60 degrees), so
    # psi_6 = 0.9998 for every grain and its bonds lie along e_x (director 0); realisation 1: a
    # random gas; realisation 2: the lattice turned by 90 degrees (x and y swapped), bonds along
    # e_y, so director +-pi/6 (6 theta_6 = pi: the sign is float rounding's). All against a float64
    # brute force; 1e-5 allows for the kernel's float32 positions (bond angles to ~1e-7 rad)
    from warpgran.measure.observables.bed import ORDER_REACH, BondOrder

    cfg = tiny("inclusions.mode=none", "grains.phi=0.6872", "grains.polydispersity=0.0", "measure.order=on",
               L=8.0)
    sim = Simulation(cfg, realisations=[0, 1, 2], device="cpu", relax=False)
    assert sim.n == 56
    acc = BondOrder(sim)
    k = np.arange(56)
    lattice = np.stack([(k % 7 + 0.5 * ((k // 7) % 2) + 0.25) * 8.0 / 7.0, (k // 7) + 0.5], axis=1)
    gas = np.random.default_rng(2).uniform(0.0, 8.0, size=(56, 2))
    sim.set_state(x=np.stack([lattice, gas, lattice[:, ::-1]]))
    acc.launch_chunk(sim)
    s = acc.results()["bond_order_series"]
    assert s.shape[-1] == 4 and (s[:, 0, 0] == 0.0).all()  # step 0 is a series point
    x = sim.positions()
    for g in (0, 1, 2):
        glob, loc, director = _psi6_reference(x[g], np.ones(56), 8.0, ORDER_REACH)
        assert abs(s[g, 0, 1] - glob) < 1e-5 and abs(s[g, 0, 2] - loc) < 1e-5, (g, s[g, 0], glob, loc)
        if g != 1:
            # a director off the +-pi/6 branch cut compares directly, one on it modulo pi/3
            gap = (s[g, 0, 3] - director + np.pi / 6) % (np.pi / 3) - np.pi / 6
            assert abs(gap) < 1e-5, (g, s[g, 0, 3], director)
    assert s[0, 0, 1] > 0.999 and s[0, 0, 2] > 0.999 and s[2, 0, 1] > 0.999
    assert abs(s[0, 0, 3]) < 1e-5 and abs(abs(s[2, 0, 3]) - np.pi / 6) < 1e-5
    assert s[1, 0, 1] < 0.5  # no orientational order in a gas: |Psi_6| ~ N^-1/2 = 0.13


def test_intruder_frames_are_the_intruders_positions_at_their_cycles():
    # a mixture run cycle by cycle: after cycle k the frame of that cycle holds the intruders'
    # wrapped positions as float32 (the frames are copies, so exactly), and the frame cycles are
    # intruder_every, 2 intruder_every, ... transient included
    cfg = loading.load_config(None, ["inclusions.mode=mixture", "inclusions.number=5", "box.L=10.0", "grains.phi=0.4",
                                     "run.dt=5e-4", "run.transient_cycles=1", "run.cycles=3", "run.device=cpu",
                                     "measure.intruder_every=2"])
    assert list(schema.frame_cycles(4, 2)) == [2, 4] and list(schema.frame_cycles(450, 0)) == list(range(4, 451, 4))
    m = Measurement(cfg, [0, 1], device="cpu")
    seen = []
    for cycle in range(1, 5):
        m.advance(1)
        if cycle % 2 == 0:
            seen.append(m.sim.positions()[:, :5].astype(np.float32))
    frames = m.results()["intruder_frames"]
    assert frames.shape == (2, 2, 5, 2) and frames.dtype == np.float32
    np.testing.assert_array_equal(frames, np.stack(seen, axis=1))
    assert not np.array_equal(frames[:, 0], frames[:, 1])  # the intruders moved
