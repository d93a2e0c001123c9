"""The wide step: one particle's step spread over several warps, for batches too small to fill a GPU.

The fused step kernel (:func:`warpgran.engine.integrate.step_kernel`) gives each particle one
thread. With one realisation of a thousand particles that is a few blocks on a GPU of 132
multiprocessors, and a step lasts as long as one thread's chain of dependent instructions: about
1450 of them, 11 us on an H100 (docs/benchmarks.md, "One realisation's anatomy"). The wide step
splits that chain over a block of ``32 (K + 1)`` threads that owns 32 consecutive particles of
the grid's cell order (``lst.order``):

1. warps 0 to K - 1 take the particles' Verlet-list slots, warp w the slots w, w + K, w + 2K, ...
   of each of the 32 (lane q, particle q: the list's ``nbr[slot, i]`` loads are coalesced). Each
   thread computes its slot's contact, :func:`warpgran.engine.contact.normal_magnitude`, and
   leaves the magnitude, the direction and the overlap bound's term in a shared tile;
2. warp K meanwhile draws the 32 particles' noise (:func:`warpgran.engine.integrate.noise_func`:
   Philox and Box-Muller, a quarter of the step's code), in a warp of its own so that it runs
   beside the contacts instead of after them (the lanes of one warp would take turns), and the
   force-free part of their velocity update (the tray's phase, the particle's constants:
   :func:`warpgran.engine.integrate.relaxed_func`), so that after the barrier only what needs the
   force is left;
3. after the tile's barrier warp K sums each particle's contacts in list order, ``f = f + f_m n``
   term by term as :func:`warpgran.engine.contact.neighbour_sum_func` does, and advances it by
   :func:`warpgran.engine.integrate.advance_func` with the noise it drew.

Every term, the order of the sum and the integrator are the fused kernel's, so the step is the
same bit for bit (tests/test_wide.py, and the golden files' trajectories on this path). It runs
the dynamics only (``mode = "run"``); the relaxation and the force evaluation keep the fused
kernel, whose results the wide step takes over unchanged. On the CPU a block is one lane
(unless ``warp.config.enable_cpu_blocks``) that plays the block's threads in turn, each phase in
the same order, so the tests run the same code path. Chosen by ``EngineOptions.contact_warps``.
"""

import functools
import math
from typing import Any

import warp as wp

from .contact import normal_magnitude
from .integrate import (StepVariant, advance_func, check_skin, cycle_step, noise_func, record_contacts_func,
                        relaxed_func, step_buffers, step_params)
from .neighbors import list_structs
from .space import minimum_image

#: particles a block of the wide step owns: one warp's lanes
PARTICLES_PER_BLOCK = 32
#: contact warps a block may have (blocks of at most 32 (K + 1) = 1024 threads)
MAX_CONTACT_WARPS = 31


def block_threads(contact_warps: int) -> int:
    """Threads of a wide step's block: the contact warps and the noise warp, 32 (K + 1)."""
    return PARTICLES_PER_BLOCK * (contact_warps + 1)


