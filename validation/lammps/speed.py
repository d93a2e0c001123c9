"""CPU speed, per core: warpgran's CPU backend against LAMMPS on the identical model.

Both codes run the same bed (docs/model.md defaults: phi = 0.75, L = 32, about 975 grains, A0 = 1.5,
dt = 2e-4, contact k = 2.5e4, gamma = 33, tray drag gamma_s sigma^2, anisotropic noise), one
core each, side by side in this one process, the rows interleaved over ``--repeats`` rounds so
that drifts of the machine hit both alike:

* LAMMPS, serial: ``pair_style granular`` (hooke, damping velocity, limit_damping, no
  tangential force), drag and noise through ``fix addforce`` with atom-style variables,
  ``fix nve/sphere`` + ``fix enforce2d``, neighbour skin 0.3 checked every step (see
  ``crosscheck.LammpsModel``). Started from warpgran's relaxed packing of realisation 0.
  LAMMPS's own timing breakdown (Pair / Neigh / Modify = fix addforce + integration ...)
  is read from its log.
* warpgran on ``cpu`` (Warp's CPU kernels run on one thread), R = 1, 4, 16 realisations per
  batch, float32 (the default) and float64; the initial relaxation and a warm-up are not timed.

Throughput is particle-steps per second (particles x steps / wall seconds). Run::

    OMP_NUM_THREADS=1 PYTHONPATH=. python validation/lammps/speed.py \\
        --json validation/lammps/results/speed.json

``--profile`` also runs cProfile over a warpgran R = 1 run and times Warp's per-launch overhead
with an empty kernel, to say where warpgran's CPU time goes.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import crosscheck as cc  # noqa: E402


def lammps_timed(cfg, x, diameter, mass, steps, warmup=500, seed=4321):
    """Seconds for ``steps`` LAMMPS steps after ``warmup``, and LAMMPS's timing breakdown."""
    mdl = cc.LammpsModel(x, diameter, mass, cfg.box.L, k=cfg.contact.k, gamma=cfg.contact.gamma,
                         dt=cfg.run.dt, gamma_s=cfg.substrate.gamma_s, A0=cfg.drive.A0,
                         Lambda_x=cfg.noise.Lambda_x, Lambda_y=cfg.noise.Lambda_y, seed=seed,
                         skin=cfg.neighbors.skin)
    try:
        mdl.run(warmup)
        with tempfile.TemporaryDirectory() as tmp:
            log = os.path.join(tmp, "log.lammps")
            mdl.lmp.command(f"log {log}")
            t0 = time.perf_counter()
            mdl.lmp.command(f"run {int(steps)} pre no post yes")
            sec = time.perf_counter() - t0
            mdl.lmp.command("log none")
            breakdown = _parse_breakdown(Path(log).read_text())
        return sec, breakdown
    finally:
        mdl.close()


