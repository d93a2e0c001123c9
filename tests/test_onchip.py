"""The on-chip path (warpgran.onchip): the same trajectory and the same measurements as the fused
step kernel's launch per step, bit for bit where the arithmetic is the same."""

import numpy as np
import pytest
import warp as wp

from conftest import assert_same_measurements, tiny
from warpgran.engine.simulation import Simulation
from warpgran.engine.faults import SimulationError
from warpgran.engine import onchip
from warpgran.engine.options import EngineOptions


def _state(sim):
    return dict(x=sim.positions(unwrapped=True), v=sim.velocities(), f=sim.contact_forces(),
                fg=sim.inclusion_grain_forces(), clocks=sim.clocks.numpy(), status=sim.status.numpy())


def _run(cfg, options, device, steps):
    sim = Simulation(cfg, realisations=[0, 3], device=device, options=options)
    sim.run(steps=steps)
    return _state(sim), sim


def _assert_same(a, b):
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


MODES = {"none": [], "fixed": ["inclusions.d=0.25"], "free": ["inclusions.d_min=0.5", "inclusions.d_max=2.0"],
         "mixture": ["inclusions.number=6"]}


def _lists(sim):
    # each particle's Verlet list, as (count, the listed indices in order)
    count, nbr = sim.lists[0].count.numpy(), sim.lists[0].nbr.numpy()
    return [(int(c), tuple(nbr[: min(c, nbr.shape[0]), i])) for i, c in enumerate(count)]


@pytest.mark.parametrize("where", ["grid", "block"])
@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("mode", list(MODES))
def test_onchip_trajectory_is_the_fused_kernels_bit_for_bit(device, mode, precision, where):
    # the same neighbour_sum in list order and the same advance(), so the same arithmetic: 5
    # list intervals and a remainder of 3 steps (an odd chunk, which ends in the other buffer)
    # of a chaotic bed would amplify any difference in the last bit. With the list built in the
    # block, the last interval's lists must also be the HashGrid path's entry for entry
    cfg = tiny(f"inclusions.mode={mode}", *MODES[mode], "grains.phi=0.75", f"run.precision={precision}", L=9.0)
    ref, sim = _run(cfg, EngineOptions(), device, steps=5 * 20 + 3)
    assert sim.rebuild_every < 5 * 20 + 3  # several launches of the on-chip kernel below
    got, other = _run(cfg, EngineOptions(path="onchip", onchip_list=where), device, steps=5 * 20 + 3)
    _assert_same(ref, got)
    assert not np.array_equal(ref["x"][0], ref["x"][1])  # and the two realisations do differ
    if where == "block":
        assert _lists(other) == _lists(sim)
        np.testing.assert_array_equal(other.lists[0].x_ref.numpy(), sim.lists[0].x_ref.numpy())


def test_onchip_blocks_of_several_lanes_give_the_same_trajectory():
    # Warp's CPU blocks run real lanes (fibers) with real barriers: 7 lanes for 60-odd particles
    # (several particles per lane, idle lanes in the last round) and one lane per particle must
    # both give the one-lane trajectory bit for bit; a missing barrier would let a lane read a
    # position another has already advanced
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=1.0", "grains.phi=0.7", L=8.0)
    ref, sim = _run(cfg, EngineOptions(path="onchip"), "cpu", steps=43)
    assert sim.n > 7 * 8
    enabled = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        for lanes in (7, None):
            for where in ("grid", "block"):  # the block's list: a counting sort with atomics, then the cells
                got, other = _run(cfg, EngineOptions(path="onchip", onchip_lanes=lanes, onchip_list=where), "cpu",
                                  steps=43)
                assert other.onchip.lanes == (lanes or sim.n)
                _assert_same(ref, got)
    finally:
        wp.config.enable_cpu_blocks = enabled


def test_onchip_measurements_are_the_fused_kernels(device):
    # every accumulator of a fixed pair (pair forces from the force ring, bed energies, profiles,
    # landscape) sees the same states at its chunk ends, so its sums are the same bit for bit
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=2.0", "grains.phi=0.6", "run.realisations=2", L=9.0)
    assert_same_measurements(cfg, device, EngineOptions(path="hashgrid"), EngineOptions(path="onchip"))


