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

# result layouts (columns, bins, reductions): one definition for the writer and the readers
from .schema import (BED_COLUMNS, JUMP_COLUMNS, MSD_COLUMNS, PAIR_BLOCK_COLUMNS, PAIR_COLUMNS,  # noqa: F401
                     PROFILE_COLUMNS, REDUCTIONS, jump_geometry, landscape_geometry, msd_lags, profile_geometry)
from .config import Config, ConfigError
from .simulation import Simulation
from .space import minimum_image



class Accumulator:
    """Base of the accumulators: device arrays named as their results, checkpointed as they are.

    Subclasses launch their kernels from ``launch_step`` / ``launch_chunk`` (no-ops here) and
    name their result arrays in ``_results`` (and any further checkpoint state in
    ``_extra_state``); ``results``, ``state_dict`` and ``load_state_dict`` follow from those.
    """

    def launch_step(self, sim: Simulation):
        pass

    def launch_chunk(self, sim: Simulation):
        pass

    def _results(self) -> dict[str, wp.array]:
        raise NotImplementedError

    def _extra_state(self) -> dict[str, wp.array]:
        return {}

    def results(self) -> dict[str, np.ndarray]:
        """Host copies of the result arrays (see :data:`REDUCTIONS` for how they combine)."""
        return {k: a.numpy().copy() for k, a in self._results().items()}

    def state_dict(self) -> dict[str, np.ndarray]:
        return {k: a.numpy().copy() for k, a in {**self._results(), **self._extra_state()}.items()}

    def load_state_dict(self, state: dict[str, np.ndarray]):
        for k, a in {**self._results(), **self._extra_state()}.items():
            a.assign(state[k])


# ---------------------------------------------------------------- fixed-pair forces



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
        chunk_steps: int,
        x: wp.array(dtype=vec3),
        f_incl: wp.array2d(dtype=vec2),
        # outputs
        acc: wp.array2d(dtype=wp.float64),
        blk: wp.array3d(dtype=wp.float64),
    ):
        g = wp.tid()
        # the chunk's steps in order, from the step kernel's ring (row step % rows); the
        # inclusions are fixed, so x at the chunk's end is their position at every step
        end = clock[0]
        rows = wp.int64(f_incl.shape[0])
        for s in range(chunk_steps):
            step = end - wp.int64(chunk_steps - s)
            if step < p.start:
                continue
            m = step - p.start
            if m % p.every != wp.int64(0):
                continue
            row = int(step % rows)
            fa = f_incl[row, g * n_incl]
            fax = wp.float64(fa[0])
            fay = wp.float64(fa[1])
            fbx = wp.float64(0.0)
            fby = wp.float64(0.0)
            fr = wp.float64(0.0)
            ft = wp.float64(0.0)
            if wp.static(n_incl == 2):
                fb = f_incl[row, g * n_incl + 1]
                fbx = wp.float64(fb[0])
                fby = wp.float64(fb[1])
                xa = x[g * p.n]
                xb = x[g * p.n + 1]
                # rhat = (X_b - X_a)/|X_b - X_a|, that = rhat rotated by +pi/2 (docs/model.md)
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


