"""validation/table1_protocols.py: the paper's unweighted chi^2 with its sign of U, the run on the
stored pair data, and the normalisations of kT."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import load_script

from warpgran.measure.analysis.formation import formation_energy

ROOT = Path(__file__).resolve().parent.parent
PAIRS = ROOT / "docs/data/pair_gpu_h100.json"
#: the paper's source: the project keeps it beside the repository (shared/paper), not in it
TEX = [p for d in (ROOT / "shared/paper", ROOT.parent / "shared/paper") if d.is_dir() for p in d.glob("*.tex")]

#: noiseless synthetic fits: a two-parameter least squares on 11 to 40 values of size <= 100 loses
#: a few hundred ulps at most, so 1e-10 relative (and absolute on U_0 ~ 10) is far above rounding
EXACT = 1e-10


@pytest.fixture(scope="module")
def t1():
    return load_script("validation/table1_protocols.py")


@pytest.fixture(scope="module")
def result(t1):
    return t1.compute(json.loads(PAIRS.read_text()))


@pytest.mark.parametrize("kT, U0", [(0.35, -1.2), (7.4, 3.0), (-0.47, 0.5)])
def test_unweighted_fit_recovers_a_planted_kT_and_its_sign(t1, kT, U0):
    rng = np.random.default_rng(1)
    lnP = rng.normal(size=40)
    U = -kT * lnP + U0                  # equilibrium: U = -kT ln P + U_0, U < 0 bound (warpgran's U)
    fit = t1.paper_chi2_fit(-U, lnP)    # the paper's chi^2 with U_paper = int_{inf->d} F.dl = -U
    assert fit["kT"] == pytest.approx(kT, rel=EXACT)
    assert fit["U0"] == pytest.approx(-U0, rel=EXACT, abs=EXACT)
    assert fit["chi2"] == pytest.approx(0.0, abs=EXACT)
    # with the right-hand expression (U_paper = U) the printed chi^2 gives the opposite sign
    assert t1.paper_chi2_fit(U, lnP)["kT"] == pytest.approx(-kT, rel=EXACT)


def test_protocol_row_recovers_a_planted_kT_through_U_and_the_profile_bins(t1):
    """End to end: U from a force curve on the 0.5 grid, ln P from 0.25-wide bins built so that
    their linear interpolation at d = 0.5..5.5 is exactly (U_0 - U) / kT."""
    kT, U0 = 2.5, -4.0
    d = np.arange(0.0, 8.01, 0.5)
    F = -20.0 * np.exp(-d) + 3.0 / (1.0 + d) ** 2
    E = np.full_like(d, 0.1)
    U = formation_energy(d, F, E, 3.0)["U"]
    centres = np.arange(0.125, 6.0, 0.25)
    lnP_bins = np.full(len(centres), 0.7)   # the first and last bins neighbour no grid point used
    for i, di in enumerate(d):
        if 0.125 < di < 5.875:
            k = np.searchsorted(centres, di)   # di is the midpoint of centres k-1 and k
            lnP_bins[k - 1] = lnP_bins[k] = (U0 - U[i]) / kT
    row = t1.protocol_row(d, F, E, centres, -lnP_bins, np.full(len(centres), 0.1), 3.0)
    assert row["d_fit"] == pytest.approx(np.arange(0.5, 5.51, 0.5).tolist())
    assert row["kT"] == pytest.approx(kT, rel=EXACT)
    assert row["kT_rhs_sign"] == pytest.approx(-kT, rel=EXACT)


def test_an_empty_bin_drops_its_grid_point(t1):
    d = np.arange(0.0, 8.01, 0.5)
    F, E = -np.exp(-d), np.full_like(d, 0.1)
    centres = np.arange(0.125, 6.0, 0.25)
    prof = np.linspace(-2.0, 1.0, len(centres))
    prof[1] = np.nan                     # the bin at 0.375, a neighbour of d = 0.5
    row = t1.protocol_row(d, F, E, centres, prof, np.full(len(centres), 0.1), 3.0)
    assert row["d_fit"][0] == 1.0 and row["n"] == 10


def test_a_constant_normalisation_scales_every_kT_alike(t1, result):
    rng = np.random.default_rng(2)
    lnP, U = rng.normal(size=20), rng.normal(size=20)
    base = t1.paper_chi2_fit(U, lnP)["kT"]
    for c in (t1.LAMBDA_X, t1.M_SIGMA2_OMEGA2, 0.37):
        assert t1.paper_chi2_fit(U / c, lnP)["kT"] == pytest.approx(base / c, rel=EXACT)
    # in the real table: one factor for every row, so the ratio to the paper keeps its spread
    rows = [r for r in result["rows"] if r.get("protocol") is not None]
    assert len(rows) == 12
    for r in rows:
        # 1e-12: one float division per value
        assert r["over_Lambda_x"] == pytest.approx(r["protocol"] / 50.0, rel=1e-12)
        assert r["over_m_sigma2_omega2"] == pytest.approx(r["protocol"] / (4 * math.pi**2), rel=1e-12)
        assert r["rhs_sign"] == -r["protocol"]
    s = result["summary"]
    for v in ("over_Lambda_x", "over_m_sigma2_omega2"):
        assert s[v]["positive_max_over_min"] == pytest.approx(s["protocol"]["positive_max_over_min"], rel=1e-12)
        assert s[v]["trends_matched"] == s["protocol"]["trends_matched"]


@pytest.mark.skipif(not TEX, reason="the paper's .tex (shared/paper) is not beside this checkout")
def test_paper_column_is_the_tex_table(result):
    text = TEX[0].read_text()
    body = text[text.index(r"\label{tau:compararison}"):]
    body = body[body.index(r"\colrule"):body.index(r"\end{tabular}")]
    names = {"0": 0.0, r"\pi/4": math.pi / 4, r"\pi/2": math.pi / 2, "-": None}
    tex = {}
    for line in body.split(r"\\"):
        cells = [re.sub(r"[$\s]", "", c) for c in line.replace(r"\colrule", "").split("&")]
        cells = [c for c in cells if c]
        for k in range(0, len(cells), 4):
            A0, phi, alpha, kT = cells[k:k + 4]
            tex[(float(A0), float(phi), names[alpha])] = float(kT)
    assert len(tex) == 16
    got = {(r["A0"], r["phi"], r["alpha"]): r["paper"] for r in result["rows"]}
    assert got == tex


def test_script_runs_on_the_stored_pairs_and_matches_the_committed_json(t1, tmp_path, capsys):
    out = tmp_path / "t.json"
    assert t1.main([str(PAIRS), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict:" in text and "/<t_k>" in text
    fresh = json.loads(out.read_text())
    assert len(fresh["rows"]) == 16
    assert sum(r["protocol"] is None for r in fresh["rows"]) == 4     # the pi/4 rows, not redone
    # pair_report.py stored F_2 from the same inverse_square_fit on the same numbers: equal but for
    # rounding of O(10) values (1e-9 is far above it)
    assert fresh["max_abs_F2_refit_minus_stored"] < 1e-9


def test_the_committed_json_is_its_recorded_command(t1, tmp_path, capsys):
    # docs/data/table1_protocols.json: all 16 rows redone from the free-pair rerun of issue 32 item 5
    # (docs/data/pair_free_rerun.json, pair_report.py --fixed-json), by the command it records
    committed = ROOT / "docs/data/table1_protocols.json"
    old = json.loads(committed.read_text())
    argv = old["command"].split()
    assert argv[:2] == ["python", "validation/table1_protocols.py"] and "--free" in argv
    out = tmp_path / "t.json"
    argv = [str(ROOT / a) if a.startswith("docs/") else a for a in argv[2:]]
    argv[argv.index("--json") + 1] = str(out)
    assert t1.main(argv) == 0
    capsys.readouterr()
    fresh = json.loads(out.read_text())
    assert old["verdict"] == fresh["verdict"] and len(fresh["rows"]) == 16
    assert all(r["protocol"] is not None for r in fresh["rows"])  # the pi/4 rows too
    for a, b in zip(old["rows"], fresh["rows"]):
        # the same deterministic arithmetic on the same input; 1e-12 allows a different BLAS
        for k in ("protocol", "weighted"):
            assert a[k] == pytest.approx(b[k], rel=1e-12), k


def test_a_bin_without_error_is_dropped_or_kept_on_request(t1):
    d = np.arange(0.0, 8.01, 0.5)
    F, E = -np.exp(-d), np.full_like(d, 0.1)
    centres = np.arange(0.125, 6.0, 0.25)
    prof = np.linspace(-2.0, 1.0, len(centres)) ** 2
    err = np.full(len(centres), 0.1)
    err[1] = np.nan                      # a value without an error at 0.375
    assert t1.protocol_row(d, F, E, centres, prof, err, 3.0)["n"] == 10
    assert t1.protocol_row(d, F, E, centres, prof, err, 3.0, keep_errorless=True)["n"] == 11


def test_a_per_condition_scalar_is_found_when_it_exists(t1):
    """kT = paper x c(phi, A0) with c on the scan's grid: no sign left over, ratios equal within a
    condition (to rounding: 1e-12), every trend matched."""
    c = {(0.75, 0.6): 1.0, (1.5, 0.6): 10.0, (0.75, 0.75): 0.1, (1.5, 0.75): 100.0}
    rows = [{"A0": A0, "phi": phi, "alpha": a, "paper": kT, "protocol": kT * c[(A0, phi)],
             "protocol_err": 0.01 * c[(A0, phi)]}
            for (A0, phi, a), kT in t1.PAPER.items() if a is None or a in (0.0, math.pi / 2)]
    s = t1.any_condition_scalar(rows)
    assert s["opposite_sign_rows"] == 0
    assert all(x == pytest.approx(1.0, rel=1e-12) for x in s["within_condition_max_over_min"].values())
    assert s["most_trends_matched"] == "12/12"


def test_the_pi4_rows_are_redone_from_a_report_with_the_diagonal_profile(t1, tmp_path):
    # a free-pair report with the centred pi/4 window ("diagonal"): here the stored "all" profile
    # stands in for it, so the pi/4 rows must come out as the protocol fit of that profile (the
    # same numbers as a direct protocol_row call), and --free takes the free pairs from the file
    data = json.loads(PAIRS.read_text())
    free = {"free": [dict(f, profile=dict(f["profile"], diagonal=f["profile"]["all"],
                                          diagonal_err=f["profile"]["all_err"])) for f in data["free"]]}
    path = tmp_path / "free.json"
    path.write_text(json.dumps(free))
    out = tmp_path / "t.json"
    assert t1.main([str(PAIRS), "--free", str(path), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    pi4 = [r for r in rows if r["alpha"] is not None and abs(r["alpha"] - math.pi / 4) < 1e-9]
    assert len(pi4) == 4 and all(r["protocol"] is not None and r["profile"] == "diagonal" for r in pi4)
    fx = data["fixed"][next(k for k in data["fixed"] if k == f"{pi4[0]['A0']:g},{pi4[0]['phi']:g},0.7854")]
    prof = next(f for f in data["free"] if (f["A0"], f["phi"]) == (pi4[0]["A0"], pi4[0]["phi"]))["profile"]
    direct = t1.protocol_row(np.array(fx["d"]), np.array(fx["F_r"]), np.array(fx["F_r_err"]), np.array(prof["d"]),
                             t1._arr(prof["all"]), t1._arr(prof["all_err"]), float(data["fit"]["tail_d_min"]))
    assert pi4[0]["protocol"] == direct["kT"]
