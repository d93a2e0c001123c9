"""The periodic square box: minimum image and wrapping.

Positions live in [0, L) along x and y. The displacement between two particles is the minimum
image ``d - L round(d / L)``, valid while every pair distance of interest is below L/2.
"""


from typing import Any

import numpy as np
import warp as wp


@wp.func
def minimum_image(d: Any, L: Any):
    # round() is symmetric (half away from zero), so minimum_image(-d) == -minimum_image(d) bitwise,
    # which keeps F_ij = -F_ji exact
    return type(d)(d[0] - L * wp.round(d[0] / L), d[1] - L * wp.round(d[1] / L))


@wp.func
def wrap(x: Any, L: Any):
    # x - L floor(x / L) can round up to exactly L for x slightly below 0: fold that back to 0
    y = x - L * wp.floor(x / L)
    if y >= L:
        y = y - L
    return y


def minimum_image_np(d: np.ndarray, L: float) -> np.ndarray:
    """Numpy minimum image of displacements ``d`` (..., 2) in a box of side ``L``."""
    return d - L * np.round(d / L)


def wrap_np(x: np.ndarray, L: float) -> np.ndarray:
    """Numpy wrap of positions into [0, L)."""
    y = x - L * np.floor(x / L)
    return np.where(y >= L, y - L, y)
