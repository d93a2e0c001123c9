"""Independent-code cross-check of warpgran against LAMMPS (GRANULAR package).

The same model (docs/model.md) is built in LAMMPS through its Python module:

* 2D periodic square box of side L, ``atom_style sphere``, per-atom diameter sigma_i and mass
  sigma_i^3, set atom by atom and read back (LAMMPS would otherwise derive the mass from a
  density with the 3D sphere volume);
* ``pair_style granular`` with ``hooke k gamma`` (normal force k delta), ``damping velocity``
  (damping force gamma v_n, gamma a constant per unit velocity, not scaled by the effective
  mass), ``limit_damping`` (the paper's clamp max(0, k delta - gamma v_n)) and
  ``tangential linear_nohistory 0 0`` (no tangential force);
* tray drag ``-gamma_s sigma_i^2 (v - v_s(t))`` and Gaussian noise ``sqrt(2 Lambda_a / dt) zeta``
  (a force held over one step, so <F_a F_b> = 2 Lambda_a delta_ab delta(t - t')) through
  ``fix addforce`` with atom-style variables;
* ``fix nve/sphere`` (velocity Verlet) and ``fix enforce2d``.

LAMMPS integrates with velocity Verlet, warpgran with the paper's exponential scheme, so the
trajectories differ; the script compares statistics both resolve at small dt:

(a) a deterministic head-on collision of two unequal grains (no drag, no noise): restitution
    coefficient and contact time from both codes against the ODE truth, at several dt;
(b) a bed (phi = 0.75, L = 12, A0 = 1.5, docs/model.md defaults) started in both codes from the
    same relaxed warpgran packings: time-averaged e_k, t_k and e_k - t_k over the measured
    cycles, with standard errors across independent realisations.

Run (2 CPU cores, minutes)::

    PYTHONPATH=. LD_LIBRARY_PATH=.venv/lib \\
        python validation/lammps/crosscheck.py --json crosscheck.json

``--quick`` is a one-minute smoke run (4 realisations x 2 cycles; its error bars are not
reliable). The functions are also used by
``tests/test_lammps_crosscheck.py`` and ``validation/lammps/speed.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

OMEGA = 2.0 * math.pi


# ---------------------------------------------------------------------------- LAMMPS model
def _preload_mpi():
    """The LAMMPS wheel links libmpi.so.12, which the ``mpich`` wheel puts in ``<venv>/lib``:
    load it globally when LD_LIBRARY_PATH does not name that folder."""
    import ctypes
    from pathlib import Path

    lib = Path(sys.prefix) / "lib" / "libmpi.so.12"
    if lib.exists():
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)


def new_lammps():
    """A fresh, silent serial LAMMPS instance."""
    from lammps import lammps

    args = ["-screen", "none", "-log", "none", "-nocite"]
    try:
        return lammps(cmdargs=args)
    except OSError:
        _preload_mpi()
        return lammps(cmdargs=args)


class LammpsModel:
    """The docs/model.md grain model in one LAMMPS instance (grains only, no inclusions).

    Parameters: ``x`` (n, 2) positions, ``diameter`` (n,), ``mass`` (n,), ``L`` box side,
    ``k``/``gamma`` contact law, ``dt`` time step; ``gamma_s`` (drag of a unit grain to the tray,
    scaled by sigma^2), ``A0`` tray amplitude, ``Lambda_x``/``Lambda_y`` noise strengths. With
    ``gamma_s = Lambda = 0`` no ``fix addforce`` is created. ``v`` optional initial velocities.
    ``seed`` seeds LAMMPS's per-atom Gaussian generator. ``skin`` the neighbour skin.
    ``damping`` and ``limit_damping`` exist only to show that the other LAMMPS conventions
    (``mass_velocity``: gamma scaled by the effective mass; no clamp) give another collision.
    """

    def __init__(self, x, diameter, mass, L, *, k, gamma, dt, gamma_s=0.0, A0=0.0,
                 Lambda_x=0.0, Lambda_y=0.0, v=None, seed=12345, skin=0.3,
                 damping="velocity", limit_damping=True):
        x = np.asarray(x, dtype=np.float64)
        n = len(x)
        self.n, self.L, self.dt = n, float(L), float(dt)
        lmp = self.lmp = new_lammps()
        self.version = lmp.version()
        lmp.commands_list([
            "units lj",
            "dimension 2",
            "boundary p p p",
            "atom_style sphere",
            "atom_modify map array",
            "comm_modify vel yes",
            f"region box block 0 {L!r} 0 {L!r} -0.5 0.5",
            "create_box 1 box",
        ])
        xs = np.zeros((n, 3))
        xs[:, :2] = np.mod(x, L)
        vs = np.zeros((n, 3))
        if v is not None:
            vs[:, :2] = v
        lmp.create_atoms(n, list(range(1, n + 1)), [1] * n, xs.ravel().tolist(), vs.ravel().tolist())
        # per-atom diameter and mass, set explicitly (not from a density): mass = sigma^3
        cmds = []
        for i in range(n):
            cmds.append(f"set atom {i + 1} diameter {float(diameter[i])!r} mass {float(mass[i])!r}")
        lmp.commands_list(cmds)
        rmass = np.array(lmp.gather_atoms("rmass", 1, 1)[:n])
        radius = np.array(lmp.gather_atoms("radius", 1, 1)[:n])
        if not (np.allclose(rmass, mass, rtol=1e-14, atol=0) and np.allclose(2 * radius, diameter, rtol=1e-14, atol=0)):
            raise RuntimeError("LAMMPS did not take the per-atom masses/diameters as set")
        self.mass_read_back = rmass
        lmp.commands_list([
            "pair_style granular",
            f"pair_coeff * * hooke {k!r} {gamma!r} damping {damping} tangential linear_nohistory 0 0"
            + (" limit_damping" if limit_damping else ""),
            f"neighbor {skin!r} bin",
            "neigh_modify delay 0 every 1 check yes",
            f"timestep {dt!r}",
            "fix integ all nve/sphere",
        ])
        self.forcing = gamma_s > 0 or Lambda_x > 0 or Lambda_y > 0 or A0 > 0
        if self.forcing:
            ax = math.sqrt(2.0 * Lambda_x / dt)
            ay = math.sqrt(2.0 * Lambda_y / dt)
            # gamma_s_i = gamma_s sigma_i^2 = 4 gamma_s r_i^2; v_s = A0 omega sin(omega t). In
            # post_force of step n -> n+1, `time` is t_{n+1} and vx the half-step velocity.
            noise_x = f" + {ax!r}*normal(0.0,1.0,{int(seed)})" if Lambda_x > 0 else ""
            noise_y = f" + {ay!r}*normal(0.0,1.0,{int(seed) + 1})" if Lambda_y > 0 else ""
            lmp.commands_list([
                f"variable vs equal {A0 * OMEGA!r}*sin({OMEGA!r}*time)",
                f"variable fx atom -{4.0 * gamma_s!r}*radius*radius*(vx - v_vs){noise_x}",
                f"variable fy atom -{4.0 * gamma_s!r}*radius*radius*vy{noise_y}",
                "fix drive all addforce v_fx v_fy 0.0",
            ])
        lmp.commands_list(["fix twod all enforce2d", "thermo 0", "reset_timestep 0"])
        self._started = False

    def run(self, steps: int):
        """Advance by ``steps`` velocity-Verlet steps."""
        if steps <= 0:
            return
        pre = "yes" if not self._started else "no"
        self.lmp.command(f"run {int(steps)} pre {pre} post no")
        self._started = True

    def state(self):
        """(ids sorted) positions (n, 2), velocities (n, 2), masses (n,)."""
        x = np.array(self.lmp.gather_atoms("x", 1, 3)[:3 * self.n]).reshape(self.n, 3)[:, :2]
        v = np.array(self.lmp.gather_atoms("v", 1, 3)[:3 * self.n]).reshape(self.n, 3)[:, :2]
        return x, v, self.mass_read_back

    def energies(self):
        """(e_k, t_k) of the grains now (docs/model.md M8)."""
        v = np.array(self.lmp.numpy.extract_atom("v")[: self.n, :2])
        m = np.array(self.lmp.numpy.extract_atom("rmass")[: self.n])
        return kinetic_energies(v, m)

    def close(self):
        self.lmp.close()


def kinetic_energies(v, m):
    """e_k = (1/N) sum m|v|^2/2 and t_k with v - V_cm (V_cm the mass-weighted mean)."""
    ek = 0.5 * np.mean(m * np.sum(v * v, axis=-1))
    vcm = np.sum(m[:, None] * v, axis=0) / np.sum(m)
    dv = v - vcm
    tk = 0.5 * np.mean(m * np.sum(dv * dv, axis=-1))
    return ek, tk


# ---------------------------------------------------------------------------- (a) collision
def collision_truth(k, gamma, m1, m2, v0, clamp=True):
    """Restitution and contact time of mu r'' = max(0, k (R - r) - gamma r'), from touch at speed v0.

    r is the centre distance minus the contact distance R (so r = 0 at touch), mu the reduced
    mass; restitution = outgoing / incoming relative speed. DOP853 at rtol 1e-12. ``clamp=False``
    is the plain spring-dashpot (contact ends at s = 0, where the force is attractive).
    """
    mu = m1 * m2 / (m1 + m2)

    def rhs(t, y):
        s, u = y  # s = r - R (negative in contact), u = ds/dt
        f = -k * s - gamma * u
        return [u, (max(0.0, f) if clamp else f) / mu]

    def leave(t, y):
        return y[0]
    leave.terminal, leave.direction = True, 1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, -v0], method="DOP853", rtol=1e-12, atol=1e-15,
                    events=leave, max_step=1e-5, first_step=1e-9)
    return sol.y_events[0][0][1] / v0, sol.t_events[0][0]


def _track_collision(step, gap_fn, vrel_fn, dt, v0, t_max=1.0):
    """Step a two-body system until the contact ends; crossing times by linear interpolation."""
    t = 0.0
    t_in = t_out = None
    prev = gap_fn()
    while t_out is None:
        step()
        t += dt
        cur = gap_fn()  # surface gap, negative while overlapping
        if t_in is None and cur < 0 <= prev:
            t_in = t - dt * cur / (cur - prev)
        elif t_in is not None and cur >= 0 > prev:
            t_out = t - dt * cur / (cur - prev)
        prev = cur
        if t > t_max:
            raise RuntimeError("no collision ended within t_max")
    return vrel_fn() / v0, t_out - t_in


def collision_setup(d1=0.9, d2=1.1, v0=2.0, gap=0.02, L=8.0):
    """Positions, velocities (centre-of-mass frame) of grain 1 moving left onto grain 2."""
    m1, m2 = d1**3, d2**3
    R = 0.5 * (d1 + d2)
    x = np.array([[L / 2 + 0.5 * (R + gap), L / 2], [L / 2 - 0.5 * (R + gap), L / 2]])
    v = np.array([[-v0 * m2 / (m1 + m2), 0.0], [v0 * m1 / (m1 + m2), 0.0]])
    return x, v, np.array([d1, d2]), np.array([m1, m2]), R


def collision_lammps(dt, k=2.5e4, gamma=33.0, d1=0.9, d2=1.1, v0=2.0, L=8.0, **model_kw):
    """(restitution, contact time) of the head-on collision in LAMMPS (velocity Verlet)."""
    x, v, diam, mass, R = collision_setup(d1, d2, v0, L=L)
    mdl = LammpsModel(x, diam, mass, L, k=k, gamma=gamma, dt=dt, v=v, **model_kw)
    try:
        def gap():
            xs, _, _ = mdl.state()
            return (xs[0, 0] - xs[1, 0]) - R

        def vrel():
            _, vs, _ = mdl.state()
            return vs[0, 0] - vs[1, 0]
        return _track_collision(lambda: mdl.run(1), gap, vrel, dt, v0)
    finally:
        mdl.close()


def collision_warpgran(dt, k=2.5e4, gamma=33.0, d1=0.9, d2=1.1, v0=2.0, L=8.0, device="cpu"):
    """(restitution, contact time) of the same collision in warpgran (paper scheme, float64)."""
    from warpgran.engine.simulation import Simulation
    from warpgran.config.loading import load_config
    from warpgran.engine.scene import SceneState

    x, v, diam, mass, R = collision_setup(d1, d2, v0, L=L)
    cfg = load_config(None, [f"box.L={L}", f"run.dt={dt}", f"contact.k={k}", f"contact.gamma={gamma}",
                             "noise.Lambda_x=0", "noise.Lambda_y=0", "drive.A0=0", "substrate.gamma_s=0",
                             "run.precision=float64", "run.realisations=1", "neighbors.rebuild_every=1",
                             "run.transient_cycles=0", "run.cycles=1", "run.device=cpu"])
    scene = SceneState(x=x, diameter=diam, mass=mass, gamma=np.zeros(2), tray=np.ones(2), n_incl=0)
    sim = Simulation(cfg, device=device, relax=False, scenes=[scene])
    sim.set_state(v=v[None])

    def gap():
        xs = sim.positions()[0]
        return (xs[0, 0] - xs[1, 0]) - R

    def vrel():
        vs = sim.velocities()[0]
        return vs[0, 0] - vs[1, 0]
    return _track_collision(lambda: sim.run(steps=1), gap, vrel, dt, v0)


def run_collision(dts=(2e-4, 1e-4, 5e-5), k=2.5e4, gamma=33.0, d1=0.9, d2=1.1, v0=2.0):
    """Table of the collision in both codes against the ODE truth."""
    e_true, tc_true = collision_truth(k, gamma, d1**3, d2**3, v0)
    rows = []
    for dt in dts:
        el, tl = collision_lammps(dt, k, gamma, d1, d2, v0)
        ew, tw = collision_warpgran(dt, k, gamma, d1, d2, v0)
        rows.append(dict(dt=dt, e_lammps=el, tc_lammps=tl, e_warpgran=ew, tc_warpgran=tw))
    return dict(k=k, gamma=gamma, d1=d1, d2=d2, v0=v0, e_true=e_true, tc_true=tc_true, rows=rows)


# ---------------------------------------------------------------------------- (b) bed
def bed_config(L=12.0, dt=2e-4, A0=1.5, phi=0.75, extra=()):
    from warpgran.config.loading import load_config

    return load_config(None, [f"box.L={L}", f"run.dt={dt}", f"drive.A0={A0}", f"grains.phi={phi}",
                              "inclusions.mode=none", "run.device=cpu", *extra])


def relaxed_states(cfg, realisations):
    """warpgran's relaxed initial packings (clock 0, v = 0): positions (R, n, 2), diameters, masses."""
    from warpgran.engine.simulation import Simulation

    sim = Simulation(cfg, realisations=realisations, device="cpu")
    R, n = sim.R, sim.n
    return sim, sim.positions(), sim.diameter.reshape(R, n), sim.mass.reshape(R, n)


def _block_stats(samples, n_transient):
    """Time averages of e_k, t_k, e_k - t_k over the measured samples (after the transient)."""
    s = np.asarray(samples)[n_transient:]
    return np.array([s[:, 0].mean(), s[:, 1].mean(), (s[:, 0] - s[:, 1]).mean()])


def bed_lammps(cfg, x, diameter, mass, transient_cycles, cycles, sample_every, seed):
    """Time-averaged (e_k, t_k, e_k - t_k) of one LAMMPS realisation started at (x, v = 0)."""
    spc = cfg.steps_per_cycle
    mdl = LammpsModel(x, diameter, mass, cfg.box.L, k=cfg.contact.k, gamma=cfg.contact.gamma,
                      dt=cfg.run.dt, gamma_s=cfg.substrate.gamma_s, A0=cfg.drive.A0,
                      Lambda_x=cfg.noise.Lambda_x, Lambda_y=cfg.noise.Lambda_y, seed=seed,
                      skin=cfg.neighbors.skin)
    try:
        total = (transient_cycles + cycles) * spc // sample_every
        samples = []
        for _ in range(total):
            mdl.run(sample_every)
            samples.append(mdl.energies())
        return _block_stats(samples, transient_cycles * spc // sample_every)
    finally:
        mdl.close()


def bed_warpgran(sim, transient_cycles, cycles, sample_every):
    """Per realisation time-averaged (e_k, t_k, e_k - t_k), shape (R, 3), same sampling as LAMMPS."""
    spc = sim.spc
    total = (transient_cycles + cycles) * spc // sample_every
    samples = []
    for _ in range(total):
        sim.run(steps=sample_every)
        ek, tk = sim.grain_kinetic_energies()
        samples.append(np.stack([ek, tk], axis=-1))
    s = np.asarray(samples)  # (T, R, 2)
    return np.stack([_block_stats(s[:, g], transient_cycles * spc // sample_every) for g in range(s.shape[1])])


def mean_se(a):
    a = np.asarray(a)
    return a.mean(axis=0), a.std(axis=0, ddof=1) / math.sqrt(len(a))


def run_bed(L=12.0, dt=2e-4, realisations=8, transient_cycles=5, cycles=10, sample_every=50, A0=1.5):
    """Bed statistics from both codes started from the same relaxed packings."""
    cfg = bed_config(L=L, dt=dt, A0=A0)
    t0 = time.perf_counter()
    sim, x, diam, mass = relaxed_states(cfg, range(realisations))
    wg = bed_warpgran(sim, transient_cycles, cycles, sample_every)
    t_wg = time.perf_counter() - t0
    t0 = time.perf_counter()
    lm = np.stack([bed_lammps(cfg, x[g], diam[g], mass[g], transient_cycles, cycles, sample_every,
                              seed=1000 + 7 * g) for g in range(realisations)])
    t_lm = time.perf_counter() - t0
    mw, sw = mean_se(wg)
    ml, sl = mean_se(lm)
    md, sd = mean_se(wg - lm)  # paired by initial packing (same diameters): removes the packing-to-packing spread
    names = ["e_k", "t_k", "e_k-t_k"]
    out = dict(L=L, dt=dt, A0=A0, phi=cfg.grains.phi, N=int(sim.n), realisations=realisations,
               transient_cycles=transient_cycles, cycles=cycles, sample_every=sample_every,
               pi2A02=math.pi**2 * A0**2, seconds_warpgran=t_wg, seconds_lammps=t_lm,
               per_realisation_warpgran=wg.tolist(), per_realisation_lammps=lm.tolist())
    for i, nm in enumerate(names):
        out[nm] = dict(warpgran=[mw[i], sw[i]], lammps=[ml[i], sl[i]], paired_diff=[md[i], sd[i]],
                       z_unpaired=(mw[i] - ml[i]) / math.hypot(sw[i], sl[i]), z_paired=md[i] / sd[i])
    return out


# ---------------------------------------------------------------------------- CLI
def git_state():
    """Short HEAD of the warpgran checkout, marked when warpgran/ has uncommitted changes."""
    import subprocess
    from pathlib import Path

    import warpgran

    root = Path(warpgran.__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "warpgran"], capture_output=True,
                               text=True).stdout.strip()
        return (head or "unknown") + ("+uncommitted warpgran/ changes" if dirty else "")
    except OSError:
        return "unknown"


def _print_collision(c):
    print(f"# (a) head-on collision: d = {c['d1']}, {c['d2']} (m = d^3), v0 = {c['v0']}, k = {c['k']}, gamma = {c['gamma']}")
    print(f"#     ODE truth: e = {c['e_true']:.6f}, t_c = {c['tc_true']:.6f}")
    print(f"# {'dt':>9s} {'e_lammps':>10s} {'e_warpgran':>10s} {'dtc_lammps':>11s} {'dtc_warpgran':>12s}   (relative errors)")
    for r in c["rows"]:
        print(f"  {r['dt']:9.2e} {r['e_lammps'] / c['e_true'] - 1:+10.2e} {r['e_warpgran'] / c['e_true'] - 1:+10.2e} "
              f"{r['tc_lammps'] / c['tc_true'] - 1:+11.2e} {r['tc_warpgran'] / c['tc_true'] - 1:+12.2e}")


def _print_bed(b):
    print(f"# (b) bed: L = {b['L']}, N = {b['N']}, phi = {b['phi']}, A0 = {b['A0']}, dt = {b['dt']}, "
          f"{b['realisations']} realisations x ({b['transient_cycles']} transient + {b['cycles']} measured cycles), "
          f"sampled every {b['sample_every']} steps; pi^2 A0^2 = {b['pi2A02']:.3f}")
    print(f"# {'':8s} {'warpgran':>18s} {'LAMMPS':>18s} {'paired diff':>18s} {'z':>6s} {'z_paired':>8s}")
    for nm in ["e_k", "t_k", "e_k-t_k"]:
        q = b[nm]
        print(f"  {nm:8s} {q['warpgran'][0]:9.4f} +- {q['warpgran'][1]:6.4f} {q['lammps'][0]:9.4f} +- {q['lammps'][1]:6.4f} "
              f"{q['paired_diff'][0]:+9.4f} +- {q['paired_diff'][1]:6.4f} {q['z_unpaired']:+6.2f} {q['z_paired']:+8.2f}")
    print(f"#     wall: warpgran {b['seconds_warpgran']:.0f} s (batch, incl. relaxation), LAMMPS {b['seconds_lammps']:.0f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="smoke run (about a minute; 4 realisations x 2 cycles: error bars not reliable)")
    ap.add_argument("--skip-collision", action="store_true")
    ap.add_argument("--skip-bed", action="store_true")
    ap.add_argument("--L", type=float, default=12.0)
    ap.add_argument("--dt", default="2e-4,1e-4,5e-5", help="comma list of bed time steps")
    ap.add_argument("--realisations", type=int, default=12)
    ap.add_argument("--transient", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from lammps import lammps  # noqa: F401

    ver = new_lammps()
    lver = ver.version()
    ver.close()
    print(f"# warpgran {git_state()} vs LAMMPS {lver}, warp {wp.config.version}, {time.strftime('%Y-%m-%d')}, "
          f"{platform.node()}")
    out = dict(lammps_version=lver, warp=wp.config.version, warpgran_git=git_state(), date=time.strftime("%Y-%m-%d"),
               argv=sys.argv)
    if not args.skip_collision:
        out["collision"] = run_collision(dts=(2e-4, 1e-4) if args.quick else (2e-4, 1e-4, 5e-5))
        _print_collision(out["collision"])
    if not args.skip_bed:
        out["bed"] = []
        for dt in [float(s) for s in args.dt.split(",")]:
            if args.quick:
                b = run_bed(L=args.L, dt=dt, realisations=4, transient_cycles=1, cycles=2)
            else:
                b = run_bed(L=args.L, dt=dt, realisations=args.realisations,
                            transient_cycles=args.transient, cycles=args.cycles)
            out["bed"].append(b)
            _print_bed(b)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
