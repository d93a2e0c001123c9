"""The soak run of issue 6: a long ensemble run, killed once with SIGKILL, resumed, then checked.

    python validation/soak.py --out soak/ [--kill-after 120] [--budget 540] [--set run.cycles=N]

runs ``python -m warpgran.ensemble validation/soak.toml --out soak/soak.h5`` (one rank,
checkpoint every ``--checkpoint-every`` seconds), SIGKILLs it ``--kill-after`` seconds in, and
resumes it with ``--resume``. A run longer than ``--budget`` seconds of wall time (all phases of
this call) is stopped with SIGTERM (it checkpoints the cycle it is in and exits 143; before
commit cca56aa (2026-12-13) it was SIGKILLed, losing the work since its last timed checkpoint) and left
to a later call of the same command, which resumes it
(the run directory ``soak/soak.h5.run/`` is all that is needed). When the result file exists the
final checks run and everything is recorded in ``soak/soak.json``:

* no step or sample lost or repeated across the kills (exact integer checks): the bed-energy
  sample count of every realisation is cycles x steps per cycle / measure.field_every + 1, the
  jump count (cycles - 1) x grains, and the coarse time series' step stamps exact multiples of
  its interval;
* stationary: t_k and e_k - t_k of the first and last halves of the coarse time series agree;
* no drift: the mean one-cycle jump of the grains is zero;
* the soak's <t_k> and <e_k - t_k> agree with an independent short reference run of the same
  config (16 realisations, another seed, 400 cycles after a transient of
  ``--reference-transient`` cycles, 400 by default). The soak's 20-cycle transient is too short
  for a reference: t_k is 0.6 to 0.8 % low in the first ~100 cycles, and two references after 20
  cycles were 0.38 % below the soak (z = 3.06 and 3.10); one after 400 cycles, 0.21 % (z = 2.02),
  docs/reliability.md section 5. The reference's protocol is recorded in soak.json when it
  starts and reused by every later call, so a half-finished reference resumes as it began;
* every number finite;
* and the run was really interrupted: some phase was SIGKILLed after a checkpoint and a later
  resume finished it.

"Agree" is within 4 combined standard errors. Errors across realisations (8 in the soak) have
few degrees of freedom: for a Student t with 7 of them, |t| > 4 happens with probability 0.005
per check, the false-alarm rate of each of these bounds.

The process exits 0 when the checks pass, 1 when one fails, 3 when the run is not finished yet.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.measure import analysis  # noqa: E402
from warpgran.config.loading import load_config  # noqa: E402
from warpgran.ensemble.arguments import OneLineParser  # noqa: E402
from warpgran.ensemble.checkpoint import RunDirectory
from warpgran.ensemble.io import read_observables, read_point_config  # noqa: E402

Z_MAX = 4.0


#: how long a run may take to checkpoint and exit after SIGTERM before it is SIGKILLed [s]; a
#: call can end this much after its --budget in the worst case (a soak cycle takes ~25 ms on a GPU)
STOP_WAIT_S = 30.0


def ensemble(config: str, out: Path, sets: list[str], resume: bool, seconds: float | None, log: Path,
             checkpoint_every: float, kill_at_checkpoint: bool = False, graceful: bool = False) -> tuple[str, float]:
    """Run the ensemble CLI and end it after ``seconds`` (or, with ``kill_at_checkpoint``, as soon
    as its first checkpoint exists): by SIGKILL of its process group (a crash: the work since the
    last checkpoint is lost) or, with ``graceful``, by SIGTERM (a stop: the ensemble checkpoints
    at the end of its cycle and exits 143), SIGKILL only if it has not exited ``STOP_WAIT_S``
    later. Returns (outcome: finished | killed | stopped | failed (exit N), wall)."""
    cmd = [sys.executable, "-m", "warpgran.ensemble", config, "--out", str(out), "--no-figure",
           "--checkpoint-every", str(checkpoint_every), "--progress-every", "60"]
    cmd += [a for s in sets for a in ("--set", s)]
    if resume:
        cmd.append("--resume")
    env = dict(os.environ, WARPGRAN_NO_MPI="1", PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    t0 = time.monotonic()
    with open(log, "a") as f:
        shown = ["python"] + cmd[1:]  # the log names no interpreter path of this machine
        f.write(f"\n# {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(shown)}\n")
        f.flush()
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            if kill_at_checkpoint:
                while proc.poll() is None and cycles_done(out) is None:
                    if seconds is not None and time.monotonic() - t0 > seconds:
                        raise subprocess.TimeoutExpired(cmd, seconds)
                    time.sleep(0.05)
                if proc.poll() is None:
                    raise subprocess.TimeoutExpired(cmd, 0)
            rc = proc.wait(timeout=seconds)
        except subprocess.TimeoutExpired:
            if graceful:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    rc = proc.wait(timeout=STOP_WAIT_S)
                    # 143: checkpointed and stopped; 0: it was finishing anyway; -15: the signal came
                    # before the ensemble's handlers were installed (start-up), so it died like a SIGKILL
                    outcome = {128 + signal.SIGTERM: "stopped", 0: "finished", -signal.SIGTERM: "killed"}
                    return outcome.get(rc, f"failed (exit {rc})"), time.monotonic() - t0
                except subprocess.TimeoutExpired:
                    pass
            os.killpg(proc.pid, signal.SIGKILL)  # no clean-up of any kind: a crash, not a stop
            proc.wait()
            return "killed", time.monotonic() - t0
    return ("finished" if rc == 0 else f"failed (exit {rc})"), time.monotonic() - t0


def cycles_done(out: Path) -> int | None:
    """Cycles done by the soak's one task at its last checkpoint, None before the first."""
    return RunDirectory(out).checkpoint_cycles(0)


