"""Every number the paper's figures and Table I need, from records, in one call: :func:`paper_numbers`.

:func:`warpgran.plot.render` draws what this returns and computes nothing itself, so a script
that wants the figures' numbers (a report, a verdict) gets exactly the plotted ones from here.
"""

from __future__ import annotations

import warnings
from typing import Mapping

import numpy as np

from ..schema import INCLUSION_DIAMETER
from .bed import bed_energy_stats
from .common import condition, config_value
from .forces import cos2_fit, force_curves, inverse_square_fit, threshold_linear_fit
from .formation import effective_temperature_table
from .jumps import jump_distribution, jump_statistics, msd_curve
from .landscape import (coarsen_landscape, conditional_angular, display_factor, fold_landscape, inverse_distance_fit,
    landscape_density, minus_log, radial_density)
from .profiles import additivity, profile_excess, profile_strip

#: mean counts per displayed folded landscape cell (Fig. 3): a 10 % error per cell if the counts
#: were independent (they are correlated in time, so more), so that its colour scale
#: (-ln(P/P(inf)) in [-1, 1]) is not filled by shot noise
LANDSCAPE_MIN_COUNTS = 100.0


def records_of(results) -> list[dict]:
    """One record (a mapping) or a sequence of them, as a list of dicts."""
    if isinstance(results, Mapping):
        return [dict(results)]
    return [dict(r) for r in results]


def record_condition(rec: Mapping) -> dict:
    """:func:`condition` of a record's ``config``, overridden by its own ``L``, ``phi``, ``A0``,
    ``mode``, ``d``, ``alpha`` keys (records without a config carry these directly)."""
    c = condition(rec["config"]) if "config" in rec else {}
    c.update({k: rec[k] for k in ("L", "phi", "A0", "mode", "d", "alpha") if k in rec})
    return c


def lambda_x(rec: Mapping) -> float:
    """The record's noise strength Lambda_x [m0^2 sigma_g^2 / tau^3] (1 where it has no config)."""
    try:
        return float(config_value(rec["config"], "noise.Lambda_x"))
    except (KeyError, AttributeError, TypeError):
        return 1.0


def b2_threshold(cos2_fits: Mapping) -> dict | None:
    """Fig. 7(c)'s threshold-linear fit of B_2(A0) (:func:`threshold_linear_fit`) at one phi: the
    paper's sweep is in A0 at phi = 0.75, and amplitudes of several packings are not one curve.
    Fits the phi with the most amplitudes (of two with as many, the larger phi) if it has at
    least 4 (the fit has 3 parameters), else returns None; the result carries that ``phi``.
    ``cos2_fits`` maps (A0, phi) to :func:`cos2_fit` results."""
    by_phi: dict = {}
    for g in cos2_fits:
        by_phi.setdefault(g[1], []).append(g)
    best = sorted(max(by_phi.values(), key=lambda gs: (len(gs), gs[0][1]), default=[]))
    if len(best) < 4:
        return None
    thr = threshold_linear_fit([x[0] for x in best], [cos2_fits[x]["B_2"] for x in best],
                               [cos2_fits[x]["B_2_err"] for x in best])
    thr["phi"] = best[0][1]
    return thr


def _radial_fit(rad: dict, L: float, tail_d_min: float) -> dict:
    """Fig. 4's a/d tail fit of one free pair, or where too few samples allow one the ideal-gas
    reference P(inf) = 1/L^2 with ``a`` NaN."""
    dmax = L / 2 - INCLUSION_DIAMETER - 0.5
    try:
        return inverse_distance_fit(rad, d_min=min(tail_d_min, 0.5 * dmax), d_max=dmax)
    except (ValueError, np.linalg.LinAlgError):
        P0 = 1.0 / L ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            return {"d": rad["d"], "a": np.nan, "a_err": np.nan, "P_inf": P0, "range": (np.inf, None),
                    "minus_log_ratio": minus_log(rad["P"]) + np.log(P0), "minus_log_ratio_err": rad["P_err"] / rad["P"]}


def _free_numbers(free: list, tail_d_min: float, r_star: float, min_counts: float) -> dict:
    # display bins: wide enough that Fig. 3's folded cells (four mirror cells each) hold
    # min_counts counts on average, and Fig. 2's cells a quarter of that (there -ln P spans
    # several units): at L = 32 and the measured 0.05 sigma_g, fig02's full 6e6 samples are
    # shown in 0.1 bins, a 2.6e5-sample reduced run in 0.4 bins
    hists = [coarsen_landscape(r["pair_landscape"], display_factor(r["pair_landscape"], min_counts / 4))
             for r, _ in free]
    fits = [_radial_fit(radial_density(r["pair_polar"], c["L"]), c["L"], tail_d_min) for r, c in free]
    k = int(np.argmax([c["phi"] * 10 + c["A0"] for _, c in free]))
    folded = fold_landscape(hists[k])  # Fig. 2's display bins
    bw = free[k][1]["L"] / hists[k].shape[0]
    return {"keys": [(c["A0"], c["phi"]) for _, c in free],
            "landscapes": [landscape_density(h, c["L"]) for h, (_, c) in zip(hists, free)],
            "radial_fits": fits,
            "anisotropy": {"index": k, "P": folded / (folded.sum() * 4 * bw * bw), "bin": bw,
                           "P_inf": fits[k]["P_inf"]},
            "angular": [conditional_angular(r["pair_polar"], c["L"], r_star=r_star) for r, c in free]}


