"""Malformed input through the ensemble's command line: one line, exit code 2, no traceback, no file.

Every case runs ``warpgran.ensemble.main`` in this process (the CLI's own entry point, argv and
all; no MPI); a selection also runs as ``python -m warpgran.ensemble`` in a subprocess, so the
real interpreter exit code and stderr are checked too. Each case must:

* exit with code 2 (a user mistake, docs/output.md),
* print exactly one line ``python -m warpgran.ensemble: error: ...`` (the command as invoked) that names the offending field,
  option or file (``needle``), and no traceback,
* leave the directory as it found it, byte for byte: no result file, run directory, lock or
  temporary created, and every file that was there (a foreign file at ``--out``, a run
  directory) unchanged.

The cases stop before any simulation (most before Warp is initialised), so the module takes a
few seconds. ``ISSUE_20`` below are the cases of issue 20 ("refuse what cannot run before any
work, never overwrite what is not ours"): values validation used to let through and the run
then could not survive, and output paths that destroyed files that were not warpgran's.
"""

from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from warpgran.ensemble import run as ens
from warpgran.ensemble.arguments import EXIT_USAGE
from warpgran.ensemble import protocol
from warpgran.ensemble import scheduler
from warpgran.ensemble import checkpoint
from warpgran.ensemble import preflight
from warpgran.ensemble.sweep import load_ensemble
from conftest import tiny_toml

ROOT = Path(__file__).resolve().parents[1]

#: a valid tiny ensemble config; the command-line cases break it with options
BASE = tiny_toml()


@dataclass
class Case:
    name: str
    needle: str  # the field, option or file the one-line message must name
    text: str | bytes | None = BASE  # config file content (None: the case's setup makes the input)
    args: list = field(default_factory=list)  # extra arguments; "{cfg}", "{out}", "{tmp}" are substituted
    setup: str | None = None  # name of a setup function below
    config_arg: str = "{cfg}"


