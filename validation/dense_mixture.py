"""Why phi = 0.75 mixtures stop (issue 28): the largest overlaps and grain speeds against time.

    python validation/dense_mixture.py --set grains.phi=0.75 --cycles 20 \
        --variant k=2.5e4,dt=5e-4 --variant k=2.5e4,dt=2.5e-4 --variant k=1e5,dt=2.5e-4 \
        [--realisation 1] [--json out.json]

runs one realisation of a mixture (``configs/segregation/decisive_L64.toml`` shrunk to
``box.L = 32``, or ``--config``; ``--set`` overrides as ``warpgran run``'s) once for each
``--variant`` (``contact.k`` and ``run.dt``; ``contact.gamma`` scaled as sqrt(k) so the
restitution stays the model's), with the engine's own stops moved out of the way
(``contact.max_overlap = 0.9``, ``neighbors.skin = 1.5``) so that the run goes on through the
events that stop a production run. Every ``--sample`` of a cycle it computes, from the positions
by brute force (`scene.pair_overlaps_np`, not the engine's lists), the largest overlap
delta / ((sigma_i + sigma_j) / 2) of each contact kind (intruder-intruder, intruder-grain,
grain-grain) and the largest grain speed relative to the tray, |v - v_s(t)| [sigma_g/tau].

What it decides. A numerical instability moves with dt; a property of the soft-sphere model
does not move with dt and scales with the stiffness: delta ~ F / k for an overlap held by a
steady force (a force chain the tray's drag loads against the heavy intruders), delta ~
v sqrt(mu / k) for one made by a collision. The table gives each variant's largest overlaps
over the run and the fraction of samples above the production bound (0.2), so both tests read
off it: dt at fixed k, then k at fixed dt / t_c.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.config.loading import load_config  # noqa: E402
from warpgran.config.sections import ConfigError  # noqa: E402
from warpgran.engine.scene import pair_overlaps_np  # noqa: E402
from warpgran.ensemble.sweep import load_ensemble  # noqa: E402

#: the production stop (contact.max_overlap's default), to count samples beyond it
PRODUCTION_BOUND = 0.2
KINDS = ("intruder-intruder", "intruder-grain", "grain-grain")


def parse_variant(text: str) -> dict[str, float]:
    """``k=2.5e4,dt=5e-4`` -> {"k": 2.5e4, "dt": 5e-4}; both keys required."""
    out = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        if key not in ("k", "dt") or not value:
            raise argparse.ArgumentTypeError(f"--variant {text!r}: expected k=VALUE,dt=VALUE")
        out[key] = float(value)
    if set(out) != {"k", "dt"}:
        raise argparse.ArgumentTypeError(f"--variant {text!r}: expected both k=VALUE and dt=VALUE")
    return out


def largest_overlaps(x: np.ndarray, diameter: np.ndarray, n_incl: int, L: float) -> dict[str, float]:
    """Largest delta / contact distance of each contact kind, from the host's brute-force pair
    finder (:func:`warpgran.engine.scene.pair_overlaps_np`, not the engine's lists).

    ``x`` (n, 2) positions; intruders are the first ``n_incl`` particles. 0 where a kind has no
    contact.
    """
    pairs, delta = pair_overlaps_np(x, diameter, L)
    i, j = pairs[:, 0], pairs[:, 1]
    frac = delta / (0.5 * (diameter[i] + diameter[j]))
    kind = (i < n_incl).astype(int) + (j < n_incl).astype(int)  # 2, 1, 0 intruders in the pair
    out = dict.fromkeys(KINDS, 0.0)
    for k, name in zip((2, 1, 0), KINDS):
        sel = (kind == k) & (frac > 0)
        if sel.any():
            out[name] = float(frac[sel].max())
    return out


def run_variant(base_overrides: list[str], config: Path, variant: dict, cycles: int, sample: float,
                realisation: int) -> dict:
    """One realisation with ``variant``'s k and dt; the time series and its summary."""
    from warpgran.engine.simulation import Simulation  # warp only here: --help stays fast

    ens = load_ensemble(config, base_overrides)
    base = ens.points[0].cfg.to_dict()
    k0, g0 = base["contact"]["k"], base["contact"]["gamma"]
    over = [f"contact.k={variant['k']!r}", f"contact.gamma={g0 * math.sqrt(variant['k'] / k0)!r}",
            f"run.dt={variant['dt']!r}", "contact.max_overlap=0.9", "neighbors.skin=1.5",
            f"run.cycles={cycles}", "run.device='cpu'"]
    base.pop("sweep", None)
    cfg = load_config(base, over)
    sim = Simulation(cfg, realisations=[realisation])
    n_incl, L = sim.n_incl, cfg.box.L
    steps = int(round(sample * cfg.steps_per_cycle))
    if steps < 1 or cfg.steps_per_cycle % steps:
        raise ConfigError(f"--sample {sample}: must be a whole divisor of a cycle's {cfg.steps_per_cycle} steps")
    omega = 2.0 * math.pi
    rows = []
    t0 = time.time()
    for _ in range(int(round(cycles / sample))):
        sim.run(steps=steps)
        x, v = sim.positions()[0], sim.velocities()[0]
        vs = cfg.drive.A0 * omega * math.sin(omega * sim.time)
        speed = np.hypot(v[n_incl:, 0] - vs, v[n_incl:, 1])
        row = {"t": sim.time, **largest_overlaps(x, sim.diameter[:sim.n], n_incl, L),
               "grain_speed": float(speed.max()), "intruder_speed": float(np.hypot(v[:n_incl, 0], v[:n_incl, 1]).max())}
        rows.append(row)
    summary = {name: {"max": max(r[name] for r in rows),
                      "fraction_above_bound": sum(r[name] > PRODUCTION_BOUND for r in rows) / len(rows),
                      "t_of_max": max(rows, key=lambda r: r[name])["t"]} for name in KINDS}
    summary["grain_speed"] = {"max": max(r["grain_speed"] for r in rows),
                              "median": float(np.median([r["grain_speed"] for r in rows]))}
    return {"k": variant["k"], "dt": variant["dt"], "gamma": cfg.contact.gamma, "n_incl": n_incl,
            "n_grains": sim.n - n_incl, "wall_s": time.time() - t0, "summary": summary,
            "series": series_columns(rows)}


def series_columns(rows: list[dict]) -> dict[str, list[float]]:
    """The sampled rows as one list per quantity, each value to 4 significant digits.

    The summary is taken from the full-precision rows; the stored series is for plotting, and
    row-wise JSON of every sample made a 400-cycle record 10 MB (too big for the repository).
    """
    return {key: [float(f"{r[key]:.4g}") for r in rows] for key in rows[0]} if rows else {}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=ROOT / "configs/segregation/decisive_L64.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override (default box.L=32 first, then these)")
    ap.add_argument("--variant", action="append", type=parse_variant, required=True)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--sample", type=float, default=0.05, help="sampling interval [cycles]")
    ap.add_argument("--realisation", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    try:
        results = [run_variant(["box.L=32.0", *args.set], args.config, v, args.cycles, args.sample,
                               args.realisation) for v in args.variant]
    except ConfigError as exc:
        print(f"dense_mixture: {exc}", file=sys.stderr)
        return 2
    print(f"{'k':>8s} {'dt':>8s} " + " ".join(f"{n + ' max':>22s}" for n in KINDS)
          + f" {'> 0.2 (i-g)':>11s} {'grain |v-vs| max':>16s} {'wall s':>7s}")
    for r in results:
        s = r["summary"]
        print(f"{r['k']:8.3g} {r['dt']:8.3g} " + " ".join(f"{s[n]['max']:15.4f} @t={s[n]['t_of_max']:5.2f}" for n in KINDS)
              + f" {s['intruder-grain']['fraction_above_bound']:11.4f} {s['grain_speed']['max']:16.2f} {r['wall_s']:7.0f}")
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".part")
        tmp.write_text(json.dumps({"command": " ".join(["python", "validation/dense_mixture.py", *(argv or sys.argv[1:])]),
                                   "results": results}, separators=(",", ":")))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