def _fixed_numbers(fixed: list, free: list, tail_d_min: float) -> dict:
    curves = force_curves([{**r, **{k: c[k] for k in ("d", "alpha", "A0", "phi")}} for r, c in fixed])
    tail = {key: inverse_square_fit(cur["d"], cur["F_r"], cur["F_r_err"], tail_d_min)
            for key, cur in curves.items() if np.sum(cur["d"] >= tail_d_min) >= 2}
    cos2 = {}
    for g in sorted({k[:2] for k in tail}):
        ks = [k for k in tail if k[:2] == g]
        if len(ks) >= 3:
            cos2[g] = cos2_fit([k[2] for k in ks], [tail[k]["F_2"] for k in ks], [tail[k]["F_2_err"] for k in ks])
    rows = []
    lands = {(c["A0"], c["phi"]): {"pair_polar": r["pair_polar"], "L": c["L"]} for r, c in free}
    if lands and any(k[:2] in lands for k in curves):
        try:
            rows = effective_temperature_table({k: v for k, v in curves.items() if k[:2] in lands and k in tail},
                                               lands, tail_d_min)
        except (ValueError, np.linalg.LinAlgError) as e:  # a landscape too sparse at the fixed-pair gaps
            warnings.warn(f"no formation-energy figure or T_eff table: {e.__class__.__name__}: {e} "
                          f"(too few free-pair samples at the fixed-pair gaps?)", stacklevel=3)
            rows = []
    return {"curves": curves, "tail_fits": tail, "cos2_fits": cos2, "threshold": b2_threshold(cos2),
            "teff_rows": rows}


def _excess(rec: Mapping, c: Mapping, bulk: Mapping, d) -> dict:
    strip = profile_strip(rec["profile"], rec["profile_samples"], c["L"])
    return profile_excess(strip, {"e_k": bulk["e_k"], "t_k": bulk["t_k"], "phi": c.get("phi")}, d)


def _profile_numbers(fixed: list, singles: list, bulk_of: Mapping) -> list:
    out = []
    for r, c in [x for x in fixed if "profile" in x[0]]:
        ex = _excess(r, c, bulk_of[id(r)], c["d"])
        add = None
        # the single-inclusion profile along the same axis (same alpha) when there is one
        same = [x for x in singles if (x[1]["A0"], x[1]["phi"]) == (c["A0"], c["phi"])]
        same.sort(key=lambda x: x[1].get("alpha") != c.get("alpha"))
        for rs, cs in same[:1]:
            ex1 = _excess(rs, cs, bulk_of[id(rs)], None)
            hh = ex["h"][np.isfinite(ex["h"]) & (ex["h"] < 0)]
            add = {k: (hh, *additivity(ex1, k, c["d"], hh)) for k in ("delta_e_k", "delta_t_k", "delta_phi")}
        out.append({"key": (c["A0"], c["phi"], c["alpha"], c["d"]), "excess": ex, "additivity": add})
    return out


