"""Time integration: the paper's exponential (Ornstein-Uhlenbeck) integrator and its relatives.

Scheme ``paper`` (Appendix A with docs/model.md's corrections). Per step dt, for particle i of mass
m_i and drag gamma_i, with ``Gamma_i = exp(-gamma_i dt / m_i)`` and the deterministic force
``Phi_i = F_contact_i(x(t), v(t)) + s_i gamma_i v_s(t*)`` (``s_i = 1`` for grains, 0 for
inclusions, which drag against the lab frame):

    p_i(t+dt) = Gamma_i p_i(t) + (1 - Gamma_i)(m_i/gamma_i) Phi_i
                + sqrt(Lambda_a m_i (1 - Gamma_i^2) / gamma_i) zeta
    x_i(t+dt) = x_i(t) + (3 p_i(t) + p_i(t+dt)) dt / (4 m_i)

with zeta a standard normal per particle, axis and step. The kernel works with velocities:

    v' = v + a_i (s_i v_s(t*) - v) + (a_i / gamma_i) F + c_i (sqrt(Lambda_x) z_x, sqrt(Lambda_y) z_y)

where ``a_i = 1 - Gamma_i = -expm1(-gamma_i dt/m_i)`` and ``c_i = sqrt((1 - Gamma_i^2)/(gamma_i m_i))``,
precomputed in float64 on the host (``1 - Gamma`` is about 4e-3: computed in float32 inside the
kernel it would lose three digits). The limit gamma -> 0 is taken analytically (free flight with
Wiener noise). ``integrator.tray_time`` chooses t* = t (``start``) or t + dt/2 (``midpoint``).
A free particle then has the exact stationary variance ``<(v_a - s v_s,a)^2> = Lambda_a/(gamma m)``
for constant v_s.

The schemes differ only in the drift ``x' = x + (w v + (1 - w) v') dt`` (:data:`DRIFT_WEIGHT`):
``paper`` w = 3/4, ``trapezoid`` w = 1/2 (exact for a constant force), ``symplectic_euler`` w = 0
(kick, then drift with the new velocity). All cost one force evaluation per step; their errors
are compared in ``docs/validation.md`` and ``docs/benchmarks.md``.

Fixed inclusions keep their positions; their velocity evolves under the same update
(``fixed_velocity = "evolve"``, the paper's choice: the dashpot sees it) or is held at zero.
"""

import functools
import math
from typing import Any

import numpy as np
import warp as wp

from dataclasses import dataclass, replace

from ..config.loading import Config
from ..config.sections import OMEGA
from .contact import STATUS_NONFINITE, STATUS_OVERLAP, STATUS_SKIN, neighbour_sum_func
from .libm import expm1
from .neighbors import list_structs
from .noise import gaussian_pair_func, philox4x32_10
from .space import minimum_image, wrap


#: drift weight w of x' = x + (w v + (1 - w) v') dt, per ``integrator.scheme``
DRIFT_WEIGHT = {"paper": 0.75, "trapezoid": 0.5, "symplectic_euler": 0.0}


def phi1(z: np.ndarray) -> np.ndarray:
    """(1 - exp(-z)) / z, exactly 1 at z = 0, accurate for all z >= 0 (float64)."""
    z = np.asarray(z, dtype=np.float64)
    out = np.ones_like(z)
    nz = z > 0
    out[nz] = -expm1(-z[nz]) / z[nz]  # libm's, on every host (warpgran.engine.libm)
    return out


def ou_constants(mass, gamma, dt: float) -> np.ndarray:
    """Per-particle constants ``(a, a/gamma, c)`` of the velocity update, in float64.

    a = 1 - exp(-gamma dt / m), a/gamma = (dt/m) phi1(gamma dt/m),
    c = sqrt((1 - exp(-2 gamma dt/m)) / (gamma m)) = sqrt(2 dt phi1(2 gamma dt/m)) / m.
    """
    m = np.asarray(mass, dtype=np.float64)
    g = np.asarray(gamma, dtype=np.float64)
    z = g * dt / m
    a = -expm1(-z)
    a_over_g = dt / m * phi1(z)
    c = np.sqrt(2.0 * dt * phi1(2.0 * z)) / m
    return np.stack([a, a_over_g, c], axis=-1)


