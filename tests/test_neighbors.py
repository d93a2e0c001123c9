"""The periodic grouped HashGrid finds exactly the brute-force pairs, per realisation."""

import numpy as np
import warp as wp

from conftest import tiny
from warpgran.engine.simulation import Simulation
from warpgran.engine.neighbors import brute_force_pairs, neighbor_list_kernel


def _edge_heavy_positions(rng, n, L):
    # a third of the particles within 1 of an edge, some in each corner: the periodic seams
    x = rng.uniform(0, L, size=(n, 2))
    k = n // 3
    x[:k] = rng.uniform(-1, 1, size=(k, 2)) % L
    x[k:2 * k, 0] = rng.uniform(-1, 1, size=k) % L
    corners = np.array([[0.01, 0.02], [L - 0.03, 0.01], [0.02, L - 0.01], [L - 0.02, L - 0.04]])
    x[2 * k:2 * k + 4] = corners
    return x


def test_grid_pairs_equal_brute_force_across_edges_and_realisations(device):
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=0.5", "run.realisations=3", "grains.phi=0.5", L=9.0)
    sim = Simulation(cfg, device=device, relax=False)
    rng = np.random.default_rng(5)
    x = _edge_heavy_positions(rng, sim.n, cfg.box.L)
    # identical coordinates in every realisation: a leak between groups would multiply the counts
    sim.set_state(x=np.broadcast_to(x, (sim.R, sim.n, 2)))
    sim._rebuild()
    count = wp.zeros(sim.R * sim.n, dtype=wp.int32, device=sim.device)
    nbr = wp.zeros((64, sim.R * sim.n), dtype=wp.int32, device=sim.device)
    order = wp.zeros(sim.R * sim.n, dtype=wp.int32, device=sim.device)
    foreign = wp.zeros(sim.R * sim.n, dtype=wp.int32, device=sim.device)
    status = wp.zeros(8, dtype=wp.int32, device=sim.device)
    p = sim._params["run"]
    # cut = 0: the list of pairs in contact, compared with brute force (the engine uses cut = skin)
    wp.launch(neighbor_list_kernel(sim.scalar), dim=sim.R * sim.n, device=sim.device,
              inputs=[sim.grid.id, sim.x, sim.radius, p.reach_extra, sim.scalar(0.0), p.L, sim.n, sim.n_incl, 0],
              outputs=[count, nbr, order, foreign, status])
    count, nbr = count.numpy(), nbr.numpy().T
    assert status.numpy()[0] == 0
    # the thread order is a permutation (every particle stepped once), and each list ascends (the
    # force sum's order does not depend on the grid's cell order)
    assert np.array_equal(np.sort(order.numpy()), np.arange(sim.R * sim.n))
    for i in range(sim.R * sim.n):
        assert np.all(np.diff(nbr[i, :count[i]]) > 0)
    assert foreign.numpy().sum() == 0, "a query was handed another realisation's particles"
    assert count.max() <= nbr.shape[1]
    radius = sim.radius.numpy().astype(np.float64).reshape(sim.R, sim.n)
    xs = sim.positions()
    total = 0
    for g in range(sim.R):
        cutoff = radius[g][:, None] + radius[g][None, :]
        truth = brute_force_pairs(xs[g], cutoff, cfg.box.L)
        found = set()
        for j in range(sim.n):
            i = g * sim.n + j
            for k in nbr[i, :count[i]]:
                assert k // sim.n == g, "a query saw another realisation"
                kk = int(k) - g * sim.n
                found.add((min(j, kk), max(j, kk)))
        assert found == truth
        # pairs across the seams are present (the test would be weak without them)
        d = np.abs(xs[g][[a for a, _ in truth]] - xs[g][[b for _, b in truth]])
        assert np.any(d > cfg.box.L / 2), "no pair across a periodic edge"
        total += len(truth)
    assert total > 3 * sim.n / 2



def test_pinned_inclusions_never_touch_each_other_at_zero_gap():
    # d = 0 at alpha = pi/8: the float32 centre distance rounds to 1.4999989 < 1.5 (at 0 and pi/4
    # it rounds to >= 1.5), and with the intruders moving toward each other the dashpot term
    # gamma |v_n| = 66 made an inclusion-inclusion force before the fix. Free intruders at the
    # same geometry must still collide (the exclusion is for pinned ones only)
    import math

    for mode in ("fixed", "free"):
        over = [f"inclusions.mode={mode}", "grains.phi=0.2", "run.realisations=1"]
        if mode == "fixed":
            over += ["inclusions.d=0.0", f"inclusions.alpha={math.pi / 8}"]
        cfg = tiny(*over, L=32.0)  # the paper box: centre 16, where the rounding happens
        sim = Simulation(cfg, device="cpu", relax=False)
        x = sim.positions()
        c, h = 16.0, 0.75 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])
        x[0, 0], x[0, 1] = c + h, c - h  # as scene.inclusion_positions places a fixed pair
        # the grains on a coarse lattice in the band y < 12, out of the intruders' reach
        k = np.arange(sim.n - 2)
        x[0, 2:] = np.stack([0.6 + 1.15 * (k % 27), 0.6 + 1.15 * (k // 27)], axis=1)
        assert x[0, 2:, 1].max() < 12.0  # the intruders reach down to y = 16 - 0.29 - 0.75
        r = x[0, 0].astype(np.float32) - x[0, 1].astype(np.float32)  # as the kernel subtracts
        assert np.sqrt(r @ r) < np.float32(1.5)  # the rounding that switched the contact on
        rhat = r / np.linalg.norm(r)
        v = np.zeros_like(x)
        v[0, 0], v[0, 1] = -rhat, rhat  # approaching: v_n = -2
        sim.set_state(x=x, v=v)
        sim.evaluate_forces()
        incl_on_incl = sim.contact_forces()[0, :2] - sim.inclusion_grain_forces()[0]
        assert np.all(sim.inclusion_grain_forces() == 0.0)
        if mode == "free":
            # 2 gamma = 66 along rhat (plus k delta ~ 0.03): they collide
            assert abs(np.linalg.norm(incl_on_incl[0]) - 66.0) < 0.1, incl_on_incl
        else:
            assert np.all(incl_on_incl == 0.0), incl_on_incl
