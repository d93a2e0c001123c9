"""The scheduler: which rank runs what, and how the ranks' results become one.

The communicator (mpi4py's, or :class:`SerialComm` without MPI), the device of each rank, the
task list (sweep point x consecutive realisations), batches of a condition's tasks, balancing
over ranks by particle-steps, the exact combination of per-realisation results, and the
messages that carry every rank's progress to rank 0 (:class:`Messenger`; the display itself is
:mod:`warpgran.ensemble.progress`). No simulation here; this is the only module that imports
MPI (lazily, in :func:`get_comm`). Tested with a fake communicator (tests/test_scheduler.py).
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

log = logging.getLogger("warpgran.ensemble")

#: MPI tag of progress messages to rank 0
PROGRESS_TAG = 17


#: particles per batch at which a CUDA device is near its throughput plateau: on an H100 the
#: paper's bed runs at 5.5e9 particle-steps/s at 1024 x 975 particles and 5.8e9 at 4096 x 975
#: (docs/benchmarks.md, 2026-12-12), so 4x more particles gain 5 % only
CUDA_PARTICLES_PER_BATCH = 1_000_000
#: largest auto batch on CUDA (realisations)
CUDA_MAX_BATCH = 4096
#: particles per batch on CPU that make launch overhead negligible (a few microseconds per
#: launch against about 0.4 microseconds per particle-step of one serial core)
CPU_PARTICLES_PER_BATCH = 2000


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
      :data:`CUDA_MAX_BATCH`. A 975-particle realisation gives 1026 (the plateau measured on an
      H100, docs/benchmarks.md).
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
    from ..config.sections import SLOT_KEYS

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


def batch_sizes(pts, groups: Sequence[Sequence[int]], particles: Sequence[int], device: str) -> list[int]:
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


class Messenger:
    """Non-root ranks send progress to rank 0 (throttled); rank 0 drains and applies them to its
    ``progress`` (a :class:`warpgran.ensemble.progress.Progress`, or None on the other ranks).
    :meth:`report` carries a log line (a finished batch) from any rank to rank 0's log, where
    only rank 0 logs at info level."""

    def __init__(self, comm, progress, every: float = 1.0):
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

    def report(self, text: str):
        """Log ``text`` on rank 0 (at info level), prefixed ``rank r:`` where rank r > 0 sent it
        (never throttled: every finished batch of every rank gets its line)."""
        rank = self.comm.Get_rank()
        if rank == 0:
            self.apply(("report", 0, text))
        else:
            self.requests.append(self.comm.isend(("report", rank, text), dest=0, tag=PROGRESS_TAG))

    def apply(self, msg: tuple):
        kind = msg[0]
        if kind == "done":
            self.done_ranks.add(msg[1])
        elif kind == "report":
            _, rank, text = msg
            log.info("%s", text if rank == 0 else f"rank {rank}: {text}")
        elif kind == "thermo":  # ("thermo", batch label, cycle, the batch's mean row)
            if self.progress is not None:
                self.progress.thermo(*msg[1:])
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


def agree(comm, error: str | None) -> str | None:
    """Collective: the first error any rank met (every rank reaches this, so nobody waits forever)."""
    errs = comm.allgather(error)
    return next((e for e in errs if e), None)


def mpi_versions(comm) -> dict[str, str]:
    """Versions of mpi4py and the MPI library behind ``comm`` (for the result file's provenance)."""
    if isinstance(comm, SerialComm):
        return {"mpi4py": "not used", "mpi_library": "none (serial)"}
    import mpi4py
    from mpi4py import MPI

    return {"mpi4py": mpi4py.__version__, "mpi_library": MPI.Get_library_version().strip().splitlines()[0],
            "mpi_standard": "%d.%d" % MPI.Get_version()}