@dataclass(frozen=True)
class StepVariant:
    """Compile-time switches of the step kernel: what a scene or a stage does not need is dropped.

    ``integrate`` (False: contact forces only), ``noise`` (no Philox without noise), ``tray``
    (no tray velocity when A0 = 0), ``n_incl`` / ``pinned`` / ``zero_velocity`` (fixed inclusions
    get no position update), ``track_images`` (periodic image counters for unwrapped
    displacements), ``track_overlap`` (largest overlap per realisation, for the initial
    relaxation; otherwise overlaps beyond ``contact.max_overlap`` stop the run), ``freezable``
    (realisations with ``frozen[g] != 0`` are copied, not advanced), ``gather`` (1: one list
    slot at a time; 4: four slots' loads issued together, which shortens each thread's chain of
    dependent loads; the same sums bit for bit; 4 is the simulation's choice).
    """

    integrate: bool = True
    noise: bool = True
    tray: bool = True
    n_incl: int = 0
    pinned: bool = False
    zero_velocity: bool = False
    track_images: bool = True
    track_overlap: bool = False
    freezable: bool = False
    gather: int = 1


def step_variants(cfg: Config, n_incl: int, gather: int) -> dict[str, StepVariant]:
    """The step kernel's switches for each stage of a simulation of ``cfg`` with ``n_incl``
    inclusions per realisation: ``"run"`` (the dynamics), ``"forces"`` (its contact forces
    only), and the initial relaxation's ``"quench"`` (no noise) and ``"anneal"``, which hold every
    inclusion, track overlaps and freeze the realisations that are done."""
    fixed = cfg.inclusions.mode in ("fixed", "single") and n_incl > 0
    noise = cfg.noise.Lambda_x > 0 or cfg.noise.Lambda_y > 0
    run = StepVariant(noise=noise, tray=cfg.drive.A0 > 0, n_incl=n_incl, pinned=fixed,
                      zero_velocity=cfg.inclusions.fixed_velocity == "zero", gather=gather)
    relax = dict(tray=False, n_incl=n_incl, pinned=n_incl > 0, zero_velocity=True, track_images=False,
                 track_overlap=True, freezable=True, gather=gather)
    return {"run": run, "forces": replace(run, integrate=False),
            "quench": StepVariant(noise=False, **relax), "anneal": StepVariant(noise=noise, **relax)}


@functools.lru_cache(maxsize=None)
def step_params(scalar):
    """The ``@wp.struct`` of the step's constant parameters for floating type ``scalar``."""

    @wp.struct
    class StepParams:
        k: scalar
        gamma: scalar
        max_overlap: scalar  # delta / reach that flags a run as unstable
        dt: scalar
        drift_old: scalar  # x' = x + drift_old v + drift_new v': (3/4, 1/4) dt for the paper's scheme
        drift_new: scalar
        L: scalar
        A0_omega: scalar  # tray velocity amplitude A0 omega
        tray_offset: scalar  # 0 (v_s at t) or 0.5 (at t + dt/2), in steps
        steps_per_cycle: wp.int64
        sqrt_Lambda_x: scalar
        sqrt_Lambda_y: scalar
        half_skin: scalar  # a listed pair stays valid while each particle moves less than skin/2
        n: int  # particles per realisation; particle i belongs to slot i // n
        stream: wp.uint32  # counter word 3: separates the relaxation's noise from the dynamics'
        # sin(2 pi (k + tray_offset) / steps_per_cycle) for the k steps of a cycle, the tray's
        # phase factor, computed once by the step's own expression (tray_phase_sine; at most
        # config.limits.MAX_STEPS_PER_CYCLE entries); empty without a tray
        tray_sine: wp.array(dtype=scalar)

    return StepParams


@wp.func
def tray_phase_sine(p: Any, kc: int):
    # the tray velocity's phase factor at step kc of a cycle: the table and the step share this
    # one expression, so the table holds the step's own bits
    ph = (type(p.L)(kc) + p.tray_offset) / type(p.L)(p.steps_per_cycle)
    return wp.sin(type(p.L)(6.283185307179586) * ph)