class PairForces(Accumulator):
    """Grain contact forces on fixed inclusions: F_a, F_b, F_r, F_t (docs/model.md, Measurements 4).

    ``F_r = (F_b - F_a)/2 . rhat`` (negative = attraction), ``F_t = (F_b - F_a) . that``
    (negative = clockwise), ``rhat = (X_b - X_a)/|X_b - X_a|``. Per realisation: sums of every
    column of :data:`PAIR_COLUMNS` and per-block sums (``measure.blocks`` equal time blocks) for
    correlated error bars. Sampled every ``measure.force_every`` steps after the transient; the
    step kernel keeps a chunk's forces in a ring that one launch per chunk reads, in step order.
    Units: force [m0 sigma_g / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        self.n_incl = sim.n_incl
        sim.keep_inclusion_force_history()  # every step's forces, read at each chunk's end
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

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device,
                  inputs=[self.p, sim.clock, sim.chunk_steps, sim.x, sim.force_grains_on_incl],
                  outputs=[self.acc, self.blk])

    def _results(self):
        return {"pair_forces": self.acc, "pair_force_blocks": self.blk}


# ---------------------------------------------------------------- bed kinetic energies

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
        g, lane = wp.tid()
        step = clock[0]
        # skip the sums below unless this step is a time-series point or a measured sample (the
        # clock is the same for the whole block, so the block returns or reduces together)
        in_series = step % p.series_every == wp.int64(0) and int(step / p.series_every) < p.series_len
        sampled = step >= p.start and (step - p.start) % p.every == wp.int64(0)
        if not (in_series or sampled):
            return
        # a block per realisation: each lane sums a strided share of the grains in a fixed order,
        # then a tree over the lanes (fixed for a given block size: deterministic, no atomics; on
        # the CPU one lane, the plain sum in grain order)
        s = wp.vec4d()  # sum m, sum m v^2, P_x, P_y
        for j in range(n_incl + lane, p.n, wp.block_dim()):
            i = g * p.n + j
            mj = mass[i]
            vj = v[i]
            vx = wp.float64(vj[0])
            vy = wp.float64(vj[1])
            s = s + wp.vec4d(mj, mj * (vx * vx + vy * vy), mj * vx, mj * vy)
        tot = wp.tile_sum(wp.tile(s, preserve_type=True))[0]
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


class BedEnergies(Accumulator):
    """Grain kinetic energies e_k = (1/N) sum m|v|^2/2 and t_k = (1/N) sum m|v - V_cm|^2/2.

    V_cm is the grains' centre-of-mass velocity; inclusions are excluded. Sampled at chunk ends
    (every ``measure.field_every`` steps, see :func:`field_every`; all tray phases alike) after the transient; per realisation
    sums of e_k, t_k and their squares, and a coarse time series (about 64 points per run,
    transient included). Units: [m0 sigma_g^2 / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _bed_energy_kernel(sim.scalar, sim.n_incl)
        p = P()
        p.start = cfg.run.transient_cycles * sim.spc
        p.every = field_every(cfg, sim.rebuild_every)
        p.n = sim.n
        total = (cfg.run.transient_cycles + cfg.run.cycles) * sim.spc
        p.series_every = bed_series_every(cfg, p.every)
        p.series_len = int(total // p.series_every) + 1
        self.p = p
        self.mass = wp.array(sim.mass, dtype=wp.float64, device=sim.device)
        self.acc = wp.zeros((sim.R, len(BED_COLUMNS)), dtype=wp.float64, device=sim.device)
        self.series = wp.zeros((sim.R, p.series_len, 3), dtype=wp.float64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.v, self.mass], outputs=[self.acc, self.series])

    def _results(self):
        return {"bed_energies": self.acc, "bed_energy_series": self.series}


def bed_series_every(cfg: Config, every: int) -> int:
    """Steps between points of the bed-energy time series: about 64 over the whole run
    (transient included), a multiple of the sampling interval ``every``."""
    total = (cfg.run.transient_cycles + cfg.run.cycles) * cfg.steps_per_cycle
    return max(every, (max(total // 64, 1) // every) * every)


# ---------------------------------------------------------------- bond-orientational order


@functools.lru_cache(maxsize=None)
def _bond_order_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class OrderParams:
        n: int
        L: scalar
        reach: scalar  # neighbours: r_jk < reach (sigma_j + sigma_k)/2
        series_every: wp.int64
        series_len: int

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
        if step % p.series_every != wp.int64(0) or int(step / p.series_every) >= p.series_len:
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
        tot = wp.tile_sum(wp.tile(s, preserve_type=True))[0]
        if lane != 0:
            return
        N = wp.max(wp.float64(p.n - n_incl), wp.float64(1.0))
        k = int(step / p.series_every)
        series[g, k, 0] = wp.float64(step)
        series[g, k, 1] = wp.sqrt(tot[0] * tot[0] + tot[1] * tot[1]) / N
        series[g, k, 2] = tot[2] / N

    return OrderParams, accumulate_bond_order


#: neighbours of the bond-order parameter: centre distance below this times the contact distance
#: (about the first minimum of g(r) of the dense bed, 1.3 to 1.4 sigma_g; docs/observables.md)
ORDER_REACH = 1.3


class BondOrder(Accumulator):
    """Hexatic (bond-orientational) order of the grains against time, transient included.

    psi_6(j) = (1/n_j) sum_k exp(6 i theta_jk) over the grains k within ``ORDER_REACH`` times
    the contact distance (sigma_j + sigma_k)/2 of grain j (theta_jk the bond's angle to e_x).
    The series ``bond_order_series`` (R, S, 3) holds (step, |Psi_6|, <|psi_6|>) at the points of
    the bed-energy series (about 64 a run): the global order |(1/N) sum_j psi_6(j)| (1 on a
    perfect triangular lattice, ~N^-1/2 without orientational order; the starting lattice's
    memory) and the local one <|psi_6(j)|> (grains without neighbours count 0). Dimensionless.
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
        total = (cfg.run.transient_cycles + cfg.run.cycles) * sim.spc
        p.series_every = bed_series_every(cfg, field_every(cfg, sim.rebuild_every))
        p.series_len = int(total // p.series_every) + 1
        self.p = p
        self.series = wp.zeros((sim.R, p.series_len, 3), dtype=wp.float64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.radius], outputs=[self.series])

    def _results(self):
        return {"bond_order_series": self.series}


# ---------------------------------------------------------------- once-per-cycle sampling


def field_every(cfg: Config, rebuild_every: int) -> int:
    """Steps between samples of the bed energies and the profiles (``measure.field_every``).

    0 (auto): the smallest multiple of the rebuild interval that divides the steps per cycle and
    gives at most 32 samples per cycle, so that every tray phase is sampled alike; where that
    leaves fewer than 8 samples per cycle (no divisor of the chunks per cycle between 8 and 32,
    e.g. a prime above 32), every chunk. Sampling at every chunk cost 3.5x at one realisation on
    an H100 when these kernels summed a realisation's grains in one thread (docs/benchmarks.md;
    they now use a block of :attr:`~warpgran.simulation.EngineOptions.reduce_lanes` lanes), and samples 0.04 tau apart are already
    correlated.
    """
    S, spc = rebuild_every, cfg.steps_per_cycle
    if cfg.measure.field_every:
        if cfg.measure.field_every % S:
            raise ConfigError(f"measure.field_every = {cfg.measure.field_every}: must be a multiple of the "
                             f"rebuild interval {S}")
        return cfg.measure.field_every
    for k in range(S, spc + 1, S):
        if spc % k == 0 and spc // k <= 32:
            # fewer than 8 phases a cycle would bias e_k (which follows the tray's phase): when
            # the chunks per cycle are a prime above 32 the only divisor left is the whole cycle,
            # always sampled at tray phase 0; sample every chunk then
            return k if spc // k >= 8 else S
    return S


def landscape_every(cfg: Config, rebuild_every: int) -> int:
    """Steps between free-pair landscape samples: ``measure.landscape_every``, 0 for once a cycle.

    A non-zero value must be a multiple of the rebuild interval (samples are taken at chunk ends)
    and divide the steps per cycle (every tray phase sampled alike); the samples are then at
    steps transient_end + k every, k = 1 .. cycles spc / every.
    """
    k, S, spc = cfg.measure.landscape_every, rebuild_every, cfg.steps_per_cycle
    if k and (k % S or spc % k):
        raise ConfigError(f"measure.landscape_every = {k}: must be a multiple of the rebuild interval {S} "
                          f"that divides the {spc} steps per cycle")
    return k


def sample_step(cfg: Config, rebuild_every: int) -> int:
    """Step within the cycle (0 <= s < steps_per_cycle) of once-per-cycle samples.

    Chunk kernels run only at chunk ends, every ``rebuild_every`` steps, so the sampled step is
    the chunk end nearest to ``measure.sample_phase * steps_per_cycle`` (modulo the cycle): the
    realised phase is ``sample_step / steps_per_cycle``, within ``rebuild_every / 2`` steps of
    the requested one.
    """
    spc = cfg.steps_per_cycle
    S = rebuild_every
    return int(round(cfg.measure.sample_phase * spc / S)) * S % spc


def cycle_window(cfg: Config, rebuild_every: int) -> tuple[int, int, int]:
    """(first, end, s): once-per-cycle samples at steps first, first + spc, ... < end.

    ``s`` is :func:`sample_step`; ``first`` is the first step = s (mod spc) after the transient
    (``transient_cycles * spc + s``, or one cycle later when s = 0: a measured cycle's end), and
    ``end = first + cycles * spc``, so there are exactly ``run.cycles`` samples, all chunk ends.
    """
    spc = cfg.steps_per_cycle
    s = sample_step(cfg, rebuild_every)
    first = cfg.run.transient_cycles * spc + (s if s > 0 else spc)
    return first, first + cfg.run.cycles * spc, s


# ---------------------------------------------------------------- free-pair landscape


@functools.lru_cache(maxsize=None)
def _landscape_kernel(scalar):
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class LandscapeParams:
        start: wp.int64
        end: wp.int64
        spc: wp.int64
        phase_step: wp.int64
        n: int
        L: scalar
        nb: int
        bin_xy: wp.float64
        n_r: int
        bin_r: wp.float64
        n_alpha: int
        every: wp.int64  # measure.landscape_every (0: once per cycle)
        first: wp.int64  # end of the transient
        last: wp.int64  # end of the measured cycles

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_landscape(
        p: LandscapeParams,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        # outputs
        hist: wp.array2d(dtype=wp.int64),
        polar: wp.array3d(dtype=wp.int64),
    ):
        g = wp.tid()
        step = clock[0]
        if p.every > wp.int64(0):
            # every `every` steps of the measured cycles (transient_end, transient_end + cycles spc]
            if step <= p.first or step > p.last:
                return
            if (step - p.first) % p.every != wp.int64(0):
                return
        else:
            # once per cycle, at the chunk end nearest the sample phase, inside the measured window
            if step < p.start or step >= p.end:
                return
            if step % p.spc != p.phase_step:
                return
        xa = x[g * p.n]
        xb = x[g * p.n + 1]
        # r = X_a - X_b, minimum image (docs/model.md, dimer geometry)
        r = minimum_image(vec2(xa[0] - xb[0], xa[1] - xb[1]), p.L)
        rx = wp.float64(r[0])
        ry = wp.float64(r[1])
        half = wp.float64(0.5) * wp.float64(p.L)
        ix = wp.clamp(int(wp.floor((rx + half) / p.bin_xy)), 0, p.nb - 1)
        iy = wp.clamp(int(wp.floor((ry + half) / p.bin_xy)), 0, p.nb - 1)
        # integer counts are order independent, so the shared histogram may use atomics
        wp.atomic_add(hist, ix, iy, wp.int64(1))
        rn = wp.sqrt(rx * rx + ry * ry)
        # radial bin n_r collects r >= L/2 (the corners of the minimum-image square), so the
        # polar histogram holds every sample and normalises itself
        ir = wp.min(int(wp.floor(rn / p.bin_r)), p.n_r)
        # fold r -> -r and y -> -y: alpha into [0, pi/2]
        a = wp.atan2(wp.abs(ry), wp.abs(rx))
        ia = wp.clamp(int(wp.floor(a / wp.float64(1.5707963267948966) * wp.float64(p.n_alpha))), 0, p.n_alpha - 1)
        polar[g, ir, ia] = polar[g, ir, ia] + wp.int64(1)

    return LandscapeParams, accumulate_landscape


class PairLandscape(Accumulator):
    """Free-pair histograms of r = X_a - X_b (docs/model.md, Measurements 1-3).

    Sampled once per tray cycle at step ``s`` of the cycle (see :func:`sample_step`) for the
    ``run.cycles`` measured cycles, or every ``measure.landscape_every`` steps of them
    (:func:`landscape_every`). Results:

    * ``pair_landscape`` (nb, nb) int64, reduction "sum": counts of (r_x, r_y) in bins of width
      ``L/nb`` on [-L/2, L/2]^2, index ``[i_x, i_y]`` (raw, unfolded).
    * ``pair_polar`` (R, n_r + 1, n_alpha) int64, reduction "stack": per realisation counts of
      (r, alpha) with r in bins of ``L/(2 n_r)`` on [0, L/2), the last radial bin holding every
      r >= L/2, and alpha folded into [0, pi/2] in ``measure.angle_bins`` bins; used for
      jackknife errors of P(d), P_<, P_> and T_eff.
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        if sim.n_incl != 2:
            raise ValueError("PairLandscape needs a pair of inclusions (inclusions.mode = free)")
        P, self.kernel = _landscape_kernel(sim.scalar)
        geo = landscape_geometry(cfg.box.L, cfg.measure.landscape_bin)
        start, end, s = cycle_window(cfg, sim.rebuild_every)
        p = P()
        p.start, p.end, p.spc, p.phase_step = start, end, sim.spc, s
        p.n = sim.n
        p.L = sim.scalar(cfg.box.L)
        p.nb = geo["nb"]
        p.bin_xy = geo["bin_xy"]
        p.n_r = geo["n_r"]
        p.bin_r = geo["bin_r"]
        p.n_alpha = cfg.measure.angle_bins
        p.every = landscape_every(cfg, sim.rebuild_every)
        p.first = cfg.run.transient_cycles * sim.spc
        p.last = p.first + cfg.run.cycles * sim.spc
        self.p = p
        self.hist = wp.zeros((geo["nb"], geo["nb"]), dtype=wp.int64, device=sim.device)
        self.polar = wp.zeros((sim.R, geo["n_r"] + 1, cfg.measure.angle_bins), dtype=wp.int64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device, inputs=[self.p, sim.clock, sim.x],
                  outputs=[self.hist, self.polar])

    def _results(self):
        return {"pair_landscape": self.hist, "pair_polar": self.polar}


# ---------------------------------------------------------------- strip profiles

@functools.lru_cache(maxsize=None)
def _profile_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)
    vec2 = wp.types.vector(2, scalar)

    @wp.struct
    class ProfileParams:
        start: wp.int64
        every: wp.int64
        n: int
        L: wp.float64
        ns: int
        nu: int
        cell: wp.float64
        ux: wp.float64  # axis direction without a pair (single inclusion, bed)
        uy: wp.float64

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_profile(
        p: ProfileParams,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec2),
        mass: wp.array(dtype=wp.float64),
        area: wp.array(dtype=wp.float64),
        cell_of: wp.array(dtype=wp.int32),
        # outputs
        acc: wp.array4d(dtype=wp.float64),
        samples: wp.array(dtype=wp.float64),
    ):
        g, lane = wp.tid()
        step = clock[0]
        # the gate is the same for the whole block (one clock): it returns or bins together
        if step < p.start:
            return
        if (step - p.start) % p.every != wp.int64(0):
            return
        base = g * p.n
        L = p.L
        lanes = wp.block_dim()
        # strip origin and axis: pair midpoint and rhat = (X_b - X_a)/|X_b - X_a|
        ox = wp.float64(0.5) * L
        oy = wp.float64(0.5) * L
        ex = p.ux
        ey = p.uy
        if wp.static(n_incl >= 1):
            xa = x[base]
            ox = wp.float64(xa[0])
            oy = wp.float64(xa[1])
        if wp.static(n_incl == 2):
            xb = x[base + 1]
            rx = wp.float64(xb[0]) - ox
            ry = wp.float64(xb[1]) - oy
            rx = rx - L * wp.round(rx / L)
            ry = ry - L * wp.round(ry / L)
            rn = wp.sqrt(rx * rx + ry * ry)
            ex = rx / rn
            ey = ry / rn
            ox = ox + wp.float64(0.5) * rx
            oy = oy + wp.float64(0.5) * ry
        # a block per realisation: each lane sums its strided share of the grains for V_cm (a
        # tree over lanes, see bed energies) and finds their cells (-1: outside the strip)
        s = wp.vec3d()
        half_s = wp.float64(0.5) * wp.float64(p.ns) * p.cell
        half_u = wp.float64(0.5) * wp.float64(p.nu) * p.cell
        for j in range(n_incl + lane, p.n, lanes):
            i = base + j
            mj = mass[i]
            vj = v[i]
            s = s + wp.vec3d(mj, mj * wp.float64(vj[0]), mj * wp.float64(vj[1]))
            xi = x[i]
            dx = wp.float64(xi[0]) - ox
            dy = wp.float64(xi[1]) - oy
            dx = dx - L * wp.round(dx / L)
            dy = dy - L * wp.round(dy / L)
            sa = dx * ex + dy * ey
            u = -dx * ey + dy * ex  # along that = rhat rotated by +pi/2
            a = int(wp.floor((sa + half_s) / p.cell))
            b = int(wp.floor((u + half_u) / p.cell))
            c = int(-1)
            if a >= 0 and a < p.ns and b >= 0 and b < p.nu:
                c = a * p.nu + b
            cell_of[i] = c
        # the tree is also the block's barrier: every cell_of of the realisation is written
        tot = wp.tile_sum(wp.tile(s, preserve_type=True))[0]
        sm = wp.max(tot[0], wp.float64(1.0e-300))  # no grains: nothing is binned below
        vcx = tot[1] / sm
        vcy = tot[2] / sm
        # cell c belongs to lane c mod lanes (a power of two), which adds its grains in index
        # order: the same float64 sums, in the same order, as one thread binning every grain
        for j in range(n_incl, p.n):
            i = base + j
            c = cell_of[i]
            if c >= 0 and (c & (lanes - 1)) == lane:
                a = c / p.nu
                b = c - a * p.nu
                vj = v[i]
                vx = wp.float64(vj[0])
                vy = wp.float64(vj[1])
                mj = mass[i]
                acc[g, a, b, 0] = acc[g, a, b, 0] + wp.float64(1.0)
                acc[g, a, b, 1] = acc[g, a, b, 1] + area[i]
                acc[g, a, b, 2] = acc[g, a, b, 2] + wp.float64(0.5) * mj * (vx * vx + vy * vy)
                acc[g, a, b, 3] = acc[g, a, b, 3] + wp.float64(0.5) * mj * ((vx - vcx) * (vx - vcx) + (vy - vcy) * (vy - vcy))
        if lane == 0:
            samples[g] = samples[g] + wp.float64(1.0)

    return ProfileParams, accumulate_profile


class Profiles(Accumulator):
    """Grain profiles in a strip along the inclusion axis (docs/model.md, Measurements 7).

    Strip of length L and width ``measure.profile_width`` centred on the axis: for a pair the
    midpoint of X_a, X_b and the direction rhat = (X_b - X_a)/|X_b - X_a|; for one inclusion
    its centre and the direction (cos alpha, sin alpha) of ``inclusions.alpha``; without
    inclusions the box centre and e_x. Coordinates s = (x - origin).rhat (along), u = (x - origin).that
    (across), minimum image; cells of ``L/ns`` in both (see :func:`profile_geometry`). A grain is
    binned by its centre. Near the strip ends (|s| -> L/2) a cell may lie partly outside the
    minimum-image square for oblique axes and is then under-sampled.

    Sampled every ``measure.field_every`` steps (:func:`field_every`; all tray phases) after the transient.
    Results, reduction "stack": ``profile`` (R, ns, nu, 4) float64 sums over samples of
    :data:`PROFILE_COLUMNS` per cell: number of grains, grain area pi sigma^2/4 [sigma_g^2],
    m|v|^2/2 and m|v - V_cm|^2/2 [m0 sigma_g^2/tau^2] (V_cm the grains' centre-of-mass velocity
    at that sample); ``profile_samples`` (R,) the number of samples.
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _profile_kernel(sim.scalar, sim.n_incl)
        geo = profile_geometry(cfg.box.L, cfg.measure.profile_cell, cfg.measure.profile_width)
        p = P()
        p.start = cfg.run.transient_cycles * sim.spc
        p.every = field_every(cfg, sim.rebuild_every)
        p.n = sim.n
        p.L = float(cfg.box.L)
        p.ns, p.nu, p.cell = geo["ns"], geo["nu"], geo["cell"]
        a = cfg.inclusions.alpha if sim.n_incl == 1 else 0.0
        p.ux, p.uy = float(np.cos(a)), float(np.sin(a))
        self.p = p
        self.mass = wp.array(sim.mass, dtype=wp.float64, device=sim.device)
        self.area = wp.array(np.pi * sim.diameter**2 / 4.0, dtype=wp.float64, device=sim.device)
        self.acc = wp.zeros((sim.R, geo["ns"], geo["nu"], len(PROFILE_COLUMNS)), dtype=wp.float64, device=sim.device)
        self.samples = wp.zeros(sim.R, dtype=wp.float64, device=sim.device)
        self.cell_of = wp.zeros(sim.R * sim.n, dtype=wp.int32, device=sim.device)  # scratch: a grain's cell

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.v, self.mass, self.area, self.cell_of],
                        outputs=[self.acc, self.samples])

    def _results(self):
        return {"profile": self.acc, "profile_samples": self.samples}


# ---------------------------------------------------------------- one-cycle jumps and MSD

@functools.lru_cache(maxsize=None)
def _jump_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)
    vec11d = wp.types.vector(11, wp.float64)

    @wp.struct
    class JumpParams:
        start: wp.int64
        end: wp.int64
        spc: wp.int64
        phase_step: wp.int64
        n: int
        L: wp.float64
        nbin: int
        bin: wp.float64
        J: wp.float64
        max_lag: wp.int64

    @wp.kernel(enable_backward=False, module="unique")
    def accumulate_jumps(
        p: JumpParams,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        image: wp.array(dtype=wp.vec2i),
        lag_index: wp.array(dtype=wp.int32),
        prev: wp.array(dtype=wp.vec2d),
        origin: wp.array(dtype=wp.vec2d),
        meta: wp.array2d(dtype=wp.int64),
        # outputs
        mom: wp.array2d(dtype=wp.float64),
        hist_xy: wp.array2d(dtype=wp.int64),
        hist_abs: wp.array(dtype=wp.int64),
        msd: wp.array3d(dtype=wp.float64),
    ):
        g, lane = wp.tid()
        step = clock[0]
        if step < p.start or step >= p.end:
            return
        if step % p.spc != p.phase_step:
            return
        k = meta[g, 0]  # samples taken so far: this one is cycle k of the measurement
        lag = k - meta[g, 1]
        li = int(-1)
        if k > wp.int64(0) and lag <= p.max_lag:
            li = int(lag_index[int(lag)])
        restart = k == wp.int64(0) or lag == p.max_lag
        base = g * p.n
        # a block per realisation, each lane a strided share of the grains (see bed energies):
        # s = the jump moments (JUMP_COLUMNS) and the MSD's grain-samples and sum |e|^2
        s = vec11d()
        for j in range(n_incl + lane, p.n, wp.block_dim()):
            i = base + j
            xi = x[i]
            im = image[i]
            # unwrapped position from the tracked image counts
            u = wp.vec2d(wp.float64(xi[0]) + p.L * wp.float64(im[0]), wp.float64(xi[1]) + p.L * wp.float64(im[1]))
            if k > wp.int64(0):
                d = u - prev[i]
                dx = d[0]
                dy = d[1]
                s[0] += wp.float64(1.0)
                s[1] += dx
                s[2] += dx * dx
                s[3] += dx * dx * dx
                s[4] += dx * dx * dx * dx
                s[5] += dy
                s[6] += dy * dy
                s[7] += dy * dy * dy
                s[8] += dy * dy * dy * dy
                # integer histograms shared by the batch: atomics are order independent
                bx = int(wp.floor((dx + p.J) / p.bin))
                if bx >= 0 and bx < p.nbin:
                    wp.atomic_add(hist_xy, 0, bx, wp.int64(1))
                by = int(wp.floor((dy + p.J) / p.bin))
                if by >= 0 and by < p.nbin:
                    wp.atomic_add(hist_xy, 1, by, wp.int64(1))
                ba = int(wp.floor(wp.sqrt(dx * dx + dy * dy) / p.bin))
                if ba < p.nbin // 2:
                    wp.atomic_add(hist_abs, ba, wp.int64(1))
            if li >= 0:
                e = u - origin[i]
                s[9] += wp.float64(1.0)
                s[10] += wp.dot(e, e)
            prev[i] = u
            if restart:
                origin[i] = u
        # the tree over lanes is also the barrier: every lane has read meta before lane 0 writes it
        tot = wp.tile_sum(wp.tile(s, preserve_type=True))[0]
        if lane != 0:
            return
        if k > wp.int64(0):
            for c in range(9):
                mom[g, c] = mom[g, c] + tot[c]
        if li >= 0:
            msd[g, li, 1] = msd[g, li, 1] + tot[9]
            msd[g, li, 2] = msd[g, li, 2] + tot[10]
        if restart:
            meta[g, 1] = k
        meta[g, 0] = k + wp.int64(1)

    return JumpParams, accumulate_jumps


class Jumps(Accumulator):
    """Grain displacements over one tray cycle, P(Delta), and the mean squared displacement.

    Unwrapped grain positions u = x + L * image are read once per cycle at the sample step (see
    :func:`sample_step`) of each measured cycle; Delta = u(cycle k) - u(cycle k-1), so a
    realisation of ``run.cycles`` cycles gives ``run.cycles - 1`` jumps per grain. Displacements
    are in the lab frame (the tray returns to the same place after a period), centre-of-mass
    drift included. MSD: time origins at cycles 0, T, 2T, ... with T = the longest lag
    (see :func:`msd_lags`), |u(origin + lag) - u(origin)|^2 summed over grains at each lag.

    Results: ``jump_moments`` (R, 9) "stack", sums of :data:`JUMP_COLUMNS`; ``jump_hist_xy``
    (2, nbin) int64 "sum", counts of Delta_x (row 0) and Delta_y (row 1) in bins of
    ``measure.jump_bin`` on [-J, J]; ``jump_hist_abs`` (nbin/2,) int64 "sum", counts of |Delta|
    on [0, J] (see :func:`jump_geometry`); ``msd`` (R, n_lags, 3) "stack", columns
    :data:`MSD_COLUMNS` (lag [cycles], grain-samples, sum of |Delta r|^2 [sigma_g^2]).
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _jump_kernel(sim.scalar, sim.n_incl)
        geo = jump_geometry(cfg.measure.jump_range, cfg.measure.jump_bin)
        start, end, s = cycle_window(cfg, sim.rebuild_every)
        lags = msd_lags(cfg.run.cycles, cfg.measure.msd_max_lag)
        p = P()
        p.start, p.end, p.spc, p.phase_step = start, end, sim.spc, s
        p.n = sim.n
        p.L = float(cfg.box.L)
        p.nbin, p.bin, p.J = geo["nbin"], geo["bin"], geo["J"]
        p.max_lag = int(lags[-1])
        self.p = p
        table = np.full(int(lags[-1]) + 1, -1, dtype=np.int32)
        table[lags] = np.arange(len(lags), dtype=np.int32)
        dev = sim.device
        self.lag_index = wp.array(table, dtype=wp.int32, device=dev)
        self.prev = wp.zeros(sim.R * sim.n, dtype=wp.vec2d, device=dev)
        self.origin = wp.zeros(sim.R * sim.n, dtype=wp.vec2d, device=dev)
        self.meta = wp.zeros((sim.R, 2), dtype=wp.int64, device=dev)
        self.mom = wp.zeros((sim.R, len(JUMP_COLUMNS)), dtype=wp.float64, device=dev)
        self.hist_xy = wp.zeros((2, geo["nbin"]), dtype=wp.int64, device=dev)
        self.hist_abs = wp.zeros(geo["nbin"] // 2, dtype=wp.int64, device=dev)
        m = np.zeros((sim.R, len(lags), len(MSD_COLUMNS)))
        m[:, :, 0] = lags
        self.msd = wp.array(m, dtype=wp.float64, device=dev)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.image, self.lag_index, self.prev, self.origin,
                                self.meta],
                        outputs=[self.mom, self.hist_xy, self.hist_abs, self.msd])

    def _results(self):
        return {"jump_moments": self.mom, "jump_hist_xy": self.hist_xy, "jump_hist_abs": self.hist_abs,
                "msd": self.msd}

    def _extra_state(self):
        return {"jump_prev": self.prev, "jump_origin": self.origin, "jump_meta": self.meta}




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
