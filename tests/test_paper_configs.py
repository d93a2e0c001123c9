"""configs/paper/: every paper config loads, keeps docs/model.md's parameters, documents valid
commands, and runs tiny through the ensemble CLI into the figure it is meant for.

The full-size configs are only expanded and validated here (sweep expansion + validation, the
ensemble's own path, :func:`warpgran.sweep.load_ensemble`); the runs shrink each config with
``--set`` overrides (box 10 x 10, dt = 5e-4, one or a few cycles, 1-24 sweep points) and go
through :func:`warpgran.ensemble.main` in this process on one rank, then
:func:`warpgran.plot.render` on :func:`warpgran.plot.read_records` of the result files.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import load_script

from warpgran.ensemble import run as ens
from warpgran.tools import plot
from warpgran.ensemble.sweep import load_ensemble

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper"
CONFIGS = sorted(p.name for p in PAPER.glob("*.toml"))

PI4, PI2 = "0.7853981633974483", "1.5707963267948966"
#: shrink every run: small box, coarse step, no transient, one cycle, two realisations
TINY = ["box.L=10", "run.dt=5e-4", "run.transient_cycles=0", "run.cycles=1", "run.realisations=2"]
#: free pairs in a 10 x 10 box: start closer, coarser bins, a few cycles (one sample per cycle)
FREE = ["inclusions.d_min=1.0", "inclusions.d_max=2.0", "measure.landscape_bin=0.25", "measure.angle_bins=6",
        "run.cycles=4"]
FREE_FIGS = ["fig2_landscape", "fig3_anisotropy", "fig4_radial", "fig5_angular"]
#: the free-pair companion of the formation-energy figures. In a 10 x 10 box the pair stays
#: near contact, so P(d, alpha) > 0 is only sure there: coarse radial bins, one angle bin (every
#: alpha reads the angle average), and fixed-pair gaps within [0, 0.5]
FREE_COMPANION = ("fig02_landscape.toml", FREE + ["run.realisations=4", "run.cycles=16", "measure.landscape_bin=0.5",
                                                  "measure.angle_bins=1", "sweep.grains.phi=[0.75]",
                                                  "sweep.drive.A0=[1.5]"])
#: fixed pairs for U_alpha(d): three gaps, two of them on the "tail" (render's tail_d_min = 0.25)
FIXED_U = ["sweep.grains.phi=[0.75]", "sweep.drive.A0=[1.5]", f"sweep.inclusions.alpha=[0.0, {PI2}]",
           "sweep.inclusions.d=[0.0, 0.25, 0.5]"]

#: config -> (its tiny overrides, companion runs rendered with it, render's tail_d_min, expected outputs)
CASES = {
    "fig02_landscape.toml": (FREE + ["sweep.grains.phi=[0.75]", "sweep.drive.A0=[0.75, 1.5]"], [], 3.0, FREE_FIGS),
    "fig03_anisotropy.toml": (FREE, [], 3.0, FREE_FIGS),
    "fig04_radial.toml": (FREE + ["sweep.grains.phi=[0.6]", "sweep.drive.A0=[1.5]"], [], 3.0, FREE_FIGS),
    "fig05_angular.toml": (FREE + ["sweep.grains.phi=[0.6, 0.75]", "sweep.drive.A0=[0.75]"], [], 3.0, FREE_FIGS),
    "fig06_forces.toml": (["sweep.grains.phi=[0.75]", "sweep.drive.A0=[1.5]", f"sweep.inclusions.alpha=[0.0, {PI4}]",
                           "sweep.inclusions.d=[0.0, 1.0]"], [], 3.0, ["fig6_forces"]),
    # four amplitudes and three angles: the smallest sweep that reaches B_2(A0) and its threshold fit
    "fig07_long_range.toml": (["sweep.drive.A0=[0.25, 0.5, 1.0, 1.5]", f"sweep.inclusions.alpha=[0.0, {PI4}, {PI2}]",
                               "sweep.inclusions.d=[1.0, 2.0]"], [], 1.0, ["fig6_forces", "fig7_long_range"]),
    "fig08_formation_energy.toml": (FIXED_U, [FREE_COMPANION], 0.25, ["fig8_9_formation_energy", "table_teff.csv"]),
    "fig09_formation_energy_average.toml": (FIXED_U, [FREE_COMPANION], 0.25,
                                            ["fig8_9_formation_energy", "table_teff.csv"]),
    "table1_teff.toml": (FIXED_U, [FREE_COMPANION], 0.25, ["table_teff.csv", "fig8_9_formation_energy"]),
    "fig10_profiles.toml": (["sweep.inclusions.alpha=[0.0]", "sweep.inclusions.d=[2.0]"],
                            [("fig10_single.toml", ["sweep.inclusions.alpha=[0.0]"])], 3.0, ["fig10_profiles_0"]),
    "fig10_single.toml": (["sweep.inclusions.alpha=[0.0]"],
                          [("fig10_profiles.toml", ["sweep.inclusions.alpha=[0.0]", "sweep.inclusions.d=[2.0]"])], 3.0,
                          ["fig10_profiles_0"]),
    # jumps need two once-per-cycle samples
    "fig11_kinetic_energies.toml": (["run.cycles=2", "sweep.grains.phi=[0.6, 0.75]", "sweep.drive.A0=[1.5]"], [], 3.0,
                                    ["fig11_kinetic_energies", "fig12_jumps"]),
    "fig12_jumps.toml": (["run.cycles=3", "sweep.grains.phi=[0.6, 0.8]"], [], 3.0, ["fig12_jumps"]),
}

#: configs that are another config's ensemble point for point (==) or a subset of its points (<=)
SHARED = [
    ("fig03_anisotropy.toml", "<=", "fig02_landscape.toml"),
    ("fig04_radial.toml", "==", "fig02_landscape.toml"),
    ("fig05_angular.toml", "==", "fig02_landscape.toml"),
    ("fig08_formation_energy.toml", "<=", "fig06_forces.toml"),
    ("fig09_formation_energy_average.toml", "==", "fig06_forces.toml"),
    ("table1_teff.toml", "==", "fig06_forces.toml"),
]

#: docs/model.md's parameters, which every paper config keeps
MODEL = {"box.L": 32.0, "contact.k": 2.5e4, "contact.gamma": 33.0, "substrate.gamma_s": 20.0, "noise.Lambda_x": 50.0,
         "noise.Lambda_y": 25.0, "inclusions.diameter": 1.5, "inclusions.mass": 50.0, "grains.polydispersity": 0.1}


def _get(cfg, key):
    sec, name = key.split(".")
    return getattr(getattr(cfg, sec), name)


def _header(name: str) -> list[str]:
    lines = []
    for line in (PAPER / name).read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].strip())
    return lines


def test_every_case_has_a_config_and_every_config_a_case():
    assert CONFIGS, "configs/paper/ is empty"
    assert set(CASES) == set(CONFIGS)


@pytest.mark.parametrize("name", CONFIGS)
def test_config_expands_validates_and_keeps_model_parameters(name):
    raw = tomllib.loads((PAPER / name).read_text())
    # the engine's defaults for the step and the scheme (they may change; the configs follow)
    assert "dt" not in raw.get("run", {}) and "integrator" not in raw, f"{name} pins the integrator or run.dt"
    ensm = load_ensemble(PAPER / name)
    assert ensm.points
    for pt in ensm.points:
        for key, value in MODEL.items():
            assert _get(pt.cfg, key) == value, f"{name} point {pt.index}: {key} = {_get(pt.cfg, key)} != {value}"
        assert pt.cfg.run.realisations >= 256 and pt.cfg.run.transient_cycles >= 64


@pytest.mark.parametrize("name", CONFIGS)
def test_header_documents_runnable_commands(name):
    """The comment block names its figure, the full command, and reduced commands that validate."""
    head = _header(name)
    assert head and (head[0].startswith("Paper Fig.") or head[0].startswith("Paper Table")), head[:1]
    text = "\n".join(head)
    assert f"python -m warpgran.ensemble configs/paper/{name} --out results/" in text
    assert "mpirun -n" in text and "--set run." in text and "Statistics" in text
    assert "plot.render(plot.read_records(" in text
    n_sets = 0
    for line in head:  # every --set written in the header is a valid override (of the config it names)
        if "--set" not in line:
            continue
        words = shlex.split(line.replace("...", " ").rstrip("\\"))
        sets = [words[i + 1] for i, w in enumerate(words[:-1]) if w == "--set"]
        named = [w[len("configs/paper/"):] for w in words if w.startswith("configs/paper/")]
        load_ensemble(PAPER / (named[0] if named else name), sets)
        n_sets += len(sets)
    assert n_sets > 0


@pytest.mark.parametrize("name, rel, other", SHARED)
def test_configs_that_share_runs_are_the_same_points(name, rel, other):
    """The docs tell users to run one ensemble for several figures: the points (seeds included) agree."""
    a = {pt.cfg.to_toml() for pt in load_ensemble(PAPER / name).points}
    b = {pt.cfg.to_toml() for pt in load_ensemble(PAPER / other).points}
    assert (a == b) if rel == "==" else (a <= b and a != b)


# ------------------------------------------------------------------ tiny runs


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    """Run a config tiny through ensemble.main (one rank, CPU) once per (config, overrides)."""
    root = tmp_path_factory.mktemp("paper")
    done: dict = {}
    mp = pytest.MonkeyPatch()
    mp.setenv("WARPGRAN_NO_MPI", "1")

    def run(name: str, sets: list[str]) -> Path:
        key = (name, tuple(sets))
        if key not in done:
            out = root / f"run{len(done):02d}_{Path(name).stem}.h5"
            argv = [str(PAPER / name), "--out", str(out), "--device", "cpu", "--no-figure", "--quiet"]
            for s in TINY + list(sets):
                argv += ["--set", s]
            assert ens.main(argv) == 0, f"{name} {sets}"
            assert out.exists()
            done[key] = out
        return done[key]

    yield run
    mp.undo()


@pytest.mark.parametrize("name", CONFIGS)
def test_tiny_run_renders_its_figures(name, runner, tmp_path):
    sets, companions, tail_d_min, expected = CASES[name]
    paths = [runner(name, sets)] + [runner(n, s) for n, s in companions]
    written = {p.name for p in plot.render(plot.read_records(*paths), tmp_path, tail_d_min=tail_d_min)}
    for stem in expected:
        names = [stem] if "." in stem else [f"{stem}.png", f"{stem}.pdf"]
        for n in names:
            assert n in written, f"{name}: {n} not rendered (got {sorted(written)})"
            assert (tmp_path / n).stat().st_size > 100


def test_pair_report_reads_the_tiny_table1_runs(runner, tmp_path, capsys):
    # validation/pair_report.py (the numbers of docs/reproduction.md for Figs. 2-9 and Table I)
    # on the tiny table1 run and its free companion: every section present, one Table I row per
    # (A0, phi, alpha) and angle average
    import json

    mod = load_script("validation/pair_report.py")
    sets, companions, tail_d_min, _ = CASES["table1_teff.toml"]
    fixed = runner("table1_teff.toml", sets)
    free = runner(*companions[0])
    out = tmp_path / "report.json"
    assert mod.main(["--free", str(free), "--fixed", str(fixed), "--tail-d-min", str(tail_d_min),
                     "--json", str(out)]) == 0
    j = json.loads(out.read_text())
    curves = {k for k in j["fixed"]}
    conds = {tuple(k.split(",")[:2]) for k in curves}
    assert len(j["table1"]) == len(curves) + len(conds)
    for f in j["free"]:
        assert np.isfinite(f["contact"][0]) and len(f["P_lt_first_last"]) == 4
    assert "Table I" in capsys.readouterr().out
    # the numbers are the analysis functions' on the same records: JSON writes doubles with repr,
    # so they read back as the same bits (NaN is written as null)
    from warpgran.measure import analysis as an

    def same(a, b):
        return (a is None and not np.isfinite(b)) or a == b

    free_recs = plot.read_records(str(free))
    for f, r in zip(j["free"], free_recs, strict=True):
        pol, L = r["pair_polar"], float(r["config"]["box"]["L"])
        ang = an.conditional_angular(pol, L, r_star=mod.R_STAR)
        assert f["samples"] == int(pol.sum()) and f["realisations"] == pol.shape[0]
        assert all(same(a, b) for a, b in zip(f["P_lt_first_last"], (ang["P_lt"][0], ang["P_lt_err"][0],
                                                                      ang["P_lt"][-1], ang["P_lt_err"][-1])))
    fc = an.force_curves(plot.read_records(str(fixed)))
    assert len(fc) == len(j["fixed"])
    for (A0, phi, alpha), c in fc.items():
        row = j["fixed"][f"{A0:g},{phi:g},{alpha:.4f}"]
        for q in ("d", "F_r", "F_r_err", "F_t", "F_t_err"):
            assert all(same(a, b) for a, b in zip(row[q], c[q], strict=True)), q
    lands = {(float(r["config"]["drive"]["A0"]), float(r["config"]["grains"]["phi"])):
             {"pair_polar": r["pair_polar"], "L": float(r["config"]["box"]["L"])} for r in free_recs}
    table = an.effective_temperature_table({k: v for k, v in fc.items() if k[:2] in lands}, lands, tail_d_min)
    assert len(table) == len(j["table1"])
    for got, ref in zip(j["table1"], table):
        for q in ("A0", "phi", "alpha", "kT", "kT_err", "U0", "U0_err", "chi2", "dof"):
            assert (got[q] is None and ref[q] is None) or same(got[q], float(ref[q])), (q, got[q], ref[q])
        assert same(got["U_contact"], float(ref["U"][0])) and same(got["U_max"], float(np.max(ref["U"])))
    # the centred pi/4 window's profile (Table I's pi/4 rows), and a free-pair-only report (a rerun
    # for table1_protocols.py --free) with the same free numbers
    for f in j["free"]:
        assert len(f["profile"]["diagonal"]) == len(f["profile"]["d"])
    out2 = tmp_path / "free_only.json"
    assert mod.main(["--free", str(free), "--tail-d-min", str(tail_d_min), "--json", str(out2)]) == 0
    j2 = json.loads(out2.read_text())
    assert j2["free"] == j["free"] and j2["fixed"] == {} and j2["table1"] == []
    # --fixed-json: the fixed pairs from this report's JSON give the same weighted Table I as the
    # result files (the curves round-trip through JSON exactly: doubles written with repr)
    out3 = tmp_path / "free_rerun.json"
    assert mod.main(["--free", str(free), "--fixed-json", str(out), "--tail-d-min", str(tail_d_min),
                     "--json", str(out3)]) == 0
    j3 = json.loads(out3.read_text())
    assert j3["table1"] == j["table1"] and j3["fixed"] == j["fixed"] and j3["free"] == j["free"]
    with pytest.raises(SystemExit):  # one way to give the fixed pairs, not both
        mod.main(["--free", str(free), "--fixed", str(fixed), "--fixed-json", str(out)])


def test_pool_forces_equals_force_curves_and_refuses_a_repeated_seed(runner):
    # validation/pool_forces.py (the pooled T192 numbers of docs/reproduction.md): one file pools
    # to analysis.force_curves' own numbers (the same stack through the same function: equal bits), and
    # the same file twice is refused (the same seed is the same realisations, not new ones)
    from warpgran.measure import analysis as an
    from warpgran.tools import plot

    mod = load_script("validation/pool_forces.py")
    sets = CASES["table1_teff.toml"][0]
    fixed = runner("table1_teff.toml", sets)
    rows = mod.pool([str(fixed)])
    curves = an.force_curves(plot.read_records(str(fixed)))
    assert len(rows) == sum(len(c["d"]) for c in curves.values())
    for r in rows:
        c = curves[(r["A0"], r["phi"], r["alpha"])]
        i = int(np.flatnonzero(c["d"] == r["d"])[0])
        assert r["F_r"] == c["F_r"][i] and r["F_r_err"] == c["F_r_err"][i]
    for m in mod.period_means(rows):
        assert np.isfinite(m["F_r"]) and m["F_r_err"] > 0
    with pytest.raises(SystemExit, match="twice"):
        mod.pool([str(fixed), str(fixed)])