def paper_numbers(results, tail_d_min: float = 3.0, r_star: float = 2.0,
                  landscape_min_counts: float = LANDSCAPE_MIN_COUNTS) -> dict:
    """Every number of the paper's figures and Table I that ``results`` support (plain data).

    ``results`` is one record or a list of records, one per condition: a mapping of result
    names (as :meth:`warpgran.observables.Measurement.results`, "stack" results concatenated
    over realisations, "sum" results summed) plus ``config``, the run's
    :class:`~warpgran.config.Config` or its ``to_dict()`` (or the keys ``L``, ``phi``, ``A0``,
    ``mode``, ``d``, ``alpha`` directly). ``tail_d_min`` [sigma_g] is where the 1/d (Fig. 4) and
    1/d^2 (Fig. 7, T_eff) tails start; ``r_star`` [sigma_g] splits Fig. 5's near and far angular
    distributions; ``landscape_min_counts`` sets Figs. 2-3's display bins (mean counts per folded
    Fig. 3 cell, a quarter of that per Fig. 2 cell). Units: sigma_g, m0, tau.

    Returns a dict with a key per family the records hold (absent when none does):

    ``free`` (records with ``pair_polar``), lists in record order:
        ``keys``: (A0, phi) per record; ``landscapes``: Fig. 2's :func:`landscape_density` in
        display bins (``P`` [sigma_g^-2], ``centres``, ``bin``); ``radial_fits``: Fig. 4's
        :func:`inverse_distance_fit` (``a`` [sigma_g], -ln(P/P(inf)) against ``d``; ``a`` NaN
        and P(inf) = 1/L^2 where the tail has too few samples); ``anisotropy``: Fig. 3's folded
        first quadrant of the record ``index`` with the largest (phi, A0): ``P`` [sigma_g^-2]
        (nq, nq), ``bin`` [sigma_g], ``P_inf``; ``angular``: Fig. 5's :func:`conditional_angular`.
    ``fixed`` (records with ``pair_forces`` and mode "fixed"):
        ``curves``: :func:`force_curves`, {(A0, phi, alpha): F_r(d), F_t(d) [m0 sigma_g / tau^2]}
        (Fig. 6); ``tail_fits``: {(A0, phi, alpha): :func:`inverse_square_fit`} (``F_2``
        [m0 sigma_g^3 / tau^2]) of curves with two gaps >= tail_d_min; ``cos2_fits``:
        {(A0, phi): :func:`cos2_fit`} (B_2, B_0) of those with three angles; ``threshold``:
        :func:`b2_threshold` or None (Fig. 7); ``teff_rows``: Table I and Figs. 8-9,
        :func:`effective_temperature_table` of the curves whose (A0, phi) has free pairs too
        (``kT`` [m0 sigma_g^2 / tau^2], ``U0``, ``chi2``, ``dof``; alpha None: the angle
        average), ``[]`` when there are none (or too few free-pair samples: then a warning).
    ``profiles`` (fixed-pair records with ``profile``), one dict each: ``key`` (A0, phi,
        alpha, d); ``excess``: Fig. 10's :func:`profile_excess` (relative delta e_k, delta t_k,
        delta phi against the surface distance ``h`` [sigma_g]); ``additivity``: None, or with a
        single-inclusion record at the same (A0, phi) (same alpha preferred) {name: (h,
        superposed value, error)} for h < 0 (:func:`additivity`).
    ``bed`` (records with ``bed_energies`` and mode "none"): Fig. 11's points, dicts of ``phi``,
        ``A0``, ``Lambda_x`` and :func:`bed_energy_stats` (``e_k``, ``t_k``, ``e_k_minus_t_k``
        [m0 sigma_g^2 / tau^2], with ``_err``); present only with at least two phi.
    ``jumps`` (records with ``jump_moments``): ``keys`` (A0, phi); ``distributions``
        (:func:`jump_distribution`, [sigma_g^-1]), ``statistics`` (:func:`jump_statistics`),
        ``msd`` (:func:`msd_curve`, [sigma_g^2]) for Fig. 12.
    """
    recs = [(r, record_condition(r)) for r in records_of(results)]
    free = [(r, c) for r, c in recs if "pair_polar" in r]
    fixed = [(r, c) for r, c in recs if "pair_forces" in r and c.get("mode") == "fixed"]
    singles = [(r, c) for r, c in recs if "profile" in r and c.get("mode") == "single"]
    out: dict = {}
    if free:
        out["free"] = _free_numbers(free, tail_d_min, r_star, landscape_min_counts)
    if fixed:
        out["fixed"] = _fixed_numbers(fixed, free, tail_d_min)
    bulk_of = {id(r): bed_energy_stats(r["bed_energies"]) for r, _ in recs if "bed_energies" in r}
    profiles = _profile_numbers(fixed, singles, bulk_of)
    if profiles:
        out["profiles"] = profiles
    pts = [{"phi": c["phi"], "A0": c["A0"], "Lambda_x": lambda_x(r), **bulk_of[id(r)]}
           for r, c in recs if id(r) in bulk_of and c.get("mode", "none") == "none"]
    if len({p["phi"] for p in pts}) >= 2:
        out["bed"] = pts
    jumps = [(r, c) for r, c in recs if "jump_moments" in r]
    if jumps:
        bins = [config_value(r["config"], "measure.jump_bin") if "config" in r else r["jump_bin"] for r, _ in jumps]
        out["jumps"] = {"keys": [(c["A0"], c["phi"]) for _, c in jumps],
                        "distributions": [jump_distribution(r["jump_hist_xy"], r["jump_hist_abs"], b)
                                          for (r, _), b in zip(jumps, bins)],
                        "statistics": [jump_statistics(r["jump_moments"]) for r, _ in jumps],
                        "msd": [msd_curve(r["msd"]) for r, _ in jumps]}
    return out
