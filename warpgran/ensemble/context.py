"""What the phases of a run share: the frozen :class:`RunContext` every phase reads, the small
:class:`RunState` that changes while the run goes on (a stop signal seen, checkpoints written,
cycles run), and the :class:`TestHooks`, faults made on purpose for the test suite.

A run is :func:`warpgran.ensemble.run.main`; its phases are the functions of
:mod:`warpgran.ensemble.run`, a batch's run is :func:`warpgran.ensemble.protocol.run_batch`.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping

from .output_files import OutputLock


class WriteError(OSError):
    """A file of the run could not be written (a full disk, ...): one line that says what to do;
    what was written before (the run directory, a previous result) is kept."""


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
      its ``k``-th cycle, delivered by the OS to the run's stop handlers;
    * ``stall_s``: after that signal, the rank sleeps ``stall_s`` seconds before it goes on, as
      a rank inside a cycle far longer than ``--stop-grace`` would;
    * ``signal_after_result``: rank 0 sends itself ``signal`` once the result file is written;
    * ``fail_write = kind``: the write of the first file of that kind (``"result"``, ``"done"``
      a completion record, ``"checkpoint"``, ``"frames"``) raises ``OSError(fail_errno)``
      (ENOSPC by default, as a full disk would; EROFS, EIO ...).
    """

    __test__ = False  # not a test class for pytest

    fail_rank: int | None = None
    interrupt_after: int = 0
    signal_after: int = 0
    signal: int = signal.SIGTERM
    stall_s: float = 0.0
    signal_after_result: bool = False
    fail_write: str = ""
    fail_errno: int = errno.ENOSPC

    def before_write(self, kind: str, path: Path):
        """A file of ``kind`` is about to be written at ``path``."""
        if self.fail_write and self.fail_write == kind:
            raise OSError(self.fail_errno, os.strerror(self.fail_errno), str(path))

    def after_result(self):
        """Rank 0 has written the result file."""
        if self.signal_after_result:
            os.kill(os.getpid(), self.signal)

    def before_tasks(self, rank: int):
        """Rank ``rank`` is about to run its first task."""
        if self.fail_rank is not None and self.fail_rank == rank:
            raise RuntimeError(f"test hook fail_rank={rank}: rank {rank} fails on purpose")

    def after_cycle(self, cycles_run: int):
        """This rank has run ``cycles_run`` cycles."""
        if self.signal_after and cycles_run == self.signal_after:
            os.kill(os.getpid(), self.signal)  # delivered by the OS, to the stop handler
            if self.stall_s:
                time.sleep(self.stall_s)  # the handler only records: the sleep goes on (PEP 475)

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
    path, released however the run ends; ``stop_at``: ``time.monotonic()`` of the first stop
    signal; ``stopping``: this rank has raised its stop and waits out the grace time;
    ``result_written``: the result file is completely written (a stop after it is exit 0);
    ``handed_over``: this rank's tasks have gone to rank 0 (past the gather), so on a rank above 0
    the result is complete once rank 0 has removed the run directory.
    """

    stop: int | None = None
    stop_at: float | None = None
    stopping: bool = False
    result_written: bool = False
    handed_over: bool = False
    interruptible: str | None = None
    checkpoints: int = 0
    cycles_run: int = 0
    lock: OutputLock | None = None
