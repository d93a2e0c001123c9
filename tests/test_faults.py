"""Faults: a killed rank, damaged checkpoints, a full disk, two runs on one result path.

The promise under test (docs/reliability.md): whatever fails, nothing already computed is lost
and nothing wrong is written. A run that resumes after a fault gives the same result file
observables, bitwise, as an uninterrupted run (same device type; ``np.array_equal``, so there is
no tolerance to justify). Runs use test_ensemble's tiny scene (L = 8, 2 sweep points x 2 tasks).
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran.ensemble import run as ens
from warpgran.ensemble import scheduler
from warpgran.ensemble import checkpoint
from warpgran.ensemble import output_files
from warpgran.ensemble.arguments import EXIT_FAILURE, EXIT_USAGE
from warpgran.ensemble.context import TestHooks

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_ensemble import (MPIRUN, TINY, _assert_same_observables, _env, _error_lines, _main,  # noqa: E402
                           _wait_for_lock, needs_mpirun)
from test_checkpoint import flip_byte_of  # noqa: E402
from hooked_ensemble import command as hooked  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted serial run of the tiny config (2 measured cycles): {2: (config, result)}."""
    mp = pytest.MonkeyPatch()
    mp.setenv("WARPGRAN_NO_MPI", "1")
    d = tmp_path_factory.mktemp("ref")
    out = {}
    for cycles in (2,):
        cfg = d / f"tiny{cycles}.toml"
        cfg.write_text(TINY.format(cycles=cycles))
        res = d / f"ref{cycles}.h5"
        assert ens.main([str(cfg), "--out", str(res), "--no-figure", "--quiet"]) == 0
        out[cycles] = (cfg, res)
    mp.undo()
    return out


def _file_bytes(path):
    return Path(path).read_bytes()


# ------------------------------------------------------------------ a killed rank

def _rank_pid(mpirun_pid: int, rank: int) -> int | None:
    """The pid of MPI rank ``rank`` among the descendants of ``mpirun_pid`` (PMI_RANK of hydra)."""
    children: dict[int, list[int]] = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(p.name))
    todo, seen = [mpirun_pid], []
    while todo:
        q = todo.pop()
        seen.append(q)
        todo.extend(children.get(q, []))
    for pid in seen:
        try:
            env = (Path("/proc") / str(pid) / "environ").read_bytes().split(b"\0")
            cmd = (Path("/proc") / str(pid) / "cmdline").read_bytes()
        except OSError:
            continue
        if b"warpgran.ensemble" in cmd and f"PMI_RANK={rank}".encode() in env:
            return pid
    return None


@pytest.mark.mpi
@needs_mpirun
def test_sigkill_of_one_rank_then_resume_is_bitwise(reference, tmp_path, monkeypatch):
    cfg, ref = reference[2]
    out = tmp_path / "r.h5"
    run_dir = tmp_path / "r.h5.run"
    cmd = [MPIRUN, "-n", "2", sys.executable, "-m", "warpgran.ensemble", str(cfg), "--out", str(out),
           "--checkpoint-every", "0", "--no-figure", "--quiet"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # tasks of 2 and 1 realisations per point (3 cycles each); rank 1's share, as the scheduler
    # balances it (both points have the same particles and steps, so cost ~ batch size), is tasks
    # 2 and 3: kill it once task 2 has checkpointed its first cycle, so it still has at least two
    # cycles and a whole task to go
    tasks = scheduler.make_tasks([3, 3], [2, 2])
    share = scheduler.assign_tasks([float(t.size) for t in tasks], 1, 2)
    assert share == [2, 3]
    first = share[0]
    deadline = time.monotonic() + 120
    victim = None
    while time.monotonic() < deadline and p.poll() is None:
        if (run_dir / f"task-{first:06d}.ckpt.h5").exists():
            victim = _rank_pid(p.pid, 1)
            if victim:
                os.kill(victim, signal.SIGKILL)
                break
        time.sleep(0.01)
    _, stderr = p.communicate(timeout=120)
    assert victim is not None, f"rank 1 never checkpointed: {stderr}"
    assert p.returncode != 0 and not out.exists()
    left = sorted(q.name for q in run_dir.iterdir())
    assert f"task-{first:06d}.ckpt.h5" in left or f"task-{first:06d}.done.h5" in left, left
    # resume on one rank (the rank count never changes a result): nothing done is recomputed
    _wait_for_lock(out)
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)
    with h5py.File(out) as f:
        resumed = list(f["run/tasks/resumed"][()])
    assert resumed[first], "rank 1's checkpointed task was recomputed from scratch"
    assert not run_dir.exists() and not (tmp_path / "r.h5.lock").exists()