@wp.func
def cycle_step(p: Any, step_n: wp.int64):
    # step_n's place in its tray cycle, an exact integer count of steps: no drift over millions
    # of cycles (a 32-bit remainder while the step fits in 31 bits: int64 division is emulated
    # and was a large share of the per-particle work; the same integer either way)
    kc = int(0)
    if step_n < wp.int64(2147483647):
        kc = int(step_n) % int(p.steps_per_cycle)
    else:
        kc = int(step_n % p.steps_per_cycle)
    return kc


@functools.lru_cache(maxsize=None)
def _tray_sine_kernel(scalar):
    StepParams = step_params(scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def tray_sines(p: StepParams, out: wp.array(dtype=scalar)):
        kc = wp.tid()
        out[kc] = tray_phase_sine(p, kc)

    return tray_sines


def make_step_params(cfg: Config, scalar, n: int, stream: int, device, tray_sine=None):
    """The step's parameters (:func:`step_params`) of ``cfg`` for realisations of ``n`` particles,
    with the noise counter stream ``stream`` (the dynamics' or the relaxation's), on ``device``
    (where the tray's phase factors are tabulated, unless ``tray_sine`` is another stream's
    table of the same ``cfg``, which they share)."""
    S = scalar
    p = step_params(scalar)()
    p.k = S(cfg.contact.k)
    p.gamma = S(cfg.contact.gamma)
    p.max_overlap = S(cfg.contact.max_overlap)
    p.dt = S(cfg.run.dt)
    w = DRIFT_WEIGHT[cfg.integrator.scheme]
    p.drift_old = S(w * cfg.run.dt)
    p.drift_new = S((1.0 - w) * cfg.run.dt)
    p.L = S(cfg.box.L)
    p.A0_omega = S(cfg.drive.A0 * OMEGA)
    p.tray_offset = S(0.5 if cfg.integrator.tray_time == "midpoint" else 0.0)
    p.steps_per_cycle = cfg.steps_per_cycle
    p.sqrt_Lambda_x = S(math.sqrt(cfg.noise.Lambda_x))
    p.sqrt_Lambda_y = S(math.sqrt(cfg.noise.Lambda_y))
    p.half_skin = S(0.5 * cfg.neighbors.skin)
    p.n = n
    p.stream = stream
    if tray_sine is not None:
        p.tray_sine = tray_sine
        return p
    rows = cfg.steps_per_cycle if cfg.drive.A0 > 0 else 0
    p.tray_sine = wp.empty(rows, dtype=scalar, device=device)
    if rows:
        wp.launch(_tray_sine_kernel(scalar), dim=rows, inputs=[p], outputs=[p.tray_sine], device=device)
    return p


@functools.lru_cache(maxsize=None)
def step_buffers(scalar):
    """The ``@wp.struct``s of arrays the step kernel reads and writes besides its Verlet list
    (:func:`warpgran.engine.neighbors.list_structs`), for floating type ``scalar``.

    ``StepState``: one of the two alternating state buffers (the step index ``clock[0]``,
    positions ``x`` [sigma_g] with the realisation's grid layer in z, velocities ``v``
    [sigma_g/tau]). ``StepRecord``: what a step writes besides the state (contact forces, the
    grains' forces on the inclusions, periodic image counts, the relaxation's largest overlap
    per realisation, the fault word). One class per ``scalar``, shared by the kernels and
    :class:`warpgran.engine.simulation.Simulation`.
    """
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)

    @wp.struct
    class StepState:
        clock: wp.array(dtype=wp.int64)
        x: wp.array(dtype=vec3)
        v: wp.array(dtype=vec2)

    @wp.struct
    class StepRecord:
        force: wp.array(dtype=vec2)
        force_grains_on_incl: wp.array2d(dtype=vec2)
        image: wp.array(dtype=wp.vec2i)
        overlap_max: wp.array(dtype=scalar)
        status: wp.array(dtype=wp.int32)

    return StepState, StepRecord


def step_state(scalar, clock: wp.array, x: wp.array, v: wp.array):
    """A ``StepState`` (:func:`step_buffers`) of the arrays ``clock``, ``x``, ``v``."""
    st = step_buffers(scalar)[0]()
    st.clock, st.x, st.v = clock, x, v
    return st