def blocks(particles: int) -> int:
    """Blocks of a wide step over ``particles`` (R n) particles: one per 32."""
    return -(-particles // PARTICLES_PER_BLOCK)


@functools.lru_cache(maxsize=None)
def draw_func(scalar, variant: StepVariant, contact_warps: int, rows: int):
    """The ``@wp.func`` of what a wide step's thread computes before the barrier (the module
    docstring), for floating type ``scalar``, ``contact_warps`` (K) and lists of ``rows`` rows.

    ``draw(p, lst, s_in, keys, consts, radius, t, w, q, r, step_n)``: what thread (warp w, lane q)
    of the block adds in pass r for the particle of cell-order place t: ``(entry, value, code,
    term, drawn)``, a contact term (magnitude, direction, overlap term; code 1 with an inclusion,
    2 with a grain) or, for the noise warp in the first pass, the particle's normal pair and the
    velocity update's force-free part (:func:`warpgran.engine.integrate.relaxed_func`).
    """
    V = variant
    K = contact_warps
    terms = PARTICLES_PER_BLOCK * rows  # shared entries of the contact terms, particle q's slot s at q rows + s
    n_incl = V.n_incl
    vec2 = wp.types.vector(2, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    StepState = step_buffers(scalar)[0]
    VerletList = list_structs(scalar)[0]
    noise = noise_func(scalar)
    relaxed = relaxed_func(scalar, V)

    @wp.func
    def draw(p: StepParams, lst: VerletList, s_in: StepState, keys: wp.array(dtype=wp.vec2ui),
             consts: wp.array(dtype=vec4), radius: wp.array(dtype=scalar), t: int, w: int, q: int, r: int,
             step_n: wp.int64):
        e = int(0)
        val = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
        code = int(0)
        term = bool(False)
        drawn = bool(False)
        i = lst.order[t]
        g = i // p.n
        slot = w + r * K
        if w < K:
            if slot < wp.min(lst.count[i], rows):
                # one listed neighbour j: neighbour_sum's pair term, not yet summed
                term = True
                e = q * rows + slot
                j = lst.nbr[slot, i]
                xi = s_in.x[i]
                xj = s_in.x[j]
                dx = minimum_image(vec2(xi[0] - xj[0], xi[1] - xj[1]), p.L)
                reach = radius[i] + radius[j]
                r2 = wp.dot(dx, dx)
                if r2 < reach * reach:
                    dist = wp.sqrt(r2)
                    fm, nv = normal_magnitude(dx, s_in.v[i] - s_in.v[j], dist, reach, p.k, p.gamma)
                    val = vec4(fm, nv[0], nv[1], (reach - dist) - p.max_overlap * reach)
                    code = 1
                    if wp.static(n_incl > 0):
                        if j - g * p.n >= n_incl:
                            code = 2
        if w == K and r == 0:
            # the noise warp draws while the contact warps gather, and takes the update's
            # force-free part (the tray's phase, the particle's constants) off the path after the barrier
            drawn = True
            e = terms + q
            z = vec2(scalar(0.0), scalar(0.0))
            if wp.static(V.noise):
                z = noise(p, keys, step_n, g, i - g * p.n)
            kc = int(0)
            if wp.static(V.tray):
                kc = cycle_step(p, step_n)
            pre = relaxed(p, consts[i], kc, s_in.v[i])
            val = vec4(z[0], z[1], pre[0], pre[1])
        return e, val, code, term, drawn

    return draw


@functools.lru_cache(maxsize=None)
def finish_func(scalar, variant: StepVariant, rows: int):
    """The ``@wp.func`` of the noise warp's work after the barrier, for floating type ``scalar``
    and lists of ``rows`` rows: ``finish(p, lst, s_in, consts, rec, s_out, x_snap, snap, T, C, t,
    q, step_n)`` sums particle t's contacts (the shared tiles T, C) in list order and advances it
    by the integrator with the normal pair the warp drew."""
    V = variant
    terms = PARTICLES_PER_BLOCK * rows
    n_incl = V.n_incl
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    StepState, StepRecord = step_buffers(scalar)
    VerletList = list_structs(scalar)[0]
    advance = advance_func(scalar, V, noise_given=True)
    record_contacts = record_contacts_func(scalar, V)

    @wp.func
    def finish(p: StepParams, lst: VerletList, s_in: StepState, consts: wp.array(dtype=vec4), rec: StepRecord,
               s_out: StepState, x_snap: wp.array(dtype=vec3), snap: int, T: Any, C: Any, t: int, q: int,
               step_n: wp.int64):
        i = lst.order[t]
        g = i // p.n
        li = i - g * p.n
        xi = s_in.x[i]
        if snap != 0:
            # as the fused kernel: x(n) for the list built beside the next steps, and its check
            x_snap[i] = xi
            check_skin(p, rec.status, xi[0], xi[1], lst.x_ref[i], g, li, step_n)
        # the contacts in list order, as neighbour_sum adds them: the same sum bit for bit
        f = vec2(scalar(0.0), scalar(0.0))
        fg = vec2(scalar(0.0), scalar(0.0))
        worst = scalar(0.0)
        for s in range(wp.min(lst.count[i], rows)):
            code = C[q * rows + s]
            if code != 0:
                a = T[q * rows + s]
                fij = a[0] * vec2(a[1], a[2])
                f = f + fij
                if wp.static(n_incl > 0):
                    if code == 2:
                        fg = fg + fij
                worst = wp.max(worst, a[3])
        rec.force[i] = f
        record_contacts(rec, step_n, g, li, fg, worst, scalar(0.0))
        zq = T[terms + q]  # the noise warp's own draw: (z, the update's force-free part)
        xn, vn = advance(p, rec, vec2(zq[2], zq[3]), vec2(zq[0], zq[1]), consts, lst.x_ref[i], step_n, i, g, li, xi,
                         s_in.v[i], f)
        s_out.v[i] = vn
        s_out.x[i] = xn

    return finish


@functools.lru_cache(maxsize=None)
def wide_step_kernel(scalar, variant: StepVariant, contact_warps: int, rows: int):
    """Build the wide step kernel for floating type ``scalar``, ``contact_warps`` (K) warps of
    contact threads and Verlet lists of ``rows`` rows (:func:`warpgran.engine.neighbors.max_neighbors`).

    It takes the fused step kernel's arguments (``p, lst, s_in, keys, consts, radius, frozen,
    snap`` and the outputs ``s_out, rec, x_snap``) and computes the same step (the module
    docstring), launched by :meth:`WideStep.launch` as ``wp.launch_tiled(dim=[blocks], block_dim=32 (K + 1))``.
    """
    V = variant
    if not V.integrate or V.track_overlap or V.freezable:
        raise ValueError("the wide step runs the dynamics only (not the relaxation or a force evaluation)")
    if not 1 <= contact_warps <= MAX_CONTACT_WARPS:
        raise ValueError(f"contact_warps = {contact_warps}: expected 1 to {MAX_CONTACT_WARPS}")
    K = contact_warps
    Q = PARTICLES_PER_BLOCK
    threads = block_threads(K)
    rounds = math.ceil(rows / K)  # passes of the contact warps over a list's rows
    terms = Q * rows
    entries = terms + Q  # the contact terms, then the noise pairs (tile shapes are compile-time constants)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    StepState, StepRecord = step_buffers(scalar)
    VerletList = list_structs(scalar)[0]
    draw = draw_func(scalar, V, K, rows)
    finish = finish_func(scalar, V, rows)

    @wp.kernel(enable_backward=False, module="unique", launch_bounds=threads)
    def wide_step(p: StepParams, lst: VerletList, s_in: StepState, keys: wp.array(dtype=wp.vec2ui),
                  consts: wp.array(dtype=vec4), radius: wp.array(dtype=scalar), frozen: wp.array(dtype=wp.int32),
                  snap: int, s_out: StepState, rec: StepRecord, x_snap: wp.array(dtype=vec3)):
        b, lane = wp.tid()
        lanes = wp.block_dim()
        per_lane = threads // lanes  # the block's threads each lane plays (1 on a card)
        total = lst.order.shape[0]
        step_n = s_in.clock[0]
        # (f_m, n_x, n_y, overlap term) of each listed slot, then the noise pair of each particle;
        # not zeroed (a fill and a barrier on every thread's path): a slot's entries are read only
        # where this step wrote them, the noise warp's after its first pass wrote them
        T = wp.tile_empty(shape=entries, dtype=vec4, storage="shared")
        # 0: slot not in contact, 1: in contact with an inclusion, 2: with a grain
        C = wp.tile_empty(shape=terms, dtype=wp.int32, storage="shared")
        for r in range(rounds):
            for k in range(per_lane):
                w = (lane + k * lanes) // Q
                q = lane + k * lanes - w * Q
                e = int(0)
                val = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
                code = int(0)
                term = bool(False)
                drawn = bool(False)
                if b * Q + q < total and (w < K or r == 0):  # the noise warp draws in the first pass only
                    e, val, code, term, drawn = draw(p, lst, s_in, keys, consts, radius, b * Q + q, w, q, r, step_n)
                # every thread takes part in both scatters, whose barriers order the passes
                wp.tile_scatter_masked(T, e, val, term or drawn)
                wp.tile_scatter_masked(C, e, code, term)
        for k in range(per_lane):
            w = (lane + k * lanes) // Q
            q = lane + k * lanes - w * Q
            if w == K and b * Q + q < total:
                if b * Q + q == 0:
                    s_out.clock[0] = step_n + wp.int64(1)
                finish(p, lst, s_in, consts, rec, s_out, x_snap, snap, T, C, b * Q + q, q, step_n)

    return wide_step


def lanes(contact_warps: int, device) -> int:
    """Lanes a wide step's block runs on ``device``: all its threads on CUDA; on the CPU one,
    which plays them in turn, unless Warp's CPU blocks are enabled."""
    if wp.get_device(device).is_cuda or wp.config.enable_cpu_blocks:
        return block_threads(contact_warps)
    return 1


class WideStep:
    """The wide step of a simulation's dynamics: its kernel (:func:`wide_step_kernel`) for
    ``contact_warps`` warps, ``particles`` (R n) and ``rows`` list rows on ``device``."""

    def __init__(self, scalar, variant: StepVariant, contact_warps: int, rows: int, particles: int, device):
        self.kernel = wide_step_kernel(scalar, variant, contact_warps, rows)
        self.contact_warps, self.particles, self.device = contact_warps, particles, device

    @classmethod
    def of(cls, sim, variant: StepVariant):
        """The wide step of a :class:`~warpgran.engine.simulation.Simulation` ``sim`` whose
        dynamics is ``variant``, or None: on the on-chip path, or with ``contact_warps = 0``."""
        warps = sim.options.contact_warps
        if sim.path != "hashgrid" or not warps:
            return None
        return cls(sim.scalar, variant, warps, sim.lists[0].capacity, sim.R * sim.n, sim.device)

    def launch(self, inputs: list, outputs: list):
        """One step with the fused step kernel's ``inputs`` and ``outputs``."""
        wp.launch_tiled(self.kernel, dim=[blocks(self.particles)], block_dim=lanes(self.contact_warps, self.device),
                        device=self.device, inputs=inputs, outputs=outputs)
