"""One validation of parameters for both FMU families (issue 31, deliver item 2): every parameter
of the plant and of each parametric controller, walked over its edge values (0, negative, NaN,
+-inf, 1e300, its range limits and the values just outside), is accepted or refused alike by the
pythonfmu FMU and the standalone C FMU, with the same message; and where it is accepted the first
step has the same outcome and message (a control law that fails names its exception in Python,
"a math domain error or overflow" in C: the one text that differs).  The C takes its ranges,
units and texts from the core's parameter table (mwip_fmi.core.params, through
generate.var_table): a change there changes both."""
from __future__ import annotations

import math

import pytest
from helpers import ensure_built
from test_standalone import standalone

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.cosim.errors import CosimError
from mwip_fmi.fmu.build import fmu_path
from mwip_fmi.fmu.interface import PLANT
from mwip_fmi.fmu.standalone.generate import PARAMETRIC, controller_source

INT_MIN, INT_MAX = -2**31, 2**31 - 1


def _parametric() -> list[str]:
    out = []
    for kind in REGISTRY.kinds():
        try:
            if controller_source(REGISTRY[kind], "").mode == PARAMETRIC:
                out.append(kind)
        except Exception:  # noqa: BLE001 - untraceable: no standalone FMU to compare
            pass
    return out


KINDS = [PLANT, *_parametric()]


def edge_values(var) -> list[float]:
    """0, negative, NaN, inf, 1e300, the range limits and the values just outside them."""
    lo = float(var.min) if var.min is not None else None
    hi = float(var.max) if var.max is not None else None
    if var.type in ("Integer", "Int32", "Enumeration"):
        vals = [0, -1, 1, INT_MAX, INT_MIN]
        for b in (lo, hi):
            if b is not None:
                vals += [int(b), int(b) - 1, int(b) + 1]
        return sorted({v for v in vals if INT_MIN <= v <= INT_MAX})
    vals = [0.0, -0.0, -1.0, math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324]
    for b in (lo, hi):
        if b is not None and math.isfinite(b):
            vals += [b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf)]
    return vals


def _said(e: Exception) -> str:
    """What the FMU said (the master's wording around it is the same for both)."""
    text = str(e)
    return text.split("FMU says: ", 1)[-1] if "FMU says: " in text else text


def outcome(comp: FmuComponent, name: str, value: float) -> tuple[str, str]:
    comp.reset(0.0)
    try:
        comp.set(name, value)
    except CosimError as e:
        return "set refused", _said(e)
    try:
        comp.initialize()
    except CosimError as e:
        return "init refused", _said(e)
    ok, msg = comp.do_step(0.0, 1e-3)
    return ("stepped" if ok else "step refused"), msg


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", KINDS)
def test_every_parameter_edge_is_judged_alike(kind, fmi):
    ensure_built()
    py = FmuComponent("c", fmu_path(kind, fmi=fmi))
    c = FmuComponent("c", standalone(kind, fmi))
    try:
        params = [v for v in c.md.modelVariables if v.causality == "parameter" and v.type != "Boolean"]
        assert params
        seen, refused = 0, 0
        for var in params:
            for value in edge_values(var):
                a, b = outcome(py, var.name, value), outcome(c, var.name, value)
                assert a[0] == b[0], (kind, fmi, var.name, value, a, b)
                law = "the control law failed: "
                if a[0] == "step refused" and law in a[1] and law in b[1]:
                    # the one text that differs: Python names the exception of the law (NoEquilibrium:
                    # eq. (6) ...), the C that the traced law hit a domain error or an overflow
                    a, b = a[1].split(law)[0], b[1].split(law)[0]
                design = "NoEquilibrium: eq. (6): "
                if a[0] == "init refused" and design in a[1] and design in b[1]:
                    # the LQR's design has no equilibrium: Python prints the value sin(x1) would need,
                    # the C (whose traced design only flags the failure) the reference it designs for
                    a, b = a[1].split(design)[0], b[1].split(design)[0]
                assert a == b, (kind, fmi, var.name, value, a, b)
                seen += 1
                refused += a[0] != "stepped"
        assert seen > 5 * len(params) and refused > len(params)  # the walk met refusals of every kind
    finally:
        py.free()
        c.free()


STEPS = [(0.0, 0.0), (0.0, -1.0), (0.0, math.nan), (0.0, math.inf), (math.nan, 1e-3), (math.inf, 1e-3),
         (-5.0, 1e-3), (0.0, 1e-3)]
"""(t, h) of a doStep: h 0, negative, NaN, inf; t NaN, inf, back in time; a good one."""


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", KINDS)
def test_step_arguments_are_judged_alike(kind, fmi):
    """The doStep checks (Model.check_step in Python, mw_check_step of the C instance layer, which
    every standalone model file, the loop FMU's included, goes through): same outcome and text."""
    ensure_built()
    comps = [FmuComponent("c", fmu_path(kind, fmi=fmi)), FmuComponent("c", standalone(kind, fmi))]
    try:
        for c in comps:
            c.initialize()
            assert c.do_step(0.0, 1e-3)[0]
        for t, h in STEPS:
            a, b = (c.do_step(t + (1e-3 if t == 0.0 else 0.0), h) for c in comps)
            assert a == b, (kind, fmi, t, h, a, b)
    finally:
        for c in comps:
            c.free()
