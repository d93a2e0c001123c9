"""Scenes (warpgran.engine.scene): a mixture's intruders placed at random without overlap, the
grains around them, everything from (config, realisation index) alone."""

import math

import numpy as np
from warpgran.config.loading import load_config
from warpgran.engine.scene import MIXTURE_GAP, _clear_of, build_scene, random_sequential
from warpgran.engine.space import minimum_image_np


def _mixture(*more, L=32.0):
    return load_config(None, ["inclusions.mode=mixture", f"box.L={L}", *more])


def _pair_distances(x, L):
    i, j = np.triu_indices(len(x), k=1)
    return np.linalg.norm(minimum_image_np(x[i] - x[j], L), axis=1)


def test_random_sequential_keeps_its_spacing_across_the_edges():
    rng = np.random.default_rng(4)
    x = random_sequential(300, 1.55, 40.0, rng)
    assert x.shape == (300, 2) and np.all((x >= 0) & (x < 40.0))
    assert _pair_distances(x, 40.0).min() >= 1.55  # brute force over every pair, minimum image


def test_random_sequential_is_uniform():
    # at a low fraction the points are close to an ideal gas: each of 16 cells of the box holds
    # 1/16 of the 64000 points, a multinomial count with sd sqrt(n p (1-p)); 5 sd bound
    rng = np.random.default_rng(5)
    x = np.concatenate([random_sequential(40, 1.55, 32.0, rng) for _ in range(1600)])
    counts = np.histogram2d(x[:, 0], x[:, 1], bins=4, range=[[0, 32], [0, 32]])[0].ravel()
    n, p = len(x), 1 / 16
    assert np.all(np.abs(counts - n * p) < 5 * math.sqrt(n * p * (1 - p)))


def test_mixture_scene_places_every_intruder_first_and_apart():
    cfg = _mixture("inclusions.area_fraction=0.2", "grains.phi=0.75")
    s = build_scene(cfg, 3)
    assert s.n_incl == cfg.n_inclusions and s.n == cfg.n_inclusions + cfg.n_grains
    incl = slice(0, s.n_incl)
    assert np.all(s.diameter[incl] == 1.5) and np.all(s.mass[incl] == 50.0) and np.all(s.tray[incl] == 0)
    assert np.all(s.gamma[incl] == cfg.inclusions.gamma) and np.all(s.tray[s.n_incl:] == 1)
    assert _pair_distances(s.x[incl], cfg.box.L).min() >= 1.5 + MIXTURE_GAP
    # grains start on lattice sites clear of every intruder, jittered by at most 0.05 of the
    # lattice spacing in each coordinate: their centres lie beyond 0.5 (1.5 + 1 - p) less that
    grains = s.x[s.n_incl:]
    d = np.linalg.norm(minimum_image_np(grains[:, None, :] - s.x[None, incl, :], cfg.box.L), axis=-1)
    spacing = cfg.box.L / math.sqrt(len(grains))
    assert d.min() > 0.5 * (1.5 + 0.9) - 0.05 * math.sqrt(2) * 1.5 * spacing


def test_mixture_scene_depends_on_seed_and_index_only():
    cfg = _mixture("inclusions.number=40")
    a, b = build_scene(cfg, 2), build_scene(cfg, 2)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x[:40], build_scene(cfg, 5).x[:40])


def test_the_tree_and_the_loop_clear_the_same_sites():
    rng = np.random.default_rng(6)
    L = 20.0
    sites = rng.uniform(0, L, (2000, 2))
    X = rng.uniform(0, L, (12, 2))
    loop = np.ones(len(sites), dtype=bool)
    for Xc in X:
        loop &= np.linalg.norm(minimum_image_np(sites - Xc, L), axis=1) > 1.2
    np.testing.assert_array_equal(_clear_of(sites, X, 1.2, L), loop)
