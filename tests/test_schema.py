"""The records of the results (``warpgran.measure.schema``): one per result, consistent with
themselves, with what the accumulators return and with the table of ``docs/output.md``."""

import re
from pathlib import Path

import numpy as np
import pytest

from warpgran.config import loading
from warpgran.ensemble.progress import ThermoTable
from warpgran.measure import schema
from warpgran.measure.observables.base import bed_series_points, field_every
from warpgran.measure.observables.measurement import Measurement
from warpgran.measure.schema import RESULTS, Column, Result

DOCS = Path(__file__).resolve().parent.parent / "docs" / "output.md"


def test_the_registry_holds_every_record_once():
    records = [v for v in vars(schema).values() if isinstance(v, Result)]
    assert sorted(r.name for r in records) == sorted(RESULTS)  # no record outside it, no name twice
    assert schema.REDUCTIONS == {n: r.reduction for n, r in RESULTS.items()}
    for r in RESULTS.values():
        assert len(set(r.column_names)) == len(r.columns), r.name
        # every unit is an H5MD string of warpgran's symbols: "" or factors "sym" / "sym+p" / "sym-p";
        # "s" is a wall-clock second (thermo's particle-steps per second), never a model time
        for unit in r.column_units or (r.unit,):
            assert all(re.fullmatch(r"(sigma_g|m0|tau|s)([+-]\d+)?", f) for f in unit.split()), (r.name, unit)
    assert [n for n, r in RESULTS.items() if r.summary] == ["pair_forces", "bed_energies"]


def test_a_record_refuses_what_it_cannot_describe():
    with pytest.raises(ValueError, match="reduction 'mean'"):
        Result("x", "mean", ("R",), doc="")
    with pytest.raises(ValueError, match="axes \\['k'\\]"):
        Result("x", "stack", ("R", "k"), doc="")
    with pytest.raises(ValueError, match="last axis 'C'"):
        Result("x", "stack", ("R",), columns=(Column("a"),), doc="")
    with pytest.raises(ValueError, match="a summary needs"):
        Result("x", "stack", ("R", "C"), columns=(Column("a"), Column("count")), summary=True, doc="")


def test_check_names_the_result_and_what_disagrees():
    rec = RESULTS["bed_energies"]
    rec.check(np.zeros((3, 5)), "stack")
    with pytest.raises(ValueError, match="'bed_energies': 4 columns, its record .* has 5 \\(count, e_k"):
        rec.check(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="'bed_energies': shape \\(5,\\)"):
        rec.check(np.zeros(5))
    with pytest.raises(ValueError, match="reduction 'sum'"):
        rec.check(np.zeros((3, 5)), "sum")
    assert rec.column_unit("t_k") == "m0 sigma_g+2 tau-2"
    with pytest.raises(ValueError, match="no column 'T'"):
        rec.column_unit("T")


#: the --thermo N of the test: rows every 2 cycles of the 4 run
THERMO_EVERY = 2


def _sizes(m: Measurement) -> dict[str, int]:
    """The axis lengths of schema.AXES for a measurement, from its config alone."""
    cfg, sim = m.cfg, m.sim
    land = schema.landscape_geometry(cfg.box.L, cfg.measure.landscape_bin)
    prof = schema.profile_geometry(cfg.box.L, cfg.measure.profile_cell, cfg.measure.profile_width)
    jump = schema.jump_geometry(cfg.measure.jump_range, cfg.measure.jump_bin)
    return {"R": sim.R, "blocks": cfg.measure.blocks, "S": bed_series_points(cfg, field_every(cfg, sim.rebuild_every)),
            "nb": land["nb"], "n_r+1": land["n_r"] + 1, "n_alpha": cfg.measure.angle_bins, "ns": prof["ns"],
            "nu": prof["nu"], "nbin": jump["nbin"], "nbin/2": jump["nbin"] // 2,
            "n_lags": len(schema.msd_lags(cfg.run.cycles, cfg.measure.msd_max_lag)),
            "frames": len(schema.frame_cycles(cfg.run.transient_cycles + cfg.run.cycles, cfg.measure.intruder_every)),
            "N_I": cfg.n_inclusions, "n_thermo": m.total_cycles // THERMO_EVERY}


def test_the_accumulators_return_what_their_records_say():
    # a fixed pair with every optional family on, a free pair and a mixture: every result between them.
    # The arrays are sized when the accumulators are built, so nothing needs to run
    base = {"box.L": 8.0, "grains.phi": 0.3, "run.dt": 5e-4, "run.cycles": 3, "run.transient_cycles": 1,
            "run.realisations": 2, "run.device": "cpu", "inclusions.d_min": 1.0, "inclusions.d_max": 2.0}
    seen = set()
    for extra in ({"inclusions.mode": "fixed", "measure.jumps": "on", "measure.order": "on"},
                  {"inclusions.mode": "free"}, {"inclusions.mode": "mixture", "inclusions.number": 3,
                                                "box.L": 12.0, "inclusions.d_min": 4.0, "inclusions.d_max": 7.0}):
        m = Measurement(loading.load_config(None, overrides={**base, **extra}), [0, 1], device="cpu")
        sizes = _sizes(m)
        # the thermo table (warpgran run --thermo N) is the run's, beside the accumulators'
        for name, arr in {**m.results(), **ThermoTable(THERMO_EVERY, m).results()}.items():
            rec = RESULTS[name]
            rec.check(arr)
            assert arr.shape == rec.shape_of(sizes) and arr.dtype == np.dtype(rec.dtype), name
            seen.add(name)
    assert seen == set(RESULTS)


def _docs_block() -> str:
    text = DOCS.read_text()
    begin = text.index("<!-- results table: warpgran.measure.schema.results_table() -->\n")
    end = text.index("<!-- end of the results table -->")
    return text[text.index("\n", begin) + 1:end]


def test_the_docs_table_is_the_registry():
    # docs/output.md holds schema.results_table() verbatim: a record changed without the docs
    # (or the other way round) fails here; paste the function's output between the markers
    assert _docs_block() == schema.results_table()
