"""Strip profiles along the inclusion axis: area fraction, e_k and t_k per cell.

Measurement 7 of docs/model.md.
"""

import functools
import math

import numpy as np
import warp as wp

from ..schema import PROFILE, PROFILE_SAMPLES, profile_geometry
from ...engine.simulation import Simulation
from ...engine.space import nearest_image
from .base import Accumulator, Schedule, block_sum, due, field_every, schedule


# ---------------------------------------------------------------- strip profiles

@wp.struct
class ProfileParams:
    when: Schedule
    n: int
    L: wp.float64
    ns: int
    nu: int
    cell: wp.float64
    ux: wp.float64  # axis direction without a pair (single inclusion, bed)
    uy: wp.float64


@wp.func
def strip_cell(p: ProfileParams, dx: wp.float64, dy: wp.float64, ex: wp.float64, ey: wp.float64):
    # the cell a * nu + b of the grain at (dx, dy) from the strip's origin along the axis (ex, ey),
    # -1 outside the strip
    dx = nearest_image(dx, p.L)
    dy = nearest_image(dy, p.L)
    sa = dx * ex + dy * ey
    u = -dx * ey + dy * ex  # along that = rhat rotated by +pi/2
    half_s = wp.float64(0.5) * wp.float64(p.ns) * p.cell
    half_u = wp.float64(0.5) * wp.float64(p.nu) * p.cell
    a = int(wp.floor((sa + half_s) / p.cell))
    b = int(wp.floor((u + half_u) / p.cell))
    c = int(-1)
    if a >= 0 and a < p.ns and b >= 0 and b < p.nu:
        c = a * p.nu + b
    return c


@wp.func
def add_to_cell(acc: wp.array4d(dtype=wp.float64), g: int, a: int, b: int, area: wp.float64, mj: wp.float64,
                vx: wp.float64, vy: wp.float64, vcx: wp.float64, vcy: wp.float64):
    # one grain into its cell's sums, in the order of PROFILE's columns
    acc[g, a, b, 0] = acc[g, a, b, 0] + wp.float64(1.0)
    acc[g, a, b, 1] = acc[g, a, b, 1] + area
    acc[g, a, b, 2] = acc[g, a, b, 2] + wp.float64(0.5) * mj * (vx * vx + vy * vy)
    acc[g, a, b, 3] = acc[g, a, b, 3] + wp.float64(0.5) * mj * ((vx - vcx) * (vx - vcx) + (vy - vcy) * (vy - vcy))


@functools.lru_cache(maxsize=None)
def _profile_kernel(scalar, n_incl: int):
    vec3 = wp.types.vector(3, scalar)
    vec2 = wp.types.vector(2, scalar)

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
        if not due(p.when, clock[0]):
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
            rx = nearest_image(rx, L)
            ry = nearest_image(ry, L)
            rn = wp.sqrt(rx * rx + ry * ry)
            ex = rx / rn
            ey = ry / rn
            ox = ox + wp.float64(0.5) * rx
            oy = oy + wp.float64(0.5) * ry
        # a block per realisation: each lane sums its strided share of the grains for V_cm
        # (block_sum) and finds their cells (-1: outside the strip)
        s = wp.vec3d()
        for j in range(n_incl + lane, p.n, lanes):
            i = base + j
            mj = mass[i]
            vj = v[i]
            s = s + wp.vec3d(mj, mj * wp.float64(vj[0]), mj * wp.float64(vj[1]))
            xi = x[i]
            cell_of[i] = strip_cell(p, wp.float64(xi[0]) - ox, wp.float64(xi[1]) - oy, ex, ey)
        # the tree is also the block's barrier: every cell_of of the realisation is written
        tot = block_sum(s)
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
                vj = v[i]
                add_to_cell(acc, g, a, c - a * p.nu, area[i], mass[i], wp.float64(vj[0]), wp.float64(vj[1]), vcx, vcy)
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
    the columns of ``schema.PROFILE`` per cell: number of grains, grain area pi sigma^2/4 [sigma_g^2],
    m|v|^2/2 and m|v - V_cm|^2/2 [m0 sigma_g^2/tau^2] (V_cm the grains' centre-of-mass velocity
    at that sample); ``profile_samples`` (R,) the number of samples.
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        P, self.kernel = _profile_kernel(sim.scalar, sim.n_incl)
        geo = profile_geometry(cfg.box.L, cfg.measure.profile_cell, cfg.measure.profile_width)
        p = P()
        p.when = schedule(cfg.run.transient_cycles * sim.spc, field_every(cfg, sim.rebuild_every))
        p.n = sim.n
        p.L = float(cfg.box.L)
        p.ns, p.nu, p.cell = geo["ns"], geo["nu"], geo["cell"]
        a = cfg.inclusions.alpha if sim.n_incl == 1 else 0.0
        p.ux, p.uy = math.cos(a), math.sin(a)  # the C library's, on every host (warpgran.engine.libm)
        self.p = p
        self.mass = wp.array(sim.mass, dtype=wp.float64, device=sim.device)
        self.area = wp.array(np.pi * sim.diameter**2 / 4.0, dtype=wp.float64, device=sim.device)
        self.acc = wp.zeros((sim.R, geo["ns"], geo["nu"], len(PROFILE.columns)), dtype=wp.float64, device=sim.device)
        self.samples = wp.zeros(sim.R, dtype=wp.float64, device=sim.device)
        self.cell_of = wp.zeros(sim.R * sim.n, dtype=wp.int32, device=sim.device)  # scratch: a grain's cell

    def launch_chunk(self, sim: Simulation):
        wp.launch_tiled(self.kernel, dim=[sim.R], block_dim=sim.options.reduce_lanes, device=sim.device,
                        inputs=[self.p, sim.clock, sim.x, sim.v, self.mass, self.area, self.cell_of],
                        outputs=[self.acc, self.samples])

    def _results(self):
        return {PROFILE.name: self.acc, PROFILE_SAMPLES.name: self.samples}
