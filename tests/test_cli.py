"""The one command (``warpgran run | plot | snapshot | bench | pareto | stability | info``): its
subcommands, a default in every help, a quiet run (the list syntax they share is
tests/test_arguments.py, the progress output tests/test_progress.py).

One tiny ensemble (a fixed pair at two gaps, L = 8, one transient and one measured cycle, two
realisations on the CPU, frames of realisation 0) is run once for the module through
``warpgran run --quiet``; plot and snapshot work on its result.
"""

import contextlib
import io
import logging

import pytest

from warpgran.tools import cli
from conftest import tiny_toml

TINY = tiny_toml(cycles=1, realisations=2, batch=None, extra="[trajectory]\nevery = 1\n")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "tiny.toml").write_text(TINY)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["run", str(d / "tiny.toml"), "--out", str(d / "r.h5"), "--quiet"])
    logging.getLogger("warpgran").handlers[:] = []  # the run's handler holds the captured stream
    assert code == 0
    return d / "r.h5", err.getvalue()


def test_quiet_means_quiet(result):
    _, err = result
    assert err == ""  # no progress line, no per-task log line


def test_usage_and_unknown_command(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in cli.COMMANDS)
    assert cli.main(["plott"]) == 2
    assert "did you mean 'plot'" in capsys.readouterr().err


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_every_option_shows_its_default(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "(default:" in out
    if command == "bench":
        assert "(default: 1 16 128)" in " ".join(out.split())  # a list's default as it is typed


def test_info_lists_units_ranges_and_meanings(capsys):
    assert cli.main(["info", "--set", "box.L=12"]) == 0
    out = capsys.readouterr().out
    assert "L = 12.0  # [sigma_g] a number with 0.0 < value <= 10000.0; box side" in out
    assert "Lambda_x = 50.0  # [m0^2 sigma_g^2 / tau^3]" in out
    assert "[trajectory]" in out and "realisations = [0]" in out
    # and every result a run can write, from its record (schema.RESULTS)
    from warpgran.measure.schema import RESULTS

    assert all(f"# {name}: {r.reduction}, {r.dtype} {r.shape_text()}" in out for name, r in RESULTS.items())
    assert "# bed_energies: stack, float64 (R, 5); count; e_k, t_k [m0 sigma_g+2 tau-2]" in out
    assert cli.main(["info", "--set", "box.L=-1"]) == 2


def test_plot_renders_every_figure_of_the_result(result, tmp_path, capsys, monkeypatch):
    import numpy as np

    from test_plot import _errorbars
    from warpgran.measure import analysis as an
    from warpgran.tools import plot

    path, _ = result
    figs, save = {}, plot._save
    monkeypatch.setattr(plot, "_save", lambda fig, outdir, name, written: (figs.setdefault(name, fig),
                                                                           save(fig, outdir, name, written)))
    assert cli.main(["plot", str(path), "--out", str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {"fig6_forces.png", "r_forces.png"} <= names and any(n.startswith("fig10_profiles") for n in names)
    # Fig. 6 is the file's fixed-pair curve through analysis.force_curves (the points equal bits;
    # the bars' half-heights within a rounding of |F| <~ 1e3 per end, far below 1e-9)
    ((key, cur),) = an.force_curves(plot.read_records(path)).items()
    assert key[2] == 0.0 and cur["d"].tolist() == [0.5, 1.0]  # tiny_toml's sweep of inclusions.d
    for ax, q in zip(figs["fig6_forces"].axes[:2], ("F_r", "F_t")):
        ((x, y, e),) = _errorbars(ax)
        assert np.array_equal(x, cur["d"]) and np.array_equal(y, cur[q]) and np.all(np.isfinite(y))
        np.testing.assert_allclose(e, cur[q + "_err"], rtol=0, atol=1e-9)
    assert cli.main(["plot", str(tmp_path / "missing.h5")]) == 2


def test_snapshot_and_movie_of_a_result(result, tmp_path):
    from PIL import Image

    path, _ = result
    png = tmp_path / "s.png"
    assert cli.main(["snapshot", str(path), "--point", "1", "--realisation", "1", "--out", str(png)]) == 0
    assert Image.open(png).size[0] > 100
    gif = tmp_path / "m.gif"
    assert cli.main(["snapshot", str(path), "--movie", "--movie-cycles", "1", "--frames-per-cycle", "3",
                     "--out", str(gif)]) == 0
    assert Image.open(gif).n_frames == 4  # the first frame and three a cycle
    gsd = path.with_name("r.h5.p0000.r000000.gsd")
    assert cli.main(["snapshot", str(gsd), "--out", str(tmp_path / "g.png")]) == 0


def test_snapshot_recomputes_the_realisation_the_run_had():
    import numpy as np

    from warpgran.tools import snapshot
    from warpgran.measure.observables.measurement import Measurement

    cfg = snapshot.point_config(None, 0, ["box.L=8.0", "grains.phi=0.5", "run.dt=5e-4", "run.transient_cycles=1",
                                         "run.cycles=1", "run.realisations=2", "run.device=cpu"])
    m = Measurement(cfg, range(2)).advance()
    sim = snapshot.simulate(cfg, 1, device="cpu")
    assert np.array_equal(sim.positions()[0], m.sim.positions()[1])  # a realisation depends on its index only
    pic = snapshot.picture_of(sim, 0)
    assert pic.intruder.sum() == 2 and "tray phase 0.00" in pic.title()


def test_the_console_script_entry_point_exists():
    # pyproject's [project.scripts] names the function `warpgran` calls: a module that moved (the
    # house's second step moved cli into warpgran.tools) left a console script that could not start
    import importlib
    import tomllib
    from pathlib import Path

    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(scripts) == {"warpgran"}
    module, func = scripts["warpgran"].split(":")
    assert callable(getattr(importlib.import_module(module), func))


def test_snapshot_and_info_take_sweep_overrides_like_run(tmp_path):
    # --set sweep.section.key=[...] narrows a config's sweep before --point chooses, as in
    # warpgran run; a plain key then sets the chosen point's value; a result's points are fixed
    from pathlib import Path

    from warpgran.config.sections import ConfigError
    from warpgran.tools.snapshot import point_config

    seg = Path(__file__).resolve().parents[1] / "configs" / "segregation" / "bands_L64.toml"
    cfg = point_config(seg, 0, ["sweep.grains.phi=[0.75]", "sweep.inclusions.area_fraction=[0.2]",
                                "sweep.drive.A0=[0.75]", "box.L=24"])
    assert (cfg.grains.phi, cfg.inclusions.area_fraction, cfg.drive.A0, cfg.box.L) == (0.75, 0.2, 0.75, 24.0)
    with pytest.raises(ConfigError, match="1 sweep point"):
        point_config(seg, 1, ["sweep.grains.phi=[0.75]", "sweep.inclusions.area_fraction=[0.2]",
                              "sweep.drive.A0=[0.75]"])
    assert point_config(seg, 0, ["grains.phi=0.7"]).grains.phi == 0.7  # a swept key of the chosen point
    out = tmp_path / "r.h5"
    assert cli.main(["run", "--out", str(out), "--no-figure", "--quiet", "--device", "cpu", "--set", "run.cycles=1",
                     "--set", "run.transient_cycles=0", "--set", "run.realisations=1", "--set", "box.L=10"]) == 0
    with pytest.raises(ConfigError, match="a result's points are fixed"):
        point_config(out, 0, ["sweep.drive.A0=[1.5]"])
