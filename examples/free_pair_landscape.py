"""Where a free pair of intruders spends its time: the landscape -ln P(r_x, r_y) and P(d).

    python examples/free_pair_landscape.py --out landscape.png       # a few minutes on a CPU

Two free intruders in the default bed (docs/model.md), started at a surface gap uniform in
[d_min, d_max]; their separation r = X_a - X_b is histogrammed once per tray cycle
(docs/observables.md, pair_landscape and pair_polar). The landscape is -ln P(r_x, r_y) [P in
sigma_g^-2]; P(d) is its average over angles at fixed surface gap d = r - 1.5, with
jackknife errors over the realisations. Short runs give a noisy picture: the paper sampled
1e6 to 6e6 cycles per condition.
"""

import argparse


from warpgran.config import loading
from warpgran.measure import analysis as an
from warpgran.measure.observables.measurement import Measurement


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--L", type=float, default=16.0, help="box side [sigma_g]")
    ap.add_argument("--realisations", type=int, default=16, help="independent realisations")
    ap.add_argument("--cycles", type=int, default=20, help="measured tray cycles (one sample each)")
    ap.add_argument("--transient", type=int, default=2, help="tray cycles discarded first")
    ap.add_argument("--dt", type=float, default=1e-3, help="time step [tau]")
    ap.add_argument("--d-min", type=float, default=1.0, help="smallest initial surface gap [sigma_g]")
    ap.add_argument("--d-max", type=float, default=4.0, help="largest initial surface gap [sigma_g]")
    ap.add_argument("--device", default="auto", help="warp device")
    ap.add_argument("--out", default=None, help="also draw the landscape (PNG)")
    a = ap.parse_args(argv)

    cfg = loading.load_config({"inclusions": {"mode": "free", "d_min": a.d_min, "d_max": a.d_max}},
                         overrides=[f"box.L={a.L}", f"run.realisations={a.realisations}", f"run.cycles={a.cycles}",
                                    f"run.transient_cycles={a.transient}", f"run.dt={a.dt}", f"run.device={a.device}"])
    res = Measurement(cfg, range(cfg.run.realisations)).advance().results()
    rad = an.radial_density(res["pair_polar"], cfg.box.L)
    seen = rad["P"] > 0
    print(f"free pair, phi = {cfg.grains.phi}, A0 = {cfg.drive.A0}, L = {a.L:g}: {rad['samples']:.0f} samples")
    print("  d [sigma_g]   P(d) [sigma_g^-2]   (ideal gas: 1/L^2 = %.4f)" % (1 / cfg.box.L ** 2))
    for d, P, e in list(zip(rad["d"][seen], rad["P"][seen], rad["P_err"][seen]))[:12]:
        print(f"  {d:9.2f}   {P:.4f} +- {e:.4f}")
    if a.out:
        from warpgran.tools import figures

        h = an.coarsen_landscape(res["pair_landscape"], an.display_factor(res["pair_landscape"], 5.0))
        dens = an.landscape_density(h, cfg.box.L)
        figures.fig_landscape([dens], [f"phi = {cfg.grains.phi}, A0 = {cfg.drive.A0}, bin {dens['bin']:.2g}"]).savefig(
            a.out, dpi=120)
        print(f"wrote {a.out}")
    return rad


if __name__ == "__main__":
    main()
