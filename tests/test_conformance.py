"""The one conformance matrix (issue 29.1): every FMU family x FMI version x property.

A guarantee of the project holds for every FMU family (pythonfmu, standalone, loop) and FMI
version, so each property below is written once and run on every cell of
``FAMILIES x FMIS x PROPERTIES``: the test ids are ``<family>-<fmi>-<property>``.  A new family,
FMI version or property adds its cells by itself; a cell cannot be left out, only listed in
:data:`EXEMPTIONS` with the reason:

* ``"fails"``: a known shortfall.  The cell is run all the same and must fail (a strict
  expected failure); the day it passes, the test fails and says to drop the exemption.
* ``"n/a"``: the property does not exist for that cell (a tool that reads no FMI 3.0); not run.

An exemption may name one kind (``(family, fmi, property, kind)``): the other kinds of the cell
must pass.  ``test_every_cell_is_run_or_exempted`` checks the table and prints the matrix.
The pythonfmu family is the reference where two families are compared (messages, values).
The ``me`` family is the Model Exchange plant (``MwipPlantME.fmu``), driven by the test host
``tests/me_host.py`` (RK4 over the FMU's derivatives, its time and state events) where a property
steps a component, and by the foreign hosts in their Model Exchange mode.
"""
from __future__ import annotations

import ctypes
import math
import re
import subprocess
import sys
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from helpers import ensure_built
from me_host import MeComponent
from test_chost import _bare_env
from test_init_mode import Slave
from test_runtime import _host_tool

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.fmu.build import DEFAULT_OUT, FMI_VERSIONS, fmu_path
from mwip_fmi.fmu.interface import PLANT, model_name, variables
from mwip_fmi.fmu.loop import loop_dir, loop_name
from mwip_fmi.fmu.standalone import standalone_dir
from mwip_fmi.fmu.standalone.me import ME_MODEL

FAMILIES = ("pythonfmu", "standalone", "loop", "me")
FMIS = FMI_VERSIONS
H = 1e-3
FALLING = {"noise_on": False, "th_b0": 1.5}
"""Plant start values of a fall within a second (tau = 0)."""
FALL_STOP = 5.0
"""Long enough for every fall scenario (the loop FMU of SMC2 falls at 3.894 s with the paper's
noise when it exposes no th_b0)."""
CLEAN_STOP = 0.5
"""A clean run (no fall: the plant alone with tau = 0 falls at 0.887 s)."""
NO_PYTHON = {"PATH": "/nonexistent"}
FMPY = (sys.executable, "-m", "fmpy")
"""The `fmpy` command of this Python."""

# --- the FMUs of each family ----------------------------------------------------------------------
def kinds(family: str) -> list[str]:
    """The FMU kinds a family has: the plant and every controller, a loop per controller, or (Model
    Exchange) the plant."""
    if family == "me":
        return [PLANT]
    return list(REGISTRY.kinds()) if family == "loop" else [PLANT, *REGISTRY.kinds()]


def fmu(family: str, kind: str, fmi: str) -> Path:
    if family == "pythonfmu":
        return fmu_path(kind, fmi=fmi)
    if family == "standalone":
        return standalone_dir(DEFAULT_OUT, fmi) / f"{model_name(kind)}.fmu"
    if family == "loop":
        return loop_dir(DEFAULT_OUT, fmi) / f"{loop_name(kind)}.fmu"
    if family == "me":
        return standalone_dir(DEFAULT_OUT, fmi) / f"{ME_MODEL}.fmu"
    raise ValueError(f"no FMU family {family!r}")


def new_component(family: str, name: str, path: Path) -> FmuComponent:
    """An instance of the FMU ``path`` of ``family``: a co-simulation one, or the test host's Model Exchange one."""
    return (MeComponent if family == "me" else FmuComponent)(name, path)


def falling(family: str) -> str:
    """The kind of the family that carries the plant and falls: the plant, or SMC2's loop."""
    return "smc2" if family == "loop" else PLANT


def fall_sets(family: str, fmi: str) -> dict:
    """The start values of the fall scenario as the falling FMU names them: :data:`FALLING` if it
    has them all (a loop FMU may not), else none (the paper's disturbances: SMC2 falls at 3.894 s)."""
    c = new_component(family, "x", fmu(family, falling(family), fmi))
    names = {k: name_in(c, k) for k in FALLING}
    c.free()
    return {names[k]: v for k, v in FALLING.items()} if all(names.values()) else {}


