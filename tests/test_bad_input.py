"""Malformed input through the ensemble's command line: one line, exit code 2, no traceback, no file.

Every case runs ``warpgran.ensemble.main`` in this process (the CLI's own entry point, argv and
all; no MPI); a selection also runs as ``python -m warpgran.ensemble`` in a subprocess, so the
real interpreter exit code and stderr are checked too. Each case must:

* exit with code 2 (a user mistake, docs/output.md),
* print exactly one line ``warpgran.ensemble: error: ...`` that names the offending field,
  option or file (``needle``), and no traceback,
* leave the directory as it found it: no result file, no run directory, lock or temporary.

The cases stop before any simulation (most before Warp is initialised), so the module takes a
few seconds.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from warpgran import ensemble as ens
from warpgran import io as wio
from warpgran.sweep import load_ensemble

ROOT = Path(__file__).resolve().parents[1]

#: a valid tiny ensemble config; the command-line cases break it with options
BASE = """
[box]
L = 8.0
[grains]
phi = 0.5
[inclusions]
mode = "fixed"
[run]
dt = 5e-4
transient_cycles = 1
cycles = 2
realisations = 3
batch = 2
device = "cpu"
[sweep]
"inclusions.d" = [0.5, 1.0]
"""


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

#: the cases that also run through a real interpreter (each costs about 2 s of imports)
SUBPROCESS = ["int_as_string", "unknown_key", "impossible_packing", "binary_garbage", "config_missing",
              "out_under_a_file", "unknown_option", "resume_other_config"]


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
    """The run directory an interrupted run of ``cfg`` would have left (one checkpoint)."""
    e = load_ensemble(cfg)
    tasks = ens.make_tasks([p.cfg.run.realisations for p in e.points], [p.cfg.run.batch for p in e.points])
    rd = wio.RunDirectory(out)
    rd.create({"points": [ens._manifest_point_toml(p.cfg) for p in e.points],
               "tasks": [[t.point, t.first, t.stop] for t in tasks]})
    ckpt = rd.task_path(0, "ckpt")
    wio.save_arrays(ckpt, {"sim/x": [[1.0, 2.0, 0.0]]}, {"fingerprint": "f", "cycles_done": 1, "wall_time": 1.0})
    if damage == "manifest":
        rd.manifest_path.write_text("{not json")
    elif damage == "list":
        rd.manifest_path.write_text("[]")  # valid JSON, not a manifest
    elif damage == "checkpoint":
        data = bytearray(ckpt.read_bytes())
        ckpt.write_bytes(bytes(data[: len(data) // 2]))  # truncated, as by a full disk or a kill mid-copy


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
    return subs


def _argv(case: Case, tmp: Path, cfg: Path, out: Path, subs: dict) -> list[str]:
    subs = {"cfg": str(cfg), "out": str(out), "tmp": str(tmp), **subs}
    argv = [case.config_arg.format(**subs)]
    args = [a.format(**subs) for a in case.args]
    if "--out" not in args:
        argv += ["--out", str(out)]
    return argv + args + ["--no-figure", "--quiet"]


def _tree(tmp: Path) -> dict[str, int]:
    out = {}
    for p in sorted(tmp.rglob("*")):
        try:
            out[str(p.relative_to(tmp))] = p.stat().st_size if p.is_file() else -1
        except OSError:
            out[str(p.relative_to(tmp))] = -2
    return out


def _check(case: Case, rc: int, stderr: str, before: dict, tmp: Path, out: Path):
    assert rc == ens.EXIT_USAGE, f"exit code {rc}, stderr:\n{stderr}"
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    err = [ln for ln in lines if ln.startswith("warpgran.ensemble: error: ")]
    assert len(err) == 1, stderr
    # anything else on stderr is Warp's own start-up notice (no CUDA driver on this machine)
    assert all(ln in err or ln.startswith("Warp") for ln in lines), stderr
    assert case.needle in err[0], f"{case.needle!r} not named in: {err[0]}"
    assert not out.exists() or out.is_dir()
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
