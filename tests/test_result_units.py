"""The result file describes itself: H5MD ``unit`` attributes on every dataset with a unit, and
the provenance of the run (git commit and dirty flag, CUDA versions, the command as typed).

One tiny ensemble (a fixed pair at two gaps, L = 8, one transient and one measured cycle, two
realisations on the CPU) is run once for the module; a synthetic file covers every record of
``schema.RESULTS`` (each result's units and columns are in its record).
"""

import h5py
import numpy as np
import pytest

from warpgran.ensemble import run as ens
from warpgran.ensemble import io as wio
from warpgran.ensemble import provenance
from warpgran.measure import units
from warpgran.config.sections import field_info, field_keys
from warpgran.measure.schema import RESULTS
from conftest import tiny_toml

TINY = tiny_toml(cycles=1, realisations=2, batch=None)

#: datasets that are pure numbers: counts, indices, labels, flags, text
DIMENSIONLESS = {"count", "realisation", "task", "point", "first", "stop", "batch", "rank", "resumed", "device", "engine",
                 "device_name", "host", "config"}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    d = tmp_path_factory.mktemp("units")
    (d / "tiny.toml").write_text(TINY)
    out = d / "r.h5"
    assert ens.main([str(d / "tiny.toml"), "--out", str(out), "--no-figure", "--quiet"]) == 0
    return out


def _unit(ds) -> str:
    u = ds.attrs.get("unit")
    return u.decode() if isinstance(u, bytes) else (u or "")


def _datasets(f):
    out = []
    f.visititems(lambda name, obj: out.append((name, obj)) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_every_dataset_with_a_unit_carries_it(result):
    with h5py.File(result) as f:
        # the units of the swept parameter, a force statistic and a wall time, spelled out here
        assert _unit(f["parameters/sweep/inclusions.d"]) == "sigma_g"
        for g in ("observables/point_0001/pair_forces/F_r", "observables/summary/pair_forces/F_t"):
            assert _unit(f[g + "/value"]) == _unit(f[g + "/error"]) == "m0 sigma_g tau-2"
            assert _unit(f[g + "/count"]) == ""
        assert _unit(f["observables/summary/bed_energies/t_k/value"]) == "m0 sigma_g+2 tau-2"
        assert _unit(f["run/tasks/wall_time"]) == "s"
        cu = [u.decode() for u in f["observables/point_0000/pair_forces/value"].attrs["column_units"]]
        assert cu[0] == "" and cu[5] == "m0 sigma_g tau-2" and cu[7] == "m0+2 sigma_g+2 tau-4"
        assert f["h5md/modules/units"].attrs["system"] == b"none"
        # and every other dataset: a unit, per-column units, or a pure number by name or content
        for name, ds in _datasets(f):
            leaf = name.rsplit("/", 1)[-1]
            parts = name.split("/")
            if _unit(ds) or "column_units" in ds.attrs or leaf in DIMENSIONLESS:
                continue
            if parts[0] == "observables" and leaf == "value":
                record = RESULTS[parts[2]]
                declared = record.column_unit(parts[3]) if len(parts) == 5 else record.unit
                assert declared == "" and (len(parts) == 5 or set(record.column_units) <= {""}), name
                continue
            if parts[:2] == ["parameters", "sweep"]:
                assert field_info(leaf)["unit"] == "", name
                continue
            raise AssertionError(f"{name}: no unit and not known to be dimensionless")


#: small axis lengths for a synthetic file (labels of schema.AXES)
SIZES = {"R": 2, "blocks": 3, "S": 4, "nb": 6, "n_r+1": 4, "n_alpha": 3, "ns": 5, "nu": 2, "nbin": 6, "nbin/2": 3,
         "n_lags": 4, "frames": 3, "N_I": 5, "n_thermo": 3}


def test_synthetic_file_covers_every_result_name(tmp_path):
    rng = np.random.default_rng(0)
    res = {name: (rng.integers(1, 5, size=r.shape_of(SIZES)).astype(r.dtype), r.reduction)
           for name, r in RESULTS.items()}
    points = [{"index": 0, "label": "inclusions.alpha=0.5", "values": {"inclusions.alpha": 0.5}, "config": "",
               "seed": 1, "realisations": np.arange(2), "task": np.zeros(2, dtype=np.int64)}]
    tasks = [{"point": 0, "first": 0, "stop": 2, "batch": 0, "rank": 0, "device": "cpu", "device_name": "CPU", "host": "h",
              "wall_time": 1.0, "resumed": False}]
    out = wio.write_results(tmp_path / "s.h5", ensemble_text="", sweep={"inclusions.alpha": [0.5]}, points=points,
                            observables=[res], tasks=tasks, run={}, versions={"warpgran": "x"}, author="t")
    with h5py.File(out) as f:
        assert _unit(f["parameters/sweep/inclusions.alpha"]) == "rad"
        for name, record in RESULTS.items():
            g = f[f"observables/point_0000/{name}"]
            v = g["value"]
            unit = record.column_units or (record.unit,)
            if len(set(unit)) == 1:
                assert _unit(v) == unit[0] and "column_units" not in v.attrs, name
            else:
                assert [u.decode() for u in v.attrs["column_units"]] == list(unit), name
            assert g.attrs["reduction"] == record.reduction
            assert list(g.attrs.get("columns", [])) == list(record.column_names), name
        assert _unit(f["observables/point_0000/msd/value"]) == "" and \
            f["observables/point_0000/msd/value"].attrs["column_units"][0] == b"tau"


def test_parameter_units_follow_the_config_docs():
    assert units.parameter_unit("noise.Lambda_x") == "m0+2 sigma_g+2 tau-3"
    assert units.parameter_unit("contact.gamma") == "m0 tau-1"
    assert units.parameter_unit("grains.phi") == ""
    for key in field_keys():  # every documented unit converts to an H5MD string
        units.parameter_unit(key)


def test_provenance(result):
    with h5py.File(result) as f:
        v = {k: (x.decode() if isinstance(x, bytes) else str(x)) for k, x in f["run/versions"].attrs.items()}
        command = f["run"].attrs["command"]
    commit, dirty = provenance.source_revision()
    assert v["git_commit"] == commit and v["git_dirty"] == dirty
    if len(commit) == 40:  # run from a checkout (CI, a developer's clone)
        assert dirty in ("true", "false") and v["warpgran"].startswith("0.1.0+g" + commit[:12])
    assert v["cuda_toolkit"] and v["cuda_driver"]
    assert isinstance(command, str) and command


def test_command_line_is_what_was_typed():
    assert provenance.command_line(["/x/warpgran/ensemble.py", "c.toml"],
                            ["/venv/bin/python3", "-m", "warpgran.ensemble", "c.toml", "--set", "a=b c"]) \
        == "python3 -m warpgran.ensemble c.toml --set 'a=b c'"
    assert provenance.command_line(["/venv/bin/warpgran", "run", "c.toml"], ["/venv/bin/python", "/venv/bin/warpgran",
                                                                       "run", "c.toml"]) == "warpgran run c.toml"
