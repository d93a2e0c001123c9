"""Frame files tied to their result, and the ends of runs (issue 30, items 2 and 3).

Every case runs the real entry (:func:`warpgran.ensemble.run.main`, in this process or as
``python -m warpgran.ensemble`` / ``python -m warpgran run`` where a signal or an exit needs a
process) on a tiny CPU run: a fixed pair in an 8 x 8 box at phi = 0.5, one transient and two
measured cycles, three realisations in tasks of two and one, frames of realisations 0 and 2 at
every cycle end. Each asserts the exit code, the one line, and that nothing was replaced or
lost. Frames and observables are compared with ``np.array_equal`` (a resumed run promises the
same bits), so there is no tolerance to justify.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

gsd_hoomd = pytest.importorskip("gsd.hoomd")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_ensemble import MPIRUN, _assert_same_observables, _env, _error_lines, _main, needs_mpirun  # noqa: E402
from hooked_ensemble import command as hooked  # noqa: E402

from warpgran.ensemble.arguments import EXIT_FAILURE, EXIT_USAGE  # noqa: E402
from warpgran.ensemble.context import TestHooks  # noqa: E402
from warpgran.ensemble.protocol import MAX_STOP_GRACE_S  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = """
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
[trajectory]
every = 1
realisations = [0, 2]
"""
#: the frame files of result r.h5: realisation 0 (task 0) and 2 (task 1) of the one point
FRAMES = ("r.h5.p0000.r000000.gsd", "r.h5.p0000.r000002.gsd")


def _frames(path: Path) -> list[dict]:
    """Every frame of a GSD file as plain arrays (step, particle data, log)."""
    out = []
    with gsd_hoomd.open(path, mode="r") as f:
        for fr in f:
            d = {"step": int(fr.configuration.step)}
            for k in ("position", "velocity", "image", "diameter", "mass", "typeid"):
                d[k] = np.asarray(getattr(fr.particles, k)).copy()
            d.update({f"log/{k}": np.asarray(v).copy() for k, v in fr.log.items()})
            out.append(d)
    return out


def _assert_same_frames(a: Path, b: Path):
    fa, fb = _frames(a), _frames(b)
    assert [f["step"] for f in fa] == [f["step"] for f in fb]
    for x, y in zip(fa, fb):
        assert x.keys() == y.keys()
        differ = [k for k in x if not np.array_equal(x[k], y[k])]
        assert not differ, f"frame at step {x['step']} differs in {differ}"


def _snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (names relative to it) and its bytes; links as their target."""
    out = {}
    for p in sorted(d.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(d))] = b"-> " + os.readlink(p).encode()
        elif p.is_file():
            out[str(p.relative_to(d))] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run: (its config, its directory with r.h5 and its frame files)."""
    mp = pytest.MonkeyPatch()
    d = tmp_path_factory.mktemp("ref")
    (d / "c.toml").write_text(CONFIG)
    assert _main([d / "c.toml", "--out", d / "r.h5"], mp) == 0
    mp.undo()
    return d / "c.toml", d


@pytest.fixture
def cfg(reference, tmp_path):
    c = tmp_path / "c.toml"
    shutil.copy(reference[0], c)
    return c


def _refused(capsys, rc, *words):
    """The run gave exit 2 and one line holding ``words``; returns the line."""
    lines = _error_lines(capsys.readouterr().err)
    assert rc == EXIT_USAGE and len(lines) == 1, lines
    assert all(w in lines[0] for w in words), lines[0]
    return lines[0]


def _stopped_run(cfg: Path, out: Path, monkeypatch, checkpoints: int = 1) -> dict[str, bytes]:
    """A run killed (test hook) after its ``checkpoints``-th checkpoint: task 0 at cycle 1, then 2,
    then (task 0 done) task 1 at cycle 1."""
    rc = _main([cfg, "--out", out, "--checkpoint-every", "0"], monkeypatch,
               hooks=TestHooks(interrupt_after=checkpoints))
    left = sorted(q.name for q in (out.parent / (out.name + ".run")).glob("task-*"))
    assert rc == EXIT_FAILURE and left == (["task-000000.ckpt.h5"] if checkpoints < 3 else
                                           ["task-000000.done.h5", "task-000001.ckpt.h5"]), left
    return _snapshot(out.parent)


def _sub(args: list[str], hooks: tuple = (), timeout: float = 120) -> subprocess.CompletedProcess:
    head = hooked(*hooks) if hooks else [sys.executable, "-m", "warpgran.ensemble"]
    return subprocess.run([*head, *map(str, args), "--no-figure", "--quiet"], check=False, cwd=ROOT,
                          capture_output=True, text=True, env=_env(WARPGRAN_NO_MPI="1"), timeout=timeout)


# ------------------------------------------------------------------ frame files tied to their result

def test_frames_are_named_from_the_full_result_name_and_carry_the_run_id(reference, tmp_path, monkeypatch):
    cfg, ref = reference
    assert sorted(p.name for p in ref.glob("*.gsd")) == list(FRAMES)
    # X.h5 and X.hdf5 side by side: their frames never share a file
    assert _main([cfg, "--out", tmp_path / "r.hdf5"], monkeypatch) == 0
    assert _main([cfg, "--out", tmp_path / "r.h5"], monkeypatch) == 0
    names = sorted(p.name for p in tmp_path.glob("*.gsd"))
    assert names == sorted(list(FRAMES) + [f.replace("r.h5", "r.hdf5") for f in FRAMES])
    with h5py.File(tmp_path / "r.h5") as f:
        run_id = f["run"].attrs["run_id"]
        files = [s.decode() if isinstance(s, bytes) else s for s in f["run"].attrs["trajectory_files"]]
    assert files == list(FRAMES) and len(run_id) == 16
    for name in FRAMES:
        for fr in _frames(tmp_path / name):
            assert bytes(fr["log/warpgran/result"]).decode() == "r.h5"
            assert bytes(fr["log/warpgran/run_id"]).decode() == run_id
        _assert_same_frames(ref / name, tmp_path / name)  # another path, the same run: the same bits


@pytest.mark.parametrize("kind", ["directory", "dangling link", "text file", "foreign GSD", "other result"])
def test_a_frame_path_that_is_not_this_results_is_refused_before_work(kind, cfg, tmp_path, monkeypatch, capsys):
    target = tmp_path / FRAMES[1]
    if kind == "directory":
        target.mkdir()
        (target / "keep.txt").write_text("mine")
    elif kind == "dangling link":
        target.symlink_to(tmp_path / "nowhere")
    elif kind == "text file":
        target.write_text("my notes\n")
    elif kind == "foreign GSD":
        with gsd_hoomd.open(target, mode="w") as f:  # a GSD file of another program: no warpgran log
            fr = gsd_hoomd.Frame()
            fr.particles.N = 1
            fr.particles.position = np.zeros((1, 3), np.float32)
            f.append(fr)
    else:  # warpgran frames of the result r.hdf5, renamed to r.h5's
        assert _main([cfg, "--out", tmp_path / "o" / "r.hdf5"], monkeypatch) == 0
        shutil.copy(tmp_path / "o" / FRAMES[1].replace("r.h5", "r.hdf5"), target)
        shutil.rmtree(tmp_path / "o")
    before = _snapshot(tmp_path)
    capsys.readouterr()
    line = _refused(capsys, _main([cfg, "--out", tmp_path / "r.h5"], monkeypatch), str(target), "refusing")
    assert "Traceback" not in line
    assert _snapshot(tmp_path) == before  # nothing written, nothing replaced: no result, no run directory


def test_frames_of_this_result_from_an_earlier_run_are_replaced(reference, cfg, tmp_path, monkeypatch):
    _, ref = reference
    # an earlier run of another config at this result path: a fresh run replaces result and frames
    assert _main([cfg, "--out", tmp_path / "r.h5", "--set", "run.seed=7"], monkeypatch) == 0
    assert _main([cfg, "--out", tmp_path / "r.h5"], monkeypatch) == 0
    _assert_same_observables(ref / "r.h5", tmp_path / "r.h5")
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


def test_missing_gsd_is_reported_before_any_work(cfg, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gsd", None)  # `import gsd.hoomd` raises ImportError
    monkeypatch.setitem(sys.modules, "gsd.hoomd", None)
    capsys.readouterr()
    _refused(capsys, _main([cfg, "--out", tmp_path / "r.h5"], monkeypatch), "needs the gsd package", "pip install gsd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


@pytest.mark.parametrize("over,words", [
    ("trajectory.realisations=[0, 3]", ("trajectory.realisations", "realisation 3", "0 to 2")),
    ("trajectory.realisations=[7]", ("trajectory.realisations", "realisation 7", "run.realisations = 3")),
    ("trajectory.every=4", ("trajectory.every = 4", "at most", "= 3")),
    ("trajectory.every=100000000000000000000", ("trajectory.every", "at most")),
])
def test_trajectory_values_outside_the_run_are_refused(over, words, cfg, tmp_path, monkeypatch, capsys):
    capsys.readouterr()
    _refused(capsys, _main([cfg, "--out", tmp_path / "r.h5", "--set", over], monkeypatch), *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_frame_name_too_long_for_the_file_system_is_refused_up_front(cfg, tmp_path, monkeypatch, capsys):
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    out = tmp_path / ("x" * (name_max - 30) + ".h5")  # the result's own name fits, its frames' do not
    capsys.readouterr()
    _refused(capsys, _main([cfg, "--out", out], monkeypatch), "too long", "shorter --out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


# ------------------------------------------------------------------ frames across a stop and a resume

def test_sigterm_then_resume_gives_the_frames_of_an_uninterrupted_run(reference, cfg, tmp_path, monkeypatch):
    _, ref = reference
    out = tmp_path / "r.h5"
    p = _sub([cfg, "--out", out, "--checkpoint-every", "600"], hooks=("--signal-after", "2"))
    assert p.returncode == 143, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "SIGTERM: task 0 checkpointed at cycle 2 of 3" in lines[0]
    assert not out.exists()
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref / "r.h5", out)
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


def _wait_for_the_lock(result: Path, timeout_s: float = 30.0) -> None:
    # mpirun returns once its launcher has passed on the abort; the last rank's exit, and with it
    # the kernel's release of its flock on <result>.lock, can follow a moment later on a loaded
    # machine (a fresh clone's CI run met it). A user would read "another run is writing this
    # result ... wait for it"; the test waits, up to 30 s, far above the sub-second it takes
    import fcntl

    lock = result.with_name(result.name + ".lock")
    t0 = time.monotonic()
    while lock.exists() and time.monotonic() - t0 < timeout_s:
        fd = os.open(lock, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return
        except OSError:
            time.sleep(0.1)
        finally:
            os.close(fd)


@pytest.mark.mpi
@needs_mpirun
def test_sigterm_to_both_ranks_then_a_serial_resume_gives_the_same_frames(reference, cfg, tmp_path, monkeypatch):
    # each rank runs one task (one frame file each) and is signalled after its first cycle (its
    # own test hook); the first stopped waits --stop-grace 5 for the other, so both checkpoint;
    # the resume on one rank writes each frame once, bitwise those of the uninterrupted run
    _, ref = reference
    out = tmp_path / "r.h5"
    p = subprocess.run([MPIRUN, "-n", "2", *hooked("--signal-after", "1"), str(cfg), "--out", str(out), "--no-figure",
                        "--quiet", "--checkpoint-every", "600", "--stop-grace", "5"], check=False, cwd=ROOT,
                       capture_output=True, text=True, env=_env(), timeout=240)
    assert p.returncode == 143 and "Traceback" not in p.stderr and not out.exists(), p.stderr
    assert sorted(q.name for q in (tmp_path / "r.h5.run").glob("task-*")) == ["task-000000.ckpt.h5",
                                                                           "task-000001.ckpt.h5"], p.stderr
    _wait_for_the_lock(out)
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref / "r.h5", out)
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


def test_frames_written_after_the_checkpoint_are_dropped_once(reference, cfg, tmp_path, monkeypatch):
    # killed after the second checkpoint (cycle 2): frames of cycles 0-2 on disk, the resume
    # rewrites cycle 3 only, never twice
    _, ref = reference
    out = tmp_path / "r.h5"
    _stopped_run(cfg, out, monkeypatch, checkpoints=2)
    assert [f["step"] for f in _frames(tmp_path / FRAMES[0])] == [0, 2000, 4000]
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


@pytest.mark.parametrize("damage,words", [
    ("deleted", ("is missing", "task-000000.ckpt.h5", "delete")),
    ("truncated", ("cannot be read as GSD", "refusing")),
    ("a text file", ("is not a GSD file", "refusing")),
    ("another run's", ("frames of another run", "task-000000.ckpt.h5", "delete")),
    ("a gap", ("holds 1 frame(s) up to cycle 1, expected 2", "delete")),
    ("swapped", ("holds frames of point 0 realisation 2, not of point 0 realisation 0", "swapped", "delete")),
])
def test_a_damaged_frame_file_blocks_the_resume_with_one_line(damage, words, reference, cfg, tmp_path, monkeypatch,
                                                              capsys):
    _, ref = reference
    out = tmp_path / "r.h5"
    _stopped_run(cfg, out, monkeypatch)
    frames = tmp_path / FRAMES[0]
    if damage == "deleted":
        frames.unlink()
    elif damage == "truncated":
        frames.write_bytes(frames.read_bytes()[:len(frames.read_bytes()) // 2])
    elif damage == "a text file":
        frames.write_text("not frames\n")
    elif damage == "another run's":  # the same result name, another config
        (tmp_path / "o").mkdir()
        assert _main([cfg, "--out", tmp_path / "o" / "r.h5", "--set", "run.seed=7"], monkeypatch) == 0
        shutil.copy(tmp_path / "o" / FRAMES[0], frames)
        shutil.rmtree(tmp_path / "o")
    elif damage == "swapped":  # this run's realisation 2 under realisation 0's name (a review found it passed)
        steps = len(_frames(frames))
        with gsd_hoomd.open(ref / FRAMES[1], mode="r") as f:  # the same config and name: the same run id
            kept = [f[i] for i in range(steps)]
        frames.unlink()
        with gsd_hoomd.open(frames, mode="w") as f:
            for fr in kept:
                f.append(fr)
    else:  # the relaxed state only: the frame of cycle 1 lost
        keep = _frames(frames)[:1]
        with gsd_hoomd.open(frames, mode="r") as f:
            first = f[0]
        frames.unlink()
        with gsd_hoomd.open(frames, mode="w") as f:
            f.append(first)
        assert len(keep) == 1
    before = _snapshot(tmp_path)
    capsys.readouterr()
    _refused(capsys, _main([cfg, "--out", out, "--resume"], monkeypatch), str(frames), *words)
    assert _snapshot(tmp_path) == before  # refused before any work, nothing touched
    if "delete" in words:  # as the line says: task 0 starts over with its frames, task 1 as well
        (tmp_path / "r.h5.run" / "task-000000.ckpt.h5").unlink()
        assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
        _assert_same_observables(ref / "r.h5", out)
        for name in FRAMES:
            _assert_same_frames(ref / name, tmp_path / name)


def test_a_done_tasks_deleted_frames_name_its_completion_record(cfg, tmp_path, monkeypatch, capsys):
    out = tmp_path / "r.h5"
    # a checkpoint after cycles 1 and 2 of task 0, then it finishes; interrupted in task 1
    _stopped_run(cfg, out, monkeypatch, checkpoints=3)
    assert (tmp_path / "r.h5.run" / "task-000000.done.h5").exists()
    (tmp_path / FRAMES[0]).unlink()
    before = _snapshot(tmp_path)
    capsys.readouterr()
    _refused(capsys, _main([cfg, "--out", out, "--resume"], monkeypatch), "is missing", "task-000000.done.h5")
    assert _snapshot(tmp_path) == before


# ------------------------------------------------------------------ the ends of runs

@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stop_signal_after_the_result_is_written_exits_0(sig, reference, cfg, tmp_path):
    _, ref = reference
    out = tmp_path / "r.h5"
    p = _sub([cfg, "--out", out], hooks=("--signal-after-result", "--signal", sig))
    assert p.returncode == 0, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and f"{sig} came after the result was completely written" in lines[0], p.stderr
    assert "is complete" in lines[0] and "Traceback" not in p.stderr
    _assert_same_observables(ref / "r.h5", out)
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted(["c.toml", "r.h5", *FRAMES])


@pytest.mark.parametrize("kind,words", [
    ("result", ("cannot write the result file", "No space left on device", "--resume")),
    ("done", ("cannot write the completion record", "No space left on device", "--resume")),
    ("checkpoint", ("cannot write the checkpoint", "No space left on device", "--resume")),
    ("frames", ("cannot write the frame file", "No space left on device", "--resume")),
])
def test_a_full_disk_is_one_line_and_the_resume_loses_nothing(kind, words, reference, cfg, tmp_path, monkeypatch,
                                                              capsys):
    _, ref = reference
    out = tmp_path / "r.h5"
    shutil.copy(ref / "r.h5", out)  # the previous result of this path
    previous = out.read_bytes()
    capsys.readouterr()
    rc = _main([cfg, "--out", out, "--checkpoint-every", "0"], monkeypatch, hooks=TestHooks(fail_write=kind))
    stderr = capsys.readouterr().err
    lines = _error_lines(stderr)
    assert rc == EXIT_FAILURE and len(lines) == 1 and "Traceback" not in stderr, stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert out.read_bytes() == previous  # the previous result, byte for byte
    assert not [q for q in tmp_path.rglob("*") if ".tmp" in q.name]  # no half-written file
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref / "r.h5", out)
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


@pytest.mark.parametrize("err", ["EROFS", "EIO"])
def test_another_io_error_writing_the_result_is_one_line_too(err, reference, cfg, tmp_path, monkeypatch, capsys):
    _, ref = reference
    out = tmp_path / "r.h5"
    capsys.readouterr()
    rc = _main([cfg, "--out", out], monkeypatch, hooks=TestHooks(fail_write="result", fail_errno=getattr(errno, err)))
    stderr = capsys.readouterr().err
    lines = _error_lines(stderr)
    assert rc == EXIT_FAILURE and len(lines) == 1 and "Traceback" not in stderr, stderr
    assert os.strerror(getattr(errno, err)) in lines[0] and "--resume" in lines[0], lines[0]
    assert not out.exists() and not [q for q in tmp_path.rglob("*") if ".tmp" in q.name]
    assert sorted(q.name for q in (tmp_path / "r.h5.run").glob("task-*")) == ["task-000000.done.h5",
                                                                           "task-000001.done.h5"]
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0  # the completion records, nothing recomputed
    _assert_same_observables(ref / "r.h5", out)
    with h5py.File(out) as f:
        assert all(f["run/tasks/resumed"][()])


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of 64 KiB (the tiny run's manifest and completion records fit, 45 KiB; its result,
    about 100 KiB, does not); remounted larger by the test to "free space"."""
    d = tmp_path / "disk"
    d.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)], check=False, capture_output=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({p.stderr.decode().strip()}); the TestHooks cases cover it")
    yield d
    subprocess.run(["umount", str(d)], check=False, capture_output=True)


