"""Throughput benchmarks: particle-steps per second against batch size, scene and precision.

    python -m warpgran.bench --device cuda:0 --batches 1,16,128,1024,4096 --json bench.json

prints one table row per (scene, phi, precision, realisations) with the wall time per step and
the particle-steps per second, all measured in the same process, one after another. Variants
(rebuild interval, accumulators on/off, noise on/off, tray on/off) are rows of their own so that ratios are
side by side. Speed is only ever measured here, never in unit tests.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass

import warp as wp

from ..config.sections import ConfigError
from ..config.loading import load_config
from ..measure.observables.measurement import Measurement
from ..engine import options
from ..engine.faults import SimulationError
from ..engine.simulation import Simulation
from ..engine.options import resolve_device
from ..ensemble.arguments import quiet_warp


SCENES = {
    "bed": ["inclusions.mode=none"],
    "fixed": ["inclusions.mode=fixed", "inclusions.d=2.0"],
    "free": ["inclusions.mode=free"],
    # issue 28's study scene: free intruders at the study's middle area fraction, their frames
    # recorded every 20 cycles as configs/segregation/bands_L64.toml records them
    "mixture": ["inclusions.mode=mixture", "inclusions.area_fraction=0.1", "measure.intruder_every=20"],
}


@dataclass
class Row:
    scene: str
    phi: float
    precision: str
    realisations: int
    particles: int
    variant: str
    steps: int
    seconds: float
    #: scene.numbering of the row's run (the default changed on 2026-12-24: records say which ran)
    numbering: str = ""

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.seconds

    @property
    def particle_steps_per_s(self) -> float:
        return self.steps * self.particles / self.seconds


def time_batch(overrides: list[str], device: str, steps: int, accumulators: bool = True,
               warmup_steps: int | None = None, options: options.EngineOptions | None = None) -> tuple[int, float, int]:
    """Wall time of ``steps`` steps of one batch (after a warm-up that compiles and captures).

    Returns (particles in the batch, seconds, steps actually timed). The initial relaxation and
    the warm-up are not timed. ``accumulators`` attaches the config's accumulators; ``options``
    the engine's :class:`~warpgran.simulation.EngineOptions` (the variants gather=, overlap=).
    """
    cfg = load_config(None, overrides)
    if accumulators:
        m = Measurement(cfg, range(cfg.run.realisations), device=device, options=options)
        sim = m.sim
    else:
        sim = Simulation(cfg, device=device, options=options)
    S = sim.rebuild_every
    steps = max(S, (steps // S) * S)
    sim.run(steps=warmup_steps or 2 * S)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    wp.synchronize_device(sim.device)
    return sim.R * sim.n, time.perf_counter() - t0, steps


#: the variant tokens that take no value (``--variants``); ``rebuild=K``, ``field_every=K`` and
#: ``lanes=K`` and ``warps=K`` take a count, ``skin=X`` a length [sigma_g]
VARIANT_WORDS = ("default", "bare", "nonoise", "notray", "gather=1", "gather=4", "overlap=0", "overlap=1",
                 "path=hashgrid", "path=onchip", "list=auto", "list=grid", "list=block", "numbering=lattice",
                 "numbering=random")


def variant_settings(variant: str) -> tuple[list[str], bool, dict]:
    """A ``--variants`` entry (tokens joined by '+', e.g. ``"path=onchip+list=block"``) as config
    overrides, whether the accumulators run, and :class:`~warpgran.engine.options.EngineOptions`
    keywords."""
    ov, acc, opts = [], True, {}
    for token in variant.split("+"):
        if token == "bare":
            acc = False
        elif token == "nonoise":
            ov += ["noise.Lambda_x=0", "noise.Lambda_y=0"]
        elif token == "notray":  # A0 = 0: no tray velocity (phase, sine) in the step
            ov += ["drive.A0=0"]
        elif token.startswith("gather="):  # the step kernel's neighbour gathering
            opts["gather"] = int(token.split("=")[1])
        elif token.startswith("path="):  # a launch per step, or per list interval on chip
            opts["path"] = token.split("=")[1]
        elif token.startswith("lanes="):  # on-chip lanes per block (several particles a lane)
            opts["onchip_lanes"] = int(token.split("=")[1])
        elif token.startswith("warps="):  # the wide step's contact warps (HashGrid path; 0: off)
            opts["contact_warps"] = int(token.split("=")[1])
        elif token.startswith("list="):  # the on-chip list: the HashGrid's, or the block's own
            opts["onchip_list"] = token.split("=")[1]
        elif token.startswith("overlap="):  # list rebuilds beside the steps, or not
            opts["overlap"] = token == "overlap=1"
        elif token.startswith("numbering="):  # the grains indexed row by row of the starting lattice
            ov += [f"scene.numbering={token.split('=')[1]}"]  # (the default) or in random order
        elif token.startswith("skin="):  # a wider Verlet skin: longer lists, rarer rebuilds, the same bits
            ov += [f"neighbors.skin={float(token.split('=')[1])}"]
        elif token.startswith(("rebuild=", "field_every=")):
            key = "neighbors.rebuild_every" if token[0] == "r" else "measure.field_every"
            ov += [f"{key}={int(token.split('=')[1])}"]
    return ov, acc, opts


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse(argv, prog: str):
    from ..ensemble.arguments import add_list, parser

    ap = parser(prog, __doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto",
                    help="warp device: auto (cuda:0 if there is one, else cpu), cpu, cuda:N")
    add_list(ap, "--scenes", str, ("bed", "fixed", "free"), "scenes: " + ", ".join(SCENES))
    add_list(ap, "--phi", float, (0.6, 0.75), "packing fractions grains.phi")
    add_list(ap, "--batches", int, (1, 16, 128), "realisations per batch (one row each)")
    add_list(ap, "--precision", str, ("float32",), "kernel precisions: float32, float64")
    ap.add_argument("--L", type=float, default=32.0, help="box side [sigma_g]")
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per row")
    add_list(ap, "--variants", str, ("default",),
             "variants, each tokens joined by '+': default, bare (no accumulators), nonoise, notray, rebuild=K, "
             "field_every=K, gather=1|4, overlap=0|1, path=hashgrid|onchip, lanes=K (on-chip lanes per block), "
             "warps=K (the wide step's contact warps on the HashGrid path), skin=X (neighbors.skin), "
             "list=auto|grid|block (where the on-chip path builds its Verlet list), numbering=lattice|random "
             "(scene.numbering, lattice unless set)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra config override (repeatable)")
    ap.add_argument("--json", default=None, help="also write the rows as JSON here")
    ap.add_argument("--verbose", action="store_true", help="Warp's start-up and module messages (stdout)")
    args = ap.parse_args(argv)
    # every name is checked before the first row runs: a typo must not cost the rows before it
    for scene in args.scenes:
        if scene not in SCENES:
            ap.error(f"--scenes: unknown scene {scene!r}, expected one of {', '.join(SCENES)}")
    for variant in args.variants:
        for token in variant.split("+"):
            if token not in VARIANT_WORDS and not (
                    token.startswith(("rebuild=", "field_every=", "lanes=", "warps=")) and token.split("=", 1)[1].isdigit()
                    or token.startswith("skin=") and _is_number(token.split("=", 1)[1])):
                ap.error(f"--variants: unknown variant {token!r}")
        try:  # the engine's own bounds (lanes=, warps=), before the first row
            options.EngineOptions(**variant_settings(variant)[2])
        except ValueError as e:
            ap.error(f"--variants {variant}: {e}")
    if args.json is not None:  # before the first row: a record must not be lost at the end
        from ..ensemble.output_files import OutputPathError
        from ..ensemble.paths import check_output

        try:
            check_output(args.json, "bench", option="--json")
        except OutputPathError as e:
            ap.error(str(e))
    return args


def main(argv=None, prog: str = "python -m warpgran.tools.bench") -> int:
    """Print (and with ``--json`` write) the throughput table; returns the exit code."""
    args = _parse(argv, prog)
    quiet_warp(args.verbose)
    device = resolve_device(args.device)
    rows: list[Row] = []
    name = wp.get_device(device).name
    print(f"# warpgran.bench on {device} ({name}), warp {wp.config.version}, {time.strftime('%Y-%m-%d')}")
    print(f"# {'scene':7s} {'phi':>5s} {'prec':8s} {'R':>6s} {'particles':>10s} {'variant':14s} "
          f"{'us/step':>9s} {'steps/s':>10s} {'pstep/s':>10s}")
    grid = [(sc, phi, prec, R, v) for sc in args.scenes for phi in args.phi for prec in args.precision
            for R in args.batches for v in args.variants]
    for scene, phi, prec, R, variant in grid:
        extra, acc, opts = variant_settings(variant)
        ov = SCENES[scene] + [f"grains.phi={phi}", f"run.precision={prec}", f"box.L={args.L}",
                              f"run.realisations={R}", "run.transient_cycles=0", "run.cycles=1000000"]
        ov += args.set + extra  # the variant's overrides last, as they always were
        try:
            particles, sec, steps = time_batch(ov, device, args.steps, accumulators=acc,
                                               options=options.EngineOptions(**opts))
        except ConfigError as e:
            raise SystemExit(f"error: {e}")
        except SimulationError as e:  # a variant this scene cannot take (too large for one block): say so, go on
            print(f"  {scene:7s} {phi:5.2f} {prec:8s} {R:6d} {'-':>10s} {variant:14s} skipped: {e}", flush=True)
            continue
        row = Row(scene, phi, prec, R, particles, variant, steps, sec, load_config(None, ov).scene.numbering)
        rows.append(row)
        print(f"  {scene:7s} {phi:5.2f} {prec:8s} {R:6d} {particles:10d} {variant:14s} "
              f"{1e6 * sec / steps:9.1f} {row.steps_per_s:10.3g} {row.particle_steps_per_s:10.3g}", flush=True)
    if args.json:
        from ..ensemble.paths import write_text

        write_text(args.json, json.dumps({"creator": "warpgran bench", "device": device, "device_name": name, "warp": wp.config.version,
                       "host": platform.node(), "date": time.strftime("%Y-%m-%d"),
                       "argv": ["python", "-m", "warpgran.tools.bench"] + list(sys.argv[1:] if argv is None else argv),
                       "rows": [dict(r.__dict__, steps_per_s=r.steps_per_s,
                                     particle_steps_per_s=r.particle_steps_per_s) for r in rows]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
