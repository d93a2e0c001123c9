"""The simulation: state, parameters, Verlet lists and step schedule of a batch of realisations on one device.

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

import logging
from typing import Iterable, Sequence

import numpy as np
import warp as wp

from . import faults, onchip, relaxation, wide
from .options import DEFAULT_OPTIONS, EngineOptions, choose_overlap, choose_path, resolve_device
from ..config.loading import Config
from .integrate import make_step_params, ou_constants, step_buffers, step_kernel, step_state, step_variants
from .neighbors import GridLayout, NeighborList, rebuild_interval
from .noise import DYNAMICS_STREAM, RELAX_STREAM, realisation_key
from .scene import SceneState, batch_scenes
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
        self.device = resolve_device(device or cfg.run.device)
        self.scalar = wp.float64 if cfg.run.precision == "float64" else wp.float32
        #: the numpy type of the kernels' precision (``scalar``)
        self.np_scalar = np.float64 if cfg.run.precision == "float64" else np.float32
        self.slot_configs, self.scenes = batch_scenes(cfg, self.indices, slot_configs, scenes)
        self.n, self.n_incl = self.scenes[0].n, self.scenes[0].n_incl  # intruders first, then grains
        self.n_apart = 0 if cfg.inclusions.mode == "mixture" else self.n_incl  # listed apart from the grid
        self.R = len(self.indices)
        #: the step path, "hashgrid" or "onchip" (:attr:`EngineOptions.path`, else ``run.engine``)
        self.path = self.options.path or choose_path(cfg, self.n, self.R, self.device)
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
        self._quench_consts = None  # set_quench_drag
        self._build_device_state()
        self._build_kernels()
        if relax:
            self.relax()

    # ------------------------------------------------------------------ construction
    def _build_device_state(self):
        cfg, R, n, sc = self.cfg, self.R, self.n, self.np_scalar
        self.diameter = np.concatenate([s.diameter for s in self.scenes])
        self.mass = np.concatenate([s.mass for s in self.scenes])
        self.gamma = np.concatenate([s.gamma for s in self.scenes])
        self.tray = np.concatenate([s.tray for s in self.scenes])
        vec2, vec3 = wp.types.vector(2, self.scalar), wp.types.vector(3, self.scalar)
        dev = self.device
        #: the batch's grid (warpgran.engine.neighbors): x and y wrap modulo its cells, and slot g
        #: lives in z layer m g + 1
        self.layout = GridLayout.of(cfg)
        self._z = self.layout.z(R, n)
        x = self._with_layers(np.concatenate([s.x for s in self.scenes]))
        self._xbuf = [wp.array(x, dtype=vec3, device=dev), wp.array(x, dtype=vec3, device=dev)]
        self._vbuf = [wp.zeros(R * n, dtype=vec2, device=dev), wp.zeros(R * n, dtype=vec2, device=dev)]
        self._clockbuf = wp.zeros(2, dtype=wp.int64, device=dev)
        self._clocks = [self._clockbuf[0:1], self._clockbuf[1:2]]
        self._cur = 0  # which buffer (and clock slot) holds the current state
        self.force = wp.zeros(R * n, dtype=vec2, device=dev)
        self.image = wp.zeros(R * n, dtype=wp.vec2i, device=dev)
        # grain forces on the inclusions, row step % rows (see keep_inclusion_force_history)
        self.force_grains_on_incl = wp.zeros((1, max(R * self.n_apart, 1)), dtype=vec2, device=dev)
        self._forces_evaluated = False  # whether the last evaluation was evaluate_forces (no step)
        self.chunk_steps = self.rebuild_every
        self.radius = wp.array((0.5 * self.diameter).astype(sc), dtype=self.scalar, device=dev)
        self.overlap_max = wp.zeros(R, dtype=self.scalar, device=dev)
        self.frozen = wp.zeros(R, dtype=wp.int32, device=dev)
        self.status = wp.zeros(_STATUS_LEN, dtype=wp.int32, device=dev)
        keys = np.stack([realisation_key(c.run.seed, int(i)) for c, i in zip(self.slot_configs, self.indices)])
        self.keys = wp.array(keys, dtype=wp.vec2ui, device=dev)
        self.consts = self._consts(self.gamma, self.tray)
        #: whether a chunk runs the overlapped rebuild (see :meth:`run`)
        self.overlap = choose_overlap(self.options, self.path, self.rebuild_every, self.device, R * n)
        #: the Verlet lists: the one each chunk starts from, and for the overlapped rebuild a second,
        #: built half an interval ahead in the same grid. Pinned inclusions are left out of each
        #: other's lists (warpgran.engine.neighbors)
        pinned = cfg.inclusions.mode in ("fixed", "single") and self.n_incl > 1
        first = NeighborList(cfg, R, n, self.radius, self.n_apart, pinned)
        self.lists = (first,) + ((NeighborList(cfg, R, n, self.radius, self.n_apart, pinned, first.grid),)
                                 if self.overlap else ())
        # the step kernel's records of the two state buffers, fixed for the simulation's life
        self._states = [step_state(self.scalar, self._clocks[k], self._xbuf[k], self._vbuf[k]) for k in range(2)]
        self._record = self._step_record()
        self._side = wp.Stream(dev) if self.overlap and wp.get_device(dev).is_cuda else None

    def _with_layers(self, xy: np.ndarray) -> np.ndarray:
        x = np.empty((self.R * self.n, 3))
        x[:, :2] = xy.reshape(-1, 2)
        x[:, 2] = self._z
        return x.astype(self.np_scalar)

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

    @property
    def clocks(self) -> wp.array:
        """Both state buffers' step counters (int64, two elements): the current step's, and the
        other buffer's, which holds the last step's input."""
        return self._clockbuf

    def _consts(self, gamma, tray):
        # per particle (a, a/gamma, c, s) of the velocity update (warpgran.engine.integrate)
        c = np.concatenate([ou_constants(self.mass, gamma, self.cfg.run.dt), tray[:, None]], axis=1)
        return wp.array(c.astype(self.np_scalar), dtype=wp.types.vector(4, self.scalar), device=self.device)

    def set_quench_drag(self, gamma: np.ndarray):
        """Set the drag of the relaxation's ``"quench"`` mode, per particle (R n,) [m0/tau], to the
        lab frame (no tray coupling, s = 0; constants of :func:`~warpgran.engine.integrate.ou_constants`)."""
        self._quench_consts = self._consts(np.asarray(gamma), np.zeros_like(self.tray))

    def _build_kernels(self):
        cfg, S = self.cfg, self.scalar
        variants = step_variants(cfg, self.n_apart, self.options.gather)
        self._kernels = {mode: step_kernel(S, v)[1] for mode, v in variants.items()}
        sp = make_step_params(cfg, S, self.n, DYNAMICS_STREAM, self.device)
        ap = make_step_params(cfg, S, self.n, RELAX_STREAM, self.device, tray_sine=sp.tray_sine)  # one table
        self._params = {"run": sp, "forces": sp, "quench": ap, "anneal": ap}
        #: the on-chip path (:class:`warpgran.engine.onchip.OnChip`), or None on the HashGrid path
        self.onchip = onchip.OnChip.of(self, variants["run"])
        #: the wide step of the dynamics (:class:`warpgran.engine.wide.WideStep`), or None
        self.wide = wide.WideStep.of(self, variants["run"])

    # ------------------------------------------------------------------ stepping
    def _step_record(self):
        # the step kernel's record of its output arrays; made again when one is replaced
        rec = step_buffers(self.scalar)[1]()
        rec.force, rec.force_grains_on_incl, rec.image = self.force, self.force_grains_on_incl, self.image
        rec.overlap_max, rec.status = self.overlap_max, self.status
        return rec

    def _launch_dynamics(self, mode: str, cur: int, nxt: int, lst: NeighborList, snap: NeighborList | None = None):
        # one step kernel: state cur -> nxt with the list lst; with snap, x(n) into snap's reference
        consts = self._quench_consts if mode == "quench" else self.consts
        inputs = [self._params[mode], lst.record, self._states[cur], self.keys, consts, self.radius, self.frozen,
                  int(snap is not None)]
        outputs = [self._states[nxt], self._record, (snap or lst).x_ref]
        if mode == "run" and self.wide is not None:
            return self.wide.launch(inputs, outputs)
        wp.launch(self._kernels[mode], dim=self.R * self.n, device=self.device, inputs=inputs, outputs=outputs)

    def _launch_step(self, mode: str, lst: NeighborList, snap: NeighborList | None = None):
        cur, nxt = self._cur, 1 - self._cur
        self._launch_dynamics(mode, cur, nxt, lst, snap)
        if mode == "run":
            # observers see step n: x(n), v(n), F(x(n), v(n)) and the clock n (the old buffers)
            for ob in self.observers:
                ob.launch_step(self)
        self._cur = nxt

    def step_with(self, lst: NeighborList, snapshot: NeighborList | None = None) -> "Simulation":
        """One step of the dynamics with the Verlet list ``lst`` (one of :attr:`lists`), with no
        rebuild and no status check: the building block of a rebuild schedule. With ``snapshot``
        the step also copies x(n) into ``snapshot.x_ref`` and checks x(n) against ``lst``'s
        reference, as the first step of an overlapped half does (:meth:`run`)."""
        self._require_ok()
        self._launch_step("run", lst, snapshot)
        return self

    def _overlapped_steps(self, steps: int):
        # two halves of h steps; half k steps with the list built from x at the start of half
        # k - 1 (list k % 2, valid for 2h = rebuild_every steps, the plain interval) while
        # the list for half k + 1 is built from x at the start of half k, on a side stream on
        # CUDA (in order on the CPU). List 0 is valid at entry (run() builds it)
        h = steps // 2
        main = wp.get_stream(self.device) if self._side is not None else None
        for b in (0, 1):
            lst, ahead = self.lists[b], self.lists[1 - b]
            self._launch_step("run", lst, snap=ahead)
            if main is not None:
                self._side.wait_stream(main)
                with wp.ScopedStream(self._side):
                    ahead.build()
            else:
                ahead.build()
            for _ in range(h - 1):
                self._launch_step("run", lst)
            if main is not None:
                main.wait_stream(self._side)

    def _chunk(self, steps: int, mode: str = "run"):
        if self.onchip is not None and mode == "run":
            if not self.onchip.block_list:
                self.lists[0].rebuild(self.x)  # else the block builds the same list at the launch's start
            # the whole interval in one launch, a block per realisation (warpgran.engine.onchip)
            self._cur = self.onchip.launch(self._params["run"], self.lists[0], self._states, self._cur,
                                           self._clockbuf, self.keys, self.consts, self.radius, steps, self._record)
        elif self.overlap and mode == "run" and steps == self.rebuild_every:
            self._overlapped_steps(steps)
        else:
            self.lists[0].rebuild(self.x)
            for _ in range(steps):
                self._launch_step(mode, self.lists[0])
        #: steps of the chunk whose end the observers' ``launch_chunk`` sees (rebuild_every, or fewer
        #: for the remainder of a run)
        self.chunk_steps = steps
        if mode == "run":
            for ob in self.observers:
                ob.launch_chunk(self)

    def relax_chunk(self, mode: str):
        """A rebuild, then ``rebuild_every`` steps of the relaxation's ``mode`` (:func:`step_variants
        <warpgran.engine.integrate.step_variants>`): ``"anneal"`` (the model's drag and noise) or
        ``"quench"`` (:meth:`set_quench_drag`, no noise); no status check (:meth:`check_status`)."""
        if mode not in ("anneal", "quench"):
            raise ValueError(f"relax_chunk mode = {mode!r}: expected anneal or quench")
        if mode == "quench" and self._quench_consts is None:
            raise ValueError("relax_chunk mode = 'quench': set_quench_drag first")
        self._chunk(self.rebuild_every, mode)

    def _replay_chunks(self, count: int):
        S = self.rebuild_every
        if not wp.get_device(self.device).is_cuda:  # graphs are CUDA's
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
        self.lists[0].rebuild(self.x)
        self._launch_dynamics("forces", self._cur, 1 - self._cur, self.lists[0])
        self._forces_evaluated = True
        self.check_status()
        return self

    def invalidate_graph(self):
        """Forget the captured chunk graphs (after adding observers or changing parameters)."""
        self._graphs = {}

    def run(self, cycles: int | None = None, steps: int | None = None) -> "Simulation":
        """Advance every realisation by ``cycles`` tray periods (or ``steps`` time steps).

        Order of operations, per chunk of ``rebuild_every`` steps::

            rebuild lists[0] from x (NeighborList.rebuild): x_ref <- x, the HashGrid (a z layer per
                realisation), each particle's neighbours within r_i + r_j + skin
            repeat rebuild_every times, with state buffers A (step n) and B (step n + 1):
                one fused kernel, a thread per particle (or the wide step, EngineOptions.contact_warps):
                    F_i <- contact forces of (x_A, v_A) over i's neighbours; grain forces on inclusions
                    v_B, x_B <- the integrator (v_s at t or t + dt/2; noise keyed by (key, n, particle))
                    clock_B <- clock_A + 1   (device counter: a captured graph sees it advance)
                observers' per-step kernels (they see x_A, v_A, F and clock_A = n)
                swap A and B
            observers' per-chunk kernels (they see the state after the chunk; gated on the clock)

        Overlapped rebuild (on CUDA for batches of at most ``OVERLAP_MAX_PARTICLES`` particles,
        where a step leaves most of the GPU idle; see :class:`EngineOptions`): the chunk is two halves
        of ``rebuild_every / 2`` steps; the first step of half k also copies x into the other
        list, ``lists[1 - k]``, whose grid and lists are then built on a side stream while the half's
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
        if self.onchip is not None:
            self.onchip.check_observers(self.observers)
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
        if self.overlap and full:
            self.lists[0].rebuild(self.x)  # the overlapped chunks start from a valid lists[0]
        while done < full:
            k = min(per_check, full - done)
            self._replay_chunks(k)
            done += k
            self.check_status()
        if rest:
            self._chunk(rest)
            self.check_status()
        return self

    def relax(self):
        """Relax the initial state in place: the lattice melted, overlaps quenched, jammed packings
        grown back, until each realisation's largest overlap is below ``scene.overlap_tolerance``;
        the clock restarts at 0 (:func:`warpgran.relaxation.relax`, where the steps are described)."""
        relaxation.relax(self)

    # ------------------------------------------------------------------ safety
    def check_status(self):
        """Read the kernels' fault word and the lists' overflow flags (a host synchronisation); on a
        fault raise :class:`SimulationError` naming the realisation, step, particle and likely cause
        (:func:`warpgran.engine.faults.fault_message`), after which the state may no longer be read."""
        msg = faults.fault_message(self)
        if msg:
            self._failed = msg
            raise SimulationError(msg)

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
        """Grain contact force on each of a pair's inclusions at the last force evaluation (R, n_apart, 2)."""
        if self.n_apart == 0:
            return np.zeros((self.R, 0, 2))
        self._require_ok()
        rows = self.force_grains_on_incl.shape[0]
        last = self.step if self._forces_evaluated else self.step - 1  # the step the forces belong to
        a = self.force_grains_on_incl.numpy()[last % rows].astype(np.float64)
        return a.reshape(self.R, self.n_apart, 2)

    def keep_inclusion_force_history(self):
        """Keep the grain forces on the inclusions of every step of a chunk, not only the last.

        ``force_grains_on_incl`` becomes a ring of ``rebuild_every`` rows, row ``step % rows``
        holding the forces of that step, so that an accumulator can read a whole chunk at its end
        (:class:`warpgran.observables.PairForces`) instead of launching a kernel every step.
        """
        rows = self.rebuild_every
        if self.force_grains_on_incl.shape[0] != rows:
            self.force_grains_on_incl = wp.zeros((rows, self.force_grains_on_incl.shape[1]),
                                                 dtype=self.force.dtype, device=self.device)
            self._record = self._step_record()  # the old record names the old array
            self.invalidate_graph()

    def set_state(self, x: np.ndarray | None = None, v: np.ndarray | None = None):
        """Overwrite positions and/or velocities, shape (R, n, 2) (wrapped into the box)."""
        L = self.cfg.box.L
        if x is not None:
            # round to the kernel precision first, then wrap: wrapping in float64 and casting can
            # turn a position just below L into exactly L
            x = np.asarray(x, dtype=np.float64).reshape(self.R * self.n, 2).astype(self.np_scalar)
            x = wrap_np(x, self.np_scalar(L))
            self.x.assign(self._with_layers(x))
        if v is not None:
            self.v.assign(np.asarray(v, dtype=np.float64).reshape(self.R * self.n, 2).astype(self.np_scalar))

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
        self.v.assign(state["v"])
        self.image.assign(state["image"])
        self.clock.assign(state["clock"])
        self.status.zero_()
        for lst in self.lists:
            lst.clear_overflow()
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
