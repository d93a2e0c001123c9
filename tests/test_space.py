"""The periodic box's device functions against their numpy references, edge cases included."""

import numpy as np
import warp as wp

from warpgran.engine.space import minimum_image, minimum_image_np, nearest_image, wrap, wrap_np


@wp.kernel
def _apply(d: wp.array(dtype=wp.vec2), x: wp.array(dtype=float), L: float,
           mi: wp.array(dtype=wp.vec2), neg: wp.array(dtype=wp.vec2), w: wp.array(dtype=float)):
    t = wp.tid()
    mi[t] = minimum_image(d[t], L)
    neg[t] = minimum_image(-d[t], L)
    w[t] = wrap(x[t], L)


def test_minimum_image_and_wrap_match_numpy(device):
    L = np.float32(12.2)
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0, L, (2, 4000, 2)).astype(np.float32)
    # differences of wrapped positions (the device functions' domain), plus the extremes
    d = np.concatenate([a - b, np.array([[L * 0.999, -L * 0.999], [1e-7, -1e-7], [0.0, 0.0], [-L * 0.999, L * 0.999],
                                         [L * 0.4, -L * 0.4], [L * 0.51, -L * 0.51], [0.7, -0.2]], np.float32)])
    # one step from a wrapped position, plus values just outside [0, L) on either side
    x = np.concatenate([rng.uniform(0, L, 4000) + rng.normal(0, 0.05, 4000),
                        [-1e-8, -0.3, 0.0, L - 1e-6, L, L + 0.3, np.nextafter(L, 0)]]).astype(np.float32)
    out = [wp.zeros(len(d), dtype=wp.vec2, device=device) for _ in range(2)] + [wp.zeros(len(x), dtype=float, device=device)]
    wp.launch(_apply, dim=len(d), inputs=[wp.array(d, dtype=wp.vec2, device=device),
                                          wp.array(x, dtype=float, device=device), float(L)],
              outputs=out, device=device)
    assert len(d) == len(x)
    mi, neg, w = (o.numpy() for o in out)
    # bitwise: away from |d| = L/2 the fold subtracts exactly the L that round(d / L) would
    far = np.all(np.abs(np.abs(d) - L / 2) > 1e-3, axis=1)
    np.testing.assert_array_equal(mi[far], minimum_image_np(d, L)[far])
    np.testing.assert_array_equal(neg, -mi)  # odd in d, bitwise: F_ij = -F_ji
    assert np.all(np.abs(mi) <= L / 2)
    xs = x
    np.testing.assert_array_equal(w, _wrap_reference(xs, L))
    # and the same as the host's wrap_np wherever float32 division does not round x / L up to 1
    ok = np.floor(xs / L) == np.floor(xs.astype(np.float64) / L)
    np.testing.assert_array_equal(w[ok], wrap_np(xs, L)[ok])
    assert np.all((w >= 0) & (w < L))  # including -1e-8 + L, which rounds to L in float32


def _wrap_reference(x, L):
    # float32 reference of one fold: x + L or x - L once, then L itself folded to 0
    y = np.where(x < 0, x + L, np.where(x >= L, x - L, x)).astype(np.float32)
    return np.where(y >= L, y - L, y).astype(np.float32)


@wp.kernel
def _nearest(d: wp.array(dtype=wp.float64), L: wp.float64, out: wp.array(dtype=wp.float64)):
    t = wp.tid()
    out[t] = nearest_image(d[t], L)


def test_nearest_image_folds_any_displacement_as_numpy(device):
    # displacements of any size (a grain from a pair's midpoint, which may lie outside the box)
    L = 12.2
    rng = np.random.default_rng(5)
    d = np.concatenate([rng.uniform(-3 * L, 3 * L, 4000), [0.0, -0.0, L, -L, 0.49 * L, -0.51 * L, 2.6 * L]])
    out = wp.zeros(len(d), dtype=wp.float64, device=device)
    wp.launch(_nearest, dim=len(d), inputs=[wp.array(d, dtype=wp.float64, device=device), L], outputs=[out],
              device=device)
    got = out.numpy()
    # bitwise d - L round(d / L), except at exact ties of d / L (numpy rounds half to even)
    q = d / L
    untied = np.abs(q - np.floor(q)) != 0.5
    np.testing.assert_array_equal(got[untied], minimum_image_np(d, L)[untied])
    assert np.all(np.abs(got) <= L / 2)
