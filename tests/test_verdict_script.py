"""validation/verdict.py on a tiny CPU version of the verdict campaign: the table, the JSON the
report reads, and the sign verdict per condition."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import load_script

from warpgran.ensemble import run as ens

ROOT = Path(__file__).resolve().parent.parent


#: the campaign config itself, shrunk: one (phi, A0), 2 realisations, one cycle; the 87 points
#: of the condition run as one shared batch (run.batch_by = "condition")
TINY = ["box.L=24", "sweep.grains.phi=[0.3]", "sweep.drive.A0=[1.5]", "run.realisations=2", "run.batch=2",
        "run.cycles=1", "run.transient_cycles=0", "run.dt=1e-3", "run.device=cpu"]


def _campaign(out, *extra):
    argv = [str(ROOT / "configs/campaign/long_range.toml"), "--out", str(out), "--no-figure", "--quiet"]
    for o in TINY + list(extra):
        argv += ["--set", o]
    assert ens.main(argv) == 0
    return out


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory):
    """One tiny campaign result, shared by the tests of this module (it takes tens of seconds)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WARPGRAN_NO_MPI", "1")
        return _campaign(tmp_path_factory.mktemp("campaign") / "c.h5")


def test_verdict_of_a_tiny_campaign(tiny_campaign, tmp_path, capsys):
    out = tiny_campaign
    verdict = load_script("validation/verdict.py")
    js = tmp_path / "v.json"
    assert verdict.main([str(out), "--json", str(js), "--card", "cpu"]) == 0
    rec = json.loads(js.read_text())
    assert rec["transient_cycles"] == 0 and rec["cycles"] == 1 and rec["realisations"] == 2
    (c,) = rec["conditions"]
    assert (c["phi"], c["A0"]) == (0.3, 1.5)
    for k in ("B_2", "B_2_err", "B_0", "B_0_err", "chi2", "dof", "n_power", "n_power_err"):
        assert isinstance(c[k], float) or isinstance(c[k], int), k
    assert c["B_2_err"] > 0 and c["verdict"].startswith("B_2")
    assert c["B_2_err_scaled"] >= c["B_2_err"] and c["cos2_dof"] == 1  # Birge scaling only widens
    assert all(len(a["F_r_tail_late_minus_early"]) == 2 for a in c["alpha"])  # (value, error) or NaNs
    assert c["along_minus_across_err"] > 0 and 0 < c["t_k"] and 0 < c["t_k_err"] < c["t_k"]
    assert [a["alpha"] for a in c["alpha"]] == [0.0, 0.7853981633974483, 1.5707963267948966]
    rows = c["alpha"][0]["F_r_by_d"]
    assert len(rows) == 29 and rows[0][0] == 3.0 and rows[-1][0] == 10.0 and all(r[2] > 0 for r in rows)
    assert "B_2 = " in capsys.readouterr().out
    # the numbers: every angle's (d, F_r, F_r_err) rows are analysis.pair_force_stats of each point's
    # realisations, and B_2, B_0 and the angles' F_2 are long_range.condition_summary of those curves:
    # the same rows through the same functions, and JSON writes doubles with repr, so equal bits
    from warpgran.measure import analysis as an
    from warpgran.measure.analysis import long_range as lr
    from warpgran.tools import plot

    curves: dict = {}
    for r in plot.read_records(str(out)):
        inc = r["config"]["inclusions"]
        st = an.pair_force_stats(r["pair_forces"], r["pair_force_blocks"])
        cur = curves.setdefault(float(inc["alpha"]), {"d": [], "F_r": [], "F_r_err": []})
        for k, v in (("d", float(inc["d"])), ("F_r", st["F_r"]), ("F_r_err", st["F_r_err"])):
            cur[k].append(v)
    for cur in curves.values():
        o = np.argsort(cur["d"])
        cur.update({k: np.asarray(v)[o] for k, v in cur.items()})
    for a in c["alpha"]:
        cur = curves[a["alpha"]]
        assert a["F_r_by_d"] == np.stack([cur["d"], cur["F_r"], cur["F_r_err"]], axis=1).tolist()
    s = lr.condition_summary(curves)
    for k in ("B_2", "B_2_err", "B_0", "B_0_err", "chi2", "B_2_err_scaled", "along_minus_across"):
        assert c[k] == s[k], k
    for a in c["alpha"]:
        assert (a["F_2"], a["F_2_err"], a["F_r_tail"]) == tuple(s["alpha"][a["alpha"]][k]
                                                                for k in ("F_2", "F_2_err", "F_r_tail"))
    # the archive keeps what the verdict reads: the verdict from it is the same, number for number
    arc, js2 = tmp_path / "a.h5", tmp_path / "v2.json"
    assert verdict.main([str(out), "--archive", str(arc)]) == 0
    assert verdict.main([str(arc), "--json", str(js2), "--card", "cpu"]) == 0
    again = json.loads(js2.read_text())
    assert ({k: v for k, v in again.items() if k not in ("results", "command")}
            == {k: v for k, v in rec.items() if k not in ("results", "command")})
    with pytest.raises(SystemExit) as e:  # one line on stderr, exit 2
        verdict.main([str(tmp_path / "missing.h5")])
    assert e.value.code == 2 and "missing.h5: no such result file" in capsys.readouterr().err


