"""The on-chip step: one GPU block owns a realisation and runs a whole chunk of steps in one launch.

The block loads its realisation's positions, velocities and radii into shared memory once, then
runs ``steps`` steps (a neighbour-list interval) without touching the state in global memory,
and stores the state at the end. Each step is the fused step kernel's
(:func:`warpgran.integrate.step_kernel`) in two phases separated by block barriers:

1. forces: each lane sums :func:`warpgran.contact.normal_force` over its particles' Verlet-list
   neighbours (the same ``neighbour_sum``, in list order, so the same sum bit for bit) into a
   shared force tile;
2. integration: each lane advances its own particles by the same
   :func:`warpgran.integrate.advance_func`, in place in the shared tiles.

The Verlet list is the simulation's :class:`~warpgran.engine.neighbors.NeighborList`, rebuilt
before the launch and read from global memory, or (``cells`` > 0, :attr:`EngineOptions.onchip_list`
= "block") built into the same list's buffers by the block at the launch's start from its shared
tiles, the same list entry for entry, its overflow flag included (see :func:`onchip_kernel`).
What a chunk of step launches leaves behind is left behind here too: the last step's input state in
the other state buffer, the step's contact forces, the grains' forces on the inclusions in the
force ring every step, the image counters and the fault word. So the accumulators, which all run at
chunk ends, see no difference. One thing differs: with several faults in one chunk, the fault word
names the first one a block records, which need not be the earliest step (blocks run their steps at
their own pace). On the CPU a block is one lane (unless ``warp.config.enable_cpu_blocks``) that
does every particle in index order: the arithmetic is the fused kernel's, and the trajectory is the
same bit for bit (tested).
"""

import functools
from typing import Any

import warp as wp

from .contact import neighbour_sum_func
from .faults import SimulationError
from .integrate import StepVariant, advance_func, cycle_step, record_contacts_func, step_buffers, step_params
from .neighbors import (NeighborList, cell_coord, close_list, list_if_within, list_inclusions, list_structs,
                        query_span, wrap_cell)

#: CUDA's largest block; a realisation of up to this many particles gets one lane per particle
MAX_BLOCK = 1024
#: shared memory a realisation's tiles may take [bytes] at most: an H100 or H200 block may have
#: 227 KB (CUDA's Hopper tuning guide, 1.4.1) and Warp's CPU backend 256 KB (``WP_MAX_CPU_SHARED``);
#: the rest is kept for Warp's own per-block scratch
SHARED_BUDGET = 200 * 1024
#: Warp's per-block bookkeeping besides the tiles: ``smem_base``, 4 bytes a lane, and padding
_WARP_SCRATCH_PER_LANE, _WARP_PADDING = 4, 64


