"""validation/verdict.py on a tiny CPU version of the verdict campaign: the table, the JSON the
report reads, and the sign verdict per condition."""

import json
from pathlib import Path

import pytest
from conftest import load_script

from warpgran import ensemble as ens

ROOT = Path(__file__).resolve().parent.parent


def test_verdict_of_a_tiny_campaign(tmp_path, monkeypatch, capsys):
    # the campaign config itself, shrunk: one (phi, A0), 2 realisations, one cycle; the 87 points
    # of the condition run as one shared batch (run.batch_by = "condition")
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    out = tmp_path / "c.h5"
    over = ["box.L=24", "sweep.grains.phi=[0.3]", "sweep.drive.A0=[1.5]", "run.realisations=2", "run.batch=2",
            "run.cycles=1", "run.transient_cycles=0", "run.dt=1e-3", "run.device=cpu"]
    argv = [str(ROOT / "configs/campaign/long_range.toml"), "--out", str(out), "--no-figure", "--quiet"]
    for o in over:
        argv += ["--set", o]
    assert ens.main(argv) == 0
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
    assert [a["alpha"] for a in c["alpha"]] == [0.0, 0.7853981633974483, 1.5707963267948966]
    rows = c["alpha"][0]["F_r_by_d"]
    assert len(rows) == 29 and rows[0][0] == 3.0 and rows[-1][0] == 10.0 and all(r[2] > 0 for r in rows)
    assert "B_2 = " in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:  # one line on stderr, exit 2
        verdict.main([str(tmp_path / "missing.h5")])
    assert e.value.code == 2 and "missing.h5: no such result file" in capsys.readouterr().err
