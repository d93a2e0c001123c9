"""Free pairs: histograms of r = X_a - X_b, Cartesian and polar.

Measurements 1 to 3 of docs/model.md, sampled once per cycle at a fixed tray phase.
"""

import functools

import warp as wp

from ..schema import PAIR_LANDSCAPE, PAIR_POLAR, landscape_geometry
from ...engine.simulation import Simulation
from ...engine.space import minimum_image
from .base import Accumulator, Schedule, cycle_schedule, due, landscape_every, schedule


# ---------------------------------------------------------------- free-pair landscape


@functools.lru_cache(maxsize=None)
def _landscape_kernel(scalar):
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class LandscapeParams:
        when: Schedule  # once per measured cycle, or every measure.landscape_every steps of them
        n: int
        L: scalar
        nb: int
        bin_xy: wp.float64
        n_r: int
        bin_r: wp.float64
        n_alpha: int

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
        if not due(p.when, clock[0]):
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
        p = P()
        p.n = sim.n
        p.L = sim.scalar(cfg.box.L)
        p.nb = geo["nb"]
        p.bin_xy = geo["bin_xy"]
        p.n_r = geo["n_r"]
        p.bin_r = geo["bin_r"]
        p.n_alpha = cfg.measure.angle_bins
        every = landscape_every(cfg, sim.rebuild_every)
        if every:
            # every `every` steps of the measured cycles (transient_end, transient_end + cycles spc]
            first = cfg.run.transient_cycles * sim.spc
            p.when = schedule(first + every, every, first + cfg.run.cycles * sim.spc + 1)
        else:
            # once per cycle, at the chunk end nearest the sample phase, inside the measured window
            p.when = cycle_schedule(cfg, sim.rebuild_every)
        self.p = p
        self.hist = wp.zeros((geo["nb"], geo["nb"]), dtype=wp.int64, device=sim.device)
        self.polar = wp.zeros((sim.R, geo["n_r"] + 1, cfg.measure.angle_bins), dtype=wp.int64, device=sim.device)

    def launch_chunk(self, sim: Simulation):
        wp.launch(self.kernel, dim=sim.R, device=sim.device, inputs=[self.p, sim.clock, sim.x],
                  outputs=[self.hist, self.polar])

    def _results(self):
        return {PAIR_LANDSCAPE.name: self.hist, PAIR_POLAR.name: self.polar}
