"""SI base-unit exponents of a unit string (kg, m, s, A, K, mol, cd, rad, as FMI 2.0 UnitDefinitions
and SSP 1.0 ``ssc:BaseUnit`` give them), a few known units with a factor (deg, rpm), and the
conversion between two units of one dimension."""
from __future__ import annotations

import math
import re

UnitDef = tuple[tuple[int, ...], float, float]
"""A unit as SI base-unit exponents (kg, m, s, A, K, mol, cd, rad), factor and offset."""
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

_BASE = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1}, "N": {"kg": 1, "m": 1, "s": -2}}
"""The symbols a unit string is made of; N = kg.m/s2."""
_TOKEN = re.compile(r"\s*(\(|\)|/|\.|[A-Za-z]+|\d+)")


def base_units(unit: str) -> dict[str, int]:
    """Exponents of ``unit`` written as products (``.``), one quotient (``/``), integer powers
    (``m2``) and brackets: ``N.m.s/rad``, ``(N.m.s/rad)2``, ``1/(N.m)2``.  ValueError names a
    unit that is not of that form; "1" and "" are dimensionless."""
    tokens = [t for t in _TOKEN.findall(unit)]
    if "".join(tokens) != unit.replace(" ", ""):
        raise ValueError(f"unit {unit!r} has no base-unit definition")
    pos = 0

    def expr() -> dict[str, int]:
        nonlocal pos
        num = term()
        if pos < len(tokens) and tokens[pos] == "/":
            pos += 1
            den = term()
            num = _mul(num, den, -1)
        return num

    def term() -> dict[str, int]:
        nonlocal pos
        out = factor()
        while pos < len(tokens) and tokens[pos] == ".":
            pos += 1
            out = _mul(out, factor(), 1)
        return out

    def factor() -> dict[str, int]:
        nonlocal pos
        tok = tokens[pos] if pos < len(tokens) else ""
        pos += 1
        if tok == "(":
            inner = expr()
            if pos >= len(tokens) or tokens[pos] != ")":
                raise ValueError(f"unit {unit!r}: unbalanced brackets")
            pos += 1
        elif tok == "1":
            inner = {}
        elif tok.isalpha() and tok.rstrip("0123456789") in _BASE:
            inner = dict(_BASE[tok])
        else:
            raise ValueError(f"unit {unit!r} has no base-unit definition ({tok!r})")
        power = 1
        if pos < len(tokens) and tokens[pos].isdigit():
            power = int(tokens[pos])
            pos += 1
        return {k: v * power for k, v in inner.items()}

    if unit in ("", "1"):
        return {}
    result = expr()
    if pos != len(tokens):
        raise ValueError(f"unit {unit!r} has no base-unit definition")
    return result


def _mul(a: dict[str, int], b: dict[str, int], sign: int) -> dict[str, int]:
    out = dict(a)
    for k, v in b.items():
        out[k] = out.get(k, 0) + sign * v
    return {k: v for k, v in out.items() if v}


_DEG = math.pi / 180.0
KNOWN: dict[str, UnitDef] = {
    "1": ((0, 0, 0, 0, 0, 0, 0, 0), 1.0, 0.0),
    "deg": ((0, 0, 0, 0, 0, 0, 0, 1), _DEG, 0.0),
    "deg/s": ((0, 0, -1, 0, 0, 0, 0, 1), _DEG, 0.0),
    "rpm": ((0, 0, -1, 0, 0, 0, 0, 1), 2 * math.pi / 60.0, 0.0),
    "g": ((1, 0, 0, 0, 0, 0, 0, 0), 1e-3, 0.0),
    "mm": ((0, 1, 0, 0, 0, 0, 0, 0), 1e-3, 0.0),
    "cm": ((0, 1, 0, 0, 0, 0, 0, 0), 1e-2, 0.0),
    "ms": ((0, 0, 1, 0, 0, 0, 0, 0), 1e-3, 0.0),
    "N": ((1, 1, -2, 0, 0, 0, 0, 0), 1.0, 0.0),
}


def define(unit: str, *tables: dict[str, UnitDef | None]) -> UnitDef | None:
    """``unit`` as (base-unit exponents, factor, offset): from the first table that defines it
    (an FMU's UnitDefinitions, an SSD's or .ssv's Units), the known units above, or SI base
    units with factor 1; None when nothing defines it."""
    for t in tables:
        if t.get(unit) is not None:
            return t[unit]
    if unit in KNOWN:
        return KNOWN[unit]
    try:  # any product of SI base units (N.m.s/rad, kg.m2): factor 1
        exps = base_units(unit)
    except ValueError:
        return None
    return tuple(exps.get(k, 0) for k in BASE), 1.0, 0.0


def conversion(src: UnitDef, dst: UnitDef) -> tuple[float, float]:
    """(factor, offset) taking a value in ``src`` to ``dst`` of the same dimension: through SI,
    x_SI = factor_src * x + offset_src (FMI 2.0, 2.2.2; SSP 1.0 ssc:BaseUnit)."""
    if src[0] != dst[0]:
        raise ValueError(f"units of different dimensions ({src[0]} and {dst[0]} as base-unit exponents)")
    if src[1:] == dst[1:]:
        return 1.0, 0.0
    return src[1] / dst[1], (src[2] - dst[2]) / dst[1]
