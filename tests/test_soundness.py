"""Long-run soundness: tray phase after 6e6 cycles, Philox counter words, wrapping, float64 sums.

The paper's longest conditions run 6e6 tray cycles (docs/model.md), i.e. 1.2e10 steps at dt = 5e-4
and more at smaller dt: far beyond 2^32. What must hold there, checked here without running
that long (the device clock is set to a huge step through ``load_state_dict``):

* the tray phase is an exact integer count of steps, so one step from step 6e6 spc + k equals
  one step from step k bitwise (same state, noise off);
* the noise counter uses both 32-bit words of the step: draws 2^32 steps apart differ, and
  the noise actually applied by the kernel equals the host Philox reference at steps past 2^32;
* positions stay in [0, L) and their image counters consistent over a run of many cycles;
* the float64 accumulators lose nothing that matters over ~1e7 samples.
"""

import math

import numpy as np
import pytest
import warp as wp

from conftest import tiny
from warpgran.engine.integrate import tray_velocity
from warpgran.engine.noise import DYNAMICS_STREAM, gaussian_pair_np, philox4x32_10_np, realisation_key
from warpgran.measure.observables.measurement import Measurement
from warpgran.measure.observables.base import field_every
from warpgran.engine.simulation import Simulation

CYCLES_6E6 = 6_000_000


