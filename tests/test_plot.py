"""Figures from synthetic results and from a tiny real measurement: every figure renders to PNG and PDF."""

import csv

import numpy as np
import pytest
from matplotlib.figure import Figure

from warpgran.config import loading
from warpgran.measure import analysis as an
from warpgran.measure import schema
from warpgran.tools import figures, plot
from warpgran.measure.observables.measurement import Measurement
from warpgran.measure.analysis.paper import b2_threshold

L = 10.0


def cfgdict(mode, phi=0.75, A0=1.5, d=2.0, alpha=0.0):
    return {"box.L": L, "grains.phi": phi, "drive.A0": A0, "inclusions.mode": mode, "inclusions.d": d,
            "inclusions.alpha": alpha, "measure.jump_bin": 0.1, "noise.Lambda_x": 50.0}


def free_record(rng, A0):
    geo = schema.landscape_geometry(L, 0.25)
    R, n = 8, 4000
    polar = np.zeros((R, geo["n_r"] + 1, 6), dtype=np.int64)
    hist = np.zeros((geo["nb"], geo["nb"]), dtype=np.int64)
    e = np.linspace(-L / 2, L / 2, geo["nb"] + 1)
    for g in range(R):
        r = rng.uniform(-L / 2, L / 2, size=(n, 2))
        r = r[np.hypot(r[:, 0], r[:, 1]) > 1.5][: n // 2]
        hist += np.histogram2d(r[:, 0], r[:, 1], bins=[e, e])[0].astype(np.int64)
        ir = np.minimum((np.hypot(r[:, 0], r[:, 1]) / geo["bin_r"]).astype(int), geo["n_r"])
        ia = np.minimum((np.arctan2(np.abs(r[:, 1]), np.abs(r[:, 0])) / (np.pi / 2) * 6).astype(int), 5)
        np.add.at(polar[g], (ir, ia), 1)
    return {"config": cfgdict("free", A0=A0), "pair_landscape": hist, "pair_polar": polar,
            "bed_energies": bed(rng)}


def bed(rng, R=4):
    # sums over 10 samples of e_k ~ 30, t_k ~ 10 (the synthetic profiles' bulk values)
    return np.stack([np.full(R, 10.0), 10 * (30 + 0.1 * rng.normal(size=R)), 10 * (10 + 0.1 * rng.normal(size=R)),
                     np.full(R, 9000.0), np.full(R, 1000.0)], axis=1)


def fixed_record(rng, mode, d, alpha, A0=1.5, profile=False):
    R, B = 4, 4
    F2 = -(1 + np.cos(alpha) ** 2)
    pf = np.zeros((R, 9))
    pf[:, 0] = 100
    pf[:, 5] = 100 * (F2 / max(d, 0.5) ** 2 + 0.01 * rng.normal(size=R))
    pf[:, 6] = 100 * 0.01 * rng.normal(size=R)
    pf[:, 7] = pf[:, 5] ** 2 / 100 + 1
    pf[:, 8] = 1
    blk = np.zeros((R, B, 3))
    blk[..., 0] = 25
    blk[..., 1] = pf[:, 5, None] / B + 0.01 * rng.normal(size=(R, B))
    blk[..., 2] = pf[:, 6, None] / B
    geo = schema.profile_geometry(L, 0.2, 1.0)
    prof = np.zeros((R, geo["ns"], geo["nu"], 4))
    prof[..., 0] = 5
    prof[..., 1] = 50 * 0.04 * 0.75  # 50 samples of cells 0.2 x 0.2 at phi = 0.75
    prof[..., 2] = 5 * 30 * (1 + 0.01 * rng.normal(size=prof.shape[:3]))
    prof[..., 3] = 5 * 10 * (1 + 0.01 * rng.normal(size=prof.shape[:3]))
    rec = {"config": cfgdict(mode, d=d, alpha=alpha, A0=A0), "pair_forces": pf, "pair_force_blocks": blk,
           "bed_energies": bed(rng)}
    if profile:
        rec.update({"profile": prof, "profile_samples": np.full(R, 50.0)})
    return rec


def bed_record(rng, phi):
    R = 4
    D = [rng.normal(scale=0.3, size=(500, 2)) for _ in range(R)]
    mom = np.zeros((R, 9))
    for g, x in enumerate(D):
        mom[g, 0] = len(x)
        for j in range(4):
            mom[g, 1 + j] = np.sum(x[:, 0] ** (j + 1))
            mom[g, 5 + j] = np.sum(x[:, 1] ** (j + 1))
    geo = schema.jump_geometry(2.0, 0.1)
    allD = np.concatenate(D)
    e = np.linspace(-geo["J"], geo["J"], geo["nbin"] + 1)
    hxy = np.stack([np.histogram(allD[:, k], bins=e)[0] for k in range(2)])
    ha = np.histogram(np.linalg.norm(allD, axis=1), bins=geo["nbin"] // 2, range=(0, geo["J"]))[0]
    lags = schema.msd_lags(100, 64)
    msd = np.zeros((R, lags.size, 3))
    msd[:, :, 0] = lags
    msd[:, :, 1] = 10
    msd[:, :, 2] = 10 * 0.2 * lags * (1 + 0.05 * rng.normal(size=(R, lags.size)))
    return {"config": cfgdict("none", phi=phi), "bed_energies": bed(rng), "jump_moments": mom,
            "jump_hist_xy": hxy, "jump_hist_abs": ha, "msd": msd}


def every_family(rng) -> list[dict]:
    """Records of every figure: free pairs at two A0, fixed pairs at four A0 x three angles x
    five gaps, a fixed pair and a single inclusion with profiles, bed and jumps at two phi."""
    recs = [free_record(rng, A0) for A0 in (0.75, 1.5)]
    for A0 in (0.25, 0.5, 1.0, 1.5):
        for alpha in (0.0, np.pi / 4, np.pi / 2):
            recs += [fixed_record(rng, "fixed", d, alpha, A0) for d in (0.0, 1.0, 3.0, 3.5, 4.0)]
    recs.append(fixed_record(rng, "fixed", 2.0, 0.0, 1.5, profile=True))
    recs.append(fixed_record(rng, "single", 0.0, 0.0, profile=True))
    return recs + [bed_record(rng, phi) for phi in (0.6, 0.75)]


def test_render_writes_every_supported_figure(tmp_path):
    recs = every_family(np.random.default_rng(30))
    paths = plot.render(recs, tmp_path)
    names = {p.name for p in paths}
    for stem in ("fig2_landscape", "fig3_anisotropy", "fig4_radial", "fig5_angular", "fig6_forces",
                 "fig7_long_range", "fig8_9_formation_energy", "fig10_profiles_0", "fig11_kinetic_energies",
                 "fig12_jumps"):
        for ext in ("png", "pdf"):
            assert f"{stem}.{ext}" in names
            assert (tmp_path / f"{stem}.{ext}").stat().st_size > 1000
    table = (tmp_path / "table_teff.csv").read_text().splitlines()
    assert table[0].startswith("A0,phi,alpha,kT_eff")
    # one row per alpha at the one A0 (1.5) that has both fixed and free pairs, plus the angle average
    assert len(table) - 1 == 3 + 1
    # the numbers are analysis.effective_temperature_table's on the same records (render's default
    # tail_d_min = 3; every curve here reaches d = 3, 3.5, 4), printed to the CSV's digits: a value
    # written with .Ng is off by at most half a unit in its N-th significant digit, 5 x 10^-N relative
    fixed = [r for r in recs if an.condition(r["config"])["mode"] == "fixed"]
    lands = {(c["A0"], c["phi"]): {"pair_polar": r["pair_polar"], "L": c["L"]}
             for r in recs if "pair_polar" in r for c in [an.condition(r["config"])]}
    curves = {k: v for k, v in an.force_curves(fixed).items() if k[:2] in lands}
    rows = an.effective_temperature_table(curves, lands, 3.0)
    assert len(rows) == 4 and [r["alpha"] for r in rows].count(None) == 1
    for r, line in zip(rows, csv.DictReader(table)):
        assert float(line["A0"]) == r["A0"] == 1.5 and float(line["phi"]) == r["phi"] == 0.75
        if r["alpha"] is None:
            assert line["alpha"] == ""
        else:
            assert float(line["alpha"]) == pytest.approx(r["alpha"], rel=5e-6)
        for col, key, rel in (("kT_eff", "kT", 5e-6), ("kT_eff_err", "kT_err", 5e-3), ("U0", "U0", 5e-6),
                              ("U0_err", "U0_err", 5e-3), ("chi2", "chi2", 5e-4)):
            assert np.isfinite(r[key]) and float(line[col]) == pytest.approx(r[key], rel=rel), (col, r[key], line)
        assert int(line["dof"]) == r["dof"]


def test_each_figure_function_returns_a_figure():
    rng = np.random.default_rng(31)
    rec = free_record(rng, 1.5)
    dens = an.landscape_density(rec["pair_landscape"], L)
    assert isinstance(figures.fig_landscape([dens], ["x"]), Figure)
    rad = an.radial_density(rec["pair_polar"], L)
    fit = an.inverse_distance_fit(rad, 1.0, 3.0)
    assert isinstance(figures.fig_radial([fit], ["x"]), Figure)
    assert isinstance(figures.fig_angular([an.conditional_angular(rec["pair_polar"], L)], ["x"]), Figure)
    f = an.fold_landscape(rec["pair_landscape"])
    assert isinstance(figures.fig_anisotropy(f / f.sum(), L / rec["pair_landscape"].shape[0], fit["P_inf"]), Figure)


def _errorbars(ax):
    """(x, y, half-height of each bar) of every errorbar call on ``ax``, in drawing order."""
    out = []
    for cont in ax.containers:
        line, _, bars = cont.lines
        seg = np.array(bars[0].get_segments())  # one vertical segment [(x, y - e), (x, y + e)] per point
        out.append((np.asarray(line.get_xdata()), np.asarray(line.get_ydata()), (seg[:, 1, 1] - seg[:, 0, 1]) / 2))
    return out


def test_render_from_a_real_measurement(tmp_path, monkeypatch):
    """Results straight from Measurement.results() (plus config) render without reshaping, and the
    figures draw the analysis functions' numbers of those results."""
    base = {"box.L": 8.0, "grains.phi": 0.3, "run.dt": 5e-4, "run.cycles": 3, "run.transient_cycles": 1,
            "run.device": "cpu", "inclusions.d_min": 1.0, "inclusions.d_max": 2.0, "measure.landscape_bin": 0.25}
    recs = []
    for mode in ("free", "fixed", "none"):
        cfg = loading.load_config(None, overrides={**base, "inclusions.mode": mode})
        m = Measurement(cfg, [0, 1], device="cpu").advance()
        recs.append({**m.results(), "config": cfg})
    figs, save = {}, plot._save
    monkeypatch.setattr(plot, "_save", lambda fig, outdir, name, written: (figs.setdefault(name, fig),
                                                                           save(fig, outdir, name, written)))
    paths = plot.render(recs, tmp_path)
    names = {p.name for p in paths}
    assert {"fig2_landscape.png", "fig6_forces.png", "fig10_profiles_0.png", "fig12_jumps.png"} <= names
    # Fig. 6 draws analysis.force_curves of the fixed pair: F_r (top), F_t (bottom) and their errors.
    # The points are the curve's own floats (equal bits); a bar's half-height is (y + e - (y - e)) / 2,
    # off by a rounding of y (|F| <~ 1e3 here) per end: 1e-9 absolute is far above it
    ((key, cur),) = an.force_curves([recs[1]]).items()
    assert key == (1.5, 0.3, 0.0)
    axes = figs["fig6_forces"].axes
    for ax, q in ((axes[0], "F_r"), (axes[1], "F_t")):
        ((x, y, e),) = _errorbars(ax)
        assert np.array_equal(x, cur["d"]) and np.array_equal(y, cur[q]) and np.all(np.isfinite(y))
        np.testing.assert_allclose(e, cur[q + "_err"], rtol=0, atol=1e-9)
    # Fig. 12 draws analysis.jump_distribution of each record with jumps, one condition per colour
    jumps = [r for r in recs if "jump_moments" in r]
    axes = figs["fig12_jumps"].axes
    assert jumps and len(_errorbars(axes[0])) == len(jumps)
    for k, r in enumerate(jumps):
        dist = an.jump_distribution(r["jump_hist_xy"], r["jump_hist_abs"], r["config"].measure.jump_bin)
        for a in range(2):
            x, y, _ = _errorbars(axes[a])[k]
            seen = dist["P_xy"][a] > 0
            assert seen.any() and np.array_equal(x, dist["centres"][seen]) and np.array_equal(y, dist["P_xy"][a][seen])


def test_jump_figure_of_a_whole_sweep_saves():
    # 32 conditions (fig11's phi x A0 sweep records jumps at every point): a legend of 32 lines
    # inside a 3-inch panel collapsed the axes and savefig failed (OverflowError on the log axis)
    rng = np.random.default_rng(32)
    centres = np.linspace(-4.0, 4.0, 400)  # the default jump range and bin: 400 bins of 0.02
    dists, stats = [], []
    for k in range(32):
        var = 0.003 * (1 + k)  # down to a caged bed's
        P = rng.poisson(1e5 * 0.02 * np.exp(-centres ** 2 / (2 * var)) / np.sqrt(2 * np.pi * var)) / (1e5 * 0.02)
        dists.append({"centres": centres, "P_xy": np.stack([P, P]), "P_xy_err": np.stack([0.1 * P, 0.1 * P])})
        st = {f"{q}_{a}": v for a in "xy" for q, v in (("mean", 0.0), ("var", var), ("kurtosis", 0.1))}
        st.update({f"kurtosis_{a}_err": 0.05 for a in "xy"})
        stats.append(st)
    import io
    buf = io.BytesIO()
    labels = [f"phi={0.5 + 0.05 * (k // 4):g}, A0={(0.5, 0.75, 1.0, 1.5)[k % 4]:g}" for k in range(32)]
    fig = figures.fig_jumps(dists, stats, labels)
    fig.savefig(buf, format="png")
    assert buf.getbuffer().nbytes > 1000
    # the Gaussians are drawn only down to (0.3 of) the smallest measured density, not to 1e-240
    p_min = min(d["P_xy"][0][d["P_xy"][0] > 0].min() for d in dists)
    dashed = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]
    assert len(dashed) == 32 and all(np.min(ln.get_ydata()) >= 0.3 * p_min for ln in dashed if len(ln.get_ydata()))


def test_b2_threshold_fits_one_packing_only():
    # two packings with two amplitudes each are not a B_2(A0) curve: no fit (the reduced GPU sweep
    # of 2026-12-13 had phi {0.6, 0.75} x A0 {0.75, 1.5}); with four amplitudes at phi = 0.75 the
    # fit uses exactly those, whatever phi = 0.6 adds
    def fits(pts):
        return {(A0, phi): {"B_2": B, "B_2_err": 1.0} for A0, phi, B in pts}

    assert b2_threshold(fits([(0.75, 0.6, 6.0), (1.5, 0.6, 30.0), (0.75, 0.75, 42.0), (1.5, 0.75, 74.0)])) is None
    at75 = [(0.25, 0.75, -2.0), (0.5, 0.75, -2.0), (1.0, 0.75, -6.0), (1.5, 0.75, -10.0)]
    thr = b2_threshold(fits(at75 + [(0.75, 0.6, 50.0), (1.5, 0.6, 90.0)]))
    ref = an.threshold_linear_fit([p[0] for p in at75], [p[2] for p in at75], [1.0] * 4)
    assert thr["phi"] == 0.75 and thr["A0c"] == ref["A0c"] and thr["F"] == ref["F"]