@pytest.mark.parametrize("size,words", [
    ("64k", ("cannot write the result file", "No space left on device", "free space", "--resume")),
    ("16k", ("cannot write the completion record", "No space left on device", "free space", "--resume")),
])
def test_a_real_full_disk_is_one_line_without_a_crash(size, words, reference, cfg, small_disk):
    # a real ENOSPC, in a real process: HDF5 met it in its finalisers before (hundreds of ignored
    # exceptions, then a segmentation fault at exit); 16 KiB holds the manifest only
    _, ref = reference
    subprocess.run(["mount", "-o", f"remount,size={size}", str(small_disk)], check=True)
    out = small_disk / "r.h5"
    p = _sub([cfg, "--out", out, "--set", "trajectory.every=0", "--checkpoint-every", "600"])
    lines = _error_lines(p.stderr)
    assert p.returncode == EXIT_FAILURE and len(lines) == 1, p.stderr[-3000:]
    assert all(w in lines[0] for w in words), lines[0]
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr
    assert not out.exists() and not [q for q in small_disk.rglob("*") if ".tmp" in q.name]
    subprocess.run(["mount", "-o", "remount,size=1m", str(small_disk)], check=True)  # space freed
    assert _sub([cfg, "--out", out, "--set", "trajectory.every=0", "--resume"]).returncode == 0
    _assert_same_observables(ref / "r.h5", out)


