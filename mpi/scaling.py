"""Rank scaling of one ensemble config: wall time, speed-up and bitwise agreement with one rank.

    python mpi/scaling.py configs/x.toml --ranks 1,2 --out-dir /tmp/scaling [--set KEY=VALUE ...]
        [--device auto] [--mpirun mpirun] [--json scaling.json]

runs ``mpirun -n K python -m warpgran.ensemble CONFIG --out OUT_DIR/ranks_K.h5`` for every K of
``--ranks`` (after one untimed two-realisation run that fills Warp's kernel cache, so no row pays
for compilation), and prints a table: K, wall time [s] of the whole command (start-up, the
tasks, rank 0's write), speed-up t_1 / t_K and efficiency t_1 / (K t_K) (t_1: the first K of
``--ranks``, scaled by its K), and whether every
observable of every sweep point equals the first K's result bit for bit (results do not depend on
the rank count: mpi/README.md). With ``--device auto`` each rank takes ``cuda:<local rank % GPUs>``,
so on a node with G GPUs, K <= G gives one GPU per rank, and on one GPU the K ranks share it.
Exits 1 when a result differs, 2 when a run fails.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.ensemble.arguments import OneLineParser  # noqa: E402
from warpgran.ensemble.io import read_observables  # noqa: E402


def run(mpirun: str, k: int, config: str, out: Path, sets: list[str], device: str, log: Path) -> float:
    """Wall time [s] of one ensemble command on k ranks; SystemExit(2) when it fails."""
    cmd = [mpirun, "-n", str(k), sys.executable, "-m", "warpgran.ensemble", config, "--out", str(out),
           "--device", device, "--no-figure", "--progress-every", "3600"]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    try:
        with open(log, "w") as f:
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    except OSError as e:  # no such mpirun, an unwritable log
        print(f"mpi/scaling.py: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    wall = time.perf_counter() - t0
    if rc != 0:
        tail = log.read_text().strip().splitlines()[-3:]
        print(f"scaling: {k} rank(s) failed (exit {rc}); {log}: " + " | ".join(tail), file=sys.stderr)
        raise SystemExit(2)
    return wall


def same_observables(a: Path, b: Path) -> bool:
    """Every observable of every sweep point of two result files equal, NaN equal to NaN."""
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        pa = sorted(k for k in fa["observables"] if k.startswith("point_"))
        pb = sorted(k for k in fb["observables"] if k.startswith("point_"))
    if pa != pb:
        return False
    for p in range(len(pa)):
        oa, ob = read_observables(a, p), read_observables(b, p)
        if oa.keys() != ob.keys() or not all(np.array_equal(oa[k], ob[k], equal_nan=True) for k in oa):
            return False
    return True


def main(argv=None) -> int:
    ap = OneLineParser(prog="mpi/scaling.py", description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--ranks", default="1,2", help="comma list of rank counts, the first the baseline (default 1,2)")
    ap.add_argument("--out-dir", required=True, help="folder for the result files and logs")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--device", default="auto", help="the ensemble's --device (default auto)")
    ap.add_argument("--mpirun", default="mpirun")
    ap.add_argument("--json", help="also write the rows here")
    a = ap.parse_args(argv)
    try:
        ranks = [int(x) for x in a.ranks.split(",")]
    except ValueError:
        ap.error(f"--ranks: expected a comma list of positive integers, got {a.ranks!r}")
    if not ranks or min(ranks) < 1:
        ap.error(f"--ranks: expected a comma list of positive integers, got {a.ranks!r}")
    out = Path(a.out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"--out-dir: {e}")
    run(a.mpirun, 1, a.config, out / "warm.h5", a.set + ["run.realisations=2", "run.cycles=1",
                                                          "run.transient_cycles=0"], a.device, out / "warm.log")
    rows = []
    for k in ranks:
        wall = run(a.mpirun, k, a.config, out / f"ranks_{k}.h5", a.set, a.device, out / f"ranks_{k}.log")
        rows.append({"ranks": k, "wall_s": round(wall, 2)})
    base = rows[0]
    print(f"# mpi/scaling.py {a.config} {' '.join('--set ' + s for s in a.set)} --device {a.device}, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"# {'ranks':>5s} {'wall [s]':>9s} {'speed-up':>9s} {'efficiency':>10s}  equal to {base['ranks']} rank(s)")
    ok = True
    for r in rows:
        r["speed_up"] = round(base["wall_s"] / r["wall_s"], 3)
        r["efficiency"] = round(r["speed_up"] * base["ranks"] / r["ranks"], 3)
        r["equal"] = True if r is base else same_observables(out / f"ranks_{base['ranks']}.h5",
                                                             out / f"ranks_{r['ranks']}.h5")
        ok &= r["equal"]
        print(f"  {r['ranks']:5d} {r['wall_s']:9.2f} {r['speed_up']:9.3f} {r['efficiency']:10.3f}  {r['equal']}")
    if a.json:
        Path(a.json).write_text(json.dumps({"config": a.config, "set": a.set, "device": a.device, "rows": rows},
                                           indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
