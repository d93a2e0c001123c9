"""Print the measured values behind docs/validation.md's engine table.

    PYTHONPATH=. python validation/engine_checks.py [--device cpu]

Each check is the one the unit tests assert (tests/test_integrate.py, tests/test_simulation.py,
tests/test_contact.py), run by the same code (:mod:`warpgran.reference`); this script prints the
numbers, the expected values and the tolerances, so that the table in docs/validation.md can be
regenerated.
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

wp.config.quiet = True

from warpgran.engine.simulation import Simulation  # noqa: E402
from warpgran.config.sections import OMEGA  # noqa: E402
from warpgran.engine.reference import (collision, collision_truth, dense_bed_ek_minus_tk, free_grain_ou,
    small_config, tray_response, tray_response_truth)


def ou(device):
    o = free_grain_ou(device, realisations=20_000, lag=40)
    R, var, rho, want = o["realisations"], o["var"], o["rho"], o["rho_expected"]
    print(f"OU variance x, y: {var[0]:.4f} {var[1]:.4f}  expected 2.5 1.25  tol 5*sqrt(2/R) = {5 * math.sqrt(2 / R):.3f} rel")
    print(f"OU lag-40 autocorrelation x, y: {rho[0]:.4f} {rho[1]:.4f}  expected {want:.4f}  tol {5 * (1 - want**2) / math.sqrt(R):.4f}")


def tray(device):
    dt = 1e-3
    amp_true, phase_true = tray_response_truth(m=1.0, gamma=20.0, A0=1.0)
    for tt in ("start", "midpoint"):
        amp, ph = tray_response(device, tt, dt)
        print(f"tray response ({tt}): amplitude {amp:.6f} vs {amp_true:.6f} (rel {amp / amp_true - 1:+.2e}); "
              f"phase error {ph - phase_true:+.3e} rad (w dt/2 = {OMEGA * dt / 2:.3e})")


def collision(device):
    e_true, tc_true = collision_truth(2.5e4, 33.0, 0.5, 2.0)
    print(f"collision truth (scipy DOP853): e = {e_true:.6f}, t_c = {tc_true:.6f}")
    dts = [1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5, 3.125e-5]
    ee, et = [], []
    for dt in dts:
        e, tc = collision(device, dt, 2.0)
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
        cfg = small_config("grains.phi=0.75", "run.realisations=3", f"scene.melt_time={t}", L=20.0)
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
