"""The bed: grain kinetic energies e_k, t_k, and the hexatic order against time.

Both run a block of lanes per realisation at chunk ends (docs/observables.md).
"""

import functools

import warp as wp

from ..schema import BED_ENERGIES, BED_ENERGY_SERIES, BOND_ORDER_SERIES
from ...engine.simulation import Simulation
from ...engine.space import minimum_image
from .base import Accumulator, Schedule, bed_series, block_sum, due, field_every, sample_index, schedule


# ---------------------------------------------------------------- bed kinetic energies

@functools.lru_cache(maxsize=None)
def _bed_energy_kernel(scalar, n_incl: int):
    vec2 = wp.types.vector(2, scalar)

    @wp.struct
    class BedParams:
        when: Schedule  # the measured samples (every a multiple of the rebuild interval)
        series: Schedule  # the time-series points
        n: int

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
        g, lane = wp.tid()
        step = clock[0]
        # skip the sums below unless this step is a time-series point or a measured sample (the
        # clock is the same for the whole block, so the block returns or reduces together)
        in_series = due(p.series, step)
        sampled = due(p.when, step)
        if not (in_series or sampled):
            return
        # a block per realisation: each lane sums a strided share of the grains in a fixed order,
        # then block_sum over the lanes (on the CPU one lane, the plain sum in grain order)
        s = wp.vec4d()  # sum m, sum m v^2, P_x, P_y
        for j in range(n_incl + lane, p.n, wp.block_dim()):
            i = g * p.n + j
            mj = mass[i]
            vj = v[i]
            vx = wp.float64(vj[0])
            vy = wp.float64(vj[1])
            s = s + wp.vec4d(mj, mj * (vx * vx + vy * vy), mj * vx, mj * vy)
        tot = block_sum(s)
        if lane != 0:
            return
        sm = tot[0]
        smv2 = tot[1]
        px = tot[2]
        py = tot[3]
        # a scene of inclusions only (tests) has no grains: energies 0, not 0/0
        N = wp.max(wp.float64(p.n - n_incl), wp.float64(1.0))
        sm = wp.max(sm, wp.float64(1.0e-300))
        ek = wp.float64(0.5) * smv2 / N
        # sum m |v - V_cm|^2 = sum m v^2 - |P|^2 / M
        tk = wp.float64(0.5) * (smv2 - (px * px + py * py) / sm) / N
        # coarse time series over the whole run (transient included) for transient checks
        if in_series:
            k = sample_index(p.series, step)
            series[g, k, 0] = wp.float64(step)
            series[g, k, 1] = ek
            series[g, k, 2] = tk
        if not sampled:
            return
        acc[g, 0] = acc[g, 0] + wp.float64(1.0)
        acc[g, 1] = acc[g, 1] + ek
        acc[g, 2] = acc[g, 2] + tk
        acc[g, 3] = acc[g, 3] + ek * ek
        acc[g, 4] = acc[g, 4] + tk * tk

    return BedParams, accumulate_bed_energies


