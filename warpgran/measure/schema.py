"""The schema of a result: one record per result (name, reduction, axes, columns with their
units, meaning) in one registry, :data:`RESULTS`, and the bins of the histograms. The
accumulators name their results through the records, the result file writes names, reductions,
columns and units from them, and ``docs/output.md``'s table and ``warpgran info`` are rendered
from them. Pure Python and numpy: the writer and the readers agree on one definition, and
reading a result never needs Warp.

Reductions (how the ensemble combines a result over the realisations of a sweep point):

* ``"stack"``: one row per realisation (leading axis R, in realisation order), concatenated;
* ``"sum"``: int64 counts (histograms), summed in any order (exact).

Units: sigma_g, m0, tau (one tray period), as H5MD unit strings (:mod:`warpgran.measure.units`);
``docs/observables.md`` defines every column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .units import AREA, ENERGY, ENERGY2, FORCE, FORCE2, LENGTH, LENGTH2, LENGTH3, LENGTH4, TIME

#: the reductions a result may have (see the module docstring)
REDUCTION_KINDS = ("stack", "sum")

#: the axes of the results, by the label their records use (an int label is a fixed length)
AXES = {
    "R": "realisations (of the point in the result file, of the batch in ``results()``)",
    "C": "the result's columns",
    "blocks": "time blocks, ``measure.blocks``",
    "S": "points of the bed's time series, about 64 a run (``observables.bed_series_points``)",
    "nb": "bins per axis of the pair separation, ``schema.landscape_geometry``",
    "n_r+1": "radial bins of ``schema.landscape_geometry``, and one for r >= L/2",
    "n_alpha": "angle bins, ``measure.angle_bins``",
    "ns": "strip cells along the axis, ``schema.profile_geometry``",
    "nu": "strip cells across the axis, ``schema.profile_geometry``",
    "nbin": "bins of a jump component on [-J, J], ``schema.jump_geometry``",
    "nbin/2": "bins of |Delta| on [0, J], ``schema.jump_geometry``",
    "n_lags": "MSD lags, ``schema.msd_lags``",
    "frames": "frames of a mixture's intruders, every ``measure.intruder_every`` cycles (``schema.frame_cycles``)",
    "N_I": "a mixture's intruders, ``Config.n_inclusions``",
    "n_thermo": "rows of the thermo table, one every ``--thermo`` N cycles (transient included)",
}


@dataclass(frozen=True)
class Column:
    """One column of a table result (its last axis): name and H5MD unit ("" for a pure number)."""

    name: str
    unit: str = ""


@dataclass(frozen=True)
class Result:
    """The record of one result: what the accumulator returns and the result file stores.

    ``name`` the key in ``results()`` and ``/observables/point_NNNN/<name>``; ``reduction`` one
    of :data:`REDUCTION_KINDS`; ``axes`` the shape per sweep point, by the labels of
    :data:`AXES` ("C" last for a table of ``columns``); ``dtype`` the numpy type; ``unit`` the
    H5MD unit of the whole array, for a result without columns (a table has one per column);
    ``summary``: the result file stores each column's mean and error across realisations and
    ``/observables/summary`` (a "stack" (R, C) table whose first column is the sample count);
    ``doc`` one line of what it holds.
    """

    name: str
    reduction: str
    axes: tuple
    doc: str
    columns: tuple[Column, ...] = ()
    unit: str = ""
    dtype: str = "float64"
    summary: bool = False

    def __post_init__(self):
        if self.reduction not in REDUCTION_KINDS:
            raise ValueError(f"result {self.name!r}: reduction {self.reduction!r} is not one of {REDUCTION_KINDS}")
        bad = [a for a in self.axes if not isinstance(a, int) and a not in AXES]
        if bad:
            raise ValueError(f"result {self.name!r}: axes {bad} are not labels of schema.AXES")
        if bool(self.columns) != (self.axes[-1:] == ("C",)) or (self.columns and self.unit):
            raise ValueError(f"result {self.name!r}: a table has last axis 'C' and units per column")
        if self.summary and (self.reduction, self.axes, self.column_names[:1]) != ("stack", ("R", "C"), ("count",)):
            raise ValueError(f"result {self.name!r}: a summary needs a 'stack' (R, C) table of sums after a count")

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    @property
    def column_units(self) -> tuple[str, ...]:
        return tuple(c.unit for c in self.columns)

    def column_unit(self, column: str) -> str:
        """The H5MD unit of column ``column``; ValueError for a column the table does not have."""
        for c in self.columns:
            if c.name == column:
                return c.unit
        raise ValueError(f"result {self.name!r} has no column {column!r}: columns {self.column_names}")

    def shape_of(self, sizes: Mapping[str, int]) -> tuple[int, ...]:
        """The shape for the axis lengths ``sizes`` (label -> length; "C" is the column count)."""
        out = []
        for a in self.axes:
            if isinstance(a, int):
                out.append(a)
            elif a == "C":
                out.append(len(self.columns))
            elif a in sizes:
                out.append(int(sizes[a]))
            else:
                raise ValueError(f"result {self.name!r}: no length given for axis {a!r}")
        return tuple(out)

    def check(self, arr: np.ndarray, reduction: str | None = None):
        """ValueError unless ``arr`` has the record's number of axes and columns (and
        ``reduction``, when given, is the record's)."""
        if reduction is not None and reduction != self.reduction:
            raise ValueError(f"result {self.name!r}: reduction {reduction!r}, its record in "
                             f"warpgran.measure.schema says {self.reduction!r}")
        if arr.ndim != len(self.axes):
            raise ValueError(f"result {self.name!r}: shape {arr.shape}, its record in warpgran.measure.schema "
                             f"has {len(self.axes)} axes {self.shape_text()}")
        if self.columns and arr.shape[-1] != len(self.columns):
            raise ValueError(f"result {self.name!r}: {arr.shape[-1]} columns, its record in warpgran.measure.schema "
                             f"has {len(self.columns)} ({', '.join(self.column_names)})")

    def shape_text(self) -> str:
        """The shape as the docs write it: ``(R, 9)``, ``(R,)``."""
        axes = [str(len(self.columns)) if a == "C" else str(a) for a in self.axes]
        return "(" + ", ".join(axes) + ("," if len(axes) == 1 else "") + ")"

    def columns_text(self) -> str:
        """The columns with their units, a unit after each run of columns that share it:
        ``count; F_r, F_t [m0 sigma_g tau-2]``; a result without columns: ``[unit]``, "" for a
        pure number."""
        if not self.columns:
            return f"[{self.unit}]" if self.unit else ""
        runs: list[tuple[str, list[str]]] = []
        for c in self.columns:
            if runs and runs[-1][0] == c.unit:
                runs[-1][1].append(c.name)
            else:
                runs.append((c.unit, [c.name]))
        return "; ".join(", ".join(names) + (f" [{unit}]" if unit else "") for unit, names in runs)