def host_env(family: str) -> dict[str, str]:
    """The environment a foreign host runs the family in: nothing at all for the standalone FMUs."""
    return NO_PYTHON if family in ("standalone", "me") else _bare_env()


def interface(family: str) -> str:
    """The interface type a foreign host is told to use (fmusim --interface-type, fmuCheck -k)."""
    return "me" if family == "me" else "cs"


def name_in(c: FmuComponent | Slave, name: str) -> str | None:
    """``name``, or the loop FMU's ``plant.<name>``, as the FMU has it (None: it has neither)."""
    for n in (name, f"plant.{name}"):
        if n in c.vars:
            return n
    return None


def component(family: str, kind: str, fmi: str, sets: dict | None = None, name: str = "plant") -> FmuComponent:
    """An initialized component, with those of ``sets`` the FMU has."""
    c = new_component(family, name, fmu(family, kind, fmi))
    for k, v in (sets or {}).items():
        if name_in(c, k):
            c.set(name_in(c, k), v)
    c.initialize()
    return c


# --- the matrix --------------------------------------------------------------------------------
PROPERTIES: dict[str, str] = {}
"""property -> what it asserts (filled by :func:`prop`, in the order of this module)."""
CHECKS = {}


def prop(text: str):
    def register(fn):
        PROPERTIES[fn.__name__] = text
        CHECKS[fn.__name__] = fn
        return fn
    return register


EXEMPTIONS: dict[tuple, tuple[str, str]] = {
    **{("pythonfmu", f, "compiles_from_sources"): ("n/a", "the model is Python: no C sources to compile")
       for f in FMIS},
    **{(fam, "3.0", "compliance_checker"): ("n/a", "the FMU Compliance Checker reads FMI 1.0 and 2.0 only; "
                                             "FMI 3.0 is the clean_log and fmusim rows")
       for fam in FAMILIES},
}
"""(family, fmi, property[, kind]) -> ("fails" | "n/a", why)."""


def _exemption(family: str, fmi: str, name: str, kind: str | None = None):
    return EXEMPTIONS.get((family, fmi, name, kind) if kind else (family, fmi, name))


@contextmanager
def for_kind(family: str, fmi: str, name: str, kind: str):
    """One kind of a cell: it must pass, or fail if the cell's kind is exempted as failing."""
    ex = _exemption(family, fmi, name, kind)
    if ex is None:
        yield
        return
    try:
        yield
    except (AssertionError, Exception):  # noqa: BLE001 - any failure is the known shortfall
        return
    raise AssertionError(f"{family} FMI {fmi} {name} passes for {kind}: drop its exemption ({ex[1]})")


def each_kind(family: str, fmi: str, name: str, kinds_: list[str] | None = None):
    """The kinds of a cell, each run inside :func:`for_kind`."""
    for kind in kinds_ or kinds(family):
        yield kind, for_kind(family, fmi, name, kind)


# --- the properties ----------------------------------------------------------------------------
class Stepper:
    """Raw doStep of either FMI version (fmpy's checks bypassed) and the status a host reads."""

    def __init__(self, c: FmuComponent) -> None:
        self.c, self.comp = c, c.fmu.component
        self.fmi3 = c.api.fmi3

    def step(self, t: float) -> tuple[int, bool, float]:
        """(status, terminate, last successful time) of doStep(t, H)."""
        dll, comp = self.c.fmu.dll, self.comp
        if self.fmi3:
            flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
            status = dll.fmi3DoStep(comp, ctypes.c_double(t), ctypes.c_double(H), ctypes.c_bool(True),
                                    *(ctypes.byref(x) for x in flags))
            return status, flags[1].value, flags[3].value
        dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        status = dll.fmi2DoStep(comp, t, H, 1)
        term, last = ctypes.c_int(), ctypes.c_double()
        if status == 2:  # fmi2GetXStatus is for a step that did not complete
            assert dll.fmi2GetBooleanStatus(ctypes.c_void_p(comp), 3, ctypes.byref(term)) == 0  # fmi2Terminated
            assert dll.fmi2GetRealStatus(ctypes.c_void_p(comp), 2, ctypes.byref(last)) == 0  # LastSuccessfulTime
        return status, bool(term.value), last.value


