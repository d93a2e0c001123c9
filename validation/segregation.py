"""Issue 28's verdict from mixture result files: do the intruders form bands perpendicular to the
shaking? (docs/segregation.md)

    python validation/segregation.py results/bands_L64.h5 [more.h5 ...] [--json out.json] [--figure out.png] \
        [--pair results/free_pair.h5 ...]
    python validation/segregation.py results/bands_L64.h5.run ...   # the finished points of a stopped run
    python validation/segregation.py RESULT.h5 --show 0 2 --snapshot s.png --movie m.gif [--movie-every 4]

For every sweep point: the band order parameter B at the box's smallest k and B_max up to
n_max = 8 (warpgran.measure.analysis.order), their late mean (the last third of the frames) with
the standard error across realisations, whether they still grow (late minus early at 3 s.e.),
the band spacing, the contact clusters of the last frame (sizes; orientation and anisotropy of
clusters of 3 or more), the clusters' alignment and mean size against time (from which cycle
they lie across the shaking) and g(r, alpha) of the late frames at contact along (alpha < 30 deg) and
across (alpha > 60 deg) the shaking axis. The verdict of a point: bands perpendicular (B > 0 at
3 s.e.), along (B < 0 at 3 s.e.), or none, with the bound |B| < 2 s.e. + |mean|; undecided
below 16 realisations, whose standard error is itself too uncertain. With ``--pair``, each
point's g(r, alpha) against the free pair's of the same condition (the pair-additivity test:
where they part, ``warpgran.measure.analysis.pair_additivity``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.config.loading import stored_table  # noqa: E402
from warpgran.config.toml import toml_loads  # noqa: E402
from warpgran.ensemble.checkpoint import CorruptFile, ManifestMismatch, RunDirectory, load_arrays  # noqa: E402
from warpgran.ensemble.io import read_observables, read_point_config  # noqa: E402
from warpgran.ensemble.paths import InputFileError, check_result  # noqa: E402
from warpgran.measure.analysis import pair_additivity  # noqa: E402
from warpgran.measure.analysis.order import (axis_spectrum, band_series,  # noqa: E402
                                             cluster_series, coarsening_law, contact_clusters, growth,
                                             pair_correlation, spanning)
from warpgran.measure.schema import frame_cycles, frame_every  # noqa: E402
from warpgran.measure.statistics import realisation_mean_error  # noqa: E402

#: intruders closer than this many diameters are in contact (a gap of 5 % of a diameter)
CONTACT = 1.05
#: frames a point needs for its early and late thirds (:func:`growth`)
MIN_FRAMES = 3
#: [sigma_g] the gap below which two intruders count as one band: a grain (diameter 1) does not fit
BAND_GAP = 1.0
#: the issue's least number of realisations for a verdict of a condition
MIN_REALISATIONS = 16


def shown(path) -> str:
    """A path as the record shows it: relative to the repository inside it, else its file name
    (a result elsewhere is named, not located: no machine path in a tracked file)."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else p.name


def _z(mean: float, err: float) -> float:
    """mean / err in standard errors: infinite for a nonzero mean without scatter (every
    realisation alike, e.g. perfect bands), NaN for zero over zero or an undefined error."""
    if err > 0:
        return mean / err
    return math.copysign(math.inf, mean) if err == 0 and mean != 0 else math.nan


