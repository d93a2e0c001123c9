"""The initial state's relaxation, beside the scene that builds it: the lattice melted, overlaps
quenched, jammed packings grown back, until every realisation's largest overlap is tolerable.

:func:`relax` runs on a :class:`warpgran.simulation.Simulation`'s device state through its
chunked steps ("anneal" and "quench" modes of the step kernel); ``Simulation.relax`` calls it.
It is a module of its own because it is a protocol over the engine, not part of the engine's
state or stepping.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import warp as wp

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
    g_relax = 2.0 * np.sqrt(cfg.contact.k * sim.mass)
    sim._relax_consts = wp.array(sim._consts(g_relax, np.zeros_like(sim.tray), sim.mass).astype(sim._np_scalar),
                                  dtype=sim._vec4, device=sim.device)
    tol = cfg.scene.overlap_tolerance
    S = sim.rebuild_every
    quench = max(1, int(round(0.5 / cfg.run.dt / S)))
    max_steps = int(cfg.scene.relax_time / cfg.run.dt)
    radius_full = (0.5 * sim.diameter).astype(sim._np_scalar)
    is_grain = (sim.tray > 0).reshape(sim.R, sim.n)
    frozen = np.zeros(sim.R, dtype=np.int32)
    sim.frozen.zero_()
    done = 0
    grow_chunks = max(1, int(round(1.0 / cfg.run.dt / S)))
    lam0 = min(1.0, math.sqrt(0.75 / cfg.grains.phi))
    rounds = 0
    if cfg.scene.melt_time > 0 and cfg.scene.melt_phi < cfg.grains.phi:
        # melt the lattice at a fluid packing, then grow back: the orientation is forgotten
        lam_m = math.sqrt(cfg.scene.melt_phi / cfg.grains.phi)
        melt_chunks = max(1, int(round(cfg.scene.melt_time / cfg.run.dt / S)))
        sim.radius.assign((radius_full * np.where(is_grain, lam_m, 1.0).ravel()).astype(sim._np_scalar))
        for _ in range(melt_chunks):
            sim._chunk(S, "anneal")
        for c in range(grow_chunks):
            lam = lam_m + (1.0 - lam_m) * (c + 1) / grow_chunks
            sim.radius.assign((radius_full * np.where(is_grain, lam, 1.0).ravel()).astype(sim._np_scalar))
            sim._chunk(S, "anneal")
        sim.v.zero_()
        # the melt does not count against scene.relax_time: it took 3 of its 4 default tau,
        # which left a jammed dense packing (phi = 0.85) no time for a retry
    while True:
        if rounds:  # growth from lam0 to 1 for the realisations still jammed
            for c in range(grow_chunks):
                lam = lam0 + (1.0 - lam0) * (c + 1) / grow_chunks
                scale = np.where(is_grain & (frozen[:, None] == 0), lam, 1.0).ravel()
                sim.radius.assign((radius_full * scale).astype(sim._np_scalar))
                sim._chunk(S, "anneal")
            done += grow_chunks * S
            grow_chunks *= 2
            sim.v.zero_()
        for _ in range(quench - 1):
            sim._chunk(S, "quench")
        sim.overlap_max.zero_()
        sim._chunk(S, "quench")
        worst_slots = sim.overlap_max.numpy().astype(np.float64)
        sim._check_status()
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
