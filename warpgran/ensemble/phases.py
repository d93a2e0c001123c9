"""The phases of a run, in order, one function each (:mod:`warpgran.ensemble.run` runs them and
says what each does): the config, the devices, the tasks and their pre-flight, the run
directory and the lock, this rank's tasks, the gathered result, the figure.

Every phase reads the frozen :class:`~warpgran.ensemble.context.RunContext` and what the phases
before it returned (the ensemble, the :class:`TaskPlan`, the
:class:`~warpgran.ensemble.protocol.TaskSetting`); what must change (the lock, a stop signal,
the counts of the test hooks) is in the :class:`~warpgran.ensemble.context.RunState`. A user
mistake found by any rank is one :class:`UsageError` on every rank (collectively, before any
work).
"""

from __future__ import annotations

import logging
import platform
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from . import io as wio
from . import frame_files
from .arguments import quiet_warp
from .checkpoint import CorruptFile, ManifestMismatch, RunDirectory, run_identity
from ..config.sections import ConfigError
from .context import RunContext, RunState, WriteError
from .output_files import OutputBusy, OutputLock, OutputPathError, check_output_path, is_warpgran_result
from .progress import Progress
from .protocol import (Stopped, TaskSetting, adopt_older_points, batch_name, check_task_files, device_name,
    interruptible, manifest_point_toml, resolved_point_text, run_batch, task_fingerprint, warm_up, work_left)
from .provenance import command_line, versions
from .scheduler import (Batch, Messenger, Task, agree, assign_tasks, batch_sizes, combine, conditions,
    device_for_rank, local_rank, make_batches, make_tasks, mpi_versions, task_costs)
from .sweep import Ensemble, load_ensemble

log = logging.getLogger("warpgran.ensemble")

#: most tasks of a run: the run directory names them with six digits
MAX_TASKS = 999_999
#: how the seeds of points and realisations follow from run.seed (the result file says it)
SEED_POLICY = ("no sweep: run.seed; sweep point: SeedSequence(run.seed, spawn_key=(h,)) with h from the "
               "SHA-256 of its swept values (warpgran.sweep.point_seed); realisation i of a point: keys "
               "SeedSequence(seed, spawn_key=(i, stream))")


class UsageError(Exception):
    """A one-line user mistake found collectively: every rank exits with EXIT_USAGE."""


def _agree_or_stop(comm, err: str | None):
    """Collective: raise :class:`UsageError` on every rank if any rank met an error."""
    err = agree(comm, err)
    if err:
        raise UsageError(err)


@dataclass(frozen=True)
class TaskPlan:
    """The work of a run, the same on every rank (phase 3): the ensemble, this rank's ``device``
    (and every rank's ``(device, name, host)`` on rank 0, else None), realisations per task of
    each point (``sizes``), particles and cycles (transient included) per task of each point,
    the tasks, their batches and each batch's cost [particle-steps]; ``notes`` for the log."""

    ens: Ensemble
    device: str
    devices: list | None
    sizes: list[int]
    particles: list[int]
    cycles: list[int]
    tasks: list[Task]
    batches: list[Batch]
    costs: list[float]
    notes: list[str]


# ------------------------------------------------------------------ the phases

def read_config(ctx: RunContext) -> tuple[Ensemble, bool]:
    """Phase 1, on every rank: the ensemble config and, on rank 0, the check of the result path.
    Returns the ensemble and whether the run replaces an earlier warpgran result (rank 0)."""
    err = None
    ens: Ensemble | None = None
    try:
        ens = load_ensemble(ctx.source, ctx.args.set or [])
        if ctx.args.device is not None:
            ens.points[0].cfg.replace({"run.device": ctx.args.device})  # validates the name
        frame_files.check_config(ens)
        _check_thermo(ens, int(getattr(ctx.args, "thermo", 0) or 0))
    except (ConfigError, frame_files.FrameFileError) as e:
        err = str(e)
    _agree_or_stop(ctx.comm, err)
    assert ens is not None
    replaces = False
    if ctx.rank == 0:  # only rank 0 writes
        try:
            if ctx.args.out is not None and ctx.args.out.strip() == "":
                raise OutputPathError(f"--out {ctx.args.out!r}: expected a file name, not an empty one")
            check_output_path(ctx.out, protect=[ctx.source] if not isinstance(ctx.source, Mapping) else [])
            RunDirectory(ctx.out).check_place()
            replaces = is_warpgran_result(ctx.out)
            if replaces:
                log.info("%s is a warpgran result: this run replaces it when it finishes", ctx.out)
        except OutputPathError as e:
            err = str(e)
    _agree_or_stop(ctx.comm, err)
    return ens, replaces


