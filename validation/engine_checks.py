"""Print the measured values behind docs/validation.md's engine table.

    PYTHONPATH=. python validation/engine_checks.py [--device cpu]

Each check is the one the unit tests assert (tests/test_integrate.py, tests/test_simulation.py,
tests/test_contact.py); this script prints the numbers, the expected values and the
tolerances, so that the table in docs/validation.md can be regenerated.
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import warp as wp  # noqa: E402

wp.config.quiet = True

from conftest import tiny  # noqa: E402
from test_integrate import _collision_sim, _collision_truth, _tray_fit, grains  # noqa: E402
from test_simulation import dense_bed_ek_minus_tk  # noqa: E402

from warpgran import Simulation  # noqa: E402
from warpgran.config import OMEGA  # noqa: E402


def ou(device):
    R = 20_000
    cfg = tiny("drive.A0=0", "grains.polydispersity=0", f"run.realisations={R}", L=6.0)
    sim = Simulation(cfg, device=device, relax=False, scenes=[grains([[3.0, 3.0]])] * R)
    sim.run(steps=1000)
    v0 = sim.velocities()[:, 0]
    sim.run(steps=40)
    v1 = sim.velocities()[:, 0]
    var = v0.var(axis=0)
    rho = np.sum(v0 * v1, axis=0) / np.sum(v0 * v0, axis=0)
    want = math.exp(-20 * 40 * cfg.run.dt)
    print(f"OU variance x, y: {var[0]:.4f} {var[1]:.4f}  expected 2.5 1.25  tol 5*sqrt(2/R) = {5 * math.sqrt(2 / R):.3f} rel")
    print(f"OU lag-40 autocorrelation x, y: {rho[0]:.4f} {rho[1]:.4f}  expected {want:.4f}  tol {5 * (1 - want**2) / math.sqrt(R):.4f}")


def tray(device):
    m, g, A0, dt = 1.0, 20.0, 1.0, 1e-3
    amp_true = A0 * OMEGA / math.sqrt(1 + (OMEGA * m / g) ** 2)
    phase_true = math.atan(OMEGA * m / g)
    for tt in ("start", "midpoint"):
        amp, ph = _tray_fit(device, tt, dt)
        print(f"tray response ({tt}): amplitude {amp:.6f} vs {amp_true:.6f} (rel {amp / amp_true - 1:+.2e}); "
              f"phase error {ph - phase_true:+.3e} rad (w dt/2 = {OMEGA * dt / 2:.3e})")


def collision(device):
    e_true, tc_true = _collision_truth(2.5e4, 33.0, 0.5, 2.0)
    print(f"collision truth (scipy DOP853): e = {e_true:.6f}, t_c = {tc_true:.6f}")
    dts = [1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5, 3.125e-5]
    ee, et = [], []
    for dt in dts:
        e, tc = _collision_sim(device, dt, 2.0)
        ee.append(abs(e - e_true))
        et.append(abs(tc - tc_true))
        print(f"  dt = {dt:.3e} (t_c/{tc_true / dt:.0f}): e = {e:.5f} ({e - e_true:+.4f}), "
              f"t_c = {tc:.6f} ({tc - tc_true:+.2e})")
    pe = np.polyfit(np.log(dts[1:5]), np.log(ee[1:5]), 1)[0]
    pt = np.polyfit(np.log(dts[1:5]), np.log(et[1:5]), 1)[0]
    print(f"  measured order (dt = 5e-4 .. 6.25e-5): restitution {pe:.2f}, contact time {pt:.2f}")


def bed():
    per, expected = dense_bed_ek_minus_tk()
    print(f"bed <e_k - t_k> (phi 0.75, A0 1, L 12, 4 realisations x 4 cycles): {per.mean():.4f} "
          f"+- {per.std(ddof=1) / 2:.4f}; expected {expected:.4f} (pi^2 A0^2 = {math.pi**2:.4f})")


def melt():
    from scipy.spatial import cKDTree

    def psi6(x, L):
        pairs = cKDTree(x, boxsize=L).query_pairs(1.25, output_type="ndarray")
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        d -= L * np.round(d / L)
        return abs(np.mean(np.exp(6j * np.arctan2(d[:, 1], d[:, 0]))))

    for t in (0.0, 2.0):
        cfg = tiny("grains.phi=0.75", "run.realisations=3", f"scene.melt_time={t}", L=20.0)
        x = Simulation(cfg).positions()
        print(f"relaxed phi = 0.75 bed, scene.melt_time = {t}: global |psi_6| per realisation "
              + ", ".join(f"{psi6(x[g], 20.0):.3f}" for g in range(3)))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    ou(a.device)
    tray(a.device)
    collision(a.device)
    bed()
    melt()