class BedEnergies(Accumulator):
    """Grain kinetic energies e_k = (1/N) sum m|v|^2/2 and t_k = (1/N) sum m|v - V_cm|^2/2.

    V_cm is the grains' centre-of-mass velocity; inclusions are excluded. Sampled at chunk ends
    (every ``measure.field_every`` steps, see :func:`field_every`; all tray phases alike) after the
    transient; results (records in :mod:`warpgran.measure.schema`): per realisation sums of e_k,
    t_k and their squares (``BED_ENERGIES``), and a coarse time series (about 64 points per run,
    transient included; ``BED_ENERGY_SERIES``). Units: [m0 sigma_g^2 / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _bed_energy_kernel(sim.scalar, sim.n_incl)
        p = P()
        every = field_every(cfg, sim.rebuild_every)
        p.when = schedule(cfg.run.transient_cycles * sim.spc, every)
        p.series, points = bed_series(cfg, every)
        p.n = sim.n
        self.p = p
        self.mass = wp.array(sim.mass, dtype=wp.float64, device=sim.device)
        self.acc = wp.zeros((sim.R, len(BED_ENERGIES.columns)), dtype=wp.float64, device=sim.device)
        self.series = wp.zeros((sim.R, points, len(BED_ENERGY_SERIES.columns)), dtype=wp.float64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.v, self.mass], outputs=[self.acc, self.series])

    def _results(self):
        return {BED_ENERGIES.name: self.acc, BED_ENERGY_SERIES.name: self.series}


# ---------------------------------------------------------------- bond-orientational order


@functools.lru_cache(maxsize=None)
def _bond_order_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class OrderParams:
        n: int
        L: scalar
        reach: scalar  # neighbours: r_jk < reach (sigma_j + sigma_k)/2
        series: Schedule  # the points of the bed-energy series

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_bond_order(
        p: OrderParams,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        radius: wp.array(dtype=scalar),
        # outputs
        series: wp.array3d(dtype=wp.float64),
    ):
        g, lane = wp.tid()
        step = clock[0]
        if not due(p.series, step):
            return
        # a block per realisation; each grain's neighbours by a scan of the realisation's grains
        # (about 1e3 per grain: 1e9 distance checks per sample at R = 1000, about 64 samples a
        # run; not yet timed on a GPU): no dependence on the simulation's lists, which are
        # complete only for contacts
        s = wp.vec3d()  # sum Re psi_6, sum Im psi_6, sum |psi_6| over grains with neighbours
        for j in range(n_incl + lane, p.n, wp.block_dim()):
            xj = x[g * p.n + j]
            rj = radius[g * p.n + j]
            c6 = wp.float64(0.0)
            s6 = wp.float64(0.0)
            nb = int(0)
            for k in range(n_incl, p.n):
                if k != j:
                    xk = x[g * p.n + k]
                    dx = minimum_image(wp.vector(xk[0] - xj[0], xk[1] - xj[1]), p.L)
                    cut = p.reach * (rj + radius[g * p.n + k])
                    if wp.dot(dx, dx) < cut * cut:
                        th = wp.float64(6.0) * wp.atan2(wp.float64(dx[1]), wp.float64(dx[0]))
                        c6 = c6 + wp.cos(th)
                        s6 = s6 + wp.sin(th)
                        nb += 1
            if nb > 0:
                c6 = c6 / wp.float64(nb)
                s6 = s6 / wp.float64(nb)
                s = s + wp.vec3d(c6, s6, wp.sqrt(c6 * c6 + s6 * s6))
        tot = block_sum(s)
        if lane != 0:
            return
        N = wp.max(wp.float64(p.n - n_incl), wp.float64(1.0))
        k = sample_index(p.series, step)
        series[g, k, 0] = wp.float64(step)
        series[g, k, 1] = wp.sqrt(tot[0] * tot[0] + tot[1] * tot[1]) / N
        series[g, k, 2] = tot[2] / N
        # the director: Psi_6 = |Psi_6| exp(6 i theta_6), so theta_6 is defined modulo 60 degrees
        series[g, k, 3] = wp.atan2(tot[1], tot[0]) / wp.float64(6.0)

    return OrderParams, accumulate_bond_order


#: neighbours of the bond-order parameter: centre distance below this times the contact distance
#: (about the first minimum of g(r) of the dense bed, 1.3 to 1.4 sigma_g; docs/observables.md)
ORDER_REACH = 1.3


class BondOrder(Accumulator):
    """Hexatic (bond-orientational) order of the grains against time, transient included.

    psi_6(j) = (1/n_j) sum_k exp(6 i theta_jk) over the grains k within ``ORDER_REACH`` times
    the contact distance (sigma_j + sigma_k)/2 of grain j (theta_jk the bond's angle to e_x).
    The series ``bond_order_series`` (R, S, 4; record ``schema.BOND_ORDER_SERIES``) holds (step,
    |Psi_6|, <|psi_6|>, theta_6) at the points of the bed-energy series (about 64 a run): the
    global order |Psi_6| = |(1/N) sum_j psi_6(j)| (1 on a perfect triangular lattice, ~N^-1/2
    without orientational order; the starting lattice's memory), the local one <|psi_6(j)|>
    (grains without neighbours count 0), both dimensionless, and the hexatic director
    theta_6 = arg(Psi_6) / 6 in radians, in (-pi/6, pi/6]: the angle of the bed's bond directions
    to the shaking axis e_x, modulo 60 degrees (meaningful where |Psi_6| is well above N^-1/2).
    Enabled by ``measure.order = "on"``; the slow observable docs/model.md asks for to choose
    ``run.transient_cycles`` (with t_k, ``validation/relaxation.py --column``).
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _bond_order_kernel(sim.scalar, sim.n_incl)
        p = P()
        p.n = sim.n
        p.L = sim.scalar(cfg.box.L)
        p.reach = sim.scalar(ORDER_REACH)
        p.series, points = bed_series(cfg, field_every(cfg, sim.rebuild_every))
        self.p = p
        self.series = wp.zeros((sim.R, points, len(BOND_ORDER_SERIES.columns)), dtype=wp.float64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.radius], outputs=[self.series])

    def _results(self):
        return {BOND_ORDER_SERIES.name: self.series}
