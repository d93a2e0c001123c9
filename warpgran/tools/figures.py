"""One function per paper figure, from analysed arrays (see :mod:`warpgran.measure.analysis`).

Every function takes the outputs of analysis functions and returns a
:class:`matplotlib.figure.Figure` built with matplotlib's object API (no pyplot, no global
backend switch). Error bars are the analysis' standard errors. :func:`warpgran.tools.plot.render`
chooses which figures a set of results supports and writes them.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..measure import analysis as an
from ..measure import schema

SIGMA_I = schema.INCLUSION_DIAMETER


def label_log_axes(ax, numticks: int = 6):
    """Tick labels on every log axis of ``ax`` whatever its span: decades as major ticks; where
    the view spans less than a decade (no or one decade tick inside it) the minor ticks at 2, 3
    and 5 x 10^n are labelled too ("0.03"), else they stay unlabelled (they would overlap). Call
    after the data are drawn (the span is the autoscaled view)."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

    for axis, limits in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        if axis.get_scale() != "log":
            continue
        lo, hi = sorted(limits)
        axis.set_major_locator(LogLocator(base=10, numticks=numticks))
        decades = [e for e in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
                   if lo <= 10.0**e <= hi] if lo > 0 else [0, 1]
        if len(decades) < 2:
            axis.set_minor_locator(LogLocator(base=10, subs=(2.0, 3.0, 5.0), numticks=numticks))
            every_minor = LogFormatterSciNotation(labelOnlyBase=False, minor_thresholds=(math.inf, math.inf))
            axis.set_minor_formatter(every_minor)
        else:
            axis.set_minor_formatter(NullFormatter())


def _colors(n):
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.9, max(n, 1))]


def condition_label(key) -> str:
    """A legend label (LaTeX) of a condition key ``(A0, phi)`` or ``(A0, phi, alpha)``, alpha in radians."""
    A0, phi = key[:2]
    s = rf"$\phi$ = {phi:g}, $A_0$ = {A0:g}"
    if len(key) > 2 and key[2] is not None:
        s += rf", $\alpha$ = {math.degrees(key[2]):.0f}$^\circ$"
    return s


#: legends with more entries than this go below the panels, not over the data
LEGEND_INSIDE_MAX = 6


def _legend(fig: Figure, ax, fontsize=6):
    """A legend of ``ax``'s curves: inside the axes when short, below the figure when long."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    if len(handles) > LEGEND_INSIDE_MAX:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(4, math.ceil(len(handles) / 3)),
                   fontsize=fontsize)
    else:
        ax.legend(fontsize=fontsize)


def _caption(fig: Figure, text: str):
    """What the figure's error bars (and dashed lines) are, in small type under the panels,
    wrapped to the figure's width (about 16 characters of 7-point type per inch)."""
    import textwrap

    text = "\n".join(textwrap.wrap(text, max(30, int(16 * fig.get_figwidth()))))
    if fig.legends:  # a legend below the panels already: the caption heads it, not under it
        fig.legends[0].set_title(text, prop={"size": 7})
    else:
        fig.supxlabel(text, fontsize=7, color="0.3")


def _force_error_caption(curves: Mapping) -> str:
    """Caption of force figures: which error (realisations or blocks, :func:`analysis.pair_force_stats`)
    and how many realisations are behind each point."""
    R = np.concatenate([np.atleast_1d(c["R"]) for c in curves.values() if "R" in c]) if curves else np.array([])
    if R.size == 0:
        return "error bars: standard errors"
    n = f"n = {R.min()}" if R.min() == R.max() else f"n = {R.min()} to {R.max()}"
    if R.min() >= 4:
        return f"error bars: standard error across realisations, {n}"
    return f"error bars: block-average standard error (fewer than 4 realisations: {n})"


