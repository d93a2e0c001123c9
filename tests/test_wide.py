"""The wide step (warpgran.engine.wide): a particle's contacts over several warps and its noise in
a warp of its own give the fused step kernel's trajectory and measurements bit for bit."""

import numpy as np
import pytest
import warp as wp

from conftest import assert_same_measurements, tiny
from warpgran.engine import wide
from warpgran.engine.integrate import StepVariant
from warpgran.engine.options import EngineOptions
from warpgran.engine.simulation import Simulation

MODES = {"none": [], "fixed": ["inclusions.d=0.25"], "free": ["inclusions.d_min=0.5", "inclusions.d_max=2.0"],
         "mixture": ["inclusions.number=6"]}


def _run(cfg, options, device, steps):
    sim = Simulation(cfg, realisations=[0, 3], device=device, options=options)
    sim.run(steps=steps)
    state = dict(x=sim.positions(unwrapped=True), v=sim.velocities(), f=sim.contact_forces(),
                 fg=sim.inclusion_grain_forces(), clocks=sim.clocks.numpy(), status=sim.status.numpy())
    return state, sim


def _assert_same(a, b):
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("mode", list(MODES))
def test_the_wide_step_is_the_fused_kernels_trajectory_bit_for_bit(device, mode, precision):
    # the same pair terms, summed in list order, and the same integrator with the same noise:
    # 5 list intervals and 3 steps of a dense bed (chaotic: a last-bit difference would grow) with
    # 3 contact warps, so lists of up to max_neighbors rows take several rounds of the warps
    cfg = tiny(f"inclusions.mode={mode}", *MODES[mode], "grains.phi=0.75", f"run.precision={precision}", L=9.0)
    ref, sim = _run(cfg, EngineOptions(), device, steps=5 * 20 + 3)
    got, other = _run(cfg, EngineOptions(contact_warps=3), device, steps=5 * 20 + 3)
    assert other.wide is not None and sim.wide is None
    assert other.lists[0].capacity > 3  # rounds > 1
    assert other.lists[0].count.numpy().max() > 3  # and some lists use them
    _assert_same(ref, got)
    assert not np.array_equal(ref["x"][0], ref["x"][1])  # and the two realisations do differ


@pytest.mark.parametrize("overlap", [False, True])
def test_the_wide_step_takes_the_overlapped_rebuild(overlap):
    # the overlapped rebuild's first step of a half copies x(n) and checks it against its list:
    # the wide step does both as the fused kernel does
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=1.0", "grains.phi=0.7", L=8.0)
    ref, _ = _run(cfg, EngineOptions(overlap=overlap), "cpu", steps=47)
    got, sim = _run(cfg, EngineOptions(overlap=overlap, contact_warps=2), "cpu", steps=47)
    assert sim.overlap == overlap
    _assert_same(ref, got)


def test_blocks_of_real_lanes_give_the_same_trajectory():
    # Warp's CPU blocks run a block's threads as real lanes with real barriers: a barrier missing
    # between the contact warps' terms and the noise warp's sums would let it read stale terms
    cfg = tiny("inclusions.mode=free", "inclusions.d_min=0.5", "inclusions.d_max=2.0", "grains.phi=0.75", L=9.0)
    ref, _ = _run(cfg, EngineOptions(), "cpu", steps=43)
    enabled = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        got, sim = _run(cfg, EngineOptions(contact_warps=2), "cpu", steps=43)
        assert wide.lanes(2, "cpu") == 96
    finally:
        wp.config.enable_cpu_blocks = enabled
    _assert_same(ref, got)


def test_the_wide_steps_measurements_are_the_fused_kernels(device):
    # the accumulators see the same states (pair forces from the force ring, energies, profiles)
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=2.0", "grains.phi=0.6", "run.realisations=2", L=9.0)
    assert_same_measurements(cfg, device, EngineOptions(), EngineOptions(contact_warps=4))


def test_the_wide_step_is_the_dynamics_only_and_its_warps_are_bounded():
    with pytest.raises(ValueError, match="dynamics only"):
        wide.wide_step_kernel(wp.float32, StepVariant(track_overlap=True), 2, 8)
    with pytest.raises(ValueError, match="contact_warps = 32"):
        wide.wide_step_kernel(wp.float32, StepVariant(), 32, 8)
    with pytest.raises(ValueError, match="EngineOptions.contact_warps = -1: expected 0 to 31"):
        EngineOptions(contact_warps=-1)
    assert wide.block_threads(31) == 1024 and wide.blocks(975) == 31


def test_the_on_chip_path_ignores_contact_warps():
    # the wide step is the HashGrid path's; on chip each realisation's block runs its own steps
    cfg = tiny("grains.phi=0.7", L=8.0)
    sim = Simulation(cfg, realisations=[0], device="cpu", options=EngineOptions(path="onchip", contact_warps=2))
    assert sim.wide is None and sim.onchip is not None
