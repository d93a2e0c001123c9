"""On-device accumulators and the measurement protocol of a batch.

An accumulator is an object with ``launch_step(sim)`` / ``launch_chunk(sim)`` (see
:meth:`warpgran.simulation.Simulation.run`), device arrays that it sums into (float64), and
``results()`` returning host arrays. Each result has a *reduction*:

* ``"stack"``: one row per realisation (leading axis R, in the batch's realisation order). The
  ensemble concatenates rows in realisation order, so means and errors across realisations do
  not depend on how realisations were spread over ranks and batches.
* ``"sum"``: int64 counts (histograms), summed over realisations in any order.

Accumulators gate themselves on the device clock: nothing is summed during the transient
(``step < transient_cycles * steps_per_cycle``).

:class:`Measurement` runs the protocol: build the batch, relax, run ``run.transient_cycles``, then
``run.cycles`` measured cycles, with checkpointable state.
"""


import functools

import numpy as np
import warp as wp

from .config import Config
from .simulation import Simulation
from .space import minimum_image

# ---------------------------------------------------------------- fixed-pair forces

#: columns of PairForces' per-realisation sums
PAIR_COLUMNS = ("count", "Fa_x", "Fa_y", "Fb_x", "Fb_y", "F_r", "F_t", "F_r2", "F_t2")
#: columns of PairForces' per-block sums
PAIR_BLOCK_COLUMNS = ("count", "F_r", "F_t")


@functools.lru_cache(maxsize=None)
def _pair_force_kernel(scalar, n_incl: int):
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class PairParams:
        start: wp.int64  # first measured step
        every: wp.int64  # sample every this many steps
        steps_per_block: wp.int64
        blocks: int
        n: int
        L: scalar

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_pair_forces(
        p: PairParams,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        f_incl: wp.array(dtype=vec2),
        # outputs
        acc: wp.array2d(dtype=wp.float64),
        blk: wp.array3d(dtype=wp.float64),
    ):
        g = wp.tid()
        step = clock[0]
        if step < p.start:
            return
        m = step - p.start
        if m % p.every != wp.int64(0):
            return
        fa = f_incl[g * n_incl]
        fax = wp.float64(fa[0])
        fay = wp.float64(fa[1])
        fbx = wp.float64(0.0)
        fby = wp.float64(0.0)
        fr = wp.float64(0.0)
        ft = wp.float64(0.0)
        if wp.static(n_incl == 2):
            fb = f_incl[g * n_incl + 1]
            fbx = wp.float64(fb[0])
            fby = wp.float64(fb[1])
            xa = x[g * p.n]
            xb = x[g * p.n + 1]
            # rhat = (X_b - X_a)/|X_b - X_a|, that = rhat rotated by +pi/2 (MODEL.md)
            r = minimum_image(vec2(xb[0] - xa[0], xb[1] - xa[1]), p.L)
            rx = wp.float64(r[0])
            ry = wp.float64(r[1])
            rn = wp.sqrt(rx * rx + ry * ry)
            rx = rx / rn
            ry = ry / rn
            dfx = fbx - fax
            dfy = fby - fay
            fr = wp.float64(0.5) * (dfx * rx + dfy * ry)
            ft = dfx * (-ry) + dfy * rx
        acc[g, 0] = acc[g, 0] + wp.float64(1.0)
        acc[g, 1] = acc[g, 1] + fax
        acc[g, 2] = acc[g, 2] + fay
        acc[g, 3] = acc[g, 3] + fbx
        acc[g, 4] = acc[g, 4] + fby
        acc[g, 5] = acc[g, 5] + fr
        acc[g, 6] = acc[g, 6] + ft
        acc[g, 7] = acc[g, 7] + fr * fr
        acc[g, 8] = acc[g, 8] + ft * ft
        b = wp.min(int(m / p.steps_per_block), p.blocks - 1)
        blk[g, b, 0] = blk[g, b, 0] + wp.float64(1.0)
        blk[g, b, 1] = blk[g, b, 1] + fr
        blk[g, b, 2] = blk[g, b, 2] + ft

    return PairParams, accumulate_pair_forces


