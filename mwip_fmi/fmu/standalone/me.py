"""The Model Exchange plant, ``MwipPlantME.fmu`` (FMI 2.0 and 3.0): the host's solver integrates it.

Its model file is the co-simulation plant's (:func:`.generate.plant_body`: the same traced
parameters, measurement and fall test) plus the core's right-hand side
:func:`mwip_fmi.core.dynamics.derivative` and the fall's event indicator
:func:`mwip_fmi.core.plant.fall_margin`, both traced by the same generator, and the Model
Exchange logic ``c/mw_plant_me.h`` over the layers ``c/fmi2me.c`` / ``c/fmi3me.c``.  Its
variables are the co-simulation plant's (same names and value references) plus the four state
derivatives ``der(th_w)`` ... and ``fall_margin``; its ModelStructure is written from the traces
(which state, input and parameter each unknown reads).

Why a second FMU and not one ``MwipPlant.fmu`` with both interfaces (as the Reference-FMUs do):
one modelDescription has one ModelStructure, and here the two interfaces differ in it.  In
Model Exchange ``tau1`` is the disturbance plus the input ``tau_ext`` at every instant (a direct
feedthrough); in co-simulation it is the torque applied over the last step (no feedthrough, as
the controllers' SSPs rely on).  And a host that is offered both picks one by its own rule
(OMSimulator takes Model Exchange in a strongly coupled system, OpenModelica's importer by
default): the co-simulation plant stays the very FMU it was, every existing result with it.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Sequence

from ...core import signals as sig
from ...core.dynamics import derivative
from ...core.params import InitialState, PlantParams
from ...core.plant import fall_margin, measure
from ...core.trace import Tape, symbolic, trace_derivative
from ..interface import PLANT, Var
from .generate import (PARAMETRIC, PLANT_NAMES, SPECS, ModelSource, _function, _header, _wrap, fmu_variables,
                       plant_body, var_table)
from .jvp import plant_jvp

ME_KIND = "plant_me"
"""The kind of the Model Exchange plant in the build table."""
ME_MODEL = "MwipPlantME"
INDICATOR = "fall_margin"
RATE_UNIT = {"rad": "rad/s", "rad/s": "rad/s2"}
"""The unit of a state's time derivative."""
ME_FILES = ("mw_plant_me.h", "mw_me.h", "mw_me_instance.h")
ME_LAYER = {"2.0": "fmi2me.c", "3.0": "fmi3me.c"}
"""The Model Exchange layer of each FMI version: it includes the co-simulation layer and is compiled in its place."""


def der(name: str) -> str:
    return f"der({name})"


def me_variables(fmi: str) -> list[Var]:
    """The co-simulation plant's variables (value references 0 ...) and, after them, the state
    derivatives and the event indicator."""
    base = fmu_variables(PLANT, fmi)
    units = {v.name: v.unit for v in base}
    ders = [Var(der(n), "local", "Real", RATE_UNIT[units[n]],
                f"time derivative of {n}: the core's right-hand side, eq. (1)") for n in sig.STATE_NAMES]
    z = Var(INDICATOR, "local", "Real", "rad", "event indicator of the fall: 90 deg - |th_b|, > 0 while upright, "
            "<= 0 once fallen (a state event)")
    return [*base, *ders, z]


def _reads(tape: Tape, result: str) -> set[str]:
    """The inputs of ``tape`` that ``result`` depends on (through its recorded operations)."""
    made = {name: args for name, _, args in tape.ops}
    seen, todo, found = set(), [result], set()
    while todo:
        n = todo.pop()
        if n in seen or n.startswith(f"{tape.prefix}["):
            continue
        seen.add(n)
        if n in made:
            todo += made[n]
        elif n not in ("True", "False"):
            found.add(n)
    return found


def _traces() -> tuple[Tape, list[str], Tape, str]:
    """The right-hand side and the event indicator, traced."""
    rhs = Tape("cx")
    dq = trace_derivative(derivative, PLANT_NAMES, rhs)
    ind = Tape("cz")
    z = ind.operand(fall_margin(tuple(ind.inputs("q0", "q1", "q2", "q3"))))
    return rhs, dq, ind, z


RANDOM_DAMPING = {"D_w": ("damping_random", "D_w_var", "seed"), "D_b": ("damping_random", "D_b_var", "seed")}
"""What the realised damping is drawn from besides its mean (core/disturbances.py)."""
TAU1_FROM = ("tau1_on", "tau1_mean", "tau1_var", "tau1_t_on", "tau1_t_off", "seed")
"""What the body disturbance tau1 is made of (core/disturbances.py), besides the input tau_ext."""
TAU, TAU_EXT = (s.name for s in sig.PLANT_INPUTS)
DISTANCE, TAU1 = (s.name for s in sig.PLANT_EXTRA_OUTPUTS)
ME_DESCRIPTIONS = {
    TAU: "motor torque between body and wheel (a continuous input: the host's value at every instant)",
    TAU1: "body torque acting now: the Table III disturbance tau1 (switched at time events) plus tau_ext",
}
"""The descriptions that say what differs from the co-simulation plant."""


