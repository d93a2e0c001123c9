"""Run time against error: which integrator and time step buy accuracy cheapest.

    python -m warpgran.pareto --device cuda:0 --realisations 256 --json pareto.json --plot pareto.png

For each integrator variant (scheme x tray_time), time step (t_c/12 to t_c/100) and precision,
one batch of fixed-pair realisations (d = 0, alpha = 0, the paper's phi = 0.75, A0 = 1.5, L = 32)
and one of free pairs are run through the same protocol, and three observables are measured with
standard errors across realisations: the grains' relative kinetic energy <t_k> and the radial
force at contact F_r (fixed pair), and the free pair's density at contact P(d = 0) (see
:func:`warpgran.analysis.contact_density`; the pairs start at contact, d_min = d_max = 0, and the landscape is
sampled at every tray phase alike, ``measure.landscape_every``, so over a short run P(d = 0) is
the density at contact of pairs that started there, the same quantity for every row).
The reference is the paper's scheme in float64 at dt = 1/16000 (t_c/195), with its own error
bar. For each row the table gives the bias against the reference (with its combined error), the
wall time, and the wall time of the measured cycles (the transient, which compiles and captures, is not
timed), and the wall time needed to reach a statistical error equal to 1% of the reference
value, ``T_1% = wall * (se / (0.01 |ref|))^2`` (errors fall as 1/sqrt(time)). A row is on the
Pareto front if no other row has both a smaller bias bound |bias| + 2 se and a smaller T_1%.

Speed numbers are only meaningful on the device they were measured on: report the card.
"""

from __future__ import annotations

import json
import math
import sys
import time

import warp as wp

import numpy as np

from ..measure.schema import PAIR_COLUMNS, BED_COLUMNS
from ..measure.analysis.landscape import contact_density
from ..config.loading import load_config
from ..engine.neighbors import rebuild_interval
from ..measure.observables.measurement import Measurement
from ..engine.options import resolve_device
from ..ensemble.arguments import quiet_warp

REFERENCE = ("paper", "start", 6.25e-5, "float64")
DTS = (1e-3, 5e-4, 2.5e-4, 2e-4, 1.25e-4)
OBSERVABLES = ("t_k", "F_r", "P0")
#: free-pair landscape samples per tray cycle for P(d = 0) (every 0.04 tau)
LANDSCAPE_PER_CYCLE = 25


def _timed_run(cfg, realisations: int, device: str, transient: int):
    m = Measurement(cfg, range(realisations), device=device)
    m.advance(transient)  # compiles, captures and settles: not timed
    wp.synchronize_device(m.sim.device)
    t0 = time.perf_counter()
    m.advance()
    wp.synchronize_device(m.sim.device)
    return m, time.perf_counter() - t0


def _mean_se(values: np.ndarray) -> tuple[float, float]:
    return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))


def measure(device: str, scheme: str, tray_time: str, dt: float, precision: str, realisations: int,
            L: float, cycles: int, transient: int, engine: str = "auto") -> dict:
    """One row: mean and standard error across realisations of t_k, F_r and P(d = 0), and wall times.

    ``wall_s`` is the fixed pair's (t_k, F_r), ``wall_free_s`` the free pair's (P0).
    """
    common = [f"box.L={L}", f"integrator.scheme={scheme}", f"integrator.tray_time={tray_time}", f"run.dt={dt}",
              f"run.precision={precision}", f"run.realisations={realisations}", f"run.cycles={cycles}",
              f"run.transient_cycles={transient}", f"run.engine={engine}", "measure.profiles=off", "measure.jumps=off"]
    cfg = load_config(None, ["inclusions.mode=fixed", "inclusions.d=0.0", "inclusions.alpha=0.0"] + common)
    m, wall = _timed_run(cfg, realisations, device, transient)
    r = m.results()
    pf = r["pair_forces"]
    fr = pf[:, PAIR_COLUMNS.index("F_r")] / pf[:, PAIR_COLUMNS.index("count")]
    be = r["bed_energies"]
    tk = be[:, BED_COLUMNS.index("t_k")] / be[:, BED_COLUMNS.index("count")]
    free = load_config(None, ["inclusions.mode=free", "inclusions.d_min=0.0", "inclusions.d_max=0.0"] + common)
    # P0 sampled at the same times (in tau) for every row: LANDSCAPE_PER_CYCLE times a cycle, at
    # chunk ends, so the rebuild interval becomes a divisor of that period where it is not one
    # (that moves the relaxed start, which Simulation.relax counts in rebuild intervals, not the
    # dynamics from it: index-ordered lists)
    every = free.steps_per_cycle // LANDSCAPE_PER_CYCLE
    S = rebuild_interval(free)
    over = [f"measure.landscape_every={every}"]
    if every % S:
        over.append(f"neighbors.rebuild_every={max(k for k in range(1, S + 1) if every % k == 0)}")
    free = free.replace(over)
    mf, wall_free = _timed_run(free, realisations, device, transient)
    p0 = contact_density(mf.results()["pair_polar"], L, free.inclusions.diameter)
    row = {"scheme": scheme, "tray_time": tray_time, "dt": dt, "dt_over_tc": dt / cfg.contact_time_min,
           "precision": precision, "realisations": len(fr), "wall_s": wall, "wall_free_s": wall_free,
           "particle_steps": len(fr) * m.sim.n * cycles * cfg.steps_per_cycle, "landscape_every": every}
    for key, values in (("t_k", tk), ("F_r", fr), ("P0", p0)):
        row[key], row[f"{key}_se"] = _mean_se(values)
    return row


