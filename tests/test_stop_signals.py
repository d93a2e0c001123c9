"""Stop signals of issue 20: Ctrl-C (SIGINT) stops like SIGTERM, and a stop is never left
waiting for a cycle end when there is nothing to checkpoint yet.

Each run is a real process (``python -m warpgran.ensemble``, no MPI): a signal and the exit code
need one. The interrupted runs use a 1-realisation bed in an 8 x 8 box.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_ensemble import TINY, _assert_same_observables, _env, _error_lines, _main  # noqa: E402
from hooked_ensemble import command as hooked  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: a relaxation that takes hours: a melt of 5000 tau (1e7 steps) before the first cycle
LONG_MELT = """
[box]
L = 8.0
[grains]
phi = 0.7
[scene]
melt_time = 5000.0
[run]
dt = 5e-4
transient_cycles = 0
cycles = 1
realisations = 1
device = "cpu"
"""
#: seconds from the signal to the exit: Python runs the handler after the Warp launch in
#: progress, a melt chunk of 40 steps of 40 grains (about a millisecond on one core); the rest
#: is the interpreter's exit. 15 s allows for the two shared cores of the CI machine
STOP_WITHIN_S = 15.0


def _warm_kernels(cfg_text: str, tmp_path: Path):
    """Compile the relaxation's kernels in this process (the kernel cache is shared with the
    subprocess), so that the signal does not arrive during a first compilation, which Python
    cannot interrupt: a short melt of the same scene."""
    from warpgran.config.loading import load_config
    from warpgran.engine.simulation import Simulation
    from warpgran.ensemble.sweep import load_ensemble

    p = tmp_path / "warm.toml"
    p.write_text(cfg_text.replace("melt_time = 5000.0", "melt_time = 0.1"))
    cfg = load_ensemble(p).points[0].cfg
    Simulation(load_config(cfg.to_dict()), [0], device="cpu").run(steps=1)


def _wait_for(proc: subprocess.Popen, needle: str, timeout: float) -> str:
    """stderr of ``proc`` up to the first line containing ``needle`` (read without blocking)."""
    seen, buf = [], ""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stderr], [], [], 0.1)
        if ready:
            chunk = os.read(proc.stderr.fileno(), 65536).decode(errors="replace")
            buf += chunk
            seen.append(chunk)
            if needle in buf:
                return buf
    raise AssertionError(f"{needle!r} never came: {buf}")


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_stop_signal_during_the_relaxation_stops_within_seconds(sig, tmp_path):
    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG_MELT)
    _warm_kernels(LONG_MELT, tmp_path)
    out = tmp_path / "r.h5"
    p = subprocess.Popen([sys.executable, "-m", "warpgran.ensemble", str(cfg), "--out", str(out), "--no-figure",
                          "--progress-every", "0.5"], cwd=ROOT, env=_env(WARPGRAN_NO_MPI="1"),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # the heartbeat: the relaxation runs (and shows it does)
        head = _wait_for(p, "building and relaxing 1 realisation(s)", timeout=120)
        assert "so far" in head
        t0 = time.monotonic()
        p.send_signal(getattr(signal, sig))
        rest = p.communicate(timeout=120)[1].decode()
        waited = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    stderr = head + rest
    assert p.returncode == 128 + getattr(signal, sig), stderr
    assert waited < STOP_WITHIN_S, f"{waited:.1f} s to stop"
    lines = _error_lines(stderr)
    assert len(lines) == 1 and f"{sig}: task 0 stopped while building and relaxing" in lines[0], stderr
    assert "Traceback" not in stderr and not out.exists()
    assert not list((tmp_path / "r.h5.run").glob("task-*")), "nothing worth a checkpoint existed"


def test_sigint_checkpoints_the_running_task_exits_130_and_resumes_bitwise(tmp_path, monkeypatch):
    # as test_faults' SIGTERM case, with Ctrl-C's signal: the OS delivers SIGINT after the first
    # cycle (test hook); with --checkpoint-every 600 the checkpoint left is the signal's
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY.format(cycles=2))
    ref, out = tmp_path / "ref.h5", tmp_path / "s.h5"
    assert _main([cfg, "--out", ref], monkeypatch) == 0
    p = subprocess.run([*hooked("--signal-after", "2", "--signal", "SIGINT"), str(cfg), "--out", str(out),
                        "--no-figure", "--quiet", "--checkpoint-every", "600"], cwd=ROOT, capture_output=True,
                       text=True, env=_env(WARPGRAN_NO_MPI="1"), timeout=240)
    assert p.returncode == 130, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "SIGINT: task 0 checkpointed at cycle 2 of 3" in lines[0], p.stderr
    assert "Traceback" not in p.stderr and "KeyboardInterrupt" not in p.stderr and not out.exists()
    assert sorted(q.name for q in (tmp_path / "s.h5.run").glob("task-*")) == ["task-000000.ckpt.h5"]
    assert _main([cfg, "--out", out, "--resume"], monkeypatch) == 0
    _assert_same_observables(ref, out)


def test_stop_in_a_tasks_last_cycle_finishes_it_and_starts_no_other(tmp_path):
    # the signal comes in task 0's last cycle (cycle 3 = 1 transient + 2 measured): the task
    # finishes and writes its completion record, and the run stops before task 1 begins
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY.format(cycles=2).replace("batch = 2", "batch = 3"))  # one task per point
    out = tmp_path / "f.h5"
    p = subprocess.run([*hooked("--signal-after", "3"), str(cfg), "--out", str(out), "--no-figure",
                        "--quiet", "--checkpoint-every", "600"], cwd=ROOT, capture_output=True, text=True,
                       env=_env(WARPGRAN_NO_MPI="1"), timeout=240)
    assert p.returncode == 143, p.stderr
    lines = _error_lines(p.stderr)
    assert len(lines) == 1 and "SIGTERM: stopped before task 1" in lines[0], p.stderr
    assert sorted(q.name for q in (tmp_path / "f.h5.run").glob("task-*")) == ["task-000000.done.h5"]
