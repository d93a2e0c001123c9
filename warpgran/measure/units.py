"""Units of the result file: warpgran's reduced units (sigma_g, m0, tau) as H5MD unit strings,
the conversion of the docs' unit texts to them, and the unit of every config key. The units of
the results and of their columns are in their records (:mod:`warpgran.measure.schema`)."""

from __future__ import annotations


#: H5MD unit strings (the H5MD "units" module: unit factors separated by a space, each symbol
#: followed by its signed power when that is not 1) of warpgran's units (docs/model.md): length
#: the mean grain diameter ``sigma_g``, mass ``m0``, time one tray period ``tau``
LENGTH, MASS, TIME = "sigma_g", "m0", "tau"
FORCE = "m0 sigma_g tau-2"
FORCE2 = "m0+2 sigma_g+2 tau-4"
ENERGY = "m0 sigma_g+2 tau-2"
ENERGY2 = "m0+2 sigma_g+4 tau-4"
AREA = LENGTH2 = "sigma_g+2"
LENGTH3, LENGTH4 = "sigma_g+3", "sigma_g+4"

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