def dependencies() -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """Each unknown of the Model Exchange plant -> (the knowns it reads in Continuous-Time and
    Event Mode: states, inputs; those it reads in Initialization Mode: parameters, inputs), from
    the traces of the right-hand side, the indicator, the measurement and the derived parameters."""
    states, starts = sig.STATE_NAMES, InitialState.names()
    rhs, dq, ind, z = _traces()
    ptape = Tape("cd")
    raw = symbolic(PlantParams, ptape, lambda f: f"par_{f}")
    derived = {k: {n[4:] for n in _reads(ptape, ptape.operand(getattr(raw, k)))} for k in PLANT_NAMES}

    def known(inputs: set[str], initial: bool) -> tuple[str, ...]:
        out: list[str] = []
        for n in sorted(inputs):
            if n.startswith("q"):
                out.append((starts if initial else states)[int(n[1:])])
            elif n == "tau":
                out.append(TAU)
            elif n == "tau1":
                out += [TAU_EXT, *(TAU1_FROM if initial else ())]
            elif n.startswith("p_") and initial:
                for f in sorted(derived[n[2:]]):
                    out += [f, *RANDOM_DAMPING.get(f, ())]
        return tuple(dict.fromkeys(out))

    deps = {der(s): (known(_reads(rhs, d), False), known(_reads(rhs, d), True)) for s, d in zip(states, dq)}
    deps[INDICATOR] = (known(_reads(ind, z), False), known(_reads(ind, z), True))
    mtape = Tape("cm")
    y = measure(tuple(mtape.inputs("q0", "q1", "q2", "q3")), mtape.inputs("n0", "n1", "n2"))
    base = {v.name: v for v in fmu_variables(PLANT, "2.0")}
    for s in states:
        deps[s] = ((s,), base[s].initial_depends_on)
    for m, v in zip(sig.MEASURED_NAMES, y):
        deps[m] = (known(_reads(mtape, mtape.operand(v)) - {"n0", "n1", "n2"}, False), base[m].initial_depends_on)
    deps[DISTANCE] = ((states[0],), base[DISTANCE].initial_depends_on)  # r (th_w - th_w0)
    deps[TAU1] = ((TAU_EXT,), (TAU_EXT, *TAU1_FROM))  # the held disturbance + tau_ext
    deps[sig.FALLEN.name] = ((), base[sig.FALLEN.name].initial_depends_on)  # changes at the fall event only
    return deps


def plant_me_source(model: str, token: str, fmi: str = "2.0") -> ModelSource:
    """The Model Exchange plant's model file: the co-simulation plant's (its mw_initialize and
    mw_refresh renamed), the traced right-hand side and indicator, ``mw_plant_me.h``."""
    vars_ = me_variables(fmi)
    index = {v.name: i for i, v in enumerate(vars_)}
    out = _header(PLANT, model, token, vars_, var_table(vars_, SPECS))
    out += plant_body(index, renamed=("mw_initialize", "mw_refresh", "mw_directional"))
    out += me_body()
    return ModelSource(PLANT, "\n".join(out), PARAMETRIC,
                       "traced: derivative (the RHS, for the host's solver), fall_margin, upright, measure, forward "
                       "mode of the RHS and outputs", directional=True)


def me_body() -> list[str]:
    """``plant_derivative`` (dq/dt = f(q, tau, tau1) over the derived parameters ``pp``: the one
    function the directional derivatives mirror) and ``plant_fall_margin``, traced; then
    ``mw_plant_me.h``."""
    rhs, dq, ind, z = _traces()
    names = {**{f"p_{k}": f"pp[{i}]" for i, k in enumerate(PLANT_NAMES)}, **{f"q{i}": f"q[{i}]" for i in range(4)}}
    ren = lambda n: names.get(n, n)  # noqa: E731
    out = _function("static int plant_derivative(const double *pp, const double *q, double tau, double tau1, "
                    "double *dq)", rhs,
                    [f"const double d{i} = {ren(d)};" for i, d in enumerate(dq)]
                    + [f"dq[{i}] = d{i};" for i in range(4)] + ["return err;"], ren, "CX", dq)
    out += _function("static double plant_fall_margin(const double *q)", ind, ["(void)err;", f"return {ren(z)};"],
                     ren, "CZ", [z])
    out += plant_jvp(PLANT_NAMES, _wrap)  # the directional derivatives (forward mode of the same trace)
    return out + ['#include "mw_plant_me.h"', ""]


