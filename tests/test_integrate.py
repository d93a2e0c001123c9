"""The paper's integrator against closed forms: OU statistics, tray response, binary collisions."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import tiny
from warpgran import Simulation
from warpgran.config import OMEGA, contact_time
from warpgran.integrate import ou_constants, phi1
from warpgran.scene import SceneState


def grains(x, diameter=1.0, gamma=None):
    """A scene of unit-density grains at positions x (n, 2)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    d = np.full(n, diameter)
    return SceneState(x=x, diameter=d, mass=d**3, gamma=np.full(n, 20.0) * d**2 if gamma is None else np.full(n, gamma),
                      tray=np.ones(n), n_incl=0)


def test_ou_constants_and_their_limits():
    a, ag, c = ou_constants(np.array([1.0, 2.0]), np.array([20.0, 0.0]), 1e-3).T
    assert a[0] == pytest.approx(1 - math.exp(-0.02), rel=1e-15)
    assert ag[0] == pytest.approx((1 - math.exp(-0.02)) / 20.0, rel=1e-14)
    assert c[0] == pytest.approx(math.sqrt((1 - math.exp(-0.04)) / 20.0), rel=1e-14)
    # gamma -> 0: free flight, dv = F dt/m + sqrt(2 dt)/m * sqrt(Lambda) zeta
    assert (a[1], ag[1], c[1]) == (0.0, pytest.approx(1e-3 / 2.0), pytest.approx(math.sqrt(2e-3) / 2.0))
    assert phi1(np.array([1e-12]))[0] == pytest.approx(1.0, abs=1e-12)


def test_free_particle_ou_variance_and_autocorrelation(device):
    # 20000 independent one-grain realisations, no tray: v is an exact OU process
    R = 20_000
    cfg = tiny("drive.A0=0", "grains.polydispersity=0", f"run.realisations={R}", L=6.0)
    sim = Simulation(cfg, device=device, relax=False, scenes=[grains([[3.0, 3.0]])] * R)
    m, g = 1.0, 20.0
    sim.run(steps=1000)  # 10 relaxation times m/gamma: the start v = 0 is forgotten to e^-20
    v0 = sim.velocities()[:, 0]
    lag = 40
    sim.run(steps=lag)
    v1 = sim.velocities()[:, 0]
    var = v0.var(axis=0)
    expected = np.array([cfg.noise.Lambda_x, cfg.noise.Lambda_y]) / (g * m)  # 2.5, 1.25
    # 5 standard errors of a variance from R samples: var * sqrt(2/R) = 1%
    np.testing.assert_allclose(var, expected, rtol=5 * math.sqrt(2 / R))
    rho = np.sum(v0 * v1, axis=0) / np.sum(v0 * v0, axis=0)
    want = math.exp(-g * lag * cfg.run.dt / m)
    # se of a lag correlation from R pairs ~ (1 - rho^2)/sqrt(R) = 0.004: 5 se
    np.testing.assert_allclose(rho, want, atol=5 * (1 - want**2) / math.sqrt(R))
    assert abs(np.corrcoef(v0[:, 0], v0[:, 1])[0, 1]) < 5 / math.sqrt(R)