@functools.lru_cache(maxsize=None)
def record_contacts_func(scalar, variant: StepVariant):
    """The ``@wp.func`` that records what one particle's contact sum found, shared by every step kernel.

    ``record_contacts(rec, step_n, g, li, fg, worst, worst_abs)``: the grains' force ``fg`` on
    inclusion ``li`` into row ``step_n % rows`` of ``rec.force_grains_on_incl``; with
    ``track_overlap`` the largest overlap ``worst_abs`` into ``rec.overlap_max[g]``, otherwise an
    overlap beyond the bound (``worst > 0``) into the fault word.
    """
    V = variant
    n_incl = V.n_incl
    vec2 = wp.types.vector(2, scalar)
    StepRecord = step_buffers(scalar)[1]

    @wp.func
    def record_contacts(rec: StepRecord, step_n: wp.int64, g: int, li: int, fg: vec2, worst: scalar,
                        worst_abs: scalar):
        if wp.static(n_incl > 0):
            if li < n_incl:
                # row step % rows: a ring of the last rows steps, read once per chunk by the
                # pair-force accumulator instead of a launch of its own every step
                rec.force_grains_on_incl[int(step_n % wp.int64(rec.force_grains_on_incl.shape[0])), g * n_incl + li] = fg
        if wp.static(V.track_overlap):
            wp.atomic_max(rec.overlap_max, g, worst_abs)
        if wp.static(not V.track_overlap):
            if worst > scalar(0.0):
                _flag(rec.status, STATUS_OVERLAP, g, li, step_n)

    return record_contacts


@functools.lru_cache(maxsize=None)
def noise_func(scalar):
    """The ``@wp.func`` of one particle's standard normal pair of a step, the integrator's zeta.

    ``noise(p, keys, step_n, g, li)``: Philox-4x32-10 of the counter (step n, its high word,
    particle ``li`` of realisation ``g``, the stream ``p.stream``) under the realisation's key
    ``keys[g]``, mapped by Box-Muller (:mod:`warpgran.engine.noise`) to a vector of two
    independent standard normals.
    """
    gaussian_pair = gaussian_pair_func(scalar)
    StepParams = step_params(scalar)

    @wp.func
    def noise(p: StepParams, keys: wp.array(dtype=wp.vec2ui), step_n: wp.int64, g: int, li: int):
        k = keys[g]
        w = philox4x32_10(wp.uint32(step_n), wp.uint32(step_n >> wp.int64(32)), wp.uint32(li), p.stream, k[0], k[1])
        return gaussian_pair(w[0], w[1])

    return noise


@functools.lru_cache(maxsize=None)
def relaxed_func(scalar, variant: StepVariant):
    """The ``@wp.func`` of the velocity update's force-free part, ``relaxed(p, c, kc, vi) = v + a
    (s v_s(t*) - v)`` for a particle of constants ``c`` (:func:`ou_constants` and the tray coupling
    s) at step ``kc`` of the cycle: the first two terms of the update, in its order of evaluation."""
    vec2 = wp.types.vector(2, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)

    @wp.func
    def relaxed(p: StepParams, c: vec4, kc: int, vi: vec2):
        target = vec2(scalar(0.0), scalar(0.0))
        if wp.static(variant.tray):
            # the phase factor from its table: a load instead of a division and a sine in every
            # particle-step, the same bits (tests/test_golden.py)
            target = vec2(c[3] * p.A0_omega * p.tray_sine[kc], scalar(0.0))
        return vi + c[0] * (target - vi)

    return relaxed


