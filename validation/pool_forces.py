"""Fixed-pair forces pooled over result files that repeat the same points with other seeds.

    python validation/pool_forces.py results/T192.h5 results/T192b.h5 --json docs/data/x.json

Every sweep point of every file is keyed by its condition (L, phi, A0, alpha, d); the files' rows
of ``pair_forces`` (one per realisation) with the same key are stacked, and F_r, F_t and their
standard errors across all the realisations are taken from the stack
(:func:`warpgran.analysis.pair_force_stats`). A point whose resolved config differs in anything
but the keys that choose realisations (``warpgran.config.SAMPLE_KEYS``: seed, realisation count,
batch, device) is refused, naming the key: pooling it would mix two measurements. For each (L, phi, A0, alpha)
the mean of F_r over its gaps is printed too, with the error of a mean of independent points
(sqrt(sum err^2) / n): with gaps one grain period apart (d and d + 0.5 at phi = 0.75 hold a whole
and a half-integer layer) it averages out the layering, as in docs/reproduction.md.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.measure import analysis as an  # noqa: E402
from warpgran.tools import plot  # noqa: E402
from warpgran.config.sections import SAMPLE_KEYS
from warpgran.config.loading import load_config  # noqa: E402
from warpgran.ensemble.arguments import OneLineParser  # noqa: E402

#: config keys that may differ between pooled points: they choose which realisations, not the physics
MAY_DIFFER = SAMPLE_KEYS


def pool(paths: list[str]) -> list[dict]:
    """One row per condition: L, phi, A0, alpha, d, F_r, F_r_err, F_t, F_t_err, realisations, seeds."""
    groups: dict = {}
    for rec in plot.read_records(*paths):
        cfg = rec["config"]
        c = an.condition(cfg)
        key = tuple(float(c[k]) for k in ("L", "phi", "A0", "alpha", "d"))
        resolved = load_config(cfg)
        g = groups.setdefault(key, {"config": resolved, "rows": [], "seeds": []})
        k = g["config"].first_difference(resolved, MAY_DIFFER)
        if k:
            sec, name = k.split(".")
            raise SystemExit(f"pool_forces: point {key} has {k} = {getattr(getattr(resolved, sec), name)!r} in "
                             f"one file and {getattr(getattr(g['config'], sec), name)!r} in another; not pooled")
        g["rows"].append(np.asarray(rec["pair_forces"], dtype=np.float64))
        g.setdefault("blocks", []).append(rec.get("pair_force_blocks"))
        g["seeds"].append(int(cfg["run"]["seed"]))
    out = []
    for key, g in sorted(groups.items()):
        if len(set(g["seeds"])) != len(g["seeds"]):
            raise SystemExit(f"pool_forces: point {key} appears twice with seed {g['seeds']}: the same realisations")
        # the time blocks (one set per realisation) stack like the rows; they give the error only
        # below analysis.pair_force_stats' min_realisations
        blocks = None if any(b is None for b in g["blocks"]) else np.concatenate(g["blocks"])
        st = an.pair_force_stats(np.concatenate(g["rows"]), blocks)
        out.append(dict(zip(("L", "phi", "A0", "alpha", "d"), key), F_r=st["F_r"], F_r_err=st["F_r_err"],
                        F_t=st["F_t"], F_t_err=st["F_t_err"], realisations=st["R"], seeds=g["seeds"]))
    return out


def period_means(rows: list[dict]) -> list[dict]:
    """Mean F_r over the gaps of each (L, phi, A0, alpha), independent-point error."""
    by: dict = {}
    for r in rows:
        by.setdefault((r["L"], r["phi"], r["A0"], r["alpha"]), []).append(r)
    return [dict(zip(("L", "phi", "A0", "alpha"), k), d=[r["d"] for r in v],
                 F_r=float(np.mean([r["F_r"] for r in v])),
                 F_r_err=float(math.sqrt(sum(r["F_r_err"] ** 2 for r in v)) / len(v)))
            for k, v in sorted(by.items())]


def main(argv=None) -> int:
    ap = OneLineParser(prog="validation/pool_forces.py", description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help="fixed-pair ensemble result files")
    ap.add_argument("--json", help="write the pooled points and means here")
    a = ap.parse_args(argv)
    try:
        rows = pool(a.files)
    except (OSError, KeyError) as e:  # a missing or unreadable file, one without fixed-pair forces
        ap.error(f"{type(e).__name__}: {e}")
    means = period_means(rows)
    print("L phi A0 alpha d | realisations | F_r | F_t")
    for r in rows:
        print(f"  {r['L']:g} {r['phi']:g} {r['A0']:g} {r['alpha']:.4f} {r['d']:g} | {r['realisations']} | "
              f"{r['F_r']:+.2f} +- {r['F_r_err']:.2f} | {r['F_t']:+.2f} +- {r['F_t_err']:.2f}")
    print("mean of F_r over the gaps")
    for m in means:
        print(f"  {m['L']:g} {m['phi']:g} {m['A0']:g} {m['alpha']:.4f} d {m['d']} | {m['F_r']:+.2f} +- {m['F_r_err']:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"files": a.files, "points": rows, "means": means}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
