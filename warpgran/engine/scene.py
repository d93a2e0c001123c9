"""Initial conditions, built on the host from (config, realisation index) alone.

A scene is the particles of one realisation: inclusions first (indices 0 and 1, or 0, or a
mixture's N_I intruders), then the N grains. Grain diameters are i.i.d. uniform on [1 - p, 1 + p], masses sigma^3, drags
gamma_s sigma^2 (docs/model.md). Grains start on a jittered triangular lattice with more sites than
grains (vacancies chosen at random) and no site inside an inclusion; the simulation then removes
the remaining overlaps by a short soft relaxation on the device (:meth:`Simulation.relax`), with
the inclusions held in place. Velocities start at zero.

The scene's random numbers come from ``SeedSequence(seed, spawn_key=(index, SCENE_STREAM))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.loading import Config
from ..config.sections import SLOT_KEYS
from .libm import cube
from .space import minimum_image_np, wrap_np

SCENE_STREAM = 0


@dataclass(frozen=True)
class SceneState:
    """One realisation's particles (host arrays, float64).

    Attributes: ``x`` positions (n, 2) [sigma_g]; ``diameter`` (n,) [sigma_g]; ``mass`` (n,) [m0];
    ``gamma`` drag coefficient (n,) [m0/tau]; ``tray`` 1 for grains (drag to the tray), 0 for
    inclusions (drag to the lab frame); ``n_incl`` the number of inclusions (first rows).
    """

    x: np.ndarray
    diameter: np.ndarray
    mass: np.ndarray
    gamma: np.ndarray
    tray: np.ndarray
    n_incl: int

    @property
    def n(self) -> int:
        return len(self.diameter)


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """The scene's random generator for realisation ``index``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, SCENE_STREAM)))