def _state(c: FmuComponent) -> tuple:
    names = [name_in(c, n) for n in ("th_w", "th_b", "dth_w", "dth_b", "fallen")]
    return tuple(c.getter(names)())


def until_fall(c: FmuComponent) -> tuple[int, float, int, bool, float]:
    """Step until a step is not a plain OK: (k, t, status, terminate, last successful time).  For
    the Model Exchange plant: the status of its event update (0: OK) and the time of the event."""
    if isinstance(c, MeComponent):
        for k in range(int(round(FALL_STOP / H))):
            ok, _ = c.do_step(k * H, H)
            if not ok or _state(c)[-1]:
                return k, k * H, 0 if c.terminated else 2, c.terminated, c.time
        raise AssertionError("the body did not fall")
    s = Stepper(c)
    for k in range(int(round(FALL_STOP / H))):
        t = k * H
        status, term, last = s.step(t)
        if status != 0 or term or _state(c)[-1]:
            return k, t, status, term, last
    raise AssertionError("the body did not fall")


@prop("FMI 3.0: the fall step is fmi3OK with terminateSimulation; FMI 2.0: fmi2Discard with fmi2Terminated; "
      "lastSuccessfulTime = t + h, the time of the outputs; a step after it is refused, nothing changes")
def fall(family, fmi, tmp_path):
    kind = falling(family)
    with for_kind(family, fmi, "fall", kind):
        c = component(family, kind, fmi, fall_sets(family, fmi))
        k, t, status, term, last = until_fall(c)
        fell = _state(c)
        assert fell[-1] == 1 and abs(fell[1]) >= math.pi / 2 and k > 10, fell
        if family == "me":  # the state event inside the step: the event update is OK with terminateSimulation
            assert term and t < last <= t + H and status == 0, (term, last, t)
            ok, msg = c.do_step(last, H)
            assert not ok and "no further steps" in msg, msg  # refused, the time stays
        else:
            assert term and last == t + H, (term, last, t)
            assert status == (0 if fmi == "3.0" else 2), status  # fmi3OK / fmi2Discard
            again = Stepper(c).step(t + H)
            assert again[0] == 2 and again[1], again  # refused, still terminated
        assert _state(c) == fell
        c.free()


def _known_to_change(s: Slave) -> tuple[str, float] | None:
    """A start value to change in Initialization Mode (the plant's th_b0, a controller's th_b)."""
    for n, value in (("th_b0", 0.1), ("th_b", 0.05)):
        name = name_in(s, n)
        if name and s.vars[name].causality in ("parameter", "input"):
            return name, value
    return None


class MeSlave(Slave):
    """test_init_mode's Slave, instantiated for Model Exchange."""

    def __init__(self, kind: str, fmi: str, tmp_path, path: Path) -> None:
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model

        self.md = read_model_description(str(path))
        self.fmi3 = fmi == "3.0"
        self.fmu = (FMU3Model if self.fmi3 else FMU2Model)(
            guid=self.md.guid, unzipDirectory=extract(str(path), str(tmp_path / f"{kind}{fmi}")),
            modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=kind)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu.instantiate()
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=0.0)


@prop("outputs in Initialization Mode equal those after it, also after a value set in it; "
      "the pythonfmu FMU's values bit for bit")
def init_mode_outputs(family, fmi, tmp_path):
    for kind, case in each_kind(family, fmi, "init_mode_outputs"):
        with case:
            ours = (MeSlave if family == "me" else Slave)(kind, fmi, tmp_path / family / kind, fmu(family, kind, fmi))
            ref = None if family == "loop" else Slave(kind, fmi, tmp_path / "ref" / kind, fmu("pythonfmu", kind, fmi))
            both = [s for s in (ours, ref) if s]
            for s in both:
                s.enter()
            first = ours.outputs()
            assert all(math.isfinite(float(v)) for v in first.values()), first
            if ref:
                assert first == ref.outputs()
            change = _known_to_change(ours)
            if change:
                for s in both:
                    s.set(*change)
                assert ours.outputs() != first, change
                first = ours.outputs()
                if ref:
                    assert first == ref.outputs()
            for s in both:
                s.fmu.exitInitializationMode()
            assert ours.outputs() == first
            if ref:
                assert ref.outputs() == first
            for s in both:
                s.close()


