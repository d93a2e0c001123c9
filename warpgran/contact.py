"""Contacts: the clamped linear spring-dashpot law and the pair-force kernel.

For overlapping disks i, j with overlap ``delta = (sigma_i + sigma_j)/2 - r_ij > 0``, unit vector
``n = (x_i - x_j)/r_ij`` and normal relative velocity ``v_n = (v_i - v_j).n``, the force on i is

    F_ij = max(0, k delta - gamma v_n) n,      F_ji = -F_ij

(repulsive or zero: the clamp of Poschel & Schwager that the paper adopts). No tangential force.
The same law acts between grains, grains and inclusions, and inclusions.
"""


import functools
from typing import Any

import warp as wp

from .space import minimum_image

#: status codes written by kernels into the simulation's status array
STATUS_OK = 0
STATUS_OVERLAP = 1
STATUS_NONFINITE = 2
STATUS_SKIN = 3


@wp.func
def normal_force(dx: Any, dv: Any, dist: Any, reach: Any, k: Any, gamma: Any):
    # dx = x_i - x_j (minimum image), dist = |dx| < reach = (sigma_i + sigma_j)/2
    n = dx / dist
    delta = reach - dist
    vn = wp.dot(dv, n)
    f = wp.max(k * delta - gamma * vn, type(k)(0.0))
    return f * n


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


@functools.lru_cache(maxsize=None)
def contact_kernel(scalar, n_incl: int, track_overlap: bool):
    """Build the pair-force kernel for floating type ``scalar``.

    One thread per particle gathers the forces of its neighbours (no atomics, so no ordering
    noise); the thread order follows the grid's cells for memory locality. ``n_incl > 0`` also
    writes the grain-only force on each inclusion (the paper's F_a, F_b). ``track_overlap``
    records the largest overlap per realisation (used by the initial relaxation).
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class ContactParams:
        k: scalar
        gamma: scalar
        L: scalar
        reach_extra: scalar  # largest radius + skin: the query radius is r_i + reach_extra
        max_overlap: scalar  # delta / reach that flags a run as unstable
        n: int  # particles per realisation; particle i belongs to slot i // n

    @wp.kernel(enable_backward=False, module="unique")
    def contact_forces(
        p: ContactParams,
        grid: wp.uint64,
        clock: wp.array(dtype=wp.int64),
        x: wp.array(dtype=vec3),
        v: wp.array(dtype=vec2),
        radius: wp.array(dtype=scalar),
        # outputs
        force: wp.array(dtype=vec2),
        force_grains_on_incl: wp.array(dtype=vec2),
        overlap_max: wp.array(dtype=scalar),
        status: wp.array(dtype=wp.int32),
    ):
        tid = wp.tid()
        i = wp.hash_grid_point_id(grid, tid)
        g = i // p.n
        xi = x[i]
        vi = v[i]
        ri = radius[i]
        f = vec2(scalar(0.0), scalar(0.0))
        fg = vec2(scalar(0.0), scalar(0.0))
        worst = scalar(0.0)  # largest delta / reach
        worst_abs = scalar(0.0)  # largest delta [sigma_g]
        # the grouped query only visits this realisation's particles
        for j in wp.hash_grid_query(grid, xi, ri + p.reach_extra, g):
            if j != i:
                xj = x[j]
                dx = minimum_image(vec2(xi[0] - xj[0], xi[1] - xj[1]), p.L)
                reach = ri + radius[j]
                r2 = wp.dot(dx, dx)
                if r2 < reach * reach:
                    dist = wp.sqrt(r2)
                    fij = normal_force(dx, vi - v[j], dist, reach, p.k, p.gamma)
                    f = f + fij
                    worst = wp.max(worst, (reach - dist) / reach)
                    if wp.static(track_overlap):
                        worst_abs = wp.max(worst_abs, reach - dist)
                    if wp.static(n_incl > 0):
                        if j - g * p.n >= n_incl:
                            fg = fg + fij
        force[i] = f
        if wp.static(n_incl > 0):
            li = i - g * p.n
            if li < n_incl:
                force_grains_on_incl[g * n_incl + li] = fg
        if wp.static(track_overlap):
            wp.atomic_max(overlap_max, g, worst_abs)
        if wp.static(not track_overlap) and worst > p.max_overlap:
            # first offender wins the status record: code, slot, particle, step (lo, hi)
            if wp.atomic_cas(status, 0, 0, 1) == 0:
                status[1] = g
                status[2] = i - g * p.n
                s = clock[0]
                status[3] = wp.int32(s % wp.int64(1000000000))
                status[4] = wp.int32(s / wp.int64(1000000000))

    return ContactParams, contact_forces
