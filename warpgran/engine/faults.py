"""The engine's faults: the kernels' status word decoded into one line that names the realisation,
the particle, the step and the likely cause (time step, soft contacts, skin), and the error type.

The step kernel writes the first fault of a batch into a small status array
(:data:`warpgran.simulation._STATUS_LEN` entries: code, slot, particle, step); :func:`check_status`
reads it after each chunk and raises :class:`SimulationError`.
"""

from __future__ import annotations

import math

from . import contact as _contact
from .neighbors import speed_bound


class SimulationError(RuntimeError):
    """The dynamics became unstable or an initial state could not be built; no result is valid."""


def check_status(sim) -> None:
    st = sim.status.numpy()
    if st[0] == 0:
        return
    code, slot, particle = int(st[0]), int(st[1]), int(st[2])
    step = int(st[4]) * 1_000_000_000 + int(st[3])
    cfg = sim.cfg
    sc = sim.slot_configs[slot]
    point = ("" if sc is cfg else
             f" of the point inclusions.d = {sc.inclusions.d}, inclusions.alpha = {sc.inclusions.alpha}")
    where = (f"realisation {int(sim.indices[slot])}{point} (batch slot {slot}), particle {particle} "
             f"({'inclusion' if particle < sim.n_incl else 'grain'}), step {step} (t = {step * cfg.run.dt:.6g})")
    dt_cause = soft_contact_cause(sim) or (
                f"likely cause: run.dt = {cfg.run.dt} too large for contact.k = {cfg.contact.k} "
                f"(shortest contact time {cfg.contact_time_min:.4g} = {cfg.contact_time_min / cfg.run.dt:.0f} dt; "
                f"dense or stiff beds need dt <= t_c/40 or less, docs/reliability.md)")
    if code == _contact.STATUS_OVERLAP:
        msg = (f"overlap above contact.max_overlap = {cfg.contact.max_overlap} of the contact distance at "
               f"{where}; {dt_cause}")
    elif code == _contact.STATUS_NONFINITE:
        msg = f"non-finite velocity at {where}; {dt_cause}, or a non-finite state was set"
    elif code == _contact.STATUS_NEIGHBORS:
        msg = (f"neighbour list overflow: {int(st[3])} neighbours of {where.split(', step')[0]} exceed its "
               f"{sim.nbr.shape[0]} rows; likely cause: a collapsed, overlapping state (an unstable "
               f"run.dt = {cfg.run.dt}) or a very large neighbors.skin = {cfg.neighbors.skin}")
    elif code == _contact.STATUS_SKIN:
        msg = (f"moved farther than neighbors.skin/2 = {0.5 * cfg.neighbors.skin} between neighbour-list "
               f"rebuilds at {where}; "
               f"likely cause: neighbors.rebuild_every = {sim.rebuild_every} too large for the speeds "
               f"reached (raise neighbors.skin or lower rebuild_every), or an unstable run.dt = {cfg.run.dt}")
    else:  # pragma: no cover
        msg = f"unknown kernel status {code} at {where}"
    sim._failed = msg
    raise SimulationError(msg)

def soft_contact_cause(sim) -> str | None:
    # an overlap is the stiffness's fault, not the time step's, where two of the smallest
    # grains meeting head-on at a relative speed the bed reaches (the tray speed, against a
    # grain held back, plus two opposite 6-sigma thermal speeds, plus 1: the rebuild policy's
    # bound, warpgran.neighbors) overlap beyond contact.max_overlap even when integrated
    # exactly: delta = v_rel sqrt(mu / k) for the undamped spring, mu = m_min / 2. At the
    # defaults delta = 0.13 against the bound 0.18
    cfg = sim.cfg
    p = cfg.grains.polydispersity
    tray, thermal = speed_bound(cfg)
    v_rel = tray + 12.0 * thermal + 1.0
    delta = v_rel * math.sqrt(0.5 * (1.0 - p) ** 3 / cfg.contact.k)
    if delta <= cfg.contact.max_overlap * (1.0 - p):
        return None
    return (f"likely cause: contact.k = {cfg.contact.k} too soft for the grains' speeds (drive.A0 = "
            f"{cfg.drive.A0}, noise.Lambda_x = {cfg.noise.Lambda_x}): two of the smallest grains meeting at "
            f"{v_rel:.3g} sigma_g/tau overlap by {delta:.3g}, beyond contact.max_overlap = "
            f"{cfg.contact.max_overlap} of their contact distance; raise contact.k or lower the drive")
