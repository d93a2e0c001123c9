"""warpgran.engine.libm: the engine's float64 inputs by the C library's functions, element by
element, so that their bits do not depend on the host's SIMD (NumPy's AVX-512 ``pow`` and
``expm1`` differ from the C library's in the last bit of a few per cent of values)."""

import math

import numpy as np

from warpgran.config.loading import load_config
from warpgran.engine import libm
from warpgran.engine.integrate import ou_constants, phi1
from warpgran.engine.scene import build_scene


def test_cube_and_expm1_are_the_c_librarys_element_by_element():
    z = np.random.default_rng(7).uniform(0.8, 1.2, size=(3, 500))
    assert libm.cube(z).shape == z.shape and libm.cube(z).dtype == np.float64
    # element by element the same call math makes: equal to the bit, whatever NumPy's ufuncs do here
    assert all(c == math.pow(v, 3.0) for c, v in zip(libm.cube(z).ravel(), z.ravel()))
    assert all(e == math.expm1(-v) for e, v in zip(libm.expm1(-z).ravel(), z.ravel()))
    # closed forms: exact cubes of dyadic numbers, and expm1 where exp(z) - 1 would cancel
    np.testing.assert_array_equal(libm.cube([0.0, 0.5, 1.5, -2.0]), [0.0, 0.125, 3.375, -8.0])
    tiny = 1e-10  # expm1(z) = z + z^2/2 + z^3/6 + ...: to 1e-30 relative, beyond float64's 1e-16
    assert libm.expm1([tiny])[0] == tiny + tiny * tiny / 2


def test_scene_masses_and_integrator_constants_take_them():
    cfg = load_config(None, ["box.L=12", "grains.polydispersity=0.1"])
    s = build_scene(cfg, 0)
    g = s.n_incl
    assert np.array_equal(s.mass[g:], libm.cube(s.diameter[g:]))
    z = np.array([0.0, 1e-9, 0.5, 30.0])
    expected = [1.0] + [-math.expm1(-v) / v for v in z[1:]]
    assert np.array_equal(phi1(z), expected)
    m, gam, dt = s.mass, s.gamma, 5e-4
    a = ou_constants(m, gam, dt)[:, 0]
    assert np.array_equal(a, [-math.expm1(-(gv * dt / mv)) for mv, gv in zip(m, gam)])