@prop("every output and InitialUnknown (Model Exchange: and derivative) lists its dependencies "
      "(dependenciesKind 'dependent'), those of the interface tables; the plant's outputs depend on no "
      "torque (Model Exchange: on no motor torque, tau1 on tau_ext)")
def dependencies(family, fmi, tmp_path):
    from mwip_fmi.fmu.standalone.me import dependencies as me_dependencies

    for kind, case in each_kind(family, fmi, "dependencies"):
        with case:
            md = read_model_description(str(fmu(family, kind, fmi)))
            knowns = {v.name for v in md.modelVariables if v.causality in ("parameter", "input")}
            # Model Exchange: in Continuous-Time and Event Mode the knowns are the inputs and the states
            states = {d.variable.derivative.name for d in md.derivatives}
            running = {v.name for v in md.modelVariables if v.causality == "input"} | states
            specs = None if family == "loop" else {v.name: v for v in variables(kind)}
            me = me_dependencies() if family == "me" else None
            assert (len(states) == 4) == (family == "me"), states
            for group in (md.outputs, md.initialUnknowns, md.derivatives):
                assert group or group is md.derivatives
                for u in group:
                    assert u.dependencies is not None, u.variable.name
                    assert (u.dependenciesKind or []) == ["dependent"] * len(u.dependencies), u.variable.name
                    names = {d.name for d in u.dependencies}
                    assert names <= (knowns if group is md.initialUnknowns or me is None else running), u.variable.name
                    if me is not None:
                        assert names == set(me[u.variable.name][group is md.initialUnknowns]), u.variable.name
                    elif specs is not None:
                        spec = specs[u.variable.name]
                        expected = spec.depends_on if group is md.outputs else spec.initial_depends_on
                        assert names == set(expected), u.variable.name
                    if kind == PLANT and group is md.outputs:
                        assert not names & ({"tau"} if me else {"tau", "tau_ext"}), u.variable.name


def fall_log(family: str, fmi: str) -> list[tuple[str, str]]:
    """What the falling FMU of ``family`` logs (status, message) from its fall step on, instance 'plant'."""
    c = component(family, falling(family), fmi, fall_sets(family, fmi))
    n = len(c.log)
    until_fall(c)
    log = [(s, m) for s, m in c.log[n:] if s != "OK"]
    c.free()
    return log


def closed_loop_fall_log(fmi: str, sets: dict) -> list[tuple[str, str]]:
    """The pythonfmu plant's log at the fall of plant + SMC2 (Gauss-Seidel), for a loop FMU's message."""
    from mwip_fmi.core.signals import MEASURED_NAMES, STATE_NAMES

    plant = component("pythonfmu", PLANT, fmi, sets)
    ctrl = component("pythonfmu", "smc2", fmi, name="controller")
    y, feed = plant.getter(list(MEASURED_NAMES)), ctrl.setter(list(STATE_NAMES))
    tau, apply = ctrl.getter(["tau"]), plant.setter(["tau"])
    s = Stepper(plant)
    for k in range(int(round(FALL_STOP / H))):
        feed(y())
        apply(tau())
        n = len(plant.log)
        status, term, _ = s.step(k * H)
        if status != 0 or term:
            break
        ctrl.do_step(k * H, H)
    log = [(st, m) for st, m in plant.log[n:] if st != "OK"]
    plant.free(), ctrl.free()
    return log


@prop("the fall is logged once, with the status and the words of the pythonfmu plant, byte for byte")
def fall_message(family, fmi, tmp_path):
    with for_kind(family, fmi, "fall_message", falling(family)):
        ours = fall_log(family, fmi)
        if family == "loop":  # the same scenario: the pythonfmu plant and controller looped by hand
            ref = closed_loop_fall_log(fmi, FALLING if fall_sets(family, fmi) else {})
        else:
            ref = fall_log("pythonfmu", fmi)
        assert len(ref) == 1 and "the body fell" in ref[0][1], ref
        if family == "me":  # at the state event (not the end of a step), said by an OK event update
            number = r"\d+\.\d+|\d+"
            assert [(s, re.sub(number, "#", m)) for s, m in ours] == [("WARNING", re.sub(number, "#", ref[0][1]))]
        else:
            assert ours == ref


