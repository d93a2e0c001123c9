"""Pictures of the particles: one realisation drawn to scale (PNG), or a few cycles as a GIF.

The state comes from one of three places:

* a GSD file of ``[trajectory]`` (:mod:`warpgran.trajectory`): a frame of it, as written;
* a result file of the ensemble: realisation ``r`` of sweep point ``p`` is recomputed from the
  point's stored config (a realisation's trajectory depends only on its config and index, so
  this is the state the run had after ``cycles`` tray cycles, bitwise on the same device type);
* a config (TOML, with or without ``[sweep]``; none = the embedded default ensemble): the same,
  for a run not made yet.

Grains are grey discs, intruders orange, all drawn with their diameters in the box's units
(``sigma_g``), periodic copies of the discs that cross an edge included; the title gives the
time, the tray phase and the tray's velocity. matplotlib's object API only (no pyplot).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from .. import __version__

GRAIN_COLOUR, GRAIN_EDGE = "0.78", "0.35"
#: most frames of a GIF: matplotlib's PillowWriter holds every frame in memory until the end
#: (a 400 x 400 RGB frame at the movie's 80 dpi is 0.5 MB), so 1000 frames need about 0.5 GB
MAX_MOVIE_FRAMES = 1000
#: highest GIF frame rate [1/s]: a GIF stores each frame's delay in whole 1/100 s
MAX_FPS = 100
INTRUDER_COLOUR, INTRUDER_EDGE = "tab:orange", "0.15"


@dataclass
class Picture:
    """What is drawn: positions ``x`` (n, 2) in [0, L) [sigma_g], ``diameter`` (n,) [sigma_g],
    ``intruder`` (n,) bool, box side ``L`` [sigma_g], time ``t`` [tau], tray amplitude ``A0``
    [sigma_g] (None if unknown) and a ``label`` (which realisation)."""

    x: np.ndarray
    diameter: np.ndarray
    intruder: np.ndarray
    L: float
    t: float
    A0: float | None
    label: str

    @property
    def phase(self) -> float:
        """Tray phase, time modulo one period, in [0, 1)."""
        return self.t % 1.0

    def title(self) -> str:
        s = f"{self.label}: t = {self.t:.3f} $\\tau$, tray phase {self.phase:.2f}"
        if self.A0 is not None:
            vs = round(self.A0 * 2 * math.pi * math.sin(2 * math.pi * self.t), 2) + 0.0  # no "-0.00"
            s += f", $v_s$ = {vs:+.2f} $\\sigma_g/\\tau$"
        return s


def picture_of(sim, slot: int = 0, label: str | None = None) -> Picture:
    """The current state of batch slot ``slot`` of a :class:`~warpgran.simulation.Simulation`."""
    intruder = np.zeros(sim.n, dtype=bool)
    intruder[:sim.n_incl] = True
    return Picture(x=sim.positions()[slot], diameter=np.asarray(sim.diameter).reshape(sim.R, sim.n)[slot],
                   intruder=intruder, L=sim.cfg.box.L, t=sim.time, A0=sim.cfg.drive.A0,
                   label=label or f"realisation {int(sim.indices[slot])}")


def picture_from_gsd(path: str | os.PathLike, frame: int = -1) -> Picture:
    """Frame ``frame`` (default the last) of a GSD file of :mod:`warpgran.trajectory`."""
    import gsd.hoomd

    with gsd.hoomd.open(path, mode="r") as f:
        fr = f[frame]
    L = float(fr.configuration.box[0])
    t = float(fr.log["warpgran/time"][0]) if "warpgran/time" in fr.log else float("nan")
    r = int(fr.log["warpgran/realisation"][0]) if "warpgran/realisation" in fr.log else None
    return Picture(x=np.asarray(fr.particles.position[:, :2], dtype=np.float64) + L / 2,
                   diameter=np.asarray(fr.particles.diameter, dtype=np.float64),
                   intruder=np.asarray(fr.particles.typeid) == 1, L=L, t=t, A0=None,
                   label=f"{Path(path).name}" + (f" (realisation {r})" if r is not None else ""))


def _is_result_name_or_hdf5(source) -> bool:
    """A result by its name (``.h5``, ``.hdf5``) or, under any other name, by its first bytes."""
    from ..ensemble.output_files import HDF5_SIGNATURE

    if str(source).endswith((".h5", ".hdf5")):
        return True
    try:
        with open(source, "rb") as f:
            return f.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE
    except (OSError, ValueError):
        return False


def point_config(source: str | os.PathLike | Mapping | None, point: int = 0, overrides=()):
    """The resolved config of sweep point ``point`` of a result file (``.h5``), an ensemble config
    (TOML), or the embedded default ensemble (None), with dotted ``overrides`` applied: as in
    ``warpgran run --set``, ``sweep.section.key=[...]`` replaces a config's sweep list before the
    point is chosen; ``section.key=value`` then sets that key of the chosen point (a swept key too)."""
    from ..config.loading import load_config
    from ..config.sections import ConfigError

    sweeps = [o for o in overrides if o.strip().startswith("sweep.")]
    overrides = [o for o in overrides if not o.strip().startswith("sweep.")]
    if source is not None and not isinstance(source, Mapping) and _is_result_name_or_hdf5(source):
        from ..ensemble import io as wio

        if sweeps:
            raise ConfigError(f"override {sweeps[0].split('=')[0].strip()!r}: a result's points are fixed; "
                              "a sweep override applies to a config source")
        cfg = load_config(wio.read_point_config(source, point))
    else:
        from ..ensemble.run import DEFAULT_CONFIG
        from ..ensemble.sweep import load_ensemble

        ens = load_ensemble(DEFAULT_CONFIG if source is None else source, sweeps)
        if not 0 <= point < len(ens.points):
            raise ConfigError(f"--point {point}: the config has {len(ens.points)} sweep point(s), expected 0 to "
                              f"{len(ens.points) - 1}")
        cfg = ens.points[point].cfg
    return cfg.replace(list(overrides)) if overrides else cfg


def snapshot_checks(a) -> tuple[Path, str]:
    """The output path and the source's kind (``result``, ``config``, ``trajectory``) of
    ``warpgran snapshot``'s arguments ``a``, after checking the source file, ``--point``,
    ``--frame``, the movie's counts and ``--out`` (:mod:`warpgran.ensemble.paths`) before any
    work; raises :class:`~warpgran.ensemble.paths.InputFileError` or
    :class:`~warpgran.ensemble.output_files.OutputPathError` (one line)."""
    from ..ensemble.paths import InputFileError, check_count, check_index, check_output
    from ..ensemble.paths import check_result, check_source, check_trajectory, clipped

    from ..engine.faults import SimulationError
    from ..engine.options import resolve_device

    dev = a.device
    if not (dev in ("auto", "cpu", "cuda") or (dev.startswith("cuda:") and dev[5:].isdigit())):
        raise InputFileError(f"--device {clipped(dev)}: expected auto, cpu, cuda or cuda:N")
    src = a.source
    kind = "config" if src is None else check_source(src, "SOURCE")
    if kind != "trajectory" and a.frame != -1:  # ignored silently before (a review found it)
        raise InputFileError(f"--frame {a.frame}: applies to a GSD SOURCE (a result or config is recomputed; "
                             "--cycles sets its time)")
    if kind == "trajectory":
        if a.movie:
            raise InputFileError("--movie: expected a result file or config as SOURCE (a GSD file holds frames a "
                                 "cycle or more apart)")
        check_index("--frame", a.frame, check_trajectory(src), f"{clipped(src)} (frames)", negative=True)
    elif kind == "result":
        check_index("--point", a.point, check_result(src), f"{clipped(src)} (sweep points)")
    if a.movie:
        check_count("--movie-cycles", a.movie_cycles, 1, MAX_MOVIE_FRAMES, "tray cycles in the GIF")
        check_count("--frames-per-cycle", a.frames_per_cycle, 1, MAX_MOVIE_FRAMES // a.movie_cycles,
                    f"at most {MAX_MOVIE_FRAMES} frames in all: every frame is held in memory")
        check_count("--fps", a.fps, 1, MAX_FPS, "a GIF stores frame delays in 1/100 s")
    ext = ".gif" if a.movie else ".png"
    if a.out is not None:  # an empty --out is refused by check_output, not replaced by the default
        out = Path(a.out) if a.out.strip() else a.out
    elif kind == "trajectory":
        out = Path(src).with_suffix(".png")  # its name already says which point and realisation
    elif src:
        out = Path(src).with_name(f"{Path(src).stem}.p{a.point:04d}.r{a.realisation:06d}{ext}")
    else:
        out = Path("snapshot.png" if not a.movie else "movie.gif")
    check_output(out, ext[1:], protect=[src] if src else [])
    if kind != "trajectory":  # the device last: Warp's start (and its warnings) only for a valid call
        try:
            resolve_device(dev)
        except SimulationError as e:  # "run.device = 'cuda:3': this machine has 0 CUDA device(s)"
            raise InputFileError(f"--device {dev}: {str(e).split(': ', 1)[-1]}") from None
    return out, kind


def check_realisation_and_cycles(cfg, a) -> None:
    """Raise :class:`~warpgran.ensemble.paths.InputFileError` unless ``a.realisation`` is one of
    ``cfg``'s realisations and ``a.cycles`` (None: the run's own) keeps the step count within
    :data:`~warpgran.config.limits.STEPS_MAX` (where time and step stay exact in float64)."""
    from ..config.limits import STEPS_MAX
    from ..ensemble.paths import check_count, check_index

    check_index("--realisation", a.realisation, cfg.run.realisations, "the point (run.realisations)")
    if a.cycles is not None:
        check_count("--cycles", a.cycles, 0, STEPS_MAX // cfg.steps_per_cycle, "at most 2^53 time steps")


def simulate(cfg, realisation: int = 0, cycles: int | None = None, device: str | None = None):
    """A one-realisation :class:`~warpgran.simulation.Simulation` of ``cfg`` advanced by ``cycles``
    tray cycles (default: the run's transient and measured cycles, i.e. its final state)."""
    from ..engine.simulation import Simulation

    sim = Simulation(cfg, realisations=[realisation], device=device)
    n = cfg.run.transient_cycles + cfg.run.cycles if cycles is None else int(cycles)
    if n:
        sim.run(cycles=n)
    return sim


def draw(ax, pic: Picture):
    """Discs of ``pic`` on ``ax`` to scale, with their periodic copies across the box edges."""
    from matplotlib.collections import EllipseCollection

    L = pic.L
    r = pic.diameter / 2
    for intr, face, edge in ((False, GRAIN_COLOUR, GRAIN_EDGE), (True, INTRUDER_COLOUR, INTRUDER_EDGE)):
        sel = pic.intruder == intr
        xs, ds = [], []
        for sx in (-1, 0, 1):
            for sy in (-1, 0, 1):
                shifted = pic.x[sel] + L * np.array([sx, sy])
                keep = np.all((shifted + r[sel, None] > 0) & (shifted - r[sel, None] < L), axis=1)
                xs.append(shifted[keep])
                ds.append(pic.diameter[sel][keep])
        xy, d = np.concatenate(xs), np.concatenate(ds)
        ax.add_collection(EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=xy,
                                            offset_transform=ax.transData, facecolors=face, edgecolors=edge,
                                            linewidths=0.4, label="intruder" if intr else "grain"))
    ax.set_xlim(0, L)
    ax.set_ylim(0, L)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$x$ [$\sigma_g$] (shaking axis)")
    ax.set_ylabel(r"$y$ [$\sigma_g$]")
    ax.set_title(pic.title(), fontsize=9)