def point_summary(frames: np.ndarray, cfg: dict) -> dict:
    """The numbers of one sweep point from its ``intruder_frames`` (R, T, N_I, 2)."""
    L, sigma = cfg["box"]["L"], cfg["inclusions"]["diameter"]
    R, T = frames.shape[:2]
    cycles = frame_cycles(cfg["run"]["transient_cycles"] + cfg["run"]["cycles"], cfg["measure"]["intruder_every"])
    s = band_series(frames, L)
    out = {"phi": cfg["grains"]["phi"], "area_fraction": cfg["inclusions"]["area_fraction"],
           "A0": cfg["drive"]["A0"], "L": L, "Lambda_y": cfg["noise"]["Lambda_y"], "mass": cfg["inclusions"]["mass"],
           "n_intruders": frames.shape[2], "realisations": R, "frames": T, "last_cycle": int(cycles[-1]),
           "B_t": s["B"].mean(axis=0).tolist(),
           "B_t_err": (s["B"].std(axis=0, ddof=1) / math.sqrt(R)).tolist() if R > 1 else [math.nan] * T,
           "B_max_t": s["B_max"].mean(axis=0).tolist(),
           "B_max_t_err": (s["B_max"].std(axis=0, ddof=1) / math.sqrt(R)).tolist() if R > 1 else [math.nan] * T,
           "cycles": cycles.tolist(), "seed": cfg["run"]["seed"]}
    for key in ("B", "B_max", "spacing"):
        g = growth(s[key])
        out[key] = {k: g[k] for k in ("late", "late_err", "late_minus_early", "late_minus_early_err",
                                      "still_growing")}
    # how the spacing grows over the run's last decade of cycles, and when either law would reach
    # two bands a box (L/2) and one (L): the price of the coarsening to saturation
    if R >= 3 and cycles[-1] >= 10 * cycles[0] and T >= 3:
        out["coarsening"] = coarsening_law(cycles, s["spacing"], t_min=cycles[-1] / 10.0, targets=[L / 2.0, L])
    # the late structure factor on the two axes, each realisation's late mean one sample: S at k
    # along e_x (density waves along the shaking: bands perpendicular to it) against k along e_y
    late = max(1, T // 3)
    sp = axis_spectrum(frames[:, -late:].reshape(R * late, *frames.shape[2:]), L)
    a = sp["k_along"].reshape(R, late, -1).mean(axis=1)
    c = sp["k_across"].reshape(R, late, -1).mean(axis=1)
    ones = np.ones(R)
    out["spectrum"] = {"n": sp["n"].tolist(), "spacing": (L / sp["n"]).tolist(),
                       "k_along": [realisation_mean_error(a[:, i], ones) for i in range(a.shape[1])],
                       "k_across": [realisation_mean_error(c[:, i], ones) for i in range(c.shape[1])],
                       "along_minus_across": [realisation_mean_error(a[:, i] - c[:, i], ones)
                                              for i in range(a.shape[1])]}
    b, bm = out["B"], out["B_max"]
    z, zm = _z(b["late"], b["late_err"]), _z(bm["late"], bm["late_err"])
    bound = f"|B| < {abs(b['late']) + 2 * b['late_err']:.3f} (2 s.e.)"
    # the axis the bands' density waves run along (e_x for bands perpendicular to the shaking),
    # and whether the box's own mode n = 1 is that axis's strongest: only then is it one band a box
    perpendicular = (zm if abs(zm) > 3 else z) > 0
    wave = out["spectrum"]["k_along" if perpendicular else "k_across"]
    peak_n = int(np.argmax([v[0] for v in wave])) + 1
    side = "perpendicular to" if perpendicular else "along"
    if abs(z) > 3 and peak_n == 1:  # one band in the box: the smallest k carries the order
        out["verdict"] = f"box-spanning bands {side} the shaking"
    elif abs(zm) > 3:  # bands of a shorter spacing (B_max is odd under x <-> y, so 0 without order)
        box = (f"the box's mode ordered too (B {z:+.0f} s.e.) but weaker than n = {peak_n}" if abs(z) > 3
               else f"not box-spanning: {bound}")
        out["verdict"] = (f"bands {side} the shaking at spacing {out['spacing']['late']:.0f} "
                          f"(B_max {zm:+.0f} s.e.), {box}")
    else:
        out["verdict"] = f"no bands: {bound}, |B_max| < {abs(bm['late']) + 2 * bm['late_err']:.3f}"
    if out["spacing"]["still_growing"] or bm["still_growing"]:
        out["verdict"] += "; still coarsening"
    if R < MIN_REALISATIONS:  # a standard error from a few realisations is itself uncertain by ~1/sqrt(2(R-1))
        out["verdict"] = f"undecided (R = {R} < {MIN_REALISATIONS}; would read: {out['verdict']})"
    out["B_z"], out["B_max_z"], out["peak_n"] = z, zm, peak_n
    clusters = contact_clusters(frames[:, -1], L, CONTACT * sigma)
    sizes = np.concatenate([c["sizes"] for c in clusters])
    big = [(o, a) for c in clusters for o, a, n in zip(c["orientation"], c["anisotropy"], c["sizes"][c["sizes"] > 1])
           if n >= 3]
    out["clusters"] = {"mean_size_by_intruder": float((sizes ** 2).sum() / sizes.sum()),
                       "fraction_in_clusters_of_3_or_more": float(sizes[sizes >= 3].sum() / sizes.sum()),
                       "orientation_deg_mean": float(np.degrees(np.mean([o for o, _ in big]))) if big else math.nan,
                       "anisotropy_mean": float(np.mean([a for _, a in big])) if big else math.nan}
    # how many realisations' last frame holds one connected band around the whole box: across the
    # shaking (wrapping along e_y, a closed band perpendicular to it) or along it (e_x); intruders
    # are linked where no grain fits between them (centres closer than sigma_I + BAND_GAP), since
    # a band of intruders holds grains among them and a contact criterion breaks it everywhere
    closure = band_closure(frames, L, sigma + BAND_GAP, cycles)
    out["clusters"]["spanning_across"] = closure["closed_across_t"][-1]
    out["clusters"]["spanning_along"] = closure["closed_along_t"][-1]
    out["clusters"].update(closure)
    # the clusters' alignment <cos 2 theta> (+1 along the shaking, -1 across), each realisation's
    # mean over every other late frame one sample (frames 20 cycles apart are correlated anyway)
    al = np.array([_finite_mean(a) for a in cluster_series(frames[:, -late::2], L, CONTACT * sigma)["alignment"]])
    ok = np.isfinite(al)
    out["clusters"]["alignment"] = realisation_mean_error(al[ok], np.ones(int(ok.sum())))
    out["clusters"].update(cluster_history(frames, L, CONTACT * sigma, cycles, out["clusters"]["alignment"]))
    # g(r, alpha) of each realisation's late frames (the same frame count each, so their mean is
    # the pooled g); r in [sigma, 1.25 sigma) is contact, alpha bins [0, 30), [30, 60), [60, 90] deg
    g = np.stack([pair_correlation(frames[r, -late:], L, r_max=min(4.0 * sigma, L / 2), dr=0.25 * sigma,
                                   n_alpha=3)["g"] for r in range(R)])
    contact = 4
    out["g_contact"] = {"along": realisation_mean_error(g[:, contact, 0], ones),
                        "across": realisation_mean_error(g[:, contact, 2], ones),
                        "all_bins": g.mean(axis=0).tolist()}
    return out


#: stored frames of the clusters' history at most (every T // HISTORY_FRAMES-th, and the last)
HISTORY_FRAMES = 40


def history_frames(T: int) -> list[int]:
    """The stored frames, of ``T``, that the clusters' history reads (:data:`HISTORY_FRAMES`)."""
    return sorted(set(range(0, T, max(1, T // HISTORY_FRAMES))) | {T - 1})


def cluster_history(frames: np.ndarray, L: float, contact: float, cycles: np.ndarray, late: tuple) -> dict:
    """The clusters' alignment and intruder-weighted mean size against time (:func:`cluster_series`
    on at most :data:`HISTORY_FRAMES` + 1 stored frames), each with its standard error across the
    realisations (a frame's realisations without a cluster of 3 left out of its alignment), and
    ``across_from``: where the late alignment ``late`` (mean, error) lies across the shaking (below
    zero at 3 s.e.), the first of those cycles from which every later one's alignment is below
    zero; None where the late clusters do not lie across."""
    R, T = frames.shape[:2]
    picked = history_frames(T)
    s = cluster_series(frames[:, picked], L, contact)
    al, size = [], []
    for t in range(len(picked)):
        ok = np.isfinite(s["alignment"][:, t])
        al.append(realisation_mean_error(s["alignment"][ok, t], np.ones(int(ok.sum())))
                  if ok.sum() >= 2 else (math.nan, math.nan))
        size.append(realisation_mean_error(s["mean_size"][:, t], np.ones(R)))
    across = None
    if late[0] < -3.0 * late[1]:
        below = [m < 0.0 for m, _ in al]
        first = next(t for t in range(len(below)) if all(below[t:])) if below[-1] else None
        across = None if first is None else int(cycles[picked[first]])
    return {"history_cycles": [int(cycles[i]) for i in picked], "alignment_t": [a[0] for a in al],
            "alignment_t_err": [a[1] for a in al], "mean_size_t": [m[0] for m in size],
            "mean_size_t_err": [m[1] for m in size], "across_from": across}


def band_closure(frames: np.ndarray, L: float, link: float, cycles: np.ndarray) -> dict:
    """How many realisations hold a band closed around the box across the shaking (wrapping
    along e_y) and along it (e_x) at the clusters' history frames (:func:`cluster_history`'s,
    intruders linked below ``link``: :func:`spanning`), and ``closed_from``: the first of those
    cycles from which at least half the realisations hold one across at every later frame; None
    where the last frame has fewer."""
    R, T = frames.shape[:2]
    picked = history_frames(T)
    wraps = spanning(contact_clusters(frames[:, picked].reshape(-1, *frames.shape[2:]), L, link))
    across = wraps[:, 1].reshape(R, len(picked)).sum(axis=0)
    along = wraps[:, 0].reshape(R, len(picked)).sum(axis=0)
    half = [2 * int(a) >= R for a in across]
    first = next(t for t in range(len(half)) if all(half[t:])) if half[-1] else None
    return {"closed_cycles": [int(cycles[i]) for i in picked], "closed_across_t": across.tolist(),
            "closed_along_t": along.tolist(), "closed_from": None if first is None else int(cycles[picked[first]])}


#: the grid of the pair-additivity comparison: 0.25 sigma_g rings (5 of the free pair's default
#: 0.05 bins), alpha in [0, 30), [30, 60), [60, 90] degrees, out to 6 sigma_g (4 intruder diameters)
ADD_DR, ADD_N_ALPHA, ADD_R_MAX = 0.25, 3, 6.0


def free_pairs(paths: list[str]) -> dict:
    """{(phi, A0, Lambda_y, mass): (file, pair_polar, L)} of the free-pair points of ``paths``."""
    out = {}
    for path in paths:
        for p in range(check_result(path, "--pair")):
            cfg = read_point_config(path, p)
            if cfg["inclusions"]["mode"] != "free":
                continue
            key = (cfg["grains"]["phi"], cfg["drive"]["A0"], cfg["noise"]["Lambda_y"], cfg["inclusions"]["mass"])
            out[key] = (shown(path), read_observables(path, p)["pair_polar"], cfg["box"]["L"])
    return out


def additivity_summary(frames: np.ndarray, cfg: dict, pair: tuple) -> dict:
    """The mixture's g(r, alpha) of the late frames against the free pair's g_2 = exp(-U / k_B T_eff)
    at the same condition (warpgran.measure.analysis.pair_additivity), errors across realisations."""
    file, polar, L_pair = pair
    L, sigma = cfg["box"]["L"], cfg["inclusions"]["diameter"]
    r_max = ADD_DR * math.floor(min(ADD_R_MAX, L / 2, L_pair / 2) / ADD_DR)
    R, T = frames.shape[:2]
    late = max(1, T // 3)
    g = np.stack([pair_correlation(frames[r, -late:], L, r_max=r_max, dr=ADD_DR, n_alpha=ADD_N_ALPHA)["g"]
                  for r in range(R)])
    gm = g.mean(axis=0)
    em = g.std(axis=0, ddof=1) / math.sqrt(R) if R > 1 else np.full_like(gm, np.nan)
    gp = pair_additivity.pair_g(polar, L_pair, ADD_DR, ADD_N_ALPHA, r_max)
    c = pair_additivity.compare(gm, em, gp["g"], gp["g_err"], gp["r_edges"])
    ring = int(sigma / ADD_DR)  # contact: r in [sigma, sigma + dr)
    return {"free_pair": file, "chi2": c["chi2"], "dof": c["dof"], "p": c["p"], "parting_r": c["parting_r"],
            "r_edges": gp["r_edges"].tolist(), "g_mix": gm.tolist(), "g_pair": gp["g"].tolist(),
            "contact_mix": gm[ring].tolist(), "contact_mix_err": em[ring].tolist(),
            "contact_pair": gp["g"][ring].tolist(), "contact_pair_err": gp["g_err"][ring].tolist()}


def _cycles(t: float) -> str:
    """A time in cycles as the table prints it: two significant figures, "never" for NaN (a law
    that does not grow) or past float64's range."""
    return "never" if not math.isfinite(t) else f"{t:.2g} cycles"


def _finite_mean(values) -> float:
    """The mean of the finite values (a frame without a cluster of 3 has no alignment), NaN if none."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def stopped_run(path: str, checkpointed: bool = False) -> dict[int, tuple[dict, dict]]:
    """The finished points of a stopped run's directory ``<result>.run`` (one point's engine
    check ends a whole run; the others' completion records stay), as ``{point: (observables,
    config)}``: each task's ``intruder_frames`` joined over realisations in order (a "stack"
    result, as the result file would hold it). With ``checkpointed``, also each unfinished point
    of one task in a batch of its own that has a checkpoint (:func:`checkpointed_point`). The
    points left out are named on stderr."""
    rundir = RunDirectory(path[: -len(".run")])
    if not rundir.exists():
        raise InputFileError(f"RESULT {path}: not a run directory (no manifest.json)")
    done = rundir.finished_points()
    out = {p: ({"intruder_frames": np.concatenate([r["intruder_frames"] for r in records])},
               stored_table(toml_loads(text)))
           for p, (text, records) in done.items() if all("intruder_frames" in r for r in records)}
    manifest = json.loads(rundir.manifest_path.read_text())
    left = [p for p in range(len(manifest["points"])) if p not in done]
    for p in list(left) if checkpointed else []:
        part = checkpointed_point(rundir, manifest, p)
        if part is not None:
            out[p] = part
            left.remove(p)
            print(f"segregation: {shown(path)}: point {p} read from its checkpoint, "
                  f"{part[1]['run']['cycles']} of its cycles (unfinished)", file=sys.stderr)
    if left:
        print(f"segregation: {shown(path)}: points {left} not finished, left out", file=sys.stderr)
    return out


def checkpointed_point(rundir, manifest: dict, p: int) -> tuple[dict, dict] | None:
    """Point ``p``'s frames so far, from the checkpoint of its single task, when that task is a
    batch of its own (the checkpoint then holds exactly its realisations): ``(observables,
    config)`` with ``run.cycles`` cut to the whole frames written (an interim look at a run in
    progress; the errors are still those of its realisations). None where the point has several
    tasks, no checkpoint, or one shared with other tasks. The checkpoint's checksum is checked."""
    tasks = [(i, int(first), int(stop)) for i, (q, first, stop) in enumerate(manifest["tasks"]) if int(q) == p]
    if len(tasks) != 1 or not rundir.task_path(tasks[0][0], "ckpt").exists():
        return None
    i, first, stop = tasks[0]
    arrays, attrs = load_arrays(rundir.task_path(i, "ckpt"))
    frames = arrays.get("acc/intruder_frames")
    if frames is None or frames.shape[0] != stop - first:
        return None
    cfg = stored_table(toml_loads(manifest["points"][p]))
    every = frame_every(cfg["run"]["transient_cycles"] + cfg["run"]["cycles"], cfg["measure"]["intruder_every"])
    written = int(attrs["cycles_done"]) // every
    if written < 1:
        return None
    # the frames' cycles k, 2 k, ... up to the last written, k fixed (intruder_every = 0 resolves by the run's length)
    cfg["run"]["transient_cycles"], cfg["run"]["cycles"], cfg["measure"]["intruder_every"] = 0, written * every, every
    return {"intruder_frames": frames[:, :written]}, cfg


def read_points(path: str, points):
    """(point, (observables, config)) of a result file (``points`` its count) or a stopped run."""
    if isinstance(points, dict):
        yield from sorted(points.items())
    else:
        for p in range(points):
            yield p, (read_observables(path, p), read_point_config(path, p))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="validation/segregation.py", description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="mixture result files (warpgran run configs/segregation/...)")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--figure", help="draw B(t), the late S(k) and the clusters' alignment against time of every "
                                     "point here (PNG)")
    ap.add_argument("--snapshot", help="draw the intruders of realisation 0 at the last frame of each point shown "
                                       "(--show) here (PNG)")
    ap.add_argument("--movie", help="a GIF of the intruders of realisation 0 of each point shown (--show), one GIF "
                                    "frame per --movie-every stored frames, from the first to the last")
    ap.add_argument("--movie-every", type=int, default=4, help="stored frames per GIF frame (default 4)")
    ap.add_argument("--gmap", help="draw g(r, alpha) of the late frames, all realisations, of each point shown "
                                   "(--show) here (PNG): a quarter disc, the shaking axis horizontal")
    ap.add_argument("--show", type=int, nargs="+", metavar="ROW",
                    help="rows of the table (0, 1, ...) that --snapshot, --movie and --gmap draw; default the first four")
    ap.add_argument("--checkpointed", action="store_true",
                    help="a run directory's unfinished points of one task with a checkpoint too, up to its last "
                         "frame (an interim look at a run in progress)")
    ap.add_argument("--pair", nargs="+", default=[],
                    help="free-pair result files: each mixture point is compared with the free pair of its "
                         "(phi, A0, Lambda_y, mass), g(r, alpha) against g_2 = exp(-U / k_B T_eff)")
    args = ap.parse_args(argv)
    try:
        pairs = free_pairs(args.pair)
        sources = [(path, stopped_run(path, args.checkpointed) if path.endswith(".run") else check_result(path, "RESULT"))
                   for path in args.results]  # every file before any work
    except (InputFileError, CorruptFile, ManifestMismatch) as e:
        ap.error(str(e))
    if args.movie_every < 1:
        ap.error(f"--movie-every {args.movie_every}: expected a whole number >= 1")
    rows, shots, maps = [], [], []
    for path, points in sources:
        for p, (obs, cfg) in read_points(path, points):
            if "intruder_frames" not in obs:
                continue
            if obs["intruder_frames"].shape[1] < MIN_FRAMES:  # an early and a late third need 3 frames
                print(f"segregation: {shown(path)}: point {p} has {obs['intruder_frames'].shape[1]} frame(s), "
                      f"fewer than {MIN_FRAMES}: left out", file=sys.stderr)
                continue
            row = {"file": shown(path), "point": p, **point_summary(obs["intruder_frames"], cfg)}
            if (args.snapshot or args.movie or args.gmap) and (len(rows) in args.show if args.show else len(shots) < 4):
                shots.append((row, obs["intruder_frames"][0], cfg["inclusions"]["diameter"]))
                if args.gmap:  # the map's numbers go into the JSON beside the picture
                    gm = g_map(obs["intruder_frames"], cfg)
                    row["g_map"] = {k: gm[k].tolist() for k in ("r_edges", "alpha_edges", "g", "counts")}
                    maps.append((row, gm))
            key = (cfg["grains"]["phi"], cfg["drive"]["A0"], cfg["noise"]["Lambda_y"], cfg["inclusions"]["mass"])
            if key in pairs:
                row["pair_additivity"] = additivity_summary(obs["intruder_frames"], cfg, pairs[key])
            rows.append(row)
    if args.show and max(args.show) >= len(rows) or args.show and min(args.show) < 0:
        ap.error(f"--show {' '.join(map(str, args.show))}: the table has rows 0 to {len(rows) - 1}")
    print(f"{'phi':>5} {'f':>5} {'A0':>5} {'L':>5} {'N_I':>5} {'R':>3} {'cycles':>6}  {'B late':>15} {'grows':>5} "
          f"{'B_max late':>15} {'spacing':>13} {'<s>':>5} {'align':>13} {'g along/across':>15}  verdict")
    for r in rows:
        b, bm, sp, g = r["B"], r["B_max"], r["spacing"], r["g_contact"]
        print(f"{r['phi']:5.2f} {r['area_fraction']:5.2f} {r['A0']:5.2f} {r['L']:5.0f} {r['n_intruders']:5d} "
              f"{r['realisations']:3d} {r['last_cycle']:6d}  {b['late']:+7.3f} +- {b['late_err']:.3f} "
              f"{'yes' if b['still_growing'] else 'no':>5} {bm['late']:+7.3f} +- {bm['late_err']:.3f} "
              f"{sp['late']:6.1f} +- {sp['late_err']:4.1f} {r['clusters']['mean_size_by_intruder']:5.2f} "
              f"{r['clusters']['alignment'][0]:+6.3f}+-{r['clusters']['alignment'][1]:.3f} "
              f"{g['along'][0]:7.2f}/{g['across'][0]:<7.2f}  {r['verdict']}")
    for r in rows:
        sp = r["spectrum"]
        print(f"  point {r['point']} ({r['file']}), late S(k) on the axes, k = 2 pi n / L: n, spacing L/n, "
              "S(k e_x), S(k e_y), their difference in s.e.")
        for n, lam, a, c, d in zip(sp["n"], sp["spacing"], sp["k_along"], sp["k_across"], sp["along_minus_across"]):
            print(f"    {n:2d} {lam:6.1f}  {a[0]:8.2f} +- {a[1]:6.2f}  {c[0]:8.2f} +- {c[1]:6.2f}  "
                  f"{d[0] / d[1] if d[1] > 0 else math.nan:+6.1f}")
    for r in rows:
        c = r["clusters"]
        at = np.unique(np.geomspace(1, len(c["history_cycles"]), 8).astype(int) - 1)
        print(f"  point {r['point']} ({r['file']}), the clusters against time: cycle, alignment <cos 2 theta>, "
              f"mean size; across the shaking from cycle {c['across_from']}; at the last frame a connected band "
              f"(no grain between intruders) spans the box across the shaking in {c['spanning_across']} of "
              f"{r['realisations']} realisations, along it in {c['spanning_along']}; in half of them from cycle "
              f"{c['closed_from']}")
        print("    " + "  ".join(f"{c['history_cycles'][i]}: {c['alignment_t'][i]:+.2f} +- {c['alignment_t_err'][i]:.2f}"
                                 f" ({c['mean_size_t'][i]:.1f})" for i in at))
    for r in rows:
        c = r.get("coarsening")
        if c:
            reach = "; ".join(f"{x:g} at {_cycles(p)} (log law {_cycles(q)})"
                              for x, p, q in zip(c["targets"], c["power_reach"], c["log_reach"]))
            print(f"  point {r['point']} ({r['file']}), the spacing over cycles {c['t_min']:g} to {c['t_max']:g}: "
                  f"l ~ t^({c['alpha']:.3f} +- {c.get('alpha_err', math.nan):.3f}); it would reach {reach}")
    for r in rows:
        a = r.get("pair_additivity")
        if a:
            part = "no ring parts" if a["parting_r"] is None else f"parts from r = {a['parting_r']:g}"
            print(f"  point {r['point']} against the free pair ({a['free_pair']}): chi^2 {a['chi2']:.1f} for "
                  f"{a['dof']} bins (p = {a['p']:.2g}), {part}; contact g along/across "
                  f"{a['contact_mix'][0]:.2f}/{a['contact_mix'][-1]:.2f} (pair {a['contact_pair'][0]:.2f}/"
                  f"{a['contact_pair'][-1]:.2f})")
    if args.json:
        words = [shown(a) if Path(a).exists() or a in (args.json, args.figure) else a
                 for a in (argv if argv is not None else sys.argv[1:])]
        Path(args.json).write_text(json.dumps({"command": " ".join(["python", "validation/segregation.py", *words]),
                                               "points": rows}, indent=1) + "\n")
    if args.figure and rows:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(13.0, 4.8), layout="constrained")
        ax, axs, axc = fig.subplots(1, 3)
        for r in rows:
            lab = (f"$\\phi$ = {r['phi']:g}, f = {r['area_fraction']:g}, $A_0$ = {r['A0']:g}, "
                   f"$\\Lambda_y$ = {r['Lambda_y']:g}, M = {r['mass']:g}, L = {r['L']:g}, R = {r['realisations']}")
            line, = ax.plot(r["cycles"], r["B_t"], label=lab)
            for key, ls in (("B_t", "-"), ("B_max_t", "--")):
                if key == "B_max_t":
                    ax.plot(r["cycles"], r[key], ls, color=line.get_color())
                lo = np.array(r[key]) - np.array(r[key + "_err"])
                hi = np.array(r[key]) + np.array(r[key + "_err"])
                ax.fill_between(r["cycles"], lo, hi, color=line.get_color(), alpha=0.2, lw=0)
            c = r["clusters"]
            axc.errorbar(c["history_cycles"], c["alignment_t"], yerr=c["alignment_t_err"], fmt="o-", ms=2,
                         capsize=1.5, color=line.get_color())
            sp = r["spectrum"]
            for key, mk in (("k_along", "o"), ("k_across", "s")):
                v = np.array(sp[key])
                axs.errorbar(sp["n"], v[:, 0], yerr=v[:, 1], fmt=mk + ("-" if key == "k_along" else ":"),
                             color=line.get_color(), ms=3, capsize=2, mfc="none" if key == "k_across" else None)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xlabel(r"time [tray cycles $\tau$]")
        ax.set_ylabel(r"band order: $B$ (smallest $k$, solid), $B_\max$ ($n \leq 8$, dashed)")
        axs.axhline(1.0, color="0.5", lw=0.8)
        axs.set_xlabel(r"$n$ ($k = 2\pi n / L$)")
        axs.set_ylabel(r"late $S(k)$: $k \parallel e_x$ (circles), $k \parallel e_y$ (squares)")
        axs.set_yscale("log")
        axc.axhline(0.0, color="0.5", lw=0.8)
        axc.set_xscale("log")
        axc.set_xlabel(r"time [tray cycles $\tau$]")
        axc.set_ylabel(r"cluster alignment $\langle\cos 2\theta\rangle$ (+1 along, -1 across)")
        fig.legend(loc="outside lower center", fontsize=6, ncols=1,
                   title="bands: standard error across realisations", title_fontsize=6)
        fig.savefig(args.figure, dpi=150)
    if args.gmap and maps:
        _draw_g_maps(maps).savefig(args.gmap, dpi=150)
    if args.snapshot and shots:
        fig = _intruder_figure(shots)
        for ax, (r, x, diam) in zip(fig.axes, shots):
            _draw_intruders(ax, r, x[-1], diam, r["last_cycle"])
        fig.savefig(args.snapshot, dpi=150)
    if args.movie and shots:
        from warpgran.tools.snapshot import save_gif

        fig = _intruder_figure(shots)
        stored = range(0, min(x.shape[0] for _, x, _ in shots), args.movie_every)

        def draw_frame(i):
            t = stored[i]
            for ax, (r, x, diam) in zip(fig.axes, shots):
                ax.clear()
                _draw_intruders(ax, r, x[t], diam, r["cycles"][t])

        save_gif(args.movie, fig, len(stored), draw_frame)
    return 0