HOLD = {"fall_action": 1}
"""The plant's fall_action = hold (core/params.py FALL_ACTIONS)."""


@prop("fall_action = hold: the fall and every step after it are OK without terminate, the body lies still "
      "where it fell (rates 0, fallen true); the fall is said once, as a Warning, and nothing else is")
def fall_hold(family, fmi, tmp_path):
    kind = falling(family)
    with for_kind(family, fmi, "fall_hold", kind):
        c = component(family, kind, fmi, {**fall_sets(family, fmi), **HOLD})
        assert c.getter([name_in(c, "fall_action")])() == [1.0]
        n, fell_at, first = len(c.log), None, None
        for k in range(int(round(FALL_STOP / H))):
            if family == "me":
                ok, _ = c.do_step(k * H, H)
                status, term = (0 if ok else 2), c.terminated
            else:
                status, term, _ = Stepper(c).step(k * H)
            assert (status, term) == (0, False), (k, status, term, c.log[-2:])
            st = _state(c)
            if st[-1] and fell_at is None:
                fell_at, first = k, st
                assert abs(st[1]) >= math.pi / 2, st
            elif fell_at is not None:
                assert st == (first[0], first[1], 0.0, 0.0, 1.0), (k, st)  # at rest where it fell
                if k > fell_at + 20:
                    break
        assert fell_at is not None and fell_at > 10, "the body did not fall"
        said = [(s, m) for s, m in c.log[n:] if s != "OK"]
        assert len(said) == 1 and said[0][0] == "WARNING" and "lies still" in said[0][1], said
        c.free()


def _bad_parameter(c: FmuComponent) -> str | None:
    """A Real parameter with a lower bound of 0 (a mass, a gain) that the FMU has as a parameter."""
    for v in c.md.modelVariables:
        if v.causality == "parameter" and v.type in ("Real", "Float64") and v.min is not None and float(v.min) == 0:
            return v.name
    return None


def refused_parameter(family: str, kind: str, fmi: str, name: str | None = None) -> tuple[str, list]:
    """A negative value of a parameter whose minimum is 0 (``name``, or the FMU's first): (its
    name, the FMU's non-OK log), the instance named 'fmu' in every family."""
    c = new_component(family, "fmu", fmu(family, kind, fmi))
    name = name or _bad_parameter(c)
    assert name is not None, f"{family} {kind}: no parameter with a lower bound"
    n = len(c.log)
    try:
        c.set(name, -1.0)
        c.initialize()
    except Exception:  # noqa: BLE001 - refused at the set or at initialization: the log says
        pass
    log = [(s, m) for s, m in c.log[n:] if s != "OK"]
    c.free()
    return name, log


@prop("an out-of-range parameter is refused with the pythonfmu FMU's message, byte for byte")
def refused_parameter_message(family, fmi, tmp_path):
    plant_names = {v.name for v in variables(PLANT)}
    for kind, case in each_kind(family, fmi, "refused_parameter_message"):
        with case:
            name, ours = refused_parameter(family, kind, fmi)
            bare = name.split(".", 1)[-1]  # a loop FMU's plant.<name> / controller.<name>
            owner = PLANT if family == "loop" and bare in plant_names and not name.startswith("controller.") \
                else kind
            _, ref = refused_parameter("pythonfmu", owner, fmi, bare)
            assert ref and all(s == "ERROR" for s, _ in ref) and bare in ref[-1][1], ref
            # a loop FMU names the parameter as it calls it (plant.m_w: its controller has an m_w too)
            ref = [(s, m.replace(f"parameter {bare} ", f"parameter {name} ")) for s, m in ref]
            assert ours == ref


@prop("NaN and inf in every input and an out-of-range parameter are refused (Discard or Error) with a "
      "message naming them; the instance goes on")
