"""The Verlet list (warpgran.engine.neighbors.NeighborList): equal to brute force across periodic
edges and realisations, its overflow flag, its rebuild, and the pinned inclusions it leaves out."""

import math

import numpy as np
import pytest
import warp as wp

from conftest import tiny
from warpgran.engine.faults import SimulationError
from warpgran.engine.neighbors import GridLayout, NeighborList, brute_force_pairs
from warpgran.engine.scene import build_scene
from warpgran.engine.simulation import Simulation


def _edge_heavy_positions(rng, n, L):
    # a third of the particles within 2 of a corner, a third within 1 of the edge x = 0, four in
    # the corners: the periodic seams, no denser than the list's rows allow
    x = rng.uniform(0, L, size=(n, 2))
    k = n // 3
    x[:k] = rng.uniform(-2, 2, size=(k, 2)) % L
    x[k:2 * k, 0] = rng.uniform(-1, 1, size=k) % L
    corners = np.array([[0.01, 0.02], [L - 0.03, 0.01], [0.02, L - 0.01], [L - 0.02, L - 0.04]])
    x[2 * k:2 * k + 4] = corners
    return x


class Batch:
    """R copies of realisation 0's particles of ``cfg`` on the device, for lists built directly."""

    def __init__(self, cfg, device, R=3):
        scene = build_scene(cfg, 0)
        self.cfg, self.R, self.n, self.n_incl, self.device = cfg, R, scene.n, scene.n_incl, device
        self.inclusions = scene.x[:scene.n_incl]
        self.radius_np = np.tile(0.5 * scene.diameter, R).astype(np.float32)
        self.radius = wp.array(self.radius_np, dtype=wp.float32, device=device)
        self.z = GridLayout.of(cfg).z(R, scene.n)

    def positions(self, xy):
        # xy (n, 2) in every realisation, or (R, n, 2); z the realisation's grid layer; the
        # float32 values the kernels see, as float64
        x = np.empty((self.R * self.n, 3), dtype=np.float32)
        x[:, :2] = np.broadcast_to(xy, (self.R, self.n, 2)).reshape(-1, 2)
        x[:, 2] = self.z
        return x

    def device_positions(self, x):
        return wp.array(x, dtype=wp.vec3, device=self.device)

    def truth(self, x, g, pinned=False):
        # the pairs (i, j) of realisation g within r_i + r_j + skin, by brute force in float64
        r = self.radius_np.reshape(self.R, self.n)[g].astype(np.float64)
        xy = x.reshape(self.R, self.n, 3)[g, :, :2].astype(np.float64)
        pairs = brute_force_pairs(xy, r[:, None] + r[None, :] + self.cfg.neighbors.skin, self.cfg.box.L)
        if pinned:
            pairs = {(i, j) for i, j in pairs if j >= self.n_incl}
        return pairs


def _listed_pairs(lst, g):
    # the pairs (i, j), i < j, of realisation g in lst (indices within the realisation); each
    # listed j must be of realisation g, and each pair must be listed from both ends
    count, nbr, n = lst.count.numpy(), lst.nbr.numpy().T, lst.n
    seen = []
    for i in range(g * n, (g + 1) * n):
        for j in nbr[i, :count[i]]:
            assert j // n == g, "a list holds another realisation's particle"
            seen.append((i - g * n, int(j) - g * n))
    pairs = {(min(a, b), max(a, b)) for a, b in seen}
    assert len(seen) == 2 * len(pairs), "a pair listed from one end only"
    return pairs


