"""Particle frames of selected realisations in GSD files, hooked onto a measurement from outside.

GSD is HOOMD-blue's trajectory format; OVITO, MDAnalysis, freud and ``gsd.hoomd`` read it. One
file per realisation (a GSD frame holds one box), frames at tray-cycle ends::

    import warpgran as wg
    from warpgran.observables import Measurement
    from warpgran import trajectory

    cfg = wg.load_config("x.toml", overrides=["trajectory.every=1", "trajectory.realisations=[0]"])
    m = Measurement(cfg, range(cfg.run.realisations))
    trajectory.attach(m, "results/x.h5")       # writes results/x.h5.p0000.r000000.gsd as m advances
    m.advance()

:func:`attach` wraps the measurement's ``advance`` so that it stops at every cycle end that is a
multiple of ``trajectory.every`` and writes a frame (the relaxed initial state first). It only
reads the state through the public :class:`~warpgran.simulation.Simulation` API
(``positions``, ``velocities``, ``diameter``, ``mass``, ``n_incl``, ``step``, ``time``) and
changes nothing the kernels see, so a run with frames is bitwise the run without them (the
ensemble advances one cycle at a time anyway).

A frame, in HOOMD's conventions: ``configuration.box = [L, L, 0, 0, 0, 0]`` and
``dimensions = 2``; ``configuration.step`` the simulation step; ``particles.position`` (N, 3)
float32 centred on the box, ``x - L/2`` with ``x`` in [0, L) of :meth:`Simulation.positions`
[sigma_g]; ``velocity`` [sigma_g/tau]; ``diameter`` [sigma_g]; ``mass`` [m0]; ``image`` the
periodic image counts (unwrapped position = position + L image); ``typeid`` 0 for grains, 1 for
intruders (``types = ["grain", "intruder"]``; intruders are the first rows). ``log`` holds
``warpgran/time`` [tau], ``warpgran/tray_phase`` (time mod one period, in [0, 1)),
``warpgran/realisation`` and ``warpgran/point``, and the file's owner: ``warpgran/result`` (the
result's file name) and ``warpgran/run_id`` (the run's identity), both as uint8 arrays of ASCII
(:func:`read_identity`; :mod:`warpgran.ensemble.frame_files` checks them before a run).

Restarts: the first frame a writer appends drops the frames of its file from that step on (left
by the interrupted run after its last checkpoint), so a resumed run leaves each frame once.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

#: GSD particle type names, by typeid
TYPES = ("grain", "intruder")


def trajectory_path(result_path: str | os.PathLike, point: int, realisation: int) -> Path:
    """The GSD file of one realisation, named from the result's full file name (so ``x.h5`` and
    ``x.hdf5`` never share one): ``results/x.h5`` -> ``results/x.h5.p0000.r000003.gsd``."""
    result_path = Path(result_path)
    return result_path.with_name(f"{result_path.name}.p{point:04d}.r{realisation:06d}.gsd")


def gsd_module():
    """``gsd.hoomd``, or ImportError with one line saying how to install it."""
    try:
        import gsd.hoomd
    except ImportError:
        raise ImportError("trajectory.every > 0 needs the gsd package (trajectory.format = 'gsd'): pip install "
                          "gsd (or pip install 'warpgran[trajectory]')") from None
    return gsd.hoomd


def _text_log(text: str) -> np.ndarray:
    return np.frombuffer(text.encode("ascii", "backslashreplace"), dtype=np.uint8).copy()


def _ascii(chunk) -> str | None:
    return None if chunk is None else bytes(np.asarray(chunk, dtype=np.uint8)).decode("ascii", "replace")


def _chunk(f, i: int, name: str):
    """Chunk ``name`` of frame ``i`` of an open ``gsd.fl`` file, with gsd.hoomd's fallback: frame
    0's where frame ``i`` lacks it, None where frame 0 lacks it too (the default)."""
    for frame in (i, 0):
        if f.chunk_exists(frame=frame, name=name):
            return f.read_chunk(frame=frame, name=name)
    return None


