"""The frame files of a run checked before any work: the ``[trajectory]`` values against the run,
the ``gsd`` package, each frame path's kind and owner, and at ``--resume`` each file's frames
against the checkpoints (:mod:`warpgran.ensemble.trajectory` writes them).

A frame file belongs to one result and one run: it is named from the result's full file name
(``x.h5`` -> ``x.h5.p0000.r000003.gsd``) and every frame carries ``log/warpgran/result`` (that
name) and ``log/warpgran/run_id`` (:func:`warpgran.ensemble.checkpoint.run_identity` of the run
directory's manifest, which the result file records as ``/run`` attribute ``run_id``). A run
replaces only frame files of its own result; at ``--resume`` a started task's frame files must
hold this run's frames, each frame from the relaxed state up to the checkpoint's cycle once,
or the resume is refused with one line that names the task files to delete (which recomputes
those tasks, frames included). Nothing is ever silently dropped or mixed.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Sequence

from .checkpoint import RunDirectory
from .trajectory import gsd_module, read_identity, trajectory_path

#: longest suffix :func:`warpgran.ensemble.output_files.atomic_path` adds to a name while the
#: frame writer rewrites a file: ``.tmp`` + the pid (at most 7 digits: Linux's pid_max is at most
#: 2^22 = 4194304, kernel/pid.c PID_MAX_LIMIT) + ``.`` + 8 hex digits
TMP_SUFFIX_MAX = len(".tmp") + 7 + 1 + 8


class FrameFileError(ValueError):
    """A frame file or a ``[trajectory]`` value that the run cannot use (one line)."""


@dataclass(frozen=True)
class FrameFile:
    """One frame file of a run: sweep point, realisation, the task that holds it, its path."""

    point: int
    realisation: int
    task: int
    path: Path


def _label(ens, p) -> str:
    return f"[sweep] point {p.index} ({p.label}): " if ens.sweep else ""


def check_config(ens):
    """Raise :class:`FrameFileError` unless every point's ``[trajectory]`` fits its run: the
    realisations are of the run, ``every`` is at most the run's cycles, and ``gsd`` imports."""
    for p in ens.points:
        t, run = p.cfg.trajectory, p.cfg.run
        if t.every <= 0:
            continue
        bad = [r for r in t.realisations if not 0 <= int(r) < run.realisations]
        if bad:
            raise FrameFileError(f"{_label(ens, p)}trajectory.realisations = {list(t.realisations)}: realisation "
                                 f"{bad[0]} is not in this run (expected indices 0 to {run.realisations - 1} of "
                                 f"run.realisations = {run.realisations})")
        # frames come at the relaxed state and at cycle ends that are multiples of `every`; a
        # larger interval than the run's cycles (transient included) writes the relaxed state
        # only, which is never what was meant
        total = run.transient_cycles + run.cycles
        if t.every > total:
            raise FrameFileError(f"{_label(ens, p)}trajectory.every = {t.every}: expected at most "
                                 f"run.transient_cycles + run.cycles = {total} (a frame every that many cycles; "
                                 f"more would write the relaxed state only)")
    if any(p.cfg.trajectory.every > 0 for p in ens.points):
        try:
            gsd_module()
        except ImportError as e:
            raise FrameFileError(str(e)) from None


def frame_files(ens, tasks: Sequence, result: Path) -> list[FrameFile]:
    """Every frame file the run writes (none where ``trajectory.every`` is 0), task by task."""
    out = []
    for t in tasks:
        cfg = ens.points[t.point].cfg
        if cfg.trajectory.every <= 0:
            continue
        for r in sorted({int(r) for r in cfg.trajectory.realisations}):
            if t.first <= r < t.stop:
                out.append(FrameFile(t.point, r, t.id, trajectory_path(result, t.point, r)))
    return out


