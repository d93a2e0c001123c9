"""Table I on the paper's own protocol, then the normalisations it may have used (issue 17 item 4).

    python validation/pair_report.py --free campaign/table1_free_pair.h5 --fixed-json docs/data/pair_gpu_h100.json \
        --json docs/data/pair_free_rerun.json
    python validation/table1_protocols.py docs/data/pair_gpu_h100.json --free docs/data/pair_free_rerun.json \
        --json docs/data/table1_protocols.json

Data: ``docs/data/pair_gpu_h100.json`` (validation/pair_report.py on the H100 run of 2026-12-13,
docs/reproduction.md "Free and fixed pairs at reduced statistics": free pairs 512 realisations x
512 cycles after 64; fixed pairs 64 realisations x 32 cycles after 16, d = 0..8 step 0.5, alpha =
0, pi/4, pi/2). Its "table1" rows are warpgran's weighted fit (column "weighted"). With ``--free``
the free pairs, and the weighted fit where that JSON has one, come from a free-pair rerun instead:
docs/data/pair_free_rerun.json is configs/campaign/table1_free_pair.toml (the same protocol, seed
2050, an H100 on 2026-12-23) against the same fixed pairs, with the centred pi/4 window.

Choices, each one a reading of the paper (Sec. III.C and Table I):

* U(d) = :func:`warpgran.analysis.formation_energy` on the fixed-pair grid d = 0..8, the tail
  F_2 / d^2 fitted on d >= 3 (the JSON's ``fit.tail_d_min``); U < 0 is a bound pair. That is the
  paper's right-hand expression, int_d^inf F_r dr. Its left-hand one, int_{inf -> d} F . dl, is
  minus that (the work done by the interaction force). The angle average ("-") integrates
  <F_r>_alpha over the three measured angles (:func:`warpgran.analysis.angle_average`).
* ln P from the free-pair profiles -ln(P/P_inf) in the JSON (0.25-wide gap bins, centres
  0.125..5.875): alpha = 0 is "along" (folded angle in [0, 15 deg)), pi/2 is "across" ([75, 90
  deg]), pi/4 is "diagonal" ([40, 50 deg)), "-" is "all" (the angle average). ln P = -profile up
  to ln P_inf, and that constant goes into U_0. The rows at pi/4 are redone only from a pair report
  with the "diagonal" profile (pair_report.py since issue 32: ``--free`` takes the free pairs from
  such a rerun, configs/campaign/table1_free_pair.toml); docs/data/pair_gpu_h100.json has none (and
  the pi/4 window of the run that wrote it had a defect, fixed since), so from it they show the
  paper and the weighted fit only.
* d_i: the fixed-pair grid points where ln P exists, ln P linearly interpolated between the two
  neighbouring bin centres: d_i = 0.5, 1.0, ..., 5.5 (11 points; d = 0 lies below the first
  centre, d >= 6 above the last). A d_i whose neighbouring bin is empty (P = 0, stored as null)
  is dropped, and so is one whose neighbouring bin has a value but no error (its jackknife over
  realisations had a group with no counts). Both happen at d = 0.5 across only: at (phi, A0) =
  (0.75, 1.5) the bins at 0.375 and 0.625 are empty, at (0.75, 0.75) the 0.375 bin has no error.
  The JSON gives that row's kT with the errorless bin kept ("protocol_keep_errorless_bins").
* The fit is the paper's chi^2 as printed, unweighted:
  chi^2 = sum_i [U_paper(d_i) - (kT ln P(d_i) + U_0)]^2, by ordinary least squares.
  Sign: with U_paper = int_{inf -> d} F . dl = -U (the paper's left-hand expression), the printed
  chi^2 is the equilibrium relation U = -kT ln P + U_0' of the paper's Sec. III.C and the sign of
  kT is the conventional one (kT > 0 when the bound state is the likely one). With the
  right-hand expression, U_paper = U, the same fit gives exactly -kT (column "rhs_sign"). The
  paper's Table I is mostly positive and its Fig. 9 plots -kT ln P against U, so the left-hand
  reading is the paper's sign, and it is the "protocol" column. Errors: linear propagation of the
  covariance of U (from the F_r errors) and of the profile's bin errors through the fit.
* Normalisations of kT (a rescaling of U or of F by a scalar c rescales the fitted kT by 1/c,
  since U is linear in F and the fit is linear in U): Lambda_x = 50 (docs/model.md);
  m sigma_g^2 omega^2 = 4 pi^2 with m = sigma_g = 1 and omega = 2 pi (the tray period is the time
  unit, docs/model.md "Units"); <t_k> per (phi, A0), measured on 2026-12-17 on an H200 in the
  verdict campaign (fixed pairs, L = 32, 696 realisations x 600 cycles after 400; a longer
  transient than the pair run's 16 cycles); the bed pressure is not measured by warpgran (no
  pressure or virial observable), so that column is not available: it would need the bed's
  virial, sum over contacts of r_ij . F_ij / (2 L^2) plus the kinetic term, per condition.
* Any positive scalar c(phi, A0) dividing kT (the bed pressure would be one, as <t_k> is) keeps
  each kT's sign and the ratios between the alphas of one condition; the script reports those and
  the most trends such a c can match (a grid over c, section "any_condition_scalar").
* Magnitude reproduced: every redone row of the variant within a factor 2 of the paper's value
  and of the same sign. Trends: the sign of kT(A0 = 1.5) - kT(0.75) at fixed (phi, alpha), and of
  kT(phi = 0.75) - kT(0.6) at fixed (A0, alpha), for the six redone pairs of rows each; a paper
  change of exactly 0 counts as matched by a change within 2 errors of 0. A variant reproduces
  the paper if both hold.

numpy and warpgran.analysis only (no warp).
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

from warpgran.measure.analysis.formation import angle_average, formation_energy  # noqa: E402

#: the paper's Table I (tex label "tau:compararison"), (A0, phi, alpha) -> k_B T_eff; alpha None = "-"
PAPER = {
    (0.75, 0.6, 0.0): 0.35, (0.75, 0.6, math.pi / 4): 0.64, (0.75, 0.6, math.pi / 2): 7.4, (0.75, 0.6, None): 0.61,
    (0.75, 0.75, 0.0): 0.24, (0.75, 0.75, math.pi / 4): 0.42, (0.75, 0.75, math.pi / 2): 1.21,
    (0.75, 0.75, None): 0.46,
    (1.5, 0.6, 0.0): 0.35, (1.5, 0.6, math.pi / 4): 0.46, (1.5, 0.6, math.pi / 2): -0.47, (1.5, 0.6, None): 0.39,
    (1.5, 0.75, 0.0): 0.16, (1.5, 0.75, math.pi / 4): 0.26, (1.5, 0.75, math.pi / 2): 0.95, (1.5, 0.75, None): 0.21,
}

LAMBDA_X = 50.0                         # noise.Lambda_x, docs/model.md
M_SIGMA2_OMEGA2 = (2.0 * math.pi) ** 2  # m0 = sigma_g = 1, omega = 2 pi / tau with tau = 1
#: <t_k> per (phi, A0) [m0 sigma_g^2 / tau^2]: verdict campaign, H200, 2026-12-17 (see the docstring)
T_K = {(0.6, 0.75): (1.6977, 0.0003), (0.6, 1.5): (1.7091, 0.0003),
       (0.75, 0.75): (1.5041, 0.0002), (0.75, 1.5): (1.5228, 0.0002)}
PROFILE = {0.0: "along", round(math.pi / 4, 4): "diagonal", round(math.pi / 2, 4): "across", None: "all"}
FACTOR = 2.0   # "magnitude reproduced": within this factor of the paper, same sign
Z_TIE = 2.0    # a paper change of 0 is matched by a change within this many errors of 0
#: Table I's angles in its order; alpha None is the angle average "-"
ALPHAS = (0.0, math.pi / 4, math.pi / 2, None)


def redone_alphas(rows: list[dict]) -> list:
    """The angles of :data:`ALPHAS` whose rows are redone at every (A0, phi): all four with a pair
    report that has the pi/4 profile, else 0, pi/2 and "-"."""
    conds = {(A0, phi) for A0, phi, _ in PAPER}
    have = {(r["A0"], r["phi"], _key_alpha(r["alpha"])) for r in rows}
    return [a for a in ALPHAS if all((A0, phi, _key_alpha(a)) in have for A0, phi in conds)]


def paper_chi2_fit(U_paper: np.ndarray, lnP: np.ndarray) -> dict:
    """kT and U_0 minimising sum_i [U_paper_i - (kT lnP_i + U_0)]^2 (the paper's chi^2, unweighted),
    and the gradients of kT with respect to U_paper and lnP (for error propagation)."""
    x = np.asarray(lnP, dtype=np.float64)
    y = np.asarray(U_paper, dtype=np.float64)
    dx, dy = x - x.mean(), y - y.mean()
    sxx = float(dx @ dx)
    kT = float(dx @ dy) / sxx
    U0 = float(y.mean() - kT * x.mean())
    r = y - (kT * x + U0)
    return {"kT": kT, "U0": U0, "chi2": float(r @ r), "n": int(len(x)),
            "dkT_dU": dx / sxx, "dkT_dlnP": (dy - 2.0 * kT * dx) / sxx}


def interp_matrix(d_query: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """W with W @ f = f linearly interpolated from the bin centres to d_query (NaN rows outside)."""
    W = np.full((len(d_query), len(centres)), np.nan)
    for i, q in enumerate(d_query):
        k = np.searchsorted(centres, q)
        if k == 0 or k == len(centres):
            continue
        t = (q - centres[k - 1]) / (centres[k] - centres[k - 1])
        W[i] = 0.0
        W[i, k - 1], W[i, k] = 1.0 - t, t
    return W


def protocol_row(d: np.ndarray, F: np.ndarray, E: np.ndarray, centres: np.ndarray, prof: np.ndarray,
                 prof_err: np.ndarray, tail_d_min: float, keep_errorless: bool = False) -> dict:
    """The paper's protocol for one row: U on the grid, ln P interpolated, the unweighted fit.

    A bin with a value but no error (its jackknife had a group with no counts) is dropped, or with
    ``keep_errorless`` used in the fit and counted with zero error in the propagation."""
    U = formation_energy(d, F, E, tail_d_min)
    W = interp_matrix(U["d"], centres)
    lnP_bins = -prof                    # ln(P / P_inf); the constant ln P_inf goes into U_0
    if keep_errorless:
        prof_err = np.where(np.isfinite(lnP_bins) & ~np.isfinite(prof_err), 0.0, prof_err)
    good_bin = np.isfinite(lnP_bins) & np.isfinite(prof_err)
    ok = np.all(np.isfinite(W), axis=1)
    ok[ok] = np.all((W[ok] == 0) | good_bin[None, :], axis=1)
    idx = np.flatnonzero(ok)
    Wk = W[idx][:, good_bin]
    lnP = Wk @ lnP_bins[good_bin]
    U_paper = -U["U"][idx]              # int_{inf -> d} F . dl, the paper's left-hand expression
    fit = paper_chi2_fit(U_paper, lnP)
    # U_paper = -U: its covariance is U's; lnP = Wk @ bins, independent bins
    gU = -fit["dkT_dU"]
    gb = Wk.T @ fit["dkT_dlnP"]
    var = gU @ U["cov"][np.ix_(idx, idx)] @ gU + gb @ (prof_err[good_bin] ** 2 * gb)
    return {"kT": fit["kT"], "kT_err": float(math.sqrt(var)), "U0": fit["U0"], "chi2": fit["chi2"], "n": fit["n"],
            "kT_rhs_sign": -fit["kT"], "d_fit": U["d"][idx].tolist(), "U": U["U"][idx].tolist(),
            "lnP": lnP.tolist(), "F_2": U["F_2"], "F_2_err": U["F_2_err"]}


def _arr(v) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=np.float64)


def _key_alpha(a):
    return None if a is None else round(float(a), 4)


def compute(data: dict) -> dict:
    """Every row, variant, ratio, spread, trend and the verdict, from the pair_gpu JSON's dict."""
    tail_d_min = float(data["fit"]["tail_d_min"])
    fixed = {}
    for k, v in data["fixed"].items():
        A0, phi, alpha = (float(s) for s in k.split(","))
        fixed[(A0, phi, round(alpha, 4))] = v
    free = {(float(f["A0"]), float(f["phi"])): f for f in data["free"]}
    weighted = {(r["A0"], r["phi"], _key_alpha(r["alpha"])): r for r in data["table1"]}
    refit_F2 = []
    rows = []
    for (A0, phi, alpha), paper in PAPER.items():
        ka = _key_alpha(alpha)
        w = weighted.get((A0, phi, ka))
        row = {"A0": A0, "phi": phi, "alpha": alpha, "paper": paper,
               "weighted": None if w is None else w["kT"], "weighted_err": None if w is None else w["kT_err"]}
        tk, tk_err = T_K[(phi, A0)]
        row["t_k"], row["t_k_err"] = tk, tk_err
        prof = free[(A0, phi)]["profile"]
        name = PROFILE[ka]
        if name not in prof:  # a pair report older than the centred pi/4 window
            row["protocol"] = None
            row["note"] = "no pi/4 profile in the JSON (and the old pi/4 window had a defect): not redone"
            rows.append(row)
            continue
        if alpha is None:
            angles = sorted(a for (a0, p, a) in fixed if a0 == A0 and p == phi)
            cs = [fixed[(A0, phi, a)] for a in angles]
            d = np.array(cs[0]["d"])
            assert all(np.allclose(c["d"], d) for c in cs)
            F, E = angle_average(np.array(angles), np.array([c["F_r"] for c in cs]),
                                 np.array([c["F_r_err"] for c in cs]))
        else:
            c = fixed[(A0, phi, ka)]
            d, F, E = np.array(c["d"]), np.array(c["F_r"]), np.array(c["F_r_err"])
        args = (d, F, E, np.array(prof["d"]), _arr(prof[name]), _arr(prof[name + "_err"]), tail_d_min)
        p = protocol_row(*args)
        keep = protocol_row(*args, keep_errorless=True)
        if keep["n"] != p["n"]:
            row["protocol_keep_errorless_bins"] = keep["kT"]
        if alpha is not None:
            refit_F2.append(abs(p["F_2"] - fixed[(A0, phi, ka)]["F_2"]))
        kT, e = p["kT"], p["kT_err"]
        row.update({"profile": name, "protocol": kT, "protocol_err": e, "U0": p["U0"], "chi2": p["chi2"],
                    "n_d": p["n"], "d_fit": p["d_fit"], "rhs_sign": p["kT_rhs_sign"],
                    "U": p["U"], "lnP": p["lnP"], "F_2": p["F_2"], "F_2_err": p["F_2_err"],
                    "over_Lambda_x": kT / LAMBDA_X, "over_Lambda_x_err": e / LAMBDA_X,
                    "over_m_sigma2_omega2": kT / M_SIGMA2_OMEGA2, "over_m_sigma2_omega2_err": e / M_SIGMA2_OMEGA2,
                    "over_t_k": kT / tk, "over_t_k_err": abs(kT / tk) * math.hypot(e / kT, tk_err / tk),
                    "over_pressure": None})
        rows.append(row)
    variants = ["weighted", "protocol", "over_Lambda_x", "over_m_sigma2_omega2", "over_t_k"]
    redone = [r for r in rows if r.get("protocol") is not None]
    summary = {v: _summary(redone, v) for v in variants}
    summary["over_pressure"] = {"available": False,
                                "why": "warpgran measures no bed pressure (no pressure/virial/stress observable)"}
    trends = {v: _trends(redone, v) for v in ["paper"] + variants}
    for v in variants:
        t = trends[v]
        t["matched"] = sum(c["match"] for c in t["changes"])
        t["of"] = len(t["changes"])
        t["significant_mismatches"] = sum(c["significant_mismatch"] for c in t["changes"])
        summary[v]["trends_matched"] = f"{t['matched']}/{t['of']}"
        summary[v]["reproduces"] = bool(summary[v]["magnitudes_reproduced"] and t["matched"] == t["of"])
    summary["any_condition_scalar"] = any_condition_scalar(redone)
    winners = [v for v in variants[1:] if summary[v]["reproduces"]]
    if winners:
        verdict = "reproduces magnitudes and trends: " + ", ".join(winners)
    else:
        sc = summary["any_condition_scalar"]
        verdict = ("none of the normalisations (Lambda_x, m sigma_g^2 omega^2, <t_k>) reproduces both the paper's "
                   "magnitudes and its trends; the bed pressure is not measured, and no positive per-condition "
                   f"scalar could (it leaves {sc['opposite_sign_rows']} rows of the opposite sign and matches at "
                   f"most {sc['most_trends_matched']} trends)")
    return {"rows": rows, "summary": summary, "trends": trends, "verdict": verdict,
            "choices": {"tail_d_min": tail_d_min, "d_i": "fixed-pair grid points with ln P interpolated "
                        "linearly between bin centres (0.5..5.5)", "sign": "U_paper = int_{inf->d} F.dl = -U",
                        "Lambda_x": LAMBDA_X, "m_sigma2_omega2": M_SIGMA2_OMEGA2, "t_k": {f"{k[0]},{k[1]}": v
                                                                                          for k, v in T_K.items()},
                        "factor": FACTOR, "z_tie": Z_TIE},
            "max_abs_F2_refit_minus_stored": float(max(refit_F2))}


def _summary(rows: list[dict], v: str) -> dict:
    """Ratios variant / paper per redone row and their spread."""
    rat = np.array([r[v] / r["paper"] for r in rows])
    pos = rat[rat > 0]
    out = {"ratios": rat.tolist(), "opposite_sign": int(np.sum(rat <= 0)),
           "min": float(rat.min()), "max": float(rat.max())}
    if len(pos):
        out.update({"positive_max_over_min": float(pos.max() / pos.min()),
                    "sd_ln_ratio": float(np.std(np.log(pos))),
                    "geometric_mean_ratio": float(np.exp(np.mean(np.log(pos))))})
    per_alpha = {}
    for a in redone_alphas(rows):
        name = _alpha_name(a)
        ra = np.array([r[v] / r["paper"] for r in rows if _key_alpha(r["alpha"]) == _key_alpha(a)])
        pa = ra[ra > 0]
        per_alpha[name] = {"ratios": ra.tolist(), "opposite_sign": int(np.sum(ra <= 0)),
                           "positive_max_over_min": float(pa.max() / pa.min()) if len(pa) else None}
    out["per_alpha"] = per_alpha
    out["within_factor"] = int(np.sum((rat > 0) & (np.abs(np.log(np.where(rat > 0, rat, 1.0))) <= math.log(FACTOR))))
    out["magnitudes_reproduced"] = bool(out["within_factor"] == len(rows))
    return out


def _trends(rows: list[dict], v: str) -> dict:
    """Signs of the change with A0 (fixed phi, alpha) and with phi (fixed A0, alpha)."""
    by = {(r["A0"], r["phi"], _key_alpha(r["alpha"])): r for r in rows}
    alphas = redone_alphas(rows)
    changes = []
    for (what, lo, hi) in (("A0", 0.75, 1.5), ("phi", 0.6, 0.75)):
        for fixed_val in ((0.6, 0.75) if what == "A0" else (0.75, 1.5)):
            for alpha in alphas:
                ka = _key_alpha(alpha)
                if what == "A0":
                    a, b = by[(lo, fixed_val, ka)], by[(hi, fixed_val, ka)]
                else:
                    a, b = by[(fixed_val, lo, ka)], by[(fixed_val, hi, ka)]
                dp = b["paper"] - a["paper"]
                dv = b[v] - a[v]
                ev = (math.hypot(a[v + "_err"], b[v + "_err"]) if v != "paper" and a.get(v + "_err") is not None
                      else 0.0)
                if v == "paper":
                    match = True
                elif dp == 0.0:
                    match = bool(abs(dv) <= Z_TIE * ev)
                else:
                    match = bool(np.sign(dv) == np.sign(dp))
                significant = bool(v != "paper" and not match and abs(dv) > Z_TIE * ev)
                changes.append({"with": what, "at": fixed_val, "alpha": alpha, "paper_change": dp,
                                "change": dv, "change_err": ev, "match": match, "significant_mismatch": significant})
    return {"changes": changes}


def any_condition_scalar(rows: list[dict], v: str = "protocol", step_dex: float = 0.05, span_dex: float = 3.0) -> dict:
    """What no positive scalar c(phi, A0) dividing kT (the bed pressure, <t_k>, any bed property)
    can change, and the most trends one can match. Signs and the ratios between the alphas of one
    condition are unchanged by it. The trends: c(0.6, 0.75) = 1 and the other three on a grid of
    10^(-span..span) in steps of ``step_dex``, each of the changes matched as in :func:`_trends`
    (four for each redone angle)."""
    by = {(r["A0"], r["phi"], _key_alpha(r["alpha"])): r for r in rows}
    alphas = [_key_alpha(a) for a in redone_alphas(rows)]
    conds = [(0.75, 0.6), (1.5, 0.6), (0.75, 0.75), (1.5, 0.75)]   # (A0, phi)
    within = {}
    for A0, phi in conds:
        rat = np.array([by[(A0, phi, a)][v] / by[(A0, phi, a)]["paper"] for a in alphas])
        pos = rat[rat > 0]
        within[f"{A0},{phi}"] = float(pos.max() / pos.min()) if len(pos) > 1 else None
    g = 10.0 ** np.arange(-span_dex, span_dex + step_dex / 2, step_dex)
    c = [np.ones(1)[:, None, None], g[:, None, None], g[None, :, None], g[None, None, :]]
    cidx = {k: i for i, k in enumerate(conds)}
    count = np.zeros((len(g),) * 3, dtype=np.int16)
    pairs = [((0.75, phi), (1.5, phi)) for phi in (0.6, 0.75)] + [((A0, 0.6), (A0, 0.75)) for A0 in (0.75, 1.5)]
    for lo, hi in pairs:
        for alpha in alphas:
            a, b = by[(*lo, alpha)], by[(*hi, alpha)]
            cl, ch = c[cidx[lo]], c[cidx[hi]]
            dv = b[v] / ch - a[v] / cl
            dp = b["paper"] - a["paper"]
            if dp == 0.0:
                ev = np.sqrt((b[v + "_err"] / ch) ** 2 + (a[v + "_err"] / cl) ** 2)
                count += np.abs(dv) <= Z_TIE * ev
            else:
                count += np.sign(dv) == np.sign(dp)
    best = int(count.max())
    return {"opposite_sign_rows": int(sum(by[k][v] * by[k]["paper"] <= 0 for k in by)),
            "within_condition_max_over_min": within, "most_trends_matched": f"{best}/{4 * len(alphas)}",
            "grid": f"c(0.6, 0.75) = 1, others 10^[-{span_dex:g}, {span_dex:g}] in {step_dex:g} dex"}


def _alpha_name(a) -> str:
    if a is None:
        return "-"
    return {0.0: "0", round(math.pi / 4, 4): "pi/4", round(math.pi / 2, 4): "pi/2"}[round(a, 4)]


def _fmt(x, e=None, w=7) -> str:
    if x is None:
        return "n/a".rjust(w)
    s = f"{x:.3g}" if e is None else f"{x:.3g}+-{e:.2g}"
    return s.rjust(w)


def report(res: dict) -> str:
    """The printed table, ratios, spreads, trends and verdict."""
    cols = [("paper", "paper"), ("weighted", "weighted"), ("protocol", "protocol"), ("rhs_sign", "rhs sign"),
            ("over_Lambda_x", "/Lambda_x"), ("over_m_sigma2_omega2", "/(m s^2 w^2)"), ("over_t_k", "/<t_k>"),
            ("over_pressure", "/pressure")]
    lines = ["Table I, k_B T_eff: the paper, warpgran's weighted fit, the paper's protocol (unweighted chi^2 as "
             "printed, U_paper = int_{inf->d} F.dl, d_i = 0.5..5.5 with ln P interpolated), its right-hand-sign "
             "twin, and the normalisations of the protocol's kT",
             f"{'A0':>5} {'phi':>5} {'alpha':>5} " + " ".join(f"{h:>15}" for _, h in cols) + "  n_d"]
    for r in res["rows"]:
        cells = []
        for k, _ in cols:
            e = r.get(k + "_err")
            cells.append(_fmt(r.get(k), e, 15))
        lines.append(f"{r['A0']:>5} {r['phi']:>5} {_alpha_name(r['alpha']):>5} " + " ".join(cells)
                     + f"  {r.get('n_d', '-')}")
    lines.append("")
    redone = [r for r in res["rows"] if r.get("protocol") is not None]
    n = len(redone)
    lines.append(f"ratio variant / paper over the {n} redone rows (alpha = "
                 + ", ".join(_alpha_name(a) for a in redone_alphas(redone)) + "):")
    for v, s in res["summary"].items():
        if v == "any_condition_scalar":
            lines.append(f"  any positive c(phi, A0) (the bed pressure included): {s['opposite_sign_rows']} rows keep "
                         f"the opposite sign; max/min of the positive ratios within a condition "
                         + ", ".join(f"({k}) {_fmt(x, w=1)}" for k, x in s["within_condition_max_over_min"].items())
                         + f"; at most {s['most_trends_matched']} trends matched ({s['grid']})")
            continue
        if v == "over_pressure":
            lines.append(f"  {v}: not available ({s['why']})")
            continue
        lines.append(f"  {v:>21}: " + " ".join(f"{x:.3g}" for x in s["ratios"]))
        lines.append(f"  {'':>21}  opposite sign {s['opposite_sign']}/{n}; positive ratios max/min "
                     f"{s.get('positive_max_over_min', float('nan')):.3g}, sd(ln) {s.get('sd_ln_ratio', float('nan')):.3g}, "
                     f"geometric mean {s.get('geometric_mean_ratio', float('nan')):.3g}; within x{FACTOR:g} "
                     f"and same sign: {s['within_factor']}/{n}; trends matched {s['trends_matched']} "
                     f"({res['trends'][v]['significant_mismatches']} mismatches beyond {Z_TIE:g} errors)")
        lines.append(f"  {'':>21}  max/min of the positive ratios per alpha: " + ", ".join(
            f"{k} {_fmt(x['positive_max_over_min'], w=1)} ({x['opposite_sign']} opposite)"
            for k, x in s["per_alpha"].items()))
    lines.append("")
    lines.append("trends (change high - low; paper, then protocol, /<t_k>):")
    tp, tr, tt = (res["trends"][v]["changes"] for v in ("paper", "protocol", "over_t_k"))
    for a, b, c in zip(tp, tr, tt):
        lines.append(f"  with {a['with']:>3} at {a['at']:<4} alpha {_alpha_name(a['alpha']):>4}: paper "
                     f"{a['paper_change']:+.2f}; protocol {b['change']:+.3g}+-{b['change_err']:.2g} "
                     f"({_m(b)}); /<t_k> {c['change']:+.3g}+-{c['change_err']:.2g} "
                     f"({_m(c)})")
    lines.append(f"  (stored F_2 vs refitted: max |diff| {res['max_abs_F2_refit_minus_stored']:.2g})")
    for r in res["rows"]:
        if "protocol_keep_errorless_bins" in r:
            lines.append(f"  ({r['A0']}, {r['phi']}, {_alpha_name(r['alpha'])}): protocol kT "
                         f"{r['protocol_keep_errorless_bins']:.3g} with the bin that has no error kept "
                         f"(d = 0.5 back in the fit), {r['protocol']:.3g} without")
    lines.append("")
    lines.append("verdict: " + res["verdict"])
    return "\n".join(lines)


def _m(c: dict) -> str:
    return "match" if c["match"] else ("MISMATCH" if c["significant_mismatch"] else "mismatch, < 2 errors")


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", help="docs/data/pair_gpu_h100.json (validation/pair_report.py's output)")
    ap.add_argument("--free", help="take the free-pair profiles from this pair_report.py JSON instead (a free-pair "
                                   "rerun with the pi/4 profile, configs/campaign/table1_free_pair.toml), and its "
                                   "weighted Table I where it has one (pair_report.py --fixed-json)")
    ap.add_argument("--json", help="write every number here")
    a = ap.parse_args(argv)
    data = json.loads(Path(a.pairs).read_text())
    if a.free:
        rerun = json.loads(Path(a.free).read_text())
        data["free"] = rerun["free"]
        if rerun.get("table1"):  # its weighted fit against these fixed pairs (pair_report.py --fixed-json)
            data["table1"] = rerun["table1"]
    res = compute(data)
    print(report(res))
    if a.json:
        res["source"] = str(a.pairs) if not a.free else f"{a.pairs} (fixed pairs), {a.free} (free pairs)"
        res["command"] = " ".join(["python", "validation/table1_protocols.py", *(argv if argv is not None
                                                                                  else sys.argv[1:])])
        Path(a.json).write_text(json.dumps(_clean(res), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