def fig_landscape(densities: Sequence[dict], labels: Sequence[str], r_max: float = 5.0) -> Figure:
    """Fig. 2: heat maps with contours of -ln P(r_x, r_y) (one panel per condition), contact disc in grey."""
    n = max(len(densities), 1)
    fig = Figure(figsize=(3.2 * n, 3.0), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    panels = []
    for dens in densities:
        c = dens["centres"]
        m = np.abs(c) <= r_max
        panels.append((c[m], an.minus_log(dens["P"][np.ix_(m, m)]).T))  # rows = r_y for imshow/contour
    # one colour scale for every panel (one colour bar), so that equal colours are equal -ln P
    finite = [F[np.isfinite(F)] for _, F in panels if np.isfinite(F).any()]
    vmin = min(float(f.min()) for f in finite) if finite else None
    vmax = max(float(f.max()) for f in finite) if finite else None
    im = None
    for ax, (cm, F), lab in zip(axes, panels, labels):
        X, Y = np.meshgrid(cm, cm)
        im = ax.pcolormesh(X, Y, F, shading="nearest", cmap="magma_r", vmin=vmin, vmax=vmax)
        if np.isfinite(F).sum() > 4:
            ax.contour(X, Y, np.nan_to_num(F, nan=np.nanmax(F)), levels=8, colors="k", linewidths=0.5)
        ax.add_patch(_disc(SIGMA_I))
        ax.set_aspect("equal")
        ax.set_xlabel(r"$r_x$ [$\sigma_g$]")
        ax.set_ylabel(r"$r_y$ [$\sigma_g$]")
        ax.set_title(lab, fontsize=8)
    if im is not None:
        fig.colorbar(im, ax=list(axes), label=r"$-\ln P$")
    return fig


def _disc(radius):
    from matplotlib.patches import Circle

    return Circle((0, 0), radius, color="0.7", zorder=3)


def fig_anisotropy(folded_P: np.ndarray, bin_width: float, P_inf: float, label: str = "") -> Figure:
    """Fig. 3: first-quadrant -ln(P / P(inf)) at long range; the exclusion zone P < P(inf) outlined in magenta."""
    fig = Figure(figsize=(4.2, 3.6), layout="constrained")
    ax = fig.subplots()
    nq = folded_P.shape[0]
    c = bin_width * (np.arange(nq) + 0.5)
    X, Y = np.meshgrid(c, c)
    F = (an.minus_log(folded_P) + math.log(P_inf)).T
    im = ax.pcolormesh(X, Y, F, shading="nearest", cmap="RdBu_r", vmin=-1, vmax=1)
    good = np.nan_to_num(F, nan=0.0)
    if np.ptp(good) > 0:
        ax.contour(X, Y, good, levels=[0.0], colors="magenta", linewidths=1.0)
    ax.add_patch(_disc(SIGMA_I))
    ax.set_aspect("equal")
    ax.set_xlabel(r"$|r_x|$ [$\sigma_g$]")
    ax.set_ylabel(r"$|r_y|$ [$\sigma_g$]")
    ax.set_title(label, fontsize=8)
    fig.colorbar(im, ax=ax, label=r"$-\ln(P/P(\infty))$")
    return fig


def fig_radial(fits: Sequence[dict], labels: Sequence[str]) -> Figure:
    """Fig. 4: -ln(P(d)/P(inf)) against d with error bars and the fitted a/d tail (dashed)."""
    fig = Figure(figsize=(4.5, 3.4), layout="constrained")
    ax = fig.subplots()
    for fit, lab, col in zip(fits, labels, _colors(len(fits))):
        d = fit["d"]
        m = d >= 0
        ax.errorbar(d[m], fit["minus_log_ratio"][m], yerr=fit["minus_log_ratio_err"][m], fmt=".", ms=3, color=col,
                    label=f"{lab}: $a$ = {fit['a']:.3g} $\\pm$ {fit['a_err']:.2g}")
        if np.isfinite(fit["a"]):
            dd = np.linspace(max(fit["range"][0], 0.2), d.max(), 100)
            ax.plot(dd, fit["a"] / dd, "--", color=col)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel(r"$d$ [$\sigma_g$]")
    ax.set_ylabel(r"$-\ln(P(d)/P(\infty))$")
    ax.legend(fontsize=7)
    _caption(fig, "error bars: jackknife standard error over realisations")
    return fig


def fig_angular(angulars: Sequence[dict], labels: Sequence[str]) -> Figure:
    """Fig. 5: P_<(r*; alpha) (a) and P_>(r*; alpha) (b) with the isotropic 2/pi (dashed)."""
    fig = Figure(figsize=(7.0, 3.0), layout="constrained")
    axes = fig.subplots(1, 2)
    for a, lab, col in zip(angulars, labels, _colors(len(angulars))):
        for ax, k in zip(axes, ("P_lt", "P_gt")):
            ax.errorbar(np.degrees(a["alpha"]), a[k], yerr=a[k + "_err"], fmt="o-", ms=3, color=col, label=lab)
    for ax, t in zip(axes, (r"(a) $d < r^*$", r"(b) $d > r^*$")):
        ax.axhline(2 / np.pi, color="k", ls="--", lw=0.8)
        ax.set_xlabel(r"$\alpha$ [$^\circ$]")
        ax.set_title(t, fontsize=9)
    axes[0].set_ylabel(r"$P(\alpha)$")
    axes[0].legend(fontsize=7)
    _caption(fig, "error bars: jackknife standard error over realisations; dashed: isotropic $2/\\pi$")
    return fig


def fig_forces(curves: Mapping) -> Figure:
    """Fig. 6: F_r (top) and F_t (bottom) against d, one panel column per phi, colour by alpha,
    squares for the largest A0 and circles for the others."""
    phis = sorted({k[1] for k in curves})
    A0s = sorted({k[0] for k in curves})
    alphas = sorted({k[2] for k in curves})
    cols = dict(zip(alphas, _colors(len(alphas))))
    fig = Figure(figsize=(3.6 * len(phis), 5.0), layout="constrained")
    axes = fig.subplots(2, len(phis), squeeze=False)
    for (A0, phi, alpha), c in sorted(curves.items()):
        j = phis.index(phi)
        mk = "s" if A0 == A0s[-1] else "o"
        lab = rf"$A_0$ = {A0:g}, $\alpha$ = {math.degrees(alpha):.0f}$^\circ$"
        axes[0, j].errorbar(c["d"], c["F_r"], yerr=c["F_r_err"], fmt=mk + "-", ms=3, color=cols[alpha], label=lab)
        axes[1, j].errorbar(c["d"], c["F_t"], yerr=c["F_t_err"], fmt=mk + "-", ms=3, color=cols[alpha])
    for j, phi in enumerate(phis):
        axes[0, j].set_title(rf"$\phi$ = {phi:g}", fontsize=9)
        for i, name in enumerate((r"$F_r$", r"$F_t$")):
            axes[i, j].axhline(0, color="k", lw=0.5)
            axes[i, j].set_ylabel(name + r" [$m_0 \sigma_g / \tau^2$]")
            axes[i, j].set_xlabel(r"$d$ [$\sigma_g$]")
    _legend(fig, axes[0, 0], fontsize=6)
    _caption(fig, _force_error_caption(curves))
    return fig


def fig_long_range(curves: Mapping, tail_fits: Mapping, cos2_fits: Mapping, threshold: dict | None = None) -> Figure:
    """Fig. 7: (a) F_r d^2 with the fitted F_2 (lines), (b) F_2 against cos^2 alpha with
    B_2 cos^2 + B_0, (c) B_2 against A0 with the threshold-linear fit."""
    fig = Figure(figsize=(10.0, 3.2), layout="constrained")
    axes = fig.subplots(1, 3)
    keys = sorted(curves)
    for key, col in zip(keys, _colors(len(keys))):
        c = curves[key]
        m = c["d"] > 0
        axes[0].errorbar(c["d"][m], c["F_r"][m] * c["d"][m] ** 2, yerr=c["F_r_err"][m] * c["d"][m] ** 2, fmt=".",
                         ms=3, color=col, label=condition_label(key))
        if key in tail_fits:
            axes[0].axhline(tail_fits[key]["F_2"], color=col, ls="--", lw=0.8)
    axes[0].set_xlabel(r"$d$ [$\sigma_g$]")
    axes[0].set_ylabel(r"$F_r d^2$ [$m_0 \sigma_g^3 / \tau^2$]")
    _legend(fig, axes[0], fontsize=6)
    groups = sorted(cos2_fits)
    for g, col in zip(groups, _colors(len(groups))):
        pts = [(k[2], tail_fits[k]) for k in tail_fits if k[:2] == g]
        a = np.array([p[0] for p in pts])
        F2 = np.array([p[1]["F_2"] for p in pts])
        E = np.array([p[1]["F_2_err"] for p in pts])
        axes[1].errorbar(np.cos(a) ** 2, F2, yerr=E, fmt="o", ms=3, color=col, label=condition_label(g))
        x = np.linspace(0, 1, 20)
        f = cos2_fits[g]
        axes[1].plot(x, f["B_2"] * x + f["B_0"], color=col, lw=0.8)
    axes[1].set_xlabel(r"$\cos^2\alpha$")
    axes[1].set_ylabel(r"$F_2$ [$m_0 \sigma_g^3 / \tau^2$]")
    if groups:
        axes[1].legend(fontsize=6)
    else:  # a cos^2 fit needs three angles at one (A0, phi)
        axes[1].text(0.5, 0.5, "fewer than 3 angles:\nno $\\cos^2$ fit", ha="center", va="center",
                     transform=axes[1].transAxes, fontsize=8)
    if cos2_fits:
        for phi in sorted({g[1] for g in groups}):
            gs = [g for g in groups if g[1] == phi]
            axes[2].errorbar([g[0] for g in gs], [cos2_fits[g]["B_2"] for g in gs],
                             yerr=[cos2_fits[g]["B_2_err"] for g in gs], fmt="s", ms=4, label=rf"$\phi$ = {phi:g}")
        if threshold is not None:
            x = np.linspace(0, max(g[0] for g in groups) * 1.05, 100)
            at = f" ($\\phi$ = {threshold['phi']:g})" if "phi" in threshold else ""
            axes[2].plot(x, threshold["F"] * (threshold["B_0"] + np.maximum(0, x - threshold["A0c"])), "k-", lw=0.8,
                         label=f"$A_0^c$ = {threshold['A0c']:.2f} $\\pm$ {threshold['A0c_err']:.2f}{at}")
        axes[2].legend(fontsize=7)
    axes[2].set_xlabel(r"$A_0$ [$\sigma_g$]")
    axes[2].set_ylabel(r"$B_2$ [$m_0 \sigma_g^3 / \tau^2$]")
    _caption(fig, _force_error_caption(curves) + "; dashed: fitted $F_2$")
    return fig


def fig_formation_energy(rows: Sequence[dict]) -> Figure:
    """Figs. 8 and 9: U_alpha(d) (lines, with error band) and -kT_eff ln P + U_0 (points) for
    each angle, and the angle-averaged <U>_alpha (right panel)."""
    fig = Figure(figsize=(8.0, 3.4), layout="constrained")
    axes = fig.subplots(1, 2)
    per = [r for r in rows if r["alpha"] is not None]
    avg = [r for r in rows if r["alpha"] is None]
    for ax, sel in ((axes[0], per), (axes[1], avg)):
        for r, col in zip(sel, _colors(len(sel))):
            lab = condition_label((r["A0"], r["phi"], r["alpha"])) + f": $k T_{{eff}}$ = {r['kT']:.3g} $\\pm$ {r['kT_err']:.2g}"
            ax.plot(r["d"], r["U"], color=col, label=lab)
            ax.fill_between(r["d"], r["U"] - r["U_err"], r["U"] + r["U_err"], color=col, alpha=0.25, lw=0)
            ax.plot(r["d_fit"], -r["kT"] * r["lnP_fit"] + r["U0"], "o", ms=3, mfc="none", color=col)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel(r"$d$ [$\sigma_g$]")
        ax.legend(fontsize=6)
    axes[0].set_ylabel(r"$U_\alpha(d)$ [$m_0 \sigma_g^2 / \tau^2$]")
    axes[1].set_ylabel(r"$\langle U \rangle_\alpha(d)$ [$m_0 \sigma_g^2 / \tau^2$]")
    _caption(fig, "bands: propagated standard error of $U$; points: $-k T_{eff} \\ln P + U_0$")
    return fig


def fig_profiles(excess: dict, additive: dict | None = None, title: str = "") -> Figure:
    """Fig. 10: delta e_k(h), delta t_k(h) and delta phi(h) against the surface distance h; hollow
    points: the superposition of single-inclusion profiles in the gap."""
    fig = Figure(figsize=(4.8, 3.4), layout="constrained")
    ax = fig.subplots()
    h = excess["h"]
    inner = np.isfinite(h) & (h < 0)
    names = {"delta_e_k": r"$\delta e_k$", "delta_t_k": r"$\delta t_k$", "delta_phi": r"$\delta \phi$"}
    for key, col in (("delta_e_k", "C0"), ("delta_t_k", "C3"), ("delta_phi", "c")):
        if key in excess:
            ho, vo, eo = an.fold_outer(excess, key)  # h > 0: both sides averaged
            hh = np.concatenate([h[inner], ho])
            vv = np.concatenate([excess[key][inner], vo])
            ee = np.concatenate([excess[key + "_err"][inner], eo])
            o = np.argsort(hh)
            ax.errorbar(hh[o], vv[o], yerr=ee[o], fmt="-", lw=0.8, color=col, label=names[key])
            if additive and key in additive:
                hh, v, e = additive[key]
                ax.errorbar(hh, v, yerr=e, fmt="o", mfc="none", ms=3, color=col)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5, ls=":")
    ax.set_xlabel(r"$h$ [$\sigma_g$]")
    ax.set_ylabel("relative excess")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7)
    _caption(fig, "error bars: jackknife standard error over realisations")
    return fig


