"""validation/relaxation.py: the t_k relaxation curve pooled over result files of one bed."""

import json
from pathlib import Path

import pytest
from conftest import load_script

from warpgran.measure import analysis as an
from warpgran.ensemble import run as ens
from warpgran.ensemble.io import read_observables

ROOT = Path(__file__).resolve().parent.parent
SOAK = ROOT / "validation" / "soak.toml"
# a 7 x 7 soak bed (about 45 grains), 2 realisations, 6 cycles after 2: seconds on the CPU
TINY = ["box.L=7", "run.cycles=6", "run.transient_cycles=2", "run.realisations=2", "run.device=cpu"]


def _run(tmp_path, name, *sets):
    out = tmp_path / name
    argv = [str(SOAK), "--out", str(out), "--no-figure", "--quiet"]
    for s in TINY + list(sets):
        argv += ["--set", s]
    assert ens.main(argv) == 0
    return out


def test_relaxation_pools_seeds_and_refuses_another_bed(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    a = _run(tmp_path, "a.h5", "run.seed=1")
    b = _run(tmp_path, "b.h5", "run.seed=2", "run.transient_cycles=3")  # seed and transient may differ
    other = _run(tmp_path, "c.h5", "run.seed=3", "grains.phi=0.7")
    mod = load_script("validation/relaxation.py")
    js = tmp_path / "r.json"
    assert mod.main([str(a), str(b), "--edges", "0,4,9", "--json", str(js)]) == 0
    rows = json.loads(js.read_text())["rows"]
    # the pooled rows are analysis.bed_relaxation of the stacked series: equal bits
    series = [read_observables(p, 0)["bed_energy_series"] for p in (a, b)]
    assert series[0].shape[1] != series[1].shape[1]  # other lengths: pooled by realisation
    assert rows == an.bed_relaxation(series, 1000, [0, 4, 9])
    # pooling is by realisation: the same as one stack when the lengths agree
    assert an.bed_relaxation([series[0]], 1000, [0, 4, 9]) == an.bed_relaxation(series[0], 1000, [0, 4, 9])
    assert [r["realisations"] for r in rows] == [4, 4] and all(r["t_k_err"] > 0 for r in rows)
    assert "t_k" in capsys.readouterr().out
    # user mistakes: one line naming the field, exit 2
    junk = tmp_path / "junk.h5"
    junk.write_text("not HDF5")
    same_seed = _run(tmp_path, "d.h5", "run.seed=1", "run.cycles=5")
    capsys.readouterr()  # the ensemble's log of that run
    for argv, words in (([str(a), str(other), "--edges", "0,4"], "grains.phi differs"),
                        ([str(junk), "--edges", "0,4"], "not a readable warpgran result"),
                        ([str(a), "--edges", "0,4", "--point", "1"], "no sweep point 1"),
                        ([str(a), str(same_seed), "--edges", "0,4"], "same realisations"),
                        ([str(a), str(a), "--edges", "0,4"], "given twice"),
                        ([str(a), "--edges", "0,nan"], "--edges"),
                        ([str(a)], "either --edges or --by-phase-after")):
        with pytest.raises(SystemExit) as e:
            mod.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and words in err and err.count("\n") == 1, (argv, err)
    # per phase: the tiny run's series has phases; each row is a mean over its realisations
    assert mod.main([str(a), str(b), "--by-phase-after", "0", "--json", str(js)]) == 0
    by = json.loads(js.read_text())["rows"]
    assert by == an.bed_by_phase(series, 1000, 0.0) and all(r["realisations"] >= 2 for r in by)


def test_relaxation_shows_the_hexatic_order_beside_t_k(tmp_path, monkeypatch, capsys):
    # measure.order = "on": the rows gain |Psi_6| and <|psi_6|>, each analysis.bed_relaxation of
    # the bond_order_series column (equal bits), and values in [0, 1]
    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    a = _run(tmp_path, "a.h5", "run.seed=1", "measure.order=on")
    mod = load_script("validation/relaxation.py")
    js = tmp_path / "r.json"
    assert mod.main([str(a), "--edges", "0,4,9", "--json", str(js)]) == 0
    rows = json.loads(js.read_text())["rows"]
    order = read_observables(a, 0)["bond_order_series"]
    ref = an.bed_relaxation(order, 1000, [0, 4, 9], column=2, name="psi6_local")
    assert [r["psi6_local"] for r in rows] == [r["psi6_local"] for r in ref]
    assert all(0.0 <= r["psi6_global"] <= 1.0 and 0.0 < r["psi6_local"] <= 1.0 for r in rows)
    assert "|Psi_6|" in capsys.readouterr().out


def test_relaxation_pools_the_points_of_a_condition(tmp_path, monkeypatch, capsys):
    # --point 0 1: the two points of a d sweep (one bed, the pinned pair placed differently) pool
    # their realisations, bitwise analysis.bed_relaxation of both series; a point that differs in
    # the bed itself (grains.phi) is refused even so
    from conftest import tiny_toml

    monkeypatch.setenv("WARPGRAN_NO_MPI", "1")
    cfg = tmp_path / "c.toml"
    cfg.write_text(tiny_toml(cycles=3, realisations=2))
    out = tmp_path / "d.h5"
    assert ens.main([str(cfg), "--out", str(out), "--no-figure", "--quiet"]) == 0
    mod = load_script("validation/relaxation.py")
    js = tmp_path / "r.json"
    assert mod.main([str(out), "--point", "0", "1", "--edges", "0", "2", "4", "--json", str(js)]) == 0
    rows = json.loads(js.read_text())["rows"]
    series = [read_observables(out, p)["bed_energy_series"] for p in (0, 1)]
    spc = round(1.0 / 5e-4)  # tiny_toml: dt = 5e-4 and a unit tray period
    assert rows == an.bed_relaxation(series, spc, [0, 2, 4])
    assert all(r["realisations"] == 4 for r in rows)
    assert "point(s) 0 1" in capsys.readouterr().out
    cfg2 = tmp_path / "c2.toml"
    cfg2.write_text(tiny_toml(cycles=3, realisations=2, sweep='"grains.phi" = [0.5, 0.45]'))
    out2 = tmp_path / "phi.h5"
    assert ens.main([str(cfg2), "--out", str(out2), "--no-figure", "--quiet"]) == 0
    capsys.readouterr()
    for argv, words in (([str(out2), "--point", "0", "1", "--edges", "0", "4"], "grains.phi differs"),
                        ([str(out), "--point", "0", "0", "--edges", "0", "4"], "given twice"),
                        ([str(out), "--point", "0", "-1", "--edges", "0", "4"], "-1 is negative")):
        with pytest.raises(SystemExit) as e:
            mod.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and words in err and err.count("\n") == 1, (argv, err)