def _check_thermo(ens: Ensemble, every: int) -> None:
    # --thermo N with N beyond a point's cycles would print no row and store an empty table
    # (a review found it silent): the same bound as trajectory.every
    if every <= 0:
        return
    longest = max(p.cfg.run.transient_cycles + p.cfg.run.cycles for p in ens.points)
    if every > longest:
        raise ConfigError(f"--thermo {every}: expected at most the run's {longest} tray cycles "
                          "(transient + measured), or 0 for none")


def start_device(ctx: RunContext, state: RunState, ens: Ensemble) -> tuple[str, list | None]:
    """Phase 2: this rank's Warp device (``--device``, else ``run.device``; ``auto`` is
    ``cuda:<local rank % GPUs>``); returns it and, on rank 0, every rank's (device, name, host)."""
    import warp as wp

    from ..engine.faults import SimulationError
    from ..engine.options import resolve_device

    quiet_warp(ctx.args.verbose)  # Warp's banner and module lines only with --verbose
    err = None
    device = ""
    try:
        with interruptible(state, "stopped while starting the device, before any work"):
            wp.init()
        n_cuda = wp.get_cuda_device_count()
        requested = ctx.args.device or ens.points[0].cfg.run.device
        device = resolve_device(device_for_rank(requested, local_rank(ctx.comm), n_cuda))
    except SimulationError as e:
        err = f"rank {ctx.rank}: {e}"
    _agree_or_stop(ctx.comm, err)
    return device, ctx.comm.gather((device, device_name(device), platform.node()))


def plan_tasks(ctx: RunContext, ens: Ensemble, device: str, devices: list | None) -> TaskPlan:
    """Phase 3: batch sizes from rank 0's device (so every rank holds the same list), the
    pre-flight of every point on every rank (before the task list is even built: a count of 2^31
    tasks would take all memory), then the tasks, their batches and costs."""
    pts = ens.points
    particles = [p.cfg.n_grains + p.cfg.n_inclusions for p in pts]
    groups = conditions([p.cfg for p in pts])
    sizes = batch_sizes(pts, groups, particles, device) if ctx.rank == 0 else None
    sizes = ctx.comm.bcast(sizes)
    # a point of a condition of P points shares its batches: P x its batch size
    notes: list[str] = []
    in_batch = [0] * len(pts)
    for g in groups:
        for p in g:
            in_batch[p] = len(g)
    _agree_or_stop(ctx.comm, _preflight(ens, sizes, in_batch, device, ctx.comm, notes))
    tasks = make_tasks([p.cfg.run.realisations for p in pts], sizes)
    batches = make_batches(tasks, groups)
    cycles = [p.cfg.run.transient_cycles + p.cfg.run.cycles for p in pts]  # per task of each point
    task_cost = task_costs(tasks, particles, [c * p.cfg.steps_per_cycle for c, p in zip(cycles, pts)])
    costs = [sum(task_cost[t.id] for t in b.tasks) for b in batches]
    return TaskPlan(ens, device, devices, sizes, particles, cycles, tasks, batches, costs, notes)


def _preflight(ens: Ensemble, batches: Sequence[int], in_batch: Sequence[int], device: str, comm,
               notes: list) -> str | None:
    """This rank's pre-flight (:mod:`warpgran.ensemble.preflight`) of every point's largest batch
    on its ``device`` (``batches[p]`` realisations per task of point p, ``in_batch[p]`` points
    sharing each of its batches), with the host's memory shared by the ranks on it and a GPU's
    by the ranks using it; also the task count against :data:`MAX_TASKS`. The first error as one
    line, else None (and the estimate appended to ``notes``, for the log). Collective."""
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