#: the g(r, alpha) maps' grid: rings of 0.125 sigma_g out to 4 intruder diameters, 10-degree angle bins
GMAP_DR, GMAP_N_ALPHA, GMAP_DIAMETERS = 0.125, 9, 4.0


def g_map(frames: np.ndarray, cfg: dict) -> dict:
    """g(r, alpha) of the intruders over the late third of the frames of every realisation
    (:func:`pair_correlation` on :data:`GMAP_DR` rings and :data:`GMAP_N_ALPHA` angle bins, out
    to :data:`GMAP_DIAMETERS` intruder diameters or L / 2)."""
    L, sigma = cfg["box"]["L"], cfg["inclusions"]["diameter"]
    R, T = frames.shape[:2]
    late = max(1, T // 3)
    return pair_correlation(frames[:, -late:].reshape(R * late, *frames.shape[2:]), L,
                            r_max=min(GMAP_DIAMETERS * sigma, L / 2), dr=GMAP_DR, n_alpha=GMAP_N_ALPHA)


def _draw_g_maps(maps):
    """A quarter disc of g(r, alpha) per shown point (alpha from the shaking axis, on a log scale)."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3.6 * len(maps) + 1.0, 4.4), layout="constrained")
    top = max(float(np.nanmax(g["g"])) for _, g in maps)
    norm = LogNorm(vmin=0.1, vmax=max(top, 1.0))
    for i, (r, g) in enumerate(maps):
        ax = fig.add_subplot(1, len(maps), i + 1, projection="polar")
        a, rr = np.meshgrid(g["alpha_edges"], g["r_edges"])
        mesh = ax.pcolormesh(a, rr, np.where(g["g"] > 0, g["g"], np.nan), norm=norm, cmap="magma", shading="flat")
        ax.set_thetamin(0.0)
        ax.set_thetamax(90.0)
        ax.set_title(f"$\\phi$ = {r['phi']:g}, f = {r['area_fraction']:g}, $A_0$ = {r['A0']:g}, M = {r['mass']:g}\n"
                     f"L = {r['L']:g}, R = {r['realisations']}, late third of {r['last_cycle']} cycles", fontsize=7, pad=16)
        ax.tick_params(labelsize=6)
    fig.supxlabel(r"radius $r$ [$\sigma_g$]; angle $\alpha$ from the shaking axis (0$^\circ$: along it)", fontsize=8)
    fig.colorbar(mesh, ax=fig.axes, shrink=0.8, label=r"intruders' $g(r, \alpha)$ (1: ideal gas)")
    return fig


def _intruder_figure(shots):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * len(shots), 4.6), layout="constrained")
    fig.subplots(1, len(shots), squeeze=False)
    return fig


def _draw_intruders(ax, r: dict, x: np.ndarray, diam: float, cycle):
    """Realisation 0's intruders ``x`` (N_I, 2) of table row ``r`` at ``cycle``, to scale."""
    from matplotlib.collections import EllipseCollection

    ax.add_collection(EllipseCollection(diam, diam, 0.0, units="xy", offsets=x, offset_transform=ax.transData,
                                        facecolors="tab:orange", edgecolors="k", linewidths=0.3))
    ax.set_xlim(0, r["L"])
    ax.set_ylim(0, r["L"])
    ax.set_aspect("equal")
    ax.set_xlabel(r"$x$ [$\sigma_g$] (shaking axis)")
    ax.set_ylabel(r"$y$ [$\sigma_g$]")
    ax.set_title(f"{r['file']}: point {r['point']}, realisation 0, cycle {cycle:g}\n"
                 f"f = {r['area_fraction']:g}, $A_0$ = {r['A0']:g}, M = {r['mass']:g}, $\\Lambda_y$ = {r['Lambda_y']:g}, "
                 f"B = {r['B']['late']:+.2f}, $B_\\max$ = {r['B_max']['late']:+.2f} (late, all)", fontsize=7)


if __name__ == "__main__":
    sys.exit(main())