def read_identity(path: str | os.PathLike) -> tuple[str | None, str | None, list[int], set[tuple[int, int]]]:
    """(result name, run id, the frames' steps, the (sweep point, realisation) pairs the frames
    say they show) of a frame file; (None, None, [], set()) for a GSD file without frames. A
    frame file as written has one pair, that of its name (not so when frame files were swapped or
    copied over each other; -1 where a frame lacks one). ValueError (one line: ``is not a GSD
    file`` ...) for anything else: not GSD, damaged, without warpgran's identity, or with frames
    of several runs. Reads the steps and the log chunks only (``gsd.fl``), never the particles:
    cheap on a long trajectory."""
    gsd_module()
    import gsd.fl

    names, ids, steps, labels = set(), set(), [], set()
    keys = ("configuration/step", "log/warpgran/result", "log/warpgran/run_id", "log/warpgran/point",
            "log/warpgran/realisation")
    try:
        with gsd.fl.open(os.fspath(path), mode="r") as f:
            for i in range(f.nframes):
                step, name, run_id, point, realisation = (_chunk(f, i, k) for k in keys)
                steps.append(0 if step is None else int(step[0]))
                names.add(_ascii(name))
                ids.add(_ascii(run_id))
                labels.add((-1 if point is None else int(point[0]), -1 if realisation is None else int(realisation[0])))
    except (RuntimeError, OSError, ValueError, KeyError) as e:
        msg = str(e).splitlines()[0] if str(e) else e.__class__.__name__
        raise ValueError("is not a GSD file" if "Not a GSD file" in msg
                         else f"cannot be read as GSD (damaged or truncated: {msg})") from None
    if not steps:
        return None, None, [], set()
    if None in names or None in ids:
        raise ValueError("is a GSD file that warpgran did not write for a result (no warpgran/result, "
                         "warpgran/run_id in its frames)")
    if len(names) > 1 or len(ids) > 1:
        raise ValueError(f"mixes the frames of {max(len(names), len(ids))} runs")
    return names.pop(), ids.pop(), steps, labels


def _point_of(point, g: int) -> int:
    # one sweep point for the batch, or one per slot (a batch of a condition's points)
    return int(point) if np.ndim(point) == 0 else int(point[g])


def frames(sim, slots: Sequence[int], point: int | Sequence[int] = 0, owner: tuple[str, str] = ("", "")) -> list:
    """GSD frames (``gsd.hoomd.Frame``) of batch slots ``slots`` of ``sim`` now (see the module doc);
    ``point`` is the sweep point of the batch, or of each slot; ``owner`` (result file name, run
    id) goes into every frame's log."""
    hoomd = gsd_module()
    L = sim.cfg.box.L
    x = sim.positions()
    xu = sim.positions(unwrapped=True)
    v = sim.velocities()
    diameter = np.asarray(sim.diameter, dtype=np.float64).reshape(sim.R, sim.n)
    mass = np.asarray(sim.mass, dtype=np.float64).reshape(sim.R, sim.n)
    typeid = np.zeros(sim.n, dtype=np.uint32)
    typeid[:sim.n_incl] = 1
    step, t = sim.step, sim.time
    out = []
    for g in slots:
        f = hoomd.Frame()
        f.configuration.step = step
        f.configuration.dimensions = 2
        f.configuration.box = [L, L, 0.0, 0.0, 0.0, 0.0]
        f.particles.N = sim.n
        f.particles.types = list(TYPES)
        f.particles.typeid = typeid
        pos = np.zeros((sim.n, 3), dtype=np.float32)
        pos[:, :2] = x[g] - 0.5 * L
        f.particles.position = pos
        vel = np.zeros((sim.n, 3), dtype=np.float32)
        vel[:, :2] = v[g]
        f.particles.velocity = vel
        img = np.zeros((sim.n, 3), dtype=np.int32)
        img[:, :2] = np.rint((xu[g] - x[g]) / L).astype(np.int32)
        f.particles.image = img
        f.particles.diameter = diameter[g].astype(np.float32)
        f.particles.mass = mass[g].astype(np.float32)
        f.log["warpgran/time"] = np.array([t], dtype=np.float64)
        f.log["warpgran/tray_phase"] = np.array([t % 1.0], dtype=np.float64)
        f.log["warpgran/realisation"] = np.array([int(sim.indices[g])], dtype=np.int64)
        f.log["warpgran/point"] = np.array([_point_of(point, g)], dtype=np.int64)
        f.log["warpgran/result"] = _text_log(owner[0])
        f.log["warpgran/run_id"] = _text_log(owner[1])
        out.append(f)
    return out


