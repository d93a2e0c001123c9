"""Numerical limits of a run: the largest counts Warp can index, seed, step count and box, and
the bounds of the time step (the binary contact time that caps dt, the float32 floor)."""

from __future__ import annotations

import math

#: largest value of a count that feeds a Warp kernel or an array dimension: Warp stores array
#: shapes, strides and launch indices as C ``int`` (32 bits, warp/native/array.h)
INT32_MAX = 2**31 - 1
#: largest root seed: it is stored as an int64 attribute of the result file (docs/output.md)
SEED_MAX = 2**63 - 1
#: largest number of time steps of one realisation (relaxation excluded): the time t = step dt
#: and the step counts the tray phase and the noise are keyed by stay exact integers in a float64
STEPS_MAX = 2**53
#: fewest steps per tray period: the tray velocity A0 omega sin(omega t) is resolved by at least
#: this many samples a cycle (a step of dt = 0.1 turns the sine by 36 degrees)
MIN_STEPS_PER_CYCLE = 10
#: longest relaxation or melt [tau]: the relaxation's growth retries double their length, so an
#: unbounded time is a loop without end; 1e4 tau is 2500 times the default and longer than any
#: measured run of the paper
MAX_RELAX_TIME = 1.0e4
#: largest box side [sigma_g]: 1e8 grains at phi = 0.9, beyond which one realisation's neighbour
#: list alone passes Warp's 2 GiB array limit (warpgran.preflight)
MAX_BOX = 1.0e4
#: ulps of a coordinate of size L that a unit-speed grain (1 sigma_g / tau) must move in one step:
#: with 8, x + v dt keeps 3 significant bits of such a displacement; below one ulp it rounds away
#: and the grain stands still
MIN_STEP_ULPS = 8


def contact_time(k: float, gamma: float, mu: float) -> float:
    """Duration of a binary contact of the unclamped linear spring-dashpot [tau].

    t_c = pi / sqrt(k/mu - (gamma / (2 mu))^2) for reduced mass mu. The clamp max(0, .) ends the
    contact slightly earlier; this is the bound used to validate dt. Overdamped contacts (no
    oscillation) have no such time and are rejected by validation.
    """
    w2 = k / mu - (gamma / (2.0 * mu)) ** 2
    return math.pi / math.sqrt(w2) if w2 > 0 else math.inf


def min_dt_float32(L: float) -> float:
    """Smallest time step [tau] in float32 for a box of side ``L`` [sigma_g]:
    :data:`MIN_STEP_ULPS` ulps of the largest coordinate (just below L) per unit of speed.

    ``ulp = 2^(e - 23)`` with ``2^e <= L < 2^(e+1)`` (float32 has a 24-bit significand), so
    L = 32 needs dt >= 1.5e-5 and L = 10 needs dt >= 7.6e-6.
    """
    m, E = math.frexp(L)  # L = m 2^E, 0.5 <= m < 1; coordinates x < L have x < 2^E, or x < 2^(E-1) if m = 0.5
    e = E - 2 if m == 0.5 else E - 1
    return MIN_STEP_ULPS * 2.0 ** (e - 23)

#: the largest intruder area fraction of a mixture: its intruders are placed at random without
#: overlap (random sequential addition, which jams near 0.547 in 2D: Feder 1980, J. Theor. Biol.
#: 87, 237), and the grains fill the rest
MAX_INTRUDER_FRACTION = 0.4