# ------------------------------------------------------------------ a stop signal (SLURM's time limit)

def test_sigterm_checkpoints_the_running_task_exits_143_and_resumes_bitwise(reference, tmp_path, monkeypatch):
    # the OS delivers SIGTERM after the first cycle (test hook); with --checkpoint-every 600 no
    # timed checkpoint exists, so the one left is the signal's
    cfg, ref = reference[2]
    out = tmp_path / "s.h5"
    p = subprocess.run([*hooked("--signal-after", "1"), str(cfg), "--out", str(out), "--no-figure",
                        "--quiet", "--checkpoint-every", "600"], cwd=ROOT, capture_output=True, text=True,
                       env=_env(WARPGRAN_NO_MPI="1"), timeout=240)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "SIGTERM: task 0 checkpointed at cycle 1 of 3" in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not out.exists()
    assert sorted(q.name for q in (tmp_path / "s.h5.run").glob("task-*")) == ["task-000000.ckpt.h5"]
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)
    with h5py.File(out) as f:
        assert list(f["run/tasks/resumed"][()]) == [True, False, False, False]


@pytest.mark.mpi
@needs_mpirun
def test_sigterm_to_both_ranks_checkpoints_both_and_resumes_bitwise(reference, tmp_path, monkeypatch):
    # as mpirun and srun deliver it: every rank signalled (here each by its own hook after its first
    # cycle); the first stopped waits --stop-grace for the other, so both running tasks checkpoint
    cfg, ref = reference[2]
    out = tmp_path / "m.h5"
    p = subprocess.run([MPIRUN, "-n", "2", *hooked("--signal-after", "1"), str(cfg), "--out", str(out),
                        "--no-figure", "--quiet", "--checkpoint-every", "600", "--stop-grace", "2"], cwd=ROOT,
                       capture_output=True, text=True, env=_env(), timeout=240)
    assert p.returncode == 128 + signal.SIGTERM and not out.exists(), p.stderr
    assert "Traceback" not in p.stderr
    share1 = scheduler.assign_tasks([2.0, 1.0, 2.0, 1.0], 1, 2)
    assert sorted(q.name for q in (tmp_path / "m.h5.run").glob("task-*")) == \
        ["task-000000.ckpt.h5", f"task-{share1[0]:06d}.ckpt.h5"], p.stderr
    _wait_for_lock(out)
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)


@pytest.mark.mpi
@needs_mpirun
def test_sigterm_to_mpirun_with_an_idle_rank_checkpoints_the_working_one(tmp_path, monkeypatch):
    # one task on two ranks (as on GPUs, where a task holds ~1e6 particles): rank 1 has nothing to
    # do and waits for rank 0. SIGTERM to mpirun reaches both; the idle rank must not die of it (the
    # launcher would then kill rank 0 before its checkpoint), and rank 0 must checkpoint and stop
    cfg = tmp_path / "one.toml"
    cfg.write_text(TINY.format(cycles=40).replace('"inclusions.d" = [0.5, 1.0]', '"inclusions.d" = [0.5]')
                   .replace("realisations = 3", "realisations = 2"))
    out, run_dir = tmp_path / "o.h5", tmp_path / "o.h5.run"
    cmd = [MPIRUN, "-n", "2", sys.executable, "-m", "warpgran.ensemble", str(cfg), "--out", str(out),
           "--no-figure", "--quiet", "--checkpoint-every", "0", "--stop-grace", "2"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and not (run_dir / "task-000000.ckpt.h5").exists():
        time.sleep(0.01)
    assert p.poll() is None, p.communicate()[1]
    p.send_signal(signal.SIGTERM)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, stderr
    assert "rank 0: SIGTERM: task 0 checkpointed at cycle" in stderr and "BAD TERMINATION" not in stderr, stderr
    assert not out.exists()
    _wait_for_lock(out)
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    assert _main([cfg, "--out", tmp_path / "ref.h5"], monkeypatch) == 0
    _assert_same_observables(tmp_path / "ref.h5", out)


# ------------------------------------------------------------------ damaged checkpoints

def test_corrupt_checkpoint_is_refused_then_recomputed(reference, tmp_path, monkeypatch, capsys):
    cfg, ref = reference[2]
    out = tmp_path / "r.h5"
    # 3 cycles per task, a checkpoint after cycles 1 and 2: task 0 finishes, task 1 stops at cycle 1
    assert _main([cfg, "--out", out, "--checkpoint-every", "0"], monkeypatch, hooks=TestHooks(interrupt_after=3)) == 1
    run_dir = tmp_path / "r.h5.run"
    ckpt = run_dir / "task-000001.ckpt.h5"
    state, _ = checkpoint.load_arrays(ckpt)
    flip_byte_of(ckpt, np.ascontiguousarray(state["sim/v"]).tobytes()[:16])  # a velocity bit flipped on disk
    before = {q.name: q.read_bytes() for q in run_dir.iterdir()}
    capsys.readouterr()
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == EXIT_USAGE
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1 and "task-000001.ckpt.h5" in err[0] and "checksum" in err[0] and "delete" in err[0]
    assert not out.exists() and {q.name: q.read_bytes() for q in run_dir.iterdir()} == before  # refused, untouched
    ckpt.unlink()  # as the message says: that task starts over, the finished one is kept
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)
    with h5py.File(out) as f:
        assert list(f["run/tasks/resumed"][()]) == [True, False, False, False]