def test_stop_grace_has_an_upper_bound(cfg, tmp_path, monkeypatch, capsys):
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        _main([cfg, "--out", tmp_path / "r.h5", "--stop-grace", str(2 * MAX_STOP_GRACE_S)], monkeypatch)
    _refused(capsys, e.value.code, "--stop-grace", f"<= {MAX_STOP_GRACE_S:g}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


#: longest wall time of the stalled run [s]: the uninterrupted subprocess runs of this file take
#: under 3 s here (start-up, relaxation, three cycles), then 1 s of grace; 30 s leaves the two
#: shared cores of the CI machine ten times that and is still a tenth of the 300 s stall
STALLED_RUN_WITHIN_S = 30.0


def test_sigterm_ends_the_run_within_the_stop_grace_even_in_a_long_cycle(reference, cfg, tmp_path, monkeypatch):
    # the signal comes after cycle 2 and the rank then sleeps 300 s (test hook), as inside a cycle
    # far longer than the grace: the run must still end 1 s after the signal, keeping the
    # checkpoint of cycle 1 (--checkpoint-every 0), and the resume must lose nothing
    _, ref = reference
    out = tmp_path / "r.h5"
    t0 = time.monotonic()
    p = _sub([cfg, "--out", out, "--checkpoint-every", "0", "--stop-grace", "1"],
             hooks=("--signal-after", "2", "--stall", "300"))
    waited = time.monotonic() - t0
    assert p.returncode == 143, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "not stopped within --stop-grace 1 s" in lines[0] and "--resume" in lines[0], p.stderr
    assert waited < STALLED_RUN_WITHIN_S, f"{waited:.0f} s: the grace did not end the run"
    assert not out.exists()
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref / "r.h5", out)
    for name in FRAMES:
        _assert_same_frames(ref / name, tmp_path / name)


