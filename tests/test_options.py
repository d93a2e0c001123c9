"""How a batch runs (warpgran.engine.options): run.engine's auto rule of docs/benchmarks.md
("Choosing the step path"), on the CPU and on a stand-in for a CUDA card."""

from types import SimpleNamespace

import pytest

from conftest import tiny
from warpgran.engine import onchip, options
from warpgran.engine.options import choose_path
from warpgran.engine.simulation import Simulation


def test_an_engine_named_in_the_config_is_taken_as_it_is():
    for engine in ("hashgrid", "onchip"):
        assert choose_path(tiny(f"run.engine={engine}"), 500, 1, "cpu") == engine


def test_auto_keeps_the_reference_path_on_the_cpu(caplog):
    assert choose_path(tiny(), 500, 64, "cpu") == "hashgrid"
    # the CPU's rule is the reference, not a speed: a path named there is not warned about
    with caplog.at_level("WARNING", logger="warpgran.engine.options"):
        assert choose_path(tiny("run.engine=onchip"), 500, 64, "cpu") == "onchip"
    assert caplog.text == ""


@pytest.fixture
def card(monkeypatch):
    # a CUDA card of 132 multiprocessors (an H100 or H200) on which every realisation fits a block
    # unless it is marked too large; the rule reads only these properties
    dev = SimpleNamespace(is_cuda=True, sm_count=132)
    monkeypatch.setattr(options.wp, "get_device", lambda name=None: dev)
    monkeypatch.setattr(onchip, "block_dim", lambda n, device, lanes=None: min(n, onchip.MAX_BLOCK))
    too_large = set()
    monkeypatch.setattr(onchip, "fits", lambda n, scalar, device=None, lanes=0, cells=0: n not in too_large)
    return too_large


def test_auto_on_a_card_follows_the_measured_rule(card):
    cfg = tiny()
    # a realisation of a lane per particle (L = 32: 975 particles): on chip at any batch size
    assert choose_path(cfg, 975, 1, "cuda:0") == "onchip"
    assert choose_path(cfg, 975, 1024, "cuda:0") == "onchip"
    # several particles a lane (L = 64: 3898): on chip once the batch puts a block on every
    # multiprocessor (132; an H200 under the lattice numbering, 2026-12-24: the HashGrid path was
    # 1.22 times faster at R = 64, the on-chip path 1.20 times at R = 256)
    assert choose_path(cfg, 3898, 1, "cuda:0") == "hashgrid"
    assert choose_path(cfg, 3898, 64, "cuda:0") == "hashgrid"  # the segregation study's batch
    assert choose_path(cfg, 3898, 131, "cuda:0") == "hashgrid"
    assert choose_path(cfg, 3898, 132, "cuda:0") == "onchip"
    assert choose_path(cfg, 3898, 256, "cuda:0") == "onchip"
    # what does not fit one block (L = 128) always takes the HashGrid path
    card.add(15600)
    assert choose_path(cfg, 15600, 4096, "cuda:0") == "hashgrid"
    # float64 (a stack of 232 bytes a lane on chip) with a lane a particle: on chip only once the
    # batch holds a realisation for every fifth multiprocessor (an H200, 2026-12-24: at R = 1 the HashGrid path
    # was 1.37 times faster for the bed, 1.23 for the fixed pair; at R = 1024 on chip 1.5 times)
    f64 = tiny("run.precision=float64")
    assert choose_path(f64, 975, 1, "cuda:0") == "hashgrid"
    assert choose_path(f64, 975, 26, "cuda:0") == "hashgrid"
    assert choose_path(f64, 975, 27, "cuda:0") == "onchip"
    assert choose_path(f64, 975, 1024, "cuda:0") == "onchip"


def test_the_onchip_list_follows_the_measured_rule(card):
    import warp as wp

    from warpgran.engine.onchip import choose_onchip_list
    from warpgran.engine.options import EngineOptions

    auto = EngineOptions()
    assert auto.onchip_list == "auto"
    # a lane per particle (L = 32, 975 particles): the block's own list, faster in every such row
    assert choose_onchip_list(auto, 975, wp.float32, "cuda:0", 992, 18) == "block"
    # several particles a lane (L = 64, 3898): the grid list
    assert choose_onchip_list(auto, 3898, wp.float32, "cuda:0", 1024, 36) == "grid"
    # the block list's tiles do not fit: the grid list
    card.add(1000)
    assert choose_onchip_list(auto, 1000, wp.float64, "cuda:0", 1024, 18) == "grid"
    # a list named is taken as it is
    for where in ("grid", "block"):
        assert choose_onchip_list(EngineOptions(onchip_list=where), 3898, wp.float32, "cuda:0", 1024, 36) == where


def test_the_onchip_list_stays_the_grid_list_on_the_cpu():
    import warp as wp

    from warpgran.engine.onchip import choose_onchip_list
    from warpgran.engine.options import EngineOptions

    assert choose_onchip_list(EngineOptions(), 500, wp.float32, "cpu", 1, 12) == "grid"
    sim = Simulation(tiny(L=8.0), realisations=[0], device="cpu", options=EngineOptions(path="onchip"))
    assert sim.onchip.list == "grid" and not sim.onchip.block_list


def test_a_path_named_against_the_rule_is_kept_with_a_warning(card, caplog):
    # the sixteenth session's slip (2026-12-24): batches of 16 at L = 64 forced on chip ran at
    # half the HashGrid path's rate; the path is the user's to choose, the cost is logged
    with caplog.at_level("WARNING", logger="warpgran.engine.options"):
        assert choose_path(tiny("run.engine=onchip"), 3898, 16, "cuda:0") == "onchip"
    assert "'auto' would take the hashgrid path" in caplog.text and "16 realisation(s) of 3898" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="warpgran.engine.options"):
        # where the named path is the rule's own nothing is said
        assert choose_path(tiny("run.engine=onchip"), 975, 1024, "cuda:0") == "onchip"
        assert choose_path(tiny("run.engine=hashgrid"), 3898, 16, "cuda:0") == "hashgrid"
    assert caplog.text == ""
    # where the on-chip path does not fit, the engine's own message says so, not this one
    card.add(15600)
    with caplog.at_level("WARNING", logger="warpgran.engine.options"):
        choose_path(tiny("run.engine=onchip"), 15600, 16, "cuda:0")
    assert caplog.text == ""