def test_half_written_temporaries_of_a_killed_writer_are_ignored_and_removed(reference, tmp_path, monkeypatch):
    cfg, ref = reference[2]
    out = tmp_path / "r.h5"
    assert _main([cfg, "--out", out, "--checkpoint-every", "0"], monkeypatch, hooks=TestHooks(interrupt_after=3)) == 1
    run_dir = tmp_path / "r.h5.run"
    # what a SIGKILL during save_arrays leaves: a partial temporary beside the real files
    (run_dir / "task-000001.ckpt.h5.tmp4242.deadbeef").write_bytes(b"\x89HDF\r\n partial")
    (run_dir / "task-000002.done.h5.tmp4242.cafebabe").write_bytes(b"")
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)
    assert not run_dir.exists()


# ------------------------------------------------------------------ a full disk

def test_full_disk_while_writing_the_result_keeps_the_previous_one(reference, tmp_path, monkeypatch, capsys):
    cfg, ref = reference[2]
    out = tmp_path / "r.h5"
    out.write_bytes(_file_bytes(ref))  # the previous result of this path
    previous = _file_bytes(out)
    real = h5py.Group.create_dataset
    calls = {"n": 0}

    def create_dataset(self, *a, **k):
        # only the result file's temporary (r.h5.tmp<pid>.<hex>); completion records are not hit
        if Path(self.file.filename).name.startswith("r.h5.tmp"):
            calls["n"] += 1
            if calls["n"] == 25:  # mid-write: some groups done, most not
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *a, **k)

    monkeypatch.setattr(h5py.Group, "create_dataset", create_dataset)
    capsys.readouterr()
    assert _main([cfg, "--out", out], monkeypatch) == EXIT_FAILURE
    assert calls["n"] == 25
    err = _error_lines(capsys.readouterr().err)
    assert len(err) == 1 and "No space left on device" in err[0] and "--resume" in err[0]
    assert _file_bytes(out) == previous  # the previous result, byte for byte
    assert not [q for q in tmp_path.iterdir() if ".tmp" in q.name]
    run_dir = tmp_path / "r.h5.run"
    assert sorted(q.name for q in run_dir.glob("task-*")) == [f"task-{t:06d}.done.h5" for t in range(4)]
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    # space freed: --resume writes the result from the completion records, recomputing nothing
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)
    with h5py.File(out) as f:
        assert all(f["run/tasks/resumed"][()])


@pytest.fixture
def tiny_tmpfs(tmp_path):
    d = tmp_path / "mnt"
    d.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)], capture_output=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({p.stderr.decode().strip()}); the monkeypatched ENOSPC test covers it")
    yield d
    subprocess.run(["umount", str(d)], capture_output=True)