class PairForces:
    """Grain contact forces on fixed inclusions: F_a, F_b, F_r, F_t (MODEL.md, Measurements 4).

    ``F_r = (F_b - F_a)/2 . rhat`` (negative = attraction), ``F_t = (F_b - F_a) . that``
    (negative = clockwise), ``rhat = (X_b - X_a)/|X_b - X_a|``. Per realisation: sums of every
    column of :data:`PAIR_COLUMNS` and per-block sums (``measure.blocks`` equal time blocks) for
    correlated error bars. Sampled every ``measure.force_every`` steps after the transient.
    Units: force [m0 sigma_g / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        self.n_incl = sim.n_incl
        P, self.kernel = _pair_force_kernel(sim.scalar, sim.n_incl)
        p = P()
        p.start = cfg.run.transient_cycles * sim.spc
        p.every = cfg.measure.force_every
        measured = max(cfg.run.cycles * sim.spc, 1)
        p.steps_per_block = max(1, -(-measured // cfg.measure.blocks))
        p.blocks = cfg.measure.blocks
        p.n = sim.n
        p.L = sim.scalar(cfg.box.L)
        self.p = p
        self.acc = wp.zeros((sim.R, len(PAIR_COLUMNS)), dtype=wp.float64, device=sim.device)
        self.blk = wp.zeros((sim.R, cfg.measure.blocks, len(PAIR_BLOCK_COLUMNS)), dtype=wp.float64, device=sim.device)

    def launch_step(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device,
                  inputs=[self.p, sim.clock, sim.x, sim.force_grains_on_incl], outputs=[self.acc, self.blk])

    def launch_chunk(self, sim: Simulation):
        pass

    def results(self) -> dict[str, np.ndarray]:
        return {"pair_forces": self.acc.numpy().copy(), "pair_force_blocks": self.blk.numpy().copy()}

    def state_dict(self):
        return self.results()

    def load_state_dict(self, s):
        self.acc.assign(s["pair_forces"])
        self.blk.assign(s["pair_force_blocks"])


# ---------------------------------------------------------------- bed kinetic energies

#: columns of BedEnergies' per-realisation sums
BED_COLUMNS = ("count", "e_k", "t_k", "e_k2", "t_k2")


@functools.lru_cache(maxsize=None)
def _bed_energy_kernel(scalar, n_incl: int):
    vec2 = wp.types.vector(2, scalar)

    @wp.struct
    class BedParams:
        start: wp.int64
        every: wp.int64  # steps between samples (a multiple of the rebuild interval)
        n: int
        series_every: wp.int64  # steps between time-series points
        series_len: int

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_bed_energies(
        p: BedParams,
        clock: wp.array(dtype=wp.int64),
        v: wp.array(dtype=vec2),
        mass: wp.array(dtype=wp.float64),
        # outputs
        acc: wp.array2d(dtype=wp.float64),
        series: wp.array3d(dtype=wp.float64),
    ):
        g = wp.tid()
        step = clock[0]
        # one thread per realisation sums its grains in a fixed order: deterministic, no atomics
        sm = wp.float64(0.0)
        smv2 = wp.float64(0.0)
        px = wp.float64(0.0)
        py = wp.float64(0.0)
        for j in range(n_incl, p.n):
            i = g * p.n + j
            mj = mass[i]
            vj = v[i]
            vx = wp.float64(vj[0])
            vy = wp.float64(vj[1])
            sm += mj
            smv2 += mj * (vx * vx + vy * vy)
            px += mj * vx
            py += mj * vy
        N = wp.float64(p.n - n_incl)
        ek = wp.float64(0.5) * smv2 / N
        # sum m |v - V_cm|^2 = sum m v^2 - |P|^2 / M
        tk = wp.float64(0.5) * (smv2 - (px * px + py * py) / sm) / N
        # coarse time series over the whole run (transient included) for transient checks
        if step % p.series_every == wp.int64(0):
            k = int(step / p.series_every)
            if k < p.series_len:
                series[g, k, 0] = wp.float64(step)
                series[g, k, 1] = ek
                series[g, k, 2] = tk
        if step < p.start:
            return
        if (step - p.start) % p.every != wp.int64(0):
            return
        acc[g, 0] = acc[g, 0] + wp.float64(1.0)
        acc[g, 1] = acc[g, 1] + ek
        acc[g, 2] = acc[g, 2] + tk
        acc[g, 3] = acc[g, 3] + ek * ek
        acc[g, 4] = acc[g, 4] + tk * tk

    return BedParams, accumulate_bed_energies


class BedEnergies:
    """Grain kinetic energies e_k = (1/N) sum m|v|^2/2 and t_k = (1/N) sum m|v - V_cm|^2/2.

    V_cm is the grains' centre-of-mass velocity; inclusions are excluded. Sampled at chunk ends
    (every ``rebuild_every`` steps, all tray phases alike) after the transient; per realisation
    sums of e_k, t_k and their squares, and a coarse time series (about 64 points per run,
    transient included). Units: [m0 sigma_g^2 / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _bed_energy_kernel(sim.scalar, sim.n_incl)
        p = P()
        p.start = cfg.run.transient_cycles * sim.spc
        p.every = sim.rebuild_every
        p.n = sim.n
        total = (cfg.run.transient_cycles + cfg.run.cycles) * sim.spc
        S = sim.rebuild_every
        p.series_every = max(S, (max(total // 64, 1) // S) * S)
        p.series_len = int(total // p.series_every) + 1
        self.p = p
        self.mass = wp.array(sim.mass, dtype=wp.float64, device=sim.device)
        self.acc = wp.zeros((sim.R, len(BED_COLUMNS)), dtype=wp.float64, device=sim.device)
        self.series = wp.zeros((sim.R, p.series_len, 3), dtype=wp.float64, device=sim.device)

    def launch_step(self, sim: Simulation):
        pass

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device,
                  inputs=[self.p, sim.clock, sim.v, self.mass], outputs=[self.acc, self.series])

    def results(self) -> dict[str, np.ndarray]:
        return {"bed_energies": self.acc.numpy().copy(), "bed_energy_series": self.series.numpy().copy()}

    def state_dict(self):
        return self.results()

    def load_state_dict(self, s):
        self.acc.assign(s["bed_energies"])
        self.series.assign(s["bed_energy_series"])


REDUCTIONS = {
    "pair_forces": "stack",
    "pair_force_blocks": "stack",
    "bed_energies": "stack",
    "bed_energy_series": "stack",
}


def enabled_accumulators(cfg: Config) -> list[type]:
    """The accumulator classes a config needs (only these are compiled and launched)."""
    acc: list[type] = [BedEnergies]
    if cfg.inclusions.mode in ("fixed", "single"):
        acc.append(PairForces)
    return acc


class Measurement:
    """One batch through the protocol: relax, ``run.transient_cycles``, ``run.cycles`` measured.

    Parameters: ``cfg`` (validated config), ``indices`` (global realisation indices of the batch),
    ``device`` (default ``cfg.run.device``).

    Use ``advance(k)`` to run k more cycles (it stops at the end of the protocol), ``finished``,
    ``results()`` (dict of host arrays, reductions in :data:`REDUCTIONS`), and
    ``state_dict()`` / ``load_state_dict()`` to checkpoint and resume exactly.
    """

    def __init__(self, cfg: Config, indices, device: str | None = None):
        self.cfg = cfg
        self.sim = Simulation(cfg, realisations=indices, device=device)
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
