"""Contacts: the clamped linear spring-dashpot law of one pair, and the sum over a particle's
Verlet-list neighbours that the fused step kernel calls.

For overlapping disks i, j with overlap ``delta = (sigma_i + sigma_j)/2 - r_ij > 0``, unit vector
``n = (x_i - x_j)/r_ij`` and normal relative velocity ``v_n = (v_i - v_j).n``, the force on i is

    F_ij = max(0, k delta - gamma v_n) n,      F_ji = -F_ij

(repulsive or zero: the clamp of Poschel & Schwager that the paper adopts). No tangential force.
The same law acts between grains, grains and inclusions, and inclusions. :func:`neighbour_sum_func`
builds the loop that applies it to one particle's listed neighbours; the step kernel
(:func:`warpgran.integrate.step_kernel`) calls it inline, so a step stays one fused launch.
"""


from typing import Any

import warp as wp

from .space import minimum_image


#: status codes written by kernels into the simulation's status array
STATUS_OK = 0
STATUS_OVERLAP = 1
STATUS_NONFINITE = 2
STATUS_SKIN = 3


@wp.func
def normal_magnitude(dx: Any, dv: Any, dist: Any, reach: Any, k: Any, gamma: Any):
    # dx = x_i - x_j (minimum image), dist = |dx| < reach = (sigma_i + sigma_j)/2: the force's
    # magnitude and direction, which a thread that does not sum them hands on (warpgran.engine.wide)
    n = dx / dist
    delta = reach - dist
    vn = wp.dot(dv, n)
    f = wp.max(k * delta - gamma * vn, type(k)(0.0))
    return f, n


@wp.func
def normal_force(dx: Any, dv: Any, dist: Any, reach: Any, k: Any, gamma: Any):
    f, n = normal_magnitude(dx, dv, dist, reach, k, gamma)
    return f * n


