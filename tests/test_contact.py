"""Contact forces: the clamped law, equality with brute force, Newton's third law."""

import numpy as np
import pytest

from conftest import tiny
from warpgran.engine.simulation import Simulation
from warpgran.engine.contact import contact_force_np
from warpgran.engine.space import minimum_image_np


def test_law_is_clamped_and_repulsive():
    dx = np.array([[0.9, 0.0], [0.9, 0.0], [1.2, 0.0]])
    dv = np.array([[-1.0, 0.0], [10.0, 0.0], [0.0, 0.0]])  # approaching, separating fast, apart
    f = contact_force_np(dx, dv, 1.0, k=100.0, gamma=5.0)
    assert f[0, 0] == pytest.approx(100 * 0.1 + 5.0)  # k delta - gamma v_n with v_n = -1
    assert f[1, 0] == 0.0  # k delta - gamma v_n = 10 - 50 < 0: clamped to zero, never attractive
    assert f[2, 0] == 0.0


def _brute_forces(sim, cfg):
    x, v = sim.positions(), sim.velocities()
    D = sim.diameter.reshape(sim.R, sim.n)
    out = []
    for g in range(sim.R):
        dx = minimum_image_np(x[g][:, None] - x[g][None], cfg.box.L)
        dv = v[g][:, None] - v[g][None]
        reach = 0.5 * (D[g][:, None] + D[g][None])
        np.fill_diagonal(reach, 0.0)
        out.append(contact_force_np(dx, dv, reach, cfg.contact.k, cfg.contact.gamma))
    return np.array(out)  # (R, n, n, 2): force on i from j


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_forces_equal_brute_force_and_sum_to_zero(device, precision):
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=0.3", "grains.phi=0.8", f"run.precision={precision}",
               "contact.max_overlap=0.9", "run.realisations=2", L=8.0)
    sim = Simulation(cfg, device=device, relax=False)  # the raw lattice overlaps: many contacts
    rng = np.random.default_rng(1)
    sim.set_state(v=rng.normal(0, 3, size=(sim.R, sim.n, 2)))
    sim.evaluate_forces()
    F = sim.contact_forces()
    pair = _brute_forces(sim, cfg)
    ref = pair.sum(axis=2)
    assert np.count_nonzero(np.linalg.norm(ref, axis=-1)) > sim.n  # many particles in contact
    # float32: each force is a sum of ~6 terms of size k delta ~ 1e3, each with relative error
    # ~1e-6 (positions rounded at L = 8 carry 5e-7 absolute error, times k = 2.5e4): 5e-2 absolute;
    # float64: the same chain at 1e-15 relative
    scale = np.abs(pair).sum(axis=2).max()
    tol = 5e-6 * scale if precision == "float32" else 1e-12 * scale
    np.testing.assert_allclose(F, ref, atol=tol)
    # grain forces on inclusions exclude the inclusion-inclusion contact
    Fi = sim.inclusion_grain_forces()
    np.testing.assert_allclose(Fi, pair[:, :2, 2:].sum(axis=2), atol=tol)
    # Newton's third law: F_ij = -F_ji holds bitwise in the kernel, so the total is zero up to the
    # rounding of the per-particle sums, below n * eps * |F| (eps = float epsilon)
    eps = np.finfo(np.float32 if precision == "float32" else np.float64).eps
    total = np.abs(F.sum(axis=1))
    assert np.all(total <= sim.n * eps * scale)
