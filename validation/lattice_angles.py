"""The pi/4 anomaly of the verdict campaign (issue 32 item 4; docs/reproduction.md, "The pi/4 anomaly").

    python validation/lattice_angles.py docs/data/campaign_part1.h5 docs/data/campaign_part2_{1,2,3,4}.h5 \
        docs/data/lattice_angles_{1,2,3,4}.h5 --json docs/data/lattice_angles.json --figure docs/fig_pi4_anomaly_h200.png

At phi = 0.75, A0 = 1.5 (the condition, ``--phi``, ``--A0``) from the pooled campaign results:
1. the tail average F_r over d in [4, 8] at every alpha the results hold, and fits of its
   angular dependence with nested sets of harmonics cos(2 n alpha) (the paper's cos^2 alpha is
   the first two), each with chi^2, dof and p (:func:`warpgran.measure.analysis.angular.harmonic_fit`);
2. the bed's hexatic director theta_6 per realisation over the measured cycles, where the
   results recorded it (``bond_order_series`` column 3: the lattice-angle pieces), its
   distribution, and its mean at each alpha (does the pinned pair turn the lattice?);
3. the lattice test: at each alpha the slope of the realisations' F_r on their directors
   (through sin(6 theta_6)/6, :func:`lattice_test`),
   against what it would be were the angular dependence (all of it, or its cos 4 alpha part)
   riding on the lattice (:func:`warpgran.measure.analysis.angular.riding_test`).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "validation"))

import verdict

from warpgran.config.loading import load_config
from warpgran.measure.analysis import angular
from warpgran.measure.analysis import long_range as lr
from warpgran.measure.schema import PAIR_COLUMNS

#: the harmonic sets fitted, in the order reported (0: the constant; 2: the paper's cos^2 alpha)
FITS = ((0, 2), (0, 2, 4), (0, 2, 6), (0, 2, 4, 6), (0, 2, 4, 8))


def tails(records: list[dict], phi: float, A0: float, lo: float, hi: float) -> dict:
    """{alpha: (tail F_r, error, realisations)} of the condition, the points' realisations pooled."""
    curves, _ = verdict.curves_by_condition(records)
    if (phi, A0) not in curves:
        raise SystemExit(f"lattice_angles.py: no fixed-pair points at phi = {phi}, A0 = {A0} in the results")
    out = {}
    for a, c in sorted(curves[(phi, A0)].items()):
        ta = lr.tail_average(c["d"], c["F_r"], c["F_r_err"], lo, hi)
        window = (c["d"] >= lo) & (c["d"] <= hi)
        out[a] = (ta["F"], ta["F_err"], int(np.min(c["R"][window])))
    return out


def directors(records: list[dict], phi: float, A0: float) -> dict:
    """Per realisation of the condition's points that recorded the director: alpha, d, F_r (its
    time mean [m0 sigma_g / tau^2]), theta_6 [rad], |Psi_6| and the director's wander [rad]."""
    col_n, col_F = PAIR_COLUMNS.index("count"), PAIR_COLUMNS.index("F_r")
    rows = {k: [] for k in ("alpha", "d", "F_r", "theta", "order", "wander")}
    for rec in records:
        c = rec["config"]
        if (c["inclusions"]["mode"] != "fixed" or rec.get("bond_order_series") is None
                or (c["grains"]["phi"], c["drive"]["A0"]) != (phi, A0)):
            continue
        cfg = load_config(c)
        h = angular.hexatic_director(rec["bond_order_series"], cfg.run.transient_cycles * cfg.steps_per_cycle)
        pf = np.asarray(rec["pair_forces"], dtype=np.float64)
        n = len(pf)
        rows["alpha"] += [cfg.inclusions.alpha] * n
        rows["d"] += [cfg.inclusions.d] * n
        rows["F_r"] += list(pf[:, col_F] / pf[:, col_n])
        rows["theta"] += list(h["theta"])
        rows["order"] += list(h["order"])
        rows["wander"] += list(h["wander"])
    return {k: np.asarray(v) for k, v in rows.items()}


