"""SI base-unit exponents of every unit string used in :data:`mwip_fmi.params.SPECS`.

FMI 2.0 UnitDefinitions give each unit as exponents of kg, m, s, A, K, mol, cd, rad.
"""
from __future__ import annotations

import math

_N_M = {"kg": 1, "m": 2, "s": -2}

BASE_UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": dict(_N_M),
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "(N.m.s/rad)2": {"kg": 2, "m": 4, "s": -2, "rad": -2},
    "N2.m2": {"kg": 2, "m": 4, "s": -4},
    "rad2": {"rad": 2},
    "rad2/s2": {"rad": 2, "s": -2},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "1/rad2": {"rad": -2},
    "s2/rad2": {"s": 2, "rad": -2},
    "1/(N.m)2": {"kg": -2, "m": -4, "s": 4},
}


def base_units(unit: str) -> dict[str, int]:
    """Exponents of ``unit``; KeyError names an unknown unit."""
    try:
        return BASE_UNITS[unit]
    except KeyError:
        raise KeyError(f"unit {unit!r} has no base-unit definition in mwip_fmi.fmu.units") from None


DISPLAY_UNITS: dict[str, tuple[str, float]] = {
    "rad": ("deg", 180.0 / math.pi),
    "rad/s": ("deg/s", 180.0 / math.pi),
}
"""FMI 3.0 display unit of a unit: (name, factor), display value = factor * value."""