def z(a, ea, b, eb) -> float:
    return abs(a - b) / math.hypot(ea, eb)


def halves(series: np.ndarray, measured: np.ndarray, column) -> tuple[float, float, float, float]:
    """Mean and standard error of a series quantity over the first and the last half of the run.

    The coarse series has about 64 instantaneous samples per realisation, a run length / 64 apart
    (1.5e3 cycles in the soak), far beyond any correlation time of the bed: they are independent.
    """
    half = measured.sum(axis=1).min() // 2
    vals = [np.stack([column(s[m])[:half] for s, m in zip(series, measured)]),
            np.stack([column(s[m])[-half:] for s, m in zip(series, measured)])]
    return tuple(x for v in vals for x in (float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size))))


def checks(out: Path, ref: Path) -> dict:
    """The final checks of a finished soak ``out`` against its reference ``ref``; each run's
    config is read back from its own result file, so the checks of an old run stay its own."""
    from warpgran.engine.neighbors import rebuild_interval
    from warpgran.measure.observables.base import bed_series_every, field_every
    from warpgran.engine.scene import build_scene

    cfg, cfg_ref = load_config(read_point_config(out, 0)), load_config(read_point_config(ref, 0))
    obs, obs_ref = read_observables(out, 0), read_observables(ref, 0)
    spc, T0 = cfg.steps_per_cycle, cfg.run.transient_cycles
    every = field_every(cfg, rebuild_interval(cfg))
    scene = build_scene(cfg, 0)
    grains = scene.n - scene.n_incl
    series = obs["bed_energy_series"]  # (R, points, (step, e_k, t_k)), transient included
    stamps = series[:, :, 0]
    series_every = bed_series_every(cfg, every)  # from the config, not from the data
    # step 0 is never a chunk end, so point 0 of the series is never written
    measured = (stamps >= T0 * spc) & (stamps > 0)
    bed, bed_ref = analysis.bed_energy_stats(obs["bed_energies"]), analysis.bed_energy_stats(obs_ref["bed_energies"])
    jumps = analysis.jump_statistics(obs["jump_moments"], groups=obs["jump_moments"].shape[0])
    r = {
        "realisations": cfg.run.realisations, "cycles": cfg.run.cycles, "steps_per_cycle": spc,
        "steps": (T0 + cfg.run.cycles) * spc,
        # BedEnergies samples the chunk ends start, start + every, ..., end: cycles spc / every + 1,
        # less the one at step 0 (never a chunk end) without a transient
        "bed_samples_per_realisation": obs["bed_energies"][:, 0].tolist(),
        "bed_samples_expected": cfg.run.cycles * spc // every + (1 if T0 > 0 else 0),
        # Jumps: run.cycles - 1 one-cycle jumps per grain (its docstring)
        "jump_counts": obs["jump_moments"][:, 0].tolist(),
        "jump_counts_expected": (cfg.run.cycles - 1) * grains,
        # the series' step stamps: exact multiples of its interval, the same in every realisation
        "series_stamps_exact": bool(np.all(stamps[:, 1:] == np.arange(1, stamps.shape[1]) * series_every)),
        "last_series_step": int(stamps.max()),
        "soak": bed, "reference": bed_ref,
        "reference_config": {"realisations": cfg_ref.run.realisations, "cycles": cfg_ref.run.cycles,
                             "transient_cycles": cfg_ref.run.transient_cycles, "seed": cfg_ref.run.seed},
        "jumps": jumps,
    }
    r["z_reference_e_k_minus_t_k"] = z(bed["e_k_minus_t_k"], bed["e_k_minus_t_k_err"],
                                       bed_ref["e_k_minus_t_k"], bed_ref["e_k_minus_t_k_err"])
    r["z_reference_t_k"] = z(bed["t_k"], bed["t_k_err"], bed_ref["t_k"], bed_ref["t_k_err"])
    r["z_mean_jump_x"] = abs(jumps["mean_x"]) / jumps["mean_x_err"]
    r["z_mean_jump_y"] = abs(jumps["mean_y"]) / jumps["mean_y_err"]
    for name, col in (("t_k", lambda s: s[:, 2]), ("e_k_minus_t_k", lambda s: s[:, 1] - s[:, 2])):
        a, ea, b, eb = halves(series, measured, col)
        r[f"{name}_first_half"], r[f"{name}_last_half"] = [a, ea], [b, eb]
        r[f"z_halves_{name}"] = z(a, ea, b, eb)
    r["finite"] = bool(all(np.all(np.isfinite(v)) for v in obs.values()))
    r["passed"] = {
        "no_step_or_sample_lost": bool(all(c == r["bed_samples_expected"] for c in r["bed_samples_per_realisation"])
                                       and all(c == r["jump_counts_expected"] for c in r["jump_counts"])
                                       and r["series_stamps_exact"]),
        "stationary": bool(r["z_halves_t_k"] < Z_MAX and r["z_halves_e_k_minus_t_k"] < Z_MAX),
        "no_drift": bool(r["z_mean_jump_x"] < Z_MAX and r["z_mean_jump_y"] < Z_MAX),
        "agrees_with_short_reference": bool(r["z_reference_t_k"] < Z_MAX and r["z_reference_e_k_minus_t_k"] < Z_MAX),
        "finite": r["finite"],
    }
    return r