def open_run_directory(ctx: RunContext, state: RunState, plan: TaskPlan) -> tuple[TaskSetting, bool]:
    """Phase 4: rank 0 locks the result path and creates the run directory, or at ``--resume``
    checks it (manifest, names, checksums, task files); rank 0 then loads every Warp module once
    while the others wait. Returns what every batch reads and whether the run resumes."""
    pts = plan.ens.points
    rundir = RunDirectory(ctx.out)
    point_toml = [manifest_point_toml(p.cfg) for p in pts]
    err = None
    resumed = False
    if ctx.rank == 0:
        try:
            point_toml, resumed = _prepare_run_directory(ctx, state, plan, rundir, point_toml)
        except (ConfigError, ManifestMismatch, OutputBusy, CorruptFile, OutputPathError,
                frame_files.FrameFileError) as e:
            err = str(e)
        except OSError as e:
            err = f"--out {ctx.out}: cannot create the run directory {rundir.path} ({e.strerror or e})"
    _agree_or_stop(ctx.comm, err)
    resumed = ctx.comm.bcast(resumed)
    point_toml = ctx.comm.bcast(point_toml)  # a resume may adopt an older warpgran's texts (rank 0)
    fingerprints = {t.id: task_fingerprint(point_toml[t.point], t) for t in plan.tasks}
    run_id = run_identity({"points": point_toml, "tasks": [[t.point, t.first, t.stop] for t in plan.tasks]})
    shared = f" in {len(plan.batches)} batch(es) of up to {max(len(b.tasks) for b in plan.batches)} points" \
        if len(plan.batches) < len(plan.tasks) else ""
    log.info("%d sweep point(s), %d task(s)%s on %d rank(s); batches %s; devices %s; result %s; %s",
             len(pts), len(plan.tasks), shared, ctx.size, sorted(set(plan.sizes)),
             sorted({d[0] for d in plan.devices or [(plan.device,)]}), ctx.out, "; ".join(plan.notes))
    if ctx.rank == 0 and ctx.size > 1:
        with interruptible(state, "stopped while compiling the kernels, before any task started"):
            warm_up(pts, plan.device)
    ctx.comm.barrier()
    return TaskSetting(tuple(p.cfg for p in pts), plan.device, rundir, fingerprints, run_id), resumed


def _prepare_run_directory(ctx: RunContext, state: RunState, plan: TaskPlan, rundir: RunDirectory,
                           point_toml: list[str]) -> tuple[list[str], bool]:
    """Rank 0's part of phase 4: the lock (kept in ``state.lock``), then a new run directory, or
    the checks of the one a ``--resume`` continues. Returns the points' texts (an older
    warpgran's where it resolves them alike) and whether the run resumes."""
    state.lock = OutputLock(ctx.out).acquire()
    manifest = {"points": point_toml, "tasks": [[t.point, t.first, t.stop] for t in plan.tasks]}
    if rundir.exists() and not rundir.has_tasks():
        log.info("%s holds no task yet: starting anew", rundir.path)
        rundir.remove()
    if not rundir.exists():
        if ctx.args.resume:
            log.info("--resume: no run directory %s, starting a new run", rundir.path)
        frame_files.check_fresh(plan.ens, plan.tasks, ctx.out)
        rundir.create(manifest)
        return point_toml, False
    if not ctx.args.resume:
        raise ConfigError(f"{rundir.path} holds checkpoints of an unfinished run: pass --resume to "
                          f"continue it, or delete that directory to start over")
    rundir.check_names()
    point_toml = adopt_older_points(rundir, point_toml)
    manifest["points"] = point_toml
    rundir.check(manifest, resolve=resolved_point_text)
    for stale in rundir.remove_temporaries():
        log.info("removed %s (half-written by an interrupted writer)", stale.name)
    rundir.verify()
    check_task_files(rundir, plan.tasks, plan.batches, point_toml)
    frame_files.check_resume(plan.ens, plan.tasks, plan.batches, rundir, run_identity(manifest))
    return point_toml, True


def run_own_tasks(ctx: RunContext, state: RunState, plan: TaskPlan, setting: TaskSetting,
                  resumed: bool) -> tuple[list, float]:
    """Phase 5: this rank's share of the batches, balanced on the work left (rank 0 reads the
    run directory at a resume, every rank gets the same list), run one after the other; rank 0
    shows every rank's progress. Returns (task id, results, meta) per task and the wall time [s]."""
    left = work_left(setting.rundir, plan.batches, plan.cycles) if ctx.rank == 0 and resumed else None
    left = ctx.comm.bcast(left)
    mine = assign_tasks([c * f for c, f in zip(plan.costs, left)] if left else plan.costs, ctx.rank, ctx.size)
    progress = None
    if ctx.rank == 0:
        progress = Progress(plan.tasks, plan.particles, [p.cfg.steps_per_cycle for p in plan.ens.points],
                            plan.cycles, every=ctx.args.progress_every, enabled=not ctx.args.quiet)
    messenger = Messenger(ctx.comm, progress)
    ctx.hooks.before_tasks(ctx.rank)
    t_compute = time.monotonic()
    local = []
    for b in mine:
        if state.stop is not None:
            raise Stopped(state.stop, f"stopped before {batch_name(plan.batches[b], short=True)}")
        local.extend(run_batch(plan.batches[b], ctx, setting, messenger, state))
    rank_wall = time.monotonic() - t_compute
    messenger.finish()
    if progress is not None:
        progress.close()
    return local, rank_wall


