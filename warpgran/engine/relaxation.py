"""The initial state's relaxation, beside the scene that builds it: the lattice melted, overlaps
quenched, jammed packings grown back, until every realisation's largest overlap is tolerable.

:func:`relax` runs on a :class:`warpgran.engine.simulation.Simulation`'s device state through its
public chunks (``relax_chunk`` in the "anneal" and "quench" modes of the step kernel,
``set_quench_drag``, ``check_status``); ``Simulation.relax`` calls it.
It is a module of its own because it is a protocol over the engine, not part of the engine's
state or stepping.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .faults import SimulationError

log = logging.getLogger("warpgran.simulation")


def relax(sim) -> None:
    """Melt the starting lattice, then remove overlaps: an overdamped quench and, where that jams, growth.

    Melt (``scene.melt_time > 0`` and ``grains.phi > scene.melt_phi``): the grains shrink to the
    packing fraction ``melt_phi``, are annealed (the model's drag and noise, no tray) for
    ``melt_time``, and grow back to full size over 1 tau while annealing, so that no
    realisation keeps the lattice's orientation.
    Quench: each particle gets the drag 2 sqrt(k m_i) (a critically damped contact) to the lab
    frame, no noise, no tray, for 0.5 tau; then the largest overlap of each realisation is
    measured over one chunk, and a realisation below ``scene.overlap_tolerance`` is frozen
    there (so its initial state does not depend on the rest of the batch). Dense packings
    (phi >~ 0.8) jam in the quench: their grains shrink to the packing fraction 0.75, are
    annealed (the model's own drag and noise, no tray) while they grow back to full size
    over a growth time (1 tau, doubled at every retry), and are quenched and measured again,
    until ``scene.relax_time`` has passed after the melt (then :class:`SimulationError`). Inclusions are held
    in place throughout and keep their size. The clock restarts at 0 and velocities at zero
    afterwards; the anneal's noise uses its own counter stream.
    """
    cfg = sim.cfg
    sim.set_quench_drag(2.0 * np.sqrt(cfg.contact.k * sim.mass))
    tol = cfg.scene.overlap_tolerance
    S = sim.rebuild_every
    quench = max(1, int(round(0.5 / cfg.run.dt / S)))
    max_steps = int(cfg.scene.relax_time / cfg.run.dt)
    frozen = np.zeros(sim.R, dtype=np.int32)
    sim.frozen.zero_()
    done = 0
    grow_chunks = max(1, int(round(1.0 / cfg.run.dt / S)))
    lam0 = min(1.0, math.sqrt(0.75 / cfg.grains.phi))
    rounds = 0
    if cfg.scene.melt_time > 0 and cfg.scene.melt_phi < cfg.grains.phi:
        _melt(sim, grow_chunks)
        # the melt does not count against scene.relax_time: it took 3 of its 4 default tau,
        # which left a jammed dense packing (phi = 0.85) no time for a retry
    while True:
        if rounds:  # growth from lam0 to 1 for the realisations still jammed
            _grow(sim, lam0, 1.0, grow_chunks, frozen == 0)
            done += grow_chunks * S
            grow_chunks *= 2
            sim.v.zero_()
        worst_slots = _quench(sim, quench)
        frozen[worst_slots < tol] = 1
        sim.frozen.assign(frozen)
        done += quench * S
        rounds += 1
        if frozen.all():
            break
        if done + grow_chunks * S > max_steps:
            g = int(np.argmax(np.where(frozen, -np.inf, worst_slots)))
            raise SimulationError(
                f"realisation {int(sim.indices[g])}: initial packing still overlaps by "
                f"delta = {worst_slots[g]:.3g} after scene.relax_time = {cfg.scene.relax_time} "
                f"(scene.overlap_tolerance = {tol}); lower grains.phi or raise scene.relax_time")
    sim.v.zero_()
    sim.clock.zero_()
    sim.image.zero_()
    sim.frozen.zero_()
    log.debug("relaxed in %d steps (%d rounds), largest overlap %.3g", done, rounds, float(worst_slots.max()))


def _scale_grains(sim, lam: float, which: np.ndarray | None = None) -> None:
    # grain radii times lam (of the realisations `which`, default all), inclusions at full size;
    # the full radii are rounded to the kernels' precision first, as the device holds them
    radius_full = (0.5 * sim.diameter).astype(sim.np_scalar)
    is_grain = (sim.tray > 0).reshape(sim.R, sim.n)
    if which is not None:
        is_grain = is_grain & which[:, None]
    sim.radius.assign((radius_full * np.where(is_grain, lam, 1.0).ravel()).astype(sim.np_scalar))


def _grow(sim, lam_start: float, lam_end: float, chunks: int, which: np.ndarray | None = None) -> None:
    # annealed chunks while the grains grow linearly from lam_start (exclusive) to lam_end
    for c in range(chunks):
        _scale_grains(sim, lam_start + (lam_end - lam_start) * (c + 1) / chunks, which)
        sim.relax_chunk("anneal")


def _melt(sim, grow_chunks: int) -> None:
    # the lattice melted at a fluid packing, then grown back: the orientation is forgotten
    cfg = sim.cfg
    lam_m = math.sqrt(cfg.scene.melt_phi / cfg.grains.phi)
    melt_chunks = max(1, int(round(cfg.scene.melt_time / cfg.run.dt / sim.rebuild_every)))
    _scale_grains(sim, lam_m)
    for _ in range(melt_chunks):
        sim.relax_chunk("anneal")
    _grow(sim, lam_m, 1.0, grow_chunks)
    sim.v.zero_()


def _quench(sim, chunks: int) -> np.ndarray:
    # `chunks` quenched chunks, the last measuring each realisation's largest overlap (R,)
    for _ in range(chunks - 1):
        sim.relax_chunk("quench")
    sim.overlap_max.zero_()
    sim.relax_chunk("quench")
    worst_slots = sim.overlap_max.numpy().astype(np.float64)
    sim.check_status()
    return worst_slots
