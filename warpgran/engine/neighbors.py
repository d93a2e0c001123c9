"""Neighbour search: a periodic ``wp.HashGrid`` shared by a batch, the Verlet list built from it
(:class:`NeighborList`), and its brute-force reference.

Warp wraps cell indices modulo the grid dimension, so the grid is periodic exactly when
``dim * cell_width == L``. The cell width is ``w = L / dim`` with
``dim = floor(L / (sigma_g,max + skin))``, at least the largest grain query radius
``r_i + r_g,max + skin``: a grain's query spans at most three cells per axis and never visits a
cell twice (Warp clamps the span to ``dim`` cells). Inclusions are not found through the grid
by grains: the step kernel visits the few inclusions of a realisation directly, so that a large
intruder does not widen every grain's cells. Inclusions query the grid with their own radius.

All realisations of a batch share one grid of ``dim x dim x (m R)`` cells. Realisation (slot)
``g`` lives in z layer ``m g + 1`` (its particles carry ``z = (m g + 1 + eps) w``, eps = 0.03):
a query of radius r spans layers ``floor(m g + 1 + eps -/+ r/w)``, which touches no other
realisation's layer while ``r/w < m - 1 + eps``; ``m = max(2, floor(r_max/w) + 2)``. A grain's
query (r < w) visits two layers, its own and an empty one. This replaces Warp's grouped grids
(warp-lang >= 1.16), whose per-cell binary search over (cell, group) keys costs about
2 log2(R n_cell) dependent loads per cell at large batch sizes R.

Rebuild policy (a Verlet list with a skin): at every grid rebuild, each particle lists the
particles within ``r_i + r_j + skin`` (:func:`neighbor_list_kernel`); the step kernel walks only
that list, about 6 neighbours per grain instead of the grid's 18 candidates. A pair missing from
the list cannot come into contact before one of its particles has moved ``skin/2`` since the
rebuild, and the step kernel checks exactly that for every particle and step, stopping the run
if it fails. The rebuild interval is the largest divisor of the steps per cycle below
``(skin/2) / (1.5 v_bound dt)`` (capped at 100 steps), with ``v_bound`` = tray speed plus six
thermal standard deviations plus 1: a factor 1.5 of margin (at the defaults a grain may move
at 37 sigma_g/tau, 2.5 times the fastest grain seen in 1e8 particle-steps of the paper's bed,
docs/benchmarks.md).

Each list is kept in ascending particle index, so the step kernel adds a particle's contact
forces in index order whichever valid list it walks: a trajectory is the same bit for bit for
any rebuild interval and schedule (tested). That allows the overlapped rebuild of
:class:`~warpgran.engine.simulation.Simulation` (small batches on CUDA): the list for the next
half interval is built on a side stream, from a snapshot of the positions, while the steps run.

A list has :func:`max_neighbors` rows; a particle with more neighbours truncates its list and
sets the list's own overflow flag (:meth:`NeighborList.overflowed`), which stops the run.
"""

import dataclasses
import functools
import logging
import math
from typing import Any

import numpy as np
import warp as wp

from ..config.sections import OMEGA
from ..config.loading import Config
from .space import minimum_image, minimum_image_np

log = logging.getLogger(__name__)

MAX_REBUILD_EVERY = 100
#: entries of a list's overflow record: set (1), slot, particle in its realisation, its true count
OVERFLOW_LEN = 4
#: offset of a realisation's particles inside its z layer, in cell widths (float32 keeps
#: z / w exact to 2e-2 up to 1e5 realisations, so the layer index is never in doubt)
LAYER_EPS = 0.03


def layers_per_realisation(query_max: float, cell_width: float) -> int:
    """z layers per realisation, m, such that a query of radius ``query_max`` stays in its own."""
    return max(2, int(math.floor(query_max / cell_width)) + 2)


def layer_z(slot, layers: int, cell_width: float):
    """z coordinate of the particles of batch slot(s) ``slot``: (m g + 1 + eps) w."""
    return (layers * np.asarray(slot, dtype=np.float64) + 1.0 + LAYER_EPS) * cell_width


def grid_dim(L: float, sigma_max: float, skin: float) -> int:
    """Cells per axis of the periodic grid: floor(L / (sigma_max + skin)), at least 3."""
    dim = int(math.floor(L / (sigma_max + skin)))
    if dim < 3:
        raise ValueError(f"box.L = {L}: fewer than 3 grid cells of width sigma_max + skin = {sigma_max + skin}")
    return dim


