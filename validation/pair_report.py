"""The numbers docs/reproduction.md quotes for Figs. 2-9 and Table I, from ensemble result files.

    python validation/pair_report.py --free results/fig02_gpu.h5 --fixed results/tab1_gpu.h5 \
        --json docs/data/pair_gpu_h100.json

prints, for every free-pair condition (Figs. 2-5): where -ln(P/P(inf)) is lowest, its value at contact (gap d in [-0.1,
0.1), as analysis.contact_density: pressed inclusions overlap) and in 0.25-wide gap bins to d = 6
(the rings), the contact preference of alpha = 0 over pi/2, the structure along and across the
shaking axis, the Fig. 3 sector at r = 8, alpha = 0, the a/d tail and the conditional angular
densities P_<, P_> at r* = 2; for every fixed-pair curve (Figs. 6-7): F_r and F_t on the grid and
the inverse-square tail; and Table I (warpgran.analysis.effective_temperature_table). Errors:
jackknife over realisations (free pairs, 64 groups; P(inf), a fitted constant, is taken as
exact), weighted least squares for the a/d fit, the standard error across realisations for the
fixed pair's forces.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.measure import analysis as an  # noqa: E402
from warpgran.measure import schema  # noqa: E402
from warpgran.measure.analysis.landscape import polar_bins  # noqa: E402
from warpgran.tools import plot  # noqa: E402

#: the fit ranges of warpgran.plot.render's defaults, so that the numbers are the figures'
TAIL_D_MIN = 3.0
R_STAR = 2.0
#: sectors of the folded angle [rad] that stand for "along" and "across" the shaking axis, and
#: "diagonal" for alpha = pi/4: [40, 50) degrees, centred on it (the window P(d, alpha) uses since
#: the defect fixed in issue 32: [45, 50) before), for Table I's pi/4 rows
ALONG, ACROSS = (0.0, math.radians(15)), (math.radians(75), math.pi / 2)
DIAGONAL = (math.radians(40), math.radians(50))
#: half-width of the contact window in the gap [sigma_g], as analysis.contact_density's default
CONTACT_W = 0.1


def _sector_density(pol: np.ndarray, L: float, r_lo: float, r_hi: float, a_lo: float, a_hi: float):
    """Counts per realisation, samples per realisation and area of the region r in [r_lo, r_hi)
    (centre distance), folded alpha in [a_lo, a_hi): the polar bins whose lower edges lie in it
    (a region must hold at least one bin's lower edge, else its area is 0 and its density NaN)."""
    r_edges, a_edges = polar_bins(pol, L)
    ri = (r_edges[:-1] >= r_lo - 1e-9) & (r_edges[:-1] < r_hi - 1e-9)
    ai = (a_edges[:-1] >= a_lo - 1e-9) & (a_edges[:-1] < a_hi - 1e-9)
    area = 2.0 * (a_edges[1:][ai] - a_edges[:-1][ai]).sum() * (r_edges[1:][ri] ** 2 - r_edges[:-1][ri] ** 2).sum()
    counts = pol[:, :-1][:, ri][:, :, ai].sum(axis=(1, 2)).astype(np.float64)
    n = pol.sum(axis=(1, 2)).astype(np.float64)
    return counts, n, area


def _ratio(pol, L, num, den):
    """-ln(P_num / P_den) of two regions (r_lo, r_hi, a_lo, a_hi), jackknife over realisations."""
    cn, n, an_ = _sector_density(pol, L, *num)
    cd, _, ad = _sector_density(pol, L, *den)

    def stat(a, b):
        return np.array([-math.log((a.sum() / an_) / (b.sum() / ad))]) if a.sum() > 0 and b.sum() > 0 else np.array([np.nan])

    v, e = an.jackknife(stat, cn, cd)
    return float(v[0]), float(e[0])


def _vs_inf(pol, L, region, P_inf):
    c, n, area = _sector_density(pol, L, *region)

    def stat(a, b):
        return np.array([-math.log(a.sum() / (b.sum() * area) / P_inf)]) if a.sum() > 0 else np.array([np.nan])

    v, e = an.jackknife(stat, c, n)
    return float(v[0]), float(e[0])


def free_pair(rec: dict, tail_d_min: float = TAIL_D_MIN) -> dict:
    c = rec["config"]
    L = float(c["box"]["L"])
    pol = np.asarray(rec["pair_polar"])
    rad = an.radial_density(pol, L)
    dmax = L / 2 - schema.INCLUSION_DIAMETER - 0.5
    fit = an.inverse_distance_fit(rad, d_min=min(tail_d_min, 0.5 * dmax), d_max=dmax)
    P_inf = fit["P_inf"]
    s = schema.INCLUSION_DIAMETER
    out = {"phi": c["grains"]["phi"], "A0": c["drive"]["A0"], "realisations": int(pol.shape[0]),
           "samples": int(pol.sum()), "a": fit["a"], "a_err": fit["a_err"], "tail_chi2": fit["chi2"],
           "tail_dof": fit["dof"], "P_inf_over_ideal": P_inf * L * L}
    # the most probable gap: the minimum of -ln(P/P(inf)) over the measured (0.05-wide) radial bins
    with np.errstate(divide="ignore", invalid="ignore"):
        mlr = -np.log(rad["P"] / P_inf)
        mlr_err = rad["P_err"] / rad["P"]
    k = int(np.nanargmin(np.where(np.isfinite(mlr), mlr, np.nan)))
    out["minimum"] = {"d": float(rad["d"][k]), "value": float(mlr[k]), "err": float(mlr_err[k])}
    # contact: d in [-0.1, 0.1) against P(inf)
    out["contact"] = _vs_inf(pol, L, (s - CONTACT_W, s + CONTACT_W, 0.0, math.pi / 2), P_inf)
    # contact along against across: -ln P(0) - (-ln P(pi/2)) < 0 when alpha = 0 is preferred
    out["contact_along_minus_across"] = _ratio(pol, L, (s - CONTACT_W, s + 0.25, *ALONG),
                                               (s - CONTACT_W, s + 0.25, *ACROSS))
    # rings: -ln(P/P(inf)) in 0.25-wide gap bins from d = 0 to 6 (the grain period is 1)
    grid = np.arange(0.0, 6.0 + 1e-9, 0.25)
    prof = {"d": list(grid[:-1] + 0.125)}
    for name, (a_lo, a_hi) in (("all", (0.0, math.pi / 2)), ("along", ALONG), ("across", ACROSS),
                               ("diagonal", DIAGONAL)):
        vals = [_vs_inf(pol, L, (s + g, s + g + 0.25, a_lo, a_hi), P_inf) for g in grid[:-1]]
        prof[name] = [v for v, _ in vals]
        prof[name + "_err"] = [e for _, e in vals]
    out["profile"] = prof
    # structure at 3 <= d < 6 along and across: rms of -ln(P/P(inf)), the rms of its errors, and
    # the rms with the noise removed, sqrt(max(0, rms^2 - err^2)) (what a structureless profile
    # gives about 0 for)
    for name in ("along", "across"):
        sel = [i for i, dd in enumerate(prof["d"]) if dd >= 3.0]
        v = np.array(prof[name])[sel]
        e = np.array(prof[name + "_err"])[sel]
        ok = np.isfinite(v) & np.isfinite(e)  # a small box's profile may not reach d = 3
        if ok.any():
            rms, err = float(np.sqrt(np.mean(v[ok] ** 2))), float(np.sqrt(np.mean(e[ok] ** 2)))
            out[f"rms_{name}_d3_6"] = (rms, err, math.sqrt(max(0.0, rms**2 - err**2)))
        else:
            out[f"rms_{name}_d3_6"] = (math.nan, math.nan, math.nan)
    # Fig. 3: the sector r in [7, 9), alpha < 15 deg (the paper's island at r = 8, alpha = 0)
    out["island_r7_9_along"] = _vs_inf(pol, L, (7.0, 9.0, *ALONG), P_inf)
    out["r7_9_across"] = _vs_inf(pol, L, (7.0, 9.0, *ACROSS), P_inf)
    ang = an.conditional_angular(pol, L, r_star=R_STAR)
    out["P_lt_first_last"] = [float(ang["P_lt"][0]), float(ang["P_lt_err"][0]), float(ang["P_lt"][-1]),
                              float(ang["P_lt_err"][-1])]
    out["P_gt_first_last"] = [float(ang["P_gt"][0]), float(ang["P_gt_err"][0]), float(ang["P_gt"][-1]),
                              float(ang["P_gt_err"][-1])]
    return out


def fixed_pair(records: list[dict], tail_d_min: float = TAIL_D_MIN) -> tuple[dict, dict]:
    curves = an.force_curves(records)
    out = {}
    for (A0, phi, alpha), cur in sorted(curves.items()):
        d, F, E, Ft, Et = (cur[k] for k in ("d", "F_r", "F_r_err", "F_t", "F_t_err"))
        row = {"A0": A0, "phi": phi, "alpha": alpha, "d": d.tolist(), "F_r": F.tolist(), "F_r_err": E.tolist(),
               "F_t": Ft.tolist(), "F_t_err": Et.tolist()}
        if np.sum(d >= tail_d_min) >= 3:
            t = an.inverse_square_fit(d, F, E, tail_d_min)
            row.update(F_2=t["F_2"], F_2_err=t["F_2_err"], tail_chi2=t["chi2"], tail_dof=t["dof"])
        out[f"{A0:g},{phi:g},{alpha:.4f}"] = row
    return curves, out


def _nan_to_none(x):
    """NaN and inf as JSON null (strict JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--free", nargs="+", required=True, help="free-pair result files (fig02)")
    ap.add_argument("--fixed", nargs="+", default=[],
                    help="fixed-pair result files (fig06 / table1); without them only the free pairs are reported "
                         "(a free-pair rerun, for table1_protocols.py --free)")
    ap.add_argument("--fixed-json", help="the fixed pairs from an earlier report's JSON instead of result files (its "
                                         "'fixed' curves, e.g. docs/data/pair_gpu_h100.json): Table I's weighted fit "
                                         "of a free-pair rerun against the fixed pairs already measured")
    ap.add_argument("--tail-d-min", type=float, default=TAIL_D_MIN,
                    help="smallest gap of the a/d and F_2/d^2 tail fits [sigma_g] (default %(default)s)")
    ap.add_argument("--json", help="write everything here")
    a = ap.parse_args(argv)
    free = [free_pair(r, a.tail_d_min) for r in plot.read_records(*a.free)]
    if a.fixed and a.fixed_json:
        ap.error("--fixed and --fixed-json: give the fixed pairs one way")
    if a.fixed_json:
        fixed = json.loads(Path(a.fixed_json).read_text())["fixed"]
        curves = {(float(c["A0"]), float(c["phi"]), float(c["alpha"])):
                  {k: np.array(c[k], dtype=np.float64) for k in ("d", "F_r", "F_r_err", "F_t", "F_t_err")}
                  for c in fixed.values()}
    else:
        fixed_recs = [{**r, **an.condition(r["config"])} for r in (plot.read_records(*a.fixed) if a.fixed else [])]
        curves, fixed = fixed_pair(fixed_recs, a.tail_d_min)
    lands = {(float(r["config"]["drive"]["A0"]), float(r["config"]["grains"]["phi"])):
             {"pair_polar": r["pair_polar"], "L": float(r["config"]["box"]["L"])} for r in plot.read_records(*a.free)}
    table = an.effective_temperature_table({k: v for k, v in curves.items() if k[:2] in lands}, lands, a.tail_d_min)
    teff = [{k: (None if v is None else float(v)) for k, v in r.items() if k in ("A0", "phi", "alpha", "kT", "kT_err",
                                                                                 "U0", "U0_err", "chi2", "dof")}
            for r in table]
    for r, row in zip(teff, table):
        r["U_contact"], r["U_contact_err"] = float(row["U"][0]), float(row["U_err"][0])
        r["U_max"] = float(np.max(row["U"]))
    f2 = lambda v: f"{v[0]:+.2f} +- {v[1]:.2f}"  # noqa: E731
    print("free pair: phi A0 | samples | -ln P/Pinf: minimum; contact | along-across at contact | island r7-9 a<15 | "
          "r7-9 a>75 | rms along/across d>=3 | a (chi2/dof) | P_< 0 / 90 | P_> 0 / 90")
    for f in free:
        mn = f["minimum"]
        print(f"  {f['phi']} {f['A0']} | {f['samples']} | min {mn['value']:+.2f} +- {mn['err']:.2f} at d = {mn['d']:+.3f}; "
              f"{f2(f['contact'])} | {f2(f['contact_along_minus_across'])} | "
              f"{f2(f['island_r7_9_along'])} | {f2(f['r7_9_across'])} | "
              f"{f['rms_along_d3_6'][0]:.2f} ({f['rms_along_d3_6'][1]:.2f}; {f['rms_along_d3_6'][2]:.2f}) / "
              f"{f['rms_across_d3_6'][0]:.2f} ({f['rms_across_d3_6'][1]:.2f}; {f['rms_across_d3_6'][2]:.2f}) | {f['a']:.2f} +- {f['a_err']:.2f} ({f['tail_chi2']:.0f}/{f['tail_dof']}) | "
              f"{f['P_lt_first_last'][0]:.2f}+-{f['P_lt_first_last'][1]:.2f} / {f['P_lt_first_last'][2]:.3f}"
              f"+-{f['P_lt_first_last'][3]:.3f} | {f['P_gt_first_last'][0]:.2f}+-{f['P_gt_first_last'][1]:.2f} / "
              f"{f['P_gt_first_last'][2]:.2f}+-{f['P_gt_first_last'][3]:.2f}")
        p = f["profile"]
        print("    -ln P/Pinf by gap (all angles): " + " ".join(f"{d:.2f}:{v:+.2f}({e:.2f})" for d, v, e in
                                                         zip(p["d"], p["all"], p["all_err"])))
    print("fixed pair: A0 phi alpha | F_r(0) | F_t(0) | F_r extremes | F_t at d | F_2 (chi2/dof)")
    for k, r in fixed.items():
        d = np.array(r["d"])
        Fr, Er, Ft, Et = (np.array(r[x]) for x in ("F_r", "F_r_err", "F_t", "F_t_err"))
        print(f"  {k} | {Fr[0]:+.1f} +- {Er[0]:.1f} | {Ft[0]:+.1f} +- {Et[0]:.1f} | "
              + " ".join(f"{dd:g}:{v:+.1f}({e:.1f})" for dd, v, e in zip(d, Fr, Er)))
        print("      F_t: " + " ".join(f"{dd:g}:{v:+.1f}({e:.1f})" for dd, v, e in zip(d, Ft, Et))
              + (f" | F_2 {r['F_2']:+.1f} +- {r['F_2_err']:.1f} ({r['tail_chi2']:.1f}/{r['tail_dof']})" if "F_2" in r else ""))
    print("Table I: A0 phi alpha | kT_eff | U0 | chi2/dof | U(0) | max U")
    for r in teff:
        a_ = "-" if r["alpha"] is None else f"{r['alpha']:.4f}"
        print(f"  {r['A0']:g} {r['phi']:g} {a_} | {r['kT']:.2f} +- {r['kT_err']:.2f} | {r['U0']:.1f} +- {r['U0_err']:.1f} | "
              f"{r['chi2']:.1f}/{r['dof']:.0f} | {r['U_contact']:.1f} +- {r['U_contact_err']:.1f} | {r['U_max']:.1f}")
    if a.json:
        Path(a.json).write_text(json.dumps(_nan_to_none({"free": free, "fixed": fixed, "table1": teff,
                                            "fit": {"tail_d_min": a.tail_d_min, "r_star": R_STAR},
                                            "files": {"free": a.free, "fixed": a.fixed}}), indent=1,
                                           allow_nan=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