def bad_values_refused(family, fmi, tmp_path):
    for kind, case in each_kind(family, fmi, "bad_values_refused"):
        with case:
            inputs = [v.name for v in read_model_description(str(fmu(family, kind, fmi))).modelVariables
                      if v.causality == "input" and v.type in ("Real", "Float64")]
            assert inputs
            for name in inputs:
                for bad in (math.nan, math.inf, -math.inf):
                    c = component(family, kind, fmi)
                    n = len(c.log)
                    refused = False
                    try:
                        c.setter([name])([bad])
                        ok, _ = c.do_step(0.0, H)
                        refused = not ok
                    except Exception:  # noqa: BLE001 - an Error at the set is a refusal too
                        refused = True
                    msgs = [m for s, m in c.log[n:] if s in ("DISCARD", "ERROR", "WARNING")]
                    assert refused and any(name in m for m in msgs), (kind, name, bad, c.log[n:])
                    c.free()
            md = read_model_description(str(fmu(family, kind, fmi)))
            if any(v.causality == "parameter" for v in md.modelVariables):  # (the fixed-design LQR has none)
                pname, log = refused_parameter(family, kind, fmi)
                assert any(s == "ERROR" and pname in m for s, m in log), (kind, pname, log)


def _drive(c: FmuComponent) -> list:
    """A fixed input for the run (the plant a torque, a controller a tilt)."""
    name = name_in(c, "tau") if "tau" in c.inputs or "plant.tau" in c.inputs else None
    inputs = [n for n in c.inputs if c._kind(n) == "Real"]
    if name:
        c.setter([name])([3.0])
    elif "th_b" in inputs:
        c.setter(["th_b"])([0.05])
    return [n for n in c.outputs if c._kind(n) == "Real"]


@prop("FMU state get/set and serialize/deserialize resume bit for bit (the noise stream too); a corrupt, "
      "truncated or another FMU's state is refused and the instance keeps its own")