def lattice_test(dirs: dict, fit: dict) -> dict:
    """The slopes dF_r/dtheta_6 per alpha against the two riding predictions of a harmonic fit.

    The regressor is u = sin(6 theta_6)/6, not theta_6 itself: u = theta_6 for a small turn (so
    the slope is dF/dtheta_6 there), and u is periodic and odd like the lattice's turn, so a
    realisation whose director sits near the +-30 degree branch cut (the same lattice either
    side) has no leverage instead of the most.
    """
    per = []
    for a in sorted(set(dirs["alpha"].tolist())):
        m = dirs["alpha"] == a
        s = angular.director_slope(dirs["F_r"][m], np.sin(6.0 * dirs["theta"][m]) / 6.0, dirs["d"][m])
        c4 = dict(zip(fit["harmonics"], fit["c"])).get(4, 0.0)
        per.append({"alpha": a, **s, "theta_mean": float(np.mean(dirs["theta"][m])),
                    "theta_mean_err": float(np.std(dirs["theta"][m], ddof=1) / math.sqrt(m.sum())),
                    "riding_all": -angular.harmonic_slope(a, fit),
                    "riding_cos4": -angular.harmonic_slope(a, {"harmonics": [4], "c": [c4]})})
    out = {"per_alpha": per}
    for name in ("riding_all", "riding_cos4"):
        out[name] = angular.riding_test([p["slope"] for p in per], [p["slope_err"] for p in per],
                                        [p[name] for p in per])
    return out


def report(t: dict, fits: list[dict], dirs: dict, test: dict) -> None:
    print("alpha [deg]   tail F_r [4, 8]   realisations")
    for a, (F, e, R) in t.items():
        print(f"{math.degrees(a):10.1f}   {F:+.3f} +- {e:.3f}   {R}")
    print("\nharmonics      chi^2   dof   p          coefficients (c_0, c_2, ...)")
    for f in fits:
        cs = ", ".join(f"{c:+.3f} +- {e:.3f}" for c, e in zip(f["c"], f["c_err"]))
        print(f"{f['harmonics']!s:14s} {f['chi2']:7.1f} {f['dof']:4d}   {f['p']:.2e}   {cs}")
    if len(dirs["theta"]) == 0:
        print("\nno realisation recorded the hexatic director")
        return
    th = np.degrees(dirs["theta"])
    print(f"\nhexatic director over {len(th)} realisations: mean {th.mean():+.2f} deg, sd {th.std(ddof=1):.2f} deg, "
          f"|theta_6| > 15 deg in {np.mean(abs(th) > 15):.1%}; |Psi_6| {dirs['order'].mean():.3f} "
          f"(sd {dirs['order'].std(ddof=1):.3f}); wander within a realisation {np.degrees(dirs['wander']).mean():.2f} deg")
    print("\nalpha [deg]   theta_6 [deg]      dF_r/dtheta_6 [per deg]   riding (all)   riding (cos 4)")
    for p in test["per_alpha"]:
        r = math.pi / 180
        print(f"{math.degrees(p['alpha']):10.1f}   {math.degrees(p['theta_mean']):+.2f} +- "
              f"{math.degrees(p['theta_mean_err']):.2f}   {p['slope'] * r:+.4f} +- {p['slope_err'] * r:.4f}"
              f"         {p['riding_all'] * r:+.4f}        {p['riding_cos4'] * r:+.4f}")
    for name in ("riding_all", "riding_cos4"):
        k = test[name]
        print(f"{name}: k = {k['k']:+.3f} +- {k['k_err']:.3f} (riding is k = 1: {k['k_z']:+.1f} s.e.; "
              f"0: {k['k_zero_z']:+.1f} s.e.), s_0 = {k['s0'] * math.pi / 180:+.4f} +- "
              f"{k['s0_err'] * math.pi / 180:.4f} per deg, chi^2 {k['chi2']:.1f} for {k['dof']} dof")