def test_verdict_pools_an_extension_run_by_realisation(tiny_campaign, tmp_path, monkeypatch, capsys):
    # a second run of the same points with another run.seed (the campaign's extension): each
    # point's realisations are stacked, so F_r(d) is analysis.pair_force_stats of both files'
    # rows (equal bits) over 2 + 3 realisations; the same file twice, or a run of other physics,
    # is refused with one line
    from warpgran.measure import analysis as an
    from warpgran.tools import plot

    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    a = tiny_campaign
    b = _campaign(tmp_path / "b.h5", "run.seed=7", "run.realisations=3", "run.batch=3")
    verdict = load_script("validation/verdict.py")
    js = tmp_path / "v.json"
    assert verdict.main([str(a), str(b), "--json", str(js)]) == 0
    rec = json.loads(js.read_text())
    assert rec["realisations"] == 5 and rec["conditions"][0]["realisations"] == 5
    recs = {}
    for r in plot.read_records(str(a), str(b)):
        c = r["config"]["inclusions"]
        recs.setdefault((c["alpha"], c["d"]), []).append(r)
    pooled = an.pair_force_stats(np.concatenate([r["pair_forces"] for r in recs[(0.0, 3.0)]]),
                                 np.concatenate([r["pair_force_blocks"] for r in recs[(0.0, 3.0)]]))
    row = rec["conditions"][0]["alpha"][0]["F_r_by_d"][0]
    assert row[0] == 3.0 and row[1] == pooled["F_r"] and row[2] == pooled["F_r_err"]
    # one point suffices for the refusals, which come before any fit
    other = _campaign(tmp_path / "o.h5", "run.seed=9", "run.dt=5e-4", "sweep.inclusions.d=[3.0]",
                      "sweep.inclusions.alpha=[0.0]")
    capsys.readouterr()
    for files, words in (([a, a], "the same realisations"), ([a, other], "different protocols")):
        with pytest.raises(SystemExit) as e:
            verdict.main([str(f) for f in files])
        assert words in str(e.value), (files, e.value)


def test_a_sensitivity_row_and_table1_go_into_the_verdict(tiny_campaign, tmp_path, monkeypatch, capsys):
    # issue 17 items 2 and 4: a run with inclusions.fixed_velocity changed, at alpha 0 and pi/2 on
    # d in [4, 8] (step 0.5), compared with the tiny campaign at the same points; Table I carried over
    from warpgran.measure.analysis import long_range as lr

    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    sens = _campaign(tmp_path / "s.h5", "run.seed=11", "inclusions.fixed_velocity=zero",
                     "sweep.inclusions.alpha=[0.0, 1.5707963267948966]",
                     "sweep.inclusions.d=[4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0]")
    verdict = load_script("validation/verdict.py")
    js = tmp_path / "v.json"
    table1 = ROOT / "docs/data/table1_protocols.json"
    assert verdict.main([str(tiny_campaign), "--sensitivity", str(sens), "--table1", str(table1),
                         "--json", str(js)]) == 0
    assert "along - across" in capsys.readouterr().out
    rec = json.loads(js.read_text())
    (row,) = rec["sensitivity"]
    # the one physics key changed; seed, cycles and the like are the protocol's, not physics
    import warp as wp

    assert row["changed"] == {"inclusions.fixed_velocity": ["evolve", "zero"]}
    assert row["devices"] == [wp.get_device("cpu").name]  # the name the ensemble records
    assert row["fixed_velocity"] == "zero" and row["realisations"] == 2 and (row["phi"], row["A0"]) == (0.3, 1.5)
    # the numbers are long_range.sensitivity_row of the two files' curves (JSON keeps doubles exactly)
    ref_curves, _ = verdict.curves_by_condition(verdict.read_records([str(tiny_campaign)]))
    curves, _ = verdict.curves_by_condition(verdict.read_records([str(sens)]))
    want = lr.sensitivity_row(curves[(0.3, 1.5)], ref_curves[(0.3, 1.5)])
    for k in ("along_minus_across", "along_minus_across_err", "reference_along_minus_across", "B_2", "sign"):
        assert row[k] == want[k], k
    assert [r["F_r_tail"] for r in row["alpha"]] == [r["F_r_tail"] for r in want["alpha"]]
    src = json.loads(table1.read_text())
    # Table I's 16 rows: 4 (phi, A0) x (alpha 0, pi/4, pi/2 and the angle-averaged profile)
    assert rec["table1"]["verdict"] == src["verdict"] and len(rec["table1"]["rows"]) == len(src["rows"]) == 16
    assert [r["protocol"] for r in rec["table1"]["rows"]] == [r["protocol"] for r in src["rows"]]
    assert all("note" in r for r in rec["table1"]["rows"] if r["protocol"] is None)  # not fitted: says why
    assert rec["command"].startswith("python validation/verdict.py ") and "--sensitivity" in rec["command"]
    # a sensitivity run at a condition the reference lacks: one line, no traceback
    other = _campaign(tmp_path / "o.h5", "run.seed=12", "sweep.drive.A0=[0.75]", "sweep.inclusions.alpha=[0.0]",
                      "sweep.inclusions.d=[4.0, 8.0]")
    with pytest.raises(SystemExit) as e:
        verdict.main([str(tiny_campaign), "--sensitivity", str(other)])
    assert "the reference has no point" in str(e.value)
