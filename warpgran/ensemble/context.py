"""What the phases of a run share: the frozen :class:`RunContext` every phase reads, the small
:class:`RunState` that changes while the run goes on (a stop signal seen, checkpoints written,
cycles run), and the :class:`TestHooks`, faults made on purpose for the test suite.

A run is :func:`warpgran.ensemble.run.main`; its phases are the functions of
:mod:`warpgran.ensemble.run`, a batch's run is :func:`warpgran.ensemble.protocol.run_batch`.
"""

from __future__ import annotations

import argparse
import os
import signal
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping

from .output_files import OutputLock


class TestInterrupt(RuntimeError):
    """Raised by the :attr:`TestHooks.interrupt_after` hook: the run stops as a kill would stop it."""

    __test__ = False  # not a test class for pytest


@dataclass(frozen=True)
class TestHooks:
    """Faults on purpose, for the test suite only (``main(argv, hooks=TestHooks(...))``; the
    default makes none).

    * ``fail_rank``: that rank raises ``RuntimeError`` before its first task;
    * ``interrupt_after = k``: a rank raises :class:`TestInterrupt` after writing its ``k``-th
      checkpoint, as if the job had been killed (the run directory stays for ``--resume``);
    * ``signal_after = k``: a rank sends itself ``signal`` (SIGTERM by default, a number) after
      its ``k``-th cycle, delivered by the OS to the run's stop handlers.
    """

    __test__ = False  # not a test class for pytest

    fail_rank: int | None = None
    interrupt_after: int = 0
    signal_after: int = 0
    signal: int = signal.SIGTERM

    def before_tasks(self, rank: int):
        """Rank ``rank`` is about to run its first task."""
        if self.fail_rank is not None and self.fail_rank == rank:
            raise RuntimeError(f"test hook fail_rank={rank}: rank {rank} fails on purpose")

    def after_cycle(self, cycles_run: int):
        """This rank has run ``cycles_run`` cycles."""
        if self.signal_after and cycles_run == self.signal_after:
            os.kill(os.getpid(), self.signal)  # delivered by the OS, to the stop handler

    def after_checkpoint(self, checkpoints: int):
        """This rank has written ``checkpoints`` checkpoints."""
        if self.interrupt_after and checkpoints >= self.interrupt_after:
            raise TestInterrupt(f"test hook interrupt_after={self.interrupt_after}: "
                                f"interrupted after {checkpoints} checkpoint(s)")


@dataclass(frozen=True)
class RunContext:
    """What every phase of a run on this rank reads, fixed before the first one.

    ``args`` the parsed command line (:func:`warpgran.ensemble.run.parse_args`), ``comm`` the
    communicator (mpi4py's or :class:`~warpgran.ensemble.scheduler.SerialComm`) and this
    ``rank`` of ``size``; ``source`` the ensemble config (a path, or the embedded default),
    ``out`` the result file; ``hooks`` the test hooks; ``started`` (UTC) and ``t_start``
    (``time.monotonic()`` [s]) the run's start, for the result file's provenance.
    """

    args: argparse.Namespace
    comm: Any
    rank: int
    size: int
    source: str | Path | Mapping
    out: Path
    hooks: TestHooks
    started: datetime
    t_start: float


@dataclass
class RunState:
    """What changes while the run goes on, on this rank.

    ``stop``: the number of the first stop signal seen (None before one came);
    ``interruptible``: where this rank is while in a phase that a stop signal ends at once
    (:func:`warpgran.ensemble.protocol.interruptible`), else None; ``checkpoints`` written and
    ``cycles_run`` so far (the test hooks count them); ``lock``: rank 0's lock of the result
    path, released however the run ends.
    """

    stop: int | None = None
    interruptible: str | None = None
    checkpoints: int = 0
    cycles_run: int = 0
    lock: OutputLock | None = None