def pair_term_func(scalar, Params, n_incl: int, track_overlap: bool):
    """The ``@wp.func`` adding one listed neighbour j's :func:`normal_force` to particle i's sums.

    ``pair_term(p, f, fg, worst, worst_abs, valid, g, j, xi, vi, ri, xj, vj, rj)`` returns the
    sums of :func:`neighbour_sum_func` with j's term added where ``valid`` and in contact.
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.func
    def pair_term(p: Params, f: vec2, fg: vec2, worst: scalar, worst_abs: scalar, valid: bool, g: int, j: int,
                  xi: vec3, vi: vec2, ri: scalar, xj: vec3, vj: vec2, rj: scalar):
        # one listed neighbour j of i: its contact force added to f (and to fg, the grains' part,
        # when i may be an inclusion), and the overlap bounds updated
        if valid:
            dx = minimum_image(vec2(xi[0] - xj[0], xi[1] - xj[1]), p.L)
            reach = ri + rj
            r2 = wp.dot(dx, dx)
            if r2 < reach * reach:
                dist = wp.sqrt(r2)
                fij = normal_force(dx, vi - vj, dist, reach, p.k, p.gamma)
                f = f + fij
                if wp.static(n_incl > 0):
                    if j - g * p.n >= n_incl:
                        fg = fg + fij
                worst = wp.max(worst, (reach - dist) - p.max_overlap * reach)  # no division
                if wp.static(track_overlap):
                    worst_abs = wp.max(worst_abs, reach - dist)
        return f, fg, worst, worst_abs

    return pair_term


def neighbour_sum_func(scalar, Params, n_incl: int, track_overlap: bool, gather: int, packed: bool = False):
    """The ``@wp.func`` summing :func:`normal_force` over particle i's Verlet-list neighbours.

    ``neighbour_sum(p, count, nbr, x, v, radius, base, i, g, xi, vi, ri)`` returns ``(f, fg, worst,
    worst_abs)``: the total contact force on i [m0 sigma_g / tau^2]; its grains' part (only where
    the scene has inclusions, ``n_incl > 0``, and the neighbour j is a grain of slot g); the largest
    ``delta - max_overlap reach`` (> 0: an overlap beyond the contact model's bound); and, with
    ``track_overlap``, the largest overlap delta [sigma_g]. ``Params`` is the step's parameter
    struct (``L``, ``k``, ``gamma``, ``max_overlap``, ``n``). ``gather = 4`` loads four list slots
    at a time (their loads independent of each other), adding the terms in list order, so the sum
    is the same bit for bit as ``gather = 1``. The state ``x``, ``v``, ``radius`` is read at
    ``j - base`` for the listed global index j: the batch's arrays with ``base = 0``, or one
    realisation's shared-memory tiles with ``base = g n`` (:mod:`warpgran.engine.onchip`). With
    ``packed`` (and ``gather = 1``) ``x`` holds ``(x, y, layer, r)`` in one 4-vector a particle and
    ``radius`` is not read: one 16-byte load a neighbour for its position and radius.
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    pair_term = pair_term_func(scalar, Params, n_incl, track_overlap)

    @wp.func
    def neighbour_sum(p: Params, count: wp.array(dtype=wp.int32), nbr: wp.array2d(dtype=wp.int32),
                      x: Any, v: Any, radius: Any, base: int, i: int, g: int, xi: vec3, vi: vec2, ri: scalar):
        f = vec2(scalar(0.0), scalar(0.0))
        fg = vec2(scalar(0.0), scalar(0.0))
        worst = scalar(0.0)  # largest delta - max_overlap reach (> 0: an overlap beyond the bound)
        worst_abs = scalar(0.0)  # largest delta [sigma_g]
        nc = wp.min(count[i], nbr.shape[0])
        if wp.static(gather == 4):
            # four list slots at a time: their loads do not depend on each other, so a thread
            # waits for two memory round trips per group instead of three per neighbour; slots
            # past the end repeat the last one and are masked. The terms are added in list
            # order, as below: the same sum bit for bit
            for kk in range(0, nc, 4):
                k1 = wp.min(kk + 1, nc - 1)
                k2 = wp.min(kk + 2, nc - 1)
                k3 = wp.min(kk + 3, nc - 1)
                j0 = nbr[kk, i]
                j1 = nbr[k1, i]
                j2 = nbr[k2, i]
                j3 = nbr[k3, i]
                x0 = x[j0 - base]
                x1 = x[j1 - base]
                x2 = x[j2 - base]
                x3 = x[j3 - base]
                w0 = v[j0 - base]
                w1 = v[j1 - base]
                w2 = v[j2 - base]
                w3 = v[j3 - base]
                r0 = radius[j0 - base]
                r1 = radius[j1 - base]
                r2 = radius[j2 - base]
                r3 = radius[j3 - base]
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, True, g, j0, xi, vi, ri, x0, w0, r0)
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, kk + 1 < nc, g, j1, xi, vi, ri, x1, w1, r1)
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, kk + 2 < nc, g, j2, xi, vi, ri, x2, w2, r2)
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, kk + 3 < nc, g, j3, xi, vi, ri, x3, w3, r3)
        elif wp.static(packed):
            for kk in range(nc):
                j = nbr[kk, i]
                pj = x[j - base]  # (x, y, layer, r)
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, True, g, j, xi, vi, ri,
                                                    vec3(pj[0], pj[1], pj[2]), v[j - base], pj[3])
        else:
            for kk in range(nc):
                j = nbr[kk, i]
                f, fg, worst, worst_abs = pair_term(p, f, fg, worst, worst_abs, True, g, j, xi, vi, ri, x[j - base],
                                                    v[j - base], radius[j - base])
        return f, fg, worst, worst_abs

    return neighbour_sum


def contact_force_np(dx, dv, reach, k, gamma):
    """Numpy reference of :func:`normal_force` for arrays of pairs (..., 2); zero where apart."""
    import numpy as np

    dist = np.linalg.norm(dx, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = dx / dist[..., None]
    delta = reach - dist
    vn = np.sum(dv * n, axis=-1)
    f = np.where(delta > 0, np.maximum(k * delta - gamma * vn, 0.0), 0.0)
    return np.where((delta > 0)[..., None], f[..., None] * n, 0.0)
