"""The accumulators' common base and their sampling schedule (which steps each one samples).

An accumulator sums into device arrays (float64) from ``launch_step`` / ``launch_chunk`` and
returns host copies from ``results()``; all gate themselves on the device clock through a
:class:`Schedule` in their parameter struct (:func:`due`), and the kernels that run a block of
lanes per realisation reduce the lanes' partial sums with :func:`block_sum`.
"""

from typing import Any

import numpy as np
import warp as wp

from ...config.loading import Config
from ...config.sections import ConfigError
from ...engine.simulation import Simulation


class Accumulator:
    """Base of the accumulators: device arrays named as their results, checkpointed as they are.

    Subclasses launch their kernels from ``launch_step`` / ``launch_chunk`` (no-ops here) and
    name their result arrays in ``_results`` (and any further checkpoint state in
    ``_extra_state``); ``results``, ``state_dict`` and ``load_state_dict`` follow from those.
    ``chunk_only``: the accumulator launches nothing per step, so the on-chip path, which runs
    a chunk per launch, may carry it (a subclass that samples in ``launch_step`` sets it False).
    """

    chunk_only = True

    def launch_step(self, sim: Simulation):
        pass

    def launch_chunk(self, sim: Simulation):
        pass

    def _results(self) -> dict[str, wp.array]:
        raise NotImplementedError

    def _extra_state(self) -> dict[str, wp.array]:
        return {}

    def results(self) -> dict[str, np.ndarray]:
        """Host copies of the result arrays (see :data:`REDUCTIONS` for how they combine)."""
        return {k: a.numpy().copy() for k, a in self._results().items()}

    def state_dict(self) -> dict[str, np.ndarray]:
        return {k: a.numpy().copy() for k, a in {**self._results(), **self._extra_state()}.items()}

    def load_state_dict(self, state: dict[str, np.ndarray]):
        for k, a in {**self._results(), **self._extra_state()}.items():
            a.assign(state[k])


# ---------------------------------------------------------------- device-side gate and block sum

#: end of a schedule that samples until the simulation stops
FOREVER = 2**63 - 1


@wp.struct
class Schedule:
    """The steps an accumulator samples: start, start + every, start + 2 every, ... below end.

    A field of every accumulator's parameter struct, read against the device clock by
    :func:`due`; made on the host by :func:`schedule`. ``every`` > 0.
    """

    start: wp.int64
    end: wp.int64
    every: wp.int64


def schedule(start: int, every: int, end: int = FOREVER) -> Schedule:
    """A :class:`Schedule` of the steps start, start + every, ... below ``end``."""
    if every <= 0:
        raise ValueError(f"schedule every {every} steps: must be positive")
    s = Schedule()
    s.start, s.end, s.every = int(start), int(end), int(every)
    return s


@wp.func
def due(s: Schedule, step: wp.int64):
    # the gate: whether clock step `step` is a sample of s (in a block kernel the clock is the
    # block's, so the whole block returns or reduces together)
    return step >= s.start and step < s.end and (step - s.start) % s.every == wp.int64(0)


@wp.func
def sample_index(s: Schedule, step: wp.int64):
    # which sample of s the step `step` is (0 at s.start), for a step that is due
    return int((step - s.start) / s.every)


@wp.func
def block_sum(s: Any):
    # a realisation's total of its lanes' partial sums s (a vector): a tree over the block's
    # lanes, fixed for a given block size (deterministic, no atomics; on the CPU one lane, the
    # sum itself); every lane gets the total, and the tree is the block's barrier
    return wp.tile_sum(wp.tile(s, preserve_type=True))[0]


