"""Pre-flight: what a task of a config needs, from the config alone, checked before any work.

The ensemble calls :func:`check` on every sweep point before it starts anything (issue 20), so
that a run which cannot survive stops at once with one line naming the key that causes it:

* **counts** (:func:`check_counts`): histogram bins and profile cells per axis (from widths,
  as floats, before any rounding to integers), the melt against its step count, the fastest
  grain against the neighbour-list skin;
* **sizes** (:func:`estimate`): every array a task of ``batch`` realisations allocates, on the
  device and on the host. No single device array may reach 2 GiB: Warp indexes arrays with
  C ``int`` offsets (``i * stride`` in ``warp/native/array.h``), which overflow there;
* **memory** (:func:`check_memory`): the task's total against the memory available to this
  rank (host: ``MemAvailable`` or the cgroup's limit, shared by the ranks of the host; CUDA:
  the device's free memory, shared by the ranks on it).

The estimate mirrors :class:`warpgran.simulation.Simulation` and the accumulators of
:mod:`warpgran.observables` array by array; ``tests/test_preflight.py`` checks it against the
arrays a small Measurement really allocates. It allocates nothing: the sizes come from the
same helpers the engine uses (grid, list and histogram geometry).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..config.loading import Config
from ..config.sections import ConfigError
from ..config.limits import INT32_MAX

#: most histogram bins or profile cells per axis: a 2D histogram of int64 counts of 16384^2 bins
#: is 2 GiB, Warp's array limit; 1D histograms and profiles get the same bound
MAX_BINS_PER_AXIS = 16384
#: largest byte size of one Warp array: offsets i * stride are C ``int`` (warp/native/array.h)
MAX_ARRAY_BYTES = 2**31 - 1
#: host bytes per particle beside the device arrays: the scenes (x, diameter, mass, gamma, tray:
#: 6 float64) and the concatenated copies Simulation builds from them (6 float64 and the vec3
#: positions with their layer, 3 float64), in numpy while the batch is built
HOST_BYTES_PER_PARTICLE = 15 * 8
#: host copies of the device state: a checkpoint's state_dict and the results, both as numpy
HOST_STATE_COPIES = 1
#: margin on the estimate: Warp's own allocations (kernel modules, graph buffers, the CUDA
#: context of about 500 MiB) and Python's are not counted, so a task must fit in this fraction
#: of the memory available
USABLE_FRACTION = 0.8


@dataclass(frozen=True)
class Need:
    """One array of a task: ``name``, ``shape``, ``itemsize`` [bytes], the config key that drives
    its size (``driver``) and where it lives (``device`` or ``host``)."""

    name: str
    shape: tuple[int, ...]
    itemsize: int
    driver: str
    where: str = "device"

    @property
    def nbytes(self) -> int:
        """Size [bytes]."""
        return math.prod(self.shape) * self.itemsize


@dataclass(frozen=True)
class Estimate:
    """The arrays of one task (:func:`estimate`) and their totals [bytes]."""

    needs: tuple[Need, ...]
    batch: int
    particles: int

    @property
    def device_bytes(self) -> int:
        """Bytes of the device arrays (on the CPU device they are host memory too)."""
        return sum(n.nbytes for n in self.needs if n.where == "device")

    @property
    def host_bytes(self) -> int:
        """Bytes of host-only memory: scenes and numpy copies."""
        return sum(n.nbytes for n in self.needs if n.where == "host")

    def largest(self, where: str = "device") -> Need:
        """The largest array living at ``where``."""
        return max((n for n in self.needs if n.where == where), key=lambda n: n.nbytes)

    def driver(self, where: str | None = None) -> str:
        """The config key that drives most of the bytes (summed per key) at ``where`` (all if None)."""
        by: dict[str, int] = {}
        for n in self.needs:
            if where is None or n.where == where:
                by[n.driver] = by.get(n.driver, 0) + n.nbytes
        return max(by, key=by.get)


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB"


def check_counts(cfg: Config) -> None:
    """Raise :class:`ConfigError` (one line naming the key) for a count the engine would derive
    from ``cfg`` and not survive: bins per axis above :data:`MAX_BINS_PER_AXIS`, a melt shorter
    than half of the one rebuild chunk it would be rounded up to, or a grain speed bound that moves
    a grain more than the Verlet list allows in one step (even a rebuild every step would not do).
    """
    from ..measure.observables.landscape import PairLandscape
    from ..measure.observables.jumps import Jumps
    from ..measure.observables.profiles import Profiles
    from ..measure.observables.measurement import enabled_accumulators
    from ..engine.neighbors import rebuild_interval, speed_bound

    m, L = cfg.measure, cfg.box.L
    acc = enabled_accumulators(cfg)
    counts = []
    if PairLandscape in acc:
        counts.append(("measure.landscape_bin", m.landscape_bin, L / m.landscape_bin, "box.L"))
    if Profiles in acc:
        counts.append(("measure.profile_cell", m.profile_cell, L / m.profile_cell, "box.L"))
    if Jumps in acc:
        counts.append(("measure.jump_bin", m.jump_bin, 2.0 * m.jump_range / m.jump_bin, "measure.jump_range"))
    for key, width, count, other in counts:
        if not count <= MAX_BINS_PER_AXIS:  # also catches an infinite count (a width of 1e-320)
            raise ConfigError(f"{key} = {width!r}: gives {count:.4g} bins per axis, expected at most "
                              f"{MAX_BINS_PER_AXIS} (a larger {key.split('.')[1]}, or a smaller {other})")
    tray, thermal = speed_bound(cfg)
    # the rebuild policy's own bound (warpgran.neighbors): per step a grain may move at most
    # skin / 2 / 1.5 at the speed tray + 6 thermal + 1
    room = 0.5 * cfg.neighbors.skin / (1.5 * cfg.run.dt)
    if tray + 6.0 * thermal + 1.0 > room:
        if tray >= 6.0 * thermal:
            raise ConfigError(f"drive.A0 = {cfg.drive.A0!r}: the tray speed A0 omega = {tray:.4g} sigma_g/tau moves "
                              f"grains further per step than the neighbour list allows even when rebuilt every step; "
                              f"expected A0 omega + 6 thermal + 1 <= skin / (3 dt) = {room:.4g} (smaller drive.A0, "
                              f"run.dt, or a larger neighbors.skin)")
        raise ConfigError(f"noise.Lambda_x = {cfg.noise.Lambda_x!r}: the thermal speed {thermal:.4g} sigma_g/tau "
                          f"(noise.Lambda_x/y over substrate.gamma_s = {cfg.substrate.gamma_s!r}) moves grains further "
                          f"per step than the neighbour list allows even when rebuilt every step; expected "
                          f"A0 omega + 6 thermal + 1 <= skin / (3 dt) = {room:.4g}")
    sc = cfg.scene
    if sc.melt_time > 0 and sc.melt_phi < cfg.grains.phi:
        chunk = rebuild_interval(cfg) * cfg.run.dt
        if sc.melt_time < 0.5 * chunk:
            raise ConfigError(f"scene.melt_time = {sc.melt_time!r}: shorter than half a rebuild chunk "
                              f"({chunk:.4g} tau), it would be rounded up to a whole chunk; expected 0 or "
                              f">= {0.5 * chunk:.4g}")


def estimate(cfg: Config, batch: int, overlap: bool = False) -> Estimate:
    """The arrays a task of ``batch`` realisations of ``cfg`` allocates (see the module docstring).

    ``overlap``: the second Verlet-list buffer of overlapped rebuilds (CUDA, small batches).
    Sizes are exact for the Warp arrays of :class:`~warpgran.simulation.Simulation` and of the
    accumulators (checked in ``tests/test_preflight.py``), and the HashGrid's buffers follow
    ``warp/native/hashgrid.cpp``; host memory is :data:`HOST_BYTES_PER_PARTICLE` per particle
    plus :data:`HOST_STATE_COPIES` copies of the device state.
    """
    from ..measure.schema import (BED_COLUMNS, JUMP_COLUMNS, MSD_COLUMNS, PAIR_BLOCK_COLUMNS, PAIR_COLUMNS,
                                  PROFILE_COLUMNS)
    from ..measure.schema import jump_geometry, landscape_geometry, msd_lags, profile_geometry
    from ..engine.neighbors import OVERFLOW_LEN, grid_dim, layers_per_realisation, max_neighbors, rebuild_interval
    from ..measure.observables.bed import BedEnergies
    from ..measure.observables.jumps import Jumps
    from ..measure.observables.pair_forces import PairForces
    from ..measure.observables.landscape import PairLandscape
    from ..measure.observables.profiles import Profiles
    from ..measure.observables.base import bed_series_points, field_every, landscape_every
    from ..measure.observables.measurement import enabled_accumulators

    R, n_incl = int(batch), cfg.n_inclusions
    n = cfg.n_grains + n_incl
    P = R * n
    s = 8 if cfg.run.precision == "float64" else 4
    drv = "run.batch" if R > 1 else "box.L"  # what multiplies every per-particle array
    S = rebuild_interval(cfg)
    dim = grid_dim(cfg.box.L, 1.0 + cfg.grains.polydispersity, cfg.neighbors.skin)
    query_max = 0.5 * cfg.sigma_max + 0.5 * (1.0 + cfg.grains.polydispersity) + cfg.neighbors.skin
    layers = layers_per_realisation(query_max, cfg.box.L / dim)
    need = [
        Need("x (2 buffers)", (2, P), 3 * s, drv), Need("v (2 buffers)", (2, P), 2 * s, drv),
        Need("clock", (2,), 8, drv), Need("force", (P,), 2 * s, drv), Need("image", (P,), 8, drv),
        Need("force_grains_on_incl", (S if cfg.inclusions.mode in ("fixed", "single") else 1, max(R * n_incl, 1)),
             2 * s, drv),
        Need("radius", (P,), s, drv), Need("overlap_max", (R,), s, drv), Need("frozen", (R,), 4, drv),
        Need("status", (8,), 4, drv), Need("keys", (R,), 8, drv), Need("consts", (P,), 4 * s, drv),
        Need("relax consts", (P,), 4 * s, drv),
        # HashGrid (warp/native/hashgrid.cpp): point_cells and point_ids, each 2 x 1.5 x points int;
        # cell_starts and cell_ends, each one int per cell
        Need("grid points", (4, (P * 3) // 2), 4, drv), Need("grid cells", (2, dim * dim * layers * R), 4, "box.L"),
    ]
    for b in range(2 if overlap else 1):
        need += [Need(f"list {b}: x_ref", (P,), 3 * s, drv), Need(f"list {b}: count", (P,), 4, drv),
                 Need(f"list {b}: nbr", (max_neighbors(cfg), P), 4, drv), Need(f"list {b}: order", (P,), 4, drv),
                 Need(f"list {b}: foreign", (P,), 4, drv), Need(f"list {b}: overflow", (OVERFLOW_LEN,), 4, drv)]
    acc = enabled_accumulators(cfg)
    m = cfg.measure
    if BedEnergies in acc:  # field_every raises ConfigError where the accumulator would, after the relaxation
        series = bed_series_points(cfg, field_every(cfg, S))
        need += [Need("bed: mass", (P,), 8, drv), Need("bed: acc", (R, len(BED_COLUMNS)), 8, drv),
                 Need("bed: series", (R, series, 3), 8, drv)]
    if PairForces in acc:
        need += [Need("pair: acc", (R, len(PAIR_COLUMNS)), 8, drv),
                 Need("pair: blocks", (R, m.blocks, len(PAIR_BLOCK_COLUMNS)), 8, "measure.blocks")]
    if PairLandscape in acc:
        landscape_every(cfg, S)  # raises ConfigError where the accumulator would, after the relaxation
        geo = landscape_geometry(cfg.box.L, m.landscape_bin)
        need += [Need("landscape: hist", (geo["nb"], geo["nb"]), 8, "measure.landscape_bin"),
                 Need("landscape: polar", (R, geo["n_r"] + 1, m.angle_bins), 8, "measure.angle_bins")]
    if Profiles in acc:
        geo = profile_geometry(cfg.box.L, m.profile_cell, m.profile_width)
        need += [Need("profile: mass", (P,), 8, drv), Need("profile: area", (P,), 8, drv),
                 Need("profile: acc", (R, geo["ns"], geo["nu"], len(PROFILE_COLUMNS)), 8, "measure.profile_cell"),
                 Need("profile: samples", (R,), 8, drv), Need("profile: cell_of", (P,), 4, drv)]
    if Jumps in acc:
        geo = jump_geometry(m.jump_range, m.jump_bin)
        lags = msd_lags(cfg.run.cycles, m.msd_max_lag)
        need += [Need("jumps: lag_index", (int(lags[-1]) + 1,), 4, "measure.msd_max_lag"),
                 Need("jumps: prev", (P,), 16, drv), Need("jumps: origin", (P,), 16, drv),
                 Need("jumps: meta", (R, 2), 8, drv), Need("jumps: mom", (R, len(JUMP_COLUMNS)), 8, drv),
                 Need("jumps: hist_xy", (2, geo["nbin"]), 8, "measure.jump_bin"),
                 Need("jumps: hist_abs", (geo["nbin"] // 2,), 8, "measure.jump_bin"),
                 Need("jumps: msd", (R, len(lags), len(MSD_COLUMNS)), 8, "measure.msd_max_lag")]
    device = sum(x.nbytes for x in need)
    need += [Need("host: scenes and their copies", (P,), HOST_BYTES_PER_PARTICLE, drv, "host"),
             Need("host: copies of the device state", (HOST_STATE_COPIES, device), 1, drv, "host")]
    return Estimate(tuple(need), R, n)


def check_sizes(cfg: Config, batch: int, label: str = "") -> Estimate:
    """:func:`estimate`, then raise :class:`ConfigError` when a count or an array passes what Warp
    can index: particles of a task or any dimension above 2^31 - 1, or one array of 2 GiB or more.
    ``label`` prefixes the message (a sweep point's)."""
    R, n = int(batch), cfg.n_grains + cfg.n_inclusions
    drv = "run.batch" if R > 1 else "box.L"
    if R * n > INT32_MAX // 2:  # the grid reserves 3/2 of them, times 2, in an int (hashgrid.cpp)
        raise ConfigError(f"{label}{drv} = {_value(cfg, drv, R)}: a task of {R} realisation(s) x {n} "
                          f"particles = {R * n:.4g} particles, expected at most {INT32_MAX // 2:.4g} (Warp's int32 "
                          f"indices); lower run.batch or box.L")
    est = estimate(cfg, batch)
    big = est.largest("device")
    if big.nbytes > MAX_ARRAY_BYTES or any(d > INT32_MAX for x in est.needs if x.where == "device" for d in x.shape):
        lead, extra = f"{big.driver} = {_value(cfg, big.driver, R)}", ""
        if big.driver != "run.batch" and R > 1 and big.shape[0] == R and big.nbytes // R <= MAX_ARRAY_BYTES:
            # one realisation's share fits: the batch is what makes it too large
            lead = f"run.batch = {_value(cfg, 'run.batch', R)}"
            extra = f" ({R} realisations x the size {big.driver} = {_value(cfg, big.driver, R)} sets)"
        raise ConfigError(f"{label}{lead}: the task's array {big.name!r}{extra} would be {_gib(big.nbytes)}, "
                          f"expected below 2 GiB (Warp's int32 offsets)")
    return est


def _value(cfg: Config, key: str, batch: int) -> str:
    if key == "run.batch":
        return f"{batch}{' (auto)' if cfg.run.batch == 0 else ''}"
    sec, name = key.split(".")
    return repr(getattr(getattr(cfg, sec), name))


def available_host_memory() -> int | None:
    """Bytes of host memory this process may still use [bytes]: the smaller of
    ``MemAvailable`` (/proc/meminfo) and the cgroup's ``memory.max - memory.current``; None
    where neither can be read (then the host check is skipped)."""
    values = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                values.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        top = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if top != "max":
            values.append(int(top) - int(Path("/sys/fs/cgroup/memory.current").read_text()))
    except (OSError, ValueError):
        pass
    if not values:
        try:
            values.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError, AttributeError):
            return None
    return max(0, min(values))


