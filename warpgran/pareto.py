"""Run time against error: which integrator and time step buy accuracy cheapest.

    python -m warpgran.pareto --device cuda:0 --realisations 256 --json pareto.json --plot pareto.png

For each integrator variant (scheme x tray_time), time step (t_c/12 to t_c/100) and precision,
one batch of fixed-pair realisations (d = 0, alpha = 0, the paper's phi = 0.75, A0 = 1.5, L = 32)
is run through the same protocol, and two observables are measured with standard errors across
realisations: the grains' relative kinetic energy <t_k> and the radial force at contact F_r.
The reference is the paper's scheme in float64 at dt = 1/16000 (t_c/195), with its own error
bar. For each row the table gives the bias against the reference (with its combined error), the
wall time, and the wall time of the measured cycles (the transient, which compiles and captures, is not
timed), and the wall time needed to reach a statistical error equal to 1% of the reference
value, ``T_1% = wall * (se / (0.01 |ref|))^2`` (errors fall as 1/sqrt(time)). A row is on the
Pareto front if no other row has both a smaller bias bound |bias| + 2 se and a smaller T_1%.

Speed numbers are only meaningful on the device they were measured on: report the card.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import warp as wp

from .analysis import PAIR_COLUMNS, BED_COLUMNS
from .config import load_config
from .observables import Measurement
from .simulation import resolve_device

REFERENCE = ("paper", "start", 6.25e-5, "float64")
DTS = (1e-3, 5e-4, 2.5e-4, 2e-4, 1.25e-4)


def measure(device: str, scheme: str, tray_time: str, dt: float, precision: str, realisations: int,
            L: float, cycles: int, transient: int) -> dict:
    """One row: mean and standard error of t_k and F_r across realisations, and the wall time."""
    cfg = load_config(None, [
        "inclusions.mode=fixed", "inclusions.d=0.0", "inclusions.alpha=0.0", f"box.L={L}",
        f"integrator.scheme={scheme}", f"integrator.tray_time={tray_time}", f"run.dt={dt}",
        f"run.precision={precision}", f"run.realisations={realisations}", f"run.cycles={cycles}",
        f"run.transient_cycles={transient}", "measure.profiles=off",
        "measure.jumps=off"])
    m = Measurement(cfg, range(realisations), device=device)
    m.advance(transient)  # compiles, captures and settles: not timed
    wp.synchronize_device(m.sim.device)
    t0 = time.perf_counter()
    m.advance()
    wp.synchronize_device(m.sim.device)
    wall = time.perf_counter() - t0
    r = m.results()
    pf = r["pair_forces"]
    fr = pf[:, PAIR_COLUMNS.index("F_r")] / pf[:, PAIR_COLUMNS.index("count")]
    be = r["bed_energies"]
    tk = be[:, BED_COLUMNS.index("t_k")] / be[:, BED_COLUMNS.index("count")]
    R = len(fr)
    return {"scheme": scheme, "tray_time": tray_time, "dt": dt, "dt_over_tc": dt / cfg.contact_time_min,
            "precision": precision, "realisations": R, "wall_s": wall,
            "particle_steps": R * m.sim.n * cycles * cfg.steps_per_cycle,
            "t_k": float(tk.mean()), "t_k_se": float(tk.std(ddof=1) / math.sqrt(R)),
            "F_r": float(fr.mean()), "F_r_se": float(fr.std(ddof=1) / math.sqrt(R))}


def pareto_front(rows: list[dict], key: str) -> list[int]:
    """Indices of rows not dominated in (bias bound, T_1% of key).

    The bias bound is ``|bias| + 2 se(bias)``, a 95% upper bound on the systematic error: a row
    whose bias is merely unresolved does not count as accurate.
    """
    pts = [(abs(r[f"{key}_bias"]) + 2 * r[f"{key}_bias_se"], r[f"{key}_T1"]) for r in rows]
    return [i for i, (b, t) in enumerate(pts)
            if not any((b2 <= b and t2 <= t) and (b2 < b or t2 < t) for b2, t2 in pts)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m warpgran.pareto", description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--realisations", type=int, default=256)
    ap.add_argument("--L", type=float, default=32.0)
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--transient", type=int, default=1, help="untimed cycles first (at least 1)")
    ap.add_argument("--schemes", default="paper,trapezoid,symplectic_euler")
    ap.add_argument("--tray-times", default="start,midpoint")
    ap.add_argument("--dts", default=",".join(str(d) for d in DTS))
    ap.add_argument("--precisions", default="float32,float64")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None)
    a = ap.parse_args(argv)
    if a.transient < 1:
        ap.error("--transient must be at least 1 (it compiles and captures outside the timing)")
    if a.realisations < 2:
        ap.error("--realisations must be at least 2 (the errors are standard errors across realisations)")
    device = resolve_device(a.device)
    name = wp.get_device(device).name
    common = dict(device=device, realisations=a.realisations, L=a.L, cycles=a.cycles, transient=a.transient)
    print(f"# warpgran.pareto on {device} ({name}), {time.strftime('%Y-%m-%d')}, R = {a.realisations}, "
          f"L = {a.L}, {a.transient} + {a.cycles} cycles, fixed pair d = 0, alpha = 0, phi = 0.75, A0 = 1.5",
          flush=True)
    ref = measure(scheme=REFERENCE[0], tray_time=REFERENCE[1], dt=REFERENCE[2], precision=REFERENCE[3], **common)
    print(f"# reference {REFERENCE}: t_k = {ref['t_k']:.4f} +- {ref['t_k_se']:.4f}, "
          f"F_r = {ref['F_r']:.3f} +- {ref['F_r_se']:.3f}, wall {ref['wall_s']:.1f} s", flush=True)
    rows = []
    print(f"# {'scheme':16s} {'tray':8s} {'dt':>9s} {'t_c/dt':>6s} {'prec':8s} {'wall_s':>7s} "
          f"{'t_k bias':>16s} {'T1%(t_k)':>9s} {'F_r bias':>16s} {'T1%(F_r)':>9s}")
    for scheme in a.schemes.split(","):
        for tray in a.tray_times.split(","):
            for prec in a.precisions.split(","):
                for dt in [float(d) for d in a.dts.split(",")]:
                    r = measure(scheme=scheme, tray_time=tray, dt=dt, precision=prec, **common)
                    for key in ("t_k", "F_r"):
                        r[f"{key}_bias"] = r[key] - ref[key]
                        r[f"{key}_bias_se"] = math.hypot(r[f"{key}_se"], ref[f"{key}_se"])
                        r[f"{key}_T1"] = r["wall_s"] * (r[f"{key}_se"] / (0.01 * abs(ref[key]))) ** 2
                    rows.append(r)
                    print(f"  {scheme:16s} {tray:8s} {dt:9.3g} {1 / r['dt_over_tc']:6.0f} {prec:8s} {r['wall_s']:7.2f} "
                          f"{r['t_k_bias']:+8.4f}+-{r['t_k_bias_se']:.4f} {r['t_k_T1']:9.3g} "
                          f"{r['F_r_bias']:+8.2f}+-{r['F_r_bias_se']:.2f} {r['F_r_T1']:9.3g}", flush=True)
    for key in ("t_k", "F_r"):
        front = pareto_front(rows, key)
        print(f"# Pareto front for {key}: " + "; ".join(
            f"{rows[i]['scheme']}/{rows[i]['tray_time']}/{rows[i]['precision']} dt={rows[i]['dt']:.3g}" for i in front))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"device": device, "device_name": name, "date": time.strftime("%Y-%m-%d"), "argv": ["python", "-m", "warpgran.pareto"] + list(sys.argv[1:] if argv is None else argv),
                       "reference": ref, "rows": rows}, f, indent=1)
    if a.plot:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10, 4))
        for ax, key in zip(fig.subplots(1, 2), ("t_k", "F_r")):
            for scheme, mk in zip(a.schemes.split(","), "osd^v"):
                sel = [r for r in rows if r["scheme"] == scheme and r["precision"] == "float32"
                       and r["tray_time"] == "midpoint"] or [r for r in rows if r["scheme"] == scheme]
                ax.errorbar([r[f"{key}_T1"] for r in sel], [abs(r[f"{key}_bias"]) / abs(ref[key]) for r in sel],
                            yerr=[r[f"{key}_bias_se"] / abs(ref[key]) for r in sel], marker=mk, ls="-",
                            label=scheme)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("wall time to a 1% statistical error [s]")
            ax.set_ylabel(f"|bias| of {key} / reference")
            ax.legend()
        fig.suptitle(f"run time against error on {name}")
        fig.savefig(a.plot, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