def figure(pic: Picture, size: float = 6.0):
    """A :class:`matplotlib.figure.Figure` of one picture."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size, size), layout="constrained")
    draw(fig.add_subplot(), pic)
    return fig


def save_png(pic: Picture, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Write ``pic`` as a PNG (atomically); returns the path."""
    from ..ensemble.output_files import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        figure(pic).savefig(tmp, dpi=dpi, format="png", metadata={"Software": f"warpgran {__version__}"})
    return path


def _gif_writer(fps: int):
    """matplotlib's PillowWriter whose GIF carries the comment ``warpgran <version>``, by which
    a later movie knows it may replace this file (:func:`warpgran.ensemble.paths.is_warpgran_gif`)."""
    from matplotlib.animation import PillowWriter

    class Writer(PillowWriter):
        def finish(self):
            self._frames[0].save(self.outfile, save_all=True, append_images=self._frames[1:],
                                 duration=int(1000 / self.fps), loop=0, comment=f"warpgran {__version__}".encode())

    return Writer(fps=fps)


def save_gif(path: str | os.PathLike, fig, frames: int, draw_frame, fps: int = 8, dpi: int = 80) -> Path:
    """A GIF of ``frames`` frames of ``fig``: ``draw_frame(i)`` redraws the figure for frame ``i``
    before it is grabbed. Written under a temporary name beside ``path`` and renamed, so a failed
    movie leaves no file. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = _gif_writer(fps)
    # Pillow picks the format from the name's suffix: the temporary file keeps ".gif"
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.gif")
    try:
        with writer.saving(fig, str(tmp), dpi):
            for i in range(frames):
                draw_frame(i)
                writer.grab_frame()
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def save_movie(sim, path: str | os.PathLike, cycles: int = 2, frames_per_cycle: int = 16, fps: int = 8,
               dpi: int = 80, label: str | None = None) -> Path:
    """A GIF of ``sim``'s slot 0 over ``cycles`` more tray cycles, ``frames_per_cycle`` frames a
    cycle (evenly spaced in time, to the nearest step) plus the first, via matplotlib's
    PillowWriter (:func:`save_gif`). Advances ``sim``. Returns the path."""
    stops = [round(k * sim.spc / frames_per_cycle) for k in range(cycles * frames_per_cycle + 1)]
    fig = figure(picture_of(sim, 0, label), size=5.0)
    ax = fig.axes[0]
    done = 0

    def draw_frame(i):
        nonlocal done
        if stops[i] > done:
            sim.run(steps=stops[i] - done)
            done = stops[i]
        ax.clear()
        draw(ax, picture_of(sim, 0, label))

    return save_gif(path, fig, len(stops), draw_frame, fps, dpi)
