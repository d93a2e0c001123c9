"""The run's context: the test hooks make their faults where and when they say, and the frozen
context cannot change under the phases that read it."""

import dataclasses
import signal
from datetime import datetime, timezone
from pathlib import Path

import pytest

from warpgran.ensemble import protocol
from warpgran.ensemble.context import RunContext, RunState, TestHooks, TestInterrupt


def test_no_hook_makes_no_fault():
    hooks, state = TestHooks(), RunState()
    with protocol.StopSignals(state):
        hooks.before_tasks(0)
        for k in range(1, 5):
            hooks.after_cycle(k)
            hooks.after_checkpoint(k)
    assert state.stop is None


def test_each_hook_fails_where_and_when_it_says():
    with pytest.raises(RuntimeError, match="test hook fail_rank=1: rank 1 fails on purpose"):
        TestHooks(fail_rank=1).before_tasks(1)
    TestHooks(fail_rank=1).before_tasks(0)  # another rank runs on
    hooks = TestHooks(interrupt_after=3)
    hooks.after_checkpoint(2)
    with pytest.raises(TestInterrupt, match="interrupted after 3 checkpoint"):
        hooks.after_checkpoint(3)
    state, hooks = RunState(), TestHooks(signal_after=2, signal=signal.SIGINT)
    with protocol.StopSignals(state):
        hooks.after_cycle(1)
        assert state.stop is None
        hooks.after_cycle(2)  # the OS delivers it to the run's handler
        assert state.stop == signal.SIGINT


def test_the_context_is_frozen():
    ctx = RunContext(args=None, comm=None, rank=0, size=1, source="c.toml", out=Path("r.h5"), hooks=TestHooks(),
                     started=datetime.now(timezone.utc), t_start=0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctx.out = Path("other.h5")
