"""Independent-code check: a head-on collision in LAMMPS and in warpgran against the ODE truth.

The full cross-check (collision at three dt, and bed statistics) is
``validation/lammps/crosscheck.py``; its measured numbers are in docs/validation.md
("Cross-check against LAMMPS"). This test runs only the collision (seconds) and is skipped when
the ``lammps`` Python package (``pip install lammps``) is not installed.
"""

import numpy as np
import pytest
from conftest import load_script

lammps = pytest.importorskip("lammps", reason="LAMMPS not installed (pip install lammps): cross-check skipped")


@pytest.fixture(scope="module")
def cc():
    mod = load_script("validation/lammps/crosscheck.py")
    try:
        mod.new_lammps().close()
    except OSError as e:  # the wheel is there but its libmpi is not loadable
        pytest.skip(f"LAMMPS installed but cannot start: {e}")
    return mod


def test_lammps_model_takes_masses_and_diameters_as_set(cc):
    # LAMMPS would derive a 2D sphere's mass from a density with the 3D volume; the model sets
    # sigma^3 atom by atom and reads it back (exactly: the same doubles)
    x, v, d, m, _ = cc.collision_setup()
    mdl = cc.LammpsModel(x, d, m, 8.0, k=2.5e4, gamma=33.0, dt=1e-4, v=v)
    try:
        np.testing.assert_array_equal(mdl.mass_read_back, d**3)
    finally:
        mdl.close()


def test_collision_lammps_and_warpgran_against_ode(cc):
    k, gamma, d1, d2, v0 = 2.5e4, 33.0, 0.9, 1.1, 2.0  # unequal grains: the masses sigma^3 matter
    e_true, tc_true = cc.collision_truth(k, gamma, d1**3, d2**3, v0)
    # other LAMMPS conventions give other collisions: mass_velocity damping (gamma scaled by the
    # reduced mass) is far more elastic, and without limit_damping the contact ends attracting
    assert abs(cc.collision_truth(k, gamma * d1**3 * d2**3 / (d1**3 + d2**3), d1**3, d2**3, v0)[0] - e_true) > 0.1
    assert abs(cc.collision_truth(k, gamma, d1**3, d2**3, v0, clamp=False)[0] - e_true) > 0.02
    dt = 5e-5  # t_c / 276
    el, tl = cc.collision_lammps(dt, k, gamma, d1, d2, v0)
    ew, tw = cc.collision_warpgran(dt, k, gamma, d1, d2, v0)
    # measured relative errors at this dt (docs/validation.md, Cross-check against LAMMPS):
    # LAMMPS (velocity Verlet) e -2.1e-3, t_c -8.6e-4; warpgran (paper scheme, first order)
    # e +1.2e-2, t_c -1.4e-3. The bounds are about twice the worst error at the neighbouring
    # dt (2.9e-3 and 3.1e-2 at dt = 1e-4), covering the step-phase scatter of a clamped contact.
    assert abs(el / e_true - 1) < 6e-3, (el, e_true)
    assert abs(tl / tc_true - 1) < 3e-3, (tl, tc_true)
    assert abs(ew / e_true - 1) < 3e-2, (ew, e_true)
    assert abs(tw / tc_true - 1) < 5e-3, (tw, tc_true)
    # the two codes agree with each other within the sum of their bounds, and the wrong
    # conventions lie far outside that: LAMMPS mass_velocity would give e = 0.81
    el_mv, _ = cc.collision_lammps(dt, k, gamma, d1, d2, v0, damping="mass_velocity")
    assert abs(el_mv - ew) > 0.1
