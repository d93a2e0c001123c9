"""Does the grains' index order cost a large system its speed? (issue 29 item 4)

    python validation/particle_order.py --device cuda:0 --L 128 256 512 1024 [--steps 400] [--json out.json]
    python validation/particle_order.py --L 128 --phi 0.6 --age 0 25 100 200   # how long the numbering lasts
    python validation/particle_order.py --device cuda:0 --config configs/segregation/bands_L128_decisive.toml \
        --realisations 16 --age 0 200 1000 --steps 2000   # the same for a production batch (sweep point 0)

On an H200 one realisation of 1e6 particles ran at 0.28 of the particle-step rate of a batch of
L = 32 realisations with as many particles, on the same HashGrid path (docs/benchmarks.md). The
hypothesis: ``scene.build_scene`` numbers the grains in random order (``rng.choice`` of lattice
sites), while the step kernel's threads run in the grid's cell order, so each thread gathers
its own state, its list row and its neighbours' positions from random places in the whole
system's arrays. In a batch those places lie within one realisation, which the caches hold.

This probe tests it without touching the engine. For each box side it builds realisation 0 of
the bed as the engine did until 2026-12-24 (``scene.numbering = "random"``), and beside it **the same configuration renumbered in space**. The
grains are put in the HashGrid's cell order (row-major over cells of the engine's
``GridLayout`` width, by x within a cell), with diameter, mass, drag and tray flag moved with
them and the inclusions kept first; and third, the same realisation built with
``scene.numbering = "lattice"`` (the fix on offer: the same grains numbered row by row of the
starting lattice, which the melt and relaxation then move a little). Then it times ``--steps``
steps of each on the HashGrid path, alternately, ``--repeats`` times after a warm-up, and prints
the particle-steps per second and their ratios to the random order.

With ``--census`` (and ``--config``, ``--age``) it counts instead of timing, device-independent:
:func:`gather_census` gives each particle's list length, each warp's longest list (the warp
walks as long as that) and the memory sectors a warp's neighbour gather touches, in the batch's
own order and re-sorted in cell order: whether the lists grow as the intruders gather, and how
much locality the numbering has lost, at each age.

With ``--age`` it asks instead how long ``scene.numbering = "lattice"`` lasts: it runs one
lattice-numbered realisation to each age in turn and times it there beside the same state
renumbered in cell order (velocities carried; a speed probe, not a continuation). With
``--config`` the aged probe runs a batch of ``--realisations`` of that config's first sweep
point instead (``--set`` overrides; ``--L`` and ``--phi`` do not apply): the L = 128 mixture ran
at half the bench's fresh-start rate in production, slowing over the run (docs/benchmarks.md,
"The mixture in production"), and this asks how much of that a periodic re-sort would win back.

The renumbered systems are the same physical state (the same set of particles; checked). Their
trajectories is not the same bit for bit, since the noise is keyed by particle index, so a faster
spatial order would be a change of the scene's numbering with golden files of its own. Speed
only: it measures, it decides nothing about the physics.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from warpgran.config.loading import load_config  # noqa: E402
from warpgran.config.sections import ConfigError  # noqa: E402
from warpgran.engine.neighbors import GridLayout  # noqa: E402
from warpgran.engine.options import EngineOptions  # noqa: E402
from warpgran.engine.faults import SimulationError  # noqa: E402
from warpgran.engine.scene import SceneState, build_scene  # noqa: E402
from warpgran.engine.space import minimum_image_np, wrap_np  # noqa: E402
from warpgran.ensemble.sweep import load_ensemble  # noqa: E402


def cell_order(x: np.ndarray, layout: GridLayout) -> np.ndarray:
    """Indices that sort positions ``x`` (n, 2) in [0, L) into row-major cell order of
    ``layout`` (cell row y, then cell column x, then x within the cell): the order of a
    HashGrid's cells, ``(cy dim_x + cx)``."""
    c = np.minimum((np.asarray(x) / layout.cell_width).astype(np.int64), layout.cells - 1)
    return np.lexsort((x[:, 0], c[:, 0], c[:, 1]))