def inclusion_positions(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Inclusion centres (n_incl, 2), centred in the box.

    ``fixed``: r = X_a - X_b has length d + diameter at angle alpha to e_x; ``free``: d uniform in
    [d_min, d_max] and alpha uniform in [0, 2 pi) (``start = "gap"``), or r uniform over the
    periodic box's minimum-image square [-L/2, L/2)^2 with |r| >= diameter + d_min
    (``start = "area"``, by rejection: the ideal-gas distribution of r, flat at P(inf) = 1/L^2);
    ``single``: the box centre; ``mixture``: ``cfg.n_inclusions`` centres uniform in the box,
    none closer than ``diameter + MIXTURE_GAP`` to another (:func:`random_sequential`).
    Positions wrapped into [0, L).
    """
    inc, L = cfg.inclusions, cfg.box.L
    centre = np.array([L / 2.0, L / 2.0])
    if inc.mode == "mixture":
        return random_sequential(cfg.n_inclusions, inc.diameter + MIXTURE_GAP, L, rng)
    if inc.mode == "single":
        return centre[None, :].copy()
    if inc.mode == "fixed":
        d, alpha = inc.d, inc.alpha
    elif inc.mode == "free" and inc.start == "area":
        while True:  # accepts with probability 1 - pi (d_min + diameter)^2 / L^2 > 1 - pi / 4
            r = rng.uniform(-L / 2.0, L / 2.0, size=2)
            if math.hypot(*r) >= inc.diameter + inc.d_min:
                return wrap_np(np.stack([centre + 0.5 * r, centre - 0.5 * r]), L)
    elif inc.mode == "free":
        d = rng.uniform(inc.d_min, inc.d_max)
        alpha = rng.uniform(0.0, 2.0 * math.pi)
    else:
        return np.zeros((0, 2))
    r = d + inc.diameter
    half = 0.5 * r * np.array([math.cos(alpha), math.sin(alpha)])
    return wrap_np(np.stack([centre + half, centre - half]), L)


#: the smallest surface gap between a mixture's intruders at the start [sigma_g]: room for no
#: contact force on the first step
MIXTURE_GAP = 0.05


def random_sequential(n: int, spacing: float, L: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform in the periodic box, none closer than ``spacing`` to another (minimum
    image): random sequential addition, each point drawn until it lands clear of those placed.

    Cells of side at least ``spacing`` keep each test to the nine cells around a point. Random
    sequential addition of discs jams near an area fraction of 0.547; the config keeps a mixture
    below :data:`warpgran.config.limits.MAX_INTRUDER_FRACTION`, where a point is placed within a
    few dozen draws.
    """
    cells = max(1, int(L // spacing))
    width = L / cells
    members: dict[tuple[int, int], list[int]] = {}
    pts = np.empty((n, 2))
    placed = draws = 0
    while placed < n:
        if draws > 10_000 * (n + 1):  # pragma: no cover - the config's bound makes this unreachable
            raise ValueError(f"no room for {n} discs of spacing {spacing} in a box of side {L}")
        p = rng.uniform(0.0, L, size=2)
        draws += 1
        cx, cy = int(p[0] // width) % cells, int(p[1] // width) % cells
        near = [j for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                for j in members.get(((cx + dx) % cells, (cy + dy) % cells), ())]
        if near:
            d = minimum_image_np(pts[near] - p, L)
            if np.min(np.einsum("ij,ij->i", d, d)) < spacing * spacing:
                continue
        pts[placed] = p
        members.setdefault((cx, cy), []).append(placed)
        placed += 1
    return pts


def _clear_of(sites: np.ndarray, X: np.ndarray, radius: float, L: float) -> np.ndarray:
    """Which lattice sites lie farther than ``radius`` from every inclusion centre of ``X``
    (minimum image): one distance array per inclusion for a pair, a tree for a mixture's many."""
    if len(X) <= 2:
        ok = np.ones(len(sites), dtype=bool)
        for Xc in X:
            ok &= np.linalg.norm(minimum_image_np(sites - Xc, L), axis=1) > radius
        return ok
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(wrap_np(X, L), boxsize=L).query(wrap_np(sites, L), k=1)
    return dist > radius


def _lattice(L: float, n_sites: int) -> np.ndarray:
    """A periodic triangular lattice of at least ``n_sites`` sites in the square box.

    Rows are an even number apart (so the stagger is periodic); among the row and column counts
    with enough sites, the one closest to an undistorted lattice (row spacing sqrt(3)/2 of the
    column spacing) with the fewest extra sites is chosen.
    """
    best = None
    a0 = math.sqrt(2.0 * L * L / (math.sqrt(3.0) * n_sites))
    r0 = L / (a0 * math.sqrt(3.0) / 2.0)
    for n_row in range(max(2, 2 * int(r0 / 2) - 4), 2 * int(r0 / 2) + 8, 2):
        n_col = max(1, int(math.ceil(n_sites / n_row)))
        ax, ay = L / n_col, L / n_row
        distortion = abs(ay / (ax * math.sqrt(3.0) / 2.0) - 1.0)
        score = distortion + 0.5 * (n_col * n_row - n_sites) / n_sites
        if best is None or score < best[0]:
            best = (score, n_col, n_row)
    _, n_col, n_row = best
    ax, ay = L / n_col, L / n_row
    i, j = np.meshgrid(np.arange(n_col), np.arange(n_row), indexing="xy")
    xs = (i + 0.5 * (j % 2)) * ax
    ys = j * ay + 0.5 * ay
    return np.stack([xs.ravel(), ys.ravel()], axis=-1)


def build_scene(cfg: Config, index: int) -> SceneState:
    """Particles of realisation ``index``: inclusions, then grains on a jittered lattice.

    The grains take a random draw of the lattice's free sites; ``scene.numbering`` says in which
    order they are indexed: ``random`` (the draw's own order) or ``lattice`` (the same grains,
    diameters and jitter included, renumbered in the lattice's row-major order, so that
    neighbours are near in memory). The two are the same particles; the noise is keyed by
    index, so their trajectories differ bit for bit.
    """
    rng = scene_rng(cfg.run.seed, index)
    L = cfg.box.L
    p = cfg.grains.polydispersity
    N = cfg.n_grains
    inc = cfg.inclusions
    X = inclusion_positions(cfg, rng)
    sig = rng.uniform(1.0 - p, 1.0 + p, size=N) if p > 0 else np.ones(N)

    # keep lattice sites whose grain would not reach into an inclusion
    n_sites = N
    for _ in range(200):
        sites = _lattice(L, n_sites)
        ok = _clear_of(sites, X, 0.5 * (inc.diameter + 1.0 - p), L)
        if ok.sum() >= N:
            break
        n_sites = n_sites + max(1, (N - int(ok.sum())) // 2)
    else:  # pragma: no cover - config validation keeps the free area large enough
        raise ValueError(f"grains.phi = {cfg.grains.phi}: no room for {N} grains around the inclusions")
    free = np.flatnonzero(ok)
    chosen = rng.choice(free, size=N, replace=False)
    spacing = L / math.sqrt(len(sites))
    xg = sites[chosen] + rng.uniform(-0.05, 0.05, size=(N, 2)) * spacing
    xg = wrap_np(xg, L)
    if cfg.scene.numbering == "lattice":  # the same grains, renumbered in the lattice's row-major order
        order = np.argsort(chosen)
        xg, sig = xg[order], sig[order]

    n_incl = len(X)
    diameter = np.concatenate([np.full(n_incl, inc.diameter), sig])
    # [m0]; the C library's pow, not NumPy's SIMD one (warpgran.engine.libm)
    mass = np.concatenate([np.full(n_incl, inc.mass), cube(sig)])
    gamma = np.concatenate([np.full(n_incl, inc.gamma), cfg.substrate.gamma_s * sig**2])
    tray = np.concatenate([np.zeros(n_incl), np.ones(N)])
    x = np.concatenate([X.reshape(-1, 2), xg])
    return SceneState(x=x, diameter=diameter, mass=mass, gamma=gamma, tray=tray, n_incl=n_incl)


def batch_scenes(cfg: Config, indices, slot_configs=None, scenes=None) -> tuple[list[Config], list[SceneState]]:
    """The config and scene of every slot of a batch of realisations ``indices`` of ``cfg``.

    ``slot_configs`` (default ``cfg`` for every slot) may differ from ``cfg`` only in
    :data:`~warpgran.config.sections.SLOT_KEYS`; ``scenes`` (default :func:`build_scene` of each
    slot's config and realisation) must all have the same particle and inclusion counts.
    """
    slot_configs = list(slot_configs) if slot_configs is not None else [cfg] * len(indices)
    if len(slot_configs) != len(indices):
        raise ValueError("slot_configs and realisations differ in length")
    for c in {id(c): c for c in slot_configs if c is not cfg}.values():  # each point's config once
        key = cfg.first_difference(c, ignore=SLOT_KEYS)
        if key:
            raise ValueError(f"slot config differs from the batch's in {key} (only {', '.join(SLOT_KEYS)} "
                             f"may differ within a batch)")
    scenes = list(scenes) if scenes is not None else [build_scene(c, int(i)) for c, i in zip(slot_configs, indices)]
    if len(scenes) != len(indices):
        raise ValueError("scenes and realisations differ in length")
    if any(s.n != scenes[0].n or s.n_incl != scenes[0].n_incl for s in scenes):
        raise ValueError("all scenes of a batch must have the same particle and inclusion counts")
    return slot_configs, scenes


def pair_overlaps_np(x: np.ndarray, diameter: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
    """Every pair closer than the largest diameter, brute force on the host (a periodic k-d
    tree): ``(pairs (P, 2) of particle indices, overlap (sigma_i + sigma_j)/2 - r_ij (P,))``
    [sigma_g]; the overlap is negative for a pair near but not in contact."""
    from scipy.spatial import cKDTree

    xx = wrap_np(np.asarray(x, dtype=np.float64), L)
    pairs = cKDTree(xx, boxsize=L).query_pairs(float(np.max(diameter)), output_type="ndarray")
    d = minimum_image_np(xx[pairs[:, 0]] - xx[pairs[:, 1]], L)
    return pairs, 0.5 * (diameter[pairs[:, 0]] + diameter[pairs[:, 1]]) - np.linalg.norm(d, axis=1)


def max_overlap_np(x: np.ndarray, diameter: np.ndarray, L: float) -> float:
    """Largest overlap (sigma_i + sigma_j)/2 - r_ij over all pairs [sigma_g] (brute force, host)."""
    _, delta = pair_overlaps_np(x, diameter, L)
    return float(np.max(delta)) if delta.size else 0.0
