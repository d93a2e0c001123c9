"""Rank 0's progress display: tasks, cycles, particle-steps per second, ETA and the running mean
of the bed's kinetic temperature t_k, redrawn on a terminal or printed line by line in a log.

Every rank feeds it through :class:`warpgran.ensemble.scheduler.Messenger`; the t_k of a batch
is read from its measurement's bed-energy sums (:func:`running_tk`). No simulation and no MPI
here.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Sequence

import numpy as np

from .scheduler import Task

def format_duration(s: float) -> str:
    """``s`` seconds as ``1h02m03s``, ``2m03s`` or ``3s`` (``?`` when not finite)."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, s = divmod(r, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


#: default of ``--progress-every``: seconds between progress lines when stderr is not a terminal
#: (a log file, or mpirun, which passes rank 0's stderr on line by line)
PROGRESS_EVERY_S = 5.0

#: the Progress that owns a redrawn line on a terminal now (so that log lines clear it first)
_ACTIVE_PROGRESS: "Progress | None" = None


class Progress:
    """Rank 0's view of all ranks' progress: tasks, cycles, particle-steps per second, ETA, and
    the running mean of the bed's kinetic temperature ``t_k`` over the realisations measured so
    far (:func:`running_tk`), the way LAMMPS' thermo output shows a running observable.

    ``work`` of a task = realisations x particles x steps per cycle x cycles (particle-steps).
    The rate and the ETA are measured from the first computed cycle on (:meth:`rate`): what came
    before it (Warp's kernel compilation, building and relaxing the scenes, the first cycle
    itself) is not the pace of the run; until a second report there is no rate and the ETA is
    ``?``. ``clock`` gives the time in seconds (``time.monotonic``; a test passes a fake).
    On a TTY one line is redrawn (at most twice a second) and log lines printed meanwhile clear
    it first (:class:`ProgressLogHandler`); otherwise a line is printed every ``every`` seconds and at
    the end. Output goes to ``stream`` (stderr). Disabled (``--quiet``): prints nothing.
    """

    def __init__(self, tasks: Sequence[Task], particles: Sequence[int], steps_per_cycle: Sequence[int],
                 total_cycles: Sequence[int], stream=None, every: float = PROGRESS_EVERY_S, enabled: bool = True,
                 clock=time.monotonic):
        global _ACTIVE_PROGRESS
        self.clock = clock
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = 0.5 if self.tty else every
        self.enabled = enabled
        self.unit = {t.id: t.size * particles[t.point] * steps_per_cycle[t.point] for t in tasks}
        self.cycles_total = {t.id: total_cycles[t.point] for t in tasks}
        self.total = sum(self.unit[t] * self.cycles_total[t] for t in self.unit)
        self.done_cycles = {t: 0 for t in self.unit}
        self.finished: set[int] = set()
        self.skipped = 0.0  # work found done at start (resume): not counted in the rate
        self.t0 = clock()
        self.base: tuple[float, float] | None = None  # (time, computed work) at the first computed cycle
        self.last = -math.inf
        self.tk: dict[int, tuple[float, int]] = {}  # task -> (sum of realisations' mean t_k, realisations)
        self.drawn = False  # a redrawn line is on the terminal now
        self.thermo_started = False  # the thermo table's header is printed
        if enabled and self.tty:
            _ACTIVE_PROGRESS = self

    def update(self, task: int, cycles: int, finished: bool = False, resumed_from: int | None = None,
               tk: tuple[float, int] | None = None):
        """Task ``task`` has run ``cycles`` cycles; ``tk`` its :func:`running_tk`, when known."""
        if resumed_from is not None:
            self.skipped += self.unit[task] * resumed_from
        self.done_cycles[task] = cycles
        if tk is not None and tk[1] > 0:
            self.tk[task] = tk
        if finished:
            self.finished.add(task)
        if self.base is None and resumed_from is None and cycles > 0:
            self.base = (self.clock(), self.work_done() - self.skipped)
        self.show()

    def work_done(self) -> float:
        return sum(self.unit[t] * c for t, c in self.done_cycles.items())

    def running_tk(self) -> float:
        """Mean over the realisations reported so far of their running mean t_k [m0 sigma_g^2/tau^2]
        (NaN before any measured cycle)."""
        n = sum(c for _, c in self.tk.values())
        return sum(s for s, _ in self.tk.values()) / n if n else float("nan")

    def rate(self) -> float:
        """Particle-steps per second computed since the first computed cycle (NaN before a
        second report: compilation and scene set-up do not count); work read back at a resume
        never counts."""
        if self.base is None:
            return float("nan")
        t, work = self.base
        dt = self.clock() - t
        computed = self.work_done() - self.skipped - work
        return computed / dt if dt > 0 and computed > 0 else float("nan")

    def eta(self) -> float:
        """Seconds left at :meth:`rate` (inf while there is no rate yet)."""
        rate = self.rate()
        left = self.total - self.work_done()
        return left / rate if rate > 0 else (0.0 if left <= 0 else math.inf)

    def line(self) -> str:
        el = self.clock() - self.t0
        done = self.work_done()
        rate = self.rate()
        eta = self.eta()
        cyc = sum(self.done_cycles.values())
        ctot = sum(self.cycles_total.values())
        tk = self.running_tk()
        return (f"tasks {len(self.finished)}/{len(self.unit)}  cycles {cyc}/{ctot}  "
                f"{100.0 * done / max(self.total, 1):5.1f}%  "
                f"{'-' if math.isnan(rate) else f'{rate:.3g}'} particle-steps/s  "
                f"elapsed {format_duration(el)}  ETA {format_duration(eta)}  "
                f"t_k {'-' if math.isnan(tk) else f'{tk:.4g}'}")

    def show(self, force: bool = False):
        if not self.enabled:
            return
        now = self.clock()
        if not force and now - self.last < self.every:
            return
        self.last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line())
            self.drawn = True
        else:
            self.stream.write("progress: " + self.line() + "\n")
        self.stream.flush()

    def thermo(self, label: str, cycle: int, row: Sequence[float]):
        """Print a thermo row (:func:`thermo_line`) on the progress stream, the header first, a
        redrawn progress line cleared before and drawn again after (disabled: nothing)."""
        if not self.enabled:
            return
        self.clear()
        if not self.thermo_started:
            self.stream.write(THERMO_HEADER + "\n")
            self.thermo_started = True
        self.stream.write(thermo_line(label, cycle, row) + "\n")
        self.stream.flush()
        self.redraw()

    def clear(self):
        """Erase the redrawn line (a log line is about to be printed)."""
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.drawn = False

    def redraw(self):
        """Draw the line again after a log line."""
        if self.enabled and self.tty:
            self.stream.write(self.line())
            self.stream.flush()
            self.drawn = True

    def close(self):
        global _ACTIVE_PROGRESS
        if self.enabled:
            self.show(force=True)
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()
                self.drawn = False
        if _ACTIVE_PROGRESS is self:
            _ACTIVE_PROGRESS = None


