"""The bed's relaxation: <t_k> against tray cycles, to choose run.transient_cycles.

    python validation/relaxation.py run1.h5 [run2.h5 ...] --edges 0 50 100 200 300 420 [--point 0] [--json out.json]
    python validation/relaxation.py campaign.h5 --point $(seq 0 86) --edges 0 100 400 1000   # a condition's points
    python validation/relaxation.py run1.h5 [...] --by-phase-after 20        # t_k, e_k - t_k per tray phase

reads the coarse bed series (``bed_energy_series``, about 64 samples per realisation over the
whole run, transient included) of sweep point ``--point`` from each result file, pools the
realisations of all files, and prints one row per bin of cycles (``analysis.bed_relaxation``:
per-realisation bin means, then mean and standard error across realisations; t_k only, as
e_k - t_k follows the tray's phase; with the hexatic order |Psi_6| and <|psi_6|> beside it where
the runs measured ``bond_order_series``, ``measure.order = "on"``). A bin that fewer than two realisations reach is left out
and named. ``--by-phase-after`` prints instead t_k and e_k - t_k at each tray phase the series
sampled after that cycle (``analysis.bed_by_phase``): the check that t_k does not depend on it.

Files may differ in seed, realisation count, cycles, transient, batch and device; any other
difference in the point's resolved config is refused, naming the first key that differs, because
the curves would not be of one bed. Two files with one seed hold the same realisations and are
refused too. Several ``--point`` values pool those points of every file; they may differ in the
pinned intruders' ``inclusions.d`` and ``inclusions.alpha`` besides (the points of one condition
that ``run.batch_by = "condition"`` runs as one batch: one bed with its intruders placed
differently, which changes the bed only within a few grains of them).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.measure import analysis  # noqa: E402
from warpgran.config.sections import SAMPLE_KEYS, ConfigError
from warpgran.config.loading import load_config  # noqa: E402
from warpgran.ensemble.arguments import ListAction, OneLineParser  # noqa: E402
from warpgran.ensemble.output_files import atomic_path
from warpgran.ensemble.io import read_observables, read_point_config  # noqa: E402

#: run keys in which the pooled files may differ (they choose the sample, not the bed)
MAY_DIFFER = SAMPLE_KEYS + ("run.cycles", "run.transient_cycles")
#: and, where several points are pooled, the placement of the pinned intruders
MAY_DIFFER_POINTS = MAY_DIFFER + ("inclusions.d", "inclusions.alpha")


def _edges(edges: list[float], ap) -> list[float]:
    if len(edges) < 2 or not all(map(math.isfinite, edges)) or any(b <= a for a, b in zip(edges, edges[1:])):
        ap.error(f"--edges: need at least two finite, strictly increasing cycle numbers, got "
                 f"{' '.join(map(str, edges))}")
    return edges


def _span(points: list[int]) -> str:
    """0-86 for a run of consecutive points, else the list."""
    if len(points) > 2 and points == list(range(points[0], points[-1] + 1)):
        return f"{points[0]}-{points[-1]}"
    return " ".join(map(str, points))


def _read(f: Path, point: int, ap):
    """(resolved config, series) of one file's point, or a one-line error naming the file."""
    if not f.is_file():
        ap.error(f"files: no such result file: {f}")
    try:
        cfg = load_config(read_point_config(f, point))
        obs = read_observables(f, point)
        return cfg, obs["bed_energy_series"], obs.get("bond_order_series")
    except KeyError as e:
        ap.error(f"files: {f} has no sweep point {point} with a bed series ({e})")
    except (OSError, ConfigError) as e:
        ap.error(f"files: {f} is not a readable warpgran result file ({e})")


