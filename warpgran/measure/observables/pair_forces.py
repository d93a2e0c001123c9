"""Fixed-pair forces: the grain contact forces on two fixed inclusions, F_r and F_t.

Measurement 4 of docs/model.md, per realisation and per time block.
"""

import functools

import warp as wp

from ..schema import PAIR_FORCE_BLOCKS, PAIR_FORCES
from ...engine.simulation import Simulation
from ...engine.space import minimum_image
from .base import Accumulator, Schedule, due, schedule


# ---------------------------------------------------------------- fixed-pair forces



@functools.lru_cache(maxsize=None)
def _pair_force_kernel(scalar, n_incl: int):
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class PairParams:
        when: Schedule  # every measure.force_every steps from the first measured step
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
            if not due(p.when, step):
                continue
            m = step - p.when.start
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
    column of ``schema.PAIR_FORCES`` and per-block sums (``schema.PAIR_FORCE_BLOCKS``;
    ``measure.blocks`` equal time blocks) for correlated error bars. Sampled every
    ``measure.force_every`` steps after the transient; the step kernel keeps a chunk's forces in
    a ring that one launch per chunk reads, in step order.
    Units: force [m0 sigma_g / tau^2].
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        self.n_incl = sim.n_incl
        sim.keep_inclusion_force_history()  # every step's forces, read at each chunk's end
        P, self.kernel = _pair_force_kernel(sim.scalar, sim.n_incl)
        p = P()
        p.when = schedule(cfg.run.transient_cycles * sim.spc, cfg.measure.force_every)
        measured = max(cfg.run.cycles * sim.spc, 1)
        p.steps_per_block = max(1, -(-measured // cfg.measure.blocks))
        p.blocks = cfg.measure.blocks
        p.n = sim.n
        p.L = sim.scalar(cfg.box.L)
        self.p = p
        self.acc = wp.zeros((sim.R, len(PAIR_FORCES.columns)), dtype=wp.float64, device=sim.device)
        self.blk = wp.zeros((sim.R, cfg.measure.blocks, len(PAIR_FORCE_BLOCKS.columns)), dtype=wp.float64,
                            device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device,
                  inputs=[self.p, sim.clock, sim.chunk_steps, sim.x, sim.force_grains_on_incl],
                  outputs=[self.acc, self.blk])

    def _results(self):
        return {PAIR_FORCES.name: self.acc, PAIR_FORCE_BLOCKS.name: self.blk}