class ProgressLogHandler(logging.StreamHandler):
    """Log lines on stderr that clear a redrawn progress line first and redraw it after, so that
    the two never run into each other on a terminal."""

    def emit(self, record):
        p = _ACTIVE_PROGRESS
        if p is not None and p.drawn and p.stream is self.stream:
            p.clear()
            super().emit(record)
            p.redraw()
        else:
            super().emit(record)


# ------------------------------------------------------------------ the thermo table (--thermo N)

#: the thermo table's header line (the columns of ``schema.THERMO``; time = step x run.dt)
THERMO_HEADER = (f"thermo: {'task':>9s} {'cycle':>7s} {'step':>10s} {'time[tau]':>10s} {'t_k':>11s} {'e_k':>11s} "
                 f"{'particle-steps/s':>17s}")


def thermo_line(label: str, cycle: int, row: Sequence[float]) -> str:
    """One line of the thermo table: ``label`` (the batch), the cycle just completed and the
    mean over the batch's realisations of a thermo row (step, time, t_k, e_k, rate)."""
    step, t, tk, ek, rate = row

    def num(x, fmt):
        return f"{'-':>{fmt.split('.')[0]}s}" if not math.isfinite(x) else format(x, fmt)

    return (f"thermo: {label:>9s} {cycle:7d} {num(step, '10.0f')} {num(t, '10.4g')} {num(tk, '11.5g')} "
            f"{num(ek, '11.5g')} {num(rate, '17.4g')}")


