"""Shared fixtures: the Warp devices to test on (CPU always, CUDA when present), a tiny config,
and the loader of the repository's scripts (validation/, mpi/) as modules."""

import importlib.util
import os
from pathlib import Path

import pytest
import warp as wp

wp.config.quiet = True
if os.environ.get("WARPGRAN_TEST_CPU_LANES"):
    # CPU kernels run blocks of this many lanes, as CUDA's do: the chunk reductions'
    # multi-lane path (strided shares, a tree over lanes) is then tested without a GPU
    wp.config.enable_cpu_blocks = True
    from warpgran.engine import options, simulation

    simulation.DEFAULT_OPTIONS = options.EngineOptions(reduce_lanes=int(os.environ["WARPGRAN_TEST_CPU_LANES"]))
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() > 0 else [])
if os.environ.get("WARPGRAN_TEST_DEVICES"):
    DEVICES = os.environ["WARPGRAN_TEST_DEVICES"].split(",")


@pytest.fixture(params=DEVICES)
def device(request):
    """Each device test runs on the CPU and, where one exists, on CUDA."""
    return request.param


def tiny(*overrides, L=10.0, **kw):
    """A small validated config for fast tests (box 10 x 10, dt = 5e-4, no transient):
    :func:`warpgran.engine.reference.small_config`, which validation/ uses too."""
    from warpgran.engine.reference import small_config

    return small_config(*overrides, L=L)


def assert_same_measurements(cfg, device, options_a, options_b, steps=400):
    """Every accumulator of ``cfg`` (realisations 0 and 1) after ``steps`` steps is the same bit
    for bit under two :class:`~warpgran.engine.options.EngineOptions` (at least four of them)."""
    import numpy as np
    from warpgran.measure.observables.measurement import Measurement

    results = []
    for options in (options_a, options_b):
        m = Measurement(cfg, [0, 1], device=device, options=options)
        m.sim.run(steps=steps)
        results.append(m.results())
    a, b = results
    assert a.keys() == b.keys() and len(a) >= 4
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def tiny_toml(cycles=2, realisations=3, batch: int | None = 2, extra: str = "",
              sweep: str = '"inclusions.d" = [0.5, 1.0]') -> str:
    """A tiny fixed-pair ensemble config as TOML text: an 8 x 8 box at phi = 0.5, dt = 5e-4, one
    transient cycle, on the CPU; ``extra`` adds sections (before the sweep). ``cycles`` may be a
    ``"{cycles}"`` placeholder for ``str.format``."""
    run = f"dt = 5e-4\ntransient_cycles = 1\ncycles = {cycles}\nrealisations = {realisations}\n"
    run += (f"batch = {batch}\n" if batch is not None else "") + 'device = "cpu"\n'
    return (f'\n[box]\nL = 8.0\n[grains]\nphi = 0.5\n[inclusions]\nmode = "fixed"\n[run]\n{run}{extra}'
            f"[sweep]\n{sweep}\n")


def load_script(relpath: str):
    """A script of the repository (e.g. ``validation/soak.py``) imported as a module."""
    path = Path(__file__).resolve().parent.parent / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
