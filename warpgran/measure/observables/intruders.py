"""A mixture's intruders: their positions, frame by frame (issue 28), for the order analysis of
:mod:`warpgran.measure.analysis.order` (structure factor, bands, g(r, alpha), clusters).

The frames are few (about 100 a run) and small (the intruders only), so the positions are kept
and every order parameter is computed afterwards from them, realisation by realisation.
"""

import functools

import warp as wp

from ..schema import INTRUDER_FRAMES, frame_cycles, frame_every
from ...engine.simulation import Simulation
from .base import Accumulator, Schedule, due, sample_index, schedule


@functools.lru_cache(maxsize=None)
def _frame_kernel(scalar):
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class FrameParams:
        when: Schedule  # the frames' steps: every intruder_every cycles, transient included
        n: int  # particles per realisation (the intruders first)
        L: scalar

    @wp.kernel(enable_backward=False, module="unique")
    def record_frame(p: FrameParams, clock: wp.array(dtype=wp.int64), x: wp.array(dtype=vec3),
                     frames: wp.array4d(dtype=wp.float32)):
        g, i = wp.tid()
        step = clock[0]
        if not due(p.when, step):
            return
        k = sample_index(p.when, step)
        xi = x[g * p.n + i]
        # positions wrapped into [0, L): the analysis needs no image counts
        frames[g, k, i, 0] = wp.float32(xi[0] - p.L * wp.floor(xi[0] / p.L))
        frames[g, k, i, 1] = wp.float32(xi[1] - p.L * wp.floor(xi[1] / p.L))

    return FrameParams, record_frame


class IntruderFrames(Accumulator):
    """The intruders' centres of every realisation at the cycles of
    :func:`~warpgran.measure.schema.frame_cycles` (``measure.intruder_every``), transient
    included, so that coarsening is seen from the start.

    Result ``intruder_frames`` (R, frames, N_I, 2) float32 [sigma_g], reduction "stack": frame k
    is taken at the end of cycle ``frame_cycles[k]`` (a chunk end: cycles are whole chunks).
    """

    def __init__(self, sim: Simulation):
        cfg = sim.cfg
        if cfg.inclusions.mode != "mixture":
            raise ValueError("IntruderFrames needs a mixture (inclusions.mode = 'mixture')")
        total = cfg.run.transient_cycles + cfg.run.cycles
        cycles = frame_cycles(total, cfg.measure.intruder_every)
        P, self.kernel = _frame_kernel(sim.scalar)
        p = P()
        p.n, p.L = sim.n, sim.scalar(cfg.box.L)
        step = frame_every(total, cfg.measure.intruder_every) * sim.spc  # frame k at the end of step (k + 1) step
        p.when = schedule(step, step, len(cycles) * step + 1)
        self.p = p
        self.cycles = cycles
        self.frames = wp.zeros((sim.R, len(cycles), sim.n_incl, 2), dtype=wp.float32, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=(sim.R, sim.n_incl), device=sim.device, inputs=[self.p, sim.clock, sim.x],
                  outputs=[self.frames])

    def _results(self):
        return {INTRUDER_FRAMES.name: self.frames}

