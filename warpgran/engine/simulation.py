"""The simulation: state, parameters, grid and kernels of a batch of realisations on one device.

A batch holds R realisations of the same scene type, each with the same number n of particles
(inclusions first, then grains), stored flat: particle ``j`` of batch slot ``g`` is index
``g * n + j``. Slot ``g`` runs realisation ``indices[g]``; its initial state and noise depend
only on ``(run.seed, indices[g])``, never on R or on the slot, so a realisation's trajectory is
the same bitwise in any batch on the same device and precision.

Library use::

    import warpgran as wg
    cfg = wg.load_config("configs/smoke.toml", overrides=["inclusions.mode=fixed", "inclusions.d=1.0"])
    sim = wg.Simulation(cfg, device="cpu")
    sim.run(cycles=2)
    x, v = sim.positions(), sim.velocities()        # (R, n, 2) numpy arrays
    F = sim.inclusion_grain_forces()                 # (R, n_incl, 2): F_a, F_b of the last step
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Iterable, Sequence

import numpy as np
import warp as wp

from . import faults, onchip, relaxation
from .options import DEFAULT_OPTIONS, OVERLAP_MAX_PARTICLES, EngineOptions, choose_path, resolve_device
from ..config.sections import OMEGA, SLOT_KEYS
from ..config.loading import Config
from .integrate import DRIFT_WEIGHT, StepVariant, ou_constants, step_buffers, step_kernel
from .neighbors import (grid_dim, layer_z, layers_per_realisation, max_neighbors, neighbor_list_kernel,
    rebuild_interval)
from .noise import DYNAMICS_STREAM, RELAX_STREAM, realisation_key
from .scene import SceneState, build_scene
from .faults import SimulationError
from .space import wrap_np

log = logging.getLogger(__name__)

#: status-array layout written by the kernels: code, slot, particle, step mod 1e9, step div 1e9
_STATUS_LEN = 8
#: status checks (a host synchronisation) at least this often, in steps
CHECK_EVERY_STEPS = 5000


class Simulation:
    """A batch of independent realisations of one scene on one Warp device.

    Parameters
    ----------
    cfg:
        A validated :class:`~warpgran.config.Config`.
    realisations:
        Global realisation indices to run in this batch (default ``range(cfg.run.realisations)``).
    device:
        Warp device (``cpu``, ``cuda:0``, ``auto``); default ``cfg.run.device``.
    relax:
        Remove initial overlaps by a soft relaxation (default True; tests may set states directly).
    scenes:
        Optional prebuilt :class:`~warpgran.scene.SceneState` per realisation (all of the same n).
    slot_configs:
        Optional config per realisation (batch slot), for a batch that holds several sweep points
        of one condition (``run.batch_by = "condition"``): each may differ from ``cfg`` only in
        :data:`SLOT_KEYS` (the fixed pair's geometry and the point's seed). A slot's scene and
        noise then come from ``(slot_configs[g], realisations[g])``, so each realisation runs
        bit for bit as in a batch of its own point.
    options:
        :class:`EngineOptions` (how to run, not what; default :data:`DEFAULT_OPTIONS`).
    """

    def __init__(self, cfg: Config, realisations: Iterable[int] | None = None, device: str | None = None,
                 relax: bool = True, scenes: Sequence[SceneState] | None = None,
                 slot_configs: Sequence[Config] | None = None, options: EngineOptions | None = None):
        self.cfg = cfg
        self.options = options or DEFAULT_OPTIONS
        self.indices = np.asarray(list(range(cfg.run.realisations)) if realisations is None else list(realisations),
                                  dtype=np.int64)
        if self.indices.size == 0:
            raise ValueError("a simulation needs at least one realisation")
        self.slot_configs = list(slot_configs) if slot_configs is not None else [cfg] * len(self.indices)
        if len(self.slot_configs) != len(self.indices):
            raise ValueError("slot_configs and realisations differ in length")
        for c in {id(c): c for c in self.slot_configs if c is not cfg}.values():  # each point's config once
            key = cfg.first_difference(c, ignore=SLOT_KEYS)
            if key:
                raise ValueError(f"slot config differs from the batch's in {key} (only {', '.join(SLOT_KEYS)} "
                                 f"may differ within a batch)")
        self.device = resolve_device(device or cfg.run.device)
        self.scalar = wp.float64 if cfg.run.precision == "float64" else wp.float32
        self._np_scalar = np.float64 if cfg.run.precision == "float64" else np.float32
        self.scenes = (list(scenes) if scenes is not None
                       else [build_scene(c, int(i)) for c, i in zip(self.slot_configs, self.indices)])
        if len(self.scenes) != len(self.indices):
            raise ValueError("scenes and realisations differ in length")
        self.n = self.scenes[0].n
        self.n_incl = self.scenes[0].n_incl
        if any(s.n != self.n or s.n_incl != self.n_incl for s in self.scenes):
            raise ValueError("all scenes of a batch must have the same particle and inclusion counts")
        self.R = len(self.indices)
        #: the step path, "hashgrid" or "onchip" (:attr:`EngineOptions.path`, else ``run.engine``)
        self.path = self.options.path or choose_path(cfg, self.n, self.device)
        self.spc = cfg.steps_per_cycle
        self.rebuild_every = rebuild_interval(cfg)
        if self.spc % self.rebuild_every:
            raise SimulationError(f"neighbors.rebuild_every = {self.rebuild_every}: must divide the "
                                  f"{self.spc} steps per cycle")
        #: objects with ``launch_step(sim)`` and ``launch_chunk(sim)`` that launch accumulator
        #: kernels; they are captured into the chunk graph with the dynamics (see :meth:`run`)
        self.observers: list = []
        self._graphs: dict[int, object] = {}
        self._warm = False
        self._failed: str | None = None
        self._build_device_state()
        self._build_kernels()
        if relax:
            self.relax()

    # ------------------------------------------------------------------ construction
    def _build_device_state(self):
        cfg, R, n, sc = self.cfg, self.R, self.n, self._np_scalar
        diameter = np.concatenate([s.diameter for s in self.scenes])
        self.mass = np.concatenate([s.mass for s in self.scenes])
        self.gamma = np.concatenate([s.gamma for s in self.scenes])
        self.tray = np.concatenate([s.tray for s in self.scenes])
        self.diameter = diameter
        vec2 = wp.types.vector(2, self.scalar)
        vec3 = wp.types.vector(3, self.scalar)
        vec4 = wp.types.vector(4, self.scalar)
        self._vec2, self._vec3, self._vec4 = vec2, vec3, vec4
        dev = self.device
        # one HashGrid for the batch (see warpgran.neighbors): x and y wrap modulo dim, and slot g
        # lives in z layer m g + 1
        dim = grid_dim(cfg.box.L, 1.0 + cfg.grains.polydispersity, cfg.neighbors.skin)
        self.cell_width = cfg.box.L / dim
        self._cells = dim
        query_max = 0.5 * cfg.sigma_max + 0.5 * (1.0 + cfg.grains.polydispersity) + cfg.neighbors.skin
        self._layers = layers_per_realisation(query_max, self.cell_width)
        self._z = np.repeat(layer_z(np.arange(R), self._layers, self.cell_width), n)
        x = self._with_layers(np.concatenate([s.x for s in self.scenes]))
        self._xbuf = [wp.array(x, dtype=vec3, device=dev), wp.array(x, dtype=vec3, device=dev)]
        self._vbuf = [wp.zeros(R * n, dtype=vec2, device=dev), wp.zeros(R * n, dtype=vec2, device=dev)]
        self._clockbuf = wp.zeros(2, dtype=wp.int64, device=dev)
        self._clocks = [self._clockbuf[0:1], self._clockbuf[1:2]]
        self._cur = 0  # which buffer (and clock slot) holds the current state
        self.force = wp.zeros(R * n, dtype=vec2, device=dev)
        self.image = wp.zeros(R * n, dtype=wp.vec2i, device=dev)
        # grain forces on the inclusions, row step % rows (see keep_inclusion_force_history)
        self.force_grains_on_incl = wp.zeros((1, max(R * self.n_incl, 1)), dtype=vec2, device=dev)
        self._forces_evaluated = False  # whether the last evaluation was evaluate_forces (no step)
        self.chunk_steps = self.rebuild_every
        self.radius = wp.array((0.5 * diameter).astype(sc), dtype=self.scalar, device=dev)
        self.overlap_max = wp.zeros(R, dtype=self.scalar, device=dev)
        self.frozen = wp.zeros(R, dtype=wp.int32, device=dev)
        self.status = wp.zeros(_STATUS_LEN, dtype=wp.int32, device=dev)
        keys = np.stack([realisation_key(c.run.seed, int(i)) for c, i in zip(self.slot_configs, self.indices)])
        self.keys = wp.array(keys, dtype=wp.vec2ui, device=dev)
        self.consts = wp.array(self._consts(self.gamma, self.tray, self.mass).astype(sc), dtype=vec4, device=dev)
        self.grid = wp.HashGrid(dim, dim, self._layers * R, device=dev, dtype=self.scalar)
        self.grid.reserve(R * n)
        # neighbour lists: buffer 0, and buffer 1 for the overlapped rebuild (see run()). Each
        # buffer holds the positions it was built from (the skin check's reference), the lists
        # and the grid order of its rebuild
        self._overlap = self._choose_overlap()
        self._lists = []
        for _ in range(2 if self._overlap else 1):
            self._lists.append(dict(
                x_ref=wp.array(x, dtype=vec3, device=dev),
                count=wp.zeros(R * n, dtype=wp.int32, device=dev),
                nbr=wp.zeros((max_neighbors(cfg), R * n), dtype=wp.int32, device=dev),
                order=wp.array(np.arange(R * n, dtype=np.int32), dtype=wp.int32, device=dev)))
        self.x_build, self.nbr_count, self.nbr = (self._lists[0][k] for k in ("x_ref", "count", "nbr"))
        # the step kernel's records of these arrays (warpgran.integrate.step_buffers): the two
        # state buffers and the list buffers are fixed for the simulation's life
        StepState, VerletList, _ = step_buffers(self.scalar)
        self._states = []
        for k in range(2):
            st = StepState()
            st.clock, st.x, st.v = self._clocks[k], self._xbuf[k], self._vbuf[k]
            self._states.append(st)
        self._list_records = []
        for lst in self._lists:
            vl = VerletList()
            vl.order, vl.count, vl.nbr, vl.x_ref = lst["order"], lst["count"], lst["nbr"], lst["x_ref"]
            self._list_records.append(vl)
        self._record = self._step_record()
        self._foreign = wp.zeros(R * n, dtype=wp.int32, device=dev)
        self._list_kernel = neighbor_list_kernel(self.scalar)
        self._side = wp.Stream(dev) if self._overlap and wp.get_device(dev).is_cuda else None

    def _choose_overlap(self) -> bool:
        if self.path == "onchip":
            return False  # the list is built before each on-chip launch, which runs its whole interval
        half = self.rebuild_every // 2
        possible = self.rebuild_every % 2 == 0 and half >= 2
        if self.options.overlap is None:
            # halves of fewer than 8 steps are shorter than a side rebuild (on an H100 at R = 8,
            # dt = 1e-3, halves of 4 steps: 29.2 against 22.2 us/step without, docs/benchmarks.md)
            return (possible and half >= 8 and wp.get_device(self.device).is_cuda
                    and self.R * self.n <= OVERLAP_MAX_PARTICLES)
        return bool(self.options.overlap) and possible

    def _with_layers(self, xy: np.ndarray) -> np.ndarray:
        x = np.empty((self.R * self.n, 3))
        x[:, :2] = xy.reshape(-1, 2)
        x[:, 2] = self._z
        return x.astype(self._np_scalar)

    @property
    def x(self) -> wp.array:
        """Device positions of the current step (vec3; z encodes the realisation's grid layer)."""
        return self._xbuf[self._cur]

    @property
    def v(self) -> wp.array:
        """Device velocities of the current step (vec2)."""
        return self._vbuf[self._cur]

    @property
    def clock(self) -> wp.array:
        """Device step counter of the current step (int64, one element)."""
        return self._clocks[self._cur]

    def _consts(self, gamma, tray, mass):
        c = ou_constants(mass, gamma, self.cfg.run.dt)
        return np.concatenate([c, tray[:, None]], axis=1)

    def _build_kernels(self):
        cfg, S = self.cfg, self.scalar
        fixed = cfg.inclusions.mode in ("fixed", "single") and self.n_incl > 0
        # pinned inclusions are left out of each other's lists (warpgran.neighbors)
        self._pinned_pair = int(fixed and self.n_incl > 1)
        noise = cfg.noise.Lambda_x > 0 or cfg.noise.Lambda_y > 0
        run = StepVariant(noise=noise, tray=cfg.drive.A0 > 0, n_incl=self.n_incl, pinned=fixed,
                          zero_velocity=cfg.inclusions.fixed_velocity == "zero")
        # the initial relaxation holds every inclusion, tracks overlaps and freezes done realisations
        relax = dict(tray=False, n_incl=self.n_incl, pinned=self.n_incl > 0, zero_velocity=True,
                     track_images=False, track_overlap=True, freezable=True)
        run = dataclasses.replace(run, gather=self.options.gather)
        relax["gather"] = self.options.gather
        variants = {
            "run": run,
            "forces": dataclasses.replace(run, integrate=False),
            "quench": StepVariant(noise=False, **relax),
            "anneal": StepVariant(noise=noise, **relax),
        }
        self._SP = step_kernel(S, variants["run"])[0]
        self._kernels = {mode: step_kernel(S, v)[1] for mode, v in variants.items()}
        self._onchip = None
        if self.path == "onchip":
            lanes = onchip.block_dim(self.n, self.device, self.options.onchip_lanes)
            cells = self._cells if self.options.onchip_list == "block" else 0
            if not onchip.fits(self.n, S, self.device, lanes, cells):
                raise SimulationError(f"run.engine = 'onchip': a realisation of {self.n} particles needs "
                                      f"{onchip.shared_bytes(self.n, S, cells)} bytes of shared memory, more than "
                                      f"the {onchip.shared_limit(self.device, lanes)} a block may use on "
                                      f"{self.device}; use run.engine = 'hashgrid'")
            self._onchip = onchip.onchip_kernel(S, run, self.n, max(lanes, 32), cells)
            self._onchip_lanes = lanes
            self._onchip_block_list = cells > 0
            self._cell_inv = S(1.0) / S(self.cell_width)
        sp = self._SP()
        sp.k = S(cfg.contact.k)
        sp.gamma = S(cfg.contact.gamma)
        sp.max_overlap = S(cfg.contact.max_overlap)
        sp.reach_extra = S(0.5 * (1.0 + cfg.grains.polydispersity) + cfg.neighbors.skin)
        sp.dt = S(cfg.run.dt)
        w = DRIFT_WEIGHT[cfg.integrator.scheme]
        sp.drift_old = S(w * cfg.run.dt)
        sp.drift_new = S((1.0 - w) * cfg.run.dt)
        sp.L = S(cfg.box.L)
        sp.A0_omega = S(cfg.drive.A0 * OMEGA)
        sp.tray_offset = S(0.5 if cfg.integrator.tray_time == "midpoint" else 0.0)
        sp.steps_per_cycle = self.spc
        sp.sqrt_Lambda_x = S(math.sqrt(cfg.noise.Lambda_x))
        sp.sqrt_Lambda_y = S(math.sqrt(cfg.noise.Lambda_y))
        sp.half_skin = S(0.5 * cfg.neighbors.skin)
        sp.n = self.n
        sp.stream = DYNAMICS_STREAM
        ap = self._SP()
        for f in ("k", "gamma", "max_overlap", "reach_extra", "dt", "drift_old", "drift_new", "L", "A0_omega", "tray_offset",
                  "steps_per_cycle", "sqrt_Lambda_x", "sqrt_Lambda_y", "half_skin", "n"):
            setattr(ap, f, getattr(sp, f))
        ap.stream = RELAX_STREAM
        self._params = {"run": sp, "forces": sp, "quench": ap, "anneal": ap}
        self._list_cut = S(cfg.neighbors.skin)

    # ------------------------------------------------------------------ stepping
    def _build_lists(self, b: int):
        # grid and lists of buffer b from its reference positions x_ref
        lst = self._lists[b]
        self.grid.build(lst["x_ref"], self.cell_width)
        p = self._params["run"]
        wp.launch(self._list_kernel, dim=self.R * self.n, device=self.device,
                  inputs=[self.grid.id, lst["x_ref"], self.radius, p.reach_extra, self._list_cut, p.L, self.n,
                          self.n_incl, self._pinned_pair],
                  outputs=[lst["count"], lst["nbr"], lst["order"], self._foreign, self.status])

    def _rebuild(self):
        wp.copy(self.x_build, self.x)
        self._build_lists(0)

    def _step_record(self):
        # the step kernel's record of its output arrays; made again when one is replaced
        rec = step_buffers(self.scalar)[2]()
        rec.force, rec.force_grains_on_incl, rec.image = self.force, self.force_grains_on_incl, self.image
        rec.overlap_max, rec.status = self.overlap_max, self.status
        return rec

    def _launch_dynamics(self, mode: str, cur: int, nxt: int, b: int = 0, snap: int = -1):
        # one step kernel: state cur -> nxt with list buffer b; snap >= 0: x(n) into buffer snap
        consts = self._relax_consts if mode == "quench" else self.consts
        wp.launch(self._kernels[mode], dim=self.R * self.n, device=self.device,
                  inputs=[self._params[mode], self._list_records[b], self._states[cur], self.keys, consts,
                          self.radius, self.frozen, int(snap >= 0)],
                  outputs=[self._states[nxt], self._record,
                           self._lists[snap]["x_ref"] if snap >= 0 else self._lists[b]["x_ref"]])

    def _launch_step(self, mode: str = "run", b: int = 0, snap: int = -1):
        cur, nxt = self._cur, 1 - self._cur
        self._launch_dynamics(mode, cur, nxt, b, snap)
        if mode == "run":
            # observers see step n: x(n), v(n), F(x(n), v(n)) and the clock n (the old buffers)
            for ob in self.observers:
                ob.launch_step(self)
        self._cur = nxt

    def _overlapped_steps(self, steps: int):
        # two halves of h steps; half k steps with the list built from x at the start of half
        # k - 1 (buffer k % 2, valid for 2h = rebuild_every steps, the plain interval) while
        # the list for half k + 1 is built from x at the start of half k, on a side stream on
        # CUDA (in order on the CPU). Buffer 0 holds a valid list at entry (run() builds it)
        h = steps // 2
        main = wp.get_stream(self.device) if self._side is not None else None
        for b in (0, 1):
            self._launch_step("run", b, snap=1 - b)
            if main is not None:
                self._side.wait_stream(main)
                with wp.ScopedStream(self._side):
                    self._build_lists(1 - b)
            else:
                self._build_lists(1 - b)
            for _ in range(h - 1):
                self._launch_step("run", b)
            if main is not None:
                main.wait_stream(self._side)

    def _launch_onchip(self, steps: int):
        # the whole interval in one launch, a block per realisation (warpgran.onchip), then the
        # two clocks as `steps` step launches leave them
        start = self._cur
        final = start ^ (steps % 2)
        last = 1 - final
        wp.launch_tiled(self._onchip, dim=[self.R], block_dim=self._onchip_lanes, device=self.device,
                        inputs=[self._params["run"], self._list_records[0], self._states[start], self.keys,
                                self.consts, self.radius, steps, self._cell_inv, self._list_cut, self._pinned_pair],
                        outputs=[self._states[last], self._states[final], self._record])
        wp.launch(onchip.set_clocks, dim=1, device=self.device,
                  inputs=[self._clockbuf, start, last, final, steps])
        self._cur = final

    def _chunk(self, steps: int, mode: str = "run"):
        if self._onchip is not None and mode == "run":
            if not self._onchip_block_list:
                self._rebuild()  # else the block builds the same list at the launch's start
            self._launch_onchip(steps)
        elif self._overlap and mode == "run" and steps == self.rebuild_every:
            self._overlapped_steps(steps)
        else:
            self._rebuild()
            for _ in range(steps):
                self._launch_step(mode)
        #: steps of the chunk whose end the observers' ``launch_chunk`` sees (rebuild_every, or fewer
        #: for the remainder of a run)
        self.chunk_steps = steps
        if mode == "run":
            for ob in self.observers:
                ob.launch_chunk(self)

    def _use_graph(self) -> bool:
        return wp.get_device(self.device).is_cuda

    def _replay_chunks(self, count: int):
        S = self.rebuild_every
        if not self._use_graph():
            for _ in range(count):
                self._chunk(S)
            return
        while count > 0:
            # a chunk's graph depends on which buffer it starts from (both occur if S is odd)
            start = self._cur
            graph = self._graphs.get(start)
            if graph is None:
                if not self._warm:
                    self._chunk(S)  # a real chunk: loads every module and warms the grid before capture
                    self._warm = True
                    count -= 1
                    continue
                with wp.ScopedCapture(device=self.device) as cap:  # records, does not execute
                    self._chunk(S)
                self._cur = start
                graph = self._graphs[start] = cap.graph
            wp.capture_launch(graph)
            self._cur = start ^ (S % 2)
            count -= 1

    def evaluate_forces(self) -> "Simulation":
        """Rebuild the grid and evaluate the contact forces of the current state, without stepping."""
        self._require_ok()
        self._rebuild()
        self._launch_dynamics("forces", self._cur, 1 - self._cur)
        self._forces_evaluated = True
        self._check_status()
        return self

    def invalidate_graph(self):
        """Forget the captured chunk graphs (after adding observers or changing parameters)."""
        self._graphs = {}

    def run(self, cycles: int | None = None, steps: int | None = None) -> "Simulation":
        """Advance every realisation by ``cycles`` tray periods (or ``steps`` time steps).

        Order of operations, per chunk of ``rebuild_every`` steps::

            rebuild the HashGrid from x (one z layer per realisation); x_build <- x
            repeat rebuild_every times, with state buffers A (step n) and B (step n + 1):
                one fused kernel, a thread per particle:
                    F_i <- contact forces of (x_A, v_A) over i's neighbours; grain forces on inclusions
                    v_B, x_B <- the integrator (v_s at t or t + dt/2; noise keyed by (key, n, particle))
                    clock_B <- clock_A + 1   (device counter: a captured graph sees it advance)
                observers' per-step kernels (they see x_A, v_A, F and clock_A = n)
                swap A and B
            observers' per-chunk kernels (they see the state after the chunk; gated on the clock)

        Overlapped rebuild (on CUDA for batches of at most ``OVERLAP_MAX_PARTICLES`` particles,
        where a step leaves most of the GPU idle; see :class:`EngineOptions`): the chunk is two halves
        of ``rebuild_every / 2`` steps; the first step of a half also copies x into the other
        list buffer, whose grid and lists are then built on a side stream while the half's
        remaining steps run with the list built at the start of the previous half (valid for
        ``rebuild_every`` steps, as in the plain schedule). The lists are in index order, so
        both schedules give the same trajectory bit for bit.

        Observers gate themselves on the device clock, so the same graph serves every chunk.
        Add observers before the first ``run`` (or call :meth:`invalidate_graph`).

        On CUDA a chunk is captured once as a graph and replayed. The kernels' status record is
        checked every ``CHECK_EVERY_STEPS`` steps and at the end; on instability this raises
        :class:`SimulationError` naming the realisation, step, particle and likely cause, and
        the state may no longer be read.
        """
        self._require_ok()
        if self._onchip is not None:
            for ob in self.observers:
                if not getattr(ob, "chunk_only", False):
                    raise SimulationError(f"run.engine = 'onchip' runs a chunk per launch: observer "
                                          f"{type(ob).__name__} must sample at chunk ends (chunk_only = True)")
        if (cycles is None) == (steps is None):
            raise ValueError("give exactly one of cycles or steps")
        self._forces_evaluated = False  # graph replays run no Python: reset it here, not per chunk
        total = int(cycles) * self.spc if cycles is not None else int(steps)
        if total < 0:
            raise ValueError("cannot run backwards")
        S = self.rebuild_every
        full, rest = divmod(total, S)
        per_check = max(1, CHECK_EVERY_STEPS // S)
        done = 0
        if self._overlap and full:
            self._rebuild()  # the overlapped chunks start from a list in buffer 0
        while done < full:
            k = min(per_check, full - done)
            self._replay_chunks(k)
            done += k
            self._check_status()
        if rest:
            self._chunk(rest)
            self._check_status()
        return self

    def relax(self):
        """Relax the initial state in place: the lattice melted, overlaps quenched, jammed packings
        grown back, until each realisation's largest overlap is below ``scene.overlap_tolerance``;
        the clock restarts at 0 (:func:`warpgran.relaxation.relax`, where the steps are described)."""
        relaxation.relax(self)

    # ------------------------------------------------------------------ safety
    def _check_status(self):
        faults.check_status(self)

    def _soft_contact_cause(self) -> str | None:
        return faults.soft_contact_cause(self)

    def _require_ok(self):
        if self._failed:
            raise SimulationError("this simulation failed earlier and holds no valid state: " + self._failed)

    # ------------------------------------------------------------------ state access
    @property
    def step(self) -> int:
        """Steps taken since the initial state."""
        return int(self.clock.numpy()[0])

    @property
    def time(self) -> float:
        """Simulated time [tau] = step * dt (exact integer steps underneath)."""
        return self.step * self.cfg.run.dt

    def _host(self, arr, width=2):
        self._require_ok()
        a = arr.numpy().astype(np.float64)
        return a.reshape(self.R, -1, a.shape[-1])[..., :width] if a.ndim > 1 else a.reshape(self.R, -1)

    def positions(self, unwrapped: bool = False) -> np.ndarray:
        """Positions (R, n, 2) [sigma_g], wrapped into [0, L) or unwrapped with image counts."""
        x = self._host(self.x)
        if unwrapped:
            x = x + self.cfg.box.L * self.image.numpy().reshape(self.R, self.n, 2)
        return x

    def velocities(self) -> np.ndarray:
        """Velocities (R, n, 2) [sigma_g/tau]."""
        return self._host(self.v)

    def contact_forces(self) -> np.ndarray:
        """Total contact force on every particle from the last force evaluation (R, n, 2) [m0 sigma_g/tau^2]."""
        return self._host(self.force)

    def inclusion_grain_forces(self) -> np.ndarray:
        """Grain contact force on each inclusion from the last force evaluation (R, n_incl, 2)."""
        if self.n_incl == 0:
            return np.zeros((self.R, 0, 2))
        self._require_ok()
        rows = self.force_grains_on_incl.shape[0]
        last = self.step if self._forces_evaluated else self.step - 1  # the step the forces belong to
        a = self.force_grains_on_incl.numpy()[last % rows].astype(np.float64)
        return a.reshape(self.R, self.n_incl, 2)

    def keep_inclusion_force_history(self):
        """Keep the grain forces on the inclusions of every step of a chunk, not only the last.

        ``force_grains_on_incl`` becomes a ring of ``rebuild_every`` rows, row ``step % rows``
        holding the forces of that step, so that an accumulator can read a whole chunk at its end
        (:class:`warpgran.observables.PairForces`) instead of launching a kernel every step.
        """
        rows = self.rebuild_every
        if self.force_grains_on_incl.shape[0] != rows:
            self.force_grains_on_incl = wp.zeros((rows, self.force_grains_on_incl.shape[1]), dtype=self._vec2,
                                                 device=self.device)
            self._record = self._step_record()  # the old record names the old array
            self.invalidate_graph()

    def set_state(self, x: np.ndarray | None = None, v: np.ndarray | None = None):
        """Overwrite positions and/or velocities, shape (R, n, 2) (wrapped into the box)."""
        L = self.cfg.box.L
        if x is not None:
            # round to the kernel precision first, then wrap: wrapping in float64 and casting can
            # turn a position just below L into exactly L
            x = np.asarray(x, dtype=np.float64).reshape(self.R * self.n, 2).astype(self._np_scalar)
            x = wrap_np(x, self._np_scalar(L))
            x3 = self._with_layers(x)
            self.x.assign(x3)
            self.x_build.assign(x3)
        if v is not None:
            self.v.assign(np.asarray(v, dtype=np.float64).reshape(self.R * self.n, 2).astype(self._np_scalar))

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to continue this batch exactly (host copies, native precision).

        Keys: ``x`` (R n, 3), ``v`` (R n, 2), ``image`` (R n, 2), ``clock`` (1,), ``indices`` (R,).
        The noise needs no state: it is a function of (key, step, particle).
        """
        self._require_ok()
        return {"x": self.x.numpy().copy(), "v": self.v.numpy().copy(), "image": self.image.numpy().copy(),
                "clock": self.clock.numpy().copy(), "indices": self.indices.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]):
        """Restore a :meth:`state_dict` of a batch with the same realisations and config."""
        if not np.array_equal(np.asarray(state["indices"]), self.indices):
            raise ValueError("checkpoint holds other realisations than this batch")
        self.x.assign(state["x"])
        self.x_build.assign(state["x"])
        self.v.assign(state["v"])
        self.image.assign(state["image"])
        self.clock.assign(state["clock"])
        self.status.zero_()
        self._failed = None

    def grain_kinetic_energies(self) -> tuple[np.ndarray, np.ndarray]:
        """Per realisation (e_k, t_k) of the grains now: (1/N) sum m|v|^2/2 and with v - V_cm (R,) each."""
        v = self.velocities()[:, self.n_incl:]
        m = self.mass.reshape(self.R, self.n)[:, self.n_incl:]
        ek = 0.5 * np.mean(m * np.sum(v * v, axis=-1), axis=1)
        vcm = np.sum(m[..., None] * v, axis=1) / np.sum(m, axis=1)[:, None]
        dv = v - vcm[:, None, :]
        tk = 0.5 * np.mean(m * np.sum(dv * dv, axis=-1), axis=1)
        return ek, tk
