"""The engine's faults: the kernels' status word and the Verlet lists' overflow flags decoded into
one line that names the realisation, the particle, the step and the likely cause (time step, soft
contacts, skin), and the error type.

The step kernel writes the first fault of a batch into a small status array
(:data:`warpgran.engine.simulation._STATUS_LEN` entries: code, slot, particle, step), a list's
builder its first overflow into the list's own flag
(:meth:`warpgran.engine.neighbors.NeighborList.overflowed`); :func:`fault_message` reads both
after each chunk, and :meth:`~warpgran.engine.simulation.Simulation.check_status` raises
:class:`SimulationError` with it.
"""

from __future__ import annotations

import math

from . import contact as _contact
from .neighbors import speed_bound


class SimulationError(RuntimeError):
    """The dynamics became unstable or an initial state could not be built; no result is valid."""


def _particle(sim, slot: int, particle: int) -> str:
    # realisation, sweep point (in a batch of several), batch slot and particle of a fault
    cfg, sc = sim.cfg, sim.slot_configs[slot]
    point = ("" if sc is cfg else
             f" of the point inclusions.d = {sc.inclusions.d}, inclusions.alpha = {sc.inclusions.alpha}")
    return (f"realisation {int(sim.indices[slot])}{point} (batch slot {slot}), particle {particle} "
            f"({'inclusion' if particle < sim.n_incl else 'grain'})")


def fault_message(sim) -> str | None:
    """The fault of :class:`~warpgran.engine.simulation.Simulation` ``sim`` since its state was
    set, in one line, or None (a host synchronisation). A list overflow comes first: it truncated
    a list, so every step after it, and any fault they record, lacks contacts."""
    cfg = sim.cfg
    for lst in sim.lists:
        over = lst.overflowed()
        if over:
            slot, particle, count = over
            return (f"neighbour list overflow: {count} neighbours of {_particle(sim, slot, particle)} exceed its "
                    f"{lst.capacity} rows; likely cause: a collapsed, overlapping state (an unstable "
                    f"run.dt = {cfg.run.dt}) or a very large neighbors.skin = {cfg.neighbors.skin}")
    st = sim.status.numpy()
    if st[0] == 0:
        return None
    code, slot, particle = int(st[0]), int(st[1]), int(st[2])
    step = int(st[4]) * 1_000_000_000 + int(st[3])
    where = f"{_particle(sim, slot, particle)}, step {step} (t = {step * cfg.run.dt:.6g})"
    at_intruder = particle < sim.n_incl
    dt_cause = soft_contact_cause(cfg, intruder=at_intruder) or (
                f"likely cause: run.dt = {cfg.run.dt} too large for contact.k = {cfg.contact.k} "
                f"(shortest contact time {cfg.contact_time_min:.4g} = {cfg.contact_time_min / cfg.run.dt:.0f} dt; "
                f"dense or stiff beds need dt <= t_c/40 or less, docs/reliability.md)"
                f"{intruder_collision_note(cfg) if at_intruder else ''}")
    if code == _contact.STATUS_OVERLAP:
        return (f"overlap above contact.max_overlap = {cfg.contact.max_overlap} of the contact distance at "
                f"{where}; {dt_cause}")
    if code == _contact.STATUS_NONFINITE:
        return f"non-finite velocity at {where}; {dt_cause}, or a non-finite state was set"
    if code == _contact.STATUS_SKIN:
        return (f"moved farther than neighbors.skin/2 = {0.5 * cfg.neighbors.skin} between neighbour-list "
                f"rebuilds at {where}; "
                f"likely cause: neighbors.rebuild_every = {sim.rebuild_every} too large for the speeds "
                f"reached (raise neighbors.skin or lower rebuild_every), or an unstable run.dt = {cfg.run.dt}")
    return f"unknown kernel status {code} at {where}"  # pragma: no cover


def _head_on(tray: float, thermal: float, mass: float, k: float) -> tuple[float, float]:
    # two particles of ``mass`` meeting at the bed's relative speed bound (tray + two opposite
    # 6-sigma thermal speeds + 1) and their undamped spring's largest overlap v sqrt(mu / k)
    v_rel = tray + 12.0 * thermal + 1.0
    return v_rel, v_rel * math.sqrt(0.5 * mass / k)


