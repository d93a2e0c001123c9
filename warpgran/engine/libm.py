"""The C library's elementary functions, element by element, for the engine's float64 inputs.

NumPy dispatches some float64 ufuncs (``power``, ``expm1``, ``exp``, ``log``, ``sin``, ...) to
SIMD implementations when the CPU has AVX-512, and those differ from the C library's in the last
bit of a few per cent of their values (``sig**3``: 5.3 % of 1e6 diameters on an AMD EPYC with
AVX-512, numpy 2.4.6, 2026-12-24). A simulation's float64 masses and integrator constants would
then depend on the host's instruction set: the float64 energies summed from them differ in their
last bits and a float64 trajectory diverges (tests/test_golden.py failed so on that host, its
files written where NumPy had no SIMD ``pow``). The functions here call Python's ``math``, which
is the C library on every host, as NumPy's scalar loops are; square roots and the four
operations are correctly rounded everywhere and need no help.
"""

from __future__ import annotations

import math

import numpy as np


def _elementwise(f, z) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    return np.fromiter((f(float(v)) for v in z.ravel()), dtype=np.float64, count=z.size).reshape(z.shape)


def cube(z) -> np.ndarray:
    """z^3 by the C library's ``pow`` (float64), element by element."""
    return _elementwise(lambda v: math.pow(v, 3.0), z)


def expm1(z) -> np.ndarray:
    """exp(z) - 1 by the C library's ``expm1`` (float64), element by element."""
    return _elementwise(math.expm1, z)
