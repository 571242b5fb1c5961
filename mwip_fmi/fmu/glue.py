"""Binds a :mod:`models` model to a pythonfmu ``Fmi2Slave`` (the only pythonfmu import).

Also completes pythonfmu's modelDescription: units, UnitDefinitions, min/max and a
full ModelStructure (Outputs with dependencies, InitialUnknowns), which pythonfmu
0.7 does not write.  The life-cycle functions (``initialize``, ``do_step``, state, ...) do
not depend on the FMI version; :mod:`glue3` reuses them for the FMI 3.0 slaves, so
pythonfmu is imported only inside :func:`bind`.
"""
from __future__ import annotations

import math
from enum import IntEnum
from functools import partial
from typing import Any, Callable
from xml.etree.ElementTree import Element, SubElement

from ..core.params import ParameterError
from .models import NOT_INITIALIZED, Fell, Model, StepRejected, make_model
from .units import base_units


class Fmi2Status(IntEnum):
    """FMI status codes, the same numbers and names in FMI 2.0 and 3.0: pythonfmu's and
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
    model = make_model(kind)
    for var, getter, setter in accessors(slave, model):
        kwargs = dict(causality=getattr(Fmi2Causality, var.causality), description=var.description,
                      variability=getattr(Fmi2Variability, var.variability), getter=getter, setter=setter)
        slave.register_variable(types[var.kind](var.name, **kwargs), nested=False)
    return model


def accessors(slave: Any, model: Model):
    """(variable, getter, setter or None) for every variable of ``model``, in order."""
    computed = getattr(model, "outputs", ())  # a controller's tau and diagnostic, computed on read
    for var in model.vars:
        getter = _getter(model, var.name, var.name in computed)
        setter = None if var.causality == "output" else _setter(slave, model, var.name, var.causality)
        yield var, getter, setter


def _getter(model: Model, name: str, computed: bool):
    if computed:
        i = model.outputs.index(name)
        return lambda: model.evaluate()[i]

    def plain() -> Any:
        return model.values[name]
    plain.plain = True  # type: ignore[attr-defined]
    return plain


def _setter(slave: Any, model: Model, name: str, causality: str):
    tunable = name in model.tunable

    def set_value(value: Any) -> None:
        if tunable and not model.invalid:
            # a controller's gain: checked as at initialization, then used from the next step on
            old = model.values[name]
            why = model.tune(name, value)
            if why:
                # %.17g as the standalone FMUs print it (mw_instance.h), so that the message is theirs
                slave.log(f"{slave.instance_name}: parameter {name} = {_g17(value)} refused ({why}); "
                          f"it stays {_g17(old)}", Fmi2Status.error)
                model.refused += 1
            return
        if causality == "parameter" and not model.invalid:
            # fixed parameters shape the core objects built at initialisation: a later change
            # would be silently ignored, so it is refused with a message instead
            slave.log(f"{slave.instance_name}: parameter {name} is fixed after initialization; "
                      f"{value!r} ignored (it stays {model.values[name]!r})", Fmi2Status.error)
            model.ignored += 1
            return
        model.values[name] = value
        model.stale = True
    return set_value


def _g17(x: Any) -> str:
    """C's %.17g of a number (a boolean or integer parameter is a double in the standalone FMUs)."""
    try:
        return "%.17g" % float(x)
    except (TypeError, ValueError):
        return repr(x)


def value_io(slave: Any, model: Model, kind: str) -> tuple[Callable[[Any], list[Any]], Callable[[Any, Any], None]]:
    """fmi2Get<kind> / fmi2Set<kind> for ``slave`` (kind: Real, Integer or Boolean; for an FMI 3.0
    slave Float64, Int32 or Boolean): one look-up and one call per value reference (pythonfmu's
    and pythonfmu3's own do a type check and a wrapper call per value at every call; the variables
    here are scalars).  A plain value is read straight from the model's dict, which the model filled
    itself; a Real is passed on as it is (the runtime converts it to a double)."""
    cast = {"Real": None, "Float64": None, "Integer": int, "Int32": int, "Boolean": bool}[kind]
    get: dict[int, Callable[[], Any]] = {}
    put: dict[int, Callable[[Any], None]] = {}
    for vr, var in slave.vars.items():
        if type(var).__name__ == kind:  # pythonfmu's Real, Integer, Boolean; pythonfmu3's Float64, Int32
            get[vr] = (partial(model.values.__getitem__, var.name)
                       if getattr(var.getter, "plain", False) else var.getter)
            if var.setter is not None:
                put[vr] = var.setter

    def wrong(vr: Any) -> Exception:
        """pythonfmu's errors: KeyError for an unknown reference, TypeError for another type."""
        if vr not in slave.vars:
            return KeyError(vr)
        return TypeError(f"Variable with valueReference={vr} is not of type {kind}!")

    def get_values(vrs: Any) -> list[Any]:
        if model.invalid == NOT_INITIALIZED and model.stale:
            preview(slave, model)
        try:
            if cast is None:
                return [get[vr]() for vr in vrs]
            return [cast(get[vr]()) for vr in vrs]
        except KeyError as e:
            raise wrong(e.args[0]) from None

    def set_values(vrs: Any, values: Any) -> None:
        for vr, value in zip(vrs, values):
            if vr not in put:
                raise wrong(vr)
            put[vr](value)
    return get_values, set_values