@dataclasses.dataclass(frozen=True)
class GridLayout:
    """The batch's periodic grid (module docstring): ``cells`` x ``cells`` cells of width
    ``cell_width`` [sigma_g] per z layer, and ``layers`` z layers per realisation."""

    cells: int
    cell_width: float
    layers: int

    @classmethod
    def of(cls, cfg: Config) -> "GridLayout":
        """The layout of ``cfg``'s box: w = L / floor(L / (2 r_nb + skin)), and m layers for the
        largest query radius r_max = sigma_max / 2 + r_nb + skin, with r_nb
        :func:`grid_radius_max`."""
        r_nb = grid_radius_max(cfg)
        cells = grid_dim(cfg.box.L, 2.0 * r_nb, cfg.neighbors.skin)
        width = cfg.box.L / cells
        query_max = 0.5 * cfg.sigma_max + r_nb + cfg.neighbors.skin
        return cls(cells, width, layers_per_realisation(query_max, width))

    def z(self, R: int, n: int) -> np.ndarray:
        """z coordinate of every particle of a batch of R realisations of n particles (R n,)."""
        return np.repeat(layer_z(np.arange(R), self.layers, self.cell_width), n)


def grid_radius_max(cfg: Config) -> float:
    """The largest radius of a particle found through the grid [sigma_g]: a grain's, (1 + p) / 2,
    while a pair's inclusions are listed apart (:func:`list_inclusions`); a mixture's intruders
    are grid particles too, so there the larger of that and the intruders' radius."""
    r = 0.5 * (1.0 + cfg.grains.polydispersity)
    return max(r, 0.5 * cfg.inclusions.diameter) if cfg.inclusions.mode == "mixture" else r


def speed_bound(cfg: Config) -> tuple[float, float]:
    """(tray speed A0 omega, thermal standard deviation of the smallest grain) [sigma_g / tau]:
    the rebuild policy assumes no grain is faster than tray + 6 thermal + 1 (module docstring)."""
    m_min = (1.0 - cfg.grains.polydispersity) ** 3
    g_min = cfg.substrate.gamma_s * (1.0 - cfg.grains.polydispersity) ** 2
    thermal = math.sqrt(max(cfg.noise.Lambda_x, cfg.noise.Lambda_y) / (g_min * m_min)) if g_min > 0 else 0.0
    return cfg.drive.A0 * OMEGA, thermal


def default_rebuild_every(cfg: Config) -> int:
    """Steps between rebuilds for ``neighbors.rebuild_every = 0`` (see module docstring)."""
    spc = cfg.steps_per_cycle
    tray, thermal = speed_bound(cfg)
    v_bound = tray + 6.0 * thermal + 1.0
    limit = max(1, min(MAX_REBUILD_EVERY, int(0.5 * cfg.neighbors.skin / (1.5 * v_bound * cfg.run.dt))))
    best = max(d for d in range(1, limit + 1) if spc % d == 0)
    if best * 4 < limit:
        log.warning("neighbors.rebuild_every = %d: the %d steps per cycle have no divisor near the safe "
                    "interval %d, so the grid is rebuilt %.0fx more often than needed; choose run.dt with "
                    "1/dt a multiple of 10", best, spc, limit, limit / best)
    return best


def rebuild_interval(cfg: Config) -> int:
    """Steps between rebuilds as a simulation uses them: ``neighbors.rebuild_every``, or the default."""
    return cfg.neighbors.rebuild_every or default_rebuild_every(cfg)


def brute_force_pairs(x: np.ndarray, cutoff: np.ndarray | float, L: float) -> set[tuple[int, int]]:
    """All pairs i < j with minimum-image distance below ``cutoff`` (scalar or (n, n) matrix)."""
    d = minimum_image_np(x[:, None, :] - x[None, :, :], L)
    r = np.linalg.norm(d, axis=-1)
    mask = np.triu(r < cutoff, k=1)
    return {(int(i), int(j)) for i, j in zip(*np.nonzero(mask))}


