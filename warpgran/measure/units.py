"""Units of the result file: warpgran's reduced units (sigma_g, m0, tau) as H5MD unit strings,
and the unit of every result, of every column of a table and of every config key."""

from __future__ import annotations


#: H5MD unit strings (the H5MD "units" module: unit factors separated by a space, each symbol
#: followed by its signed power when that is not 1) of warpgran's units (docs/model.md): length
#: the mean grain diameter ``sigma_g``, mass ``m0``, time one tray period ``tau``
LENGTH, MASS, TIME = "sigma_g", "m0", "tau"
FORCE = "m0 sigma_g tau-2"
FORCE2 = "m0+2 sigma_g+2 tau-4"
ENERGY = "m0 sigma_g+2 tau-2"
ENERGY2 = "m0+2 sigma_g+4 tau-4"
AREA = "sigma_g+2"

#: units of every result of ``schema.REDUCTIONS``: a string for the whole array, or a tuple
#: with one string per column of its last axis ("" = dimensionless: counts, sample numbers,
#: histogram counts, step numbers). Column names in :mod:`warpgran.schema` (``*_COLUMNS``),
#: meanings in docs/observables.md
OBSERVABLE_UNITS: dict[str, str | tuple[str, ...]] = {
    "pair_forces": ("", FORCE, FORCE, FORCE, FORCE, FORCE, FORCE, FORCE2, FORCE2),
    "pair_force_blocks": ("", FORCE, FORCE),
    "bed_energies": ("", ENERGY, ENERGY, ENERGY2, ENERGY2),
    "bed_energy_series": ("", ENERGY, ENERGY),          # step, e_k, t_k
    "pair_landscape": "",
    "pair_polar": "",
    "profile": ("", AREA, ENERGY, ENERGY),              # grain centres, area, sum m|v|^2/2, with v - V_cm
    "profile_samples": "",
    "jump_moments": ("", LENGTH, "sigma_g+2", "sigma_g+3", "sigma_g+4",
                     LENGTH, "sigma_g+2", "sigma_g+3", "sigma_g+4"),
    "jump_hist_xy": "",
    "jump_hist_abs": "",
    "msd": (TIME, "", "sigma_g+2"),                     # lag [cycles = tau], grain-samples, sum |du|^2
    "bond_order_series": ("", "", ""),                  # step, |Psi_6|, <|psi_6|> (dimensionless)
}

#: H5MD unit strings of the unit texts of config field docs (``config.field_info``)
_DOC_SYMBOLS = {"sigma_g": LENGTH, "m0": MASS, "tau": TIME, "rad": "rad", "cycles": TIME, "s": "s"}


def h5md_unit(text: str) -> str:
    """The H5MD unit string of a unit as warpgran's docs write it: ``"m0^2 sigma_g^2 / tau^3"``
    -> ``"m0+2 sigma_g+2 tau-3"``, ``"m0/tau"`` -> ``"m0 tau-1"``; ``""`` stays ``""``.
    Raises ValueError for a symbol outside warpgran's units."""
    powers: dict[str, int] = {}
    num, _, den = text.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for tok in part.split():
            sym, _, p = tok.partition("^")
            if sym not in _DOC_SYMBOLS:
                raise ValueError(f"unit {text!r}: unknown symbol {sym!r}")
            h = _DOC_SYMBOLS[sym]
            powers[h] = powers.get(h, 0) + sign * (int(p) if p else 1)
    return " ".join(s if p == 1 else f"{s}{p:+d}" for s, p in powers.items() if p)


def parameter_unit(key: str) -> str:
    """H5MD unit string of config key ``section.key`` (``""`` when dimensionless)."""
    from ..config.sections import field_info

    return h5md_unit(field_info(key)["unit"])


def column_unit(name: str, column: str) -> str:
    """H5MD unit of column ``column`` of table result ``name`` ("" when unknown or dimensionless)."""
    from .schema import COLUMNS

    unit = OBSERVABLE_UNITS.get(name)
    cols = COLUMNS.get(name)
    if isinstance(unit, tuple) and cols is not None and column in cols and len(cols) == len(unit):
        return unit[cols.index(column)]
    return unit if isinstance(unit, str) else ""