def fig_kinetic_energies(points: Sequence[dict]) -> Figure:
    """Fig. 11: (a) t_k / Lambda_x, (b) e_k - t_k against pi^2 A0^2 (dashed), (c) e_k / (m omega^2 sigma^2),
    against phi, one line per A0. ``points`` are dicts with ``phi``, ``A0``, ``Lambda_x`` and
    :func:`warpgran.analysis.bed_energy_stats` keys."""
    fig = Figure(figsize=(10.0, 3.0), layout="constrained")
    axes = fig.subplots(1, 3)
    groups = sorted({(p["A0"], p.get("Lambda_x", 1.0)) for p in points})
    several_lambda = len({g[1] for g in groups}) > 1
    for (A0, lam_x), col in zip(groups, _colors(len(groups))):
        ps = sorted([p for p in points if (p["A0"], p.get("Lambda_x", 1.0)) == (A0, lam_x)], key=lambda p: p["phi"])
        phi = np.array([p["phi"] for p in ps])
        lam = np.array([p.get("Lambda_x", 1.0) for p in ps])
        get = lambda k: np.array([p[k] for p in ps])  # noqa: E731
        lab = f"$A_0$ = {A0:g}" + (f", $\\Lambda_x$ = {lam_x:g}" if several_lambda else "")
        axes[0].errorbar(phi, get("t_k") / lam, yerr=get("t_k_err") / lam, fmt="o-", ms=3, color=col, label=lab)
        axes[1].errorbar(phi, get("e_k_minus_t_k"), yerr=get("e_k_minus_t_k_err"), fmt="o-", ms=3, color=col)
        axes[1].axhline(np.pi**2 * A0**2, color=col, ls="--", lw=0.8)
        w2 = (2 * np.pi) ** 2
        axes[2].errorbar(phi, get("e_k") / w2, yerr=get("e_k_err") / w2, fmt="o-", ms=3, color=col)
    for ax, lab in zip(axes, (r"$t_k / \Lambda_x$ [$\tau$]", r"$e_k - t_k$ [$m_0 \sigma_g^2 / \tau^2$]",
                              r"$e_k / (m_0 \omega^2 \sigma_g^2)$")):
        ax.set_xlabel(r"$\phi$")
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=7)
    _caption(fig, "error bars: standard error across realisations; dashed: $\\pi^2 A_0^2$")
    return fig