def bed_series_every(cfg: Config, every: int) -> int:
    """Steps between points of the bed-energy time series: about 64 over the whole run
    (transient included), a multiple of the sampling interval ``every``."""
    total = (cfg.run.transient_cycles + cfg.run.cycles) * cfg.steps_per_cycle
    return max(every, (max(total // 64, 1) // every) * every)


def bed_series_points(cfg: Config, every: int) -> int:
    """Points of the bed's time series: step 0 and every :func:`bed_series_every` steps after it
    to the end of the run, transient included."""
    total = (cfg.run.transient_cycles + cfg.run.cycles) * cfg.steps_per_cycle
    return int(total // bed_series_every(cfg, every)) + 1


def bed_series(cfg: Config, every: int) -> tuple[Schedule, int]:
    """(schedule, points) of the bed's time series (:func:`bed_series_points`)."""
    k = bed_series_every(cfg, every)
    points = bed_series_points(cfg, every)
    return schedule(0, k, points * k), points


# ---------------------------------------------------------------- once-per-cycle sampling


def field_every(cfg: Config, rebuild_every: int) -> int:
    """Steps between samples of the bed energies and the profiles (``measure.field_every``).

    0 (auto): the smallest multiple of the rebuild interval that divides the steps per cycle and
    gives at most 32 samples per cycle, so that every tray phase is sampled alike; where that
    leaves fewer than 8 samples per cycle (no divisor of the chunks per cycle between 8 and 32,
    e.g. a prime above 32), every chunk. Sampling at every chunk cost 3.5x at one realisation on
    an H100 when these kernels summed a realisation's grains in one thread (docs/benchmarks.md;
    they now use a block of :attr:`~warpgran.simulation.EngineOptions.reduce_lanes` lanes), and samples 0.04 tau apart are already
    correlated.
    """
    S, spc = rebuild_every, cfg.steps_per_cycle
    if cfg.measure.field_every:
        if cfg.measure.field_every % S:
            raise ConfigError(f"measure.field_every = {cfg.measure.field_every}: must be a multiple of the "
                             f"rebuild interval {S}")
        return cfg.measure.field_every
    for k in range(S, spc + 1, S):
        if spc % k == 0 and spc // k <= 32:
            # fewer than 8 phases a cycle would bias e_k (which follows the tray's phase): when
            # the chunks per cycle are a prime above 32 the only divisor left is the whole cycle,
            # always sampled at tray phase 0; sample every chunk then
            return k if spc // k >= 8 else S
    return S


def landscape_every(cfg: Config, rebuild_every: int) -> int:
    """Steps between free-pair landscape samples: ``measure.landscape_every``, 0 for once a cycle.

    A non-zero value must be a multiple of the rebuild interval (samples are taken at chunk ends)
    and divide the steps per cycle (every tray phase sampled alike); the samples are then at
    steps transient_end + k every, k = 1 .. cycles spc / every.
    """
    k, S, spc = cfg.measure.landscape_every, rebuild_every, cfg.steps_per_cycle
    if k and (k % S or spc % k):
        raise ConfigError(f"measure.landscape_every = {k}: must be a multiple of the rebuild interval {S} "
                          f"that divides the {spc} steps per cycle")
    return k


def sample_step(cfg: Config, rebuild_every: int) -> int:
    """Step within the cycle (0 <= s < steps_per_cycle) of once-per-cycle samples.

    Chunk kernels run only at chunk ends, every ``rebuild_every`` steps, so the sampled step is
    the chunk end nearest to ``measure.sample_phase * steps_per_cycle`` (modulo the cycle): the
    realised phase is ``sample_step / steps_per_cycle``, within ``rebuild_every / 2`` steps of
    the requested one.
    """
    spc = cfg.steps_per_cycle
    S = rebuild_every
    return int(round(cfg.measure.sample_phase * spc / S)) * S % spc


def cycle_window(cfg: Config, rebuild_every: int) -> tuple[int, int, int]:
    """(first, end, s): once-per-cycle samples at steps first, first + spc, ... < end.

    ``s`` is :func:`sample_step`; ``first`` is the first step = s (mod spc) after the transient
    (``transient_cycles * spc + s``, or one cycle later when s = 0: a measured cycle's end), and
    ``end = first + cycles * spc``, so there are exactly ``run.cycles`` samples, all chunk ends.
    """
    spc = cfg.steps_per_cycle
    s = sample_step(cfg, rebuild_every)
    first = cfg.run.transient_cycles * spc + (s if s > 0 else spc)
    return first, first + cfg.run.cycles * spc, s


def cycle_schedule(cfg: Config, rebuild_every: int) -> Schedule:
    """The once-per-cycle samples of :func:`cycle_window` as a :class:`Schedule`: ``first``
    is s (mod spc), so every spc steps from it are the steps = s (mod spc) of the window."""
    first, end, _ = cycle_window(cfg, rebuild_every)
    return schedule(first, cfg.steps_per_cycle, end)
