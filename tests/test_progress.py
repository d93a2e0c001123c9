"""Rank 0's progress display: periodic lines off a terminal, a redrawn line on one that log
lines do not run into, quiet when disabled, the running t_k from the bed-energy sums, and the
durations it prints."""

import io
import logging
import math

import pytest

from warpgran.ensemble import progress
from warpgran.ensemble import scheduler


def test_progress_lines_when_not_a_tty():
    s = io.StringIO()
    tasks = scheduler.make_tasks([4], [2])
    p = progress.Progress(tasks, [100], [1000], [3], stream=s, every=0.0)
    p.update(0, 1)
    p.update(1, 3, finished=True)
    p.close()
    lines = s.getvalue().splitlines()
    assert lines and all(ln.startswith("progress: ") for ln in lines)
    assert "tasks 1/2" in lines[-1] and "particle-steps/s" in lines[-1] and "ETA" in lines[-1]


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_log_lines_do_not_run_into_the_progress_line():
    s = _Tty()
    tasks = scheduler.make_tasks([2], [1])
    p = progress.Progress(tasks, [10], [100], [2], stream=s)
    handler = progress.ProgressLogHandler(s)
    handler.setFormatter(logging.Formatter("%(message)s"))
    try:
        p.update(0, 1, tk=(3.0, 1))
        assert p.drawn and "t_k 3" in s.getvalue()
        handler.emit(logging.LogRecord("warpgran", logging.INFO, "", 0, "task 0 done", None, None))
        text = s.getvalue()
        # the line is erased before the log line, which ends in a newline, and drawn again after it
        assert "\r\x1b[Ktask 0 done\n" in text
        after = text.rsplit("\n", 1)[1]
        assert after.startswith("tasks 0/2") and after.endswith("t_k 3")
    finally:
        p.close()
    assert progress._ACTIVE_PROGRESS is None


def test_progress_off_a_terminal_every_few_seconds_with_running_tk():
    assert progress.PROGRESS_EVERY_S <= 10  # "a line every few seconds" under mpirun by default
    s = io.StringIO()
    p = progress.Progress(scheduler.make_tasks([4], [2]), [100], [1000], [3], stream=s, every=0.0)
    p.update(0, 1)
    assert s.getvalue().splitlines()[-1].endswith("t_k -")  # nothing measured yet
    p.update(0, 2, tk=(4.0, 2))
    p.update(1, 2, tk=(1.0, 2))
    assert math.isclose(p.running_tk(), 1.25)  # mean over the four realisations
    assert "t_k 1.25" in s.getvalue().splitlines()[-1]
    quiet = io.StringIO()
    q = progress.Progress(scheduler.make_tasks([4], [2]), [100], [1000], [3], stream=quiet, every=0.0, enabled=False)
    q.update(0, 1)
    q.close()
    assert quiet.getvalue() == ""


def test_running_tk_reads_the_bed_energy_sums():
    import numpy as np

    from warpgran.config.loading import load_config
    from warpgran.measure.schema import BED_COLUMNS
    from warpgran.measure.observables.measurement import Measurement

    cfg = load_config(None, ["box.L=8.0", "grains.phi=0.5", "run.dt=5e-4", "run.transient_cycles=0",
                             "run.cycles=1", "run.realisations=2", "run.device=cpu"])
    m = Measurement(cfg, range(2)).advance()
    total, n = progress.running_tk(m)
    table = m.results()["bed_energies"]
    c = BED_COLUMNS.index
    assert n == 2 and total == pytest.approx(np.sum(table[:, c("t_k")] / table[:, c("count")]), rel=1e-12)


def test_durations_as_the_progress_line_prints_them():
    assert [progress.format_duration(s) for s in (0.4, 59.6, 61, 3600, 3723)] == ["0s", "1m00s", "1m01s",
                                                                                   "1h00m00s", "1h02m03s"]
    assert progress.format_duration(float("inf")) == "?"