def _check_length(path: Path):
    """The frame writer's temporaries (``<name>`` + :data:`TMP_SUFFIX_MAX`) must fit the file
    system's NAME_MAX and PATH_MAX, or the run could never finish its frames."""
    parent = path.parent if path.parent.exists() else Path(".")
    try:
        name_max = os.pathconf(parent, "PC_NAME_MAX")
        path_max = os.pathconf(parent, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096  # Linux's limits (linux/limits.h)
    if len(os.fsencode(path.name)) + TMP_SUFFIX_MAX > name_max:
        raise FrameFileError(f"--out: the frame file name {path.name} is too long for this file system (at most "
                             f"{name_max - TMP_SUFFIX_MAX} bytes with the writer's temporary suffix); choose a "
                             f"shorter --out")
    if len(os.fsencode(str(path.absolute()))) + TMP_SUFFIX_MAX >= path_max:
        raise FrameFileError(f"--out: the frame file path {path} is too long for this file system (at most "
                             f"{path_max - TMP_SUFFIX_MAX - 1} bytes with the writer's temporary suffix); choose "
                             f"a shorter --out")


#: what to do with a frame path that is not this result's, at a new run
MOVE_IT = "move it away or choose another --out"


def check_place(f: FrameFile, result: Path, fix: str = MOVE_IT) -> str | None:
    """Raise :class:`FrameFileError` (ending in ``fix``, what to do) unless ``f.path`` is absent
    or a frame file of ``result`` (a GSD file warpgran wrote for that result name, or an empty
    GSD file); returns its run id (None where absent or empty)."""
    path = f.path
    _check_length(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    what = f"--out {result}: the frame file {path}"
    if stat.S_ISLNK(mode):
        gone = "" if path.exists() else " to nothing"
        raise FrameFileError(f"{what} is a link{gone}; refusing to replace it: {fix}")
    if stat.S_ISDIR(mode):
        raise FrameFileError(f"{what} is a directory; refusing to replace it: {fix}")
    if not stat.S_ISREG(mode):
        raise FrameFileError(f"{what} is not a regular file (a device, FIFO or socket); refusing to write to it")
    try:
        name, run_id, _, _ = read_identity(path)
    except ValueError as e:
        raise FrameFileError(f"{what} {e}; refusing to replace it: {fix}") from None
    if name is not None and name != result.name:
        raise FrameFileError(f"{what} holds frames of the result {name}, not {result.name}; refusing to replace it: "
                             f"{fix}")
    return run_id


def check_fresh(ens, tasks: Sequence, result: Path):
    """A new run: every frame path must be absent or a frame file of this result (which the run
    replaces when its task starts); else :class:`FrameFileError`. Before any work."""
    for f in frame_files(ens, tasks, result):
        check_place(f, result)


def _expected_steps(cfg, cycles: int) -> list[int]:
    """Steps of the frames of a task that has run ``cycles`` cycles: the relaxed state, then every
    ``trajectory.every``-th cycle end."""
    spc, every = cfg.steps_per_cycle, cfg.trajectory.every
    return [k * every * spc for k in range(cycles // every + 1)]


def check_resume(ens, tasks: Sequence, batches: Sequence, rundir: RunDirectory, run_id: str):
    """At ``--resume``, before any work: each frame file of a task that has started (a
    checkpoint of its batch, or all its batch's completion records) holds this run's frames, and
    every frame up to the checkpoint's cycle (to the end, when done) once; a task that has not
    started may find a frame file of this result from any run (its first frame replaces it).
    Else :class:`FrameFileError` naming what to delete to recompute the task with its frames."""
    result = rundir.result_path
    batch_of = {t.id: b for b in batches for t in b.tasks}
    for f in frame_files(ens, tasks, result):
        b = batch_of[f.task]
        done = all(rundir.task_path(t.id, "done").exists() for t in b.tasks)
        ckpt = rundir.task_path(b.tasks[0].id, "ckpt")
        cfg = ens.points[f.point].cfg
        if done:
            cycles, files = cfg.run.transient_cycles + cfg.run.cycles, [rundir.task_path(t.id, "done") for t in b.tasks]
        elif ckpt.exists():
            cycles, files = rundir.checkpoint_cycles(b.tasks[0].id), [ckpt]
        else:
            check_place(f, result)  # not started: its first frame replaces a frame file of this result
            continue
        todo = (f"delete {' and '.join(str(p) for p in files)} to recompute task{'s' if len(b.tasks) > 1 else ''} "
                f"{', '.join(str(t.id) for t in b.tasks)} with {'their' if len(b.tasks) > 1 else 'its'} frames")
        found = check_place(f, result, f"move it away and {todo}")
        head = f"--resume: the frame file {f.path}"
        if not f.path.exists():
            raise FrameFileError(f"{head} is missing (task {f.task} has run {cycles} cycle(s)); {todo}")
        if found != run_id:
            raise FrameFileError(f"{head} holds frames of another run (run id {found}, this run {run_id}); {todo}")
        _, _, steps, labels = read_identity(f.path)
        if labels != {(f.point, f.realisation)}:
            shown = ", ".join(f"point {p} realisation {r}" for p, r in sorted(labels))
            raise FrameFileError(f"{head} holds frames of {shown}, not of point {f.point} realisation "
                                 f"{f.realisation} (frame files swapped or copied over each other?); {todo}")
        want = _expected_steps(cfg, cycles)
        have = [s for s in steps if s <= want[-1]]
        if have != want:
            raise FrameFileError(f"{head} holds {len(have)} frame(s) up to cycle {cycles}, expected {len(want)} "
                                 f"(every {cfg.trajectory.every} cycle(s) from the relaxed state); {todo}")
