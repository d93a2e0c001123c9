"""Counter-based random numbers: Philox-4x32-10 and Gaussian pairs.

The random force on particle ``j`` of realisation ``i`` at step ``n`` is a pure function of
``(key(i), n, j, stream)``: ``philox4x32_10(counter=(n_lo, n_hi, j, stream), key=key(i))``
gives four 32-bit words, the first two of which become one Gaussian pair by Box-Muller, one
normal for x and one for y. Nothing is stored between steps, so a realisation's noise does not
depend on the batch it runs in, restarts reproduce it exactly, and the 2^64 steps x 2^32
particles x 2^32 streams of counters per key never repeat (the paper's data set draws about
1e14 normals).

Philox is from Salmon, Moraes, Dror & Shaw, "Parallel random numbers: as easy as 1, 2, 3",
SC'11 (Random123). :func:`philox4x32_10_np` is a numpy reference of the same function, checked
against the Random123 known-answer vectors in the tests.

The realisation key comes from ``numpy.random.SeedSequence(seed, spawn_key=(i, NOISE_STREAM))``.
"""


import numpy as np
import warp as wp

PHILOX_M0 = wp.constant(wp.uint32(0xD2511F53))
PHILOX_M1 = wp.constant(wp.uint32(0xCD9E8D57))
PHILOX_W0 = wp.constant(wp.uint32(0x9E3779B9))
PHILOX_W1 = wp.constant(wp.uint32(0xBB67AE85))
U32_SHIFT = wp.constant(wp.uint64(32))

#: spawn-key component that separates the noise key from the scene's random stream
NOISE_STREAM = 1
#: counter word 3 of the dynamics noise
DYNAMICS_STREAM = 0
#: counter word 3 of the initial relaxation's anneal noise
RELAX_STREAM = 1


@wp.func
def _mulhilo(a: wp.uint32, b: wp.uint32):
    p = wp.uint64(a) * wp.uint64(b)
    return wp.uint32(p >> U32_SHIFT), wp.uint32(p)


@wp.func
def philox4x32_10(c0: wp.uint32, c1: wp.uint32, c2: wp.uint32, c3: wp.uint32, k0: wp.uint32, k1: wp.uint32):
    # ten rounds of the Random123 Philox-4x32 bijection; the key is bumped by the Weyl constants
    for _r in range(10):
        hi0, lo0 = _mulhilo(PHILOX_M0, c0)
        hi1, lo1 = _mulhilo(PHILOX_M1, c2)
        c0 = hi1 ^ c1 ^ k0
        c1 = lo1
        c2 = hi0 ^ c3 ^ k1
        c3 = lo0
        k0 = k0 + PHILOX_W0
        k1 = k1 + PHILOX_W1
    return wp.vec4ui(c0, c1, c2, c3)


@wp.func
def gaussian_pair_f32(w0: wp.uint32, w1: wp.uint32):
    # 24-bit uniforms in (0, 1): u1 is never 0, so log(u1) is finite (largest |z| ~ 5.8)
    u1 = (wp.float32(w0 >> wp.uint32(8)) + 0.5) * 5.9604644775390625e-08
    u2 = (wp.float32(w1 >> wp.uint32(8)) + 0.5) * 5.9604644775390625e-08
    rho = wp.sqrt(-2.0 * wp.log(u1))
    t = 6.283185307179586 * u2
    return wp.vec2f(rho * wp.cos(t), rho * wp.sin(t))


@wp.func
def gaussian_pair_f64(w0: wp.uint32, w1: wp.uint32):
    # 32-bit uniforms in (0, 1) (largest |z| ~ 6.7)
    u1 = (wp.float64(w0) + wp.float64(0.5)) * wp.float64(2.3283064365386963e-10)
    u2 = (wp.float64(w1) + wp.float64(0.5)) * wp.float64(2.3283064365386963e-10)
    rho = wp.sqrt(wp.float64(-2.0) * wp.log(u1))
    t = wp.float64(6.283185307179586) * u2
    return wp.vec2d(rho * wp.cos(t), rho * wp.sin(t))


def gaussian_pair_func(scalar):
    """The Box-Muller ``@wp.func`` for a kernel of floating type ``scalar``."""
    return gaussian_pair_f64 if scalar == wp.float64 else gaussian_pair_f32


# ---------------------------------------------------------------- host side

_M0, _M1, _W0, _W1 = 0xD2511F53, 0xCD9E8D57, 0x9E3779B9, 0xBB67AE85
_MASK = 0xFFFFFFFF


def philox4x32_10_np(counter, key) -> np.ndarray:
    """Numpy reference of Philox-4x32-10.

    ``counter`` has shape (..., 4) and ``key`` shape (..., 2), both uint32 (broadcast).
    Returns uint32 words of shape (..., 4).
    """
    c = np.array(counter, dtype=np.uint64)
    k = np.array(key, dtype=np.uint64)
    c, k = np.broadcast_arrays(c, k[..., [0, 1, 0, 1]])
    c = c.copy()
    k0, k1 = k[..., 0].copy(), k[..., 1].copy()
    for _ in range(10):
        p0 = np.uint64(_M0) * c[..., 0]
        p1 = np.uint64(_M1) * c[..., 2]
        hi0, lo0 = p0 >> np.uint64(32), p0 & np.uint64(_MASK)
        hi1, lo1 = p1 >> np.uint64(32), p1 & np.uint64(_MASK)
        c = np.stack([hi1 ^ c[..., 1] ^ k0, lo1, hi0 ^ c[..., 3] ^ k1, lo0], axis=-1)
        k0 = (k0 + np.uint64(_W0)) & np.uint64(_MASK)
        k1 = (k1 + np.uint64(_W1)) & np.uint64(_MASK)
    return c.astype(np.uint32)


def gaussian_pair_np(words: np.ndarray, precision: str = "float32") -> np.ndarray:
    """Numpy reference of the kernels' Box-Muller map from Philox words (..., >=2) to (..., 2)."""
    w = np.asarray(words, dtype=np.uint64)
    if precision == "float32":
        u1 = ((w[..., 0] >> np.uint64(8)).astype(np.float64) + 0.5) * 2.0**-24
        u2 = ((w[..., 1] >> np.uint64(8)).astype(np.float64) + 0.5) * 2.0**-24
    else:
        u1 = (w[..., 0].astype(np.float64) + 0.5) * 2.0**-32
        u2 = (w[..., 1].astype(np.float64) + 0.5) * 2.0**-32
    rho = np.sqrt(-2.0 * np.log(u1))
    return np.stack([rho * np.cos(2 * np.pi * u2), rho * np.sin(2 * np.pi * u2)], axis=-1)


def realisation_key(seed: int, index: int) -> np.ndarray:
    """The two-word Philox key of realisation ``index`` under root ``seed``."""
    return np.random.SeedSequence(seed, spawn_key=(index, NOISE_STREAM)).generate_state(2, np.uint32)