def available_device_memory(device: str) -> int | None:
    """Free memory of a CUDA device [bytes] (Warp's ``free_memory``); None for the CPU (its
    arrays are host memory, counted by :func:`available_host_memory`)."""
    if not device.startswith("cuda"):
        return None
    import warp as wp

    return int(wp.get_device(device).free_memory)


def check_memory(est: Estimate, cfg: Config, device: str, host_share: int = 1, device_share: int = 1,
                 host_free: int | None = None, device_free: int | None = None, label: str = "") -> None:
    """Raise :class:`ConfigError` when one task of ``est`` does not fit the memory of this rank.

    ``host_share`` / ``device_share``: ranks sharing this host / this device, each of which runs
    a task at a time, so each gets that fraction. ``host_free`` and ``device_free`` [bytes]
    default to :func:`available_host_memory` and :func:`available_device_memory`. A task must
    fit in :data:`USABLE_FRACTION` of its share. The message names the key driving most bytes.
    """
    cpu = not device.startswith("cuda")
    host_need = est.host_bytes + (est.device_bytes if cpu else 0)
    host_free = available_host_memory() if host_free is None else host_free
    checks = [("host", host_need, host_free, max(1, host_share), None)]
    if not cpu:
        device_free = available_device_memory(device) if device_free is None else device_free
        checks.append((device, est.device_bytes, device_free, max(1, device_share), "device"))
    for what, need, free, share, where in checks:
        if free is None:
            continue
        room = USABLE_FRACTION * free / share
        if need > room:
            key = est.driver(where)
            shared = f" shared by {share} ranks" if share > 1 else ""
            raise ConfigError(f"{label}{key} = {_value(cfg, key, est.batch)}: a task of {est.batch} realisation(s) x "
                              f"{est.particles} particles needs about {_gib(need)} of {what} memory, "
                              f"{_gib(free)} available{shared} (at most {USABLE_FRACTION:.0%} of it used); "
                              f"lower run.batch{'' if key == 'run.batch' else ', or the size ' + key + ' sets'}")


def check(cfg: Config, batch: int, device: str, host_share: int = 1, device_share: int = 1,
          label: str = "", host_free: int | None = None, device_free: int | None = None) -> Estimate:
    """All pre-flight checks of one sweep point for a task of ``batch`` realisations on ``device``:
    :func:`check_counts`, :func:`check_sizes`, :func:`check_memory`. Returns the estimate."""
    try:
        check_counts(cfg)
    except ConfigError as e:
        raise ConfigError(f"{label}{e}") from None
    est = check_sizes(cfg, batch, label)
    check_memory(est, cfg, device, host_share, device_share, host_free, device_free, label=label)
    return est