class TrajectoryWriter:
    """Appends frames of some realisations of a simulation to their GSD files.

    ``paths`` maps a batch slot to its file. :meth:`write` appends the current frame of each;
    its first call per file drops the frames from the current step on (a restart's leftovers).
    ``owner`` (result file name, run id) is written into every frame. An OSError while writing
    (a full disk) is :class:`~warpgran.ensemble.context.WriteError`, one line.
    """

    def __init__(self, sim, paths: dict[int, Path], point: int | Sequence[int] = 0,
                 owner: tuple[str, str] = ("", ""), before_write=None):
        self.sim, self.paths, self.point, self.owner = sim, dict(paths), point, owner
        self.before_write = before_write  # the test hooks' fault (TestHooks.before_write), if any
        self._started: set[int] = set()
        self.frames_written = 0

    def write(self):
        hoomd = gsd_module()
        step = self.sim.step
        for g, frame in zip(self.paths, frames(self.sim, list(self.paths), self.point, self.owner)):
            path = self.paths[g]
            try:
                if self.before_write is not None:
                    self.before_write("frames", path)
                if g not in self._started:
                    _truncate_from(path, step)
                    self._started.add(g)
                path.parent.mkdir(parents=True, exist_ok=True)
                with hoomd.open(path, mode="a" if path.exists() else "w") as f:
                    f.append(frame)
            except OSError as e:
                from .context import WriteError

                raise WriteError(f"cannot write the frame file {path} ({e.strerror or e}); the checkpoints are "
                                 f"kept: free space and rerun with --resume (it rewrites the frames from the "
                                 f"last checkpoint on)") from None
            self.frames_written += 1


def _truncate_from(path: Path, step: int):
    """Keep only the frames of ``path`` before ``step`` (rewritten atomically); none: remove it."""
    if not path.exists():
        return
    from .output_files import atomic_path

    hoomd = gsd_module()
    with hoomd.open(path, mode="r") as f:
        keep = [fr for fr in f if fr.configuration.step < step]
    if not keep:
        path.unlink()
        return
    with atomic_path(path) as tmp:
        with hoomd.open(tmp, mode="w") as f:
            for fr in keep:
                f.append(fr)


def attach(measurement, result_path: str | os.PathLike, point: int | Sequence[int] = 0,
           run_id: str = "", before_write=None) -> TrajectoryWriter | None:
    """Write frames of ``measurement`` as it advances, per its config's ``[trajectory]``.

    Returns the writer, or None (and changes nothing) when ``trajectory.every`` is 0 or none of
    ``trajectory.realisations`` is in this batch. Files: :func:`trajectory_path` of
    ``result_path``, the sweep point (``point``: the batch's, or one per slot for a batch of a
    condition's points) and each realisation index; every frame names the result file and
    ``run_id`` (the run's identity, :func:`warpgran.ensemble.checkpoint.run_identity`);
    ``before_write(kind, path)`` is called before each write (the test hooks' faults).
    """
    tcfg = measurement.cfg.trajectory
    sim = measurement.sim
    wanted = set(tcfg.realisations)
    slots = [g for g, r in enumerate(sim.indices) if int(r) in wanted]
    if tcfg.every <= 0 or not slots:
        return None
    writer = TrajectoryWriter(sim, {g: trajectory_path(result_path, _point_of(point, g), int(sim.indices[g]))
                                    for g in slots}, point, (Path(result_path).name, run_id), before_write)
    advance = measurement.advance
    every = tcfg.every

    def advance_with_frames(cycles: int | None = None):
        left = measurement.total_cycles - measurement.cycles_done
        k = left if cycles is None else min(int(cycles), left)
        if sim.step == 0 and not writer.frames_written:
            writer.write()  # the relaxed initial state
        while k > 0:
            to_frame = every - measurement.cycles_done % every
            n = min(k, to_frame)
            advance(n)
            k -= n
            if measurement.cycles_done % every == 0:
                writer.write()
        return measurement

    measurement.advance = advance_with_frames
    return writer
