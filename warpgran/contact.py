"""Contacts: the clamped linear spring-dashpot law and the pair-force kernel.

For overlapping disks i, j with overlap ``delta = (sigma_i + sigma_j)/2 - r_ij > 0``, unit vector
``n = (x_i - x_j)/r_ij`` and normal relative velocity ``v_n = (v_i - v_j).n``, the force on i is

    F_ij = max(0, k delta - gamma v_n) n,      F_ji = -F_ij

(repulsive or zero: the clamp of Poschel & Schwager that the paper adopts). No tangential force.
The same law acts between grains, grains and inclusions, and inclusions. The neighbour loop
that applies it lives in the step kernel (:func:`warpgran.integrate.step_kernel`).
"""


from typing import Any

import warp as wp


#: status codes written by kernels into the simulation's status array
STATUS_OK = 0
STATUS_OVERLAP = 1
STATUS_NONFINITE = 2
STATUS_SKIN = 3
STATUS_NEIGHBORS = 4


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