@pytest.mark.parametrize("pinned", [False, True])
def test_list_equals_brute_force_across_edges_and_realisations(device, pinned):
    cfg = tiny("inclusions.mode=fixed", "inclusions.d=0.5", "grains.phi=0.5", L=9.0)
    batch = Batch(cfg, device)
    xy = _edge_heavy_positions(np.random.default_rng(5), batch.n, cfg.box.L)
    xy[:batch.n_incl] = batch.inclusions  # the pair 0.5 apart, within each other's reach
    x = batch.positions(xy)
    lst = NeighborList(cfg, batch.R, batch.n, batch.radius, batch.n_incl, pinned=pinned)
    lst.rebuild(batch.device_positions(x))
    count, nbr = lst.count.numpy(), lst.nbr.numpy().T
    assert lst.overflowed() is None and count.max() <= lst.capacity
    # the thread order is a permutation (every particle stepped once), and each list ascends (the
    # force sum's order does not depend on the grid's cell order)
    assert np.array_equal(np.sort(lst.order.numpy()), np.arange(batch.R * batch.n))
    for i in range(batch.R * batch.n):
        assert np.all(np.diff(nbr[i, :count[i]]) > 0)
    assert lst.foreign.numpy().sum() == 0, "a query was handed another realisation's particles"
    np.testing.assert_array_equal(lst.x_ref.numpy(), x)
    # identical coordinates in every realisation: a leak between realisations would show as
    # extra pairs. Equality with float64 brute force on the float32 positions: no pair of this
    # seed lies within float32 rounding of its cutoff
    for g in range(batch.R):
        truth = batch.truth(x, g, pinned)
        assert _listed_pairs(lst, g) == truth
        # pairs across the seams are present (the test would be weak without them)
        xy = x.reshape(batch.R, batch.n, 3)[g, :, :2]
        d = np.abs(xy[[a for a, _ in truth]] - xy[[b for _, b in truth]])
        assert np.any(d > cfg.box.L / 2), "no pair across a periodic edge"
        assert len(truth) > batch.n
        assert ((0, 1) in truth) != pinned  # the inclusions' own pair: listed unless pinned


def test_a_mixtures_intruders_are_found_through_the_grid(device):
    # a mixture lists nothing apart (n_apart = 0): its intruders, radius 0.75 against a grain's
    # 0.55, are grid particles, so the query must reach r_i + 0.75 + skin. Brute force on
    # uniform positions (overlaps allowed: the list does not care; seams included) finds every
    # intruder-intruder and intruder-grain pair
    cfg = tiny("inclusions.mode=mixture", "inclusions.number=12", "grains.phi=0.35", L=12.0)
    batch = Batch(cfg, device)
    assert batch.n_incl == 12
    rng = np.random.default_rng(8)
    xy = rng.uniform(0, cfg.box.L, size=(batch.R, batch.n, 2))
    # and a grain and an intruder just inside each intruder's reach, in random directions: a
    # query that reached only a grain's radius beyond its own would miss some of them
    r = batch.radius_np.reshape(batch.R, batch.n)
    for g in range(batch.R):
        for k in range(12):
            for j, partner in ((12 + 2 * k, True), (12 + 2 * k + 1, False)):
                other = j if partner else (k + 1) % 12
                u = rng.normal(size=2)
                reach = r[g, k] + r[g, other] + cfg.neighbors.skin
                xy[g, other] = (xy[g, k] + (reach - 0.02) * u / np.linalg.norm(u)) % cfg.box.L
    x = batch.positions(xy)
    lst = NeighborList(cfg, batch.R, batch.n, batch.radius, 0)
    lst.rebuild(batch.device_positions(x))
    assert lst.overflowed() is None
    for g in range(batch.R):
        truth = batch.truth(x, g)
        assert _listed_pairs(lst, g) == truth
        big = [(a, b) for a, b in truth if a < 12 and b < 12]
        mixed = [(a, b) for a, b in truth if a < 12 <= b]
        assert big and mixed, "the positions should hold intruder pairs of both kinds"


def test_rebuild_lists_the_new_positions_and_lists_own_their_buffers():
    # two lists in one grid, as the overlapped rebuild's pair: building the second from other
    # positions leaves the first as it was (the grid is the builder's scratch); a rebuild from
    # moved positions lists the new pairs, and build() lists what x_ref holds
    cfg = tiny("inclusions.mode=none", "grains.phi=0.5", L=9.0)
    batch = Batch(cfg, "cpu", R=2)
    rng = np.random.default_rng(11)
    xa = batch.positions(rng.uniform(0, cfg.box.L, size=(batch.n, 2)))
    xb = batch.positions(rng.uniform(0, cfg.box.L, size=(batch.n, 2)))
    a = NeighborList(cfg, batch.R, batch.n, batch.radius)
    b = NeighborList(cfg, batch.R, batch.n, batch.radius, grid=a.grid)
    a.rebuild(batch.device_positions(xa))
    before = (a.count.numpy().copy(), a.nbr.numpy().copy(), a.order.numpy().copy())
    b.rebuild(batch.device_positions(xb))
    for got, want in zip((a.count.numpy(), a.nbr.numpy(), a.order.numpy()), before):
        np.testing.assert_array_equal(got, want)
    assert batch.truth(xa, 1) != batch.truth(xb, 1)
    assert _listed_pairs(a, 1) == batch.truth(xa, 1) and _listed_pairs(b, 1) == batch.truth(xb, 1)
    a.x_ref.assign(xb)
    a.build()
    np.testing.assert_array_equal(a.count.numpy(), b.count.numpy())
    assert all(_listed_pairs(a, g) == batch.truth(xb, g) for g in range(batch.R))