@wp.func
def within_reach(xi: Any, xj: Any, reach: Any, L: Any):
    # minimum-image distance of two points (vec3; z is the grid layer, not a coordinate) below reach
    dx = minimum_image(wp.vector(xi[0] - xj[0], xi[1] - xj[1]), L)
    return wp.dot(dx, dx) < reach * reach


@wp.func
def insert_sorted(nbr: wp.array2d(dtype=wp.int32), i: int, c: int, j: int):
    # put j into i's list of c entries, kept in ascending order: the step kernel then adds the
    # contact forces in index order whatever the grid's cell order was at the rebuild, so a
    # trajectory does not depend on when (or on which stream) its lists were built
    if c < nbr.shape[0]:
        k = c
        while k > 0:
            if nbr[k - 1, i] < j:
                break
            nbr[k, i] = nbr[k - 1, i]
            k -= 1
        nbr[k, i] = j


@wp.func
def list_if_within(nbr: wp.array2d(dtype=wp.int32), i: int, c: int, j: int, xi: Any, xj: Any, ri: Any, rj: Any,
                   cut: Any, L: Any):
    # j joins i's list of c entries if r_ij < r_i + r_j + cut; returns the new count
    if within_reach(xi, xj, ri + rj + cut, L):
        insert_sorted(nbr, i, c, j)
        return c + 1
    return c


@wp.func
def list_inclusions(nbr: wp.array2d(dtype=wp.int32), i: int, c: int, xi: Any, ri: Any, x: Any, radius: Any,
                    first: int, off: int, n_incl: int, cut: Any, L: Any, pinned: int):
    # add the realisation's inclusions (global indices first, first + 1, ...) within reach of i to
    # its list of c entries, return the new count; x and radius are arrays (off = 0) or a block's
    # tiles (off = the block's first global index). Pinned inclusions never touch each other: at
    # d = 0 their float32 centre distance rounds to either side of the contact distance with the
    # angle, which switched an inclusion-inclusion dashpot on
    skip = pinned != 0 and i - first < n_incl
    for kk in range(n_incl):
        j = first + kk
        if j != i and not skip:
            c = list_if_within(nbr, i, c, j, xi, x[j - off], ri, radius[j - off], cut, L)
    return c


@wp.func
def close_list(count: wp.array(dtype=wp.int32), nbr: wp.array2d(dtype=wp.int32), overflow: wp.array(dtype=wp.int32),
               i: int, c: int, g: int, li: int):
    # the true count; beyond the list's rows it was truncated, and the first such particle is
    # recorded (slot, particle, count) for the run to stop naming it
    count[i] = c
    if c > nbr.shape[0]:
        if wp.atomic_cas(overflow, 0, 0, 1) == 0:
            overflow[1] = g
            overflow[2] = li
            overflow[3] = c


@wp.func
def cell_coord(v: Any, inv: Any):
    # the grid cell coordinate of v as wp.HashGrid computes it (floor of v / w, as v * (1 / w))
    return int(wp.floor(v * inv))


@wp.func
def wrap_cell(c: int, dim: int):
    # a cell coordinate folded into [0, dim), as wp.HashGrid folds it
    w = c % dim
    if w < 0:
        w += dim
    return w


@wp.func
def query_span(v: Any, r: Any, inv: Any, dim: int):
    # the first and last cell coordinates a wp.HashGrid query of radius r at v visits along one
    # axis, at most dim of them (no cell twice)
    lo = cell_coord(v - r, inv)
    hi = cell_coord(v + r, inv)
    if hi - lo >= dim:
        hi = lo + dim - 1
    return lo, hi


