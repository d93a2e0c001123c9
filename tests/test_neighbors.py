"""The periodic grouped HashGrid finds exactly the brute-force pairs, per realisation."""

import numpy as np
import warp as wp

from conftest import tiny
from warpgran import Simulation
from warpgran.neighbors import brute_force_pairs, neighbor_list_kernel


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
              inputs=[sim.grid.id, sim.x, sim.radius, p.reach_extra, sim.scalar(0.0), p.L, sim.n, sim.n_incl],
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
