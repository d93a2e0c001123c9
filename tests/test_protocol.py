"""The task protocol without a simulation: the work left at a resume, the stop signals (recorded
at a cycle end, or raised at once in a phase with nothing to checkpoint), the fingerprints that
tie a task file to its config and layout, and a shared batch's results cut into its tasks.

The runs themselves (checkpoint, resume to the same bits, a signal's exit code) are
tests/test_ensemble.py, tests/test_stop_signals.py and tests/test_faults.py."""

import os
import signal

import h5py
import numpy as np
import pytest

from warpgran.ensemble import checkpoint
from warpgran.ensemble import protocol
from warpgran.ensemble import scheduler
from warpgran.ensemble.context import RunState
from warpgran.ensemble.sweep import load_ensemble
from conftest import tiny_toml


def test_work_left_at_a_resume_from_done_records_and_checkpoints(tmp_path):
    # the resume balances the ranks on the work left: a done task 0, a task checkpointed at cycle
    # 1 of 3 (transient 1 + 2 cycles), an unreadable checkpoint (counted whole), an unstarted task
    (tmp_path / "tiny.toml").write_text(tiny_toml())
    e = load_ensemble(tmp_path / "tiny.toml")
    tasks = scheduler.make_tasks([p.cfg.run.realisations for p in e.points], [2] * len(e.points))
    rd = checkpoint.RunDirectory(tmp_path / "w.h5")
    rd.create({"points": [], "tasks": []})
    rd.task_path(0, "done").write_bytes(b"")
    with h5py.File(rd.task_path(1, "ckpt"), "w") as f:
        f.attrs["cycles_done"] = 1
    rd.task_path(2, "ckpt").write_bytes(b"not hdf5")
    cycles = [p.cfg.run.transient_cycles + p.cfg.run.cycles for p in e.points]
    assert cycles == [3, 3]
    batches = scheduler.make_batches(tasks, scheduler.conditions([p.cfg for p in e.points]))
    assert [b.tasks for b in batches] == [(t,) for t in tasks]  # run.batch_by = "point": a task each
    assert protocol.work_left(rd, batches, cycles) == [0.0, 1.0 - 1 / 3, 1.0, 1.0]  # the same float expression


def test_a_stop_signal_is_recorded_and_raised_only_where_nothing_is_lost():
    before = signal.getsignal(signal.SIGUSR1)
    state = RunState()
    with protocol.StopSignals(state):
        os.kill(os.getpid(), signal.SIGUSR1)  # a cycle runs: recorded, the batch checkpoints at its end
        assert state.stop == signal.SIGUSR1
        os.kill(os.getpid(), signal.SIGTERM)
        assert state.stop == signal.SIGUSR1  # the first signal is the one reported
        with pytest.raises(protocol.Stopped, match="SIGUSR1: stopped at once; the same command with --resume"):
            with protocol.interruptible(state, "stopped at once"):  # one came before the phase began
                pass
    assert signal.getsignal(signal.SIGUSR1) == before  # the old handlers are back
    state = RunState()
    with protocol.StopSignals(state):
        with pytest.raises(protocol.Stopped, match="SIGTERM: in the relaxation") as e:
            with protocol.interruptible(state, "in the relaxation"):
                os.kill(os.getpid(), signal.SIGTERM)
        assert e.value.signum == signal.SIGTERM and state.interruptible is None


def test_fingerprints_tie_task_files_to_their_config_and_layout():
    tasks = scheduler.make_tasks([3, 3], [2, 2])
    fp = {t.id: protocol.task_fingerprint("[box]\nL = 8.0\n", t) for t in tasks}
    assert len(set(fp.values())) == len(tasks)  # a task's place is in its fingerprint
    assert protocol.task_fingerprint("[box]\nL = 9.0\n", tasks[0]) != fp[0]  # and its config
    alone, shared = scheduler.make_batches(tasks, [[0], [1]]), scheduler.make_batches(tasks, [[0, 1]])
    assert protocol.batch_fingerprint(alone[0], fp) == fp[0]  # a batch of one task: the task's
    assert protocol.batch_fingerprint(shared[0], fp) not in fp.values()


def test_a_shared_batch_is_cut_into_its_tasks_rows():
    tasks = scheduler.make_tasks([3, 3], [2, 2])
    batch = scheduler.make_batches(tasks, [[0, 1]])[0]  # tasks 0 and 2: realisations 0-1 of each point
    rows = np.arange(8.0).reshape(4, 2)
    parts = protocol.split_rows(batch, {"bed_energies": rows})
    assert [p["bed_energies"].tolist() for p in parts] == [rows[:2].tolist(), rows[2:].tolist()]
    with pytest.raises(RuntimeError, match="'jump_hist_xy' is not per realisation"):
        protocol.split_rows(batch, {"jump_hist_xy": np.zeros((4, 4), dtype=np.int64)})