@functools.lru_cache(maxsize=None)
def advance_func(scalar, variant: StepVariant, noise_given: bool = False):
    """The ``@wp.func`` of one particle's integrator step, shared by every step kernel.

    ``advance(p, rec, keys, consts, x_ref, step_n, kc, i, g, li, xi, vi, f)`` returns particle i's
    ``(x(n+1), v(n+1))`` from its state ``(xi, vi)`` at step n = ``step_n`` (``kc`` its
    :func:`cycle_step`, which a caller that runs many steps counts on) and its contact force ``f``, by the
    module docstring's update (tray phase, Philox noise, pinning, drift, periodic wrap). It counts
    periodic crossings in ``rec.image`` and flags a non-finite velocity or a move beyond the
    list's skin (reference ``x_ref``) in ``rec.status``. Returns ``x(n+1)`` with the grid layer
    of ``xi`` in z. With ``noise_given`` the function takes the update's force-free part ``pre``
    (:func:`relaxed_func`) and the step's normal pair ``z`` (:func:`noise_func`), computed by
    other threads, instead of ``keys`` and ``kc``: ``advance(p, rec, pre, z, consts, x_ref,
    step_n, i, g, li, xi, vi, f)``, the same update bit for bit.
    """
    V = variant
    n_incl = V.n_incl
    vec2 = wp.types.vector(2, scalar)
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    noise = noise_func(scalar)
    relaxed = relaxed_func(scalar, V)
    StepParams = step_params(scalar)
    StepRecord = step_buffers(scalar)[1]

    @wp.func
    def advance_from(p: StepParams, rec: StepRecord, pre: vec2, z: vec2, consts: wp.array(dtype=vec4),
                     x_ref: vec3, step_n: wp.int64, i: int, g: int, li: int, xi: vec3, vi: vec2, f: vec2):
        c = consts[i]  # (a, a/gamma, noise amplitude, tray coupling s)
        vn = pre + c[1] * f  # v + a (s v_s - v) + (a / gamma) F, added in this order
        if wp.static(V.noise):
            vn = vn + c[2] * vec2(p.sqrt_Lambda_x * scalar(z[0]), p.sqrt_Lambda_y * scalar(z[1]))
        is_pinned = False
        if wp.static(V.pinned):
            is_pinned = li < n_incl
            if wp.static(V.zero_velocity):
                if is_pinned:
                    vn = vec2(scalar(0.0), scalar(0.0))
        if not (wp.isfinite(vn[0]) and wp.isfinite(vn[1])):
            _flag(rec.status, STATUS_NONFINITE, g, li, step_n)
        xn = xi
        if not is_pinned:
            dxy = p.drift_old * vi + p.drift_new * vn
            ux = xi[0] + dxy[0]
            uy = xi[1] + dxy[1]
            nx = wrap(ux, p.L)
            ny = wrap(uy, p.L)
            if wp.static(V.track_images):
                if ux != nx or uy != ny:  # a crossing (rare): read and write the counter only then
                    im = rec.image[i]
                    rec.image[i] = wp.vec2i(im[0] + int(wp.round((ux - nx) / p.L)), im[1] + int(wp.round((uy - ny) / p.L)))
            xn = vec3(nx, ny, xi[2])  # z carries the realisation's grid layer
            check_skin(p, rec.status, nx, ny, x_ref, g, li, step_n)
        return xn, vn

    if noise_given:
        return advance_from

    @wp.func
    def advance(p: StepParams, rec: StepRecord, keys: wp.array(dtype=wp.vec2ui), consts: wp.array(dtype=vec4),
                x_ref: vec3, step_n: wp.int64, kc: int, i: int, g: int, li: int, xi: vec3, vi: vec2, f: vec2):
        z = vec2(scalar(0.0), scalar(0.0))
        if wp.static(V.noise):
            z = noise(p, keys, step_n, g, li)
        return advance_from(p, rec, relaxed(p, consts[i], kc, vi), z, consts, x_ref, step_n, i, g, li, xi, vi, f)

    return advance