CASES = [
    # wrong types
    Case("int_as_string", "run.cycles", '[run]\ncycles = "ten"\n'),
    Case("float_as_string", "drive.A0", '[drive]\nA0 = "big"\n'),
    Case("bool_as_float", "contact.k", "[contact]\nk = true\n"),
    Case("fraction_as_int", "run.realisations", "[run]\nrealisations = 2.5\n"),
    Case("list_as_float", "box.L", "[box]\nL = [10.0]\n"),
    Case("table_as_float", "grains.phi", "[grains]\nphi = {a = 1}\n"),
    Case("number_as_choice", "inclusions.mode", "[inclusions]\nmode = 2\n"),
    # out of range
    Case("phi_too_large", "grains.phi", "[grains]\nphi = 0.95\n"),
    Case("negative_cycles", "run.cycles", "[run]\ncycles = -1\n"),
    Case("zero_box", "box.L", "[box]\nL = 0.0\n"),
    Case("nan_stiffness", "contact.k", "[contact]\nk = nan\n"),
    Case("infinite_amplitude", "drive.A0", "[drive]\nA0 = inf\n"),
    Case("unknown_choice", "inclusions.mode", '[inclusions]\nmode = "pair"\n'),
    Case("zero_realisations", "run.realisations", "[run]\nrealisations = 0\n"),
    Case("zero_blocks", "measure.blocks", "[measure]\nblocks = 0\n"),
    # unknown keys and sections
    Case("unknown_key", "drive.amplitude", "[drive]\namplitude = 1.0\n"),
    Case("unknown_section", "[tray]", "[tray]\nA0 = 1.0\n"),
    Case("section_not_a_table", "[box]", "box = 5\n"),
    Case("top_level_key", "seed", "seed = 3\n"),
    # cross-field: time step, contacts, packings, geometry
    Case("dt_not_a_divisor", "run.dt", "[run]\ndt = 3e-4\n"),
    Case("dt_above_tc_over_10", "run.dt", "[run]\ndt = 0.01\n"),
    Case("overdamped_contacts", "contact.gamma", "[contact]\ngamma = 1000.0\n"),
    Case("impossible_packing", "grains.phi", '[box]\nL = 8.0\n[grains]\nphi = 0.88\n[inclusions]\nmode = "fixed"\n'),
    Case("no_grain_fits", "grains.phi", "[box]\nL = 10.0\n[grains]\nphi = 1e-4\n"),
    Case("box_too_small", "box.L", "[box]\nL = 3.0\n"),
    Case("overlapping_intruders", "inclusions.d", '[inclusions]\nmode = "fixed"\nd = -1.0\n'),
    Case("intruders_beyond_box", "inclusions.d", '[box]\nL = 10.0\n[inclusions]\nmode = "fixed"\nd = 6.0\n'),
    Case("free_pair_dmin_above_dmax", "inclusions.d_min", '[inclusions]\nmode = "free"\nd_min = 5.0\nd_max = 3.0\n'),
    Case("free_pair_beyond_box", "inclusions.d_max", '[box]\nL = 10.0\n[inclusions]\nmode = "free"\nd_max = 4.0\n'),
    Case("intruder_too_large", "inclusions.diameter", '[box]\nL = 10.0\n[inclusions]\nmode = "single"\ndiameter = 4.0\n'),
    Case("no_drag_with_noise", "substrate.gamma_s", "[substrate]\ngamma_s = 0.0\n"),
    Case("unknown_device", "run.device", '[run]\ndevice = "gpu7"\n'),
    # sweeps
    Case("empty_sweep", "inclusions.d", '[inclusions]\nmode = "fixed"\n[sweep]\n"inclusions.d" = []\n'),
    Case("sweep_unknown_key", "inclusions.dd", '[inclusions]\nmode = "fixed"\n[sweep]\n"inclusions.dd" = [1.0]\n'),
    Case("sweep_not_a_list", "inclusions.d", '[inclusions]\nmode = "fixed"\n[sweep]\n"inclusions.d" = 1.0\n'),
    Case("sweep_bad_point", "inclusions.d", '[box]\nL = 8.0\n[inclusions]\nmode = "fixed"\n[sweep]\n'
                                            '"inclusions.d" = [1.0, 99.0]\n'),
    Case("sweep_repeated_point", "inclusions.d", '[inclusions]\nmode = "fixed"\n[sweep]\n"inclusions.d" = [1.0, 1.0]\n'),
    Case("sweep_device", "run.device", '[sweep]\n"run.device" = ["cpu", "cuda"]\n'),
    Case("sweep_not_a_table", "[sweep]", "sweep = 3\n"),
    # not TOML
    Case("toml_syntax", "not valid TOML", "[run\ncycles = 1\n"),
    Case("toml_duplicate_key", "not valid TOML", "[run]\ncycles = 1\ncycles = 2\n"),
    Case("binary_garbage", "cannot be read", b"\x00\xff\xfe\x89PNG\r\n\x1a\n garbage \x00"),
    Case("latin1_text", "cannot be read", "[box]\nL = 10.0 # caf\xe9\n".encode("latin-1")),
    Case("config_is_a_directory", "cannot be read", None, setup="config_dir"),
    Case("config_missing", "does not exist", None, config_arg="{tmp}/missing.toml"),
    Case("config_unreadable", "cannot be read", BASE, setup="unreadable"),
    # command-line options
    Case("set_without_value", "drive.A0", args=["--set", "drive.A0"]),
    Case("set_unknown_section", "tray", args=["--set", "tray.A0=1.0"]),
    Case("set_unknown_key", "drive.A00", args=["--set", "drive.A00=1.0"]),
    Case("set_three_parts", "a.b.c", args=["--set", "a.b.c=1"]),
    Case("set_swept_key", "inclusions.d", args=["--set", "inclusions.d=1.0"]),
    Case("set_sweep_not_a_list", "inclusions.d", args=["--set", "sweep.inclusions.d=oops"]),
    Case("set_bad_value", "drive.A0", args=["--set", "drive.A0=-1"]),
    Case("device_option", "run.device", args=["--device", "tpu"]),
    Case("checkpoint_every_negative", "--checkpoint-every", args=["--checkpoint-every", "-5"]),
    Case("checkpoint_every_nan", "--checkpoint-every", args=["--checkpoint-every", "nan"]),
    Case("progress_every_zero", "--progress-every", args=["--progress-every", "0"]),
    Case("stop_grace_negative", "--stop-grace", args=["--stop-grace", "-1"]),
    Case("unknown_option", "--bogus", args=["--bogus"]),
    # output paths
    Case("out_is_a_directory", "--out", args=["--out", "{tmp}/outdir"], setup="out_dir"),
    Case("out_under_a_file", "--out", args=["--out", "{tmp}/afile/r.h5"], setup="out_file"),
    Case("out_read_only", "--out", args=["--out", "{ro}/r.h5"], setup="read_only"),
    Case("out_is_the_config", "--out", args=["--out", "{cfg}"]),
    # --resume against a run directory of another config, or a damaged one
    Case("resume_other_config", "drive.A0", args=["--resume", "--set", "drive.A0=1.0"], setup="run_dir"),
    Case("resume_other_sweep", "sweep point", args=["--resume", "--set", "sweep.inclusions.d=[0.5]"], setup="run_dir"),
    Case("resume_damaged_manifest", "manifest.json", args=["--resume"], setup="bad_manifest"),
    Case("resume_manifest_not_an_object", "manifest.json", args=["--resume"], setup="list_manifest"),
    Case("resume_damaged_checkpoint", "task-000000.ckpt.h5", args=["--resume"], setup="bad_checkpoint"),
    Case("rerun_without_resume", "--resume", setup="run_dir"),
]