def fig_jumps(dists: Sequence[dict], stats: Sequence[dict], labels: Sequence[str],
              msds: Sequence[dict] | None = None) -> Figure:
    """Fig. 12: P(Delta_x), P(Delta_y) (log scale) with Gaussians of the measured variance
    (dashed), excess kurtosis in the legend; MSD against lag (right) when given."""
    n = 3 if msds else 2
    # many conditions (a whole phi x A0 sweep): the legend goes below the panels, two columns,
    # and the figure grows with it (inside a panel it squeezed the axes to zero size, and the
    # log axes could not be drawn)
    below = len(dists) > 6
    fig = Figure(figsize=(3.4 * n, 3.0 + (0.11 * math.ceil(len(dists) / 2) if below else 0.0)),
                 layout="constrained")
    axes = fig.subplots(1, n)
    for dist, st, lab, col in zip(dists, stats, labels, _colors(len(dists))):
        for k, ax in enumerate(axes[:2]):
            ax_ = "xy"[k]
            P, E = dist["P_xy"][k], dist["P_xy_err"][k]
            m = P > 0
            # a bin of one count has E = P: its lower bar would reach 0, -inf on the log axis
            low = np.minimum(E[m], 0.9 * P[m])
            ax.errorbar(dist["centres"][m], P[m], yerr=[low, E[m]], fmt=".", ms=2, color=col,
                        label=f"{lab}: kurtosis {st['kurtosis_' + ax_]:.2f} $\\pm$ {st['kurtosis_' + ax_ + '_err']:.2f}")
            v = st["var_" + ax_]
            x = dist["centres"]
            g = np.exp(-((x - st["mean_" + ax_]) ** 2) / (2 * v)) / np.sqrt(2 * np.pi * v)
            # the Gaussian only down to the smallest measured density: over the whole range it
            # falls to 1e-240 and squeezes the data into the top of the axis
            shown = g >= 0.3 * P[m].min() if m.any() else np.zeros(len(g), dtype=bool)
            ax.plot(x[shown], g[shown], "--", color=col, lw=0.8)
            ax.set_yscale("log")
            ax.set_xlabel(rf"$\Delta_{ax_}$ [$\sigma_g$]")
            ax.set_ylabel(rf"$P(\Delta_{ax_})$ [$\sigma_g^{{-1}}$]")
    if below:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=6)
    else:
        axes[0].legend(fontsize=6)
    if msds:
        for cur, lab, col in zip(msds, labels, _colors(len(msds))):
            axes[2].errorbar(cur["lag"], cur["msd"], yerr=cur["msd_err"], fmt="o-", ms=3, color=col, label=lab)
        axes[2].set_xscale("log")
        axes[2].set_yscale("log")
        axes[2].set_xlabel(r"lag [cycles = $\tau$]")
        axes[2].set_ylabel(r"MSD [$\sigma_g^2$]")
    _caption(fig, "error bars: jackknife standard error over realisations; dashed: Gaussians of the measured variance")
    return fig