def main(argv=None) -> int:
    ap = OneLineParser(prog="relaxation.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path, help="ensemble result files (.h5)")
    ap.add_argument("--edges", action=ListAction, item_type=float,
                    help="bin edges in tray cycles, increasing, space-separated (0 100 200; the older 0,100,200 "
                         "is still read)")
    ap.add_argument("--by-phase-after", type=float, metavar="CYCLES",
                    help="instead of --edges: t_k and e_k - t_k per sampled tray phase after this cycle")
    ap.add_argument("--point", action=ListAction, item_type=int, default=[0],
                    help="sweep point(s), space-separated; several are pooled when they differ only in the "
                         "intruders' inclusions.d and inclusions.alpha (default 0)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args(argv)
    if (args.edges is None) == (args.by_phase_after is None):
        ap.error("--edges: give either --edges or --by-phase-after")
    neg = [p for p in args.point if p < 0]
    if neg:
        ap.error(f"--point: {neg[0]} is negative; allowed: a sweep point index >= 0")
    if len(set(args.point)) < len(args.point):
        ap.error("--point: a point is given twice (its realisations would count twice)")
    edges = _edges(args.edges, ap) if args.edges is not None else None
    if len(set(map(Path.resolve, args.files))) < len(args.files):
        ap.error("files: a file is given twice (its realisations would count twice)")
    sources = [(f, p) for f in args.files for p in args.point]
    read = [_read(f, p, ap) for f, p in sources]
    cfgs, series = [c for c, _, _ in read], [s for _, s, _ in read]
    # the hexatic order beside t_k where every file measured it (measure.order = "on")
    order = [o for _, _, o in read] if all(o is not None for _, _, o in read) else None
    may_differ = MAY_DIFFER_POINTS if len(args.point) > 1 else MAY_DIFFER
    for (f, p), c in zip(sources[1:], cfgs[1:]):
        key = cfgs[0].first_difference(c, may_differ)
        if key:
            ap.error(f"files: {f} point {p} is another bed than {sources[0][0]} point {sources[0][1]} "
                     f"({key} differs)")
    seeds = [c.run.seed for c in cfgs]
    if len(set(seeds)) < len(seeds):
        ap.error(f"files: two files with one run.seed hold the same realisations (seeds {seeds})")
    spc = cfgs[0].steps_per_cycle
    shown = seeds if len(seeds) <= 4 else f"{len(seeds)} distinct"
    print(f"# {' '.join(str(f) for f in args.files)}, point(s) {_span(args.point)}; "
          f"transients {sorted({c.run.transient_cycles for c in cfgs})} cycles, seeds {shown}")
    if edges is not None:
        rows = analysis.bed_relaxation(series, spc, edges)
        if order is not None:
            for col, name in ((1, "psi6_global"), (2, "psi6_local")):
                by_bin = {(r["cycles_from"], r["cycles_to"]): r
                          for r in analysis.bed_relaxation(order, spc, edges, column=col, name=name)}
                for r in rows:
                    o = by_bin.get((r["cycles_from"], r["cycles_to"]), {})
                    r[name], r[name + "_err"] = o.get(name, math.nan), o.get(name + "_err", math.nan)
        print("# cycles        realisations  t_k" + ("                 |Psi_6|             <|psi_6|>"
                                                    if order is not None else ""))
        for r in rows:
            extra = "".join(f"   {r[k]:.4f} +- {r[k + '_err']:.4f}" for k in ("psi6_global", "psi6_local")
                            if order is not None)
            print(f"  {r['cycles_from']:6.0f}-{r['cycles_to']:<6.0f}  {r['realisations']:5d}      "
                  f"{r['t_k']:.4f} +- {r['t_k_err']:.4f}{extra}")
        kept = {(r["cycles_from"], r["cycles_to"]) for r in rows}
        left = [f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:]) if (a, b) not in kept]
        if left:
            print(f"# left out (fewer than 2 realisations sampled them): {', '.join(left)}")
    else:
        rows = analysis.bed_by_phase(series, spc, args.by_phase_after)
        print(f"# after cycle {args.by_phase_after:g}: phase  realisations  t_k                 e_k - t_k")
        for r in rows:
            print(f"  {r['phase']:.4f}  {r['realisations']:5d}      {r['t_k']:.4f} +- {r['t_k_err']:.4f}   "
                  f"{r['e_k_minus_t_k']:.3f} +- {r['e_k_minus_t_k_err']:.3f}")
    if args.json:
        with atomic_path(args.json) as tmp:  # never a half-written file
            tmp.write_text(json.dumps({"files": [str(f) for f in args.files], "points": args.point,
                                       "edges": edges, "by_phase_after": args.by_phase_after,
                                       "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
