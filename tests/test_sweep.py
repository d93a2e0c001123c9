"""Sweep expansion: order, validation before any work, per-point seeds."""

import pytest

from warpgran.config.sections import ConfigError
from warpgran.ensemble.sweep import load_ensemble, point_seed

BASE = {"box": {"L": 8.0}, "grains": {"phi": 0.5}, "inclusions": {"mode": "fixed"},
        "run": {"dt": 5e-4, "cycles": 1, "transient_cycles": 0, "realisations": 2, "seed": 7}}


def _with_sweep(sweep):
    return {**BASE, "sweep": sweep}


def test_cartesian_product_in_file_order():
    ens = load_ensemble(_with_sweep({"inclusions.d": [0.0, 1.0, 2.0], "inclusions.alpha": [0.0, 0.785]}))
    got = [(p.cfg.inclusions.d, p.cfg.inclusions.alpha) for p in ens.points]
    assert got == [(0.0, 0.0), (0.0, 0.785), (1.0, 0.0), (1.0, 0.785), (2.0, 0.0), (2.0, 0.785)]
    assert [p.index for p in ens.points] == list(range(6))
    assert ens.keys == ("inclusions.d", "inclusions.alpha")


def test_nested_table_means_dotted_keys():
    a = load_ensemble(_with_sweep({"inclusions.d": [0.0, 1.0]}))
    b = load_ensemble(_with_sweep({"inclusions": {"d": [0.0, 1.0]}}))
    assert [p.cfg for p in a.points] == [p.cfg for p in b.points]


def test_no_sweep_keeps_run_seed():
    ens = load_ensemble(dict(BASE))
    assert len(ens.points) == 1 and ens.points[0].cfg.run.seed == 7 and ens.points[0].label == ""


def test_point_seeds_distinct_and_independent_of_order_and_neighbours():
    a = load_ensemble(_with_sweep({"inclusions.d": [0.0, 1.0, 2.0]}))
    b = load_ensemble(_with_sweep({"inclusions.d": [2.0, 1]}))  # 1 (int) validates to 1.0
    seeds_a = {p.cfg.inclusions.d: p.cfg.run.seed for p in a.points}
    seeds_b = {p.cfg.inclusions.d: p.cfg.run.seed for p in b.points}
    assert len(set(seeds_a.values())) == 3
    assert seeds_b == {2.0: seeds_a[2.0], 1.0: seeds_a[1.0]}
    assert seeds_a[0.0] == point_seed(7, {"inclusions.d": 0.0})
    assert all(0 <= s < 2**63 for s in seeds_a.values())


def test_set_overrides_base_and_sweep_lists():
    ens = load_ensemble(_with_sweep({"inclusions.d": [0.0, 1.0]}),
                        ["run.realisations=3", "sweep.inclusions.d=[0.5]", "sweep.drive.A0=[0.75, 1.5]"])
    assert [(p.cfg.inclusions.d, p.cfg.drive.A0) for p in ens.points] == [(0.5, 0.75), (0.5, 1.5)]
    assert all(p.cfg.run.realisations == 3 for p in ens.points)
    assert '"sweep.inclusions.d"' not in ens.text and '"inclusions.d" = [0.5]' in ens.text


@pytest.mark.parametrize("sweep, overrides, match", [
    ({"inclusions.dd": [1.0]}, [], r"unknown key 'inclusions.dd' \(did you mean 'inclusions.d'\?\)"),
    ({"inclusions.d": []}, [], r"expected a non-empty list"),
    ({"inclusions.d": 1.0}, [], r"expected a non-empty list"),
    ({"run.device": ["cpu"]}, [], r"cannot be swept"),
    ({"inclusions.d": [1.0, 1.0]}, [], r"are the same"),
    ({"inclusions.d": [1.0, 9.0]}, [], r"\[sweep\] point 1 \(inclusions.d=9.0\): inclusions.d = 9.0: out of range"),
    ({"inclusions.d": [1.0]}, ["inclusions.d=2.0"], r"swept by \[sweep\]"),
    ({"inclusions.d": [1.0]}, ["run.cycles=-1"], r"run.cycles"),
])
def test_bad_sweeps_are_one_line_config_errors(sweep, overrides, match):
    with pytest.raises(ConfigError, match=match) as e:
        load_ensemble(_with_sweep(sweep), overrides)
    assert "\n" not in str(e.value)


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_ensemble(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_ensemble(bad)
