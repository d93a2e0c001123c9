"""Figure conventions: one colour scale per landscape figure, angles in degrees with their unit,
long legends below the panels, and a caption saying what the error bars are and over how many
realisations. Synthetic records from tests/test_plot.py (no simulation)."""

import numpy as np

from test_plot import fixed_record, free_record
from warpgran.measure import analysis as an
from warpgran.tools import figures


def _texts(fig):
    out = [t.get_text() for t in fig.texts]
    for lg in fig.legends:
        out += [lg.get_title().get_text()] + [t.get_text() for t in lg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend():
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    if fig._supxlabel is not None:
        out.append(fig._supxlabel.get_text())
    return out


def test_landscape_panels_share_one_colour_bar():
    rng = np.random.default_rng(1)
    dens = [an.landscape_density(free_record(rng, A0)["pair_landscape"], 12.0) for A0 in (0.75, 1.5)]
    fig = figures.fig_landscape(dens, ["a", "b"])
    meshes = [ax.collections[0] for ax in fig.axes[:2]]
    assert len(fig.axes) == 3  # two panels and one colour bar
    assert meshes[0].get_clim() == meshes[1].get_clim()
    # each panel draws -ln P of its own density within |r_x|, |r_y| <= 5 (rows r_y), and the one
    # scale spans the finite values of both panels: the same floats, compared bitwise
    shown = []
    for mesh, d in zip(meshes, dens):
        m = np.abs(d["centres"]) <= 5.0
        F = an.minus_log(d["P"][np.ix_(m, m)]).T
        assert np.array_equal(np.ma.filled(mesh.get_array(), np.nan).reshape(F.shape), F, equal_nan=True)
        shown.append(F[np.isfinite(F)])
    assert meshes[0].get_clim() == (min(f.min() for f in shown), max(f.max() for f in shown))


def test_force_figure_caption_and_angle_unit():
    rng = np.random.default_rng(2)
    recs = [fixed_record(rng, "fixed", d, a) for d in (0.0, 1.0) for a in (0.0, np.pi / 2)]
    fig = figures.fig_forces(an.force_curves(recs))
    texts = " ".join(_texts(fig))
    assert "$\\alpha$ = 90$^\\circ$" in texts and "alpha=90" not in texts
    assert "standard error across realisations, n = 4" in texts  # fixed_record has 4 realisations


def test_long_legend_goes_below_the_panels():
    rng = np.random.default_rng(3)
    recs = [fixed_record(rng, "fixed", d, a, A0) for A0 in (0.5, 1.0, 1.5, 2.0) for a in (0.0, np.pi / 4, np.pi / 2)
            for d in (0.0, 3.0, 4.0)]
    curves = an.force_curves(recs)
    tail = {k: an.inverse_square_fit(c["d"], c["F_r"], c["F_r_err"], 3.0) for k, c in curves.items()}
    fig = figures.fig_long_range(curves, tail, {})
    assert fig.axes[0].get_legend() is None and len(fig.legends) == 1  # 12 entries: not over the data
    assert "standard error across realisations" in fig.legends[0].get_title().get_text()


def test_verdict_figure_draws_what_it_is_given_with_units_and_no_legend_over_data():
    # two conditions, three angles, F_r(d) known exactly: every drawn point is a given one (at
    # d >= d_min), every axis has a unit, and the one legend sits below the panels
    d = np.arange(2.0, 9.0, 0.5)
    alphas = (0.0, np.pi / 4, np.pi / 2)
    curves = {(phi, 1.5): {a: {"d": d, "F_r": np.cos(a) / d ** 2 + phi, "F_r_err": np.full(d.size, 0.01),
                               "R": np.full(d.size, 80)} for a in alphas} for phi in (0.6, 0.75)}
    tails = {c: {a: (float(v["F_r"][(d >= 4) & (d <= 8)].mean()), 0.01) for a, v in cond.items()}
             for c, cond in curves.items()}
    fig = figures.fig_verdict(curves, tails, d_min=3.0)
    assert len(fig.axes) == 3 and all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    for ax in fig.axes:
        assert "[" in ax.get_xlabel() and "[" in ax.get_ylabel(), (ax.get_xlabel(), ax.get_ylabel())
    first = fig.axes[0].containers[0]  # alpha = 0 of phi = 0.6: the points at d >= 3, shifted aside
    x, y = (np.asarray(v, dtype=float) for v in first.lines[0].get_data())
    m = d >= 3.0
    np.testing.assert_allclose(y, curves[(0.6, 1.5)][0.0]["F_r"][m])
    np.testing.assert_allclose(x - d[m], x[0] - d[m][0])  # one constant side shift
    last = fig.axes[-1].containers[1]  # the tail averages of phi = 0.75 against alpha in degrees
    xs, ys = (np.asarray(v, dtype=float) for v in last.lines[0].get_data())
    np.testing.assert_allclose(xs, [0.0, 45.0, 90.0])
    np.testing.assert_allclose(ys, [tails[(0.75, 1.5)][a][0] for a in alphas])
    assert "80 a point" in " ".join(_texts(fig))
