"""configs/campaign/: the verdict campaign's parts pool, and each sensitivity row changes one thing.

validation/verdict.py pools the realisations of a point that several result files hold, and
refuses one whose resolved configs differ in more than warpgran.config.SAMPLE_KEYS. These
checks run before any device time is spent: the extension's points are the first part's phi = 0.75
points key for key, and each sensitivity config is the first part's phi = 0.6, A0 = 1.5 points
with exactly its one variant key changed.
"""

import math
from pathlib import Path

import pytest

from warpgran.config.sections import SAMPLE_KEYS
from warpgran.ensemble.sweep import load_ensemble

CAMPAIGN = Path(__file__).resolve().parent.parent / "configs" / "campaign"


def _by_geometry(path, **where):
    """{(A0, alpha, d): resolved config} of the points of a campaign config matching ``where``."""
    out = {}
    for p in load_ensemble(CAMPAIGN / path).points:
        c = p.cfg
        if all(getattr(getattr(c, s), k) == v for (s, k), v in
               ((tuple(key.split("__")), v) for key, v in where.items())):
            out[(c.drive.A0, c.inclusions.alpha, c.inclusions.d)] = c
    return out


def test_the_extension_repeats_the_phi_075_points_with_other_realisations():
    base = _by_geometry("long_range.toml", grains__phi=0.75)
    assert len(base) == 2 * 3 * 29
    seeds = {c.run.seed for c in base.values()}
    total = next(iter(base.values())).run.realisations
    for part in (1, 2, 3, 4):
        ext = _by_geometry(f"long_range_phi075_{part}.toml")
        assert set(ext) == set(base), part
        for key, c in ext.items():
            assert base[key].first_difference(c, SAMPLE_KEYS) is None, (part, key)
        new = {c.run.seed for c in ext.values()}
        assert len(new) == len(ext) and not new & seeds  # other noise keys: independent realisations
        seeds |= new
        total += next(iter(ext.values())).run.realisations
    # 8 + 4 x 18 realisations: the largest first-part tail error, 0.284 (docs/reproduction.md),
    # scales as 1/sqrt(R) to 0.284 * sqrt(8/80) = 0.090, under the 0.1
    assert total == 80


@pytest.mark.parametrize("name,key,value", [("fixed_velocity_zero", "inclusions.fixed_velocity", "zero"),
                                            ("dt_half", "run.dt", 2.5e-4),
                                            ("float64", "run.precision", "float64"),
                                            ("L64", "box.L", 64.0)])
def test_a_sensitivity_row_changes_one_key(name, key, value):
    base = _by_geometry("long_range.toml", grains__phi=0.6, drive__A0=1.5)
    row = _by_geometry(f"sensitivity_{name}.toml")
    assert len(row) == 2 * 17 and set(row) <= set(base)  # alpha 0 and pi/2, d in [4, 8]
    assert {a for _, a, _ in row} == {0.0, 1.5707963267948966}
    assert sorted({d for _, _, d in row}) == [4.0 + 0.25 * i for i in range(17)]
    for k, c in row.items():
        sec, field = key.split(".")
        assert getattr(getattr(c, sec), field) == value
        assert base[k].first_difference(c, SAMPLE_KEYS + (key,)) is None, (k, base[k].first_difference(c, SAMPLE_KEYS + (key,)))


def test_the_lattice_angle_pieces_are_the_campaigns_protocol_at_seven_angles():
    # issue 32 item 4: the pieces' 0, pi/4 and pi/2 points pool with the campaign's (their configs
    # differ only in SAMPLE_KEYS), and the new angles differ from a campaign point only in alpha
    base = _by_geometry("long_range.toml", grains__phi=0.75, drive__A0=1.5)
    angles = [0.0, math.pi / 8, math.pi / 6, math.pi / 4, math.pi / 3, 3 * math.pi / 8, math.pi / 2]
    seeds = {c.run.seed for p in (1, 2, 3, 4) for c in _by_geometry(f"long_range_phi075_{p}.toml").values()}
    seeds |= {c.run.seed for c in base.values()}
    for piece in (1, 2, 3, 4, 5, 6):
        row = _by_geometry(f"lattice_angles_{piece}.toml")
        assert len(row) == 7 * 17
        assert sorted({a for _, a, _ in row}) == angles  # each angle to the last bit
        for (A0, alpha, d), c in row.items():
            if (A0, alpha, d) in base:
                assert base[(A0, alpha, d)].first_difference(c, SAMPLE_KEYS) is None, (piece, alpha, d)
            else:
                ref = base[(A0, 0.0, d)]
                assert ref.first_difference(c, SAMPLE_KEYS + ("inclusions.alpha",)) is None, (piece, alpha, d)
        new = {c.run.seed for c in row.values()}
        assert len(new) == len(row) and not new & seeds
        seeds |= new


def test_the_square_box_pieces_change_only_the_box():
    # issue 32 item 4: the 4-fold term against the box's images, L = 64 against the campaign's 32
    base = _by_geometry("long_range.toml", grains__phi=0.75, drive__A0=1.5)
    seeds = {c.run.seed for c in base.values()}
    for piece in (1, 2):
        row = _by_geometry(f"square_box_L64_{piece}.toml")
        assert len(row) == 3 * 17 and set(row) <= set(base)
        for k, c in row.items():
            assert c.box.L == 64.0
            assert base[k].first_difference(c, SAMPLE_KEYS + ("box.L",)) is None, k
        new = {c.run.seed for c in row.values()}
        assert len(new) == len(row) and not new & seeds
        seeds |= new


def test_the_table1_free_pair_rerun_is_fig02_at_the_h100_runs_statistics():
    # issue 32 item 5: fig02's four free-pair points at the statistics and dt of the H100 run whose
    # fixed pairs docs/data/pair_gpu_h100.json holds (512 x 512 cycles after 64, dt = 1e-3)
    paper = {(p.cfg.grains.phi, p.cfg.drive.A0): p.cfg
             for p in load_ensemble(CAMPAIGN.parent / "paper" / "fig02_landscape.toml").points}
    rerun = {(p.cfg.grains.phi, p.cfg.drive.A0): p.cfg for p in load_ensemble(CAMPAIGN / "table1_free_pair.toml").points}
    assert set(rerun) == set(paper) and len(rerun) == 4
    for k, c in rerun.items():
        assert (c.run.realisations, c.run.cycles, c.run.transient_cycles, c.run.dt) == (512, 512, 64, 1e-3)
        extra = ("run.cycles", "run.transient_cycles", "run.dt")
        assert paper[k].first_difference(c, SAMPLE_KEYS + extra) is None, k