def pareto_front(rows: list[dict], key: str) -> list[int]:
    """Indices of rows not dominated in (bias bound, T_1% of key).

    The bias bound is ``|bias| + 2 se(bias)``, a 95% upper bound on the systematic error: a row
    whose bias is merely unresolved does not count as accurate.
    """
    pts = [(abs(r[f"{key}_bias"]) + 2 * r[f"{key}_bias_se"], r[f"{key}_T1"]) for r in rows]
    return [i for i, (b, t) in enumerate(pts)
            if not any((b2 <= b and t2 <= t) and (b2 < b or t2 < t) for b2, t2 in pts)]


def _parse(argv, prog: str):
    from ..ensemble.arguments import add_list, parser

    ap = parser(prog, __doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto",
                    help="warp device: auto (cuda:0 if there is one, else cpu), cpu, cuda:N")
    ap.add_argument("--realisations", type=int, default=256, help="realisations per row (errors across them)")
    ap.add_argument("--L", type=float, default=32.0, help="box side [sigma_g]")
    ap.add_argument("--cycles", type=int, default=2, help="timed tray cycles per row")
    ap.add_argument("--transient", type=int, default=1, help="untimed cycles first (at least 1)")
    ap.add_argument("--engine", default="auto", choices=("auto", "hashgrid", "onchip"),
                    help="run.engine, the step path of every row")
    add_list(ap, "--schemes", str, ("paper", "trapezoid", "symplectic_euler"), "integrator.scheme values")
    add_list(ap, "--tray-times", str, ("start", "midpoint"), "integrator.tray_time values")
    add_list(ap, "--dts", float, DTS, "time steps run.dt [tau]")
    add_list(ap, "--precisions", str, ("float32", "float64"), "kernel precisions")
    ap.add_argument("--json", default=None, help="also write the rows as JSON here")
    ap.add_argument("--plot", default=None, help="also draw the fronts to this PNG")
    ap.add_argument("--verbose", action="store_true", help="Warp's start-up and module messages (stdout)")
    a = ap.parse_args(argv)
    if a.transient < 1:
        ap.error("--transient must be at least 1 (it compiles and captures outside the timing)")
    if a.realisations < 2:
        ap.error("--realisations must be at least 2 (the errors are standard errors across realisations)")
    for d in a.dts:
        spc = round(1.0 / d)
        if abs(spc * d - 1.0) > 1e-9 or spc % LANDSCAPE_PER_CYCLE:
            ap.error(f"--dts: dt = {d} must give a whole number of steps per cycle divisible by "
                     f"{LANDSCAPE_PER_CYCLE} (P(d = 0) is sampled {LANDSCAPE_PER_CYCLE} times a cycle)")
    from ..ensemble.output_files import OutputPathError
    from ..ensemble.paths import check_output

    try:  # before the reference run: a record must not be lost at the end
        if a.json is not None:
            check_output(a.json, "pareto", option="--json")
        if a.plot is not None:
            check_output(a.plot, "png", option="--plot", record=(a.json, "pareto") if a.json else None)
    except OutputPathError as e:
        ap.error(str(e))
    return a


def against_reference(r: dict, ref: dict) -> dict:
    """Row ``r`` with each observable's bias against ``ref``, its standard error (both runs'
    errors in quadrature) and T1, the wall time to a 1 % statistical error,
    ``T1 = wall (se / (0.01 |ref|))^2`` [s] (the error falls as 1 / sqrt(time))."""
    for key in OBSERVABLES:
        wall = r["wall_free_s"] if key == "P0" else r["wall_s"]
        r[f"{key}_bias"] = r[key] - ref[key]
        r[f"{key}_bias_se"] = math.hypot(r[f"{key}_se"], ref[f"{key}_se"])
        r[f"{key}_T1"] = wall * (r[f"{key}_se"] / (0.01 * abs(ref[key]))) ** 2
    return r


