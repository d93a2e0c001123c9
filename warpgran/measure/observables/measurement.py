"""The measurement protocol of a batch: which accumulators a config needs, and the run.

Relax, ``run.transient_cycles`` unmeasured, ``run.cycles`` measured, with checkpointable state.
"""


import numpy as np

from ...config.loading import Config
from ...engine.simulation import Simulation
from .bed import BedEnergies, BondOrder
from .intruders import IntruderFrames
from .jumps import Jumps
from .landscape import PairLandscape
from .pair_forces import PairForces
from .profiles import Profiles


def enabled_accumulators(cfg: Config) -> list[type]:
    """The accumulator classes a config needs (only these are compiled and launched).

    Always :class:`BedEnergies`; :class:`PairForces` for fixed pairs and single inclusions;
    :class:`PairLandscape` for free pairs; :class:`Profiles` where ``measure.profiles`` is
    ``on``, or ``auto`` with fixed/single inclusions; :class:`Jumps` where ``measure.jumps`` is
    ``on``, or ``auto`` in a bed (no inclusions); :class:`BondOrder` where ``measure.order`` is ``on``.
    """
    mode = cfg.inclusions.mode
    acc: list[type] = [BedEnergies]
    if mode in ("fixed", "single"):
        acc.append(PairForces)
    if mode == "free":
        acc.append(PairLandscape)
    if mode == "mixture":
        acc.append(IntruderFrames)
    m = cfg.measure
    if m.profiles == "on" or (m.profiles == "auto" and mode in ("fixed", "single")):
        acc.append(Profiles)
    if m.jumps == "on" or (m.jumps == "auto" and mode == "none"):
        acc.append(Jumps)
    if m.order == "on":
        acc.append(BondOrder)
    return acc


class Measurement:
    """One batch through the protocol: relax, ``run.transient_cycles``, ``run.cycles`` measured.

    Parameters: ``cfg`` (validated config), ``indices`` (global realisation indices of the batch),
    ``device`` (default ``cfg.run.device``), ``slot_configs`` (optional config per realisation,
    for a batch of several points of one condition: see :class:`~warpgran.simulation.Simulation`;
    every accumulator reads only ``cfg``'s keys, which such a batch shares), ``options``
    (:class:`~warpgran.simulation.EngineOptions`).

    Use ``advance(k)`` to run k more cycles (it stops at the end of the protocol), ``finished``,
    ``results()`` (dict of host arrays, reductions in :data:`REDUCTIONS`), and
    ``state_dict()`` / ``load_state_dict()`` to checkpoint and resume exactly.
    """

    def __init__(self, cfg: Config, indices, device: str | None = None, slot_configs=None, options=None):
        self.cfg = cfg
        self.sim = Simulation(cfg, realisations=indices, device=device, slot_configs=slot_configs, options=options)
        self.accumulators = [cls(self.sim) for cls in enabled_accumulators(cfg)]
        self.sim.observers.extend(self.accumulators)
        self.total_cycles = cfg.run.transient_cycles + cfg.run.cycles

    @property
    def cycles_done(self) -> int:
        return self.sim.step // self.sim.spc

    @property
    def finished(self) -> bool:
        return self.cycles_done >= self.total_cycles

    def advance(self, cycles: int | None = None) -> "Measurement":
        """Run ``cycles`` more tray cycles (default: to the end of the protocol)."""
        left = self.total_cycles - self.cycles_done
        k = left if cycles is None else min(int(cycles), left)
        if k > 0:
            self.sim.run(cycles=k)
        return self

    def results(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for a in self.accumulators:
            out.update(a.results())
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        s = {"sim/" + k: v for k, v in self.sim.state_dict().items()}
        for a in self.accumulators:
            s.update({"acc/" + k: v for k, v in a.state_dict().items()})
        return s

    def load_state_dict(self, s: dict[str, np.ndarray]):
        self.sim.load_state_dict({k[4:]: v for k, v in s.items() if k.startswith("sim/")})
        acc = {k[4:]: v for k, v in s.items() if k.startswith("acc/")}
        for a in self.accumulators:
            a.load_state_dict(acc)