@functools.lru_cache(maxsize=None)
def step_kernel(scalar, variant: StepVariant):
    """Build the fused step kernel for floating type ``scalar``: contacts, then the integrator.

    One thread per particle, in the grid's cell order of the last rebuild (``lst.order``, written
    by the list builder): it gathers the contact forces of its Verlet-list neighbours
    (``lst.count``, ``lst.nbr``: :class:`warpgran.engine.neighbors.NeighborList`) from the state
    buffer ``s_in`` at step n and writes particle i's state at step n + 1 into ``s_out``
    (:func:`step_buffers`). Reading one buffer and writing the other makes the fusion race-free,
    so a whole step is one launch. The step index is read from ``s_in.clock`` and
    ``s_in.clock + 1`` written to ``s_out.clock`` (the simulation alternates both). With
    ``snap != 0`` it also copies x(n) into ``x_snap``, for a list built beside the next steps.
    Returns ``(StepParams, kernel)``.
    """
    V = variant
    vec3 = wp.types.vector(3, scalar)
    vec4 = wp.types.vector(4, scalar)
    StepParams = step_params(scalar)
    neighbour_sum = neighbour_sum_func(scalar, StepParams, V.n_incl, V.track_overlap, V.gather)
    record_contacts = record_contacts_func(scalar, V)
    advance = advance_func(scalar, V)
    StepState, StepRecord = step_buffers(scalar)
    VerletList = list_structs(scalar)[0]

    @wp.kernel(enable_backward=False, module="unique")
    def step(
        p: StepParams,
        lst: VerletList,
        s_in: StepState,
        keys: wp.array(dtype=wp.vec2ui),
        consts: wp.array(dtype=vec4),
        radius: wp.array(dtype=scalar),
        frozen: wp.array(dtype=wp.int32),
        snap: int,
        # outputs
        s_out: StepState,
        rec: StepRecord,
        x_snap: wp.array(dtype=vec3),
    ):
        tid = wp.tid()
        step_n = s_in.clock[0]
        if wp.static(V.integrate):
            if tid == 0:
                s_out.clock[0] = step_n + wp.int64(1)
        i = lst.order[tid]
        g = i // p.n
        li = i - g * p.n
        xi = s_in.x[i]
        vi = s_in.v[i]
        if snap != 0:
            # the positions of step n for a neighbour list built beside the next steps (the
            # simulation's overlapped rebuild): this step's input buffer is overwritten at n + 1
            x_snap[i] = xi
            # the first step of a half also checks its input against its own list's reference:
            # the previous step checked x(n) only against the previous list's
            check_skin(p, rec.status, xi[0], xi[1], lst.x_ref[i], g, li, step_n)
        if wp.static(V.freezable):
            if frozen[g] != 0:
                s_out.x[i] = xi
                s_out.v[i] = vi
                return
        ri = radius[i]

        # ---- contacts: the Verlet list of the last rebuild (warpgran.engine.neighbors), grains
        # and inclusions alike, summed by the contact module's loop (inlined: one fused launch)
        f, fg, worst, worst_abs = neighbour_sum(p, lst.count, lst.nbr, s_in.x, s_in.v, radius, 0, i, g, xi, vi, ri)
        rec.force[i] = f
        record_contacts(rec, step_n, g, li, fg, worst, worst_abs)
        if wp.static(not V.integrate):
            return

        # ---- the paper's exponential integrator (module docstring)
        kc = int(0)
        if wp.static(V.tray):
            kc = cycle_step(p, step_n)
        xn, vn = advance(p, rec, keys, consts, lst.x_ref[i], step_n, kc, i, g, li, xi, vi, f)
        s_out.v[i] = vn
        s_out.x[i] = xn

    return StepParams, step


@wp.func
def check_skin(p: Any, status: wp.array(dtype=wp.int32), x: Any, y: Any, xb: Any, g: int, li: int,
               step_n: wp.int64):
    # a listed pair stays valid while each particle is within skin/2 of its list's reference
    moved = minimum_image(wp.vector(x - xb[0], y - xb[1]), p.L)
    if wp.dot(moved, moved) > p.half_skin * p.half_skin:
        _flag(status, STATUS_SKIN, g, li, step_n)


@wp.func
def _flag(status: wp.array(dtype=wp.int32), code: int, g: int, li: int, step: wp.int64):
    # the first offender wins the record: code, slot, particle, step (mod 1e9, div 1e9)
    if wp.atomic_cas(status, 0, 0, code) == 0:
        status[1] = g
        status[2] = li
        status[3] = wp.int32(step % wp.int64(1000000000))
        status[4] = wp.int32(step / wp.int64(1000000000))


def tray_velocity(step, steps_per_cycle: int, A0: float, offset: float = 0.0):
    """Host reference of the kernel's tray velocity v_s = A0 omega sin(omega t), t = (step + offset) dt."""
    ph = (np.mod(step, steps_per_cycle) + offset) / steps_per_cycle
    return A0 * 2.0 * math.pi * np.sin(2.0 * math.pi * ph)