def _tray_fit(device, tray_time, dt):
    A0 = 1.0
    cfg = tiny("noise.Lambda_x=0", "noise.Lambda_y=0", f"drive.A0={A0}", "grains.polydispersity=0",
               f"run.dt={dt}", f"integrator.tray_time={tray_time}", "run.precision=float64", "run.realisations=1",
               L=6.0)
    sim = Simulation(cfg, device=device, relax=False, scenes=[grains([[3.0, 3.0]])])
    spc = cfg.steps_per_cycle
    sim.run(cycles=3)  # transients decay as exp(-20 t): e^-60
    k = 50
    t, vx = [], []
    for _ in range(k):
        sim.run(steps=spc // k)
        t.append(sim.time)
        vx.append(sim.velocities()[0, 0, 0])
    t, vx = np.array(t), np.array(vx)
    M = np.stack([np.sin(OMEGA * t), np.cos(OMEGA * t)], axis=1)
    (a, b), *_ = np.linalg.lstsq(M, vx, rcond=None)
    return math.hypot(a, b), math.atan2(-b, a)


@pytest.mark.parametrize("tray_time", ["start", "midpoint"])
def test_dilute_grain_follows_linear_tray_response(device, tray_time):
    # m dv/dt = -gamma (v - A0 w sin wt): v = A0 w / sqrt(1 + (w m/gamma)^2) sin(wt - phi), tan phi = w m/gamma
    m, g, A0, dt = 1.0, 20.0, 1.0, 1e-3
    amp_true = A0 * OMEGA / math.sqrt(1 + (OMEGA * m / g) ** 2)
    phase_true = math.atan(OMEGA * m / g)
    amp, phase = _tray_fit(device, tray_time, dt)
    # amplitude: a zero-order hold of v_s changes it by O((w dt)^2) = 4e-5, relative
    assert amp == pytest.approx(amp_true, rel=(OMEGA * dt) ** 2)
    if tray_time == "start":
        # v_s held at the start of each step lags the drive by dt/2: phase error w dt/2 (= 3.1e-3 rad)
        # to leading order; 10% of it covers the O((w dt)^2) remainder
        assert phase - phase_true == pytest.approx(OMEGA * dt / 2, rel=0.1)
    else:
        # midpoint evaluation removes the first-order lag: what is left is O((w dt)^2)
        assert abs(phase - phase_true) < (OMEGA * dt) ** 2


def _collision_truth(k, gamma, mu, v0):
    """Restitution and contact time of mu r'' = max(0, k (1 - r) - gamma r'), from touch r = 1."""
    def rhs(t, y):
        r, u = y
        return [u, max(0.0, k * (1 - r) - gamma * u) / mu]

    def leave(t, y):
        return y[0] - 1.0
    leave.terminal, leave.direction = True, 1
    sol = solve_ivp(rhs, (0, 1.0), [1.0, -v0], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=leave, max_step=1e-4)
    return sol.y_events[0][0][1] / v0, sol.t_events[0][0]


def _collision_sim(device, dt, v0, scheme="paper"):
    cfg = tiny("noise.Lambda_x=0", "noise.Lambda_y=0", "drive.A0=0", "substrate.gamma_s=0",
               "grains.polydispersity=0", f"run.dt={dt}", "run.precision=float64", "run.realisations=1",
               "neighbors.rebuild_every=1", f"integrator.scheme={scheme}", L=8.0)
    gap = 0.02
    sim = Simulation(cfg, device=device, relax=False, scenes=[grains([[4.0 + 0.5 + gap / 2, 4.0],
                                                                         [4.0 - 0.5 - gap / 2, 4.0]], gamma=0.0)])
    sim.set_state(v=np.array([[[-v0 / 2, 0.0], [v0 / 2, 0.0]]]))

    def overlap():
        x = sim.positions()[0]
        return 1.0 - (x[0, 0] - x[1, 0])

    t_in = t_out = None
    prev = overlap()
    while t_out is None:
        sim.run(steps=1)
        cur = overlap()
        if t_in is None and cur > 0 >= prev:
            t_in = sim.time - dt * cur / (cur - prev)  # linear interpolation of the crossing
        elif t_in is not None and cur <= 0 < prev:
            t_out = sim.time - dt * cur / (cur - prev)
        prev = cur
        assert sim.time < 1.0
    v = sim.velocities()[0]
    return (v[0, 0] - v[1, 0]) / v0, t_out - t_in


def test_binary_collision_restitution_contact_time_and_order(device):
    k, gamma, mu, v0 = 2.5e4, 33.0, 0.5, 2.0
    e_true, tc_true = _collision_truth(k, gamma, mu, v0)
    assert tc_true < contact_time(k, gamma, mu)  # the clamp ends the contact early
    dts = [5e-4, 2.5e-4, 1.25e-4, 6.25e-5]  # t_c/28 ... t_c/227
    err_e, err_t = [], []
    for dt in dts:
        e, tc = _collision_sim(device, dt, v0)
        err_e.append(abs(e - e_true))
        err_t.append(abs(tc - tc_true))
    p_e = np.polyfit(np.log(dts), np.log(err_e), 1)[0]
    p_t = np.polyfit(np.log(dts), np.log(err_t), 1)[0]
    # measured orders (docs/validation.md): the 3/4-1/4 position update is first order, so both
    # errors must at least halve per halving of dt (order >= 0.8 allows the fit's curvature)
    assert p_e > 0.8 and p_t > 0.8, (p_e, p_t, err_e, err_t)
    # first order with measured constants err_e ~ 170 dt and err_t ~ 0.35 dt (docs/validation.md):
    # at dt = t_c/227 that is 1.6% and 0.15%; the bounds allow the contact-phase scatter of
    # the discrete steps (errors at neighbouring dt differ by up to a factor 1.6 from the line)
    assert err_e[-1] < 0.025 * e_true and err_t[-1] < 0.0025 * tc_true, (err_e, err_t)


@pytest.mark.parametrize("scheme,bound", [("trapezoid", 0.08), ("symplectic_euler", 0.015)])
def test_other_drifts_converge_to_the_same_collision(device, scheme, bound):
    # same truth, same cost per step; measured errors at dt = 5e-4 (t_c/28): paper +0.106,
    # trapezoid +0.073, symplectic Euler +0.010 (docs/validation.md); bounds ~10% above them
    k, gamma, mu, v0 = 2.5e4, 33.0, 0.5, 2.0
    e_true, tc_true = _collision_truth(k, gamma, mu, v0)
    e, tc = _collision_sim(device, 5e-4, v0, scheme=scheme)
    assert abs(e - e_true) < bound
    assert abs(tc - tc_true) < 1.5e-4  # all are first order in t_c: ~0.3 dt