def _columns(names: str, *units: str) -> tuple[Column, ...]:
    """Columns of the space-separated ``names`` with one unit each."""
    names = names.split()
    if len(names) != len(units):
        raise ValueError(f"columns {names}: {len(units)} units")
    return tuple(Column(n, u) for n, u in zip(names, units))


PAIR_FORCES = Result(
    "pair_forces", "stack", ("R", "C"), summary=True,
    columns=_columns("count Fa_x Fa_y Fb_x Fb_y F_r F_t F_r2 F_t2", "", *[FORCE] * 6, FORCE2, FORCE2),
    doc="sums over the sampled steps after the transient of the grain contact forces on inclusions "
        "a and b, F_r, F_t and their squares (fixed / single scenes)")
PAIR_FORCE_BLOCKS = Result(
    "pair_force_blocks", "stack", ("R", "blocks", "C"), columns=_columns("count F_r F_t", "", FORCE, FORCE),
    doc="the same count, F_r, F_t sums per time block (`measure.blocks`), for correlated error bars")
BED_ENERGIES = Result(
    "bed_energies", "stack", ("R", "C"), summary=True,
    columns=_columns("count e_k t_k e_k2 t_k2", "", ENERGY, ENERGY, ENERGY2, ENERGY2),
    doc="sums of the grains' e_k, t_k and their squares at chunk ends after the transient")
