"""The schema of a result: names, columns, reductions and bins, shared by the accumulators, the
result file and the analysis. Pure Python and numpy: the writer and the readers agree on one
definition, and reading a result never needs Warp.

Reductions (how the ensemble combines a result over the realisations of a sweep point):

* ``"stack"``: one row per realisation (leading axis R, in realisation order), concatenated;
* ``"sum"``: int64 counts (histograms), summed in any order (exact).

Units: sigma_g, m0, tau (one tray period); ``docs/observables.md`` defines every column.
"""

from __future__ import annotations

import math

import numpy as np

#: columns of ``pair_forces`` (per-realisation sums over samples)
PAIR_COLUMNS = ("count", "Fa_x", "Fa_y", "Fb_x", "Fb_y", "F_r", "F_t", "F_r2", "F_t2")
#: columns of ``pair_force_blocks`` (per-realisation, per-block sums)
PAIR_BLOCK_COLUMNS = ("count", "F_r", "F_t")
#: columns of ``bed_energies``
BED_COLUMNS = ("count", "e_k", "t_k", "e_k2", "t_k2")
#: columns of the per-cell ``profile`` sums
PROFILE_COLUMNS = ("grains", "area", "e_k", "t_k")
#: columns of ``jump_moments`` (one-cycle displacement Delta, per grain)
JUMP_COLUMNS = ("count", "dx", "dx2", "dx3", "dx4", "dy", "dy2", "dy3", "dy4")
#: columns of ``bond_order_series`` (per realisation and series point)
ORDER_SERIES_COLUMNS = ("step", "psi6_global", "psi6_local")
#: columns of ``msd``
MSD_COLUMNS = ("lag", "count", "dr2")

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


#: how each result combines over realisations (see the module docstring)
REDUCTIONS = {
    "pair_forces": "stack",
    "pair_force_blocks": "stack",
    "bed_energies": "stack",
    "bed_energy_series": "stack",
    "pair_landscape": "sum",
    "pair_polar": "stack",
    "profile": "stack",
    "profile_samples": "stack",
    "jump_moments": "stack",
    "jump_hist_xy": "sum",
    "jump_hist_abs": "sum",
    "msd": "stack",
    "bond_order_series": "stack",
}

#: the per-realisation tables whose columns the result file summarises in ``/observables/summary``
COLUMNS = {
    "pair_forces": PAIR_COLUMNS,
    "pair_force_blocks": PAIR_BLOCK_COLUMNS,
    "bed_energies": BED_COLUMNS,
}