def test_warpgran_run_refuses_a_frame_directory_with_one_line(cfg, tmp_path):
    (tmp_path / FRAMES[0]).mkdir()
    p = subprocess.run([sys.executable, "-m", "warpgran", "run", str(cfg), "--out", str(tmp_path / "r.h5"),
                        "--no-figure", "--quiet"], check=False, cwd=ROOT, capture_output=True, text=True,
                       env=_env(WARPGRAN_NO_MPI="1"), timeout=120)
    assert p.returncode == EXIT_USAGE and "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and "is a directory" in lines[0], p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == ["c.toml", FRAMES[0]]


def test_a_rank_above_0_knows_the_result_is_complete_after_rank_0_removed_the_run_directory(tmp_path):
    # the watchdog's exit code on ranks above 0 (a review: SIGTERM to rank 1 after "wrote" gave
    # 143 and "--resume continues"): complete once this rank handed over, the result exists and
    # rank 0 has removed the run directory, its last step after the atomic write
    from types import SimpleNamespace

    from warpgran.ensemble.context import RunState
    from warpgran.ensemble.run import _result_complete

    out = tmp_path / "r.h5"
    rundir = tmp_path / "r.h5.run"
    rundir.mkdir()
    out.write_bytes(b"an earlier result")
    one, zero = SimpleNamespace(rank=1, out=out), SimpleNamespace(rank=0, out=out)
    state = RunState(handed_over=True)
    assert not _result_complete(one, state)  # rank 0 still writing: the run directory is there
    rundir.rmdir()
    assert _result_complete(one, state)
    assert not _result_complete(one, RunState())  # before the hand-over the old file says nothing
    assert not _result_complete(zero, state) and _result_complete(zero, RunState(result_written=True))
