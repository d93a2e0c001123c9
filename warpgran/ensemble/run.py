"""The ensemble: sweep points x realisations over MPI ranks, exact reductions, one HDF5 file.

This module is the run's orchestration and its command line; the scheduling (communicator,
tasks, batches, balancing, combination, progress) is :mod:`warpgran.scheduler`, the task
protocol (run, checkpoint, resume, stop) :mod:`warpgran.protocol`, the figure
:func:`warpgran.plot.figure`.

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
cycle) the rank stops at once instead, within seconds (:func:`interruptible`): a relaxation
can take far longer than a cycle. A long relaxation logs a heartbeat every
``--progress-every`` seconds. With several ranks the first one stopped waits
``--stop-grace`` seconds (:data:`STOP_GRACE_S` by default) for the others (``mpirun`` and ``srun``
signal every rank), then ends the job; ranks without work wait at a final barrier, where the
handlers still hold. So a run stopped this way loses at most one cycle per rank, not
``--checkpoint-every``, provided a cycle fits in the grace time and the launcher's own kill delay.

Two runs aimed at one result path: rank 0 holds ``<out>.lock`` (:class:`warpgran.output_files.OutputLock`)
from step 4 to the end; the second run stops with exit code 2 and touches nothing.

Test hooks (environment variables, for the test suite only):

* ``WARPGRAN_TEST_FAIL_RANK=r``: rank ``r`` raises ``RuntimeError`` before its first task.
* ``WARPGRAN_TEST_INTERRUPT_AFTER=k``: a rank raises after writing its ``k``-th checkpoint, as
  if the job had been killed (the run directory stays for ``--resume``).
* ``WARPGRAN_TEST_SIGTERM_AFTER=k``: a rank sends itself SIGTERM after its ``k``-th cycle
  (``WARPGRAN_TEST_SIGNAL=SIGINT``, say, sends that signal instead).
* ``WARPGRAN_NO_MPI=1``: do not import mpi4py; run on one rank (as without MPI installed).

Only :mod:`warpgran.scheduler` imports MPI (lazily); the physics modules never do.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import platform
import signal
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from . import io as wio
from .arguments import EXIT_FAILURE, EXIT_USAGE, HelpFormatter, OneLineParser
from .checkpoint import CorruptFile, ManifestMismatch, RunDirectory
from ..config.sections import ConfigError
from .output_files import OutputBusy, OutputLock, OutputPathError, check_output_path, is_warpgran_result
from .protocol import (MAX_SECONDS, STOP_GRACE_S, StopSignals, Stopped, TestInterrupt,
    adopt_older_points, batch_name, check_task_files, device_name, interruptible, manifest_point_toml,
    resolved_point_text, run_batch, task_fingerprint, warm_up, work_left)
from .provenance import command_line, versions
from .progress import PROGRESS_EVERY_S, Progress, ProgressLogHandler
from .scheduler import (Messenger, agree, assign_tasks, batch_sizes, combine, conditions,
    device_for_rank, get_comm, local_rank, make_batches, make_tasks, mpi_versions, task_costs)
from .sweep import Ensemble, load_ensemble

log = logging.getLogger("warpgran.ensemble")

#: the embedded default ensemble config
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "defaults" / "default.toml"

# ------------------------------------------------------------------ running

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


class _UsageError(Exception):
    """A one-line user mistake found collectively: every rank exits with EXIT_USAGE."""


class _WriteError(OSError):
    """The result file could not be written (a full disk, ...); the run directory is kept."""


def run(args: argparse.Namespace, comm) -> int:
    """The ensemble run on this rank (see the module docstring); returns the exit code."""
    locks: list[OutputLock] = []  # rank 0's lock of the result path, released however the run ends
    # the stop handlers cover the whole run, the wait for other ranks and the grace time: a rank
    # killed by the signal outside its task loop would make the launcher kill the working ranks
    hooks: dict = {}
    with StopSignals(hooks):
        try:
            try:
                code = _run(args, comm, locks, hooks)
                # every rank waits here for the others: one that returned early would sit in
                # MPI_Finalize, after Python has put the default handlers back, and die of the signal
                comm.barrier()
                return code
            except Stopped:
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
    err = agree(comm, err)
    if err:
        raise _UsageError(err)
    assert ens is not None
    # an empty --out is refused by check_output_path, never taken for the default
    out = Path(args.out) if args.out is not None else Path("results") / (Path(source).stem + ".h5")
    replaces = False
    if rank == 0:  # only rank 0 writes
        try:
            if args.out is not None and args.out.strip() == "":
                raise OutputPathError(f"--out {args.out!r}: expected a file name, not an empty one")
            check_output_path(out, protect=[source] if not isinstance(source, Mapping) else [])
            RunDirectory(out).check_place()
            replaces = is_warpgran_result(out)
            if replaces:
                log.info("%s is a warpgran result: this run replaces it when it finishes", out)
        except OutputPathError as e:
            err = str(e)
    err = agree(comm, err)
    if err:
        raise _UsageError(err)

    # 2. device per rank
    import warp as wp

    from ..engine.faults import SimulationError
    from ..engine.options import resolve_device

    if not args.verbose:
        wp.config.log_level = wp.LOG_WARNING
    err = None
    try:
        with interruptible(hooks, "stopped while starting the device, before any work"):
            wp.init()
        n_cuda = wp.get_cuda_device_count()
        requested = args.device or ens.points[0].cfg.run.device
        device = resolve_device(device_for_rank(requested, local_rank(comm), n_cuda))
    except SimulationError as e:
        err = f"rank {rank}: {e}"
    err = agree(comm, err)
    if err:
        raise _UsageError(err)
    devices = comm.gather((device, device_name(device), platform.node()))

    # 3. tasks: batch sizes from rank 0's device, so every rank holds the same list
    pts = ens.points
    particles = [p.cfg.n_grains + p.cfg.n_inclusions for p in pts]
    groups = conditions([p.cfg for p in pts])
    sizes = None
    if rank == 0:
        sizes = batch_sizes(pts, groups, particles, device)
    sizes = comm.bcast(sizes)
    # pre-flight on every rank, before the task list is even built (a count of 2^31 tasks would
    # take all memory): counts, array sizes and memory of each point's largest batch (a point of
    # a condition of P points shares its batches: P x its batch size)
    notes: list[str] = []
    in_batch = [0] * len(pts)
    for g in groups:
        for p in g:
            in_batch[p] = len(g)
    err = agree(comm, _preflight(ens, sizes, in_batch, device, comm, notes))
    if err:
        raise _UsageError(err)
    tasks = make_tasks([p.cfg.run.realisations for p in pts], sizes)
    batches = make_batches(tasks, groups)
    point_toml = [manifest_point_toml(p.cfg) for p in pts]
    cycles = [p.cfg.run.transient_cycles + p.cfg.run.cycles for p in pts]  # per task of each point
    task_cost = task_costs(tasks, particles, [c * p.cfg.steps_per_cycle for c, p in zip(cycles, pts)])
    costs = [sum(task_cost[t.id] for t in b.tasks) for b in batches]

    # 4. lock, run directory and module warm-up (rank 0)
    rundir = RunDirectory(out)
    manifest = {"points": point_toml, "tasks": [[t.point, t.first, t.stop] for t in tasks]}
    err = None
    resumed_run = False
    if rank == 0:
        try:
            locks.append(OutputLock(out).acquire())
            if rundir.exists() and not rundir.has_tasks():
                log.info("%s holds no task yet: starting anew", rundir.path)
                rundir.remove()
            if rundir.exists():
                if not args.resume:
                    raise ConfigError(f"{rundir.path} holds checkpoints of an unfinished run: pass --resume to "
                                      f"continue it, or delete that directory to start over")
                rundir.check_names()
                point_toml = adopt_older_points(rundir, point_toml)
                manifest["points"] = point_toml
                rundir.check(manifest, resolve=resolved_point_text)
                for stale in rundir.remove_temporaries():
                    log.info("removed %s (half-written by an interrupted writer)", stale.name)
                rundir.verify()
                check_task_files(rundir, tasks, batches, point_toml)
                resumed_run = True
            else:
                if args.resume:
                    log.info("--resume: no run directory %s, starting a new run", rundir.path)
                rundir.create(manifest)
        except (ConfigError, ManifestMismatch, OutputBusy, CorruptFile, OutputPathError) as e:
            err = str(e)
        except OSError as e:
            err = f"--out {out}: cannot create the run directory {rundir.path} ({e.strerror or e})"
    err = agree(comm, err)
    if err:
        raise _UsageError(err)
    resumed_run = comm.bcast(resumed_run)
    point_toml = comm.bcast(point_toml)  # a resume may adopt an older warpgran's texts (rank 0)
    fingerprints = {t.id: task_fingerprint(point_toml[t.point], t) for t in tasks}
    # the tasks' work left (rank 0 reads the run directory, every rank gets the same list), then
    # this rank's share of it
    left = work_left(rundir, batches, cycles) if rank == 0 and resumed_run else None
    left = comm.bcast(left)
    mine = assign_tasks([c * f for c, f in zip(costs, left)] if left else costs, rank, size)
    shared = f" in {len(batches)} batch(es) of up to {max(len(b.tasks) for b in batches)} points" \
        if len(batches) < len(tasks) else ""
    log.info("%d sweep point(s), %d task(s)%s on %d rank(s); batches %s; devices %s; result %s; %s",
             len(pts), len(tasks), shared, size, sorted(set(sizes)), sorted({d[0] for d in devices or [(device,)]}),
             out, "; ".join(notes))
    if rank == 0 and size > 1:
        with interruptible(hooks, "stopped while compiling the kernels, before any task started"):
            warm_up(pts, device)
    comm.barrier()

    # 5. this rank's tasks
    progress = None
    if rank == 0:
        progress = Progress(tasks, particles, [p.cfg.steps_per_cycle for p in pts], cycles,
                            every=args.progress_every, enabled=not args.quiet)
    messenger = Messenger(comm, progress)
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
            raise Stopped(hooks["stop"], f"stopped before {batch_name(batches[b], short=True)}")
        local.extend(run_batch(batches[b], [p.cfg for p in pts], device, rundir, fingerprints, args.resume,
                                args.checkpoint_every, messenger, hooks))
    rank_wall = time.monotonic() - t_compute
    messenger.finish()
    if progress is not None:
        progress.close()

    # 6. gather, combine in realisation order, write
    gathered = comm.gather((local, rank_wall))
    if rank != 0:
        return 0
    from ..measure.schema import REDUCTIONS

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
    vers = versions()
    vers.update(mpi_versions(comm))
    finished = datetime.now(timezone.utc)
    run_attrs = {
        "ranks": size, "wall_time": time.monotonic() - t_start, "started": started.isoformat(),
        "finished": finished.isoformat(), "resumed": resumed_run, "command": wio.utf8_text(command_line()),
        "rank_device": wio.str_array([d[0] for d in devices]),
        "rank_device_name": wio.str_array([d[1] for d in devices]),
        "rank_host": wio.str_array([d[2] for d in devices]),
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
            from ..tools.plot import figure  # matplotlib is optional
        except ImportError:
            log.warning("matplotlib is not installed: no figure")
            return 0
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


# ------------------------------------------------------------------ command line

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
    handler = ProgressLogHandler(sys.stderr)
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
        from ..engine.faults import SimulationError

        if isinstance(e, Stopped):
            _error(f"rank {rank}: {e}" if size > 1 else str(e))
            if size > 1:
                comm.Abort(128 + e.signum)  # after run()'s grace time
            return 128 + e.signum
        if isinstance(e, (SimulationError, ConfigError, TestInterrupt, _WriteError)):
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
