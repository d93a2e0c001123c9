"""The chunk reductions (bed energies, jumps, profiles) with many lanes per realisation, as on CUDA.

On the CPU a tiled launch has one lane per block unless ``wp.config.enable_cpu_blocks`` is set;
the conftest sets it (and ``simulation.DEFAULT_OPTIONS.reduce_lanes``) from ``WARPGRAN_TEST_CPU_LANES``. Kernel
modules are compiled per option, so the numpy-reference tests run again in a process of their own.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# each test compares the accumulator with numpy (float64 rounding tolerances stated there);
# 16 lanes over the ~25 to ~70 grains of their scenes give strided shares of 2 to 5 grains
REFERENCE_TESTS = [
    "tests/test_observables.py::test_jumps_and_msd_match_numpy",
    "tests/test_observables.py::test_profiles_match_numpy",
    "tests/test_observables.py::test_measurement_checkpoint_resumes_exactly_with_all_accumulators",
    "tests/test_soundness.py::test_bed_accumulators_equal_float64_sums_of_the_samples",
]


@pytest.mark.parametrize("lanes", [16])
def test_reductions_with_many_lanes_match_their_references(lanes):
    env = dict(os.environ, WARPGRAN_TEST_CPU_LANES=str(lanes), WARPGRAN_TEST_DEVICES="cpu")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *REFERENCE_TESTS],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert f"{len(REFERENCE_TESTS) + 1} passed" in r.stdout  # the profile test runs for two modes