def _draw(path, rows: list[dict], ref: dict, schemes, device_name: str, realisations: int):
    """The fronts (one panel per observable: |bias| / reference against T1 [s], log-log) to the
    PNG ``path``; returns the matplotlib Figure."""
    from matplotlib.figure import Figure

    from .figures import label_log_axes

    fig = Figure(figsize=(15, 4.4), layout="constrained")
    names = {"t_k": "$t_k$", "F_r": "$F_r$", "P0": "$P(d = 0)$"}
    for ax, key in zip(fig.subplots(1, 3), OBSERVABLES):
        for scheme, mk in zip(schemes, "osd^v"):
            sel = [r for r in rows if r["scheme"] == scheme and r["precision"] == "float32"
                   and r["tray_time"] == "midpoint"] or [r for r in rows if r["scheme"] == scheme]
            ax.errorbar([r[f"{key}_T1"] for r in sel], [abs(r[f"{key}_bias"]) / abs(ref[key]) for r in sel],
                        yerr=[r[f"{key}_bias_se"] / abs(ref[key]) for r in sel], marker=mk, ls="-",
                        label=scheme)
        ax.set_xscale("log")
        ax.set_yscale("log")
        label_log_axes(ax)  # decades; minor ticks labelled too on an axis spanning less than a decade
        ax.set_xlabel("wall time to a 1% statistical error [s]")
        ax.set_ylabel(f"|bias| of {names.get(key, key)} / reference")
        ax.legend(fontsize=8)
    fig.suptitle(f"run time against error on {device_name}")
    fig.supxlabel(f"error bars: standard error of the bias across {realisations} realisations "
                  f"(run and reference combined)", fontsize=8, color="0.3")
    from .. import __version__
    from ..ensemble.output_files import atomic_path

    with atomic_path(path) as tmp:  # the Software tag marks it as this command's (warpgran.ensemble.paths)
        fig.savefig(tmp, dpi=120, format="png", metadata={"Software": f"warpgran {__version__}"})
    return fig


def main(argv=None, prog: str = "python -m warpgran.tools.pareto") -> int:
    """Print (and with ``--json``/``--plot`` write) the run-time-against-error table; returns the exit code."""
    a = _parse(argv, prog)
    quiet_warp(a.verbose)
    device = resolve_device(a.device)
    name = wp.get_device(device).name
    common = dict(device=device, realisations=a.realisations, L=a.L, cycles=a.cycles, transient=a.transient,
                  engine=a.engine)
    print(f"# warpgran.pareto on {device} ({name}), {time.strftime('%Y-%m-%d')}, R = {a.realisations}, "
          f"L = {a.L}, {a.transient} + {a.cycles} cycles, engine {a.engine}, fixed pair d = 0, alpha = 0, "
          f"phi = 0.75, A0 = 1.5", flush=True)
    ref = measure(scheme=REFERENCE[0], tray_time=REFERENCE[1], dt=REFERENCE[2], precision=REFERENCE[3], **common)
    print(f"# reference {REFERENCE}: t_k = {ref['t_k']:.4f} +- {ref['t_k_se']:.4f}, "
          f"F_r = {ref['F_r']:.3f} +- {ref['F_r_se']:.3f}, P(d=0) = {ref['P0']:.4f} +- {ref['P0_se']:.4f}, "
          f"wall {ref['wall_s']:.1f} + {ref['wall_free_s']:.1f} s", flush=True)
    rows = []
    print(f"# {'scheme':16s} {'tray':8s} {'dt':>9s} {'t_c/dt':>6s} {'prec':8s} {'wall_s':>7s} "
          f"{'t_k bias':>16s} {'T1%(t_k)':>9s} {'F_r bias':>16s} {'T1%(F_r)':>9s} {'P0 bias':>16s} {'T1%(P0)':>9s}")
    grid = [(sc, tr, pr, dt) for sc in a.schemes for tr in a.tray_times for pr in a.precisions for dt in a.dts]
    for scheme, tray, prec, dt in grid:
        r = against_reference(measure(scheme=scheme, tray_time=tray, dt=dt, precision=prec, **common), ref)
        rows.append(r)
        print(f"  {scheme:16s} {tray:8s} {dt:9.3g} {1 / r['dt_over_tc']:6.0f} {prec:8s} {r['wall_s']:7.2f} "
              f"{r['t_k_bias']:+8.4f}+-{r['t_k_bias_se']:.4f} {r['t_k_T1']:9.3g} "
              f"{r['F_r_bias']:+8.2f}+-{r['F_r_bias_se']:.2f} {r['F_r_T1']:9.3g} "
              f"{r['P0_bias']:+8.4f}+-{r['P0_bias_se']:.4f} {r['P0_T1']:9.3g}", flush=True)
    for key in OBSERVABLES:
        front = pareto_front(rows, key)
        print(f"# Pareto front for {key}: " + "; ".join(
            f"{rows[i]['scheme']}/{rows[i]['tray_time']}/{rows[i]['precision']} dt={rows[i]['dt']:.3g}" for i in front))
    if a.json:
        from ..ensemble.paths import write_text

        write_text(a.json, json.dumps({
            "creator": "warpgran pareto", "device": device, "device_name": name, "date": time.strftime("%Y-%m-%d"),
            "argv": ["python", "-m", "warpgran.tools.pareto"] + list(sys.argv[1:] if argv is None else argv),
            "reference": ref, "rows": rows}, indent=1))
    if a.plot:
        _draw(a.plot, rows, ref, a.schemes, name, a.realisations)
    return 0


if __name__ == "__main__":
    sys.exit(main())