def main(argv=None) -> int:
    ap = OneLineParser(prog="soak.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="directory of the run, its log and soak.json")
    # relative to the working directory, like --out (so records name no machine path)
    ap.add_argument("--config", default=os.path.relpath(ROOT / "validation" / "soak.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--kill-after", type=float, default=120.0, help="SIGKILL the first run after this [s]")
    ap.add_argument("--budget", type=float, default=540.0, help="wall time of this call [s]")
    ap.add_argument("--kill-at-checkpoint", action="store_true",
                    help="kill the first run as soon as it has written a checkpoint (tests)")
    ap.add_argument("--checkpoint-every", type=float, default=60.0)
    ap.add_argument("--reference-cycles", type=int, default=400)
    ap.add_argument("--reference-realisations", type=int, default=16)
    ap.add_argument("--reference-transient", type=int, default=400,
                    help="transient cycles of the reference run (the bed's t_k relaxes over hundreds)")
    args = ap.parse_args(argv)
    if args.reference_transient < 0:
        ap.error(f"--reference-transient: {args.reference_transient} is negative; allowed: an integer >= 0")
    args.out.mkdir(parents=True, exist_ok=True)
    out, log, rec_path = args.out / "soak.h5", args.out / "soak.log", args.out / "soak.json"
    rec = json.loads(rec_path.read_text()) if rec_path.exists() else {"config": args.config, "set": args.set,
                                                                     "phases": []}
    t_start = time.monotonic()

    def left() -> float:
        return args.budget - (time.monotonic() - t_start)

    def phase(resume: bool, seconds: float, at_checkpoint: bool = False):
        # the first run is SIGKILLed (the crash the soak must survive); a resume that reaches the
        # budget is stopped with SIGTERM, so it checkpoints its last cycle (less work lost per call)
        outcome, wall = ensemble(args.config, out, args.set, resume, seconds, log, args.checkpoint_every,
                                 at_checkpoint, graceful=resume)
        rec["phases"].append({"resume": resume, "set": args.set, "outcome": outcome, "wall_s": round(wall, 1),
                              "cycles_done_after": cycles_done(out), "date": time.strftime("%Y-%m-%d %H:%M:%S")})
        rec_path.write_text(json.dumps(rec, indent=1))
        print(f"soak: {'resume' if resume else 'start'} -> {outcome} after {wall:.0f} s, "
              f"checkpoint at cycle {cycles_done(out)}", flush=True)
        return outcome

    if not out.exists():
        if not RunDirectory(out).exists():
            if phase(False, min(args.kill_after, left()), args.kill_at_checkpoint) != "killed" and not out.exists():
                return 1
        while not out.exists() and left() > 30:
            outcome = phase(True, left())
            if outcome.startswith("failed"):
                return 1
        if not out.exists():
            print("soak: not finished within --budget; rerun the same command to resume", flush=True)
            return 3
    ref = args.out / "reference.h5"
    ref_sets = [f"run.cycles={args.reference_cycles}", f"run.realisations={args.reference_realisations}",
                f"run.transient_cycles={args.reference_transient}", "run.seed=7"]
    if not ref.exists():
        # a reference already begun resumes with the protocol it began with, whatever the arguments
        if rec.get("reference_set", ref_sets) != ref_sets:
            print(f"soak: the reference run began as {rec['reference_set']}; continuing it so "
                  f"(not {ref_sets})", flush=True)
        ref_sets = rec.setdefault("reference_set", ref_sets)
        # resumable (a call's budget may end inside it) and bounded by what is left of the budget
        outcome, wall = ensemble(args.config, ref, args.set + ref_sets, True, max(left(), 30.0), log,
                                 args.checkpoint_every)
        rec["reference_wall_s"] = round(rec.get("reference_wall_s", 0.0) + wall, 1)
        rec_path.write_text(json.dumps(rec, indent=1))
        if outcome == "killed":
            print("soak: the reference run did not finish within --budget; rerun the same command to resume",
                  flush=True)
            return 3
        if outcome != "finished":
            print(f"soak: the reference run {outcome}; see {log}", flush=True)
            return 1
    rec["checks"] = checks(out, ref)
    # the point of the soak: at least one SIGKILL after a checkpoint, then a resume that finished
    killed = [i for i, p in enumerate(rec["phases"]) if p["outcome"] == "killed" and p["cycles_done_after"]]
    rec["checks"]["passed"]["killed_after_a_checkpoint_and_resumed"] = bool(
        killed and any(p["resume"] and p["outcome"] == "finished" for p in rec["phases"][killed[0] + 1:]))
    rec["wall_s_total"] = round(sum(p["wall_s"] for p in rec["phases"]), 1)
    rec_path.write_text(json.dumps(rec, indent=1))
    print(json.dumps(rec["checks"], indent=1))
    ok = all(rec["checks"]["passed"].values())
    print("soak: checks", "passed" if ok else "FAILED", rec["checks"]["passed"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
