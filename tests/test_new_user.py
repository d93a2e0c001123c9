"""What a new user met on 2026-12-23 (issue 30, item 4), each fixed and kept so: ``--version``,
the program names in errors, help texts that name a default once, every rank's finished
batches reported, an ETA from the rate after compilation, Warp's output off stdout, the thermo
table, the figures' log axes and legend, and the CUDA driver in the provenance."""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import tiny_toml

from warpgran.ensemble import arguments
from warpgran.ensemble import run as ens
from warpgran.tools import cli

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = ["run", "info", "plot", "snapshot", "bench", "pareto", "stability"]


def _call(fn, *args) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of a command function (argparse exits through SystemExit)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = fn(*args)
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


# ------------------------------------------------------------------ --version

def test_version_names_warpgran_and_warp():
    from importlib import metadata

    import warpgran

    rc, out, _ = _call(cli.main, ["--version"])
    assert rc == 0
    assert out.strip() == arguments.version_text()
    assert f"warpgran {warpgran.__version__}" in out
    assert f"warp-lang {metadata.version('warp-lang')}" in out


@pytest.mark.parametrize("argv", [["run", "--version"], ["pareto", "--version"], ["info", "--version"]])
def test_every_command_has_version(argv):
    rc, out, _ = _call(cli.main, argv)
    assert rc == 0 and out.strip() == arguments.version_text()


def test_ensemble_entry_point_has_version():
    rc, out, _ = _call(ens.main, ["--version"])
    assert rc == 0 and out.strip() == arguments.version_text()


# ------------------------------------------------------------------ program names

def test_run_errors_are_prefixed_as_invoked(monkeypatch):
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    rc, _, err = _call(cli.main, ["run", "--bogus"])
    assert rc == arguments.EXIT_USAGE
    assert err.startswith("warpgran run: error: ") and "warpgran.ensemble" not in err
    rc, _, err = _call(ens.main, ["--bogus"])
    assert rc == arguments.EXIT_USAGE and err.startswith("python -m warpgran.ensemble: error: ")


