"""One-cycle jumps of the grains: moments, histograms and the mean squared displacement.

Measurement 8 of docs/model.md (the bed's caging at high phi).
"""

import functools

import numpy as np
import warp as wp

from ..schema import JUMP_HIST_ABS, JUMP_HIST_XY, JUMP_MOMENTS, MSD, jump_geometry, msd_lags
from ...engine.simulation import Simulation
from .base import Accumulator, Schedule, block_sum, cycle_schedule, due


# ---------------------------------------------------------------- one-cycle jumps and MSD

@wp.struct
class JumpParams:
    when: Schedule  # once per measured cycle, at the sample step
    n: int
    L: wp.float64
    nbin: int
    bin: wp.float64
    J: wp.float64
    max_lag: wp.int64


#: a lane's partial sums: the nine jump moments, then the MSD's grain-samples and sum |e|^2
vec11d = wp.types.vector(11, wp.float64)


@wp.func
def add_jump(s: vec11d, dx: wp.float64, dy: wp.float64):
    # one grain's jump Delta = (dx, dy) into the moments, in the order of JUMP_MOMENTS' columns
    s[0] += wp.float64(1.0)
    s[1] += dx
    s[2] += dx * dx
    s[3] += dx * dx * dx
    s[4] += dx * dx * dx * dx
    s[5] += dy
    s[6] += dy * dy
    s[7] += dy * dy * dy
    s[8] += dy * dy * dy * dy
    return s


@wp.func
def bin_jump(p: JumpParams, dx: wp.float64, dy: wp.float64, hist_xy: wp.array2d(dtype=wp.int64),
             hist_abs: wp.array(dtype=wp.int64)):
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


@functools.lru_cache(maxsize=None)
def _jump_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)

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
        if not due(p.when, clock[0]):
            return
        k = meta[g, 0]  # samples taken so far: this one is cycle k of the measurement
        lag = k - meta[g, 1]
        li = int(-1)
        if k > wp.int64(0) and lag <= p.max_lag:
            li = int(lag_index[int(lag)])
        restart = k == wp.int64(0) or lag == p.max_lag
        base = g * p.n
        # a block per realisation, each lane a strided share of the grains (see bed energies)
        s = vec11d()
        for j in range(n_incl + lane, p.n, wp.block_dim()):
            i = base + j
            xi = x[i]
            im = image[i]
            # unwrapped position from the tracked image counts
            u = wp.vec2d(wp.float64(xi[0]) + p.L * wp.float64(im[0]), wp.float64(xi[1]) + p.L * wp.float64(im[1]))
            if k > wp.int64(0):
                d = u - prev[i]
                s = add_jump(s, d[0], d[1])
                bin_jump(p, d[0], d[1], hist_xy, hist_abs)
            if li >= 0:
                e = u - origin[i]
                s[9] += wp.float64(1.0)
                s[10] += wp.dot(e, e)
            prev[i] = u
            if restart:
                origin[i] = u
        # the tree over lanes is also the barrier: every lane has read meta before lane 0 writes it
        tot = block_sum(s)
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

    Results: ``jump_moments`` (R, 9) "stack", sums of the columns of
    ``schema.JUMP_MOMENTS``; ``jump_hist_xy``
    (2, nbin) int64 "sum", counts of Delta_x (row 0) and Delta_y (row 1) in bins of
    ``measure.jump_bin`` on [-J, J]; ``jump_hist_abs`` (nbin/2,) int64 "sum", counts of |Delta|
    on [0, J] (see :func:`jump_geometry`); ``msd`` (R, n_lags, 3) "stack", columns of
    ``schema.MSD`` (lag [cycles], grain-samples, sum of |Delta r|^2 [sigma_g^2]).
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _jump_kernel(sim.scalar, sim.n_incl)
        geo = jump_geometry(cfg.measure.jump_range, cfg.measure.jump_bin)
        lags = msd_lags(cfg.run.cycles, cfg.measure.msd_max_lag)
        p = P()
        p.when = cycle_schedule(cfg, sim.rebuild_every)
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
        self.mom = wp.zeros((sim.R, len(JUMP_MOMENTS.columns)), dtype=wp.float64, device=dev)
        self.hist_xy = wp.zeros((2, geo["nbin"]), dtype=wp.int64, device=dev)
        self.hist_abs = wp.zeros(geo["nbin"] // 2, dtype=wp.int64, device=dev)
        m = np.zeros((sim.R, len(lags), len(MSD.columns)))
        m[:, :, MSD.column_names.index("lag")] = lags
        self.msd = wp.array(m, dtype=wp.float64, device=dev)

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.image, self.lag_index, self.prev, self.origin,
                                self.meta],
                        outputs=[self.mom, self.hist_xy, self.hist_abs, self.msd])

    def _results(self):
        return {JUMP_MOMENTS.name: self.mom, JUMP_HIST_XY.name: self.hist_xy, JUMP_HIST_ABS.name: self.hist_abs,
                MSD.name: self.msd}

    def _extra_state(self):
        return {"jump_prev": self.prev, "jump_origin": self.origin, "jump_meta": self.meta}
