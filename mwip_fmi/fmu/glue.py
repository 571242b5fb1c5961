"""Binds a :mod:`models` model to a pythonfmu ``Fmi2Slave`` (the only pythonfmu import).

Also completes pythonfmu's modelDescription: units, UnitDefinitions, min/max and a
full ModelStructure (Outputs with dependencies, InitialUnknowns), which pythonfmu
0.7 does not write.  The life-cycle functions (``initialize``, ``do_step``, state) do
not depend on the FMI version; :mod:`glue3` reuses them for the FMI 3.0 slaves, so
pythonfmu is imported only inside :func:`bind`.
"""
from __future__ import annotations

import math
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from enum import IntEnum

from ..params import ParameterError
from .models import MODELS, Model, StepRejected
from .units import base_units

_CONTROLLER_OUTPUTS = ("tau", "s", "e")


class Status(IntEnum):
    """FMI status codes (the same numbers and names in FMI 2.0 and 3.0); pythonfmu's and
    pythonfmu3's ``log`` read only ``int(status)`` and ``status.name``."""

    ok = 0
    warning = 1
    discard = 2
    error = 3
    fatal = 4


def bind(slave: Any, kind: str) -> Model:
    """Create the model for ``kind`` and register all its variables on ``slave``."""
    from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real

    types = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
    model = MODELS[kind]()
    for var, getter, setter in accessors(slave, model):
        kwargs = dict(causality=getattr(Fmi2Causality, var.causality), description=var.description,
                      variability=getattr(Fmi2Variability, var.variability), getter=getter, setter=setter)
        slave.register_variable(types[var.kind](var.name, **kwargs), nested=False)
    return model


def accessors(slave: Any, model: Model):
    """(variable, getter, setter or None) for every variable of ``model``, in order."""
    controller = model.kind != "plant"
    for var in model.vars:
        getter = _getter(model, var.name, controller and var.name in _CONTROLLER_OUTPUTS)
        setter = None if var.causality == "output" else _setter(slave, model, var.name, var.causality)
        yield var, getter, setter


def _getter(model: Model, name: str, computed: bool):
    if computed:
        i = 0 if name == "tau" else 1
        return lambda: model.evaluate()[i]
    return lambda: model.values[name]


def _setter(slave: Any, model: Model, name: str, causality: str):
    def set_value(value: Any) -> None:
        if causality == "parameter" and not model.invalid:
            # fixed parameters shape the core objects built at initialisation: a later change
            # would be silently ignored, so it is refused with a message instead
            slave.log(f"{slave.instance_name}: parameter {name} is fixed after initialization; "
                      f"{value!r} ignored (it stays {model.values[name]!r})", Status.error)
            return
        model.values[name] = value
    return set_value


# pythonfmu 0.7 turns every Python exception into fmi2Fatal, after which no FMI call is
# safe (fmi2FreeInstance then crashes the host).  So nothing here lets an exception
# escape: failures are logged with their FMI status and refused steps return False
# (fmi2Discard); an instance that failed to initialise refuses every step.


def initialize(slave: Any, model: Model, start_time: float) -> None:
    """exitInitializationMode: validate parameters and build the core objects."""
    try:
        model.initialize(start_time)
        model.invalid = ""
    except ParameterError as e:
        model.invalid = f"initialization failed: invalid parameter: {e}"
    except Exception as e:  # noqa: BLE001 - see the note above
        model.invalid = f"initialization failed: {type(e).__name__}: {e}"
    if model.invalid:
        slave.log(f"{slave.instance_name}: {model.invalid}", Status.error)


def do_step(slave: Any, model: Model, t: float, h: float) -> bool:
    """doStep: True on success; on a rejected step, log why and return False (fmi2Discard)."""
    if model.invalid:
        slave.log(f"{slave.instance_name}: step refused, {model.invalid}", Status.discard)
        return False
    try:
        model.step(t, h)
    except StepRejected as e:
        slave.log(f"{slave.instance_name} at t = {t:.9g} s: {e}", Status.discard)
        return False
    except Exception as e:  # noqa: BLE001 - see the note above
        model.invalid = f"internal error at t = {t:.9g} s: {type(e).__name__}: {e}"
        slave.log(f"{slave.instance_name}: {model.invalid}", Status.error)
        return False
    return True


def get_state(slave: Any, model: Model) -> dict[str, Any]:
    return {"model": model.get_state(), "invalid": model.invalid}


def set_state(slave: Any, model: Model, state: dict[str, Any]) -> None:
    """Set FMU state: a state that does not fit this FMU leaves it refusing steps."""
    try:
        model.set_state(state["model"])
        model.invalid = state["invalid"]
    except Exception as e:  # noqa: BLE001 - see the note above
        model.invalid = f"setting the FMU state failed, the state does not fit this FMU: {type(e).__name__}: {e}"
        slave.log(f"{slave.instance_name}: {model.invalid}", Status.error)


def complete_model_description(root: Element, model: Model) -> Element:
    """Add units, ranges, UnitDefinitions and the full ModelStructure to pythonfmu's XML."""
    by_name = {v.name: v for v in model.vars}
    index = {}
    units: list[str] = []
    variables = root.find("ModelVariables")
    for i, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        var = by_name[sv.get("name")]
        index[var.name] = i
        if var.initial:
            sv.set("initial", var.initial)
        typed = sv[0]
        if var.kind == "Real":
            if var.unit and var.unit != "1":
                typed.set("unit", var.unit)
                if var.unit not in units:
                    units.append(var.unit)
            for attr in ("min", "max"):
                value = getattr(var, attr)
                if value is not None and math.isfinite(value):
                    typed.set(attr, repr(float(value)))
        elif var.kind == "Integer":
            for attr in ("min", "max"):
                value = getattr(var, attr)
                if value is not None:
                    typed.set(attr, str(int(value)))
    unit_defs = Element("UnitDefinitions")
    for u in units:
        SubElement(SubElement(unit_defs, "Unit", name=u), "BaseUnit",
                   {k: str(e) for k, e in base_units(u).items()})
    root.insert(list(root).index(root.find("CoSimulation")) + 1, unit_defs)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v for v in model.vars if v.causality == "output"]
    out_el = SubElement(structure, "Outputs")
    init_el = SubElement(structure, "InitialUnknowns")
    for v in outputs:
        deps = " ".join(str(index[d]) for d in v.depends_on)
        SubElement(out_el, "Unknown", index=str(index[v.name]), dependencies=deps)
        SubElement(init_el, "Unknown", index=str(index[v.name]))
    return root