@functools.lru_cache(maxsize=None)
def list_structs(scalar):
    """The ``@wp.struct``s of a Verlet list for floating type ``scalar``.

    ``VerletList``: the list's device arrays, as the kernels see them: ``order`` (the particles
    in the grid's cell order of the rebuild, the step kernel's thread order), ``count`` (each
    particle's true neighbour count), ``nbr[k, i]`` (its k-th neighbour; consecutive threads read
    consecutive addresses), ``x_ref`` (the positions it was built from, the skin check's
    reference) and ``overflow`` (:data:`OVERFLOW_LEN` entries: set, slot, particle, count of the
    first particle whose neighbours passed the rows). ``ListParams``: the builder's constants
    (the grains' query radius beyond r_i, the skin, the box, the inverse cell width, particles
    and inclusions per realisation, whether inclusions are pinned).
    """
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class VerletList:
        order: wp.array(dtype=wp.int32)
        count: wp.array(dtype=wp.int32)
        nbr: wp.array2d(dtype=wp.int32)
        x_ref: wp.array(dtype=vec3)
        overflow: wp.array(dtype=wp.int32)

    @wp.struct
    class ListParams:
        reach_extra: scalar  # largest grain radius + skin: a grain's grid query radius is r_i + this
        cut: scalar  # j is listed while r_ij < r_i + r_j + cut (cut = skin)
        L: scalar
        cell_inv: scalar  # 1 / cell width, for the on-chip block's own cell search
        n: int  # particles per realisation; particle i belongs to slot i // n
        n_incl: int
        pinned: int  # pinned inclusions do not list each other

    return VerletList, ListParams


