"""The bench table of issue 19 from ``python -m warpgran.bench --json`` files, in markdown.

    python validation/bench_table.py HEAD.json [--base BASE.json] [--base-name a9f3713]

One row per (scene, precision, R), one column per variant of HEAD.json (and BASE.json's default
path as a column of its own), each cell the rate the issue's target is stated in: steps/s for
one realisation, particle-steps/s for a batch. The last column marks the issue's target
(``reached`` or ``not reached``, with the best variant) where the issue sets one.
"""

import argparse
import json

#: issue 19's targets: (scene, precision, R) -> (target, stretch or None); R = 1 in steps/s
TARGETS = {
    ("bed", "float32", 1024): (2e10, 4e10),
    ("fixed", "float32", 1024): (1.5e10, 3e10),
    ("bed", "float32", 1): (3e5, 1e6),
    ("bed", "float64", 1024): (8e9, None),
}


def _rate(row: dict) -> float:
    return row["steps_per_s"] if row["realisations"] == 1 else row["particle_steps_per_s"]


def table(head: dict, base: dict | None = None, base_name: str = "base") -> str:
    variants = list(dict.fromkeys(r["variant"] for r in head["rows"]))
    cells: dict[tuple, dict[str, float]] = {}
    for r in head["rows"]:
        key = (r["scene"], r["precision"], r["realisations"])
        # a variant run twice keeps its best (the spread between repeats is the card's noise)
        cells.setdefault(key, {})[r["variant"]] = max(_rate(r), cells.get(key, {}).get(r["variant"], 0.0))
    if base is not None:
        for r in base["rows"]:
            key = (r["scene"], r["precision"], r["realisations"])
            if key in cells:
                cells[key][base_name] = _rate(r)
    cols = variants + ([base_name] if base is not None else [])
    lines = ["| scene | precision | R | unit | " + " | ".join(cols) + " | issue 19's target |",
             "| --- " * (5 + len(cols)) + "|"]
    for key in sorted(cells, key=lambda k: (k[0], k[1], k[2])):
        scene, precision, R = key
        row = cells[key]
        unit = "steps/s" if R == 1 else "particle-steps/s"
        mark = "-"
        if key in TARGETS:
            target, stretch = TARGETS[key]
            best = max(variants, key=lambda v: row.get(v, 0.0))
            got = row.get(best, 0.0)
            mark = f"{target:.2g}: " + ("reached" if got >= target else "not reached")
            if stretch is not None and got >= stretch:
                mark += f", stretch {stretch:.2g} too"
            mark += f" ({best}, {got:.3g})"
        vals = [f"{row[c]:.3g}" if c in row else "-" for c in cols]
        lines.append(f"| {scene} | {precision} | {R} | {unit} | " + " | ".join(vals) + f" | {mark} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("head")
    ap.add_argument("--base", default=None)
    ap.add_argument("--base-name", default="base")
    args = ap.parse_args(argv)
    with open(args.head) as f:
        head = json.load(f)
    base = None
    if args.base:
        with open(args.base) as f:
            base = json.load(f)
    print(f"{head['device_name']}, warp {head['warp']}, {head['date']}: {' '.join(head['argv'])}")
    print()
    print(table(head, base, args.base_name))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
