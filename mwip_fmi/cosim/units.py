"""Check and convert the units an SSP document gives against the FMU's own units.

A unit is known from the FMU's UnitDefinitions, the ``.ssv``'s ``ssv:Units``, or the
small table below (SI base-unit exponents, factor, offset as in FMI 2.0 / SSP 1.0).
Values are converted when both units are known and have the same dimension
(``deg`` -> ``rad``), and refused otherwise: a silently wrong unit is a wrong result.
"""
from __future__ import annotations

from typing import Any

from .errors import SSPError
from .si import KNOWN, conversion, define  # noqa: F401 (also for mapping and export)
from .ssp import BASE, Parameter, UnitDef

SSP_TYPES = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
             "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}
"""SSP 1.0 (= FMI 2.0) type of each FMI 3.0 numeric type; the other names are the same."""


def ssp_type(v: Any) -> str:
    """The SSP 1.0 / FMI 2.0 type of an fmpy variable of an FMI 2.0 or 3.0 FMU
    (Float64 -> Real, Int32 -> Integer, Boolean -> Boolean)."""
    return SSP_TYPES.get(v.type, v.type)


def fmu_units(md: Any) -> dict[str, UnitDef]:
    """The UnitDefinitions of an fmpy ModelDescription."""
    out = {}
    for u in getattr(md, "unitDefinitions", None) or []:
        b = u.baseUnit
        if b is not None:
            out[u.name] = (tuple(int(getattr(b, k, 0) or 0) for k in BASE), float(b.factor or 1.0),
                           float(b.offset or 0.0))
    return out


def var_unit(v: Any) -> str | None:
    """The unit of an fmpy ScalarVariable (its own or its declared type's)."""
    return v.unit or (v.declaredType.unit if v.declaredType is not None else None) or None


def check_unit(given: str | None, expected: str | None, where: str, fmu_defs: dict[str, UnitDef]) -> None:
    """A connector's declared unit must be the FMU variable's (no conversion on a connection);
    a connector without a unit leaves it unspecified."""
    if given is None:
        return
    norm = {None: None, "": None, "1": None}
    if norm.get(given, given) != norm.get(expected, expected):
        raise SSPError(f"{where}: declared unit {given!r} but the FMU's variable has "
                       f"{'unit ' + repr(expected) if expected else 'no unit'}")


def parameter_value(p: Parameter, v: Any, fmu_defs: dict[str, UnitDef], where: str) -> Any:
    """``p.value`` in the FMU variable ``v``'s type and unit; ``SSPError`` when it cannot be."""
    src = f"{where}: parameter {p.name!r}" + (f" ({p.file}, line {p.line})" if p.file else "")
    numeric = {"Real", "Integer"}
    vtype = ssp_type(v)
    if vtype in ("Integer", "Enumeration"):
        if p.type != "Integer":
            raise SSPError(f"{src} is given as {p.type}, but the FMU's variable is {vtype}")
    elif vtype == "Real":
        if p.type not in numeric:
            raise SSPError(f"{src} is given as {p.type}, but the FMU's variable is Real")
    elif p.type != vtype:
        raise SSPError(f"{src} is given as {p.type}, but the FMU's variable is {vtype}")
    expected = var_unit(v) if vtype == "Real" else None
    if p.unit in (None, "", expected) or (p.unit == "1" and expected is None):
        same = define(expected, fmu_defs) if expected else None
        if p.unit and p.unit_def and same and p.unit_def != same:
            raise SSPError(f"{src}: the .ssv defines unit {p.unit!r} differently from the FMU "
                           f"({p.unit_def} vs {same} as base-unit exponents, factor, offset)")
        return float(p.value) if vtype == "Real" else p.value
    if vtype != "Real":
        raise SSPError(f"{src} has unit {p.unit!r}, but the FMU's {vtype} variable has none")
    ours = p.unit_def or define(p.unit)
    theirs = define(expected, fmu_defs) if expected else KNOWN["1"]
    if ours is None:
        raise SSPError(f"{src} has unit {p.unit!r}, which is not defined (neither in the .ssv's Units "
                       f"nor a known unit); the FMU expects {expected or 'no unit'}")
    if theirs is None or ours[0] != theirs[0]:
        raise SSPError(f"{src} has unit {p.unit!r}, which cannot be converted to the FMU's "
                       f"{expected or 'dimensionless'} variable")
    si = float(p.value) * ours[1] + ours[2]
    return (si - theirs[2]) / theirs[1]