@functools.lru_cache(maxsize=None)
def neighbor_list_kernel(scalar):
    """The Verlet-list builder: for each particle, the particles j with r_ij < r_i + r_j + cut.

    Run at every rebuild (:meth:`NeighborList.build`) with ``cut = skin``; the step kernel then
    walks only this list. Each list is in ascending particle index (so the force sum is
    independent of the rebuild schedule), and ``lst.order[tid]`` is the particle of the tid-th
    grid point, the step kernel's thread order. Grains come from the grid query (radius
    ``r_i + reach_extra``) of the positions ``lst.x_ref``, the realisation's inclusions are
    checked directly; with ``pinned != 0`` (fixed inclusions) an inclusion does not list the
    other inclusions, so pinned inclusions never exert a contact force on each other. Outputs
    the list (:func:`list_structs`; a count beyond ``nbr.shape[0]`` truncates the list and sets
    ``overflow``) and ``foreign[i]``, the candidates the query returned from other realisations
    (the z-layer layout makes it zero; the tests check it).
    """
    VerletList, ListParams = list_structs(scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def list_neighbors(
        grid: wp.uint64,
        p: ListParams,
        radius: wp.array(dtype=scalar),
        # outputs (lst.x_ref is read: the positions of the rebuild)
        lst: VerletList,
        foreign: wp.array(dtype=wp.int32),
    ):
        tid = wp.tid()
        i = wp.hash_grid_point_id(grid, tid)
        lst.order[tid] = i  # the step kernel's thread order (cell order: neighbours are near in memory)
        x = lst.x_ref
        xi = x[i]
        ri = radius[i]
        c = int(0)
        alien = int(0)
        g = i // p.n
        for j in wp.hash_grid_query(grid, xi, ri + p.reach_extra):
            if j // p.n != g:
                alien += 1
            elif j != i and j - g * p.n >= p.n_incl:
                c = list_if_within(lst.nbr, i, c, j, xi, x[j], ri, radius[j], p.cut, p.L)
        # inclusions are visited directly: they do not widen the grid
        c = list_inclusions(lst.nbr, i, c, xi, ri, x, radius, g * p.n, 0, p.n_incl, p.cut, p.L, p.pinned)
        foreign[i] = alien
        close_list(lst.count, lst.nbr, lst.overflow, i, c, g, i - g * p.n)

    return list_neighbors


def max_neighbors(cfg: Config) -> int:
    """Rows of the Verlet list: twice the neighbours of the widest particle at packing 1.15/area.

    A particle of radius r_i has its listed neighbours' centres within r_i + r_g,max + skin;
    1.15 grains per unit area is above the densest packing of unit disks (2/sqrt(3) = 1.155), so
    the factor 2 covers crowding by smaller grains. An overflow stops the run with a message.
    """
    r_g = grid_radius_max(cfg)
    r_i = 0.5 * cfg.sigma_max
    area = math.pi * ((r_i + r_g + cfg.neighbors.skin) ** 2 - (r_i if cfg.n_inclusions else 0.0) ** 2)
    return max(8, int(math.ceil(2.0 * 1.15 * area)))


class NeighborList:
    """The Verlet list of a batch of R realisations of n particles: its device buffers, its
    ``@wp.struct`` (:attr:`record`), its rebuild and its overflow flag.

    Particle j is in i's list when both belong to the same realisation and
    ``|x_i - x_j| < r_i + r_j + skin`` (minimum image in the L x L box), each list in ascending
    index. :meth:`rebuild` takes the positions to build from, :meth:`build` builds from
    :attr:`x_ref` as it stands (the overlapped rebuild's step kernel writes it). A particle with
    more neighbours than :attr:`capacity` rows truncates its list and sets the overflow flag,
    which stays set until :meth:`clear_overflow` (jax-md's ``did_buffer_overflow``).

    Parameters
    ----------
    cfg:
        The config (box, skin, grain sizes, inclusion count: :class:`GridLayout`, :func:`max_neighbors`).
    R, n, n_incl:
        Realisations, particles per realisation (inclusions first) and inclusions per realisation.
    radius:
        Device radii (R n,) [sigma_g]; the list is built in its precision, on its device.
    pinned:
        Pinned inclusions: leave them out of each other's lists (see :func:`list_inclusions`).
    grid:
        A ``wp.HashGrid`` of the batch's layout to build in (the overlapped rebuild's pair shares
        one, built in turn); default a new one.

    Attributes ``x_ref``, ``count``, ``nbr``, ``order``, ``overflow`` and ``foreign`` are the
    device arrays of :func:`list_structs` and :func:`neighbor_list_kernel`.
    """

    def __init__(self, cfg: Config, R: int, n: int, radius: wp.array, n_incl: int = 0, pinned: bool = False,
                 grid: wp.HashGrid | None = None):
        self.R, self.n, self.n_incl = R, n, n_incl
        self.layout = GridLayout.of(cfg)
        self.radius = radius
        self.device = radius.device
        scalar = radius.dtype
        dev, P = self.device, R * n
        self.x_ref = wp.zeros(P, dtype=wp.types.vector(3, scalar), device=dev)
        self.count = wp.zeros(P, dtype=wp.int32, device=dev)
        self.nbr = wp.zeros((max_neighbors(cfg), P), dtype=wp.int32, device=dev)
        self.order = wp.array(np.arange(P, dtype=np.int32), dtype=wp.int32, device=dev)
        self.overflow = wp.zeros(OVERFLOW_LEN, dtype=wp.int32, device=dev)
        self.foreign = wp.zeros(P, dtype=wp.int32, device=dev)
        if grid is None:
            cells = self.layout.cells
            grid = wp.HashGrid(cells, cells, self.layout.layers * R, device=dev, dtype=scalar)
            grid.reserve(P)
        self.grid = grid
        VerletList, ListParams = list_structs(scalar)
        self.record = VerletList()
        r = self.record
        r.order, r.count, r.nbr, r.x_ref, r.overflow = self.order, self.count, self.nbr, self.x_ref, self.overflow
        self.params = ListParams()
        p = self.params
        p.reach_extra = scalar(grid_radius_max(cfg) + cfg.neighbors.skin)
        p.cut = scalar(cfg.neighbors.skin)
        p.L = scalar(cfg.box.L)
        p.cell_inv = scalar(1.0) / scalar(self.layout.cell_width)
        p.n, p.n_incl, p.pinned = n, n_incl, int(pinned)
        self._kernel = neighbor_list_kernel(scalar)

    @property
    def capacity(self) -> int:
        """Rows of the list: the most neighbours a particle may have (:func:`max_neighbors`)."""
        return self.nbr.shape[0]

    def rebuild(self, x: wp.array) -> None:
        """Rebuild from the positions ``x`` (vec3, z the grid layer): ``x_ref <- x``, then :meth:`build`."""
        wp.copy(self.x_ref, x)
        self.build()

    def build(self) -> None:
        """Rebuild the grid and the lists from :attr:`x_ref` (on the current stream)."""
        self.grid.build(self.x_ref, self.layout.cell_width)
        wp.launch(self._kernel, dim=self.R * self.n, device=self.device,
                  inputs=[self.grid.id, self.params, self.radius], outputs=[self.record, self.foreign])

    def overflowed(self) -> tuple[int, int, int] | None:
        """The first overflow since the last :meth:`clear_overflow`: (slot, particle in its
        realisation, its neighbour count), or None (a host synchronisation)."""
        flag, slot, particle, count = (int(v) for v in self.overflow.numpy())
        return (slot, particle, count) if flag else None

    def clear_overflow(self) -> None:
        """Forget a recorded overflow (after the state was replaced)."""
        self.overflow.zero_()