def test_run_config_error_is_prefixed_as_invoked(monkeypatch, tmp_path):
    """An error found after parsing (a missing config, phase 1) carries the same program name."""
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    rc, _, err = _call(cli.main, ["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "r.h5")])
    assert rc == arguments.EXIT_USAGE
    assert err.splitlines()[-1].startswith("warpgran run: error: "), err


@pytest.mark.parametrize("command", COMMANDS)
def test_help_prog_is_the_command(command):
    rc, out, _ = _call(cli.main, [command, "--help"])
    assert rc == 0 and out.startswith(f"usage: warpgran {command} ")


# ------------------------------------------------------------------ help texts

#: "default" as a word, not the file name default.toml or the folder defaults/
_DEFAULT = re.compile(r"\bdefault\b(?![./])", re.IGNORECASE)


def _help_entries(text: str) -> list[str]:
    """argparse's help, one entry per option or positional (continuation lines joined)."""
    entries: list[str] = []
    for ln in text.splitlines():
        if re.match(r"^  \S", ln):
            entries.append(ln.strip())
        elif entries and ln.startswith("   "):
            entries[-1] += " " + ln.strip()
    return entries


@pytest.mark.parametrize("command", COMMANDS)
def test_no_help_entry_names_its_default_twice(command):
    _, out, _ = _call(cli.main, [command, "--help"])
    entries = _help_entries(out)
    assert len(entries) >= 3, out  # --help, --version and the command's own options
    twice = [e for e in entries if len(_DEFAULT.findall(e)) > 1]
    assert twice == [], twice


def test_help_still_shows_a_plain_default():
    """The fix keeps argparse's (default: ...) where the help text does not name one itself."""
    _, out, _ = _call(cli.main, ["run", "--help"])
    entry = next(e for e in _help_entries(out) if e.startswith("--checkpoint-every"))
    assert "(default: 600.0)" in entry


# ------------------------------------------------------------------ provenance: the CUDA driver

class _FakeLibcuda:
    """libcuda.so.1 as ctypes sees it: cuDriverGetVersion writes 12080 (CUDA 12.8)."""

    def __init__(self, version: int):
        self.version = version

    def cuDriverGetVersion(self, ref):
        ref._obj.value = self.version
        return 0  # CUDA_SUCCESS


def test_driver_version_falls_back_to_the_driver(monkeypatch):
    """Warp reports no driver where it found one uninitialised (the campaign's H200 archive):
    the driver's own cuDriverGetVersion is recorded instead."""
    import warp as wp

    from warpgran.ensemble import provenance

    monkeypatch.setattr(wp, "get_cuda_driver_version", lambda: None)
    v = provenance.cuda_versions(load=lambda name: _FakeLibcuda(12080))
    assert v["cuda_driver"] == "12.8"


def test_driver_version_none_without_a_driver(monkeypatch):
    import warp as wp

    from warpgran.ensemble import provenance

    def no_library(name):
        raise OSError(f"{name}: cannot open shared object file")

    monkeypatch.setattr(wp, "get_cuda_driver_version", lambda: None)
    assert provenance.driver_version_from_libcuda(no_library) is None
    assert provenance.cuda_versions(load=no_library)["cuda_driver"] == "none (no CUDA driver)"
    monkeypatch.setattr(wp, "get_cuda_driver_version", lambda: (13, 0))  # Warp's answer comes first
    assert provenance.cuda_versions(load=no_library)["cuda_driver"] == "13.0"


# ------------------------------------------------------------------ Warp's output off stdout

def _command(args, cwd) -> subprocess.CompletedProcess:
    """``python -m warpgran ARGS`` in a fresh interpreter (Warp's start-up happens there)."""
    env = dict(os.environ, WARPGRAN_NO_MPI="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "warpgran", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300, check=False)


def test_quiet_cpu_run_prints_nothing_on_stdout(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_toml(realisations=2, sweep='"inclusions.d" = [0.5]'))
    p = _command(["run", str(cfg), "--out", str(tmp_path / "r.h5"), "--quiet", "--no-figure"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout == ""
    assert (tmp_path / "r.h5").is_file()


def test_bench_stdout_holds_only_its_table(tmp_path):
    p = _command(["bench", "--device", "cpu", "--scenes", "bed", "--phi", "0.6", "--batches", "1", "--L", "8",
                  "--steps", "20"], tmp_path)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert len(lines) == 3 and lines[0].startswith("# warpgran.bench on cpu"), p.stdout  # title, header, one row
    assert not any("Warp" in ln or "Module" in ln for ln in lines), p.stdout


# ------------------------------------------------------------------ every rank's finished batches

class _Lines(logging.Handler):
    """The messages logged to ``warpgran.ensemble`` while it is installed."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record):
        self.lines.append(record.getMessage())


@pytest.fixture
def ensemble_log():
    logger = logging.getLogger("warpgran.ensemble")
    handler, level = _Lines(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    yield handler.lines
    logger.removeHandler(handler)
    logger.setLevel(level)


def test_rank_1s_finished_batch_is_logged_by_rank_0(ensemble_log):
    from test_scheduler import PairComm

    from warpgran.ensemble.scheduler import Messenger

    queue: list = []
    root, other = Messenger(PairComm(0, queue), None), Messenger(PairComm(1, queue), None, every=1e9)
    other.report("task 3 (point 1, realisations 0-1) done in 1.0 s on cpu (hashgrid path)")
    other.report("task 4 (point 1, realisations 2-2) done in 0.5 s on cpu (hashgrid path)")  # never throttled
    root.report("task 0 (point 0, realisations 0-1) done in 1.1 s on cpu (hashgrid path)")
    assert ensemble_log == ["task 0 (point 0, realisations 0-1) done in 1.1 s on cpu (hashgrid path)"]
    other.finish()
    root.finish()  # drains rank 1's lines before it returns
    assert ensemble_log[1:] == ["rank 1: task 3 (point 1, realisations 0-1) done in 1.0 s on cpu (hashgrid path)",
                                "rank 1: task 4 (point 1, realisations 2-2) done in 0.5 s on cpu (hashgrid path)"]


MPIRUN = Path(sys.executable).with_name("mpirun")


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="mpirun not found (pip install mpich mpi4py)")
def test_every_ranks_tasks_get_done_lines_under_mpirun(tmp_path):
    """mpirun -n 2: a "done" line for every task, whichever rank ran it (the result says which)."""
    import h5py

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_toml())  # 2 points x 2 tasks
    out = tmp_path / "r.h5"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("WARPGRAN_NO_MPI", None)
    p = subprocess.run([str(MPIRUN), "-n", "2", sys.executable, "-m", "warpgran.ensemble", str(cfg), "--out", str(out),
                        "--no-figure", "--progress-every", "1000"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr
    with h5py.File(out) as f:
        ranks = f["run/tasks/rank"][()]
    assert sorted(set(ranks)) == [0, 1]
    for task, rank in enumerate(ranks):
        prefix = "" if rank == 0 else f"rank {rank}: "
        assert re.search(rf"INFO warpgran.ensemble: {prefix}task {task} \(.*\) done in ", p.stderr), p.stderr


# ------------------------------------------------------------------ the ETA after compilation

class _Clock:
    """A fake time.monotonic: seconds advance only when the test says so."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _progress(clock, cycles=10):
    from types import SimpleNamespace as NS

    from warpgran.ensemble.progress import Progress

    task = NS(id=0, point=0, size=1)  # one realisation of 10 particles, 100 steps a cycle: 1000 a cycle
    return Progress([task], [10], [100], [cycles], stream=io.StringIO(), enabled=False, clock=clock)


def test_eta_excludes_compilation_and_the_first_cycle():
    """The new user's case: 7 min of compilation before the first cycle, then 2 s a cycle. The
    ETA is the work left at the rate measured after the first cycle: 8 cycles x 2 s = 16 s,
    exactly (the fake clock makes every number exact, so no tolerance)."""
    clock = _Clock()
    p = _progress(clock)
    assert math.isinf(p.eta()) and math.isnan(p.rate())  # nothing computed yet
    clock.t += 420.0 + 2.0  # kernel compilation, then the first cycle
    p.update(0, 1)
    assert math.isinf(p.eta())  # one report is no rate yet: the ETA says "?"
    assert "ETA ?" in p.line()
    clock.t += 2.0
    p.update(0, 2)
    assert p.rate() == 1000.0 / 2.0  # particle-steps per second of the cycles after the first
    assert p.eta() == 8 * 2.0
    assert "ETA 16s" in p.line()


def test_eta_after_a_resume_ignores_the_work_read_back():
    clock = _Clock()
    p = _progress(clock)
    p.update(0, 6, resumed_from=6)  # a checkpoint at cycle 6: not the pace of this run
    clock.t += 30.0  # the relaxation is skipped at a resume, yet the first cycle still compiles
    p.update(0, 7)
    clock.t += 4.0
    p.update(0, 9)
    assert p.rate() == 2 * 1000 / 4.0
    assert p.eta() == 1 * 2.0  # one cycle left at 2 s a cycle
    clock.t += 2.0
    p.update(0, 10, finished=True)
    assert p.eta() == 0.0


# ------------------------------------------------------------------ figures: log axes and legends

def _labels_in_view(ax, which: str) -> list[str]:
    """The non-empty tick labels inside the view of ``ax``'s x or y axis, major and minor."""
    axis = ax.xaxis if which == "x" else ax.yaxis
    lo, hi = sorted(ax.get_xlim() if which == "x" else ax.get_ylim())
    out = []
    for locs, fmt in ((axis.get_majorticklocs(), axis.get_major_formatter()),
                      (axis.get_minorticklocs(), axis.get_minor_formatter())):
        locs = [x for x in locs if lo <= x <= hi]
        out += [t for t in fmt.format_ticks(locs) if t.strip()]
    return out


def _stability_data(phis, factors):
    """docs/stability.json (a committed run of `warpgran stability`) cut to some phi and dt."""
    import json

    data = json.loads((ROOT / "docs" / "stability.json").read_text())
    data["bed"] = [r for r in data["bed"] if r["phi"] in phis and r["factor"] in factors]
    data["collision"] = [r for r in data["collision"] if r["factor"] in factors]
    return data


def test_stability_log_axes_keep_labels_within_a_decade():
    from warpgran.tools import stability

    fig = stability.draw(_stability_data((0.7,), (20, 40)))  # dt/t_c from 1/40 to 1/20: half a decade
    for ax in fig.axes:
        assert len(_labels_in_view(ax, "x")) >= 2, ax.get_xlim()
    assert len(_labels_in_view(fig.axes[1], "y")) >= 2, fig.axes[1].get_ylim()


def test_stability_legend_lists_only_the_packing_fractions_run():
    from warpgran.tools import stability

    for phis in ((0.7,), (0.5, 0.85)):
        fig = stability.draw(_stability_data(phis, (10, 20, 40, 100)))
        texts = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
        shown = sorted(float(re.search(r"= ([0-9.]+)", t).group(1)) for t in texts if "phi" in t)
        assert shown == sorted(phis), texts


def test_pareto_log_axes_keep_labels_within_a_decade(tmp_path):
    from warpgran.tools import pareto

    ref = {"t_k": 2.0, "F_r": -1.0, "P0": 0.1}
    rows = []
    for i, dt in enumerate((0.004, 0.002)):  # T1 from 2 to 5 s, |bias| from 1 % to 3 %: no decade tick
        row = {"scheme": "paper", "precision": "float32", "tray_time": "midpoint", "dt": dt}
        for key, v in ref.items():
            row |= {f"{key}_T1": 2.0 + 3.0 * i, f"{key}_bias": (0.03 - 0.02 * i) * v, f"{key}_bias_se": 0.001 * abs(v)}
        rows.append(row)
    fig = pareto._draw(tmp_path / "p.png", rows, ref, ["paper"], "cpu", 8)
    for ax in fig.axes:
        assert len(_labels_in_view(ax, "x")) >= 2 and len(_labels_in_view(ax, "y")) >= 2, (ax.get_xlim(), ax.get_ylim())


# ------------------------------------------------------------------ the thermo table

def _run_tiny(args, monkeypatch, hooks=None) -> int:
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    return ens.main([*map(str, args), "--no-figure"], hooks=hooks)


def _points(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path) as f:
        for name, g in f["observables"].items():
            if name.startswith("point_"):
                out[name] = {k: g[k]["value"][()] for k in g}
    return out


def test_thermo_rows_come_from_the_bed_series_and_change_no_trajectory(tmp_path, monkeypatch, capsys):
    """--thermo 2 on 1 + 3 cycles: two rows per realisation, their e_k and t_k the bed-energy
    series' values at the rows' steps (the same floats: equality), on stderr as a table; every
    other observable bitwise that of a run without --thermo."""
    import h5py

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_toml(cycles=3))
    plain, thermo = tmp_path / "plain.h5", tmp_path / "thermo.h5"
    assert _run_tiny([cfg, "--out", plain, "--quiet"], monkeypatch) == 0
    capsys.readouterr()
    assert _run_tiny([cfg, "--out", thermo, "--thermo", "2", "--progress-every", "1000"], monkeypatch) == 0
    err = capsys.readouterr().err
    a, b = _points(plain), _points(thermo)
    for point in a:
        assert set(b[point]) == set(a[point]) | {"thermo"}
        for name, arr in a[point].items():
            assert np.array_equal(b[point][name], arr), name
        rows, series = b[point]["thermo"], b[point]["bed_energy_series"]
        assert rows.shape == (3, 2, 5)  # 3 realisations, (1 + 3) // 2 rows
        dt = 5e-4  # the tiny config's run.dt
        assert np.array_equal(rows[..., 1], rows[..., 0] * dt)
        spc = round(1.0 / dt)  # steps per tray cycle (period 1 tau)
        assert np.all(rows[:, 1, 0] <= 4 * spc) and np.all(rows[:, 0, 0] <= 2 * spc) and np.all(rows[:, 0, 0] > 0)
        for r in range(3):
            for k in range(2):
                j = int(np.nonzero(series[r, :, 0] == rows[r, k, 0])[0][0])
                assert rows[r, k, 2] == series[r, j, 2] and rows[r, k, 3] == series[r, j, 1]  # t_k, e_k
        assert np.all(rows[..., 4] > 0)
    with h5py.File(thermo) as f:
        assert f["run"].attrs["thermo"] == 2
        assert list(f["observables/point_0000/thermo"].attrs["columns"]) == ["step", "time", "t_k", "e_k",
                                                                            "particle_steps_per_s"]
    table = [ln for ln in err.splitlines() if ln.startswith("thermo:")]
    assert table[0].split()[1:] == ["task", "cycle", "step", "time[tau]", "t_k", "e_k", "particle-steps/s"]
    assert len(table) == 1 + 4 * 2  # the header once, then 4 tasks x 2 rows


def test_thermo_rows_survive_a_resume(tmp_path, monkeypatch, capsys):
    """Interrupted after 3 checkpoints, resumed: the rows (all but the wall-clock rate) equal an
    uninterrupted run's, bitwise."""
    from warpgran.ensemble.context import TestHooks

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_toml(cycles=2))
    ref, out = tmp_path / "ref.h5", tmp_path / "r.h5"
    assert _run_tiny([cfg, "--out", ref, "--quiet", "--thermo", "1"], monkeypatch) == 0
    rc = _run_tiny([cfg, "--out", out, "--quiet", "--thermo", "1", "--checkpoint-every", "0"], monkeypatch,
                   hooks=TestHooks(interrupt_after=3))
    assert rc == 1 and (tmp_path / "r.h5.run").is_dir()
    assert _run_tiny([cfg, "--out", out, "--quiet", "--thermo", "1", "--resume"], monkeypatch) == 0
    a, b = _points(ref), _points(out)
    for point in a:
        assert np.array_equal(a[point]["thermo"][..., :4], b[point]["thermo"][..., :4]), point
        assert not np.isnan(b[point]["thermo"]).any()


def test_thermo_flag_is_checked():
    rc, _, err = _call(cli.main, ["run", "--thermo", "-1"])
    assert rc == arguments.EXIT_USAGE and err.startswith("warpgran run: error: ") and "--thermo" in err


def test_thermo_line_format():
    from warpgran.ensemble.progress import THERMO_HEADER, thermo_line

    line = thermo_line("task 3", 20, (40000.0, 20.0, 1.25, 3.5, float("nan")))
    assert line.split() == ["thermo:", "task", "3", "20", "40000", "20", "1.25", "3.5", "-"]
    assert len(line) == len(THERMO_HEADER)  # the columns line up under the header


@pytest.mark.parametrize("head, prefix", [(["-m", "warpgran", "run"], "python -m warpgran run"),
                                          (["-m", "warpgran.tools.stability"], "python -m warpgran.tools.stability")])
def test_program_name_follows_the_invocation(head, prefix, tmp_path):
    env = dict(os.environ, WARPGRAN_NO_MPI="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, *head, "--bogus"], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120, check=False)
    assert p.returncode == arguments.EXIT_USAGE
    assert p.stderr.splitlines()[-1].startswith(f"{prefix}: error: "), p.stderr


def test_thermo_beyond_the_runs_cycles_is_one_line(tmp_path, monkeypatch, capsys):
    # --thermo 5 on 1 + 3 cycles would print no row and store an empty table (a review found it
    # silent): refused before work, as trajectory.every is, with nothing written
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(tiny_toml(cycles=3))
    out = tmp_path / "r.h5"
    capsys.readouterr()
    assert _run_tiny([cfg, "--out", out, "--thermo", "5"], monkeypatch) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if "error" in ln]
    assert len(err) == 1 and "--thermo 5: expected at most the run's 4 tray cycles" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]
    assert _run_tiny([cfg, "--out", out, "--thermo", "4", "--quiet"], monkeypatch) == 0  # the bound itself runs
