"""What every importer sees before the first step (issue 21): outputs in Initialization Mode
and the ModelStructure's dependencies, for every FMU, FMI 2.0 and 3.0."""
import math

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from helpers import ensure_built, fmu_path

from mwip_fmi.core.controllers import REGISTRY, Measured
from mwip_fmi.core.params import NOMINAL, SPECS, InitialState, PlantParams
from mwip_fmi.core.signals import REFERENCE, STATE_NAMES
from mwip_fmi.fmu.build import slaves
from mwip_fmi.fmu.interface import variables
from mwip_fmi.fmu.models import make_model

KINDS = list(slaves())
FMIS = ("2.0", "3.0")


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


class Slave:
    """An fmpy slave of either FMI version with get/set by name (fmpy's own calls, no master)."""

    def __init__(self, kind: str, fmi: str, tmp_path, path=None):
        path = str(path or fmu_path(kind, fmi=fmi))
        self.md = read_model_description(path)
        self.fmi3 = fmi == "3.0"
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        token = self.md.instantiationToken if self.fmi3 else self.md.guid
        self.fmu = cls(guid=token, unzipDirectory=extract(path, str(tmp_path / f"{kind}{fmi}")),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=kind)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu.instantiate()
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=0.0)

    def _call(self, what: str, name: str):
        t = self.vars[name].type
        t = {"Real": "Float64", "Integer": "Int32"}.get(t, t) if self.fmi3 else t
        return getattr(self.fmu, f"{what}{t}" if self.fmi3 or t != "Real" else f"{what}Real")

    def get(self, name: str):
        return self._call("get", name)([self.vars[name].valueReference])[0]

    def set(self, name: str, value) -> None:
        self._call("set", name)([self.vars[name].valueReference], [value])

    def enter(self) -> None:
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.enterInitializationMode()

    def outputs(self) -> dict:
        return {n: self.get(n) for n, v in self.vars.items() if v.causality == "output"}

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def core_output(kind: str, y: Measured, ref: float) -> tuple[float, float]:
    """tau and the diagnostic of the core's controller ``kind`` at t = 0 with the FMU's defaults."""
    rec = REGISTRY[kind]
    nominal = PlantParams(**{n: getattr(NOMINAL, n) for n in PlantParams.names() if n != "alpha"})
    ctrl = rec.make(rec.params(), nominal)
    ctrl.start(ref)
    return tuple(ctrl.output(0.0, y, ref))


@pytest.mark.parametrize("fmi", FMIS)
@pytest.mark.parametrize("kind", KINDS)
def test_outputs_in_initialization_mode_are_the_values_after_it(kind, fmi, tmp_path):
    """FMI 2.0 section 3.2.3: every InitialUnknown can be read in Initialization Mode; before
    the fix every output read 0 there (the plant's th_b, the controllers' tau)."""
    s = Slave(kind, fmi, tmp_path)
    s.enter()
    during = s.outputs()
    s.fmu.exitInitializationMode()
    after = s.outputs()
    s.close()
    assert during == after  # the same doubles, bit for bit
    if kind == "plant":
        assert during["th_b"] == InitialState().th_b0 == SPECS["th_b0"].default
        assert during["th_b"] != 0.0
    else:
        diag = REGISTRY[kind].diagnostic.name
        y = Measured(0.0, 0.0, 0.0, 0.0)  # the inputs' start values
        tau, d = core_output(kind, y, REFERENCE_START)
        assert (during["tau"], during[diag]) == (tau, d)
        assert during["tau"] != 0.0


REFERENCE_START = next(v.start for v in variables("lqr") if v.name == REFERENCE.name)


@pytest.mark.parametrize("fmi", FMIS)
def test_initialization_mode_follows_inputs_and_parameters_set_in_it(fmi, tmp_path):
    """Values set in Initialization Mode change the outputs read after them (the LQR's tau
    from the core with the same input; the plant's th_b from th_b0)."""
    ctrl = Slave("lqr", fmi, tmp_path)
    ctrl.enter()
    before = ctrl.get("tau")
    ctrl.set("th_b", 0.05)
    ctrl.set(REFERENCE.name, 2.0)
    tau = ctrl.get("tau")
    assert tau != before
    assert tau == core_output("lqr", Measured(0.0, 0.05, 0.0, 0.0), 2.0)[0]
    ctrl.fmu.exitInitializationMode()
    assert ctrl.get("tau") == tau
    ctrl.close()
    plant = Slave("plant", fmi, tmp_path)
    plant.enter()
    assert plant.get("th_b") == SPECS["th_b0"].default
    plant.set("th_b0", 0.1)
    assert plant.get("th_b") == 0.1
    plant.fmu.exitInitializationMode()
    assert plant.get("th_b") == 0.1
    plant.close()


def test_invalid_parameter_in_initialization_mode_warns_and_keeps_start_values():
    model = make_model("plant")
    model.values["substeps"] = 0
    why = model.preview(0.0)
    assert "substeps" in why
    assert model.values["th_b"] == 0.0  # not computed: the start value stays
    assert model.preview(0.0) == ""  # said once per change of the values


def _knowns(kind: str) -> list:
    return [v for v in variables(kind) if v.causality in ("parameter", "input")]


def _other(v):
    """A valid value different from ``v``'s start value (None when there is none to try)."""
    x = v.start
    if v.kind == "Boolean":
        return not x
    if v.kind == "Integer":
        return x + 1 if v.max is None or x + 1 <= v.max else x - 1
    y = x * 1.1 + 0.01
    if v.max is not None and y >= v.max:
        y = (x + v.max) / 2 if math.isfinite(v.max) else None
    return y


@pytest.mark.parametrize("kind", KINDS)
def test_initial_dependencies_list_every_known_that_changes_an_initial_output(kind):
    """The InitialUnknowns' dependencies are complete: changing a known not listed for an output
    leaves that output's Initialization Mode value as it was (the models' own preview)."""
    base = make_model(kind)
    assert base.preview(0.0) == ""
    start = dict(base.values)
    outputs = [v for v in base.vars if v.causality == "output"]
    changed = 0
    for known in _knowns(kind):
        value = _other(known)
        if value is None:
            continue
        m = make_model(kind)
        m.values[known.name] = value
        if m.preview(0.0):  # not a valid value for it: nothing to compare
            continue
        for out in outputs:
            if m.values[out.name] != start[out.name]:
                changed += 1
                assert known.name in out.initial_depends_on, (out.name, known.name)
    assert changed > 0  # the test changed something


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "plant"])
def test_a_controllers_torque_depends_on_the_inputs_its_law_uses(kind):
    """The interface tables (which every family's ModelStructure is checked against in
    tests/test_conformance.py): tau is a direct feedthrough of the measured states the law uses
    and of the reference."""
    tau = next(v for v in variables(kind) if v.name == "tau")
    assert set(tau.depends_on) == set(n for n in STATE_NAMES if n in REGISTRY[kind].uses) | {REFERENCE.name}