def _angle_label(alpha: float) -> str:
    return rf"$\alpha$ = {math.degrees(alpha):.3g}$^\circ$"


def fig_verdict(curves: Mapping, tails: Mapping, window: tuple[float, float] = (4.0, 8.0),
                d_min: float = 2.0) -> Figure:
    """The long-range verdict (Fig. 7 as the campaign measured it): per condition (phi, A0) one
    panel of F_r(d) at each alpha, with the tail window shaded; last, the tail average of F_r
    over the window against alpha for every condition.

    ``curves`` is ``{(phi, A0): {alpha: {"d", "F_r", "F_r_err", "R"}}}`` (alpha in radians,
    validation/verdict.py's ``curves_by_condition``), ``tails`` ``{(phi, A0): {alpha: (F_r_tail,
    error)}}``. Points below ``d_min`` (contact, where F_r is 10 to 100 times the tail) are left
    out so the tail can be read. Units: d [sigma_g], F_r [m0 sigma_g / tau^2].
    """
    conds = sorted(curves)
    ncols = len(conds) + 1
    fig = Figure(figsize=(3.0 * ncols, 3.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, ncols, sharey=False))
    alphas = sorted({a for c in conds for a in curves[c]})
    colours = dict(zip(alphas, _colors(len(alphas))))
    markers = dict(zip(alphas, "osD^v<>"))
    shift = 0.04 * (np.arange(len(alphas)) - (len(alphas) - 1) / 2)  # side by side, not on top
    for ax, cond in zip(axes, conds):
        ax.axvspan(*window, color="0.92", zorder=0)
        ax.axhline(0.0, color="0.5", lw=0.8, zorder=1)
        for a, dx in zip(alphas, shift):
            c = curves[cond].get(a)
            if c is None:
                continue
            m = c["d"] >= d_min
            ax.errorbar(c["d"][m] + dx, c["F_r"][m], yerr=c["F_r_err"][m], fmt=markers[a], ms=2.5, lw=0.8,
                        capsize=1.5, color=colours[a], label=_angle_label(a))
        ax.set_title(rf"$\phi$ = {cond[0]:g}, $A_0$ = {cond[1]:g} $\sigma_g$", fontsize=9)
        ax.set_xlabel(r"surface gap $d$ [$\sigma_g$]")
        ax.set_ylabel(r"$F_r$ [$m_0 \sigma_g / \tau^2$]")
    ax = axes[-1]
    ax.axhline(0.0, color="0.5", lw=0.8)
    # the conditions in the default colour cycle, apart from the angles' sequential colours
    for k, (cond, mk) in enumerate(zip(conds, "osD^v<>")):
        col = f"C{k % 10}"
        pts = sorted(tails[cond].items())
        ax.errorbar([math.degrees(a) for a, _ in pts], [v for _, (v, _) in pts], yerr=[e for _, (_, e) in pts],
                    fmt=mk + "-", ms=4, lw=0.8, capsize=2, color=col,
                    label=rf"$\phi$ = {cond[0]:g}, $A_0$ = {cond[1]:g}")
    ax.set_xticks(range(0, 91, 15))  # every alpha of a campaign is a multiple of 7.5 degrees in [0, 90]
    ax.set_xlabel(r"angle to the shaking axis $\alpha$ [$^\circ$]")
    ax.set_ylabel(rf"$\langle F_r \rangle$ over $d \in$ [{window[0]:g}, {window[1]:g}] [$m_0 \sigma_g / \tau^2$]")
    ax.set_title("tail average", fontsize=9)
    # both legends below the panels: none covers data
    # every angle once, from whichever panel has it (a condition may hold more angles than another)
    seen: dict = {}
    for a_ in axes[:-1]:
        for hh, ll in zip(*a_.get_legend_handles_labels()):
            seen.setdefault(ll, hh)
    lab = [_angle_label(a) for a in alphas if _angle_label(a) in seen]  # in the order of the angles
    h = [seen[k] for k in lab]
    h2, lab2 = ax.get_legend_handles_labels()
    fig.legend(h + h2, lab + lab2, loc="outside lower center", ncols=min(len(h + h2), 7), fontsize=7)
    R = sorted({int(r) for c in conds for a in curves[c] for r in np.atleast_1d(curves[c][a]["R"])})
    n = f"{R[0]}" if len(R) == 1 else f"{R[0]} to {R[-1]}"
    _caption(fig, f"error bars: standard error across realisations ({n} a point); grey: the tail window; "
                  f"points at d < {d_min:g} (contact) not shown")
    return fig
