"""Reference cases with a closed form or an independent solution, shared by tests/ and validation/.
One free grain (an Ornstein-Uhlenbeck velocity), one grain dragged by the tray, a binary collision
against its ODE, and a dense bed that moves with the tray as one body.

The unit tests (tests/test_integrate.py, tests/test_simulation.py) assert on these cases and
validation/engine_checks.py prints their numbers for docs/validation.md, so both read the same
code. Each function runs the engine and returns what was measured beside what theory expects;
the tolerances stay with the tests, where their origin is stated. Units are the paper's: tray
period tau, grain diameter sigma_g, grain mass m0.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.sections import OMEGA
from ..config.loading import Config, load_config
from .scene import SceneState


def small_config(*overrides: str, L: float = 10.0) -> Config:
    """A small validated config for fast checks: box L x L (default 10), dt = 5e-4, no transient,
    one measured cycle, 2 realisations, on the CPU; ``overrides`` are ``section.key=value``."""
    base = [f"box.L={L}", "run.dt=5e-4", "run.transient_cycles=0", "run.cycles=1", "run.realisations=2",
            "run.device=cpu"]
    return load_config(None, base + list(overrides))


def grains(x, diameter: float = 1.0, gamma: float | None = None) -> SceneState:
    """A scene of unit-density grains at positions ``x`` (n, 2) [sigma_g]: mass diameter^3 [m0],
    substrate friction 20 diameter^2 (docs/model.md's gamma_s scaling) unless ``gamma`` is given."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    d = np.full(n, diameter)
    return SceneState(x=x, diameter=d, mass=d**3, gamma=np.full(n, 20.0) * d**2 if gamma is None else np.full(n, gamma),
                      tray=np.ones(n), n_incl=0)


def free_grain_ou(device: str, realisations: int = 20_000, lag: int = 40) -> dict:
    """One grain per realisation, no tray: its velocity is an exact OU process.

    m dv = -gamma v dt + sqrt(2 Lambda_a) dW_a gives <v_a^2> = Lambda_a / (gamma m) (2.5 and 1.25
    for the default Lambda_x = 50, Lambda_y = 25, gamma = 20, m = 1) and a lag correlation
    exp(-gamma lag dt / m). Returns ``var`` (2,), ``var_expected`` (2,), ``rho`` (2,),
    ``rho_expected``, ``corr_xy`` (the x-y correlation, 0 in theory) and ``realisations``.
    """
    from .simulation import Simulation

    cfg = small_config("drive.A0=0", "grains.polydispersity=0", f"run.realisations={realisations}", L=6.0)
    sim = Simulation(cfg, device=device, relax=False, scenes=[grains([[3.0, 3.0]])] * realisations)
    m, g = 1.0, 20.0
    sim.run(steps=1000)  # 10 relaxation times m/gamma: the start v = 0 is forgotten to e^-20
    v0 = sim.velocities()[:, 0]
    sim.run(steps=lag)
    v1 = sim.velocities()[:, 0]
    return {"var": v0.var(axis=0),
            "var_expected": np.array([cfg.noise.Lambda_x, cfg.noise.Lambda_y]) / (g * m),
            "rho": np.sum(v0 * v1, axis=0) / np.sum(v0 * v0, axis=0),
            "rho_expected": math.exp(-g * lag * cfg.run.dt / m),
            "corr_xy": float(np.corrcoef(v0[:, 0], v0[:, 1])[0, 1]), "realisations": realisations}


def tray_response_truth(m: float = 1.0, gamma: float = 20.0, A0: float = 1.0) -> tuple[float, float]:
    """(amplitude [sigma_g/tau], phase lag [rad]) of m dv/dt = -gamma (v - A0 w sin wt) in steady
    state: v = A0 w / sqrt(1 + (w m/gamma)^2) sin(wt - phi), tan phi = w m / gamma."""
    return A0 * OMEGA / math.sqrt(1 + (OMEGA * m / gamma) ** 2), math.atan(OMEGA * m / gamma)


def tray_response(device: str, tray_time: str, dt: float) -> tuple[float, float]:
    """Measured (amplitude, phase lag) of one noiseless grain on the tray (A0 = 1, float64),
    from a least-squares sine fit to 50 velocity samples over the fourth cycle; compare
    :func:`tray_response_truth`. ``tray_time`` is ``integrator.tray_time``."""
    from .simulation import Simulation

    cfg = small_config("noise.Lambda_x=0", "noise.Lambda_y=0", "drive.A0=1.0", "grains.polydispersity=0",
                       f"run.dt={dt}", f"integrator.tray_time={tray_time}", "run.precision=float64",
                       "run.realisations=1", L=6.0)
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


def collision_truth(k: float, gamma: float, mu: float, v0: float) -> tuple[float, float]:
    """(restitution, contact time [tau]) of mu r'' = max(0, k (1 - r) - gamma r') from touch
    (r = 1, r' = -v0) to separation, by scipy's DOP853 at rtol 1e-12: the independent solution
    of the contact law of one head-on collision of reduced mass mu."""
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        r, u = y
        return [u, max(0.0, k * (1 - r) - gamma * u) / mu]

    def leave(t, y):
        return y[0] - 1.0
    leave.terminal, leave.direction = True, 1
    sol = solve_ivp(rhs, (0, 1.0), [1.0, -v0], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=leave, max_step=1e-4)
    return sol.y_events[0][0][1] / v0, sol.t_events[0][0]


def collision(device: str, dt: float, v0: float, scheme: str = "paper") -> tuple[float, float]:
    """Measured (restitution, contact time [tau]) of two unit grains meeting head on at relative
    speed ``v0`` [sigma_g/tau], no noise, tray or substrate, float64, neighbours rebuilt every
    step; the crossings of touch are interpolated linearly within a step. Compare
    :func:`collision_truth` with the config's k and gamma and mu = 1/2."""
    from .simulation import Simulation

    cfg = small_config("noise.Lambda_x=0", "noise.Lambda_y=0", "drive.A0=0", "substrate.gamma_s=0",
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
        if sim.time >= 1.0:
            raise RuntimeError(f"collision: the grains did not separate within one tray period at dt = {dt}")
    v = sim.velocities()[0]
    return (v[0, 0] - v[1, 0]) / v0, t_out - t_in


def dense_bed_ek_minus_tk(A0: float = 1.0, p: float = 0.1, gs: float = 20.0) -> tuple[np.ndarray, float]:
    """Measured <e_k - t_k> per realisation of a dense bed, and its rigid-body prediction.

    e_k - t_k = (M/2N) |V_cm|^2. A dense bed moves with the tray as one body of mass
    sum sigma^3 and drag gamma_s sum sigma^2, whose steady response has <|V_cm|^2> =
    (A0 w)^2 / (2 (1 + (w/kappa)^2)), kappa = gamma_s <sigma^2>/<sigma^3>; with
    M/N = <sigma^3> = 1 + p^2 this is (1 + p^2) pi^2 A0^2 / (1 + (w/kappa)^2) = 0.919 pi^2 A0^2
    at p = 0.1 (so "near pi^2 A0^2" means 8% below), plus the centre-of-mass noise
    (Lambda_x + Lambda_y)/(2 gamma_s <sigma^2> N) = 1.4e-2 for N = 130. phi = 0.75, L = 12,
    4 realisations, 2 cycles of transient, then 4 cycles sampled at 40 phases each.
    Units [m0 sigma_g^2 / tau^2].
    """
    from .simulation import Simulation

    cfg = small_config(f"drive.A0={A0}", "grains.phi=0.75", "run.realisations=4", "run.dt=5e-4", L=12.0)
    sim = Simulation(cfg)
    sim.run(cycles=2)
    N = sim.n
    kappa = gs * (1 + p * p / 3) / (1 + p * p)
    expected = (1 + p * p) * math.pi**2 * A0**2 / (1 + (OMEGA / kappa) ** 2)
    expected += (cfg.noise.Lambda_x + cfg.noise.Lambda_y) / (2 * gs * (1 + p * p / 3) * N)
    samples = []
    for _ in range(4 * 40):  # 4 cycles, 40 phases each
        sim.run(steps=cfg.steps_per_cycle // 40)
        ek, tk = sim.grain_kinetic_energies()
        samples.append(ek - tk)
    return np.array(samples).mean(axis=0), expected  # (R,), scalar