#: L = 20 (a free pair's d_max + diameter must stay below L/2) with a free pair and no sweep
FREE = '[box]\nL = 20.0\n[inclusions]\nmode = "free"\n[run]\ndt = 5e-4\nrealisations = 2\ndevice = "cpu"\n'
#: a bed (no inclusions: jumps on) in a small box
BED = '[box]\nL = 8.0\n[run]\ndt = 5e-4\nrealisations = 2\ndevice = "cpu"\n'

ISSUE_20 = [
    # numbers against the integer, stored type or precision they feed
    Case("seed_above_int64", "run.seed", args=["--set", "run.seed=9223372036854775808"]),
    Case("seed_negative", "run.seed", args=["--set", "run.seed=-1"]),
    Case("dt_too_few_steps_per_cycle", "run.dt", args=["--set", "run.dt=0.2"]),
    Case("dt_rounds_away_in_float32", "run.dt", args=["--set", "run.dt=1e-6"]),
    Case("float32_in_a_huge_box", "run.dt", BASE.replace("L = 8.0", "L = 5000.0").replace("[sweep]\n", "")
         .replace('"inclusions.d" = [0.5, 1.0]\n', "")),
    Case("cycles_overflow_the_step_count", "run.cycles", args=["--set", "run.cycles=9007199254740000"]),
    Case("transient_above_its_bound", "run.transient_cycles", args=["--set", "run.transient_cycles=1152921504606846976"]),
    Case("realisations_above_int32", "run.realisations", args=["--set", "run.realisations=2147483648"]),
    Case("batch_above_int32", "run.batch", args=["--set", "run.batch=2147483648"]),
    Case("relax_time_for_ever", "scene.relax_time", args=["--set", "scene.relax_time=1e300"]),
    Case("melt_time_for_ever", "scene.melt_time", args=["--set", "scene.melt_time=1e12"]),
    Case("melt_time_rounds_to_a_chunk", "scene.melt_time", args=["--set", "scene.melt_time=1e-4", "--set",
                                                                 "grains.phi=0.7"]),
    Case("blocks_above_bound", "measure.blocks", args=["--set", "measure.blocks=2097152"]),
    Case("angle_bins_above_bound", "measure.angle_bins", FREE + "[measure]\nangle_bins = 5000\n"),
    Case("msd_max_lag_above_int32", "measure.msd_max_lag", BED + "[measure]\nmsd_max_lag = 2147483648\n"),
    Case("force_every_above_int32", "measure.force_every", args=["--set", "measure.force_every=1099511627776"]),
    Case("field_every_above_int32", "measure.field_every", args=["--set", "measure.field_every=1099511627776"]),
    Case("rebuild_every_above_int32", "neighbors.rebuild_every",
         args=["--set", "neighbors.rebuild_every=1099511627776"]),
    Case("box_above_bound", "box.L", args=["--set", "box.L=1e5"]),
    # bins and cells from widths: an infinite or huge count
    Case("landscape_bin_denormal", "measure.landscape_bin", FREE + "[measure]\nlandscape_bin = 1e-320\n"),
    Case("jump_bin_tiny", "measure.jump_bin", BED + "[measure]\njump_bin = 1e-9\n"),
    Case("profile_cell_tiny", "measure.profile_cell", args=["--set", "measure.profile_cell=1e-6"]),
    Case("profile_width_beyond_box", "measure.profile_width", args=["--set", "measure.profile_width=100.0"]),
    # sampling intervals the accumulators refused only when a task started, after its relaxation
    Case("field_every_not_a_rebuild_multiple", "measure.field_every", args=["--set", "measure.field_every=7"]),
    Case("landscape_every_not_a_rebuild_multiple", "measure.landscape_every", FREE + "[measure]\nlandscape_every = 7\n"),
    # physical magnitudes the neighbour list cannot follow
    Case("drive_too_fast", "drive.A0", args=["--set", "drive.A0=100.0"]),
    Case("noise_too_hot", "noise.Lambda_x", args=["--set", "noise.Lambda_x=1e6"]),
    # sizes and memory (pre-flight): Warp's 2 GiB arrays, the task count, the memory available
    Case("batch_array_over_2_gib", "run.batch", args=["--set", "run.realisations=1000000", "--set",
                                                      "run.batch=1000000"]),
    Case("blocks_array_over_2_gib", "measure.blocks", args=["--set", "measure.blocks=1048576", "--set",
                                                            "run.realisations=1024", "--set", "run.batch=1024"]),
    Case("too_many_tasks", "run.realisations", args=["--set", "run.realisations=2000000", "--set", "run.batch=1"]),
    Case("task_over_host_memory_batch", "run.batch", args=["--set", "run.realisations=6000", "--set", "run.batch=6000"],
         setup="small_memory"),
    Case("task_over_host_memory_box", "box.L", BASE.replace("L = 8.0", "L = 400.0"), args=["--set", "run.batch=1"],
         setup="small_memory"),
    # time limits against the platform's clock (time.sleep overflows near 9.2e9 s)
    Case("checkpoint_every_huge", "--checkpoint-every", args=["--checkpoint-every", "1e300"]),
    Case("stop_grace_huge", "--stop-grace", args=["--stop-grace", "1e12"]),
    Case("progress_every_huge", "--progress-every", args=["--progress-every", "1e10"]),
    # never overwrite what is not ours
    Case("out_empty", "--out", args=["--out", ""]),
    Case("out_blank", "--out", args=["--out", " "]),
    Case("out_foreign_file", "--out", args=["--out", "{tmp}/precious.h5"], setup="foreign_file"),
    Case("out_foreign_hdf5", "--out", args=["--out", "{tmp}/precious.h5"], setup="foreign_hdf5"),
    Case("out_dev_null", "/dev/null", args=["--out", "/dev/null"]),
    Case("out_fifo", "FIFO", args=["--out", "{tmp}/fifo"], setup="fifo"),
    Case("out_socket", "socket", args=["--out", "{tmp}/sock"], setup="socket"),
    Case("out_dangling_link", "link to nothing", args=["--out", "{tmp}/link.h5"], setup="dangling_link"),
    Case("out_link_to_foreign_file", "not a warpgran result", args=["--out", "{tmp}/link.h5"], setup="foreign_link"),
    Case("lock_file_foreign", "r.h5.lock", setup="foreign_lock"),
    Case("lock_file_a_directory", "r.h5.lock", setup="lock_dir"),
    Case("run_dir_a_file", "r.h5.run", setup="run_dir_file"),
    Case("run_dir_foreign_file", "notes.txt", setup="run_dir_foreign"),
    Case("run_dir_foreign_temporary", "mydata.tmp", args=["--resume"], setup="run_dir_foreign_tmp"),
    Case("run_dir_link", "link", args=["--resume"], setup="run_dir_link"),
    # task files found before any work
    Case("resume_checkpoint_of_another_config", "task-000000.ckpt.h5", args=["--resume"], setup="run_dir"),
    Case("resume_task_beyond_the_layout", "task-000099.done.h5", args=["--resume"], setup="run_dir_extra_task"),
]
CASES += ISSUE_20