def write_result(ctx: RunContext, plan: TaskPlan, setting: TaskSetting, gathered: list, resumed: bool,
                 replaces: bool):
    """Phase 6, on rank 0: every rank's results (``gathered``: (its tasks' results, its wall
    time) per rank) combined per point in realisation order, written to the result file
    atomically with the run's identity and its frame files' names; then the run directory goes."""
    from ..measure.schema import REDUCTIONS

    results, metas, rank_walls = {}, {}, []
    for items, wall in gathered:
        rank_walls.append(wall)
        for t, res, meta in items:
            results[t], metas[t] = res, meta
    observables, points_meta = [], []
    for p, pt in enumerate(plan.ens.points):
        ptasks = [t for t in plan.tasks if t.point == p]
        observables.append(combine(ptasks, results, REDUCTIONS))
        points_meta.append({"index": p, "label": pt.label, "values": dict(pt.values), "config": pt.cfg.to_toml(),
                            "seed": pt.cfg.run.seed, "realisations": np.arange(pt.cfg.run.realisations),
                            "task": np.concatenate([[t.id] * t.size for t in ptasks])})
    task_rows = [{"point": t.point, "first": t.first, "stop": t.stop, **metas[t.id]} for t in plan.tasks]
    vers = versions()
    vers.update(mpi_versions(ctx.comm))
    finished = datetime.now(timezone.utc)
    run_attrs = {
        "ranks": ctx.size, "wall_time": time.monotonic() - ctx.t_start, "started": ctx.started.isoformat(),
        "finished": finished.isoformat(), "resumed": resumed, "command": wio.utf8_text(command_line()),
        "rank_device": wio.str_array([d[0] for d in plan.devices]),
        "rank_device_name": wio.str_array([d[1] for d in plan.devices]),
        "rank_host": wio.str_array([d[2] for d in plan.devices]),
        "rank_wall_time": np.asarray(rank_walls, dtype=np.float64),
        "particle_steps": float(sum(plan.costs)),
        "checkpoint_every": float(ctx.args.checkpoint_every),
        "thermo": int(getattr(ctx.args, "thermo", 0)),  # --thermo N: the rows of the result 'thermo'
        "run_id": setting.run_id,
        "trajectory_files": wio.str_array([f.path.name for f in frame_files.frame_files(plan.ens, plan.tasks,
                                                                                         ctx.out)]),
    }
    out, rundir = ctx.out, setting.rundir
    try:
        ctx.hooks.before_write("result", out)
        wio.write_results(out, ensemble_text=plan.ens.text, sweep=plan.ens.sweep, points=points_meta,
                          observables=observables, tasks=task_rows, run=run_attrs, versions=vers,
                          seed_policy=SEED_POLICY)
    except OSError as e:
        raise WriteError(f"cannot write the result file {out} ({e.strerror or e}); "
                          f"{'the previous result is untouched; ' if out.exists() else ''}every task's "
                          f"result is kept in {rundir.path}: free space there and rerun with --resume to write "
                          f"it") from None
    rundir.remove()
    log.info("wrote %s (%.1f s)%s", out, time.monotonic() - ctx.t_start,
             ", replacing the previous warpgran result" if replaces else "")


def draw_figure(result: Path, figure: Callable[[Path], Path | None]):
    """Phase 7, on rank 0: ``figure(result)`` (it returns the path it wrote, or None where the
    result has nothing to draw). A figure is a convenience: the result file is written, so a
    failure is a warning, and a missing matplotlib too."""
    try:
        fig_path = figure(result)
    except Exception as e:  # noqa: BLE001 - the result file is written; a figure is a convenience
        if isinstance(e, ImportError) and (e.name or "").split(".")[0] == "matplotlib":
            log.warning("matplotlib is not installed: no figure")
        else:
            log.warning("no figure: %s: %s", e.__class__.__name__, e)
        return
    if fig_path:
        log.info("wrote %s", fig_path)
