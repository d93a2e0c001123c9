"""The relative diffusion of a free pair, and the bias a start at a fixed gap leaves in P(d).

    python validation/pair_diffusion.py measure PHI A0 [--realisations 4] [--cycles 320]
    python validation/pair_diffusion.py bias [--D 0.025] [--t0 192] [--T 5860]

``measure`` runs ``configs/paper/fig02_landscape.toml`` at (PHI, A0) on the CPU with the pair
started at the paper's gap d uniform in [4, 7]. After 16 cycles of warm-up it records
r = X_a - X_b (unwrapped) once a cycle, then prints the 2D mean squared displacement and
D = MSD / (4 t) at lags of 16 to 128 cycles, with errors across realisations.

``bias`` is the closed form for pure relative diffusion (no interaction) on the L x L torus. It
starts from the paper's distribution of r (r = d + 1.5 uniform in [5.5, 8.5], angle uniform) and
averages the density over [t0, t0 + T] cycles, in Fourier modes on a 512^2 grid. It prints
-ln(P(d) / P(inf)) in bins of 0.5: 0 for an unbiased start. docs/reproduction.md, "The free
pair's start", has both.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CONFIG = ROOT / "configs" / "paper" / "fig02_landscape.toml"


def measure(phi: float, A0: float, realisations: int, cycles: int) -> dict:
    from warpgran.engine.simulation import Simulation
    from warpgran.ensemble.sweep import load_ensemble

    ens = load_ensemble(CONFIG, [f"sweep.grains.phi=[{phi}]", f"sweep.drive.A0=[{A0}]", "run.device=cpu",
                                 f"run.realisations={realisations}", 'inclusions.start="gap"',
                                 "inclusions.d_min=4.0", "inclusions.d_max=7.0"])
    sim = Simulation(ens.points[0].cfg, realisations=range(realisations), device="cpu")
    sim.run(cycles=16)  # the bed's first cycles after the start
    traj = []
    for _ in range(cycles):
        sim.run(cycles=1)
        x = sim.positions(unwrapped=True)
        traj.append(x[:, 0, :] - x[:, 1, :])
    traj = np.array(traj)  # (cycles, R, 2)
    out = {"phi": phi, "A0": A0, "realisations": realisations, "cycles": cycles, "lags": {}}
    for lag in (16, 32, 64, 128):
        if lag < cycles:
            d = traj[lag:] - traj[:-lag]
            per = (d**2).sum(-1).mean(0) / (4 * lag)  # D of each realisation
            out["lags"][lag] = {"D": float(per.mean()), "D_err": float(per.std(ddof=1) / np.sqrt(per.size)),
                                "x_over_y": float((d[..., 0] ** 2).mean() / (d[..., 1] ** 2).mean())}
    return out


def bias(D: float, t0: float, T: float, L: float = 32.0, n: int = 512) -> dict:
    h = L / n
    x = (np.arange(n) - n // 2) * h
    R = np.hypot(*np.meshgrid(x, x, indexing="ij"))
    p0 = np.where((R >= 5.5) & (R < 8.5), 1.0 / np.maximum(R, 1e-9), 0.0)  # uniform in r: 1/r per area
    p0 /= p0.sum() * h * h
    k = 2 * np.pi * np.fft.fftfreq(n, d=h)
    a = D * (k[:, None] ** 2 + k[None, :] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(a > 0, (np.exp(-a * t0) - np.exp(-a * (t0 + T))) / (a * T), 1.0)
    ratio = np.fft.fftshift(np.real(np.fft.ifft2(np.fft.fft2(np.fft.ifftshift(p0)) * f))) * L * L
    d = R - 1.5
    return {lo: float(-np.log(ratio[(d >= lo) & (d < lo + 0.5)].mean())) for lo in np.arange(0.0, 13.5, 0.5)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    m = sub.add_parser("measure")
    m.add_argument("phi", type=float)
    m.add_argument("A0", type=float)
    m.add_argument("--realisations", type=int, default=4)
    m.add_argument("--cycles", type=int, default=320)
    b = sub.add_parser("bias")
    b.add_argument("--D", type=float, default=0.025, help="relative diffusion coefficient [sigma_g^2 / cycle]")
    b.add_argument("--t0", type=float, default=192.0, help="transient [cycles]")
    b.add_argument("--T", type=float, default=5860.0, help="measured cycles")
    args = ap.parse_args(argv)
    if args.what == "measure":
        print(json.dumps(measure(args.phi, args.A0, args.realisations, args.cycles), indent=1))
    else:
        for lo, v in bias(args.D, args.t0, args.T).items():
            print(f"d = {lo:4.1f}  -ln(P/P_inf) = {v:+.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
