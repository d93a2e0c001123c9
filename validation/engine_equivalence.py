"""Is a change of engine a change of trajectory? Run one fixed-pair batch on a device and write
its state, or compare two such files bit for bit (issue 17: "a change of engine needs its
equivalence check first"; the CPU's golden files cover the CPU, this covers a GPU).

    python validation/engine_equivalence.py run OUT.npz [--device cuda:0] [--cycles 4] [--path onchip [--list block]]
        [--numbering random|lattice] [--contact-warps K]
    python validation/engine_equivalence.py compare A.npz B.npz

``run`` uses only the library API that every engine version has (``load_config``,
``Simulation``, ``run``, ``positions``, ``velocities``, ``inclusion_grain_forces``), so the same
script runs under another checkout's warpgran (``PYTHONPATH=that/checkout``). The batch is the
verdict campaign's condition phi = 0.75, A0 = 1.5 at d = 4.5, alpha = pi/4, 4 realisations.
``compare`` prints the largest differences and exits 1 unless every array is equal bit for bit.
"""

import argparse
import sys

import numpy as np

#: one point of configs/campaign/long_range_phi075_1.toml (on docs/model.md's defaults)
OVERRIDES = {"grains.phi": 0.75, "inclusions.mode": "fixed", "drive.A0": 1.5, "inclusions.alpha": 0.7853981633974483,
             "inclusions.d": 4.5, "run.realisations": 4, "run.seed": 2025}


def run(out: str, device: str, cycles: int, path: str | None, where: str | None = None,
        numbering: str = "random", contact_warps: int = 0):
    # the package face (warpgran.load_config, warpgran.Simulation), which every version has
    import warpgran as wg

    cfg = wg.load_config(None, overrides=OVERRIDES)
    if hasattr(cfg.scene, "numbering"):
        # every engine older than scene.numbering (2026-12-24) numbers the grains at random, so the
        # comparison with one runs that numbering (the default here); "lattice" compares this
        # tree's paths in today's default
        cfg = wg.load_config(None, overrides={**OVERRIDES, "scene.numbering": numbering})
    elif numbering != "random":
        raise SystemExit(f"engine_equivalence: --numbering {numbering}: this warpgran numbers the grains at random only")
    Simulation = wg.Simulation
    if path is None and not contact_warps:
        sim = Simulation(cfg, device=device)
    else:  # an engine path of this checkout (EngineOptions.path, .onchip_list, .contact_warps), not of older ones
        from warpgran.engine.options import EngineOptions

        sim = Simulation(cfg, device=device, options=EngineOptions(path=path, onchip_list=where or "grid",
                                                                   contact_warps=contact_warps))
    sim.run(cycles=cycles)
    np.savez(out, x=sim.positions(unwrapped=True), v=sim.velocities(), f=sim.inclusion_grain_forces(),
             version=np.array(getattr(wg, "__file__", "")))
    print(f"engine_equivalence: {cycles} cycles of 4 realisations on {device} -> {out}")


def compare(a: str, b: str) -> int:
    A, B = np.load(a), np.load(b)
    same = True
    for k in ("x", "v", "f"):
        eq = np.array_equal(A[k], B[k])
        same &= eq
        print(f"{k}: {'bitwise equal' if eq else 'DIFFERENT'}, max |diff| {np.max(np.abs(A[k] - B[k])):.3g}")
    print("engine_equivalence: the trajectories are " + ("the same bit for bit" if same else "NOT the same"))
    return 0 if same else 1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--device", default="cpu")
    r.add_argument("--cycles", type=int, default=4)
    r.add_argument("--path", default=None, help="EngineOptions.path (default: the engine's default)")
    r.add_argument("--list", default=None, help="EngineOptions.onchip_list with --path onchip: grid or block")
    r.add_argument("--numbering", choices=("random", "lattice"), default="random",
                   help="scene.numbering (default random, which every engine version has)")
    r.add_argument("--contact-warps", type=int, default=0,
                   help="EngineOptions.contact_warps: the wide step's contact warps (default 0: the fused kernel)")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.out, args.device, args.cycles, args.path, args.list, args.numbering, args.contact_warps)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