def test_a_realisation_too_large_for_one_block_is_refused_with_its_size():
    # 3.9e3 particles in float64 need 8 x 8 bytes each, 250 KB: over the 200 KB budget
    assert onchip.fits(975, wp.float32) and onchip.fits(3900, wp.float32) and not onchip.fits(3900, wp.float64)
    assert onchip.shared_limit("cpu") == onchip.SHARED_BUDGET  # on CUDA also the card's own limit
    # the byte counts Warp's sm_90 compile of the kernel gave (its dynamic tiles from the
    # module's .meta, 2026-12-24, no GPU: 46832 at n = 975 and 187120 at n = 3898 with the grid's
    # list; with the block's own list and its counting sort 61136 at n = 975 and 244896 at
    # n = 3898 (cells 18 and 37), plus wp.tile_scan_exclusive's static buffers, 1440 bytes at
    # n = 975 (cuobjdump -res-usage: static shared 6432 bytes, against 13184 with the bitonic sort's
    # 8192: 13184 - 8192 + 1440), a copy of the 324 counts, 32 warp sums and an offset): variant A
    # at n = 975 in float32, and the block's
    # own list at L = 32 and L = 64, which does not fit (auto takes the grid's list there anyway)
    assert onchip.shared_bytes(975, wp.float32) == 46832
    assert onchip.shared_bytes(975, wp.float32, cells=18) == 61136 + 1440
    assert onchip.shared_bytes(3898, wp.float32) == 187120
    assert onchip.shared_bytes(3898, wp.float32, cells=37) == 244896 + 5488 + 144
    assert onchip.fits(3898, wp.float32) and not onchip.fits(3898, wp.float32, cells=37)
    cfg = tiny("grains.phi=0.75", "run.precision=float64", L=64.0)
    with pytest.raises(SimulationError, match="run.engine = .onchip.: a realisation of .* shared memory.*hashgrid"):
        Simulation(cfg, realisations=[0], device="cpu", relax=False, options=EngineOptions(path="onchip"))
    # L = 128 (about 15600 grains, 500 KB of tiles in float32) fits in neither precision: auto
    # takes the HashGrid path, and the block's own list (more tiles still) is refused alike
    big = tiny("grains.phi=0.75", L=128.0)
    assert Simulation(big, realisations=[0], device="cpu", relax=False).path == "hashgrid"
    for where in ("grid", "block"):
        with pytest.raises(SimulationError, match=r"a realisation of 1[56]\d{3} particles needs"):
            Simulation(big, realisations=[0], device="cpu", relax=False,
                       options=EngineOptions(path="onchip", onchip_list=where))


def test_an_observer_that_samples_every_step_is_refused_on_chip():
    class EveryStep:
        chunk_only = False

        def launch_step(self, sim):
            pass

        def launch_chunk(self, sim):
            pass

    sim = Simulation(tiny(L=8.0), realisations=[0], device="cpu", options=EngineOptions(path="onchip"))
    sim.observers.append(EveryStep())
    with pytest.raises(SimulationError, match="EveryStep must sample at chunk ends"):
        sim.run(steps=40)


def test_engine_options_name_the_bad_field():
    with pytest.raises(ValueError, match="EngineOptions.path = 'gpu'"):
        EngineOptions(path="gpu")
    with pytest.raises(ValueError, match="EngineOptions.onchip_lanes = 2048"):
        EngineOptions(onchip_lanes=2048)
    with pytest.raises(ValueError, match="EngineOptions.onchip_list = 'cells': expected one of auto, grid, block"):
        EngineOptions(onchip_list="cells")


def test_a_box_of_side_64_runs_on_chip_in_float32():
    # L = 64 (about 3900 grains at phi = 0.75, 125 KB of tiles) fits one block in float32: on a
    # GPU four particles a lane; here one lane, bit for bit the HashGrid path's over two chunks
    cfg = tiny("grains.phi=0.75", L=64.0)
    runs = []
    for path in ("hashgrid", "onchip"):
        sim = Simulation(cfg, realisations=[0], device="cpu", options=EngineOptions(path=path))
        sim.run(steps=2 * sim.rebuild_every)
        runs.append(_state(sim))
    assert runs[0]["x"].shape[1] > 3800 and onchip.fits(runs[0]["x"].shape[1], wp.float32)
    _assert_same(*runs)


def _cycle_means(cfg, engine, device, cycles, transient):
    # per realisation, the time average over cycle ends of the grains' (e_k, t_k) and of the
    # radial grain force on inclusion a (along a -> b, positive apart; 0 without inclusions)
    sim = Simulation(cfg.replace({"run.engine": engine}), device=device)
    sim.run(cycles=transient)
    rows = []
    for _ in range(cycles):
        sim.run(cycles=1)
        ek, tk = sim.grain_kinetic_energies()
        fr = np.zeros(sim.R)
        if sim.n_incl == 2:
            x = sim.positions()
            u = x[:, 0] - x[:, 1]
            u /= np.linalg.norm(u, axis=1)[:, None]
            fr = np.sum(sim.inclusion_grain_forces()[:, 0] * u, axis=1)
        rows.append(np.stack([ek, tk, fr], axis=1))
    return np.mean(rows, axis=0)  # (R, 3)


@pytest.mark.parametrize("mode", ["none", "fixed"])
def test_onchip_statistics_agree_where_bits_may_not(device, mode):
    # on CUDA the compiler may contract a*b + c differently in the two kernels, so the check is
    # statistical: independent seeds (run.seed 1 and 2), 24 realisations x 12 cycles after 4,
    # and each mean's difference within 4 combined standard errors (across realisations; a
    # false alarm 6e-5 per observable if the paths agree)
    if device == "cpu":
        pytest.skip("bit for bit on the CPU (test_onchip_trajectory_is_the_fused_kernels_bit_for_bit)")
    extra = ["inclusions.d=0.0"] if mode == "fixed" else []
    cfg = tiny(f"inclusions.mode={mode}", *extra, "grains.phi=0.6", "run.realisations=24", L=12.0)
    a = _cycle_means(cfg.replace({"run.seed": 1}), "hashgrid", device, cycles=12, transient=4)
    b = _cycle_means(cfg.replace({"run.seed": 2}), "onchip", device, cycles=12, transient=4)
    se = np.sqrt(a.var(axis=0, ddof=1) / len(a) + b.var(axis=0, ddof=1) / len(b))
    for k, name in enumerate(["e_k", "t_k", "F_r(contact)"][: 3 if mode == "fixed" else 2]):
        assert abs(a[:, k].mean() - b[:, k].mean()) < 4 * se[k], name