def test_real_full_disk_keeps_the_previous_result(reference, tiny_tmpfs):
    _, ref = reference[2]
    target = tiny_tmpfs / "r.h5"
    target.write_bytes(_file_bytes(ref))
    previous = _file_bytes(target)
    filler = tiny_tmpfs / "filler"
    with open(filler, "wb", buffering=0) as f:  # fill the disk to the last page
        try:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
        except OSError as e:
            assert e.errno == errno.ENOSPC
    with pytest.raises(OSError):
        with output_files.atomic_path(target) as tmp:
            tmp.write_bytes(previous)  # a new result as large as the old one cannot fit
    assert _file_bytes(target) == previous
    assert sorted(q.name for q in tiny_tmpfs.iterdir()) == ["filler", "r.h5"]
    with pytest.raises(OSError):  # a checkpoint on a full disk: refused, nothing left behind
        checkpoint.save_arrays(tiny_tmpfs / "c.h5", {"x": np.zeros(20000)})
    assert sorted(q.name for q in tiny_tmpfs.iterdir()) == ["filler", "r.h5"]


# ------------------------------------------------------------------ two runs, one result path

def test_output_lock_is_exclusive_and_survives_a_killed_holder(tmp_path):
    a = output_files.OutputLock(tmp_path / "r.h5").acquire()
    with pytest.raises(output_files.OutputBusy, match=f"pid {os.getpid()}"):
        output_files.OutputLock(tmp_path / "r.h5").acquire()  # flock: a second open file description conflicts
    a.release()
    assert not (tmp_path / "r.h5.lock").exists()
    # a holder killed by SIGKILL: the kernel drops its flock, the stale file is reused
    code = ("import sys, os; sys.path.insert(0, %r); from warpgran.ensemble import output_files; "
            "output_files.OutputLock(%r).acquire(); os.kill(os.getpid(), 9)") % (str(ROOT), str(tmp_path / "r.h5"))
    subprocess.run([sys.executable, "-c", code], timeout=60)
    assert (tmp_path / "r.h5.lock").exists()
    b = output_files.OutputLock(tmp_path / "r.h5").acquire()
    b.release()
    # temporaries are unique per call, not only per process
    with output_files.atomic_path(tmp_path / "x") as t1, output_files.atomic_path(tmp_path / "x") as t2:
        assert t1 != t2
        t1.write_text("1")
        t2.write_text("2")


def test_two_concurrent_runs_on_one_result_path(reference, tmp_path):
    cfg, ref = reference[2]
    out = tmp_path / "r.h5"
    cmd = [sys.executable, "-m", "warpgran.ensemble", str(cfg), "--out", str(out), "--no-figure", "--quiet"]
    env = _env(WARPGRAN_NO_MPI="1")
    first = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "r.h5.lock").exists() and time.monotonic() < deadline and first.poll() is None:
        time.sleep(0.01)
    assert first.poll() is None, "the first run ended before the second started"
    second = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert first.poll() is None, "the second run was refused only after the first ended: not a concurrency test"
    _, err1 = first.communicate(timeout=240)
    assert first.returncode == 0, err1
    assert second.returncode == EXIT_USAGE and "Traceback" not in second.stderr
    lines = _error_lines(second.stderr)
    assert len(lines) == 1 and "another run is writing" in lines[0] and "--out" in lines[0]
    _assert_same_observables(ref, out)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.h5"]


# ------------------------------------------------------------------ an unstable point

def test_unstable_point_stops_with_the_engine_error_and_writes_no_numbers(tmp_path, monkeypatch, capsys):
    # beyond the stable region (docs/reliability.md): one grid rebuild per tray cycle lets grains
    # move past the 0.3 skin, which the engine's own check reports (dt itself cannot be made
    # unstable through the CLI: validation rejects dt > t_c/10 before any work, see test_bad_input)
    cfg = tmp_path / "u.toml"
    cfg.write_text('[box]\nL = 8.0\n[grains]\nphi = 0.7\n[run]\ndt = 5e-4\ntransient_cycles = 0\ncycles = 2\n'
                   'realisations = 2\ndevice = "cpu"\n')
    out = tmp_path / "u.h5"
    capsys.readouterr()
    assert _main([cfg, "--out", out, "--set", "neighbors.rebuild_every=2000"], monkeypatch) == EXIT_FAILURE
    stderr = capsys.readouterr().err
    err = _error_lines(stderr)
    assert "Traceback" not in stderr and len(err) == 1
    assert "moved farther than neighbors.skin/2 = 0.3" in err[0] and "neighbors.rebuild_every = 2000" in err[0]
    assert not out.exists() and not list(tmp_path.glob("u.h5.tmp*")) and not list(tmp_path.glob("u.h5.run/*.done.h5"))