class ThermoTable:
    """A batch's thermo rows, LAMMPS' thermo output for an ensemble (``warpgran run --thermo N``):
    after every ``every`` cycles (transient included) one row per realisation: the step and time
    [tau] of the bed-energy series' latest point (``bed_energy_series``: about 64 points a run,
    so rows closer than that repeat a point), its t_k and e_k [m0 sigma_g^2 / tau^2], and the
    batch's particle-steps per wall second over the ``every`` cycles just run. Read from what the
    run already records between cycles (the kernels and the trajectory are untouched), kept in
    ``rows`` (R, ``total_cycles // every``, 5; NaN for rows not reached), the result ``thermo``
    (``schema.THERMO``) and in the batch's checkpoint (:meth:`state_dict`). ``every`` 0: none."""

    def __init__(self, every: int, measurement, clock=time.monotonic):
        m = measurement
        self.every, self.clock = int(every), clock
        self.dt = float(m.cfg.run.dt)
        self.rows = np.full((m.sim.R, m.total_cycles // self.every if self.every else 0, 5), np.nan)
        self.particle_steps_per_cycle = float(m.sim.x.shape[0] * m.sim.spc)  # every realisation's particles
        self.last = (clock(), m.cycles_done)

    def after_cycle(self, measurement) -> tuple | None:
        """The row of this cycle (also stored), as (cycle, batch mean of the row), or None where
        no row is due (``every`` 0, not a multiple of it, or no bed-energy series)."""
        m = measurement
        c = m.cycles_done
        if not self.every or c % self.every or c // self.every > self.rows.shape[1]:
            return None
        sample = thermo_sample(m)
        if sample is None:
            return None
        now = self.clock()
        t0, c0 = self.last
        self.last = (now, c)
        rate = self.particle_steps_per_cycle * (c - c0) / (now - t0) if now > t0 else float("nan")
        row = self.rows[:, c // self.every - 1]
        row[:, 0] = sample[:, 0]
        row[:, 1] = sample[:, 0] * self.dt
        row[:, 2] = sample[:, 2]
        row[:, 3] = sample[:, 1]
        row[:, 4] = rate
        return c, tuple(float(x) for x in np.mean(row, axis=0))

    def results(self) -> dict[str, np.ndarray]:
        """``{"thermo": rows}`` where a table was asked for, else nothing."""
        return {"thermo": self.rows.copy()} if self.every else {}

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"thermo/rows": self.rows.copy()} if self.every else {}

    def load_state_dict(self, s, cycles_done: int):
        """Rows from a checkpoint (kept where its table has this one's shape: a resume with another
        ``--thermo`` starts its rows anew, NaN before the resume)."""
        rows = s.get("thermo/rows")
        if rows is not None and np.shape(rows) == self.rows.shape:
            self.rows[...] = rows
        self.last = (self.clock(), cycles_done)


def fit_thermo(results: dict, rows_shape: tuple | None) -> dict:
    """A completed task's results with its ``thermo`` rows as this run asks for them (read back
    at a resume): dropped without ``--thermo``, NaN where the task was run with another one."""
    out = {k: v for k, v in results.items() if k != "thermo"}
    if rows_shape is not None:
        old = results.get("thermo")
        out["thermo"] = old if old is not None and old.shape == rows_shape else np.full(rows_shape, np.nan)
    return out


def thermo_sample(measurement) -> np.ndarray | None:
    """(R, 3): step, e_k, t_k of each realisation at the latest point of the bed-energy series
    written so far (read from the device; None without the bed-energy accumulator)."""
    from ..measure.observables.bed import BedEnergies

    for a in measurement.accumulators:
        if isinstance(a, BedEnergies):
            series = a.results()["bed_energy_series"]
            written = np.nonzero(series[0, :, 0] > 0)[0]  # point 0 is step 0
            return series[:, int(written[-1]) if len(written) else 0, :].copy()
    return None


def running_tk(measurement) -> tuple[float, int]:
    """(sum over the batch's realisations of their mean t_k so far, number of realisations with a
    sample) from the measurement's bed-energy sums (``bed_energies``, read from the device; the
    kernels are untouched). (0, 0) before the first measured sample."""
    from ..measure.schema import BED_COLUMNS
    from ..measure.observables.bed import BedEnergies

    for a in measurement.accumulators:
        if isinstance(a, BedEnergies):
            table = a.results()["bed_energies"]
            cnt = table[:, BED_COLUMNS.index("count")]
            ok = cnt > 0
            return float(np.sum(table[ok, BED_COLUMNS.index("t_k")] / cnt[ok])), int(ok.sum())
    return 0.0, 0