# --- the modelDescription -----------------------------------------------------------------------
def _deps_attrs(names: Sequence[str], ref: dict[str, int]) -> dict[str, str]:
    idx = sorted(ref[n] for n in names)
    attrs = {"dependencies": " ".join(map(str, idx))}
    if idx:
        attrs["dependenciesKind"] = " ".join(["dependent"] * len(idx))
    return attrs


def me_description(cs_md: bytes, fmi: str, source_files: Sequence[str]) -> bytes:
    """The Model Exchange plant's modelDescription from the co-simulation plant's (token and tool
    already set by :func:`.model_description`): a ModelExchange element for the CoSimulation one,
    the derivatives and the indicator as variables, the ModelStructure of :func:`dependencies`."""
    root = ET.fromstring(cs_md)
    cs = root.find("CoSimulation")
    at = list(root).index(cs)
    root.remove(cs)
    flags = {"2.0": {"completedIntegratorStepNotNeeded": "true", "canNotUseMemoryManagementFunctions": "true",
                     "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"},
             "3.0": {"needsCompletedIntegratorStep": "false", "canGetAndSetFMUState": "true",
                     "canSerializeFMUState": "true"}}[fmi]
    me = ET.Element("ModelExchange", {"modelIdentifier": ME_MODEL, "needsExecutionTool": "false",
                                      "canBeInstantiatedOnlyOncePerProcess": "false", **flags})
    if source_files:
        files = ET.SubElement(me, "SourceFiles")
        for n in source_files:
            ET.SubElement(files, "File", {"name": n})
    root.insert(at, me)
    root.set("description", root.get("description", "") + "; Model Exchange (the host's solver integrates it)")
    if fmi == "2.0":
        root.set("numberOfEventIndicators", "1")
    # the co-simulation plant's note to its master (`fallen` changes only in a refused step or in one
    # that logs a message) is about steps: a Model Exchange plant takes none
    for tag in ("VendorAnnotations", "Annotations"):
        if root.find(tag) is not None:
            root.remove(root.find(tag))
    units = root.find("UnitDefinitions")
    have = {u.get("name") for u in units}
    for u, base in (("rad/s", {"s": "-1", "rad": "1"}), ("rad/s2", {"s": "-2", "rad": "1"})):
        if u not in have:
            ET.SubElement(ET.SubElement(units, "Unit", {"name": u}), "BaseUnit", base)
    vars_ = me_variables(fmi)
    vr = {v.name: i for i, v in enumerate(vars_)}
    ref = {v.name: (i + 1 if fmi == "2.0" else i) for i, v in enumerate(vars_)}  # FMI 2.0: 1-based index
    mv = root.find("ModelVariables")
    for el in mv:
        if el.get("name") in ME_DESCRIPTIONS:
            el.set("description", ME_DESCRIPTIONS[el.get("name")])
    for v in vars_[len(fmu_variables(PLANT, fmi)):]:  # the derivatives and the indicator
        attrs = {"name": v.name, "valueReference": str(vr[v.name]), "description": v.description,
                 "causality": "local", "variability": "continuous", "initial": "calculated"}
        state = v.name[4:-1] if v.name.startswith("der(") else None
        real = {"unit": v.unit, **({"derivative": str(ref[state])} if state else {})}
        if fmi == "2.0":
            ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), "Real", real)
        else:
            ET.SubElement(mv, "Float64", {**attrs, **real})
    deps = dependencies()
    outputs = [v.name for v in vars_ if v.causality == "output"]
    ders = [der(n) for n in sig.STATE_NAMES]
    ms = root.find("ModelStructure")
    ms.clear()
    if fmi == "2.0":
        groups = [("Outputs", outputs, 0), ("Derivatives", ders, 0), ("InitialUnknowns", outputs + ders, 1)]
        for tag, names, which in groups:
            g = ET.SubElement(ms, tag)
            for n in sorted(names, key=ref.get):
                ET.SubElement(g, "Unknown", {"index": str(ref[n]), **_deps_attrs(deps[n][which], ref)})
    else:
        for tag, names, which in (("Output", outputs, 0), ("ContinuousStateDerivative", ders, 0),
                                  ("InitialUnknown", outputs + ders, 1), ("EventIndicator", [INDICATOR], 0)):
            for n in sorted(names, key=ref.get):
                ET.SubElement(ms, tag, {"valueReference": str(ref[n]), **_deps_attrs(deps[n][which], ref)})
    ET.indent(root, "\t")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