def _one_step_from(sim, state, step):
    s = dict(state)
    s["clock"] = np.array([step], dtype=np.int64)
    sim.load_state_dict(s)
    sim.run(steps=1)
    assert sim.step == step + 1
    return sim.velocities(), sim.positions(), sim.contact_forces()


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_tray_phase_after_6e6_cycles_is_exact(precision):
    cfg = tiny("noise.Lambda_x=0.0", "noise.Lambda_y=0.0", "drive.A0=1.5", "grains.phi=0.7",
               "run.realisations=1", f"run.precision={precision}")
    sim = Simulation(cfg, device="cpu")
    spc = sim.spc
    sim.run(steps=37)  # a state with contacts and velocities
    state = sim.state_dict()
    big = CYCLES_6E6 * spc
    assert big > 2**33  # the int64 clock is past both 32-bit words
    for k in (0, 1, 777, spc // 4, spc - 1):
        v0, x0, _ = _one_step_from(sim, state, k)
        v1, x1, f1 = _one_step_from(sim, state, big + k)
        assert np.array_equal(v0, v1) and np.array_equal(x0, x1), f"step {k}: phase lost after 6e6 cycles"
        # the update really used v_s(t_k): it equals the host formula in float64 up to float32 rounding
        c = sim.consts.numpy().astype(np.float64)  # (a, a/gamma, c, s) per particle, as the kernel has them
        v_before = state["v"].astype(np.float64)
        vs = tray_velocity(big + k, spc, cfg.drive.A0)
        target = np.stack([c[:, 3] * vs, np.zeros(len(c))], axis=1)
        expect = v_before + c[:, :1] * (target - v_before) + c[:, 1:2] * f1.reshape(-1, 2)
        # float32: a few roundings of |v| <~ 30 give <~ 1e-5 absolute; float64 ~1e-13
        atol = 2e-5 if precision == "float32" else 1e-11
        np.testing.assert_allclose(v1.reshape(-1, 2), expect, rtol=0, atol=atol)
    # and the test can see a phase error: one step later in the cycle is a different update
    v_next, _, _ = _one_step_from(sim, state, big + 778)
    v_here, _, _ = _one_step_from(sim, state, big + 777)
    assert not np.array_equal(v_next, v_here)


def _free_noise_run(sim, state, start, steps):
    """The normals the kernel applied at steps start .. start+steps-1, recovered from v (R=1).

    With A0 = 0 the update is v' = v - a v + (a/gamma) F + c (sqrt(Lx) z_x, sqrt(Ly) z_y); F is
    the force of the step's start (sim.contact_forces() after the step).
    """
    cfg = sim.cfg
    c = sim.consts.numpy().astype(np.float64)
    s = dict(state)
    s["clock"] = np.array([start], dtype=np.int64)
    sim.load_state_dict(s)
    amp = c[:, 2:3] * np.sqrt([cfg.noise.Lambda_x, cfg.noise.Lambda_y])
    z = np.empty((steps, sim.n, 2))
    v = sim.velocities()[0]
    for n in range(steps):
        sim.run(steps=1)
        v_new = sim.velocities()[0]
        f = sim.contact_forces()[0]
        z[n] = (v_new - (1.0 - c[:, :1]) * v - c[:, 1:2] * f) / amp
        v = v_new
    return z


def _host_normals(cfg, steps, n):
    key = realisation_key(cfg.run.seed, 0)
    S, P = np.meshgrid(np.asarray(steps, dtype=np.uint64), np.arange(n, dtype=np.uint64), indexing="ij")
    ctr = np.stack([S & 0xFFFFFFFF, S >> np.uint64(32), P, np.full_like(P, DYNAMICS_STREAM)], axis=-1).astype(np.uint32)
    return gaussian_pair_np(philox4x32_10_np(ctr, key), cfg.run.precision)


def test_applied_noise_uses_the_high_step_word_and_never_repeats():
    cfg = tiny("grains.phi=0.05", "drive.A0=0.0", "run.realisations=1", "run.dt=1e-3")
    sim = Simulation(cfg, device="cpu")
    state = sim.state_dict()
    M = 400
    low = _free_noise_run(sim, state, 0, M)
    high = _free_noise_run(sim, state, 2**32 - M // 2, M)  # crosses the 2^32 boundary mid-run
    far = _free_noise_run(sim, state, 7 * 2**32, M)
    # the kernel applied exactly the host Philox draws of counter (step lo, step hi, particle, stream):
    # float32 Box-Muller agrees with the reference to ~1e-5 (test_noise), and recovering z from v costs
    # a float32 rounding of |v| ~ 2 over an amplitude c sqrt(Lambda) ~ 0.2: ~1e-6 relative
    for z, start in ((low, 0), (high, 2**32 - M // 2), (far, 7 * 2**32)):
        np.testing.assert_allclose(z, _host_normals(cfg, np.arange(start, start + M), sim.n), atol=5e-5)
    # a 32-bit counter would replay steps 0..M/2 right after 2^32, and all of them at 7 * 2^32:
    # then these correlations would be 1; independent draws give |rho| < 5/sqrt(samples)
    n_s = (M // 2) * sim.n * 2
    after = high[M // 2:].ravel()
    assert abs(np.corrcoef(low[: M // 2].ravel(), after)[0, 1]) < 5 / math.sqrt(n_s)
    assert abs(np.corrcoef(low.ravel(), far.ravel())[0, 1]) < 5 / math.sqrt(2 * n_s)
    # serial correlation of one long applied stream, lags 1..5: |rho| < 5/sqrt(n)
    zz = np.concatenate([low, high, far]).transpose(1, 2, 0).reshape(-1, 3 * M)
    for lag in range(1, 6):
        a, b = zz[:, :-lag].ravel(), zz[:, lag:].ravel()
        assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(a.size)


def test_positions_stay_wrapped_and_images_consistent_over_many_cycles():
    cfg = tiny("grains.phi=0.7", "drive.A0=1.5", "run.realisations=1", "run.dt=1e-3")
    sim = Simulation(cfg, device="cpu")
    L = cfg.box.L
    cycles = 20
    wrapped, unwrapped = [], []
    for _ in range(cycles):
        sim.run(cycles=1)
        x = sim.positions()[0]
        assert np.all(x >= 0.0) and np.all(x < L), "a position left [0, L)"
        wrapped.append(x)
        unwrapped.append(sim.positions(unwrapped=True)[0])
    U = np.array(unwrapped)
    # images and wrapped positions agree: unwrapped - L * floor(unwrapped / L) is the wrapped position
    # (float32 positions: |x| <~ 30 rounds to ~2e-6)
    np.testing.assert_allclose(U - L * np.floor(U / L), np.array(wrapped), atol=1e-5)
    # a missed or doubled image update would show as a one-cycle jump of L = 10; a grain moves
    # about A0 + thermal spread per cycle (< 4 here)
    assert np.abs(np.diff(U, axis=0)).max() < L / 2
    # no drift of the centre of mass beyond its diffusion: contact forces cancel pairwise, so the
    # grains' CM is a Langevin particle of drag G = sum gamma_i and noise 2 Lambda N: D = Lambda N / G^2;
    # sampled at the same tray phase each cycle the periodic part cancels. Bound: 5 standard deviations.
    m = sim.mass
    G = sim.gamma.sum()
    cm = (m[:, None] * U).sum(axis=1) / m.sum()
    span = cycles - 5  # from cycle 5 (past the start-up) to the end
    for axis, lam in ((0, cfg.noise.Lambda_x), (1, cfg.noise.Lambda_y)):
        sd = math.sqrt(2.0 * lam * sim.n / G**2 * span)
        assert abs(cm[-1, axis] - cm[4, axis]) < 5 * sd


def test_set_state_wraps_into_the_half_open_box():
    cfg = tiny("grains.phi=0.05", "drive.A0=0.0", "run.realisations=1")
    sim = Simulation(cfg, device="cpu")
    x = sim.positions()
    x[0, 0, 0] = cfg.box.L - 1e-9
    x[0, 1, 1] = -1e-9
    sim.set_state(x=x)
    assert np.all(sim.positions() < cfg.box.L)


def test_bed_accumulators_equal_float64_sums_of_the_samples():
    cfg = tiny("grains.phi=0.7", "drive.A0=1.5", "run.cycles=1", "run.transient_cycles=0")
    m = Measurement(cfg, [0, 1], device="cpu")
    sim = m.sim
    bed = next(a for a in m.accumulators if hasattr(a, "acc") and a.acc.shape[1] == 5)
    assert bed.acc.dtype == wp.float64
    S = sim.rebuild_every
    every = field_every(cfg, S)
    host = np.zeros((sim.R, 3))
    while not m.finished:
        sim.run(steps=S)  # one chunk: the accumulator samples at its end when it is a sample step
        if sim.step % every == 0:
            ek, tk = sim.grain_kinetic_energies()
            host += np.stack([np.ones(sim.R), ek, tk], axis=1)
    acc = m.results()["bed_energies"]
    assert np.array_equal(acc[:, 0], host[:, 0]) and acc[0, 0] == sim.spc // every
    # the same float32 velocities summed in float64 in another order: agreement to ~N eps ~ 1e-14;
    # a float32 accumulator would be off by ~1e-7 sqrt(samples) ~ 1e-6
    np.testing.assert_allclose(acc[:, 1:3], host[:, 1:], rtol=1e-12)


def test_float64_accumulation_of_1e7_float32_samples_loses_less_than_1e_9():
    rng = np.random.default_rng(7)
    n = 10_000_000
    samples = (22.0 * rng.gamma(4.0, 0.25, n)).astype(np.float32)  # e_k-like positive float32 samples
    exact = math.fsum(samples.astype(np.float64))  # correctly rounded sum of the float32 values
    seq64 = np.cumsum(samples, dtype=np.float64)[-1]  # one running float64 sum, as the accumulators do
    seq32 = np.cumsum(samples, dtype=np.float32)[-1]
    # worst-case bound for n positive terms: (n - 1) u = 1.1e-9 (u = 2^-53); rounding errors of a
    # running sum are near random, so the actual error is ~sqrt(n) u ~ 1e-12
    assert abs(seq64 - exact) / exact < 1e-9
    # the same sum in float32 is wrong in the 3rd-4th digit: the check can tell the two apart
    assert abs(float(seq32) - exact) / exact > 1e-4