def figure(t: dict, fits: list[dict], dirs: dict, test: dict, path: str, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 5.2))
    a = np.array(list(t))
    F, e = np.array([v[0] for v in t.values()]), np.array([v[1] for v in t.values()])
    ax[0].errorbar(np.degrees(a), F, e, fmt="o", color="k", capsize=3, label="tail average, d in [4, 8]")
    grid = np.linspace(0, math.pi / 2, 181)
    for f, style in zip(fits[:2], ("--", "-")):
        model = sum(c * np.cos(k * grid) for k, c in zip(f["harmonics"], f["c"]))
        ax[0].plot(np.degrees(grid), model, style,
                   label=f"harmonics {f['harmonics']}: chi2 {f['chi2']:.0f} / {f['dof']} dof")
    ax[0].set(xlabel="alpha [deg] (pair axis to the shaking axis)", ylabel="F_r tail [m0 sigma_g / tau^2]",
              xticks=range(0, 91, 15))
    below = {"fontsize": 8, "loc": "upper center", "bbox_to_anchor": (0.5, -0.16)}  # legends cover no data
    ax[0].legend(**below)
    if len(dirs["theta"]):
        ax[1].hist(np.degrees(dirs["theta"]), bins=np.arange(-30, 31, 2.5), color="0.5")
        ax[1].set(xlabel="hexatic director theta_6 [deg] (bonds to the shaking axis, mod 60)",
                  ylabel="realisations", xlim=(-30, 30))
        r = math.pi / 180
        p = test["per_alpha"]
        pa = np.degrees([x["alpha"] for x in p])
        ax[2].errorbar(pa, [x["slope"] * r for x in p], [x["slope_err"] * r for x in p], fmt="o", color="k",
                       capsize=3, label="measured")
        ax[2].plot(pa, [x["riding_all"] * r for x in p], "s--", mfc="none", label="if all of F(alpha) rode the lattice")
        ax[2].plot(pa, [x["riding_cos4"] * r for x in p], "^:", mfc="none", label="if its cos 4 alpha part did")
        ax[2].axhline(0, color="0.7", lw=0.8)
        ax[2].set(xlabel="alpha [deg]", ylabel="dF_r / d(sin 6 theta_6 / 6) [m0 sigma_g / tau^2 per deg]", xticks=range(0, 91, 15))
        ax[2].legend(**below)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=150)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="validation/lattice_angles.py", description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="campaign result files or verdict archives (pooled point by point)")
    ap.add_argument("--phi", type=float, default=0.75)
    ap.add_argument("--A0", type=float, default=1.5)
    ap.add_argument("--json", help="write the numbers here (e.g. docs/data/lattice_angles.json)")
    ap.add_argument("--figure", help="draw the three panels here (PNG)")
    ap.add_argument("--title", default="", help="the figure's provenance line (card, date, results)")
    args = ap.parse_args(argv)
    for p in args.results:
        if not Path(p).is_file():
            ap.error(f"results: {p} is not a file")
    records = verdict.read_records(args.results)
    t = tails(records, args.phi, args.A0, 4.0, 8.0)
    a = list(t)
    F, e = [v[0] for v in t.values()], [v[1] for v in t.values()]
    fits = [angular.harmonic_fit(a, F, e, h) for h in FITS if len(h) < len(a)]
    dirs = directors(records, args.phi, args.A0)
    best = next((f for f in fits if f["harmonics"] == [0, 2, 4]), fits[-1])
    test = lattice_test(dirs, best) if len(dirs["theta"]) else {"per_alpha": []}
    report(t, fits, dirs, test)
    if args.json:
        th = dirs["theta"]
        out = {"date": date.today().isoformat(),
               "command": "python validation/lattice_angles.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:])),
               "phi": args.phi, "A0": args.A0, "tail_window": [4.0, 8.0],
               "tails": [{"alpha": k, "F_r_tail": v[0], "F_r_tail_err": v[1], "realisations": v[2]} for k, v in t.items()],
               "fits": [{k: v for k, v in f.items() if k != "model"} for f in fits],
               "director": {"realisations": len(th),
                            "theta_mean": float(np.mean(th)) if len(th) else None,
                            "theta_sd": float(np.std(th, ddof=1)) if len(th) > 1 else None,
                            "histogram_deg": np.histogram(np.degrees(th), bins=np.arange(-30, 31, 5))[0].tolist(),
                            "order_mean": float(np.mean(dirs["order"])) if len(th) else None,
                            "wander_mean": float(np.mean(dirs["wander"])) if len(th) else None},
               "lattice_test": test}
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
        print("wrote", args.json)
    if args.figure:
        figure(t, fits, dirs, test, args.figure, f"phi = {args.phi}, A0 = {args.A0}: {args.title}")
        print("wrote", args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