def preview(slave: Any, model: Model) -> None:
    """Before exitInitializationMode: the outputs from the values set so far (``Model.preview``);
    a warning in the log when the parameters do not allow them."""
    why = model.preview(getattr(slave, "_start_time", 0.0))
    if why:
        slave.log(f"{slave.instance_name}: the outputs cannot be computed in Initialization Mode ({why}); "
                  "they keep their start values", Fmi2Status.warning)


def api(slave: Any, fmi2_name: str) -> str:
    """An FMI function's name as the slave's host knows it: ``fmi2SetFMUstate`` for an FMI 2.0
    slave, ``fmi3SetFMUState`` for an FMI 3.0 one (``fmi_api`` of the slave bases)."""
    if getattr(slave, "fmi_api", "fmi2") != "fmi3":
        return fmi2_name
    return {"fmi2SetFMUstate": "fmi3SetFMUState"}.get(fmi2_name, fmi2_name.replace("fmi2", "fmi3", 1))


# pythonfmu 0.7 turns every Python exception into fmi2Fatal, after which no FMI call is
# safe (fmi2FreeInstance then crashes the host).  So nothing here lets an exception
# escape: failures are logged with their FMI status and refused steps return False
# (fmi2Discard); an instance that failed to initialise refuses every step.


def initialize(slave: Any, model: Model, start_time: float) -> Fmi2Status | None:
    """exitInitializationMode: validate parameters and build the core objects; Fmi2Status.error
    (after logging why) when that fails."""
    try:
        model.initialize(start_time)
        model.invalid = ""
    except ParameterError as e:
        model.invalid = f"initialization failed: invalid parameter: {e}"
    except Exception as e:  # noqa: BLE001 - see the note above
        model.invalid = f"initialization failed: {type(e).__name__}: {e}"
    if model.invalid:
        slave.log(f"{slave.instance_name}: {model.invalid}", Fmi2Status.error)
        return Fmi2Status.error
    return None


def do_step(slave: Any, model: Model, t: float, h: float) -> bool:
    """doStep: True on success; on a rejected step, log why and return False (fmi2Discard).

    The step in which the body fell (:class:`Fell`) also returns False, with ``slave.stop_at``
    set to the time its outputs describe: the native runtime then reports fmi2Discard with
    lastSuccessfulTime = stop_at (FMI 2.0) or fmi3OK with terminateSimulation (FMI 3.0); a
    runtime that does not look (pythonfmu's, pythonfmu3's) reports fmi2Discard / fmi3Discard.
    """
    if model.invalid:
        slave.stop_at = None
        slave.log(f"{slave.instance_name}: step refused, {model.invalid}", Fmi2Status.discard)
        return False
    try:
        note = model.step(t, h)
    except Fell as e:
        slave.stop_at = model.time
        # in FMI 3.0 the step returns fmi3OK: its message is not a Discard
        status = Fmi2Status.warning if getattr(slave, "fmi_api", "fmi2") == "fmi3" else Fmi2Status.discard
        slave.log(f"{slave.instance_name} at t = {t:.9g} s: {e}", status)
        return False
    except StepRejected as e:
        slave.stop_at = None
        slave.log(f"{slave.instance_name} at t = {t:.9g} s: {e}", Fmi2Status.discard)
        return False
    except Exception as e:  # noqa: BLE001 - see the note above
        slave.stop_at = None
        model.invalid = f"internal error at t = {t:.9g} s: {type(e).__name__}: {e}"
        slave.log(f"{slave.instance_name}: {model.invalid}", Fmi2Status.error)
        return False
    if note:  # a fall with fall_action = hold: the step is taken, the host is told
        slave.log(f"{slave.instance_name} at t = {t:.9g} s: {note}", Fmi2Status.warning)
    return True


