"""The stability-map tool (`python -m warpgran.stability`): a tiny CLI run per scheme, and the
binary-collision integrator against the closed-form collision of the clamped spring-dashpot."""

import json
import math

import pytest

from warpgran.tools import stability
from warpgran.config.loading import Config
from warpgran.engine.integrate import DRIFT_WEIGHT

MU = (1.0 - Config().grains.polydispersity) ** 3 / 2.0  # reduced mass of the two smallest grains
GAMMA = Config().contact.gamma


def exact_restitution(k, gamma, mu, drag=0.0, v0=1.0):
    """Closed-form restitution of the head-on collision that :func:`stability.restitution` integrates.

    In contact the overlap obeys x'' + 2 beta x' + omega0^2 x = 0 with beta = (gamma/mu + drag)/2,
    omega0^2 = k/mu, x(0) = 0, x'(0) = v0: x = (v0/omega) e^{-beta t} sin(omega t),
    omega^2 = omega0^2 - beta^2. The clamp max(0, k x + gamma x') releases the pair when
    (k - gamma beta) sin + gamma omega cos = 0, i.e. at omega t1 = atan2(k - gamma beta, gamma omega)
    + pi/2 (in (0, pi)), with x1 > 0 and x'(t1) = u1 < 0. The grains then fly apart under the drag
    alone, u = u1 e^{-drag s}, and reach x = 0 with velocity u1 + drag x1.
    """
    beta = 0.5 * (gamma / mu + drag)
    om = math.sqrt(k / mu - beta ** 2)
    th = math.atan2(k - gamma * beta, gamma * om) + 0.5 * math.pi
    e = math.exp(-beta * th / om)
    x1 = v0 / om * e * math.sin(th)
    u1 = v0 / om * e * (om * math.cos(th) - beta * math.sin(th))
    return -(u1 + drag * x1) / v0


# Per-grain substrate drag rate gamma_s sigma^2 / m = gamma_s / sigma of the smallest grain (docs/model.md).
DRAG = Config().substrate.gamma_s / (1.0 - Config().grains.polydispersity)


@pytest.mark.parametrize("scheme", sorted(DRIFT_WEIGHT))
@pytest.mark.parametrize("k,drag", [(1e3, 0.0), (2.5e4, 0.0), (1e6, 0.0), (2.5e4, DRAG), (1e5, DRAG)])
def test_collision_converges_to_the_closed_form(scheme, k, drag):
    # Every scheme holds the force over the step, so the restitution is first order in dt:
    # |e(f)/e_exact - 1| ~ C/f. Measured C (f = 1e2, 1e3, 1e4, k = 1e3 to 1e6, drag 0 or DRAG):
    # at most 11.4 (paper, k = 1e3), 7.4 (trapezoid), 0.7 (symplectic_euler). The bound 15/f
    # leaves ~30 % margin over the worst; the decade ratio checks the order itself (10 when first
    # order; > 5 leaves room for the O(dt) jitter of where the contact falls in a step).
    ex = exact_restitution(k, GAMMA, MU, drag)
    err = {f: stability.restitution(k, GAMMA, MU, f, drift_weight=DRIFT_WEIGHT[scheme], drag=drag) / ex - 1.0
           for f in (1e3, 1e4)}
    for f, e in err.items():
        assert abs(e) <= 15.0 / f, (f, e)
    if abs(err[1e3]) > 1e-5:  # symplectic_euler at k = 1e6 is already at the 1e-6 level
        assert abs(err[1e3]) / abs(err[1e4]) > 5.0, err


def test_symplectic_euler_does_not_gain_energy_where_the_paper_scheme_does():
    # Stiff, weakly damped contacts at dt = t_c/10: the paper's drift multiplies the phase-space
    # area by 1 + 3 (omega dt)^2 / 4 per step and returns restitution > 1 (docs/reliability.md,
    # collision table); symplectic Euler (w = 0) preserves the area of an undamped spring.
    k = 1e6
    ex = exact_restitution(k, GAMMA, MU)
    assert stability.restitution(k, GAMMA, MU, 10, drift_weight=DRIFT_WEIGHT["paper"]) > 1.0
    assert stability.restitution(k, GAMMA, MU, 10, drift_weight=DRIFT_WEIGHT["symplectic_euler"]) < 1.0
    assert abs(stability.restitution(k, GAMMA, MU, 10, drift_weight=0.0) / ex - 1.0) < 0.01


