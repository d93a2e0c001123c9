"""analysis.paper_numbers: the figures' and Table I's numbers are those of the analysis functions it
wraps, and plot.render writes exactly them. Synthetic records from tests/test_plot.py (no simulation)."""

import math

import numpy as np
import pytest

from test_plot import L, every_family
from warpgran.measure import analysis as an
from warpgran.measure import schema
from warpgran.tools import plot


def same(a, b, path=""):
    """Equal plain data: dicts, sequences, arrays (NaN equal to NaN), numbers."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)) and not isinstance(b, np.ndarray):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    elif a is None or b is None:
        assert a is b, path
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), path


@pytest.fixture(scope="module")
def records():
    return every_family(np.random.default_rng(30))


def test_fixed_pair_numbers_are_the_wrapped_fits_and_table_one(records):
    nums = an.paper_numbers(records, tail_d_min=3.0)
    conds = [an.condition(r["config"]) for r in records]
    fixed = [{**r, **c} for r, c in zip(records, conds) if "pair_forces" in r and c["mode"] == "fixed"]
    curves = an.force_curves(fixed)
    same(nums["fixed"]["curves"], curves)
    tail = {k: an.inverse_square_fit(c["d"], c["F_r"], c["F_r_err"], 3.0) for k, c in curves.items()
            if np.sum(c["d"] >= 3.0) >= 2}
    same(nums["fixed"]["tail_fits"], tail)
    lands = {(c["A0"], c["phi"]): {"pair_polar": r["pair_polar"], "L": c["L"]}
             for r, c in zip(records, conds) if "pair_polar" in r}
    rows = an.effective_temperature_table({k: v for k, v in curves.items() if k[:2] in lands and k in tail}, lands,
                                          3.0)
    same(nums["fixed"]["teff_rows"], rows)
    # Table I: the three angles at the one A0 (1.5) with free pairs too, then their angle average
    assert [(r["A0"], r["alpha"]) for r in rows] == [(1.5, 0.0), (1.5, np.pi / 4), (1.5, np.pi / 2), (1.5, None)]
    # the planted F_2 = -(1 + cos^2 alpha): B_2 = B_0 = -1 at every A0, within 4 standard errors
    for g, f in nums["fixed"]["cos2_fits"].items():
        assert abs(f["B_2"] + 1) < 4 * f["B_2_err"] and abs(f["B_0"] + 1) < 4 * f["B_0_err"], g
    same(nums["fixed"]["threshold"], an.b2_threshold(nums["fixed"]["cos2_fits"]))
    assert nums["fixed"]["threshold"]["phi"] == 0.75


def test_render_writes_table_one_as_analysis_computes_it(records, tmp_path):
    rows = an.paper_numbers(records)["fixed"]["teff_rows"]
    assert tmp_path / "table_teff.csv" in plot.render(records, tmp_path)
    lines = (tmp_path / "table_teff.csv").read_text().splitlines()
    assert lines[0] == "A0,phi,alpha,kT_eff,kT_eff_err,U0,U0_err,chi2,dof"
    assert len(lines) == len(rows) + 1
    for line, r in zip(lines[1:], rows):
        A0, phi, alpha, kT, kT_err, U0, U0_err, chi2, dof = line.split(",")
        assert (float(A0), float(phi), int(dof)) == (r["A0"], r["phi"], r["dof"])
        assert (alpha == "") == (r["alpha"] is None)
        if alpha:
            assert math.isclose(float(alpha), r["alpha"], rel_tol=1e-5)
        for text, value, digits in ((kT, r["kT"], 6), (kT_err, r["kT_err"], 3), (U0, r["U0"], 6),
                                    (U0_err, r["U0_err"], 3), (chi2, r["chi2"], 4)):
            assert math.isclose(float(text), value, rel_tol=10.0 ** (1 - digits)), (line, value)


def test_free_pair_bed_and_jump_numbers_are_the_wrapped_functions(records):
    nums = an.paper_numbers(records, tail_d_min=3.0, r_star=1.5)
    free = [r for r in records if "pair_polar" in r]
    assert nums["free"]["keys"] == [(0.75, 0.75), (1.5, 0.75)]
    dmax = L / 2 - schema.INCLUSION_DIAMETER - 0.5
    for r, fit, ang in zip(free, nums["free"]["radial_fits"], nums["free"]["angular"]):
        same(fit, an.inverse_distance_fit(an.radial_density(r["pair_polar"], L), d_min=min(3.0, 0.5 * dmax),
                                          d_max=dmax))
        same(ang, an.conditional_angular(r["pair_polar"], L, r_star=1.5))
    # Fig. 3: the larger A0's folded landscape in Fig. 2's display bins, normalised over the plane
    a = nums["free"]["anisotropy"]
    assert a["index"] == 1 and a["P_inf"] == nums["free"]["radial_fits"][1]["P_inf"]
    assert a["bin"] == nums["free"]["landscapes"][1]["bin"]
    assert math.isclose(4 * a["P"].sum() * a["bin"] ** 2, 1.0)
    beds = [r for r in records if an.condition(r["config"])["mode"] == "none"]
    assert [p["phi"] for p in nums["bed"]] == [0.6, 0.75]
    for p, r in zip(nums["bed"], beds):
        same({k: v for k, v in p.items() if k not in ("phi", "A0", "Lambda_x")}, an.bed_energy_stats(r["bed_energies"]))
        assert p["Lambda_x"] == 50.0
    for st, r in zip(nums["jumps"]["statistics"], beds):
        same(st, an.jump_statistics(r["jump_moments"]))
    (prof,) = nums["profiles"]
    assert prof["key"] == (1.5, 0.75, 0.0, 2.0) and set(prof["additivity"]) == {"delta_e_k", "delta_t_k", "delta_phi"}


def test_no_records_of_a_family_no_numbers_of_it(records):
    free_only = an.paper_numbers([r for r in records if "pair_polar" in r])
    assert set(free_only) == {"free"}
    fixed_only = an.paper_numbers([r for r in records if an.condition(r["config"])["mode"] == "fixed"])
    assert "free" not in fixed_only and fixed_only["fixed"]["teff_rows"] == []  # Table I needs free pairs too