BED_ENERGY_SERIES = Result(
    "bed_energy_series", "stack", ("R", "S", "C"), columns=_columns("step e_k t_k", "", ENERGY, ENERGY),
    doc="coarse time series of e_k, t_k (about 64 points a run), transient included")
BOND_ORDER_SERIES = Result(
    "bond_order_series", "stack", ("R", "S", "C"), columns=_columns("step psi6_global psi6_local psi6_director", "", "", "", ""),
    doc='hexatic order |Psi_6|, <|psi_6|> and the director arg(Psi_6)/6 (radians to e_x, modulo 60 degrees) at '
        'the points of `bed_energy_series` (`measure.order = "on"`)')
PAIR_LANDSCAPE = Result(
    "pair_landscape", "sum", ("nb", "nb"), dtype="int64",
    doc="counts of r = X_a - X_b in bins of L/nb on [-L/2, L/2]^2, index [i_x, i_y], unfolded (free pairs)")
PAIR_POLAR = Result(
    "pair_polar", "stack", ("R", "n_r+1", "n_alpha"), dtype="int64",
    doc="counts of (r, alpha), the last radial bin r >= L/2, alpha folded into [0, pi/2] (free pairs)")
PROFILE = Result(
    "profile", "stack", ("R", "ns", "nu", "C"), columns=_columns("grains area e_k t_k", "", AREA, ENERGY, ENERGY),
    doc="sums over samples per strip cell of grain centres, grain area pi sigma^2/4, m|v|^2/2 and "
        "m|v - V_cm|^2/2")
PROFILE_SAMPLES = Result("profile_samples", "stack", ("R",), doc="the number of samples summed in `profile`")
JUMP_MOMENTS = Result(
    "jump_moments", "stack", ("R", "C"),
    columns=_columns("count dx dx2 dx3 dx4 dy dy2 dy3 dy4", "", *(LENGTH, LENGTH2, LENGTH3, LENGTH4) * 2),
    doc="sums over grains and cycles of powers 1 to 4 of the components of the one-cycle displacement Delta")
JUMP_HIST_XY = Result(
    "jump_hist_xy", "sum", (2, "nbin"), dtype="int64",
    doc="counts of Delta_x (row 0) and Delta_y (row 1) in bins of `measure.jump_bin` on [-J, J]")
JUMP_HIST_ABS = Result("jump_hist_abs", "sum", ("nbin/2",), dtype="int64",
                       doc="counts of |Delta| in the same bins on [0, J]")
MSD = Result(
    "msd", "stack", ("R", "n_lags", "C"), columns=_columns("lag count dr2", TIME, "", LENGTH2),
    doc="per lag (about 8 a decade, in cycles): grain-samples and sums of |u(o + lag) - u(o)|^2 over origins o")

INTRUDER_FRAMES = Result(
    "intruder_frames", "stack", ("R", "frames", "N_I", 2), unit=LENGTH, dtype="float32",
    doc="a mixture's intruder centres (x, y) in [0, L), at the cycles of `schema.frame_cycles`, transient included")

#: every result, by name, in the order of the docs' table
THERMO = Result(
    "thermo", "stack", ("R", "n_thermo", "C"),
    columns=_columns("step time t_k e_k particle_steps_per_s", "", TIME, ENERGY, ENERGY, "s-1"),
    doc="`warpgran run --thermo N`'s rows: step, time and e_k, t_k of the latest point of `bed_energy_series` "
        "every N cycles, and the batch's particle-steps per wall second over those cycles (not reproducible)")
RESULTS: dict[str, Result] = {r.name: r for r in (
    PAIR_FORCES, PAIR_FORCE_BLOCKS, BED_ENERGIES, BED_ENERGY_SERIES, BOND_ORDER_SERIES, PAIR_LANDSCAPE, PAIR_POLAR,
    PROFILE, PROFILE_SAMPLES, JUMP_MOMENTS, JUMP_HIST_XY, JUMP_HIST_ABS, MSD, INTRUDER_FRAMES, THERMO)}