TINY = ["--k", "1e3", "--phi", "0.5", "--A0", "0", "--factors", "10", "20", "--L", "6", "--cycles", "1",
        "--realisations", "2", "--workers", "1"]


def test_cli_runs_each_scheme_and_records_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit):
        stability.main(["--help"])
    assert f"(default: {Config().integrator.scheme})" in " ".join(capsys.readouterr().out.split())

    data = {}
    for scheme, out in (("paper", ["--out", str(tmp_path / "p.json")]), ("symplectic_euler", [])):
        assert stability.main(["--scheme", scheme] + out + TINY) == 0
        path = tmp_path / "p.json" if out else tmp_path / f"stability_{scheme}.json"  # default --out: the working directory
        assert path.with_suffix(".png").stat().st_size > 0
        d = data[scheme] = json.loads(path.read_text())
        printed = capsys.readouterr().out
        assert ("paper's scheme" if scheme == "paper" else "symplectic_euler scheme") in printed

        assert {"command", "date", "host", "cpu_count", "wall_s", "parameters", "collision", "bed"} <= set(d)
        assert f"--scheme {scheme}" in d["command"]
        p = d["parameters"]
        assert p["scheme"] == scheme and p["drift_weight"] == DRIFT_WEIGHT[scheme]
        assert p["factors"] == [10, 20] and p["L"] == 6.0 and p["realisations"] == 2 and p["cycles"] == 1
        # the collision table used this scheme's drift weight
        assert d["collision"] == stability.collision_table([1e3], [10, 20], p["gamma"], p["polydispersity"],
                                                           drift_weight=DRIFT_WEIGHT[scheme])
        assert [r["factor"] for r in d["collision"]] == [10, 20]
        assert len(d["bed"]) == 2
        for r in d["bed"]:
            assert (r["k"], r["phi"], r["A0"]) == (1e3, 0.5, 0.0)
            assert r["scheme"] == scheme  # what the engine's config said, not what was asked
            assert r["status"] in ("ok", "overlap", "nonfinite", "skin", "relax", "error")
            assert r["dt_over_tc"] <= 1.0 / r["factor"] + 1e-12
        ref, run = sorted(d["bed"], key=lambda r: r["factor"], reverse=True)
        assert ref["status"] == "ok" and ref["verdict"] == "reference"
        assert run["status"] == "ok" and run["verdict"] in ("accurate", "inaccurate", "unresolved")
        for q in ("e_k", "t_k"):
            assert math.isfinite(run[q]) and run[q] > 0 and math.isfinite(run[q + "_dev"])

    # the scheme reaches the kernel: same seeds and noise, different drift, different energies
    assert data["paper"]["bed"][0]["t_k"] != data["symplectic_euler"]["bed"][0]["t_k"]


def test_tables_of_a_file_from_before_the_scheme_option():
    # docs/stability.json (the paper scheme's map) was written without a "scheme" entry
    import io
    from pathlib import Path

    data = json.loads((Path(__file__).parents[1] / "docs" / "stability.json").read_text())
    data["parameters"].pop("scheme", None)
    s = io.StringIO()
    stability.print_tables(data, s)
    assert s.getvalue().startswith("Binary collision of the two smallest grains, paper's scheme")


def test_bed_runs_sample_every_chunk():
    # k = 1e4, f = 100: spc = 5080 = 40 x 127 steps with a rebuild every 40; the auto
    # measure.field_every would sample once per cycle (at tray phase 0, v_s = 0), so e_k with
    # A0 > 0 would miss the tray-following motion. The map samples at every rebuild instead.
    from warpgran.engine.neighbors import default_rebuild_every
    from warpgran.measure.observables.base import field_every

    cfg, tc, spc = stability._point_config(1e4, 0.5, 1.5, 100, 10.0, 3, 4, "symplectic_euler")
    S = default_rebuild_every(cfg)
    assert cfg.integrator.scheme == "symplectic_euler" and cfg.run.dt <= tc / 100
    assert cfg.measure.field_every == S and field_every(cfg, S) == S and spc // S > 32
