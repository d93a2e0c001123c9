"""A picture and a movie of the shaken bed with a fixed pair of intruders.

    python examples/snapshot_and_movie.py --out-dir pictures/       # snapshot.png, movie.gif

Builds one realisation of the default bed with a fixed pair (docs/model.md), runs it past its
transient, draws it to scale (grains grey, intruders orange, the tray phase in the title) and
then records two tray cycles as a GIF (matplotlib's PillowWriter). The same as
``warpgran snapshot CONFIG`` and ``warpgran snapshot CONFIG --movie``, in library calls.
"""

import argparse
from pathlib import Path

from warpgran.config import loading
from warpgran.tools import snapshot


def main(argv=None) -> list:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--L", type=float, default=16.0, help="box side [sigma_g]")
    ap.add_argument("--d", type=float, default=1.0, help="surface gap of the fixed pair [sigma_g]")
    ap.add_argument("--transient", type=int, default=2, help="tray cycles before the picture")
    ap.add_argument("--movie-cycles", type=int, default=2, help="tray cycles in the movie")
    ap.add_argument("--frames-per-cycle", type=int, default=16, help="movie frames per tray cycle")
    ap.add_argument("--dt", type=float, default=1e-3, help="time step [tau]")
    ap.add_argument("--device", default="auto", help="warp device")
    ap.add_argument("--out-dir", default=".", help="where snapshot.png and movie.gif go")
    a = ap.parse_args(argv)

    cfg = loading.load_config({"inclusions": {"mode": "fixed", "d": a.d}},
                         overrides=[f"box.L={a.L}", f"run.dt={a.dt}", f"run.device={a.device}"])
    sim = snapshot.simulate(cfg, realisation=0, cycles=a.transient)
    out = Path(a.out_dir)
    png = snapshot.save_png(snapshot.picture_of(sim), out / "snapshot.png")
    gif = snapshot.save_movie(sim, out / "movie.gif", cycles=a.movie_cycles, frames_per_cycle=a.frames_per_cycle)
    print(f"wrote {png} and {gif}")
    return [png, gif]


if __name__ == "__main__":
    main()
