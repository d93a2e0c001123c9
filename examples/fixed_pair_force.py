"""The radial and tangential force between two fixed intruders at one surface gap, with errors.

    python examples/fixed_pair_force.py                      # d = 0, alpha = 0: about a minute on a CPU
    python examples/fixed_pair_force.py --d 1.0 --alpha 90 --realisations 16 --cycles 20

Two intruders held at surface gap d and angle alpha to the shaking axis in the default bed
(phi = 0.75, A0 = 1.5, docs/model.md); R independent realisations advance together. The force
is the time average over every step after the transient (docs/observables.md, pair_forces), and
its error the standard error across the realisations, each realisation's time average one
independent sample (so it is honest about the time correlation within a realisation).
F_r < 0 is attraction [m0 sigma_g / tau^2].
"""

import argparse
import math

from warpgran.config import loading
from warpgran.measure.analysis.forces import pair_force_stats
from warpgran.measure.observables.measurement import Measurement


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--d", type=float, default=0.0, help="surface gap [sigma_g]")
    ap.add_argument("--alpha", type=float, default=0.0, help="angle to the shaking axis [degrees]")
    ap.add_argument("--L", type=float, default=16.0, help="box side [sigma_g]")
    ap.add_argument("--realisations", type=int, default=8, help="independent realisations (error bars across them)")
    ap.add_argument("--cycles", type=int, default=10, help="measured tray cycles")
    ap.add_argument("--transient", type=int, default=2, help="tray cycles discarded first")
    ap.add_argument("--dt", type=float, default=1e-3, help="time step [tau]")
    ap.add_argument("--device", default="auto", help="warp device")
    a = ap.parse_args(argv)

    cfg = loading.load_config({"inclusions": {"mode": "fixed", "d": a.d, "alpha": math.radians(a.alpha)}},
                         overrides=[f"box.L={a.L}", f"run.realisations={a.realisations}", f"run.cycles={a.cycles}",
                                    f"run.transient_cycles={a.transient}", f"run.dt={a.dt}", f"run.device={a.device}"])
    results = Measurement(cfg, range(cfg.run.realisations)).advance().results()
    s = pair_force_stats(results["pair_forces"], results["pair_force_blocks"])
    print(f"fixed pair, d = {a.d:g} sigma_g, alpha = {a.alpha:g} deg, phi = {cfg.grains.phi}, A0 = {cfg.drive.A0}, "
          f"L = {a.L:g}: {s['R']} realisations x {a.cycles} cycles ({s['samples']:.0f} samples)")
    print(f"  F_r = {s['F_r']:+.3f} +- {s['F_r_err']:.3f}   F_t = {s['F_t']:+.3f} +- {s['F_t_err']:.3f}   "
          f"[m0 sigma_g / tau^2, standard error {'across realisations' if s['R'] >= 4 else 'of time blocks'}]")
    return s


if __name__ == "__main__":
    main()