def _intruders_head_on(cfg) -> tuple[float, float]:
    # two moving intruders at the bed's relative speed bound (their thermal speed from the
    # larger noise strength): (v_rel, largest overlap / their contact distance, the diameter)
    inc = cfg.inclusions
    tray, _ = speed_bound(cfg)
    thermal_i = math.sqrt(max(cfg.noise.Lambda_x, cfg.noise.Lambda_y) / (inc.gamma * inc.mass)) if inc.gamma > 0 else 0.0
    v_rel, delta = _head_on(tray, thermal_i, inc.mass, cfg.contact.k)
    return v_rel, delta / inc.diameter


def intruder_collision_note(cfg) -> str:
    """Where an overlap at a moving intruder stays below :func:`soft_contact_cause`'s estimate
    and the time step is named: the estimate itself, as the other cause to rule out ("" for
    pinned or no intruders). The estimate is not a bound: a dense mixture's largest collisions
    exceeded it (phi = 0.75, f = 0.2, A0 = 1.5: above 0.35 where it gives 0.28,
    docs/segregation.md, "The f = 0.2 points"), and halving dt did not move them."""
    if cfg.inclusions.mode not in ("free", "mixture"):
        return ""
    v_rel, share = _intruders_head_on(cfg)
    return (f"; or an intruder collision: two intruders meeting at {v_rel:.3g} sigma_g/tau overlap by "
            f"{share:.3g} of their contact distance by the head-on estimate, which dense mixtures' "
            f"largest collisions have exceeded (then raise contact.max_overlap or contact.k; docs/segregation.md)")


def soft_contact_cause(cfg, intruder: bool = False) -> str | None:
    """The likely cause of an overlap where the contacts of ``cfg`` are too soft for its speeds,
    or None where the time step is to blame.

    Two of the smallest grains meeting head-on at a relative speed the bed reaches (the tray
    speed, against a grain held back, plus two opposite 6-sigma thermal speeds, plus 1: the
    rebuild policy's bound, :mod:`warpgran.engine.neighbors`) overlap beyond
    ``contact.max_overlap`` even when integrated exactly: delta = v_rel sqrt(mu / k) for the
    undamped spring, mu = m_min / 2. At the defaults delta = 0.13 against the bound 0.18.

    With ``intruder`` (the overlap is at an intruder) and intruders that move (a free pair or a
    mixture), the same for two intruders: a dense bed carries an intruder at up to the tray's
    speed against one held back (measured at phi = 0.75: intruders reach 10 sigma_g/tau,
    docs/segregation.md), plus two opposite 6-sigma thermal speeds of an intruder, plus 1,
    with mu = M / 2. At the defaults (A0 = 1.5, M = 50) delta = 0.28 of the intruders' contact
    distance against the bound 0.2: measured, the largest such overlap scales as k^-1/2 and not
    with dt, as a collision's does.
    """
    tray, thermal = speed_bound(cfg)
    inc = cfg.inclusions
    if intruder and inc.mode in ("free", "mixture"):
        v_rel, share = _intruders_head_on(cfg)
        if share > cfg.contact.max_overlap:
            return (f"likely cause: contact.k = {cfg.contact.k} too soft for the intruders' speeds (drive.A0 = "
                    f"{cfg.drive.A0}, inclusions.mass = {inc.mass}): two intruders meeting at {v_rel:.3g} sigma_g/tau "
                    f"overlap by {share:.3g} of their contact distance, beyond contact.max_overlap = "
                    f"{cfg.contact.max_overlap}; raise contact.k or contact.max_overlap (docs/segregation.md)")
    p = cfg.grains.polydispersity
    v_rel, delta = _head_on(tray, thermal, (1.0 - p) ** 3, cfg.contact.k)
    if delta <= cfg.contact.max_overlap * (1.0 - p):
        return None
    return (f"likely cause: contact.k = {cfg.contact.k} too soft for the grains' speeds (drive.A0 = "
            f"{cfg.drive.A0}, noise.Lambda_x = {cfg.noise.Lambda_x}): two of the smallest grains meeting at "
            f"{v_rel:.3g} sigma_g/tau overlap by {delta:.3g}, beyond contact.max_overlap = "
            f"{cfg.contact.max_overlap} of their contact distance; raise contact.k or lower the drive")