#: the cases that also run through a real interpreter (each costs about 2 s of imports)
SUBPROCESS = ["int_as_string", "unknown_key", "impossible_packing", "binary_garbage", "config_missing",
              "out_under_a_file", "unknown_option", "resume_other_config",
              "out_fifo", "too_many_tasks"]


# ------------------------------------------------------------------ setups

def _read_only_dir(tmp: Path) -> Path:
    """A directory this process cannot create files in: chmod 555, or as root a read-only mount."""
    d = tmp / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        d.chmod(0o555)
        return d
    # root ignores permission bits: a read-only tmpfs, or /proc (no regular files can be made there)
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=16k", "tmpfs", str(d)], capture_output=True)
    return d if p.returncode == 0 else Path("/proc")


def _make_run_dir(cfg: Path, out: Path, damage: str | None = None):
    """The run directory an interrupted run of ``cfg`` would have left (one checkpoint, whose
    fingerprint ``f`` matches no task: a ``--resume`` that reaches the task files refuses it)."""
    e = load_ensemble(cfg)
    tasks = scheduler.make_tasks([p.cfg.run.realisations for p in e.points], [p.cfg.run.batch for p in e.points])
    rd = checkpoint.RunDirectory(out)
    rd.create({"points": [protocol.manifest_point_toml(p.cfg) for p in e.points],
               "tasks": [[t.point, t.first, t.stop] for t in tasks]})
    ckpt = rd.task_path(0, "ckpt")
    checkpoint.save_arrays(ckpt, {"sim/x": [[1.0, 2.0, 0.0]]}, {"fingerprint": "f", "cycles_done": 1, "wall_time": 1.0})
    if damage == "manifest":
        rd.manifest_path.write_text("{not json")
    elif damage == "list":
        rd.manifest_path.write_text("[]")  # valid JSON, not a manifest
    elif damage == "checkpoint":
        data = bytearray(ckpt.read_bytes())
        ckpt.write_bytes(bytes(data[: len(data) // 2]))  # truncated, as by a full disk or a kill mid-copy
    elif damage == "extra_task":
        ckpt.unlink()
        checkpoint.save_arrays(rd.task_path(99, "done"), {"bed_energies": [[1.0]]}, {"fingerprint": "f"})
    elif damage == "foreign":
        (rd.path / "notes.txt").write_text("my notes, not warpgran's")
        ckpt.unlink()  # a manifest alone: a new run would replace the directory, notes and all
    elif damage == "foreign_tmp":
        (rd.path / "mydata.tmp").write_text("a temporary --resume would have deleted")
    elif damage == "link":
        (rd.path / "link").symlink_to(cfg)


def _setup(case: Case, tmp: Path, cfg: Path, out: Path, monkeypatch) -> dict:
    subs = {"ro": str(tmp)}
    if case.setup == "config_dir":
        cfg.mkdir()
    elif case.setup == "unreadable":
        cfg.chmod(0o000)
        if os.geteuid() == 0 and monkeypatch is not None:  # root reads anyway: make the read fail as EACCES would
            real = Path.read_text

            def read_text(self, *a, **k):
                if self == cfg:
                    raise PermissionError(13, "Permission denied", str(self))
                return real(self, *a, **k)
            monkeypatch.setattr(Path, "read_text", read_text)
    elif case.setup == "out_dir":
        (tmp / "outdir").mkdir()
    elif case.setup == "out_file":
        (tmp / "afile").write_text("a regular file")
    elif case.setup == "read_only":
        subs["ro"] = str(_read_only_dir(tmp))
    elif case.setup == "run_dir":
        _make_run_dir(cfg, out)
    elif case.setup == "bad_manifest":
        _make_run_dir(cfg, out, damage="manifest")
    elif case.setup == "list_manifest":
        _make_run_dir(cfg, out, damage="list")
    elif case.setup == "bad_checkpoint":
        _make_run_dir(cfg, out, damage="checkpoint")
    elif case.setup in ("run_dir_extra_task", "run_dir_foreign", "run_dir_foreign_tmp", "run_dir_link"):
        _make_run_dir(cfg, out, damage=case.setup[len("run_dir_"):])
    elif case.setup == "small_memory":
        # 64 MiB of host memory: the task's estimate must not fit (needs the in-process run)
        if monkeypatch is not None:
            monkeypatch.setattr(preflight, "available_host_memory", lambda: 64 * 2**20)
    elif case.setup in ("foreign_file", "foreign_link"):
        (tmp / "precious.h5").write_bytes(b"someone's data, not a warpgran result\n" * 100)
        if case.setup == "foreign_link":
            (tmp / "link.h5").symlink_to(tmp / "precious.h5")
    elif case.setup == "foreign_hdf5":
        import h5py

        with h5py.File(tmp / "precious.h5", "w") as f:
            f["data"] = [1.0, 2.0, 3.0]
    elif case.setup == "fifo":
        os.mkfifo(tmp / "fifo")
    elif case.setup == "socket":
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(tmp / "sock"))
        subs["_socket"] = s  # kept open (and bound) for the case
    elif case.setup == "dangling_link":
        (tmp / "link.h5").symlink_to(tmp / "nowhere.h5")
    elif case.setup == "foreign_lock":
        (tmp / "r.h5.lock").write_text("a user's file that happens to end in .lock\n")
    elif case.setup == "lock_dir":
        (tmp / "r.h5.lock").mkdir()
    elif case.setup == "run_dir_file":
        (tmp / "r.h5.run").write_text("a user's file named like a run directory\n")
    return subs


def _argv(case: Case, tmp: Path, cfg: Path, out: Path, subs: dict) -> list[str]:
    subs = {"cfg": str(cfg), "out": str(out), "tmp": str(tmp), **{k: v for k, v in subs.items() if k[0] != "_"}}
    argv = [case.config_arg.format(**subs)]
    args = [a.format(**subs) for a in case.args]
    if "--out" not in args:
        argv += ["--out", str(out)]
    return argv + args + ["--no-figure", "--quiet"]


def _tree(tmp: Path) -> dict[str, str]:
    """Every entry below ``tmp``: a regular file's SHA-256 (byte for byte), a link's target, or
    the kind of anything else (never opened: a FIFO would block)."""
    out = {}
    for p in sorted(tmp.rglob("*")):
        key = str(p.relative_to(tmp))
        try:
            if p.is_symlink():
                out[key] = "link -> " + os.readlink(p)
            elif p.is_file():
                out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                out[key] = "dir" if p.is_dir() else f"mode {p.stat().st_mode:o}"
        except OSError:
            out[key] = "unreadable"
    return out


def _check(case: Case, rc: int, stderr: str, before: dict, tmp: Path, out: Path):
    assert rc == EXIT_USAGE, f"exit code {rc}, stderr:\n{stderr}"
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    err = [ln for ln in lines if ln.startswith("python -m warpgran.ensemble: error: ")]
    assert len(err) == 1, stderr
    # anything else on stderr is Warp's own start-up notice (no CUDA driver on this machine)
    assert all(ln in err or ln.startswith("Warp") for ln in lines), stderr
    assert case.needle in err[0], f"{case.needle!r} not named in: {err[0]}"
    assert not out.exists() or out.is_dir() or case.setup in ("run_dir_file",)
    assert _tree(tmp) == before, "files were created or changed"


@pytest.fixture
def workdir(tmp_path):
    yield tmp_path
    ro = tmp_path / "ro"
    if ro.is_dir() and os.path.ismount(ro):
        subprocess.run(["umount", str(ro)], capture_output=True)
    for p in (ro, tmp_path / "c.toml"):
        if p.exists():
            p.chmod(0o755)


def _prepare(case, tmp, monkeypatch):
    cfg, out = tmp / "c.toml", tmp / "r.h5"
    if isinstance(case.text, bytes):
        cfg.write_bytes(case.text)
    elif case.text is not None:
        cfg.write_text(case.text)
    subs = _setup(case, tmp, cfg, out, monkeypatch)
    return cfg, out, _argv(case, tmp, cfg, out, subs)


def test_at_least_thirty_distinct_cases():
    assert len({c.name for c in CASES}) == len(CASES) >= 30
    assert set(SUBPROCESS) <= {c.name for c in CASES}


def test_issue_20_adds_at_least_forty_cases():
    assert len({c.name for c in ISSUE_20}) == len(ISSUE_20) >= 40
    assert len(CASES) - len(ISSUE_20) == 69  # the cases before issue 20


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_bad_input_in_process(case, workdir, monkeypatch, capsys):
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    cfg, out, argv = _prepare(case, workdir, monkeypatch)
    before = _tree(workdir)
    capsys.readouterr()
    try:
        rc = ens.main(argv)
    except SystemExit as e:  # argparse's errors leave through SystemExit, as on the command line
        rc = e.code
    _check(case, rc, capsys.readouterr().err, before, workdir, out)


@pytest.mark.parametrize("case", [c for c in CASES if c.name in SUBPROCESS], ids=lambda c: c.name)
def test_bad_input_subprocess(case, workdir):
    cfg, out, argv = _prepare(case, workdir, None)
    before = _tree(workdir)
    env = dict(os.environ, WARPGRAN_NO_MPI="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "warpgran.ensemble", *argv], cwd=workdir, env=env,
                       capture_output=True, text=True, timeout=120)
    _check(case, p.returncode, p.stderr, before, workdir, out)