def _scan_scratch(count: int) -> int:
    # wp.tile_scan_exclusive's own static shared buffers for `count` int32 (warp-lang 1.20.1,
    # native/tile_scan.h): a copy of the tile, a sum a warp of a 1024-lane block, and an offset
    return -(-4 * count // 16) * 16 + 4 * 32 + 16


def shared_bytes(n: int, scalar, cells: int = 0) -> int:
    """Shared memory [bytes] of one realisation's tiles: x (vec3), v and F (vec2), radius, the
    steps' packed positions and radii (vec4); with a list built in the block (``cells`` > 0 per
    axis), its grains' cells, places in their cell and indices grouped by cell (int32 each), the
    cells' counts and first entries, and ``wp.tile_scan_exclusive``'s scratch."""
    size = 8 if scalar == wp.float64 else 4
    # x, v, radius, F, and the steps' packed (x, y, layer, r)
    tiles = [3 * size * n, 2 * size * n, size * n, 2 * size * n, 4 * size * n]
    if cells:
        tiles += [4 * n, 4 * n, 4 * n, 4 * cells * cells, 4 * cells * cells]  # cell, slot, index; count, first
    # Warp places each tile at a 16-byte boundary
    return sum(-(-b // 16) * 16 for b in tiles) + (_scan_scratch(cells * cells) if cells else 0)


def shared_limit(device=None, lanes: int = MAX_BLOCK) -> int:
    """Bytes of tiles a block of ``lanes`` may hold on ``device``: :data:`SHARED_BUDGET`, and on
    CUDA at most the card's opt-in maximum per block (``Device.max_shared_memory_per_block``;
    163 KB on sm_80, 99 KB on sm_86 and sm_89 by the CUDA C Programming Guide's table of compute
    capabilities) less Warp's own scratch."""
    if device is None or not wp.get_device(device).is_cuda:
        return SHARED_BUDGET
    card = wp.get_device(device).max_shared_memory_per_block
    return min(SHARED_BUDGET, card - _WARP_SCRATCH_PER_LANE * lanes - _WARP_PADDING)


def fits(n: int, scalar, device=None, lanes: int = MAX_BLOCK, cells: int = 0) -> bool:
    """Whether a realisation of ``n`` particles fits on one block (:func:`shared_limit`)."""
    return shared_bytes(n, scalar, cells) <= shared_limit(device, lanes)


def cuda_block_dim(n: int) -> int:
    """Lanes per block on a card for realisations of ``n`` particles: one a particle up to
    :data:`MAX_BLOCK`, in whole warps (992 for the L = 32 bed's 975)."""
    return min(MAX_BLOCK, 32 * ((n + 31) // 32))


def block_dim(n: int, device, lanes: int | None = None) -> int:
    """Lanes per block on ``device``: ``lanes`` if given, else :func:`cuda_block_dim` on CUDA;
    on the CPU one unless Warp's CPU blocks are enabled."""
    if lanes is not None:
        return lanes
    if not wp.get_device(device).is_cuda:
        return 1 if not wp.config.enable_cpu_blocks else min(MAX_BLOCK, n)
    return cuda_block_dim(n)


def choose_onchip_list(options, n: int, scalar, device: str, lanes: int, cells: int) -> str:
    """Where the on-chip path of a batch builds its Verlet list: ``options.onchip_list`` (of an
    :class:`~warpgran.engine.options.EngineOptions`), or for ``auto`` the rule of
    docs/benchmarks.md ("Choosing the step path"), from rows measured side by side on an H100 and
    an H200 (2026-12-23): on CUDA the block's own list where a realisation has a lane per particle
    (at most :data:`MAX_BLOCK`) and its tiles fit, 1.09 to 1.22 times the grid list's rate in
    every such row (bed, fixed pair, mixture; R = 1 and 1024; float32 and float64); else, and on
    the CPU (whose tests have run the grid list since it was written), the grid list: at L = 64
    (four particles a lane) the grid list was 1.03 times faster at R = 256 and 1.7 times at R = 1.
    Both give the same list entry for entry and the same trajectory bit for bit (tested)."""
    if options.onchip_list != "auto":
        return options.onchip_list
    if not wp.get_device(device).is_cuda or n > MAX_BLOCK:
        return "grid"
    return "block" if fits(n, scalar, device, lanes, cells) else "grid"


def cell_sort_funcs(scalar, n: int, n_incl: int, cells: int):
    """The ``@wp.func``s that group a block's grains cell by cell (a counting sort) for its
    Verlet list (:func:`block_list_funcs`), each lane over its particles ``lane + k lanes``,
    k < ``per_lane`` (a barrier ends every scatter).

    ``cell_slots(X, Cell, Slot, counts, g, cell_inv, ...)``: each grain's cell (as
    ``wp.HashGrid`` computes it) into ``Cell`` and its place among its cell's grains into
    ``Slot``, from an atomic count in the block's row ``g`` of the global ``counts``; an
    inclusion's cell is ``cells^2`` (the grid does not hold them). ``take_counts(counts, Count,
    First, g, ...)``: the row into the tile ``Count``, left at zero for the next launch (both
    with atomics), and each cell's first entry, the counts' exclusive scan, into ``First``.
    ``cell_places(Cell, Slot, First, Idx, ...)``: each grain's index at its cell's first entry
    plus its place. The places within a cell come in whatever order the atomics take, which
    does not reach the list: it inserts every neighbour in index order
    (:func:`warpgran.engine.neighbors.insert_sorted`).
    """
    n_cells = cells * cells

    @wp.func
    def cell_slots(X: Any, Cell: Any, Slot: Any, counts: wp.array(dtype=wp.int32), g: int, cell_inv: scalar,
                   lane: int, lanes: int, per_lane: int):
        for k in range(per_lane):
            li = lane + k * lanes
            valid = li < n
            cell = n_cells
            slot = int(0)
            if valid and li >= n_incl:
                xl = X[li]
                cell = wrap_cell(cell_coord(xl[0], cell_inv), cells) + cells * wrap_cell(
                    cell_coord(xl[1], cell_inv), cells)
                slot = wp.atomic_add(counts, g * n_cells + cell, 1)
            wp.tile_scatter_masked(Cell, li, cell, valid)
            wp.tile_scatter_masked(Slot, li, slot, valid)

    @wp.func
    def take_counts(counts: wp.array(dtype=wp.int32), Count: Any, First: Any, g: int, lane: int, lanes: int):
        # an atomic exchange reads where the atomics counted (the L2), never a line another block
        # of this launch left in the multiprocessor's L1, and clears in the same access
        for k in range((n_cells + lanes - 1) // lanes):
            c = lane + k * lanes
            valid = c < n_cells
            count = int(0)
            if valid:
                count = wp.atomic_exch(counts, g * n_cells + c, 0)
            wp.tile_scatter_masked(Count, c, count, valid)
        wp.tile_assign(First, wp.tile_scan_exclusive(Count), offset=(0,))

    @wp.func
    def cell_places(Cell: Any, Slot: Any, First: Any, Idx: Any, lane: int, lanes: int, per_lane: int):
        for k in range(per_lane):
            li = lane + k * lanes
            cell = n_cells
            if li < n:
                cell = Cell[li]
            grain = cell < n_cells
            place = int(0)
            if grain:
                place = First[cell] + Slot[li]
            wp.tile_scatter_masked(Idx, place, li, grain)

    return cell_slots, take_counts, cell_places


def block_list_funcs(scalar, n: int, n_incl: int, cells: int):
    """The ``@wp.func``s of the Verlet list a block builds from its shared tiles (``cells`` > 0):
    :func:`cell_sort_funcs`' three, then ``list_lanes(lp, lst, X, Rad, Idx, First, Count, ...)``:
    each lane lists its own particles ``lane + k lanes``, visiting the cells the HashGrid query
    of radius ``r_i + reach_extra`` visits, with the same distance test
    (:func:`warpgran.engine.neighbors.neighbor_list_kernel`): the HashGrid path's list entry for
    entry.
    """
    VerletList, ListParams = list_structs(scalar)
    cell_slots, take_counts, cell_places = cell_sort_funcs(scalar, n, n_incl, cells)

    @wp.func
    def list_lanes(lp: ListParams, lst: VerletList, X: Any, Rad: Any, Idx: Any, First: Any, Count: Any, g: int,
                   lane: int, lanes: int, per_lane: int):
        base = g * n
        for k in range(per_lane):
            li = lane + k * lanes
            if li < n:
                i = base + li
                xi = X[li]
                ri = Rad[li]
                lst.x_ref[i] = xi
                r = ri + lp.reach_extra
                x0, x1 = query_span(xi[0], r, lp.cell_inv, cells)
                y0, y1 = query_span(xi[1], r, lp.cell_inv, cells)
                c = int(0)
                for cy in range(y0, y1 + 1):
                    row = cells * wrap_cell(cy, cells)
                    for cx in range(x0, x1 + 1):
                        cell = row + wrap_cell(cx, cells)
                        first = First[cell]
                        for e in range(first, first + Count[cell]):
                            jl = Idx[e]
                            if jl != li:
                                c = list_if_within(lst.nbr, i, c, base + jl, xi, X[jl], ri, Rad[jl], lp.cut, lp.L)
                c = list_inclusions(lst.nbr, i, c, xi, ri, X, Rad, base, base, n_incl, lp.cut, lp.L, lp.pinned)
                close_list(lst.count, lst.nbr, lst.overflow, i, c, g, li)

    return cell_slots, take_counts, cell_places, list_lanes


def step_phase_funcs(scalar, variant: StepVariant, n: int):
    """The ``@wp.func``s of one on-chip step's two phases, each lane over its particles.

    ``forces(p, lst, rec, P, Vel, F, g, lane, lanes, per_lane, step_n, last)``: phase 1, the
    fused kernel's contact sum from the step's state tiles (``P``: (x, y, layer, r) a particle)
    into the force tile ``F`` (on the chunk's ``last`` step also into ``rec.force``); each scatter
    ends in a barrier, so no lane writes the state below before every lane has read it here.
    ``advance(p, lst, rec, keys, consts, P, Vel, F, g, lane, lanes, per_lane, step_n, kc)``: phase 2,
    each lane advances its own particles in place by :func:`warpgran.engine.integrate.advance_func`
    (``kc`` the step's place in its cycle, :func:`~warpgran.engine.integrate.cycle_step`, which the
    kernel counts on from the launch's first step). ``P`` is :func:`packed_tile_funcs`'s.
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    StepRecord = step_buffers(scalar)[1]
    VerletList = list_structs(scalar)[0]
    # neighbours one at a time: gathering four (StepVariant.gather) shortens chains of global
    # loads, which shared memory does not have, and costs registers the block cannot spare (ptxas
    # for sm_90 at 64 registers: 140 B of spill stores in float32 with 4, 32 B with 1); the sum
    # is the same bit for bit either way
    neighbour_sum = neighbour_sum_func(scalar, StepParams, variant.n_incl, False, 1, packed=True)
    record_contacts = record_contacts_func(scalar, variant)
    advance_one = advance_func(scalar, variant)

    @wp.func
    def forces(p: StepParams, lst: VerletList, rec: StepRecord, P: Any, Vel: Any, F: Any, g: int,
               lane: int, lanes: int, per_lane: int, step_n: wp.int64, last: bool):
        base = g * n
        for k in range(per_lane):
            li = lane + k * lanes
            valid = li < n
            f = vec2(scalar(0.0), scalar(0.0))
            if valid:
                i = base + li
                pi = P[li]
                f, fg, worst, worst_abs = neighbour_sum(p, lst.count, lst.nbr, P, Vel, P, base, i, g,
                                                        vec3(pi[0], pi[1], pi[2]), Vel[li], pi[3])
                if last:
                    rec.force[i] = f
                record_contacts(rec, step_n, g, li, fg, worst, worst_abs)
            wp.tile_scatter_masked(F, li, f, valid)

    @wp.func
    def advance(p: StepParams, lst: VerletList, rec: StepRecord, keys: wp.array(dtype=wp.vec2ui),
                consts: wp.array(dtype=vec4), P: Any, Vel: Any, F: Any, g: int, lane: int, lanes: int,
                per_lane: int, step_n: wp.int64, kc: int):
        base = g * n
        for k in range(per_lane):
            li = lane + k * lanes
            valid = li < n
            pn = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
            vn = vec2(scalar(0.0), scalar(0.0))
            if valid:
                i = base + li
                pi = P[li]
                xn, vn = advance_one(p, rec, keys, consts, lst.x_ref[i], step_n, kc, i, g, li,
                                     vec3(pi[0], pi[1], pi[2]), Vel[li], F[li])
                pn = vec4(xn[0], xn[1], xn[2], pi[3])
            wp.tile_scatter_masked(P, li, pn, valid)
            wp.tile_scatter_masked(Vel, li, vn, valid)

    return forces, advance


def packed_tile_funcs(scalar, n: int):
    """The ``@wp.func``s of the steps' packed tile ``P``, (x, y, layer, r) a particle, each lane
    over its particles: ``pack(X, Rad, P, lane, lanes, per_lane)`` fills it from the position and
    radius tiles; ``store(P, X, Vel, x_out, v_out, base, lane, lanes, per_lane)`` puts its
    positions back into ``X`` and stores both state tiles to a state buffer's arrays at ``base``."""
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)

    @wp.func
    def pack(X: Any, Rad: Any, P: Any, lane: int, lanes: int, per_lane: int):
        # each particle's position and radius as one 16-byte entry, (x, y, layer, r): a neighbour's
        # gather is then one load instead of four (a vec3 at an odd index is not 8-byte aligned)
        for k in range(per_lane):
            li = lane + k * lanes
            valid = li < n
            pv = vec4(scalar(0.0), scalar(0.0), scalar(0.0), scalar(0.0))
            if valid:
                xl = X[li]
                pv = vec4(xl[0], xl[1], xl[2], Rad[li])
            wp.tile_scatter_masked(P, li, pv, valid)

    @wp.func
    def unpack(P: Any, X: Any, lane: int, lanes: int, per_lane: int):
        # the packed positions back into the x tile, for a store to the state buffers
        for k in range(per_lane):
            li = lane + k * lanes
            valid = li < n
            xv = vec3(scalar(0.0), scalar(0.0), scalar(0.0))
            if valid:
                pl = P[li]
                xv = vec3(pl[0], pl[1], pl[2])
            wp.tile_scatter_masked(X, li, xv, valid)

    @wp.func
    def store(P: Any, X: Any, Vel: Any, x_out: wp.array(dtype=vec3), v_out: wp.array(dtype=vec2), base: int,
              lane: int, lanes: int, per_lane: int):
        # the block's state into a state buffer (its positions unpacked first)
        unpack(P, X, lane, lanes, per_lane)
        wp.tile_store(x_out, X, offset=base)
        wp.tile_store(v_out, Vel, offset=base)

    return pack, store


@functools.lru_cache(maxsize=None)
def onchip_kernel(scalar, variant: StepVariant, n: int, lanes: int = MAX_BLOCK, cells: int = 0):
    """Build the on-chip chunk kernel for floating type ``scalar``, ``n`` particles per realisation
    and blocks of at most ``lanes`` lanes (CUDA's register bound, ``launch_bounds``).

    ``cells = 0``: the Verlet list ``lst`` is the HashGrid path's, built before the launch.
    ``cells`` > 0: the block builds it at the launch's start from its shared tiles, on the
    batch's grid of ``cells`` x ``cells`` cells (:func:`block_list_funcs`), the HashGrid path's
    list entry for entry (tested), and so is the trajectory.

    Launched by :meth:`OnChip.launch`: block g advances realisation g by ``steps`` steps from
    ``s_in`` (clock n0) with the list ``lst``; it writes the state of step n0 + steps - 1 to
    ``s_last`` and that of n0 + steps to ``s_final`` (their clocks are set after the launch:
    blocks run in any order, and one block's clock write could reach another before it reads).
    ``variant`` is the run's :class:`~warpgran.engine.integrate.StepVariant` (integrating).
    """
    if not variant.integrate or variant.track_overlap or variant.freezable:
        raise ValueError("the on-chip kernel runs the dynamics only (not the relaxation or a force evaluation)")
    vec2, vec4 = wp.types.vector(2, scalar), wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    StepState, StepRecord = step_buffers(scalar)
    VerletList, ListParams = list_structs(scalar)
    forces, advance = step_phase_funcs(scalar, variant, n)
    pack, store = packed_tile_funcs(scalar, n)
    cell_slots, take_counts, cell_places, list_lanes = block_list_funcs(scalar, n, variant.n_incl, cells)  # where cells > 0
    n_cells = cells * cells  # a compile-time constant, as tile shapes must be

    # at most 65536 / lanes registers a lane (64 at 1024), so that the block can launch
    @wp.kernel(enable_backward=False, module="unique", launch_bounds=lanes)
    def onchip(
        p: StepParams,
        lp: ListParams,
        lst: VerletList,
        s_in: StepState,
        keys: wp.array(dtype=wp.vec2ui),
        consts: wp.array(dtype=vec4),
        radius: wp.array(dtype=scalar),
        steps: int,
        cell_counts: wp.array(dtype=wp.int32),  # scratch: grains a cell, zero between launches
        # outputs
        s_last: StepState,
        s_final: StepState,
        rec: StepRecord,
    ):
        g, lane = wp.tid()
        lanes = wp.block_dim()
        base = g * n
        X = wp.tile_load(s_in.x, shape=n, offset=base, storage="shared")
        Vel = wp.tile_load(s_in.v, shape=n, offset=base, storage="shared")
        Rad = wp.tile_load(radius, shape=n, offset=base, storage="shared")
        F = wp.tile_zeros(shape=n, dtype=vec2, storage="shared")
        per_lane = (n + lanes - 1) // lanes  # the same for every lane: the barriers below are uniform
        if wp.static(cells > 0):
            # ---- the Verlet list from this block's positions: grains counted into cells, grouped
            Cell = wp.tile_zeros(shape=n, dtype=wp.int32, storage="shared")
            Slot = wp.tile_zeros(shape=n, dtype=wp.int32, storage="shared")
            cell_slots(X, Cell, Slot, cell_counts, g, lp.cell_inv, lane, lanes, per_lane)
            Count = wp.tile_zeros(shape=n_cells, dtype=wp.int32, storage="shared")
            First = wp.tile_zeros(shape=n_cells, dtype=wp.int32, storage="shared")
            take_counts(cell_counts, Count, First, g, lane, lanes)
            Idx = wp.tile_zeros(shape=n, dtype=wp.int32, storage="shared")
            cell_places(Cell, Slot, First, Idx, lane, lanes, per_lane)
            list_lanes(lp, lst, X, Rad, Idx, First, Count, g, lane, lanes, per_lane)
        # the steps read and write positions and radii packed (x, y, layer, r); X is the launch's
        # start until it is unpacked for a store
        P = wp.tile_empty(shape=n, dtype=vec4, storage="shared")
        pack(X, Rad, P, lane, lanes, per_lane)
        step_n = s_in.clock[0]
        kc = cycle_step(p, step_n)  # then counted: one remainder a launch, not one a particle-step
        for s in range(steps):
            last = s == steps - 1
            if last:
                # the last step's input is what the other state buffer holds after step launches
                store(P, X, Vel, s_last.x, s_last.v, base, lane, lanes, per_lane)
            forces(p, lst, rec, P, Vel, F, g, lane, lanes, per_lane, step_n, last)
            advance(p, lst, rec, keys, consts, P, Vel, F, g, lane, lanes, per_lane, step_n, kc)
            step_n = step_n + wp.int64(1)
            kc = wp.where(kc + 1 == int(p.steps_per_cycle), 0, kc + 1)
        store(P, X, Vel, s_final.x, s_final.v, base, lane, lanes, per_lane)

    return onchip


class OnChip:
    """The on-chip path of a simulation: its kernel (:func:`onchip_kernel`), the lanes of a block
    and where the Verlet list is built.

    ``options`` are the simulation's :class:`~warpgran.engine.options.EngineOptions`
    (``onchip_lanes``, ``onchip_list``); ``cells`` the grid's cells per axis; ``R`` the batch's
    realisations. Raises :class:`~warpgran.engine.faults.SimulationError` where a realisation does
    not fit one block.
    """

    def __init__(self, scalar, variant: StepVariant, n: int, device, options, cells: int, R: int):
        #: lanes per block (:func:`block_dim`)
        self.lanes = block_dim(n, device, options.onchip_lanes)
        #: where the Verlet list is built: "grid" (before each launch) or "block" (in the launch)
        self.list = choose_onchip_list(options, n, scalar, device, self.lanes, cells)
        cells = cells if self.list == "block" else 0
        if not fits(n, scalar, device, self.lanes, cells):
            raise SimulationError(f"run.engine = 'onchip': a realisation of {n} particles needs "
                                  f"{shared_bytes(n, scalar, cells)} bytes of shared memory, more than the "
                                  f"{shared_limit(device, self.lanes)} a block may use on {device}; "
                                  f"use run.engine = 'hashgrid'")
        #: whether the block builds the list at a launch's start (else it is rebuilt before the launch)
        self.block_list = cells > 0
        self.kernel = onchip_kernel(scalar, variant, n, max(self.lanes, 32), cells)
        self.device = device
        #: the block list's cell counts, a row of cells^2 for each of the R realisations, zero
        #: between launches (one unused entry with the grid's list)
        self.cell_counts = wp.zeros(max(1, R * cells * cells), dtype=wp.int32, device=device)

    @classmethod
    def of(cls, sim, variant: StepVariant):
        """The on-chip path of a :class:`~warpgran.engine.simulation.Simulation` ``sim`` whose
        dynamics is ``variant``, or None on the HashGrid path."""
        if sim.path != "onchip":
            return None
        return cls(sim.scalar, variant, sim.n, sim.device, sim.options, sim.layout.cells, sim.R)

    @staticmethod
    def check_observers(observers):
        """Raise :class:`~warpgran.engine.faults.SimulationError` unless every observer samples at
        chunk ends (``chunk_only``): a launch runs a whole chunk, so no per-step kernel can run."""
        for ob in observers:
            if not getattr(ob, "chunk_only", False):
                raise SimulationError(f"run.engine = 'onchip' runs a chunk per launch: observer "
                                      f"{type(ob).__name__} must sample at chunk ends (chunk_only = True)")

    def launch(self, p, lst: NeighborList, states, start: int, clocks: wp.array, keys, consts, radius, steps: int,
               rec) -> int:
        """Advance every realisation ``steps`` steps from state buffer ``start`` (of the two
        ``StepState``s ``states``) with the list ``lst``, leave the buffers and their ``clocks`` as
        ``steps`` step launches would, and return the buffer that holds the final state."""
        final = start ^ (steps % 2)
        last = 1 - final
        wp.launch_tiled(self.kernel, dim=[lst.R], block_dim=self.lanes, device=self.device,
                        inputs=[p, lst.params, lst.record, states[start], keys, consts, radius, steps,
                                self.cell_counts],
                        outputs=[states[last], states[final], rec])
        wp.launch(set_clocks, dim=1, device=self.device, inputs=[clocks, start, last, final, steps])
        return final


@wp.kernel(enable_backward=False)
def set_clocks(clock: wp.array(dtype=wp.int64), start: int, last: int, final: int, steps: int):
    # after an on-chip launch of `steps` steps from clock[start]: the clocks of the two buffers
    # as step launches leave them (start is one of last, final: read it before either write)
    n0 = clock[start]
    clock[last] = n0 + wp.int64(steps - 1)
    clock[final] = n0 + wp.int64(steps)
