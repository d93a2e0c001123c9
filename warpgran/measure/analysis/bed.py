"""The bed: <e_k>, <t_k>, their relaxation against cycles and their dependence on the tray phase.

Measurement 8 of docs/model.md (and the transient's choice, docs/model.md "Transients").
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..statistics import realisation_mean_error


# ------------------------------------------------------------------ bed


def bed_energy_stats(bed_energies: np.ndarray) -> dict:
    """<e_k>, <t_k> and <e_k - t_k> with errors across realisations (Measurement 8).

    Units [m0 sigma_g^2 / tau^2]; compare e_k - t_k with pi^2 A0^2 (the tray's kinetic energy per
    unit mass averaged over a period is (A0 omega)^2/4 = pi^2 A0^2 for a unit mass).
    """
    b = np.asarray(bed_energies, dtype=np.float64)
    n = b[:, 0]
    ek, eke = realisation_mean_error(b[:, 1], n)
    tk, tke = realisation_mean_error(b[:, 2], n)
    dk, dke = realisation_mean_error(b[:, 1] - b[:, 2], n)
    return {"e_k": ek, "e_k_err": eke, "t_k": tk, "t_k_err": tke, "e_k_minus_t_k": dk, "e_k_minus_t_k_err": dke}


def _series_realisations(series) -> list[np.ndarray]:
    """One (S, 3) float64 array per realisation of one ``bed_energy_series`` or of several (other S)."""
    runs = [series] if isinstance(series, np.ndarray) else list(series)
    return [np.asarray(r, dtype=np.float64) for run in runs for r in np.asarray(run)]


def bed_relaxation(series: np.ndarray | Iterable[np.ndarray], steps_per_cycle: int,
                   edges: Iterable[float], column: int = 2, name: str = "t_k") -> list[dict]:
    """<t_k> in bins of tray cycles from the coarse bed series, transient included.

    ``series`` is ``bed_energy_series`` (R, S, (step, e_k, t_k)), or several of them (runs of one
    bed with other seeds or lengths, so other S) whose realisations are pooled; unwritten points
    have step 0 and are skipped. Bin j holds the samples with
    edges[j] < step / steps_per_cycle <= edges[j+1]. Per realisation the samples of a bin are
    averaged, then the mean and standard error are taken across the realisations that have a
    sample in it (each realisation is independent; samples of one realisation are not assumed to
    be). A bin with fewer than two realisations is left out. This is the curve docs/model.md
    ("Transients") asks for to choose ``run.transient_cycles``. ``column`` / ``name`` pick another
    column of a series of that layout, e.g. 1 / "psi6_global" and 2 / "psi6_local" of
    ``bond_order_series`` (the hexatic order, :class:`warpgran.observables.BondOrder`).

    Only t_k of the bed series: each series point is one instant, at one tray phase, and e_k - t_k (the mean flow's
    kinetic energy) follows the tray, from near 0 to about 2 pi^2 A0^2 over a cycle, so its bin
    means would alias with the phases a bin happens to hold; :func:`bed_by_phase` shows how much
    each quantity depends on the phase (for the soak run of docs/reliability.md section 5, t_k
    not beyond its errors). Units [m0 sigma_g^2 / tau^2]; cycles in tray periods.
    """
    reals = _series_realisations(series)
    edges = np.asarray(list(edges), dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError("edges: need at least two strictly increasing cycle numbers")
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        per = []
        for r in reals:
            cyc = r[:, 0] / steps_per_cycle
            sel = (r[:, 0] > 0) & (cyc > lo) & (cyc <= hi)
            if sel.any():
                per.append(r[sel, column].mean())
        if len(per) < 2:
            continue
        m, e = realisation_mean_error(per, np.ones(len(per)))  # one sample per realisation
        rows.append({"cycles_from": float(lo), "cycles_to": float(hi), "realisations": len(per),
                     name: m, name + "_err": e})
    return rows


def bed_by_phase(series: np.ndarray | Iterable[np.ndarray], steps_per_cycle: int,
                 after_cycles: float = 0.0) -> list[dict]:
    """<t_k> and <e_k - t_k> at each tray phase the coarse bed series sampled, after ``after_cycles``.

    The phase of a sample at step n is (n mod steps_per_cycle) / steps_per_cycle, in [0, 1). Per
    realisation the samples at one phase are averaged, then the mean and standard error are taken
    across the realisations that sampled it (phases sampled by fewer than two are left out), as in
    :func:`bed_relaxation`, whose pooling of several series this shares. A t_k flat in the phase
    (within its errors) makes the series' t_k usable as a relaxation curve; e_k - t_k follows the
    tray. Units [m0 sigma_g^2 / tau^2].
    """
    reals = _series_realisations(series)
    by: dict = {}
    for r in reals:
        sel = (r[:, 0] > 0) & (r[:, 0] / steps_per_cycle > after_cycles)
        for n in np.unique(np.mod(r[sel, 0], steps_per_cycle)):
            m = sel & (np.mod(r[:, 0], steps_per_cycle) == n)
            by.setdefault(float(n), []).append((r[m, 2].mean(), (r[m, 1] - r[m, 2]).mean()))
    rows = []
    for n, v in sorted(by.items()):
        if len(v) < 2:
            continue
        a = np.array(v)
        row = {"phase": n / steps_per_cycle, "realisations": len(v)}
        for j, name in enumerate(("t_k", "e_k_minus_t_k")):
            row[name], row[name + "_err"] = realisation_mean_error(a[:, j], np.ones(len(v)))
        rows.append(row)
    return rows