def get_state(slave: Any, model: Model) -> dict[str, Any]:
    """fmi2GetFMUstate, in any state: before initialization only the values and time exist."""
    if model.invalid == NOT_INITIALIZED:
        return {"kind": model.kind, "values": dict(model.values), "time": model.time, "invalid": model.invalid}
    return {"kind": model.kind, "model": model.get_state(), "invalid": model.invalid}


def set_state(slave: Any, model: Model, state: Any) -> Fmi2Status | None:
    """fmi2SetFMUstate.  A state that does not fit this FMU is ignored with an error in the log:
    the instance keeps its own state and stays usable.  Returns the status for a runtime that
    passes it on (the native one; pythonfmu's ignores it): fmi2Error for bytes that were not a
    state (see ``_fmu_state_from_bytes`` in the slaves' base), fmi2Warning for a well-formed
    state this FMU cannot use (another FMU type)."""
    corrupt = state.get("__unusable__") if isinstance(state, dict) else "it is not a dictionary"
    why = corrupt
    if why is None and state.get("kind", model.kind) != model.kind:
        why = f"it is a state of a {state['kind']!r} FMU, not of this {model.kind!r} one"
    if why is None:
        before = get_state(slave, model)
        try:
            _restore(model, state)
            return None
        except Exception as e:  # noqa: BLE001 - see the note above
            why = f"{type(e).__name__}: {e}"
            _restore(model, before)
    slave.log(f"{slave.instance_name}: {api(slave, 'fmi2SetFMUstate')} ignored a state it cannot use ({why}); "
              "the instance keeps its current state", Fmi2Status.error)
    return Fmi2Status.error if corrupt else Fmi2Status.warning


def _restore(model: Model, state: dict[str, Any]) -> None:
    if "model" in state:
        model.set_state(state["model"])
    else:  # a state taken before initialization
        model.values.update(state["values"])
        model.time = float(state["time"])
        model.stale = True  # Initialization Mode outputs follow the restored values
    model.invalid = state["invalid"]


def terminate(slave: Any, model: Model) -> None:
    """fmi2Terminate: every later step is refused (fmi2Discard with this message)."""
    model.invalid = f"the instance was terminated ({api(slave, 'fmi2Terminate')})"


def set_values(slave: Any, model: Model, set_many: Any, vrs: Any, values: Any) -> Fmi2Status | None:
    """fmi2Set*: fmi2Warning when a value was ignored (and logged), for a runtime that passes a
    status on; anything that would raise is logged as an error instead."""
    n, refused = model.ignored, model.refused
    try:
        set_many(vrs, values)
    except Exception as e:  # noqa: BLE001 - see the note above
        slave.log(f"{slave.instance_name}: {api(slave, 'fmi2Set*')} refused: {type(e).__name__}: {e}",
                  Fmi2Status.error)
        return Fmi2Status.error
    if model.refused != refused:  # a tunable value refused (its message is logged)
        return Fmi2Status.error
    return Fmi2Status.warning if model.ignored != n else None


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
            if var.unit:  # "1" too: a dimensionless gain says so (UnitDefinition with no exponent)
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
    held = getattr(model, "held_outputs", ())
    if held:  # read by mwip_fmi.cosim.component.FmuComponent._held_outputs
        annotations = Element("VendorAnnotations")
        SubElement(SubElement(annotations, "Tool", name="mwip-fmi"), "HeldOutputs", names=" ".join(held))
        root.insert(list(root).index(variables), annotations)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v for v in model.vars if v.causality == "output"]
    out_el = SubElement(structure, "Outputs")
    init_el = SubElement(structure, "InitialUnknowns")
    for v in outputs:
        SubElement(out_el, "Unknown", index=str(index[v.name]), **dependencies(v.depends_on, index))
        SubElement(init_el, "Unknown", index=str(index[v.name]), **dependencies(v.initial_depends_on, index))
    return root


def dependencies(names: tuple[str, ...], ref: dict[str, Any]) -> dict[str, str]:
    """The ``dependencies`` (and ``dependenciesKind``) attributes of a ModelStructure unknown that
    depends on the knowns ``names``; ``ref`` gives each known's index (FMI 2.0) or value reference
    (FMI 3.0).  Always written, empty too: without it FMI reads "depends on every known"."""
    attrs = {"dependencies": " ".join(str(ref[n]) for n in names)}
    if names:  # no particular structure (the laws are nonlinear); the same count as dependencies
        attrs["dependenciesKind"] = " ".join("dependent" for _ in names)
    return attrs
