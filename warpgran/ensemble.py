"""The ensemble: sweep points x realisations over MPI ranks, exact reductions, one HDF5 file.

Run::

    mpirun -n 2 python -m warpgran.ensemble                      # the embedded default (~2 min)
    mpirun -n 4 python -m warpgran.ensemble configs/x.toml --out results/x.h5 --set run.realisations=64
    mpirun -n 4 python -m warpgran.ensemble configs/x.toml --out results/x.h5 --resume
    python -m warpgran.ensemble configs/x.toml                   # serial; works without mpi4py

What happens, in order (every rank runs the same steps; ``rank`` 0 also writes):

1. Every rank reads the config, expands its ``[sweep]`` (:mod:`warpgran.sweep`) and validates
   every point; an error on any rank stops every rank before any work, with one line on stderr
   and exit code 2, and no file is written.
2. Each rank picks its device (:func:`device_for_rank`: ``cuda:<local rank % GPUs>``).
3. Rank 0 fixes the batch sizes: ``run.batch`` realisations (0 = :func:`auto_batch` for rank
   0's device). Every rank then runs the pre-flight (:mod:`warpgran.preflight`) of each point's
   largest task on its own device: counts, array sizes against Warp's 2 GiB limit, and memory
   against what its host (shared by the ranks on it) or GPU has free; the task count against
   :data:`MAX_TASKS`. A failure anywhere is one line and exit code 2 on every rank, before any
   file is written. Then the task list: task = (sweep point, batch of consecutive realisation indices); tasks are
   numbered point by point, batches in realisation order, and spread over the ranks by their
   work (:func:`assign_tasks`, longest first to the least loaded rank). Every realisation's trajectory depends only on
   ``(config, realisation index)`` (see :mod:`warpgran.simulation`), never on its rank or batch.
4. Rank 0 creates (or, with ``--resume``, checks) the run directory ``<out>.run/`` and loads
   every Warp module once (the ranks share one kernel cache), then all ranks start.
5. Each rank runs its tasks cycle by cycle (:class:`~warpgran.observables.Measurement`),
   checkpointing every ``--checkpoint-every`` seconds and writing a completion record per task;
   with ``--resume`` completed tasks are read back, never recomputed, and started ones continue
   from their checkpoint, to the same bits as an uninterrupted run.
6. Results are gathered to rank 0 and combined per point (:func:`combine`): "stack" results
   (one row per realisation) are concatenated in realisation order, "sum" results (int64
   counts) summed. The same config therefore gives identical observables on 1, 2 or N ranks
   (bitwise on the same device type). Rank 0 writes the HDF5 file (:mod:`warpgran.io`)
   atomically, draws a figure where the sweep has ``inclusions.d``, and removes the run dir.

Failures: a user mistake (bad config, a task that cannot fit, mismatched ``--resume``, an output
path that cannot be written or holds something that is not warpgran's, a result path that
another run holds, a damaged, foreign or mismatched task file at ``--resume``) is one line
on stderr and exit code 2, before any work; an exception on any rank (:class:`~warpgran.simulation.SimulationError` as one line,
others with a traceback) calls ``COMM_WORLD.Abort(1)`` when there is more than one rank, which
ends every rank within seconds instead of leaving them waiting in a collective. An ``OSError``
(a full disk, a file system gone read-only) is one line too. Nothing computed is lost: completed
tasks stay in the run directory until the result file is written, so ``--resume`` after any
failure (a killed rank, a full disk while writing the result) recomputes none of them.

Stop signals (:data:`STOP_SIGNALS`: SIGTERM, as SLURM sends at its time limit or on pre-emption,
SIGUSR1, and SIGINT, Ctrl-C): a rank finishes the cycle it is in, checkpoints its running task, and exits with
128 + the signal number (143 for SIGTERM, 130 for SIGINT) and one line on stderr; no result file is written and
``--resume`` continues to the same bits. Where there is no state worth a checkpoint yet (the
device start-up, the kernels' warm-up, building and relaxing a task's scenes, a task's first
cycle) the rank stops at once instead, within seconds (:func:`_interruptible`): a relaxation
can take far longer than a cycle. A long relaxation logs a heartbeat every
``--progress-every`` seconds. With several ranks the first one stopped waits
``--stop-grace`` seconds (:data:`STOP_GRACE_S` by default) for the others (``mpirun`` and ``srun``
signal every rank), then ends the job; ranks without work wait at a final barrier, where the
handlers still hold. So a run stopped this way loses at most one cycle per rank, not
``--checkpoint-every``, provided a cycle fits in the grace time and the launcher's own kill delay.

Two runs aimed at one result path: rank 0 holds ``<out>.lock`` (:class:`warpgran.io.OutputLock`)
from step 4 to the end; the second run stops with exit code 2 and touches nothing.

Test hooks (environment variables, for the test suite only):

* ``WARPGRAN_TEST_FAIL_RANK=r``: rank ``r`` raises ``RuntimeError`` before its first task.
* ``WARPGRAN_TEST_INTERRUPT_AFTER=k``: a rank raises after writing its ``k``-th checkpoint, as
  if the job had been killed (the run directory stays for ``--resume``).
* ``WARPGRAN_TEST_SIGTERM_AFTER=k``: a rank sends itself SIGTERM after its ``k``-th cycle
  (``WARPGRAN_TEST_SIGNAL=SIGINT``, say, sends that signal instead).
* ``WARPGRAN_NO_MPI=1``: do not import mpi4py; run on one rank (as without MPI installed).

This is the only module that imports MPI (lazily); the physics modules never do.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import platform
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from . import __version__
from . import io as wio
from . import trajectory
from .config import ConfigError, load_config
from .sweep import Ensemble, load_ensemble

log = logging.getLogger("warpgran.ensemble")

#: the embedded default ensemble config
DEFAULT_CONFIG = Path(__file__).with_name("defaults") / "default.toml"
#: MPI tag of progress messages to rank 0
PROGRESS_TAG = 17
#: exit codes: user mistakes, failures
EXIT_USAGE, EXIT_FAILURE = 2, 1

#: particles per batch at which a CUDA device is near its throughput plateau. PROVISIONAL:
#: from WARP.md's H100 measurement of this model (2.2e9 particle-steps/s at 1024 x 975 grains,
#: 2.3e9 at 4096 x 975); the performance work will measure the optimum per GPU.
CUDA_PARTICLES_PER_BATCH = 1_000_000
#: largest auto batch on CUDA (realisations)
CUDA_MAX_BATCH = 4096
#: particles per batch on CPU that make launch overhead negligible (a few microseconds per
#: launch against about 0.4 microseconds per particle-step of one serial core)
CPU_PARTICLES_PER_BATCH = 2000


class _TestInterrupt(RuntimeError):
    """Raised by the WARPGRAN_TEST_INTERRUPT_AFTER hook."""


class _Stopped(RuntimeError):
    """Raised after a stop signal once this rank's running task is checkpointed; ``what`` says
    where it stopped."""

    def __init__(self, signum: int, what: str):
        super().__init__(f"{signal.Signals(signum).name}: {what}; the same command with --resume continues")
        self.signum = signum


#: signals that stop a run cleanly: checkpoint the running task at the end of its cycle, exit
#: 128 + signal number. SIGTERM is what SLURM (at the time limit or on pre-emption), mpirun and
#: kill send; SIGUSR1 is for ``#SBATCH --signal=USR1@<seconds>``, a warning before the limit;
#: SIGINT is Ctrl-C (exit 130), which would otherwise lose the cycles since the last checkpoint.
STOP_SIGNALS = ("SIGTERM", "SIGUSR1", "SIGINT")
#: largest value of a seconds option: ``time.sleep`` raises OverflowError from about 9.2e9 s
#: (2^63 ns, the platform's clock type) on Linux; 1e9 s (31 years) is "never" for any run
MAX_SECONDS = 1.0e9
#: default of ``--stop-grace``: with several ranks, the first one stopped waits this long [s]
#: before ending the job (MPI_Abort), so that ranks signalled with it finish their cycle and
#: checkpoint too
STOP_GRACE_S = 10.0


class _StopSignals:
    """Install handlers for :data:`STOP_SIGNALS` that record the signal in ``hooks["stop"]``;
    the old handlers come back on exit (the ensemble also runs inside other programs and tests).
    Outside the main thread signals cannot be caught, and nothing is installed.

    Inside an :func:`_interruptible` phase (``hooks["interruptible"]`` set: device start-up,
    module warm-up, building and relaxing a task's scenes, its first cycle) there is no state
    worth a checkpoint, and the handler raises :class:`_Stopped` at once instead of waiting for a
    cycle end that may be far away; Python runs it between two Warp launches, within seconds."""

    def __init__(self, hooks: dict):
        self.hooks, self.old = hooks, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for name in STOP_SIGNALS:
                sig = getattr(signal, name, None)
                if sig is not None:
                    self.old[sig] = signal.signal(sig, self._record)
        return self

    def _record(self, signum, frame):
        self.hooks.setdefault("stop", signum)
        what = self.hooks.get("interruptible")
        if what:
            self.hooks["interruptible"] = None  # raise once; a second signal only records
            raise _Stopped(self.hooks["stop"], what)

    def __exit__(self, *exc):
        for sig, old in self.old.items():
            # None: the old handler was not installed from Python (embedded use); give back the default
            signal.signal(sig, signal.SIG_DFL if old is None else old)
        return False


@contextlib.contextmanager
def _interruptible(hooks: dict, what: str):
    """A phase without state worth a checkpoint: a stop signal raises :class:`_Stopped` (``what``
    says where) at once, also one that came before the phase began (see :class:`_StopSignals`)."""
    if "stop" in hooks:
        raise _Stopped(hooks["stop"], what)
    hooks["interruptible"] = what
    try:
        yield
    finally:
        hooks["interruptible"] = None


class _Heartbeat:
    """While a long phase without cycles runs (building and relaxing a task's scenes, which
    includes the first compilation of the kernels), log ``message`` and the seconds so far every
    ``every`` seconds from a daemon thread (Warp's launches release the GIL)."""

    def __init__(self, message: str, every: float, enabled: bool = True):
        self.message, self.every, self.enabled = message, every, enabled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    def _beat(self):
        while not self._stop.wait(self.every):
            log.info("%s: %s so far", self.message, _fmt_time(time.monotonic() - self.t0))

    def __enter__(self):
        if self.enabled:
            log.debug("%s", self.message)
            self._thread = threading.Thread(target=self._beat, name="warpgran-heartbeat", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        return False


# ------------------------------------------------------------------ communicators

class SerialComm:
    """A one-rank stand-in for ``mpi4py.MPI.COMM_WORLD`` (no MPI installed, or not wanted)."""

    rank = 0
    size = 1

    def Get_rank(self):
        return 0

    def Get_size(self):
        return 1

    def bcast(self, obj, root=0):
        return obj

    def gather(self, obj, root=0):
        return [obj]

    def allgather(self, obj):
        return [obj]

    def barrier(self):
        pass

    def iprobe(self, source=None, tag=None):
        return False

    def isend(self, obj, dest, tag=0):  # pragma: no cover - never called with one rank
        raise RuntimeError("SerialComm has no other rank")

    def Split_type(self, split_type, key=0):
        return self

    def Abort(self, code=1):  # pragma: no cover
        os._exit(code)


def get_comm():
    """``mpi4py.MPI.COMM_WORLD``, or :class:`SerialComm` if mpi4py is missing or WARPGRAN_NO_MPI=1."""
    if os.environ.get("WARPGRAN_NO_MPI"):
        return SerialComm()
    try:
        from mpi4py import MPI
    except Exception as e:  # ImportError, or a libmpi that cannot be loaded (RuntimeError)
        log.debug("mpi4py not usable (%s): running on one rank", e)
        return SerialComm()
    return MPI.COMM_WORLD


def local_rank(comm, split_type=None) -> int:
    """This rank's index among the ranks of its node: ``comm.Split_type(COMM_TYPE_SHARED)``.

    ``split_type`` defaults to ``MPI.COMM_TYPE_SHARED`` (tests pass a fake communicator and any
    value). :class:`SerialComm` is rank 0 of its node.
    """
    if isinstance(comm, SerialComm):
        return 0
    if split_type is None:
        from mpi4py import MPI

        split_type = MPI.COMM_TYPE_SHARED
    node = comm.Split_type(split_type, key=comm.Get_rank())
    r = node.Get_rank()
    if hasattr(node, "Free"):
        node.Free()
    return r


def device_for_rank(requested: str, local: int, n_cuda: int) -> str:
    """The Warp device of a rank: a pure function of the request, local rank and GPU count.

    ``auto`` -> ``cuda:<local % n_cuda>`` when the node has GPUs, else ``cpu``; ``cuda`` ->
    ``cuda:<local % n_cuda>`` (``cuda:0`` with no GPU, which then fails with a clear message);
    ``cpu`` and an explicit ``cuda:N`` are taken as given (every rank on that device).
    """
    if requested in ("auto", "cuda"):
        if n_cuda > 0:
            return f"cuda:{local % n_cuda}"
        return "cpu" if requested == "auto" else "cuda:0"
    return requested


def auto_batch(device: str, n_particles: int, realisations: int) -> int:
    """Realisations per task when ``run.batch = 0``, for one rank's device.

    * CUDA: enough realisations that a batch holds about :data:`CUDA_PARTICLES_PER_BATCH`
      particles (one grouped grid, one launch per kernel and step for all of them), at most
      :data:`CUDA_MAX_BATCH`. A 975-particle realisation gives 1026. PROVISIONAL: the constant
      comes from one H100 measurement (WARP.md) and will be replaced by the performance work.
    * CPU: Warp runs kernels serially on one core, so a batch does not run faster per particle;
      it only amortises launch overhead. The smallest batch with about
      :data:`CPU_PARTICLES_PER_BATCH` particles does that and keeps tasks small, which balances
      the load over ranks and keeps checkpoints and lost work on interruption small.

    Never more than ``realisations``. The batch size never changes a result (a realisation's
    trajectory does not depend on its batch); it fixes the task list, which ``--resume`` checks.
    """
    if device.startswith("cuda"):
        b = min(CUDA_MAX_BATCH, math.ceil(CUDA_PARTICLES_PER_BATCH / max(n_particles, 1)))
    else:
        b = math.ceil(CPU_PARTICLES_PER_BATCH / max(n_particles, 1))
    return max(1, min(int(b), int(realisations)))


# ------------------------------------------------------------------ tasks

@dataclass(frozen=True)
class Task:
    """A batch of consecutive realisations ``first .. stop-1`` of sweep point ``point``."""

    id: int
    point: int
    first: int
    stop: int

    @property
    def indices(self) -> list[int]:
        return list(range(self.first, self.stop))

    @property
    def size(self) -> int:
        return self.stop - self.first


def make_tasks(realisations: Sequence[int], batches: Sequence[int]) -> list[Task]:
    """Tasks of points with ``realisations[p]`` realisations in batches of ``batches[p]``.

    Numbered point by point, each point's batches in realisation order: a pure function of
    its arguments, so every rank builds the same list.
    """
    tasks: list[Task] = []
    for p, (R, B) in enumerate(zip(realisations, batches)):
        if B < 1:
            raise ValueError("batch size must be >= 1")
        for first in range(0, R, B):
            tasks.append(Task(len(tasks), p, first, min(first + B, R)))
    return tasks


@dataclass(frozen=True)
class Batch:
    """Tasks advanced together in one :class:`~warpgran.observables.Measurement`.

    With ``run.batch_by = "point"`` a batch is one task. With ``"condition"`` it is the k-th task
    of every point of one condition (points whose configs differ only in
    :data:`~warpgran.config.SLOT_KEYS`), in point order: one large batch at the large-batch rate
    instead of many small ones. Every realisation runs as in a batch of its own (its scene and
    noise depend on its point's config and its index only), so the layout changes no result.
    """

    id: int
    tasks: tuple[Task, ...]

    @property
    def size(self) -> int:
        return sum(t.size for t in self.tasks)


def conditions(cfgs: Sequence) -> list[list[int]]:
    """Point indices grouped by condition, in order of their first point.

    Points with ``run.batch_by = "condition"`` whose configs differ only in
    :data:`~warpgran.config.SLOT_KEYS` form one group; every other point is a group alone.
    """
    from .config import SLOT_KEYS

    groups: list[list[int]] = []
    for p, cfg in enumerate(cfgs):
        if cfg.run.batch_by == "condition":
            for g in groups:
                ref = cfgs[g[0]]
                if ref.run.batch_by == "condition" and ref.first_difference(cfg, ignore=SLOT_KEYS) is None:
                    g.append(p)
                    break
            else:
                groups.append([p])
        else:
            groups.append([p])
    return groups


def make_batches(tasks: Sequence[Task], groups: Sequence[Sequence[int]]) -> list[Batch]:
    """Batches of ``tasks``: the k-th task of every point of a group together (see :class:`Batch`).

    The points of a group must have the same task layout (the same realisations and batch
    size: guaranteed for points of one condition). Numbered in order of their first task, so
    one-point groups give batch i = task i.
    """
    by_point: dict[int, list[Task]] = {}
    for t in tasks:
        by_point.setdefault(t.point, []).append(t)
    out = []
    for group in groups:
        lists = [by_point.get(p, []) for p in group]
        layout = [[(t.first, t.stop) for t in ts] for ts in lists]
        if any(lay != layout[0] for lay in layout):
            raise ValueError(f"points {list(group)} share a condition but not a task layout")
        out.extend(tuple(ts[k] for ts in lists) for k in range(len(layout[0])))
    out.sort(key=lambda members: members[0].id)
    return [Batch(i, members) for i, members in enumerate(out)]


def task_costs(tasks: Sequence[Task], particles: Sequence[int], steps: Sequence[int]) -> list[float]:
    """Work of each task [particle-steps]: realisations x particles x steps of its point.

    ``particles[p]`` and ``steps[p]`` (transient and measured, in time steps) of sweep point p.
    Only the ratios matter (:func:`assign_tasks`); the per-realisation fixed costs are ignored.
    """
    return [float(t.size) * particles[t.point] * steps[t.point] for t in tasks]


def assign_tasks(costs: Sequence[float], rank: int, size: int) -> list[int]:
    """Task ids of ``rank`` among ``size`` ranks, balanced by ``costs`` (one per task).

    Longest processing time first: tasks in order of decreasing cost (ties by id) each go to the
    rank with the least work so far (ties to the lowest rank). Every rank computes the same
    partition, the largest load is at most 4/3 of the optimum (Graham's bound), and equal costs
    reduce to round robin, ``t % size == rank``. Round robin itself can be far off: a point of 4
    realisations in batches of 3 gives tasks of 3 and 1, and on two ranks every 3 lands on rank 0.
    Every task goes to exactly one rank; which rank runs a task cannot change its result.
    Returns the ids in increasing order.
    """
    if not 0 <= rank < size:
        raise ValueError(f"rank {rank} outside 0..{size - 1}")
    import heapq

    loads = [(0.0, r) for r in range(size)]  # a heap: the least loaded rank first, ties to the lowest
    mine = []
    for t in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        load, r = heapq.heappop(loads)
        heapq.heappush(loads, (load + costs[t], r))
        if r == rank:
            mine.append(t)
    return sorted(mine)


def combine(tasks: Sequence[Task], results: Mapping[int, Mapping[str, np.ndarray]],
            reductions: Mapping[str, str]) -> dict[str, tuple[np.ndarray, str]]:
    """Combine one point's task results: name -> (array, reduction).

    ``tasks`` are the point's tasks in realisation order. "stack" arrays are concatenated along
    their leading (realisation) axis in that order; "sum" arrays are added in task order (exact
    for the int64 counts they hold). A name missing from ``reductions`` is stacked when its
    leading axis matches the batch size (with a warning), else it is an error.
    """
    names = list(results[tasks[0].id])
    out: dict[str, tuple[np.ndarray, str]] = {}
    for name in names:
        arrs = [np.asarray(results[t.id][name]) for t in tasks]
        red = reductions.get(name)
        if red is None:
            if all(a.ndim >= 1 and a.shape[0] == t.size for a, t in zip(arrs, tasks)):
                log.warning("result %r has no entry in schema.REDUCTIONS: stacked per realisation", name)
                red = "stack"
            else:
                raise RuntimeError(f"result {name!r} has no entry in schema.REDUCTIONS")
        if red == "stack":
            for a, t in zip(arrs, tasks):
                if a.shape[0] != t.size:
                    raise RuntimeError(f"result {name!r} of task {t.id}: {a.shape[0]} rows for {t.size} realisations")
            out[name] = (np.concatenate(arrs, axis=0), "stack")
        elif red == "sum":
            total = arrs[0].copy()
            for a in arrs[1:]:
                total += a
            out[name] = (total, "sum")
        else:
            raise RuntimeError(f"result {name!r}: unknown reduction {red!r}")
    return out


def _manifest_point_toml(cfg) -> str:
    """A point's resolved TOML as the run directory records it (the device is a run-time choice).

    The neighbour-list skin and rebuild interval stay in it, although a trajectory from a given
    state does not depend on them (index-ordered lists, tests/test_simulation.py): the scene's
    relaxation counts its phases in rebuild intervals, so a task that starts after a ``--resume``
    with other values would start from another state.
    """
    return cfg.replace({"run.device": "auto"}).to_toml()


def _resolved_point_text(text: str) -> str:
    """A stored point's TOML as this warpgran writes it: read with its defaults filling the
    fields the text lacks (the text itself if it does not load: ``RunDirectory.check`` then
    names the key)."""
    try:
        return _manifest_point_toml(load_config(tomllib.loads(text)))
    except (ConfigError, tomllib.TOMLDecodeError, TypeError, ValueError):
        return text


def _adopt_older_points(rundir, point_toml: list[str]) -> list[str]:
    """The run directory's own point texts where this warpgran resolves them to ``point_toml``.

    That covers fields added to warpgran after the run was started, at their defaults (e.g.
    ``inclusions.start``), and any other spelling of the same config (number format, key order).
    The stored text is kept so that the manifest check and the task fingerprints of its
    checkpoints match. A field whose default would change an old run's physics must come with a
    new run-directory format instead. Anything else is left to :meth:`RunDirectory.check` to
    refuse.
    """
    try:
        old = json.loads(rundir.manifest_path.read_text())
    except (OSError, ValueError):
        return point_toml  # check() reports the unreadable manifest
    old = old.get("points") if isinstance(old, dict) else None
    if not isinstance(old, list) or len(old) != len(point_toml) or not all(isinstance(t, str) for t in old):
        return point_toml  # check() reports it
    return [ta if ta != tb and _resolved_point_text(ta) == tb else tb for ta, tb in zip(old, point_toml)]


def _task_fingerprint(point_toml: str, task: Task) -> str:
    import hashlib

    return hashlib.sha256(f"{point_toml}\n{task.point}:{task.first}:{task.stop}".encode()).hexdigest()


def _batch_fingerprint(batch: Batch, fingerprints: Mapping[int, str]) -> str:
    """A batch's checkpoint fingerprint: its task's, or a hash of its tasks' in order."""
    import hashlib

    if len(batch.tasks) == 1:
        return fingerprints[batch.tasks[0].id]
    return hashlib.sha256("\n".join(fingerprints[t.id] for t in batch.tasks).encode()).hexdigest()


# ------------------------------------------------------------------ progress

def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, s = divmod(r, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


#: default of ``--progress-every``: seconds between progress lines when stderr is not a terminal
#: (a log file, or mpirun, which passes rank 0's stderr on line by line)
PROGRESS_EVERY_S = 5.0

#: the Progress that owns a redrawn line on a terminal now (so that log lines clear it first)
_ACTIVE_PROGRESS: "Progress | None" = None


class Progress:
    """Rank 0's view of all ranks' progress: tasks, cycles, particle-steps per second, ETA, and
    the running mean of the bed's kinetic temperature ``t_k`` over the realisations measured so
    far (:func:`running_tk`), the way LAMMPS' thermo output shows a running observable.

    ``work`` of a task = realisations x particles x steps per cycle x cycles (particle-steps).
    On a TTY one line is redrawn (at most twice a second) and log lines printed meanwhile clear
    it first (:class:`_LogHandler`); otherwise a line is printed every ``every`` seconds and at
    the end. Output goes to ``stream`` (stderr). Disabled (``--quiet``): prints nothing.
    """

    def __init__(self, tasks: Sequence[Task], particles: Sequence[int], steps_per_cycle: Sequence[int],
                 total_cycles: Sequence[int], stream=None, every: float = PROGRESS_EVERY_S, enabled: bool = True):
        global _ACTIVE_PROGRESS
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = 0.5 if self.tty else every
        self.enabled = enabled
        self.unit = {t.id: t.size * particles[t.point] * steps_per_cycle[t.point] for t in tasks}
        self.cycles_total = {t.id: total_cycles[t.point] for t in tasks}
        self.total = sum(self.unit[t] * self.cycles_total[t] for t in self.unit)
        self.done_cycles = {t: 0 for t in self.unit}
        self.finished: set[int] = set()
        self.skipped = 0.0  # work found done at start (resume): not counted in the rate
        self.t0 = time.monotonic()
        self.last = -math.inf
        self.tk: dict[int, tuple[float, int]] = {}  # task -> (sum of realisations' mean t_k, realisations)
        self.drawn = False  # a redrawn line is on the terminal now
        if enabled and self.tty:
            _ACTIVE_PROGRESS = self

    def update(self, task: int, cycles: int, finished: bool = False, resumed_from: int | None = None,
               tk: tuple[float, int] | None = None):
        """Task ``task`` has run ``cycles`` cycles; ``tk`` its :func:`running_tk`, when known."""
        if resumed_from is not None:
            self.skipped += self.unit[task] * resumed_from
        self.done_cycles[task] = cycles
        if tk is not None and tk[1] > 0:
            self.tk[task] = tk
        if finished:
            self.finished.add(task)
        self.show()

    def work_done(self) -> float:
        return sum(self.unit[t] * c for t, c in self.done_cycles.items())

    def running_tk(self) -> float:
        """Mean over the realisations reported so far of their running mean t_k [m0 sigma_g^2/tau^2]
        (NaN before any measured cycle)."""
        n = sum(c for _, c in self.tk.values())
        return sum(s for s, _ in self.tk.values()) / n if n else float("nan")

    def line(self) -> str:
        el = time.monotonic() - self.t0
        done = self.work_done()
        rate = (done - self.skipped) / el if el > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else math.inf
        cyc = sum(self.done_cycles.values())
        ctot = sum(self.cycles_total.values())
        tk = self.running_tk()
        return (f"tasks {len(self.finished)}/{len(self.unit)}  cycles {cyc}/{ctot}  "
                f"{100.0 * done / max(self.total, 1):5.1f}%  {rate:.3g} particle-steps/s  "
                f"elapsed {_fmt_time(el)}  ETA {_fmt_time(eta)}  "
                f"t_k {'-' if math.isnan(tk) else f'{tk:.4g}'}")

    def show(self, force: bool = False):
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self.last < self.every:
            return
        self.last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line())
            self.drawn = True
        else:
            self.stream.write("progress: " + self.line() + "\n")
        self.stream.flush()

    def clear(self):
        """Erase the redrawn line (a log line is about to be printed)."""
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.drawn = False

    def redraw(self):
        """Draw the line again after a log line."""
        if self.enabled and self.tty:
            self.stream.write(self.line())
            self.stream.flush()
            self.drawn = True

    def close(self):
        global _ACTIVE_PROGRESS
        if self.enabled:
            self.show(force=True)
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()
                self.drawn = False
        if _ACTIVE_PROGRESS is self:
            _ACTIVE_PROGRESS = None


class _LogHandler(logging.StreamHandler):
    """Log lines on stderr that clear a redrawn progress line first and redraw it after, so that
    the two never run into each other on a terminal."""

    def emit(self, record):
        p = _ACTIVE_PROGRESS
        if p is not None and p.drawn and p.stream is self.stream:
            p.clear()
            super().emit(record)
            p.redraw()
        else:
            super().emit(record)


def running_tk(measurement) -> tuple[float, int]:
    """(sum over the batch's realisations of their mean t_k so far, number of realisations with a
    sample) from the measurement's bed-energy sums (``bed_energies``, read from the device; the
    kernels are untouched). (0, 0) before the first measured sample."""
    from .analysis import BED_COLUMNS
    from .observables import BedEnergies

    for a in measurement.accumulators:
        if isinstance(a, BedEnergies):
            table = a.results()["bed_energies"]
            cnt = table[:, BED_COLUMNS.index("count")]
            ok = cnt > 0
            return float(np.sum(table[ok, BED_COLUMNS.index("t_k")] / cnt[ok])), int(ok.sum())
    return 0.0, 0


# ------------------------------------------------------------------ running

def _batch_sizes(pts, groups: Sequence[Sequence[int]], particles: Sequence[int], device: str) -> list[int]:
    """Realisations per task of each point: ``run.batch``, or with 0 :func:`auto_batch` for the
    device; a group of P points sharing batches (:class:`Batch`) gets 1/P of the auto batch of
    its P x R realisations per point and task, so that the batch is near the device's optimum."""
    sizes = [0] * len(pts)
    for group in groups:
        for p in group:
            cfg = pts[p].cfg
            R = cfg.run.realisations
            auto = math.ceil(auto_batch(device, particles[p], R * len(group)) / len(group))
            sizes[p] = cfg.run.batch or max(1, min(R, auto))
    return sizes


def _kernel_signature(cfg) -> tuple:
    """What selects compiled kernels (not box size or rates): for the one-time module warm-up."""
    return (cfg.run.precision, cfg.inclusions.mode, cfg.inclusions.fixed_velocity,
            cfg.noise.Lambda_x > 0 or cfg.noise.Lambda_y > 0, cfg.drive.A0 > 0,
            tuple(sorted(vars(cfg.measure).items())))


def _warm_up(points, device: str):
    """Compile and load every Warp module the points need (rank 0, before the others start)."""
    from .observables import Measurement

    seen = set()
    for pt in points:
        sig = _kernel_signature(pt.cfg)
        if sig in seen:
            continue
        seen.add(sig)
        m = Measurement(pt.cfg, [0], device=device)
        m.sim.run(steps=1)  # one step and one chunk end: every kernel launched once


def _device_name(device: str) -> str:
    import warp as wp

    try:
        return str(wp.get_device(device).name)
    except Exception:  # pragma: no cover
        return device


class _Messenger:
    """Non-root ranks send progress to rank 0 (throttled); rank 0 drains and applies them."""

    def __init__(self, comm, progress: Progress | None, every: float = 1.0):
        self.comm, self.progress, self.every = comm, progress, every
        self.requests = []
        self.last = -math.inf
        self.done_ranks: set[int] = set()

    def send(self, msg: tuple, force: bool = False):
        if self.comm.Get_rank() == 0:
            self.apply(msg)
            return
        now = time.monotonic()
        if force or now - self.last >= self.every:
            self.last = now
            self.requests.append(self.comm.isend(msg, dest=0, tag=PROGRESS_TAG))

    def apply(self, msg: tuple):
        kind = msg[0]
        if kind == "done":
            self.done_ranks.add(msg[1])
        elif self.progress is not None:
            _, ids, cycles, finished, resumed_from, *tk = msg  # the tasks of one batch; tk: its running t_k
            for k, task in enumerate(ids):  # the batch's t_k sums count once, with its first task
                self.progress.update(task, cycles, finished, resumed_from, tk[0] if tk and k == 0 else None)

    def poll(self):
        if self.comm.Get_rank() != 0 or self.comm.Get_size() == 1:
            return
        while self.comm.iprobe(tag=PROGRESS_TAG):
            self.apply(self.comm.recv(tag=PROGRESS_TAG))

    def finish(self):
        """Tell rank 0 this rank is done; rank 0 waits until every rank said so."""
        size = self.comm.Get_size()
        if size == 1:
            return
        if self.comm.Get_rank() != 0:
            self.requests.append(self.comm.isend(("done", self.comm.Get_rank()), dest=0, tag=PROGRESS_TAG))
            for r in self.requests:
                r.wait()
            return
        self.done_ranks.add(0)
        while len(self.done_ranks) < size:
            self.poll()
            time.sleep(0.02)


def _split_rows(batch: Batch, results: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """A batch's results cut into its tasks' rows ("stack" results only: a batch of several tasks
    holds no summed histogram, which config validation ensures)."""
    from .schema import REDUCTIONS

    if len(batch.tasks) == 1:
        return [dict(results)]
    out, row = [], 0
    for t in batch.tasks:
        part = {}
        for name, arr in results.items():
            if REDUCTIONS.get(name) != "stack":
                raise RuntimeError(f"result {name!r} is not per realisation: it cannot be split into points")
            part[name] = np.ascontiguousarray(arr[row:row + t.size])
        out.append(part)
        row += t.size
    return out


def _run_batch(batch: Batch, cfgs: Sequence, device: str, rundir: wio.RunDirectory, fingerprints: Mapping[int, str],
               resume: bool, checkpoint_every: float, messenger: _Messenger,
               hooks: dict) -> list[tuple[int, dict, dict]]:
    """Run (or read back) one batch; returns (task id, results, meta) per task. Writes checkpoints
    (one per batch, named after its first task) and a completion record per task.

    ``cfgs[p]`` is the config of sweep point p.
    """
    tasks = batch.tasks
    ids = tuple(t.id for t in tasks)
    cfg = cfgs[tasks[0].point]
    total = cfg.run.transient_cycles + cfg.run.cycles
    done_paths = [rundir.task_path(t.id, "done") for t in tasks]
    if resume and all(p.exists() for p in done_paths):
        out = []
        for t, path in zip(tasks, done_paths):
            arrays, attrs = _load_task_file(path)
            if attrs.get("fingerprint") != fingerprints[t.id]:
                raise ConfigError(f"--resume: {path} belongs to another config or task layout")
            meta = {k: attrs[k] for k in ("rank", "device", "device_name", "host", "wall_time")}
            meta.update(resumed=True, batch=batch.id)
            out.append((t.id, arrays, meta))
            log.info("task %d: read back from %s", t.id, path.name)
        messenger.send(("cycles", ids, total, True, total), force=True)
        return out
    fingerprint = _batch_fingerprint(batch, fingerprints)
    t0 = time.monotonic()
    slots = None
    if len(tasks) > 1:
        slots = [cfgs[t.point] for t in tasks for _ in range(t.size)]
    indices = [i for t in tasks for i in t.indices]
    m = _build_measurement(batch, cfg, indices, slots, device, hooks)  # builds the scenes and relaxes them
    # particle frames per [trajectory], if any; the sweep point of each slot
    trajectory.attach(m, rundir.result_path, [t.point for t in tasks for _ in range(t.size)])
    ckpt = rundir.task_path(tasks[0].id, "ckpt")
    wall_before = 0.0
    resumed = False
    if resume and ckpt.exists():
        state, attrs = _load_task_file(ckpt)
        if attrs.get("fingerprint") != fingerprint:
            raise ConfigError(f"--resume: {ckpt} belongs to another config or task layout")
        m.load_state_dict(state)
        wall_before = float(attrs["wall_time"])
        resumed = True
        log.info("%s: resumed at cycle %d of %d", _batch_name(batch, short=True), m.cycles_done, m.total_cycles)
        messenger.send(("cycles", ids, m.cycles_done, False, m.cycles_done), force=True)
    last_ckpt = time.monotonic()
    while not m.finished:
        with _first_cycle(hooks, batch, m, resumed):
            m.advance(1)
        messenger.send(("cycles", ids, m.cycles_done, False, None, running_tk(m)))
        messenger.poll()
        now = time.monotonic()
        hooks["cycles_run"] = hooks.get("cycles_run", 0) + 1
        if hooks.get("self_signal") and hooks["cycles_run"] == hooks["self_signal"]:
            os.kill(os.getpid(), hooks["self_signal_number"])  # delivered by the OS, to the handler below
        stop = "stop" in hooks  # a stop signal checkpoints at once, whatever checkpoint_every
        if not m.finished and (stop or now - last_ckpt >= checkpoint_every):
            wio.save_arrays(ckpt, m.state_dict(), {"fingerprint": fingerprint, "cycles_done": m.cycles_done,
                                                   "wall_time": wall_before + now - t0})
            if stop:
                raise _Stopped(hooks["stop"], f"{_batch_name(batch, short=True)} checkpointed at cycle {m.cycles_done} of "
                                              f"{m.total_cycles}")
            last_ckpt = now
            hooks["checkpoints"] += 1
            if hooks["interrupt_after"] and hooks["checkpoints"] >= hooks["interrupt_after"]:
                raise _TestInterrupt(f"test hook WARPGRAN_TEST_INTERRUPT_AFTER={hooks['interrupt_after']}: "
                                     f"interrupted after {hooks['checkpoints']} checkpoint(s)")
    meta = {"rank": hooks["rank"], "device": device, "device_name": _device_name(device), "host": platform.node(),
            "wall_time": wall_before + time.monotonic() - t0, "resumed": resumed}
    out = []
    for t, path, results in zip(tasks, done_paths, _split_rows(batch, m.results())):
        wio.save_arrays(path, results, {**{k: v for k, v in meta.items() if k != "resumed"},
                                        "fingerprint": fingerprints[t.id]})
        out.append((t.id, results, {**meta, "batch": batch.id}))
    if ckpt.exists():
        ckpt.unlink()
    messenger.send(("cycles", ids, m.total_cycles, True, None, running_tk(m)), force=True)
    log.info("%s done in %.1f s on %s", _batch_name(batch), meta["wall_time"], device)
    return out


def _batch_name(batch: Batch, short: bool = False) -> str:
    t = batch.tasks[0]
    if len(batch.tasks) == 1:
        return f"task {t.id}" if short else f"task {t.id} (point {t.point}, realisations {t.first}-{t.stop - 1})"
    if short:
        return f"batch {batch.id}"
    return (f"batch {batch.id} (tasks {t.id}-{batch.tasks[-1].id}: {len(batch.tasks)} points, realisations "
            f"{t.first}-{t.stop - 1} of each)")


def _build_measurement(batch: Batch, cfg, indices: Sequence[int], slots, device: str, hooks: dict):
    """``Measurement(cfg, indices, device, slot_configs=slots)`` (it builds and relaxes the
    scenes) as a phase that a stop signal ends at once (nothing to checkpoint yet) and that logs
    a heartbeat."""
    from .observables import Measurement

    name = _batch_name(batch, short=True)
    what = f"{name} stopped while building and relaxing its scenes (nothing to checkpoint yet)"
    beat = _Heartbeat(f"{name}: building and relaxing {batch.size} realisation(s) (melt up to "
                      f"{cfg.scene.melt_time:g} tau, relaxation up to {cfg.scene.relax_time:g} tau)",
                      hooks.get("progress_every", 30.0), enabled=hooks.get("heartbeat", False))
    with _interruptible(hooks, what), beat:
        return Measurement(cfg, indices, device=device, slot_configs=slots)


def _first_cycle(hooks: dict, batch: Batch, m, resumed: bool):
    """The first cycle of a batch that did not resume is a phase a stop signal ends at once: its
    state is the relaxed one, which a rerun rebuilds exactly."""
    if resumed or m.cycles_done:
        return contextlib.nullcontext()
    return _interruptible(hooks, f"{_batch_name(batch, short=True)} stopped in its first cycle "
                                 f"(nothing to checkpoint yet)")


def _work_left(rundir: wio.RunDirectory, batches: Sequence[Batch], cycles: Sequence[int]) -> list[float]:
    """Fraction of each batch still to run at a resume: 0 when all its tasks are done, 1 - cycles
    done / ``cycles`` of its points (transient included) with a checkpoint, 1 otherwise (the
    checkpoint's ``cycles_done`` attribute; read only to balance the ranks, so an unreadable one
    counts as 1 and is judged later by the batch itself)."""
    out = []
    for b in batches:
        if all(rundir.task_path(t.id, "done").exists() for t in b.tasks):
            out.append(0.0)
            continue
        try:
            done = rundir.checkpoint_cycles(b.tasks[0].id)
        except (OSError, KeyError, ValueError):
            done = None
        out.append(1.0 if done is None else max(0.0, 1.0 - done / cycles[b.tasks[0].point]))
    return out


#: most tasks of a run: the run directory names them with six digits
MAX_TASKS = 999_999


def _preflight(ens: Ensemble, batches: Sequence[int], in_batch: Sequence[int], device: str, comm,
               notes: list) -> str | None:
    """This rank's pre-flight (:mod:`warpgran.preflight`) of every point's largest batch on its
    ``device`` (``batches[p]`` realisations per task of point p, ``in_batch[p]`` points sharing
    each of its batches), with the host's memory shared by the ranks on it and a GPU's by the
    ranks using it; also the task count against :data:`MAX_TASKS`. The first error as one line,
    else None (and the estimate appended to ``notes``, for the log). Collective (every rank calls it)."""
    from . import preflight

    places = comm.allgather((platform.node(), device))
    host_share = sum(1 for h, _ in places if h == places[comm.Get_rank()][0])
    device_share = sum(1 for p in places if p == places[comm.Get_rank()])
    n_tasks = sum(-(-p.cfg.run.realisations // b) for p, b in zip(ens.points, batches))
    if n_tasks > MAX_TASKS:
        cfg = ens.points[0].cfg
        return (f"run.realisations = {cfg.run.realisations}: {n_tasks} tasks of run.batch = {batches[0]}"
                f"{' (auto)' if cfg.run.batch == 0 else ''} realisations, expected at most {MAX_TASKS} (the run "
                f"directory names tasks with six digits); raise run.batch")
    host = dev = 0
    for p, b, k in zip(ens.points, batches, in_batch):
        label = f"[sweep] point {p.index} ({p.label}): " if ens.sweep else ""
        try:
            est = preflight.check(p.cfg, k * min(b, p.cfg.run.realisations), device, host_share, device_share, label)
        except ConfigError as e:
            return str(e)
        cpu = not device.startswith("cuda")
        host = max(host, est.host_bytes + (est.device_bytes if cpu else 0))
        dev = max(dev, 0 if cpu else est.device_bytes)
    notes.append(f"largest task about {host / 2**20:.3g} MiB of host memory"
                 + (f" and {dev / 2**20:.3g} MiB on {device}" if dev else ""))
    return None


def _check_task_files(rundir: wio.RunDirectory, tasks: Sequence[Task], batches: Sequence[Batch],
                      point_toml: Sequence[str]):
    """Before any work at a ``--resume``: every task file is one of this task layout and belongs
    to this config and task (its fingerprint; a checkpoint to its batch, named after the batch's
    first task), else :class:`ConfigError` naming the file. Names
    (:meth:`~warpgran.io.RunDirectory.foreign`) and checksums
    (:meth:`~warpgran.io.RunDirectory.verify`) are checked before."""
    import h5py

    fingerprints = {t.id: _task_fingerprint(point_toml[t.point], t) for t in tasks}
    ckpt_fingerprints = {b.tasks[0].id: _batch_fingerprint(b, fingerprints) for b in batches}
    for p in sorted(rundir.path.glob("task-*.h5")):
        t = int(p.name[5:11])
        if t >= len(tasks):
            raise ConfigError(f"--resume: {p} names task {t}, but this run has {len(tasks)} tasks: it belongs to "
                              f"another run; delete it or move it away")
        with h5py.File(p, "r") as f:
            stored = f.attrs.get("fingerprint")
        stored = stored.decode() if isinstance(stored, bytes) else stored
        expected = ckpt_fingerprints.get(t) if p.name.endswith(".ckpt.h5") else fingerprints[t]
        if stored != expected:
            raise ConfigError(f"--resume: {p} belongs to another config or task layout (its fingerprint differs); "
                              f"delete it to recompute task {t}")


def _load_task_file(path: Path):
    try:
        return wio.load_arrays(path)
    except wio.CorruptFile as e:
        raise ConfigError(f"--resume: {e}; delete that file to recompute its task from the start") from None


def _agree(comm, error: str | None) -> str | None:
    """Collective: the first error any rank met (every rank reaches this, so nobody waits forever)."""
    errs = comm.allgather(error)
    return next((e for e in errs if e), None)


class _UsageError(Exception):
    """A one-line user mistake found collectively: every rank exits with EXIT_USAGE."""


class _WriteError(OSError):
    """The result file could not be written (a full disk, ...); the run directory is kept."""


def run(args: argparse.Namespace, comm) -> int:
    """The ensemble run on this rank (see the module docstring); returns the exit code."""
    locks: list[wio.OutputLock] = []  # rank 0's lock of the result path, released however the run ends
    # the stop handlers cover the whole run, the wait for other ranks and the grace time: a rank
    # killed by the signal outside its task loop would make the launcher kill the working ranks
    hooks: dict = {}
    with _StopSignals(hooks):
        try:
            try:
                code = _run(args, comm, locks, hooks)
                # every rank waits here for the others: one that returned early would sit in
                # MPI_Finalize, after Python has put the default handlers back, and die of the signal
                comm.barrier()
                return code
            except _Stopped:
                if comm.Get_size() > 1:  # the other ranks, signalled too, checkpoint meanwhile
                    time.sleep(args.stop_grace)
                raise
        finally:
            for lock in locks:
                lock.release()


def _run(args: argparse.Namespace, comm, locks: list, hooks: dict) -> int:
    rank, size = comm.Get_rank(), comm.Get_size()
    started = datetime.now(timezone.utc)
    t_start = time.monotonic()

    # 1. config, on every rank; an error anywhere stops everyone before any work
    err = None
    ens: Ensemble | None = None
    source = args.config if args.config is not None else DEFAULT_CONFIG
    try:
        ens = load_ensemble(source, args.set or [])
        if args.device is not None:
            ens.points[0].cfg.replace({"run.device": args.device})  # validates the name
    except ConfigError as e:
        err = str(e)
    err = _agree(comm, err)
    if err:
        raise _UsageError(err)
    assert ens is not None
    # an empty --out is refused by check_output_path, never taken for the default
    out = Path(args.out) if args.out is not None else Path("results") / (Path(source).stem + ".h5")
    replaces = False
    if rank == 0:  # only rank 0 writes
        try:
            if args.out is not None and args.out.strip() == "":
                raise wio.OutputPathError(f"--out {args.out!r}: expected a file name, not an empty one")
            wio.check_output_path(out, protect=[source] if not isinstance(source, Mapping) else [])
            replaces = wio.is_warpgran_result(out)
            if replaces:
                log.info("%s is a warpgran result: this run replaces it when it finishes", out)
        except wio.OutputPathError as e:
            err = str(e)
    err = _agree(comm, err)
    if err:
        raise _UsageError(err)

    # 2. device per rank
    import warp as wp

    from .simulation import SimulationError, resolve_device

    if not args.verbose:
        wp.config.log_level = wp.LOG_WARNING
    err = None
    try:
        with _interruptible(hooks, "stopped while starting the device, before any work"):
            wp.init()
        n_cuda = wp.get_cuda_device_count()
        requested = args.device or ens.points[0].cfg.run.device
        device = resolve_device(device_for_rank(requested, local_rank(comm), n_cuda))
    except SimulationError as e:
        err = f"rank {rank}: {e}"
    err = _agree(comm, err)
    if err:
        raise _UsageError(err)
    devices = comm.gather((device, _device_name(device), platform.node()))

    # 3. tasks: batch sizes from rank 0's device, so every rank holds the same list
    pts = ens.points
    particles = [p.cfg.n_grains + p.cfg.n_inclusions for p in pts]
    groups = conditions([p.cfg for p in pts])
    sizes = None
    if rank == 0:
        sizes = _batch_sizes(pts, groups, particles, device)
    sizes = comm.bcast(sizes)
    # pre-flight on every rank, before the task list is even built (a count of 2^31 tasks would
    # take all memory): counts, array sizes and memory of each point's largest batch (a point of
    # a condition of P points shares its batches: P x its batch size)
    notes: list[str] = []
    in_batch = [0] * len(pts)
    for g in groups:
        for p in g:
            in_batch[p] = len(g)
    err = _agree(comm, _preflight(ens, sizes, in_batch, device, comm, notes))
    if err:
        raise _UsageError(err)
    tasks = make_tasks([p.cfg.run.realisations for p in pts], sizes)
    batches = make_batches(tasks, groups)
    point_toml = [_manifest_point_toml(p.cfg) for p in pts]
    cycles = [p.cfg.run.transient_cycles + p.cfg.run.cycles for p in pts]  # per task of each point
    task_cost = task_costs(tasks, particles, [c * p.cfg.steps_per_cycle for c, p in zip(cycles, pts)])
    costs = [sum(task_cost[t.id] for t in b.tasks) for b in batches]

    # 4. lock, run directory and module warm-up (rank 0)
    rundir = wio.RunDirectory(out)
    manifest = {"points": point_toml, "tasks": [[t.point, t.first, t.stop] for t in tasks]}
    err = None
    resumed_run = False
    if rank == 0:
        try:
            locks.append(wio.OutputLock(out).acquire())
            if rundir.exists() and not rundir.has_tasks():
                log.info("%s holds no task yet: starting anew", rundir.path)
                rundir.remove()
            if rundir.exists():
                if not args.resume:
                    raise ConfigError(f"{rundir.path} holds checkpoints of an unfinished run: pass --resume to "
                                      f"continue it, or delete that directory to start over")
                rundir.check_names()
                point_toml = _adopt_older_points(rundir, point_toml)
                manifest["points"] = point_toml
                rundir.check(manifest, resolve=_resolved_point_text)
                for stale in rundir.remove_temporaries():
                    log.info("removed %s (half-written by an interrupted writer)", stale.name)
                rundir.verify()
                _check_task_files(rundir, tasks, batches, point_toml)
                resumed_run = True
            else:
                if args.resume:
                    log.info("--resume: no run directory %s, starting a new run", rundir.path)
                rundir.create(manifest)
        except (ConfigError, wio.ManifestMismatch, wio.OutputBusy, wio.CorruptFile, wio.OutputPathError) as e:
            err = str(e)
        except OSError as e:
            err = f"--out {out}: cannot create the run directory {rundir.path} ({e.strerror or e})"
    err = _agree(comm, err)
    if err:
        raise _UsageError(err)
    resumed_run = comm.bcast(resumed_run)
    point_toml = comm.bcast(point_toml)  # a resume may adopt an older warpgran's texts (rank 0)
    fingerprints = {t.id: _task_fingerprint(point_toml[t.point], t) for t in tasks}
    # the tasks' work left (rank 0 reads the run directory, every rank gets the same list), then
    # this rank's share of it
    left = _work_left(rundir, batches, cycles) if rank == 0 and resumed_run else None
    left = comm.bcast(left)
    mine = assign_tasks([c * f for c, f in zip(costs, left)] if left else costs, rank, size)
    shared = f" in {len(batches)} batch(es) of up to {max(len(b.tasks) for b in batches)} points" \
        if len(batches) < len(tasks) else ""
    log.info("%d sweep point(s), %d task(s)%s on %d rank(s); batches %s; devices %s; result %s; %s",
             len(pts), len(tasks), shared, size, sorted(set(sizes)), sorted({d[0] for d in devices or [(device,)]}),
             out, "; ".join(notes))
    if rank == 0 and size > 1:
        with _interruptible(hooks, "stopped while compiling the kernels, before any task started"):
            _warm_up(pts, device)
    comm.barrier()

    # 5. this rank's tasks
    progress = None
    if rank == 0:
        progress = Progress(tasks, particles, [p.cfg.steps_per_cycle for p in pts], cycles,
                            every=args.progress_every, enabled=not args.quiet)
    messenger = _Messenger(comm, progress)
    hooks.update({"rank": rank, "checkpoints": 0, "progress_every": args.progress_every, "heartbeat": not args.quiet,
                  "interrupt_after": int(os.environ.get("WARPGRAN_TEST_INTERRUPT_AFTER", "0") or 0),
                  "self_signal": int(os.environ.get("WARPGRAN_TEST_SIGTERM_AFTER", "0") or 0),
                  "self_signal_number": getattr(signal, os.environ.get("WARPGRAN_TEST_SIGNAL", "SIGTERM"))})
    fail_rank = os.environ.get("WARPGRAN_TEST_FAIL_RANK")
    if fail_rank is not None and fail_rank.strip() != "" and int(fail_rank) == rank:
        raise RuntimeError(f"test hook WARPGRAN_TEST_FAIL_RANK={rank}: rank {rank} fails on purpose")
    t_compute = time.monotonic()
    local = []
    for b in mine:
        if "stop" in hooks:
            raise _Stopped(hooks["stop"], f"stopped before {_batch_name(batches[b], short=True)}")
        local.extend(_run_batch(batches[b], [p.cfg for p in pts], device, rundir, fingerprints, args.resume,
                                args.checkpoint_every, messenger, hooks))
    rank_wall = time.monotonic() - t_compute
    messenger.finish()
    if progress is not None:
        progress.close()

    # 6. gather, combine in realisation order, write
    gathered = comm.gather((local, rank_wall))
    if rank != 0:
        return 0
    from .schema import REDUCTIONS

    results, metas, rank_walls = {}, {}, []
    for items, wall in gathered:
        rank_walls.append(wall)
        for t, res, meta in items:
            results[t], metas[t] = res, meta
    observables, points_meta = [], []
    for p, pt in enumerate(pts):
        ptasks = [t for t in tasks if t.point == p]
        observables.append(combine(ptasks, results, REDUCTIONS))
        points_meta.append({"index": p, "label": pt.label, "values": dict(pt.values), "config": pt.cfg.to_toml(),
                            "seed": pt.cfg.run.seed, "realisations": np.arange(pt.cfg.run.realisations),
                            "task": np.concatenate([[t.id] * t.size for t in ptasks])})
    task_rows = [{"point": t.point, "first": t.first, "stop": t.stop, **metas[t.id]} for t in tasks]
    vers = wio.versions()
    vers.update(_mpi_versions(comm))
    finished = datetime.now(timezone.utc)
    run_attrs = {
        "ranks": size, "wall_time": time.monotonic() - t_start, "started": started.isoformat(),
        "finished": finished.isoformat(), "resumed": resumed_run, "command": wio.utf8_text(wio.command_line()),
        "rank_device": wio._str_array([d[0] for d in devices]),
        "rank_device_name": wio._str_array([d[1] for d in devices]),
        "rank_host": wio._str_array([d[2] for d in devices]),
        "rank_wall_time": np.asarray(rank_walls, dtype=np.float64),
        "particle_steps": float(sum(costs)),
        "checkpoint_every": float(args.checkpoint_every),
    }
    try:
        wio.write_results(out, ensemble_text=ens.text, sweep=ens.sweep, points=points_meta, observables=observables,
                          tasks=task_rows, run=run_attrs, versions=vers, seed_policy=SEED_POLICY)
    except OSError as e:
        raise _WriteError(f"cannot write the result file {out} ({e.strerror or e}); "
                          f"{'the previous result is untouched; ' if out.exists() else ''}every task's "
                          f"result is kept in {rundir.path}: rerun with --resume to write it") from None
    rundir.remove()
    log.info("wrote %s (%.1f s)%s", out, time.monotonic() - t_start,
             ", replacing the previous warpgran result" if replaces else "")
    if not args.no_figure:
        try:
            fig_path = figure(out)
        except Exception as e:  # noqa: BLE001 - the result file is written; a figure is a convenience
            log.warning("no figure: %s: %s", e.__class__.__name__, e)
        else:
            if fig_path:
                log.info("wrote %s", fig_path)
    return 0


SEED_POLICY = ("no sweep: run.seed; sweep point: SeedSequence(run.seed, spawn_key=(h,)) with h from the "
               "SHA-256 of its swept values (warpgran.sweep.point_seed); realisation i of a point: keys "
               "SeedSequence(seed, spawn_key=(i, stream))")


def _mpi_versions(comm) -> dict[str, str]:
    if isinstance(comm, SerialComm):
        return {"mpi4py": "not used", "mpi_library": "none (serial)"}
    import mpi4py
    from mpi4py import MPI

    return {"mpi4py": mpi4py.__version__, "mpi_library": MPI.Get_library_version().strip().splitlines()[0],
            "mpi_standard": "%d.%d" % MPI.Get_version()}


# ------------------------------------------------------------------ figure

def _sweep_label(key: str, value) -> str:
    if isinstance(value, bytes):
        value = value.decode()
    if key == "inclusions.alpha":
        return rf"$\alpha$ = {math.degrees(float(value)):.0f}$^\circ$"
    if isinstance(value, str):
        return f"{key.split('.')[-1]} = {value}"
    return f"{key.split('.')[-1]} = {float(value):.4g}"


def figure(result: str | os.PathLike, path: str | os.PathLike | None = None) -> Path | None:
    """F_r and F_t against the gap d, one curve per value of the other swept keys (PNG).

    Sweeps over d, alpha, A0 and phi only are drawn by :func:`warpgran.plot.fig_forces` (the
    paper's layout, errors from :func:`warpgran.analysis.force_curves`); other sweeps, or if
    that is unavailable, by a small figure here (errors: standard errors across realisations
    from ``/observables/summary``). Drawn only when the sweep has ``inclusions.d`` and the points measured fixed-pair forces;
    returns the figure's path (default: the result file with ``.png``) or None. Uses
    matplotlib's object API (no pyplot state); the file is written atomically.
    """
    import h5py

    result = Path(result)
    with h5py.File(result, "r") as f:
        if "inclusions.d" not in f["parameters/sweep"] or "pair_forces" not in f["observables/summary"]:
            return None
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        log.warning("matplotlib is not installed: no figure")
        return None
    path = Path(path) if path else result.with_suffix(".png")
    if (path.exists() or path.is_symlink()) and not wio.is_warpgran_png(path):
        log.warning("no figure: %s exists and is not a warpgran figure; not overwriting it", path)
        return None
    sweep = wio.read_sweep(result)
    fig = None
    if set(sweep) <= PAPER_FORCE_KEYS:
        fig = _paper_force_figure(result, len(sweep["inclusions.d"]))
    if fig is None:
        fig = _generic_force_figure(result, sweep)
    with wio.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", metadata={"Software": f"warpgran {__version__}"})
    return path


#: sweeps over only these keys are drawn with warpgran.plot.fig_forces (the paper's Fig. 6 layout)
PAPER_FORCE_KEYS = {"inclusions.d", "inclusions.alpha", "drive.A0", "grains.phi"}


def _paper_force_figure(result: Path, n_points: int):
    """warpgran.plot.fig_forces of the points' pair forces, or None if plot/analysis lack it."""
    import h5py

    try:
        from . import analysis, plot
        records = []
        with h5py.File(result, "r") as f:
            for p in range(n_points):
                g = f[f"observables/{wio.point_group_name(p)}"]
                text = f[f"parameters/points/{wio.point_group_name(p)}/config"][()]
                rec = {"config": wio._toml_loads(text.decode() if isinstance(text, bytes) else text),
                       "pair_forces": g["pair_forces/value"][()]}
                if "pair_force_blocks" in g:
                    rec["pair_force_blocks"] = g["pair_force_blocks/value"][()]
                records.append(rec)
        return plot.fig_forces(analysis.force_curves(records))
    except Exception as e:  # noqa: BLE001 - fall back to the generic figure
        log.debug("warpgran.plot.fig_forces not usable (%s: %s): generic figure", e.__class__.__name__, e)
        return None


def _generic_force_figure(result: Path, sweep: Mapping[str, np.ndarray]):
    import h5py
    from matplotlib.figure import Figure

    d = np.asarray(sweep["inclusions.d"], dtype=float)
    others = [k for k in sweep if k != "inclusions.d"]
    labels = [", ".join(_sweep_label(k, sweep[k][i]) for k in others) for i in range(len(d))]
    with h5py.File(result, "r") as f:
        text = f["parameters/points/point_0000/config"][()]
    cfg0 = wio._toml_loads(text.decode() if isinstance(text, bytes) else text)
    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, col, name in zip(axes, ("F_r", "F_t"), ("radial force $F_r$", "tangential force $F_t$")):
        v, e, _ = wio.read_summary(result, "pair_forces", col)
        for lab in dict.fromkeys(labels):
            sel = np.array([lb == lab for lb in labels])
            order = np.argsort(d[sel])
            ax.errorbar(d[sel][order], v[sel][order], yerr=e[sel][order], marker="o", ms=4, capsize=2,
                        label=lab or None)
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel(r"surface gap $d$ [$\sigma_g$]")
        ax.set_ylabel(name + r" [$m_0 \sigma_g / \tau^2$]")
        if others:
            ax.legend(fontsize=8)
    fig.suptitle(f"fixed pair: $\\phi$ = {cfg0['grains']['phi']}, $A_0$ = {cfg0['drive']['A0']}, "
                 f"L = {cfg0['box']['L']}  (mean $\\pm$ s.e. over {cfg0['run']['realisations']} realisations)",
                 fontsize=10)
    return fig


# ------------------------------------------------------------------ command line

class OneLineParser(argparse.ArgumentParser):
    """argparse for warpgran's command-line tools: a mistake is one line on stderr,
    ``<prog>: error: <message> (see --help)``, with no usage block, and exit code EXIT_USAGE (2)."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message.replace(chr(10), ' ')} (see --help)\n")
        sys.stderr.flush()
        raise SystemExit(EXIT_USAGE)


class _Parser(OneLineParser):
    """The ensemble's parser: its errors start with ``warpgran.ensemble: error:`` like its others."""

    def error(self, message):
        _error(message.replace("\n", " ") + " (see --help)")
        raise SystemExit(EXIT_USAGE)


def _seconds(name: str, allow_zero: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: expected a number of seconds") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero) or v > MAX_SECONDS:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: expected a finite number of seconds "
                                             f"{'>= 0' if allow_zero else '> 0'} and <= {MAX_SECONDS:g}")
        return v
    return parse


def parse_args(argv: Sequence[str] | None = None, prog: str = "python -m warpgran.ensemble") -> argparse.Namespace:
    """The ensemble's options (``warpgran run --help`` prints them with their defaults)."""
    from .cli import HelpFormatter

    ap = _Parser(
        prog=prog, formatter_class=HelpFormatter,
        description="Run a sweep x realisations ensemble over MPI ranks (mpirun -n N python -m warpgran.ensemble, "
                    "or mpirun -n N warpgran run) into one HDF5 file. Without CONFIG: the embedded default "
                    "(F_r(d) of a fixed pair at two angles).")
    ap.add_argument("config", nargs="?", help="ensemble TOML (a config with an optional [sweep] table); "
                                              "default: the embedded warpgran/defaults/default.toml")
    ap.add_argument("--out", help="result file; default: results/<config name>.h5")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override, e.g. --set run.realisations=8 or --set 'sweep.inclusions.d=[0.0, 1.0]' "
                         "(repeatable; lists are TOML lists)")
    ap.add_argument("--device", help="warp device for every rank: auto (cuda:<local rank %% GPUs>, else cpu), "
                                     "cpu, cuda, cuda:N; default: run.device")
    ap.add_argument("--resume", action="store_true",
                    help="continue an interrupted run from <out>.run/ (starts anew if there is none)")
    ap.add_argument("--checkpoint-every", type=_seconds("--checkpoint-every", True), default=600.0, metavar="SECONDS",
                    help="wall time between checkpoints of a rank's running task (0 = after every cycle)")
    ap.add_argument("--stop-grace", type=_seconds("--stop-grace", True), default=STOP_GRACE_S, metavar="SECONDS",
                    help="after SIGTERM/SIGUSR1 with several ranks: how long the first stopped rank waits for the "
                         "others to checkpoint before ending the job")
    ap.add_argument("--progress-every", type=_seconds("--progress-every", False), default=PROGRESS_EVERY_S,
                    metavar="SECONDS",
                    help="seconds between progress lines when stderr is not a terminal (a log file, mpirun)")
    ap.add_argument("--no-figure", action="store_true", help="do not draw the F(d) figure")
    ap.add_argument("--quiet", action="store_true", help="no progress and no per-task log lines: warnings and "
                                                         "errors only")
    ap.add_argument("--verbose", action="store_true", help="debug logging and Warp's module messages")
    return ap.parse_args(argv)


def _setup_logging(rank: int, verbose: bool, quiet: bool = False):
    level = logging.DEBUG if verbose else (logging.INFO if rank == 0 and not quiet else logging.WARNING)
    handler = _LogHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"%(asctime)s rank {rank} %(levelname)s %(name)s: %(message)s",
                                           datefmt="%H:%M:%S"))
    root = logging.getLogger("warpgran")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _error(msg: str):
    sys.stderr.write(f"warpgran.ensemble: error: {msg}\n")
    sys.stderr.flush()


def main(argv: Sequence[str] | None = None, prog: str = "python -m warpgran.ensemble") -> int:
    """Entry point; returns the exit code (0 ok, 2 user mistake, 1 failure, 128 + signal number after a
    stop signal; Abort with that code with several ranks). ``prog`` names the command in its help."""
    args = parse_args(argv, prog)
    comm = get_comm()
    rank, size = comm.Get_rank(), comm.Get_size()
    _setup_logging(rank, args.verbose, args.quiet)
    try:
        return run(args, comm)
    except _UsageError as e:
        if rank == 0:
            _error(str(e))
        return EXIT_USAGE
    except BaseException as e:  # noqa: BLE001 - every failure must end every rank
        from .simulation import SimulationError

        if isinstance(e, _Stopped):
            _error(f"rank {rank}: {e}" if size > 1 else str(e))
            if size > 1:
                comm.Abort(128 + e.signum)  # after run()'s grace time
            return 128 + e.signum
        if isinstance(e, (SimulationError, ConfigError, _TestInterrupt, _WriteError)):
            _error(f"rank {rank}: {e}" if size > 1 else str(e))
        elif isinstance(e, OSError) and (e.errno is not None or e.filename is not None):
            _error(f"rank {rank}: {e}" if size > 1 else f"{e}")
        elif isinstance(e, KeyboardInterrupt):
            _error(f"rank {rank}: interrupted")
        else:
            sys.stderr.write(f"warpgran.ensemble: rank {rank} failed:\n{traceback.format_exc()}")
            sys.stderr.flush()
        if size > 1:
            comm.Abort(EXIT_FAILURE)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
