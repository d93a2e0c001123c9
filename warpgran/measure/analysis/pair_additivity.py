"""Pair additivity in a mixture (issue 28): the intruders' g(r, alpha) against the free pair's.

For two intruders alone in the bed the relative position samples P(r, alpha) proportional to
exp(-U(r, alpha) / k_B T_eff): the free pair's g_2(r, alpha) = P / P_ideal *is*
exp(-U / k_B T_eff), with no fit and no model of U (the effective potential of the paper's
Sec. III.C is defined through it). Where the intruders' interactions add up pairwise, a dilute
mixture's g(r, alpha) equals g_2(r, alpha); where they part, three or more intruders matter
(shielding, many-body forces, or the intruders' own density in the bed). :func:`pair_g` puts the
free pair's ``pair_polar`` on the mixture's grid, :func:`compare` says where the two part.

Grid: r [sigma_g] in bins of ``dr`` from 0, alpha folded into [0, pi/2] in ``n_alpha`` equal bins
(:func:`warpgran.measure.analysis.order.pair_correlation`'s grid and normalisation).
"""

from __future__ import annotations

import math

import numpy as np

from .landscape import polar_bins


def pair_g(polar, L: float, dr: float, n_alpha: int, r_max: float) -> dict:
    """The free pair's g_2(r, alpha) = counts / (samples * A / L^2) on the grid (dr, n_alpha, r_max).

    ``polar`` is ``pair_polar`` (R, n_r + 1, n_a) of a free-pair run in a box of side ``L``; A =
    2 (r_2^2 - r_1^2) dalpha is the folded bin's area, so an ideal pair gives g_2 = 1. ``dr`` must
    be a whole number of the polar bins' width L / (2 n_r), ``n_alpha`` divide n_a and ``r_max``
    (at most L / 2) be a whole number of ``dr``. Returns ``r_edges``, ``alpha_edges``, ``g`` (the
    pooled counts over the pooled samples), ``g_err`` (the standard error of the realisations' g
    across realisations: each realisation one independent sample of the whole run) and
    ``realisations``.
    """
    pol = np.asarray(polar, dtype=np.float64)
    if pol.ndim != 3:
        raise ValueError(f"pair_polar of shape {pol.shape}: expected (realisations, n_r + 1, n_alpha)")
    r_edges_p, _ = polar_bins(pol, L)
    br, n_a = r_edges_p[1], pol.shape[-1]
    k = dr / br
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"dr = {dr}: not a whole number of the pair histogram's bin {br:g}")
    if n_a % n_alpha:
        raise ValueError(f"n_alpha = {n_alpha} does not divide the pair histogram's {n_a} angle bins")
    m = r_max / dr
    if abs(m - round(m)) > 1e-9 or not 0 < r_max <= L / 2 + 1e-9:
        raise ValueError(f"r_max = {r_max}: expected a whole number of dr = {dr} in (0, L/2 = {L / 2}]")
    k, m = round(k), round(m)
    R = pol.shape[0]
    counts = pol[:, :k * m].reshape(R, m, k, n_alpha, n_a // n_alpha).sum(axis=(2, 4))  # (R, m, n_alpha)
    samples = pol.sum(axis=(1, 2))  # every sample, the corners' bin included
    r_edges = dr * np.arange(m + 1)
    a_edges = np.linspace(0.0, 0.5 * math.pi, n_alpha + 1)
    area = 2.0 * np.diff(r_edges ** 2)[:, None] * np.diff(a_edges)[None, :]
    g_r = counts / (samples[:, None, None] * area / L ** 2)
    g = counts.sum(axis=0) / (samples.sum() * area / L ** 2)
    g_err = g_r.std(axis=0, ddof=1) / math.sqrt(R) if R > 1 else np.full_like(g, np.nan)
    return {"r_edges": r_edges, "alpha_edges": a_edges, "g": g, "g_err": g_err, "realisations": R}


def compare(g_mix, g_mix_err, g_pair, g_pair_err, r_edges, p_part: float = 1e-3) -> dict:
    """Where a mixture's g(r, alpha) parts from the free pair's, bin by bin and ring by ring.

    z = (g_mix - g_pair) / sqrt(err_mix^2 + err_pair^2) in every bin where both errors are
    positive and finite; ``chi2``, ``dof`` (such bins) and ``p`` over all of them. A ring (one r
    bin, every alpha) "parts" when its own chi^2 has a chance below ``p_part`` under additivity
    (1e-3: with some 20 rings about 2 % for a false parting anywhere); ``parting_r`` is the inner
    edge [sigma_g] of the first such ring, None if none parts. Returns ``z`` (NaN where no test),
    ``ring_chi2``, ``ring_dof``, ``ring_p`` as well.
    """
    from scipy.stats import chi2 as chi2_dist

    gm, em, gp, ep = (np.asarray(v, dtype=np.float64) for v in (g_mix, g_mix_err, g_pair, g_pair_err))
    if not gm.shape == em.shape == gp.shape == ep.shape:
        raise ValueError(f"shapes {gm.shape}, {em.shape}, {gp.shape}, {ep.shape}: expected one grid")
    err = np.hypot(em, ep)
    ok = np.isfinite(gm) & np.isfinite(gp) & np.isfinite(err) & (err > 0)
    z = np.where(ok, (gm - gp) / np.where(ok, err, 1.0), np.nan)
    ring_chi2 = np.nansum(z ** 2, axis=1)
    ring_dof = ok.sum(axis=1)
    ring_p = np.array([chi2_dist.sf(c, n) if n else math.nan for c, n in zip(ring_chi2, ring_dof)])
    parts = np.flatnonzero(ring_p < p_part)
    chi2, dof = float(np.nansum(z ** 2)), int(ok.sum())
    return {"z": z, "chi2": chi2, "dof": dof, "p": float(chi2_dist.sf(chi2, dof)) if dof else math.nan,
            "ring_chi2": ring_chi2, "ring_dof": ring_dof, "ring_p": ring_p,
            "parting_r": float(np.asarray(r_edges)[parts[0]]) if parts.size else None}