def cell_permutation(scene: SceneState, layout: GridLayout) -> np.ndarray:
    """The particle order of :func:`spatially_numbered`: the inclusions first, as they are, then
    the grains in ``layout``'s cell order."""
    k = scene.n_incl
    return np.concatenate([np.arange(k), k + cell_order(scene.x[k:], layout)])


def spatially_numbered(scene: SceneState, layout: GridLayout) -> SceneState:
    """``scene`` with its grains renumbered in ``layout``'s cell order (inclusions stay first)."""
    perm = cell_permutation(scene, layout)
    return replace(scene, x=scene.x[perm], diameter=scene.diameter[perm], mass=scene.mass[perm],
                   gamma=scene.gamma[perm], tray=scene.tray[perm])


#: bytes of one particle's position in the step kernel's array (vec3 of float32) and of one
#: memory sector, the unit a GPU's loads are served in
POSITION_BYTES, SECTOR_BYTES = 12, 32
#: threads that load together (a warp)
WARP = 32


def gather_census(x: np.ndarray, diameter: np.ndarray, L: float, skin: float) -> dict:
    """What a warp's neighbour gather costs for positions ``x`` (n, 2) stored in this order,
    device-independent: the neighbours of each particle (centres closer than r_i + r_j + skin,
    minimum image, as the Verlet list), then, for each run of :data:`WARP` consecutive
    particles, the longest list (the warp walks as long as its longest) and the distinct
    :data:`SECTOR_BYTES`-byte sectors their neighbours' positions lie in (at
    :data:`POSITION_BYTES` a position). Returns the means over particles and warps, and the
    sectors per neighbour."""
    from scipy.spatial import cKDTree

    n = len(x)
    xw = wrap_np(np.asarray(x, dtype=np.float64), L)
    # the longest reach is sigma_max + skin; then each pair against its own r_i + r_j + skin
    pairs = cKDTree(xw, boxsize=L).query_pairs(float(diameter.max()) + skin, output_type="ndarray")
    d = minimum_image_np(xw[pairs[:, 1]] - xw[pairs[:, 0]], L)
    pairs = pairs[np.hypot(d[:, 0], d[:, 1]) < 0.5 * (diameter[pairs[:, 0]] + diameter[pairs[:, 1]]) + skin]
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])  # every pair in both particles' lists
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    length = np.bincount(i, minlength=n)
    warps = -(-n // WARP)
    longest = np.zeros(warps, dtype=np.int64)
    np.maximum.at(longest, np.arange(n) // WARP, length)
    sector = j * POSITION_BYTES // SECTOR_BYTES
    touched = np.unique((i // WARP) * (sector.max(initial=0) + 1) + sector)  # distinct (warp, sector)
    sectors = np.bincount(touched // (sector.max(initial=0) + 1), minlength=warps)
    return {"neighbours_mean": float(length.mean()), "warp_longest_mean": float(longest.mean()),
            "warp_sectors_mean": float(sectors.mean()),
            "sectors_per_neighbour": float(sectors.sum() / max(length.sum(), 1))}


def same_particles(a: SceneState, b: SceneState) -> bool:
    """Whether two scenes hold the same particles, in any order (rows of x, diameter, mass, gamma, tray)."""
    rows = [np.column_stack([s.x, s.diameter, s.mass, s.gamma, s.tray]) for s in (a, b)]
    return all(np.array_equal(r[np.lexsort(r.T[::-1])], rows[0][np.lexsort(rows[0].T[::-1])]) for r in rows[1:])


def prepared(cfg, scene, device: str, steps: int, relax: bool = True, v=None) -> tuple[object, int]:
    """A HashGrid-path simulation of ``scene`` (a :class:`SceneState`, or a list of them for a
    batch; relaxed first unless ``relax`` is False: a state taken from a running simulation)
    after a warm-up of two list intervals (compiles and captures), and ``steps`` rounded to whole
    list intervals. ``v`` (R, n, 2): the velocities to start from (else those of the relaxation,
    or rest)."""
    import warp as wp

    from warpgran.engine.simulation import Simulation

    scenes = list(scene) if isinstance(scene, (list, tuple)) else [scene]
    sim = Simulation(cfg, realisations=range(len(scenes)), device=device, scenes=scenes,
                     options=EngineOptions(path="hashgrid"), relax=relax)
    if v is not None:
        sim.set_state(v=v)
    S = sim.rebuild_every
    sim.run(steps=2 * S)
    wp.synchronize_device(sim.device)
    return sim, max(S, (steps // S) * S)


def timed(sim, steps: int) -> float:
    """Wall seconds of ``steps`` more steps of ``sim``."""
    import warp as wp

    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    wp.synchronize_device(sim.device)
    return time.perf_counter() - t0


def best_seconds(sims: dict, steps: int, repeats: int) -> dict:
    """Wall seconds of ``steps`` steps of each simulation in ``sims``, timed alternately
    ``repeats`` times, each its fastest (least disturbed) repeat."""
    best = dict.fromkeys(sims, math.inf)
    for _ in range(repeats):
        for name, sim in sims.items():
            try:
                best[name] = min(best[name], timed(sim, steps))
            except SimulationError as e:  # say which start stopped (the others are the same particles)
                raise SimulationError(f"the {name} order: {e}") from None
    return best


def aged_states(cfg, device: str, steps: int, ages, realisations: int):
    """A batch of ``realisations`` lattice-numbered realisations run to each of ``ages`` [cycles]
    in turn: yields ``(age, sim, scenes, x, steps)`` there, ``scenes`` the batch's own (their
    ``x`` the start's), ``x`` (R, n, 2) the positions now and ``steps`` the timing's whole list
    intervals (:func:`prepared`). What the consumer runs in between counts towards the next age."""
    lcfg = replace(cfg, scene=replace(cfg.scene, numbering="lattice"))
    lattice = [build_scene(lcfg, i) for i in range(realisations)]
    sim, steps = prepared(cfg, lattice, device, steps)
    done = 0
    for age in sorted(ages):
        if age > done:
            sim.run(cycles=age - done)
            done = age
        x = sim.x.numpy()[:, :2].astype(np.float64).reshape(realisations, -1, 2)
        before = sim.step
        yield age, sim, lattice, x, steps
        done += -(-(sim.step - before) // cfg.steps_per_cycle)  # the consumer's own steps, rounded up


def aged_rows(cfg, device: str, steps: int, repeats: int, ages, realisations: int = 1) -> list[dict]:
    """How long ``scene.numbering = "lattice"`` lasts: a batch of ``realisations`` lattice-numbered
    realisations run to each of ``ages`` [cycles] in turn, timed at each beside its own state
    (positions and velocities) with every realisation's grains renumbered in the grid's cell
    order (no relaxation; the noise is keyed by index, so a speed probe, not a continuation)."""
    layout = GridLayout.of(cfg)
    rows = []
    for age, sim, lattice, x, steps in aged_states(cfg, device, steps, ages, realisations):
        n = sum(s.n for s in lattice)
        v = sim.velocities()
        now = [replace(s, x=x[r]) for r, s in enumerate(lattice)]
        perms = [cell_permutation(s, layout) for s in now]
        evolved = [spatially_numbered(s, layout) for s in now]
        assert all(same_particles(s, e) for s, e in zip(now, evolved))
        fresh, _ = prepared(cfg, evolved, device, steps, relax=False, v=np.stack([v[r][p] for r, p in enumerate(perms)]))
        best = best_seconds({"lattice": sim, "cell": fresh}, steps, repeats)
        rate = {k: steps * n / v for k, v in best.items()}
        rows.append({"L": cfg.box.L, "realisations": realisations, "particles": n, "age_cycles": age,
                     "steps": steps, "seconds": best, "particle_steps_per_s": rate,
                     "ratio": rate["lattice"] / rate["cell"]})
        print(f"  {cfg.box.L:6.0f} {n:9d} {age:8d}  {rate['lattice']:13.3e}  {rate['cell']:13.3e}  "
              f"{rate['lattice'] / rate['cell']:14.2f}", flush=True)
    return rows


def census_rows(cfg, device: str, ages, realisations: int = 1) -> list[dict]:
    """:func:`gather_census` of a lattice-numbered batch aged to each of ``ages`` [cycles], in its
    own order and re-sorted in cell order, averaged over the realisations (no timing: what the
    order costs a gather, and whether the lists grow as the intruders gather)."""
    layout = GridLayout.of(cfg)
    rows = []
    for age, _, lattice, x, _ in aged_states(cfg, device, 1, ages, realisations):
        row = {"L": cfg.box.L, "realisations": realisations, "age_cycles": age}
        for name in ("lattice", "cell"):
            cs = []
            for r, s in enumerate(lattice):
                now = replace(s, x=x[r])
                if name == "cell":
                    now = spatially_numbered(now, layout)
                cs.append(gather_census(now.x, now.diameter, cfg.box.L, cfg.neighbors.skin))
            row[name] = {k: float(np.mean([c[k] for c in cs])) for k in cs[0]}
        rows.append(row)
        a, b = row["lattice"], row["cell"]
        print(f"  {cfg.box.L:6.0f} {age:8d}  {a['neighbours_mean']:10.2f} {a['warp_longest_mean']:10.2f}  "
              f"{a['warp_sectors_mean']:9.1f} {b['warp_sectors_mean']:9.1f}  "
              f"{a['warp_sectors_mean'] / b['warp_sectors_mean']:8.2f}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="validation/particle_order.py", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="warp device (default cpu)")
    ap.add_argument("--L", type=float, nargs="+", default=[64.0, 128.0], help="box sides [sigma_g]")
    ap.add_argument("--phi", type=float, default=0.75, help="grains.phi (default 0.75, as bench_large)")
    ap.add_argument("--steps", type=int, default=200, help="timed steps a repeat (default 200)")
    ap.add_argument("--repeats", type=int, default=3, help="alternating timings of each order (default 3)")
    ap.add_argument("--age", type=int, nargs="+", metavar="CYCLES",
                    help="instead: run a lattice-numbered realisation to these ages [cycles] and time it at "
                         "each beside its state renumbered in cell order (how long the numbering lasts)")
    ap.add_argument("--config", help="with --age: a config whose first sweep point the aged batch runs "
                                     "(instead of the bed at --L and --phi)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="with --config: an override (repeatable)")
    ap.add_argument("--realisations", type=int, default=1, help="with --config: the batch's realisations (default 1)")
    ap.add_argument("--census", action="store_true",
                    help="with --config and --age: count instead of timing (gather_census: the lists' lengths "
                         "and the memory sectors a warp's gather touches, in the batch's order and in cell order)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    if args.census and (args.config is None or args.age is None):
        ap.error("--census: only with --config and --age")
    if args.config is not None and args.age is None:
        ap.error("--config: only with --age (the aged batch of a production config)")
    if args.realisations < 1:
        ap.error(f"--realisations {args.realisations}: expected a whole number >= 1")
    if args.steps < 1 or args.repeats < 1:
        ap.error(f"--steps {args.steps} --repeats {args.repeats}: expected whole numbers >= 1")
    if args.age is not None and min(args.age) < 0:
        ap.error(f"--age {min(args.age)}: expected cycles >= 0")
    import warp as wp

    from warpgran.ensemble.arguments import quiet_warp

    quiet_warp()
    wp.init()
    rows = []
    print(f"# validation/particle_order.py on {args.device} ({wp.get_device(args.device).name}), warp {wp.__version__}, "
          f"{'' if args.config else f'phi = {args.phi}, '}HashGrid path, "
          f"{f'{args.realisations} realisations' if args.config else 'one realisation'}, {args.steps} steps x {args.repeats}")
    if args.age is not None and not args.census:
        print(f"# {'L':>6} {'particles':>9} {'age':>8}  {'lattice order':>13}  {'renumbered':>13}  "
              f"{'lattice / cell':>14}")
    elif args.age is None:
        print(f"# {'L':>6} {'particles':>9}  {'random order':>13}  {'cell order':>13}  {'lattice order':>13}  "
              f"{'cell / random':>13}  {'lattice / random':>16}")
    if args.config is not None:
        try:
            point = load_ensemble(args.config, args.set + [f"run.realisations={args.realisations}"]).points[0]
        except (ConfigError, OSError) as e:
            ap.error(f"--config {args.config}: {e}")
        cfg = point.cfg
        print(f"# {args.config}, sweep point 0 ({point.label or 'no sweep'}), {args.realisations} realisations")
        if args.census:
            print(f"# {'L':>6} {'age':>8}  {'neighbours':>10} {'warp max':>10}  {'sectors':>9} {'re-sorted':>9}  "
                  f"{'ratio':>8}   (a particle's list; a warp's longest; a warp's 32-byte sectors)")
            rows = census_rows(cfg, args.device, args.age, args.realisations)
        else:
            rows = aged_rows(cfg, args.device, args.steps, args.repeats, args.age, args.realisations)
        args.L = []
    for L in args.L:
        try:
            # the random numbering (the default until 2026-12-24) is the reference column
            cfg = load_config(None, [f"box.L={L}", f"grains.phi={args.phi}", "inclusions.mode=none",
                                     "run.realisations=1", "scene.numbering=random"])
        except ConfigError as e:
            ap.error(str(e))
        if args.age is not None:
            rows += aged_rows(cfg, args.device, args.steps, args.repeats, args.age)
            continue
        scene = build_scene(cfg, 0)
        ordered = spatially_numbered(scene, GridLayout.of(cfg))
        lattice = build_scene(replace(cfg, scene=replace(cfg.scene, numbering="lattice")), 0)
        assert same_particles(scene, ordered) and same_particles(scene, lattice)
        scenes = {"random": scene, "cell": ordered, "lattice": lattice}
        sims = {}
        try:
            for name, s in scenes.items():
                try:
                    sims[name], steps = prepared(cfg, s, args.device, args.steps)
                except SimulationError as e:
                    raise SimulationError(f"the {name} order: {e}") from None
            best = best_seconds(sims, steps, args.repeats)
        except SimulationError as e:  # a start that stops is a row of its own; the next L still runs
            print(f"  {L:6.0f} {scene.n:9d}  stopped: {e}", flush=True)
            rows.append({"L": L, "particles": scene.n, "stopped": str(e)})
            continue
        n = scene.n
        rate = {k: steps * n / v for k, v in best.items()}
        rows.append({"L": L, "particles": n, "steps": steps, "seconds": best, "particle_steps_per_s": rate,
                     "ratio": rate["cell"] / rate["random"], "ratio_lattice": rate["lattice"] / rate["random"]})
        print(f"  {L:6.0f} {n:9d}  {rate['random']:13.3e}  {rate['cell']:13.3e}  {rate['lattice']:13.3e}  "
              f"{rate['cell'] / rate['random']:13.2f}  {rate['lattice'] / rate['random']:16.2f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"creator": "validation/particle_order.py", "device": args.device,
                                               "device_name": wp.get_device(args.device).name, "warp": wp.__version__,
                                               "argv": sys.argv, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