def _parse_breakdown(text):
    """{section: percent of the run} from LAMMPS's 'MPI task timing breakdown' table."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"^(Pair|Bond|Neigh|Comm|Output|Modify|Other)\s*\|.*\|\s*([0-9.]+)\s*$", line)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def warpgran_sim(cfg, R):
    from warpgran.engine import simulation

    return simulation.Simulation(cfg.replace([f"run.realisations={R}"]), device="cpu")


def warpgran_timed(sim, steps):
    """Seconds for ``steps`` steps (a whole number of chunks) after a two-chunk warm-up."""
    S = sim.rebuild_every
    steps = max(S, (steps // S) * S)
    sim.run(steps=2 * S)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    wp.synchronize_device(sim.device)
    return time.perf_counter() - t0, steps


@wp.kernel
def _empty(a0: wp.array(dtype=float), a1: wp.array(dtype=float), a2: wp.array(dtype=float),
           a3: wp.array(dtype=float), a4: wp.array(dtype=float), a5: wp.array(dtype=float),
           a6: wp.array(dtype=float), a7: wp.array(dtype=float), a8: wp.array(dtype=float),
           a9: wp.array(dtype=float)):
    pass


def launch_overhead(n=20000):
    """Seconds per wp.launch of an empty one-thread kernel with ten array arguments on the CPU."""
    empty = _empty
    arrs = [wp.zeros(1, dtype=float, device="cpu") for _ in range(10)]
    wp.launch(empty, dim=1, inputs=arrs, device="cpu")
    t0 = time.perf_counter()
    for _ in range(n):
        wp.launch(empty, dim=1, inputs=arrs, device="cpu")
    return (time.perf_counter() - t0) / n


def profile_warpgran(sim, steps, top=14):
    """cProfile of a warpgran run: the top functions by own time, as text."""
    pr = cProfile.Profile()
    pr.enable()
    sim.run(steps=steps)
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    return s.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--L", type=float, default=32.0)
    ap.add_argument("--phi", type=float, default=0.75)
    ap.add_argument("--dt", type=float, default=2e-4)
    ap.add_argument("--batches", default="1,4,16")
    ap.add_argument("--precision", default="float32,float64")
    ap.add_argument("--lammps-steps", type=int, default=10000)
    ap.add_argument("--budget", type=float, default=1.5e7,
                    help="warpgran particle-steps per timed row (steps = budget / particles)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    cfg = cc.bed_config(L=args.L, dt=args.dt, phi=args.phi, extra=["run.transient_cycles=0", "run.cycles=1000"])
    N = cfg.n_grains
    _, x, diam, mass = cc.relaxed_states(cfg.replace(["run.precision=float64"]), [0])
    lver = cc.new_lammps()
    lammps_version = lver.version()
    lver.close()
    header = (f"# CPU per core: warpgran (warp {wp.config.version}, {cc.git_state()}) vs LAMMPS {lammps_version} serial; "
              f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; {time.strftime('%Y-%m-%d')}\n"
              f"# bed phi = {args.phi}, L = {args.L}, N = {N}, dt = {args.dt}, drag + noise + tray; "
              f"{args.repeats} interleaved rounds (median, min-max)")
    print(header, flush=True)
    sims = {}
    for prec in args.precision.split(","):
        for R in [int(b) for b in args.batches.split(",")]:
            sims[(prec, R)] = warpgran_sim(cfg.replace([f"run.precision={prec}"]), R)
    times = {"lammps": []}
    breakdown = None
    for key in sims:
        times[key] = []
    for rnd in range(args.repeats):
        sec, breakdown = lammps_timed(cfg, x[0], diam[0], mass[0], args.lammps_steps)
        times["lammps"].append(N * args.lammps_steps / sec)
        for key, sim in sims.items():
            steps = int(args.budget / (sim.R * sim.n))
            sec, steps = warpgran_timed(sim, steps)
            times[key].append(sim.R * sim.n * steps / sec)
        print(f"#   round {rnd + 1}: LAMMPS {times['lammps'][-1]:.3g}, "
              + ", ".join(f"{p} R={R} {times[(p, R)][-1]:.3g}" for p, R in sims), flush=True)
    ref = float(np.median(times["lammps"]))
    rows = [dict(code="LAMMPS", precision="float64", R=1, particles=N, pstep_per_s=ref,
                 min=min(times["lammps"]), max=max(times["lammps"]), ratio_to_lammps=1.0)]
    for (prec, R), ts in ((k, v) for k, v in times.items() if k != "lammps"):
        med = float(np.median(ts))
        rows.append(dict(code="warpgran", precision=prec, R=R, particles=R * N, pstep_per_s=med,
                         min=min(ts), max=max(ts), ratio_to_lammps=med / ref))
    print(f"# {'code':9s} {'prec':8s} {'R':>3s} {'particles':>9s} {'pstep/s':>10s} {'(min':>9s} {'max)':>9s} {'/LAMMPS':>8s}")
    for r in rows:
        print(f"  {r['code']:9s} {r['precision']:8s} {r['R']:3d} {r['particles']:9d} {r['pstep_per_s']:10.3g} "
              f"{r['min']:9.3g} {r['max']:9.3g} {r['ratio_to_lammps']:8.3f}")
    print(f"# LAMMPS timing breakdown (% of its run): {breakdown}")
    out = dict(header=header, date=time.strftime("%Y-%m-%d"), lammps_version=lammps_version, warp=wp.config.version,
               warpgran_git=cc.git_state(), N=N, L=args.L, phi=args.phi, dt=args.dt, argv=sys.argv,
               lammps_breakdown_percent=breakdown, rows=rows,
               rebuild_every=sims[next(iter(sims))].rebuild_every)
    if args.profile:
        ov = launch_overhead()
        sim = sims[(args.precision.split(",")[0], 1)]
        S = sim.rebuild_every
        steps = 100 * S
        t0 = time.perf_counter()
        sim.run(steps=steps)
        per_step = (time.perf_counter() - t0) / steps
        prof = profile_warpgran(sim, steps)
        print(f"# warp CPU launch overhead (empty kernel, 10 array args): {1e6 * ov:.1f} us per launch")
        print(f"# warpgran R=1 wall per step: {1e6 * per_step:.1f} us (rebuild every {S} steps)")
        print(prof)
        out.update(launch_overhead_us=1e6 * ov, warpgran_R1_us_per_step=1e6 * per_step, profile=prof)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