def state_round_trip(family, fmi, tmp_path):
    other = {k: kinds(family)[(i + 1) % len(kinds(family))] for i, k in enumerate(kinds(family))}
    for kind, case in each_kind(family, fmi, "state_round_trip"):
        with case:
            c = component(family, kind, fmi, {"seed": 5})
            outs = _drive(c)
            read = c.getter(outs)

            def run(k0: int, n: int) -> list:
                rows = []
                for k in range(k0, k0 + n):
                    assert c.do_step(k * H, H)[0], c.log[-3:]
                    rows.append(list(read()))
                return rows

            run(0, 100)
            state = c.get_state()
            blob = c.serialize(state)
            first = run(100, 100)
            c.set_state(state)
            assert run(100, 100) == first
            c.set_state(c.deserialize(blob))
            assert run(100, 1) == first[:1]
            # another FMU's state (the Model Exchange family has one FMU: its co-simulation twin's)
            foreign = component(family, other[kind], fmi) if other[kind] != kind else component("standalone", kind, fmi)
            alien = foreign.serialize(foreign.get_state())
            foreign.free()
            corrupt = bytearray(blob)
            corrupt[len(corrupt) // 2] ^= 0xFF
            for bad in (alien, bytes(corrupt), bytes(blob[:-1])):
                n = len(c.log)
                try:  # refused: fmi2Error / fmi3Error (fmpy raises) or ignored with a Warning that says why
                    c.set_state(c.deserialize(bad))
                except Exception:  # noqa: BLE001
                    pass
                assert [s for s, _ in c.log[n:]] in (["ERROR"], ["WARNING"]), (bad[:20], c.log[n:])
            assert run(101, 1) == first[1:2]  # still where it was
            c.free()


def _csv(path: Path) -> dict[str, np.ndarray]:
    lines = path.read_text().splitlines()
    head = [h.strip().strip('"') for h in lines[0].split(",")]
    rows = [[float({"true": 1, "false": 0}.get(x.strip().lower(), x)) for x in line.split(",")]
            for line in lines[1:] if line.strip()]
    data = np.array(rows)
    return {h: data[:, i] for i, h in enumerate(head)}


def _starts(family: str, fmi: str, style: str) -> list[str]:
    pairs = [(k, str(v).lower()) for k, v in fall_sets(family, fmi).items()]
    if style == "fmusim":
        return [a for k, v in pairs for a in ("--start-value", k, v)]
    return ["--start-values", *(a for p in pairs for a in p)] if pairs else []


def _fall_rows(rows: dict[str, np.ndarray], me: bool = False) -> None:
    """One row per output time from 0 up to and including the fall, the last one fallen (Model
    Exchange: the last row at the state event, between two output times)."""
    fallen = rows.get("fallen", rows.get("plant.fallen"))
    t = rows["time"]
    assert 10 < len(t) < int(FALL_STOP / H), len(t)
    if me:  # the host may write the event's row before or after the event update (fallen false or true)
        grid = np.unique(t[t < t[-1] - 1e-12])
        np.testing.assert_allclose(grid, np.arange(len(grid)) * H, rtol=0, atol=1e-9)
        assert len(grid) * H >= t[-1] > (len(grid) - 1) * H, t[-3:]
        assert not np.any(fallen[:-1]) and abs(rows.get("th_b", rows.get("plant.th_b"))[-1]) >= math.pi / 2 - 1e-9
        return
    else:
        np.testing.assert_allclose(t, np.arange(len(t)) * H, rtol=0, atol=1e-9)
    assert fallen[-1] == 1 and not np.any(fallen[:-1])
    th_b = rows.get("th_b", rows.get("plant.th_b"))
    assert abs(th_b[-1]) >= math.pi / 2


@prop("`fmpy simulate` of the falling FMU exits 0 and writes every row up to the fall")
def fmpy_simulate(family, fmi, tmp_path):
    with for_kind(family, fmi, "fmpy_simulate", falling(family)):
        out = tmp_path / "out.csv"
        r = subprocess.run([*FMPY, "simulate", str(fmu(family, falling(family), fmi)), "--stop-time",
                            str(FALL_STOP), "--output-interval", str(H), *_starts(family, fmi, "fmpy"),
                            "--output-file", str(out)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert r.returncode == 0 and out.exists(), r.stdout[-2000:] + r.stderr[-2000:]
        _fall_rows(_csv(out), family == "me")


@prop("fmusim (Reference-FMUs) on the falling FMU exits 0 with one row per time up to the fall")
def fmusim(family, fmi, tmp_path):
    exe = _host_tool("fmusim")
    with for_kind(family, fmi, "fmusim", falling(family)):
        out = tmp_path / "out.csv"
        r = subprocess.run([str(exe), "--interface-type", interface(family), "--stop-time", str(FALL_STOP), "--output-interval",
                            str(H), *_starts(family, fmi, "fmusim"), "--output-file", str(out),
                            str(fmu(family, falling(family), fmi))], capture_output=True, text=True, timeout=600,
                           cwd=tmp_path, env=host_env(family))
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        _fall_rows(_csv(out), family == "me")


@prop("a clean run (0.5 s, no fall) of every FMU logs no Warning, Discard, Error or Fatal")
def clean_log(family, fmi, tmp_path):
    for kind, case in each_kind(family, fmi, "clean_log"):
        with case:
            c = new_component(family, "plant" if kind == PLANT else "controller", fmu(family, kind, fmi))
            c.initialize()
            _drive(c)
            for k in range(int(round(CLEAN_STOP / H))):
                assert c.do_step(k * H, H)[0], c.log[-3:]
            c.free()
            assert [e for e in c.log if e[0] != "OK"] == []


@prop("the FMU Compliance Checker (fmuCheck -k cs, 0.5 s) exits 0 with 0 Errors and 0 Warnings")
def compliance_checker(family, fmi, tmp_path):
    tool = _host_tool("fmuCheck")
    for kind, case in each_kind(family, fmi, "compliance_checker"):
        with case:
            work = tmp_path / kind
            work.mkdir()
            out, log = work / "out.csv", work / "check.log"
            r = subprocess.run([str(tool), "-k", interface(family), "-l", "3", "-h", str(H), "-s", str(CLEAN_STOP), "-o",
                                str(out), "-e", str(log), str(fmu(family, kind, fmi))], capture_output=True,
                               text=True, env=host_env(family), timeout=600, cwd=work)
            text = log.read_text()
            assert r.returncode == 0, text[-3000:]
            counts = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", text)
            # without a PATH the checker cannot `rm` its temporary folder and counts that (its own
            # housekeeping, not the FMU's)
            housekeeping = len(re.findall(r"\[ERROR\]\[JMPRT\] Error removing", text))
            assert counts and (int(counts.group(1)), int(counts.group(2))) == (0, housekeeping), text[-3000:]
            fmu_says = re.search(r"FMU reported:\s*(\d+) warning\(s\) and error\(s\)", text)
            assert fmu_says is None or int(fmu_says.group(1)) == 0, text[-3000:]
            assert not re.search(r"\[FMU\]\[(Error|Warning)\]", text), text[-3000:]


def run_rows(path: Path, fmi: str, kind: str, family: str = "standalone") -> np.ndarray:
    """1 s of an FMU alone (every output, every step), the disturbances on."""
    c = new_component(family, "plant" if kind == PLANT else "controller", path)
    if "seed" in c.vars:
        c.set("seed", 7)
    c.initialize()
    outs = _drive(c)
    read = c.getter(outs)
    rows = []
    for k in range(1000):
        rows.append(list(read()))
        if not c.do_step(k * H, H)[0]:
            break
    c.free()
    return np.array(rows)


@prop("`fmpy compile` on the FMU with its binaries removed builds one whose run equals the shipped "
      "binary's bit for bit")
def compiles_from_sources(family, fmi, tmp_path):
    import shutil

    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed (fmpy compile builds with CMake; apt-get install cmake)")
    for kind, case in each_kind(family, fmi, "compiles_from_sources"):
        with case:
            shipped = fmu(family, kind, fmi)
            bare = tmp_path / f"{kind}_{fmi}" / shipped.name
            bare.parent.mkdir(parents=True)
            with zipfile.ZipFile(shipped) as zin, zipfile.ZipFile(bare, "w", zipfile.ZIP_DEFLATED) as zout:
                names = zin.namelist()
                assert any(n.startswith("sources/") for n in names), "no sources/"
                for n in names:
                    if not n.startswith("binaries/"):
                        zout.writestr(n, zin.read(n))
            r = subprocess.run([*FMPY, "compile", str(bare)], capture_output=True, text=True, timeout=600,
                               cwd=bare.parent)
            assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
            with zipfile.ZipFile(bare) as z:
                assert any(n.startswith("binaries/") and n.endswith(".so") for n in z.namelist())
            a, b = run_rows(shipped, fmi, kind, family), run_rows(bare, fmi, kind, family)
            assert a.shape == b.shape and len(a) > 100
            assert np.array_equal(a, b, equal_nan=True)


CELLS = [(f, v, p) for f in FAMILIES for v in FMIS for p in PROPERTIES]


def _mark(family: str, fmi: str, name: str):
    ex = _exemption(family, fmi, name)
    if ex is None:
        return ()
    if ex[0] == "n/a":
        return pytest.mark.skip(reason=f"n/a: {ex[1]}")
    return pytest.mark.xfail(reason=ex[1], strict=True)


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


@pytest.mark.parametrize("family, fmi, name", [pytest.param(*c, marks=_mark(*c), id="-".join(c)) for c in CELLS])
def test_cell(family, fmi, name, tmp_path):
    CHECKS[name](family, fmi, tmp_path)


def matrix() -> str:
    """The planned matrix: one row per property, one column per family and FMI version; a cell is
    run, exempted as failing (run, must fail), or n/a (not run)."""
    cols = [(f, v) for f in FAMILIES for v in FMIS]
    rows = [("property", *(f"{f} {v}" for f, v in cols))]
    for p in PROPERTIES:
        cells = []
        for f, v in cols:
            ex = _exemption(f, v, p)
            part = [k for k in kinds(f) if _exemption(f, v, p, k)]
            cells.append("n/a" if ex and ex[0] == "n/a" else "exempt: fails" if ex else
                         f"run ({', '.join(part)}: fails)" if part else "run")
        rows.append((p, *cells))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip() for r in rows)


def test_every_cell_is_run_or_exempted_with_a_reason():
    """Every exemption names a real cell (a typo would exempt nothing) with a reason, and every
    family, FMI version and property is a column or row of the matrix (printed with -s)."""
    assert set(PROPERTIES) == set(CHECKS) and len(PROPERTIES) >= 12
    for key, (what, why) in EXEMPTIONS.items():
        family, fmi, name, *kind = key
        assert (family, fmi, name) in CELLS, key
        assert not kind or kind[0] in kinds(family), key
        assert what in ("fails", "n/a") and len(why) > 20, key
    assert {c[0] for c in CELLS} == set(FAMILIES) and {c[1] for c in CELLS} == set(FMIS)
    assert len(CELLS) == len(FAMILIES) * len(FMIS) * len(PROPERTIES)
    print("\n" + matrix())