def test_overflow_sets_the_flag_names_the_particle_and_keeps_the_lists_bounded():
    # realisation 1's grains packed into a disc of radius 0.5: each lists all n - 1 others
    # (r_ij < 1 < r_i + r_j + skin), far more than the list's rows. The flag names one such
    # particle with its true count, its list keeps the first `capacity` of them in ascending
    # order, and the other realisations (spread out) are listed exactly
    cfg = tiny("inclusions.mode=none", "grains.phi=0.5", L=9.0)
    batch = Batch(cfg, "cpu")
    rng = np.random.default_rng(3)
    xy = np.broadcast_to(rng.uniform(0, cfg.box.L, size=(batch.n, 2)), (batch.R, batch.n, 2)).copy()
    phi = rng.uniform(0, 2 * math.pi, batch.n)
    xy[1] = 4.5 + 0.5 * np.sqrt(rng.uniform(0, 1, batch.n))[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    x = batch.positions(xy)
    lst = NeighborList(cfg, batch.R, batch.n, batch.radius)
    assert batch.n > lst.capacity + 1  # every grain of the disc has n - 1 neighbours
    lst.rebuild(batch.device_positions(x))
    slot, particle, count = lst.overflowed()
    i = slot * batch.n + particle
    assert slot == 1 and count == batch.n - 1 == lst.count.numpy()[i] > lst.capacity
    listed = lst.nbr.numpy()[:, i]
    assert np.all(np.diff(listed) > 0) and np.all(listed // batch.n == 1)
    for g in (0, 2):
        assert _listed_pairs(lst, g) == batch.truth(x, g)
    # the flag stays set across rebuilds until cleared
    spread = batch.device_positions(batch.positions(xy[0]))
    lst.rebuild(spread)
    assert lst.overflowed() == (slot, particle, count)
    lst.clear_overflow()
    lst.rebuild(spread)
    assert lst.overflowed() is None


def test_an_overflow_stops_the_run_naming_the_list_and_a_loaded_state_clears_it():
    # the simulation reads the list's flag with the fault word: the overflow is reported (not
    # the overlaps of the collapsed state, which its truncated lists made), and loading a good
    # state clears it
    cfg = tiny("inclusions.mode=none", "grains.phi=0.5", L=9.0)
    sim = Simulation(cfg, realisations=[0, 1], device="cpu")
    good = sim.state_dict()
    x = sim.positions()
    x[1] = 4.5 + 0.01 * np.random.default_rng(1).normal(size=(sim.n, 2))
    sim.set_state(x=x)
    with pytest.raises(SimulationError, match=rf"neighbour list overflow: {sim.n - 1} neighbours of realisation 1 "
                                              rf"\(batch slot 1\), particle \d+ \(grain\) exceed its "
                                              rf"{sim.lists[0].capacity} rows"):
        sim.evaluate_forces()
    sim.load_state_dict(good)
    assert sim.lists[0].overflowed() is None
    sim.evaluate_forces()  # the relaxed state again: no fault
    assert sim.lists[0].overflowed() is None and sim.lists[0].count.numpy().max() <= sim.lists[0].capacity


def test_pinned_inclusions_never_touch_each_other_at_zero_gap():
    # d = 0 at alpha = pi/8: the float32 centre distance rounds to 1.4999989 < 1.5 (at 0 and pi/4
    # it rounds to >= 1.5), and with the intruders moving toward each other the dashpot term
    # gamma |v_n| = 66 made an inclusion-inclusion force before the fix. Free intruders at the
    # same geometry must still collide (the exclusion is for pinned ones only)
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
