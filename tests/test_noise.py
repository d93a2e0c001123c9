"""Counter-based noise: Philox known answers, Box-Muller, statistics, no repeats."""

import numpy as np
import warp as wp

from warpgran.engine.noise import (gaussian_pair_f32, gaussian_pair_f64, gaussian_pair_np, philox4x32_10,
    philox4x32_10_np)

# Random123 known-answer vectors for philox4x32_10 (kat_vectors, Salmon et al. SC'11)
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@wp.kernel
def _philox(c: wp.array(dtype=wp.vec4ui), k: wp.array(dtype=wp.vec2ui), out: wp.array(dtype=wp.vec4ui)):
    i = wp.tid()
    out[i] = philox4x32_10(c[i][0], c[i][1], c[i][2], c[i][3], k[i][0], k[i][1])


@wp.kernel
def _normals(w: wp.array(dtype=wp.vec4ui), o32: wp.array(dtype=wp.vec2f), o64: wp.array(dtype=wp.vec2d)):
    i = wp.tid()
    o32[i] = gaussian_pair_f32(w[i][0], w[i][1])
    o64[i] = gaussian_pair_f64(w[i][0], w[i][1])


def _run_philox(c, k, device):
    out = wp.zeros(len(c), dtype=wp.vec4ui, device=device)
    wp.launch(_philox, len(c), inputs=[wp.array(c, dtype=wp.vec4ui, device=device),
                                        wp.array(k, dtype=wp.vec2ui, device=device), out], device=device)
    return out.numpy()


def test_known_answers_numpy_and_kernel(device):
    C = np.array([c for c, _, _ in KAT], dtype=np.uint32)
    K = np.array([k for _, k, _ in KAT], dtype=np.uint32)
    E = np.array([e for _, _, e in KAT], dtype=np.uint32)
    np.testing.assert_array_equal(philox4x32_10_np(C, K), E)
    np.testing.assert_array_equal(_run_philox(C, K, device), E)


def test_kernel_normals_match_reference_and_are_standard(device):
    n = 200_000
    c = np.zeros((n, 4), dtype=np.uint32)
    c[:, 0] = np.arange(n)  # step counter
    c[:, 2] = 7  # particle
    k = np.tile(np.array([12345, 678], dtype=np.uint32), (n, 1))
    w = _run_philox(c, k, device)
    o32 = wp.zeros(n, dtype=wp.vec2f, device=device)
    o64 = wp.zeros(n, dtype=wp.vec2d, device=device)
    wp.launch(_normals, n, inputs=[wp.array(w, dtype=wp.vec4ui, device=device), o32, o64], device=device)
    z32, z64 = o32.numpy(), o64.numpy()
    # float32 Box-Muller: sin/cos/log of 24-bit uniforms agree with the float64 reference to ~1e-5
    np.testing.assert_allclose(z32, gaussian_pair_np(w, "float32"), atol=2e-5, rtol=1e-5)
    np.testing.assert_allclose(z64, gaussian_pair_np(w, "float64"), atol=1e-12, rtol=1e-12)
    z = z64.ravel()
    m = z.size
    # mean, variance, kurtosis within 5 standard errors of N(0,1) for m = 4e5 samples:
    # se(mean) = 1/sqrt(m), se(var) = sqrt(2/m), se(excess kurtosis) = sqrt(24/m)
    assert abs(z.mean()) < 5 / np.sqrt(m)
    assert abs(z.var() - 1) < 5 * np.sqrt(2 / m)
    kurt = np.mean(z**4) / z.var() ** 2 - 3
    assert abs(kurt) < 5 * np.sqrt(24 / m)
    # x and y normals of one draw are uncorrelated: |rho| < 5/sqrt(n)
    assert abs(np.corrcoef(z64[:, 0], z64[:, 1])[0, 1]) < 5 / np.sqrt(n)


def test_no_repeats_across_steps_particles_and_keys():
    # a repeat of the counter map would show as a duplicated 128-bit word; 3 x 4096 x 64 draws
    steps = np.arange(4096, dtype=np.uint64)
    parts = np.arange(64, dtype=np.uint64)
    S, P = np.meshgrid(steps, parts, indexing="ij")
    words = []
    for key in ((1, 2), (1, 3), (2, 2)):
        c = np.stack([S.ravel() & 0xFFFFFFFF, S.ravel() >> 32, P.ravel(), 0 * P.ravel()], axis=-1).astype(np.uint32)
        words.append(philox4x32_10_np(c, np.array(key, dtype=np.uint32)))
    w = np.concatenate(words)
    as_bytes = np.ascontiguousarray(w).view(np.dtype((np.void, 16)))
    assert len(np.unique(as_bytes)) == len(w)
    # the high step word matters: steps 2^32 apart draw different numbers
    a = philox4x32_10_np(np.array([5, 0, 3, 0], dtype=np.uint32), np.array([9, 9], dtype=np.uint32))
    b = philox4x32_10_np(np.array([5, 1, 3, 0], dtype=np.uint32), np.array([9, 9], dtype=np.uint32))
    assert not np.array_equal(a, b)


def test_lag_correlation_of_a_stream_is_zero():
    # serial correlation at lags 1..5 of one particle's x normals over 1e5 steps: |rho| < 5/sqrt(n)
    n = 100_000
    c = np.zeros((n, 4), dtype=np.uint32)
    c[:, 0] = np.arange(n)
    z = gaussian_pair_np(philox4x32_10_np(c, np.array([3, 4], dtype=np.uint32)), "float64")[:, 0]
    for lag in range(1, 6):
        assert abs(np.corrcoef(z[:-lag], z[lag:])[0, 1]) < 5 / np.sqrt(n)
