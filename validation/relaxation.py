"""The bed's relaxation: <t_k> against tray cycles, to choose run.transient_cycles.

    python validation/relaxation.py run1.h5 [run2.h5 ...] --edges 0,50,100,200,300,420 [--point 0] [--json out.json]

reads the coarse bed series (``bed_energy_series``, about 64 samples per realisation over the
whole run, transient included) of sweep point ``--point`` from each result file, pools the
realisations of all files, and prints one row per bin of cycles (``analysis.bed_relaxation``:
per-realisation bin means, then mean and standard error across realisations; t_k only, as
e_k - t_k follows the tray's phase). Files may differ
in seed, realisation count, cycles and transient; any other difference in the point's config is
refused, naming the first key that differs, because the curves would not be of one bed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran import analysis  # noqa: E402
from warpgran.config import load_config  # noqa: E402
from warpgran.ensemble import OneLineParser  # noqa: E402
from warpgran.io import atomic_path, read_observables, read_point_config  # noqa: E402

#: run keys in which the pooled files may differ (they change the sample, not the bed)
MAY_DIFFER = {("run", "seed"), ("run", "realisations"), ("run", "cycles"), ("run", "transient_cycles")}


def _first_difference(a: dict, b: dict) -> str | None:
    """First ``section.key`` outside :data:`MAY_DIFFER` in which two config tables differ."""
    keys = {(s, k) for t in (a, b) for s, sec in t.items() for k in sec} - MAY_DIFFER
    return next((f"{s}.{k}" for s, k in sorted(keys) if a.get(s, {}).get(k) != b.get(s, {}).get(k)), None)


def main(argv=None) -> int:
    ap = OneLineParser(prog="relaxation.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path, help="ensemble result files (.h5)")
    ap.add_argument("--edges", required=True, help="bin edges in tray cycles, comma-separated, increasing")
    ap.add_argument("--point", type=int, default=0, help="sweep point (default 0)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args(argv)
    try:
        edges = [float(e) for e in args.edges.split(",")]
    except ValueError:
        ap.error(f"--edges: not a comma-separated list of numbers: {args.edges!r}")
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        ap.error(f"--edges: need at least two strictly increasing cycle numbers, got {args.edges!r}")
    for f in args.files:
        if not f.is_file():
            ap.error(f"files: no such result file: {f}")
    tables = [read_point_config(f, args.point) for f in args.files]
    for f, t in zip(args.files[1:], tables[1:]):
        key = _first_difference(tables[0], t)
        if key:
            ap.error(f"files: {f} is another bed than {args.files[0]} ({key} differs)")
    cfgs = [load_config(t) for t in tables]
    series = [read_observables(f, args.point)["bed_energy_series"] for f in args.files]
    rows = analysis.bed_relaxation(series, cfgs[0].steps_per_cycle, edges)
    print(f"# {' '.join(str(f) for f in args.files)}, point {args.point}; "
          f"transients {[c.run.transient_cycles for c in cfgs]} cycles, seeds {[c.run.seed for c in cfgs]}")
    print("# cycles        realisations  t_k")
    for r in rows:
        print(f"  {r['cycles_from']:6.0f}-{r['cycles_to']:<6.0f}  {r['realisations']:5d}      "
              f"{r['t_k']:.4f} +- {r['t_k_err']:.4f}")
    if args.json:
        with atomic_path(args.json) as tmp:  # never a half-written file
            tmp.write_text(json.dumps({"files": [str(f) for f in args.files], "point": args.point,
                                       "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