#: how each result combines over realisations (see the module docstring)
REDUCTIONS = {name: r.reduction for name, r in RESULTS.items()}

# the column names of the tables, for the code that indexes them or sizes their buffers
PAIR_COLUMNS = PAIR_FORCES.column_names
PAIR_BLOCK_COLUMNS = PAIR_FORCE_BLOCKS.column_names
BED_COLUMNS = BED_ENERGIES.column_names
PROFILE_COLUMNS = PROFILE.column_names
JUMP_COLUMNS = JUMP_MOMENTS.column_names
MSD_COLUMNS = MSD.column_names


def results_table() -> str:
    """The Markdown table of :data:`RESULTS` and the legend of their axes, as ``docs/output.md``
    holds it (a test keeps the two equal)."""
    rows = ["| name | reduction | type | shape per point | columns [unit] | content |", "|---|---|---|---|---|---|"]
    for r in RESULTS.values():
        cells = (f"`{r.name}`", r.reduction, r.dtype, r.shape_text(), r.columns_text() or "-", r.doc)
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    rows += ["", "Axes:"]
    rows += [f"- `{a}`: {text.replace('``', '`')}" for a, text in AXES.items() if a != "C"]
    return "\n".join(rows) + "\n"


INCLUSION_DIAMETER = 1.5


def landscape_geometry(L: float, bin_width: float) -> dict:
    """Bins of the free-pair histograms for box side ``L`` and ``measure.landscape_bin``.

    ``nb`` (even) bins per axis of width ``bin_xy = L/nb`` on [-L/2, L/2] for the 2D histogram
    (edges symmetric about 0, so folding is exact); ``n_r`` radial bins of ``bin_r = L/(2 n_r)``
    on [0, L/2].
    """
    nb = max(2, 2 * int(round(L / (2.0 * bin_width))))
    n_r = max(1, int(round(L / (2.0 * bin_width))))
    return {"nb": nb, "bin_xy": L / nb, "n_r": n_r, "bin_r": L / (2.0 * n_r)}


def profile_geometry(L: float, cell: float, width: float) -> dict:
    """Cells of the strip profile: ``ns`` cells of ``cell = L/ns`` along the axis on [-L/2, L/2],
    ``nu`` cells of the same size across it (strip ``width = nu * cell``)."""
    ns = max(1, int(round(L / cell)))
    c = L / ns
    nu = max(1, int(round(width / c)))
    return {"ns": ns, "nu": nu, "cell": c, "width": nu * c}


def jump_geometry(jump_range: float, jump_bin: float) -> dict:
    """Bins of the jump histograms: ``nbin`` (even) bins of ``bin`` on [-J, J] per component and
    ``nbin/2`` bins on [0, J] for |Delta|, with ``J = nbin * bin / 2 >= measure.jump_range``."""
    half = max(1, int(math.ceil(jump_range / jump_bin - 1e-9)))
    return {"nbin": 2 * half, "bin": float(jump_bin), "J": half * float(jump_bin)}


def msd_lags(cycles: int, max_lag: int) -> np.ndarray:
    """Log-spaced integer MSD lags [cycles], about 8 per decade, 1 .. min(max_lag, cycles - 1)."""
    top = max(1, min(int(max_lag), int(cycles) - 1))
    n = int(math.floor(8 * math.log10(top))) + 2
    return np.unique(np.round(np.logspace(0.0, math.log10(top), n)).astype(np.int64))


def frame_every(total_cycles: int, every: int) -> int:
    """Cycles between a mixture's intruder frames: ``measure.intruder_every``, or for 0 the whole
    cycles of about ``total_cycles / 100`` (at least 1)."""
    return every or max(1, total_cycles // 100)


def frame_cycles(total_cycles: int, every: int) -> np.ndarray:
    """The cycles of a mixture's intruder frames: ``k, 2 k, ...`` up to the run's
    ``total_cycles`` (transient included), ``k`` = :func:`frame_every`."""
    k = frame_every(total_cycles, every)
    return np.arange(k, total_cycles + 1, k, dtype=np.int64)
