"""The pre-flight of issue 20 (warpgran/preflight.py) against what the engine really allocates,
and the helpers behind the output-path checks. The command-line cases (one line, exit 2,
nothing written) are in tests/test_bad_input.py; these tests check the numbers under them.

No simulation runs here: a Simulation is built without its relaxation and no kernel is launched,
so the module takes about a second, plus one tiny run (a few seconds) for the final write.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import warp as wp

from conftest import tiny
from test_ensemble import TINY, _error_lines, _main, _run, needs_mpirun
from warpgran.ensemble import output_files
from warpgran.ensemble import preflight
from warpgran.config.sections import ConfigError
from warpgran.config.limits import MIN_STEP_ULPS, min_dt_float32
from warpgran.config.loading import load_config
from warpgran.measure.observables.measurement import enabled_accumulators
from warpgran.engine.simulation import Simulation


def _allocated_bytes(*objects) -> tuple[int, list[str]]:
    """Bytes of the distinct Warp arrays held by ``objects`` (attributes, and lists or dicts of
    them); views (a clock slot, the current-buffer aliases) count once, inside their owner."""
    found = {}

    def visit(name, v):
        if isinstance(v, wp.array):
            found.setdefault(v.ptr, []).append((name, v))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                visit(f"{name}[{i}]", x)
        elif isinstance(v, dict):
            for k, x in v.items():
                visit(f"{name}.{k}", x)

    for obj in objects:
        for k, v in vars(obj).items():
            visit(f"{type(obj).__name__}.{k}", v)
    spans = sorted((ptr, max(a.capacity for _, a in arrs), arrs[0][0]) for ptr, arrs in found.items())
    total, end, names = 0, 0, []
    for ptr, size, name in spans:
        if ptr + size <= end:
            continue  # inside an array already counted (a view)
        total += size
        end = ptr + size
        names.append(name)
    return total, names


SCENES = {
    "bed": ["measure.jumps=on"],
    "fixed": ["inclusions.mode=fixed", "inclusions.d=1.0"],
    "free": ["inclusions.mode=free", "inclusions.d_min=2.0", "inclusions.d_max=3.0"],
    "single": ["inclusions.mode=single", "measure.profiles=on", "run.precision=float64"],
}


@pytest.mark.parametrize("scene", SCENES)
def test_estimate_equals_the_arrays_a_task_allocates(scene):
    # exact: the estimate lists every Warp array of Simulation and the accumulators with its shape
    # and item size; only the HashGrid's native buffers (not Warp arrays) and the relaxation's
    # constants (made by relax(), skipped here) are left out of the comparison
    cfg = tiny(*SCENES[scene], "run.realisations=3", "run.cycles=5")
    sim = Simulation(cfg, [0, 1, 2], device="cpu", relax=False)
    accs = [cls(sim) for cls in enabled_accumulators(cfg)]
    got, names = _allocated_bytes(sim, *sim.lists, *accs)
    est = preflight.estimate(cfg, 3, overlap=sim.overlap)
    skip = {"grid points", "grid cells", "relax consts"}
    want = sum(n.nbytes for n in est.needs if n.where == "device" and n.name not in skip)
    assert got == want, (got, want, names)
    assert est.particles == sim.n and est.batch == sim.R
    # the relaxation's constants, once made, are the size the estimate gives them
    relax = next(n for n in est.needs if n.name == "relax consts")
    assert relax.nbytes == sim.consts.capacity


def test_largest_array_and_driver():
    est = preflight.estimate(tiny("run.realisations=4"), 4)
    assert est.largest().name == "list 0: nbr"  # max_neighbors rows of int32 per particle
    assert est.driver("device") == "run.batch"
    assert preflight.estimate(tiny(), 1).driver("device") == "box.L"


def test_memory_check_names_the_device_and_its_share():
    cfg = tiny("run.realisations=4")
    est = preflight.estimate(cfg, 4)
    # fits on one rank with room to spare; four ranks sharing the card do not fit
    free = int(2 * est.device_bytes / preflight.USABLE_FRACTION)
    preflight.check_memory(est, cfg, "cuda:0", host_free=10**12, device_free=free)
    with pytest.raises(ConfigError, match=r"run.batch = 4 .*cuda:0 memory.*shared by 4 ranks"):
        preflight.check_memory(est, cfg, "cuda:0", device_share=4, host_free=10**12, device_free=free)
    # on the CPU the device arrays are host memory: host_need = host + device bytes
    need = est.host_bytes + est.device_bytes
    preflight.check_memory(est, cfg, "cpu", host_free=math.ceil(need / preflight.USABLE_FRACTION) + 1)
    with pytest.raises(ConfigError, match="host memory"):
        preflight.check_memory(est, cfg, "cpu", host_free=int(need / preflight.USABLE_FRACTION) - 1)


def test_sizes_refuse_an_array_of_two_gib():
    cfg = tiny()
    n = cfg.n_grains
    # the Verlet list is max_neighbors x particles int32: the smallest batch passing 2^31 bytes
    from warpgran.engine.neighbors import max_neighbors

    batch = (2**31) // (4 * max_neighbors(cfg) * n) + 1
    preflight.check_sizes(cfg, batch - 2)
    with pytest.raises(ConfigError, match=r"run.batch = \d+ \(auto\): the task's array 'list 0: nbr'"):
        preflight.check_sizes(cfg, batch)


def test_available_host_memory_is_positive_here():
    free = preflight.available_host_memory()
    assert free is not None and free > 0


@pytest.mark.parametrize("L, e", [(32.0, 4), (31.9, 4), (10.0, 3), (8.0, 2), (8.01, 3), (1.0, -1)])
def test_float32_time_step_floor(L, e):
    # coordinates x < L have the binary exponent e (2^e <= x < 2^(e+1)) at most, whose float32
    # ulp is 2^(e - 23) (24-bit significand)
    assert min_dt_float32(L) == MIN_STEP_ULPS * 2.0 ** (e - 23)
    x = np.float32(np.nextafter(np.float32(L), np.float32(0)))  # the largest coordinate below L
    assert float(np.spacing(x)) == 2.0 ** (e - 23)


def test_float64_lifts_the_float32_floor():
    load_config(None, ["run.dt=1e-6", "run.precision=float64", "run.device=cpu"])
    with pytest.raises(ConfigError, match="run.dt"):
        load_config(None, ["run.dt=1e-6", "run.device=cpu"])


def test_warpgran_result_and_figure_recognised(tmp_path):
    ours = tmp_path / "ours.h5"
    with h5py.File(ours, "w") as f:
        f.create_group("h5md/creator").attrs["name"] = "warpgran"
    theirs = tmp_path / "theirs.h5"
    with h5py.File(theirs, "w") as f:
        f.create_group("h5md/creator").attrs["name"] = "lammps"
    text = tmp_path / "text.h5"
    text.write_text("not HDF5")
    assert output_files.is_warpgran_result(ours)
    assert not any(output_files.is_warpgran_result(p) for p in (theirs, text, tmp_path / "missing.h5", tmp_path, "/dev/null"))

    from matplotlib.figure import Figure

    fig = Figure()
    fig.savefig(tmp_path / "plain.png", format="png")
    fig.savefig(tmp_path / "tagged.png", format="png", metadata={"Software": "warpgran 0.1.0"})
    assert output_files.is_warpgran_png(tmp_path / "tagged.png")
    assert not output_files.is_warpgran_png(tmp_path / "plain.png") and not output_files.is_warpgran_png(text)


def test_figure_does_not_overwrite_a_foreign_png(tmp_path):
    from warpgran.tools import plot

    result = tmp_path / "r.h5"
    with h5py.File(result, "w") as f:
        f.create_dataset("parameters/sweep/inclusions.d", data=[0.5, 1.0])
        f.create_group("observables/summary/pair_forces")
    png = tmp_path / "r.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n someone's picture")
    before = png.read_bytes()
    assert plot.figure(result) is None
    assert png.read_bytes() == before


def test_undecodable_names_do_not_fail_the_final_write(tmp_path, monkeypatch):
    # a result path, an argument and an author name in another encoding than UTF-8 (Python keeps
    # such bytes as surrogates): the result file's string attributes used to raise
    # UnicodeEncodeError after all the work, and every --resume again; now they are escaped
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY.format(cycles=1).replace('[0.5, 1.0]', '[0.5]'))
    out = Path(os.fsdecode(bytes(tmp_path) + b"/\xffr.h5"))
    monkeypatch.setattr(sys, "argv", ["warpgran.ensemble", str(cfg), "--out", str(out)])
    # the command as typed (io.command_line reads the interpreter's own argv)
    monkeypatch.setattr(sys, "orig_argv", ["python", "-m", "warpgran.ensemble", str(cfg), "--out", str(out)])
    monkeypatch.setenv("WARPGRAN_AUTHOR", os.fsdecode(b"caf\xe9"))
    assert _main([cfg, "--out", out], monkeypatch) == 0
    with h5py.File(out) as f:
        assert "--out " in f["run"].attrs["command"] and "\\xffr.h5" in f["run"].attrs["command"]
        assert f["h5md/author"].attrs["name"] == "caf\\xe9"


@pytest.mark.mpi
@needs_mpirun
def test_preflight_refusal_under_mpirun_is_one_line_on_every_rank(tmp_path):
    # the pre-flight is collective (allgather of every rank's host and device, then of its
    # error): two ranks refuse together, exit 2 and one line (rank 0's), nothing written
    cfg = tmp_path / "big.toml"
    cfg.write_text(TINY.format(cycles=1))
    out = tmp_path / "big.h5"
    p, _ = _run([cfg, "--out", out, "--set", "run.realisations=1000000", "--set", "run.batch=1000000"], n=2)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "run.batch = 1000000" in lines[0] and "2 GiB" in lines[0], p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == ["big.toml"]
