"""The four FMUs: standards-clean, self-contained, equal to the core, robust to bad input."""
import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from helpers import ensure_built, fmu_path, max_abs_diff

from mwip_fmi.core.controllers import REGISTRY, SMC2
from mwip_fmi.core.params import ACTUAL, SPECS, DisturbanceParams
from mwip_fmi.core.plant import Plant
from mwip_fmi.core.signals import MEASURED_NAMES, STATE_NAMES
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.fmu.build import bundled_core, core_id, slaves
from mwip_fmi.fmu.interface import variables
from mwip_fmi.studies.reference import simulate

KINDS = list(slaves())


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


@pytest.mark.parametrize("kind", KINDS)
def test_fmu_validates_with_zero_problems(kind):
    assert validate_fmu(str(fmu_path(kind))) == []


@pytest.mark.parametrize("kind", KINDS)
def test_model_description_is_complete(kind):
    md = read_model_description(str(fmu_path(kind)))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert float(md.defaultExperiment.stopTime) == 20.0 and float(md.defaultExperiment.stepSize) == 1e-3
    units = {u.name for u in md.unitDefinitions}
    specs = {v.name: v for v in variables(kind)}
    for v in md.modelVariables:
        assert v.description, v.name
        spec = specs[v.name]
        if v.type == "Real":  # every Real has its unit, a dimensionless gain "1" (issue 16.7)
            assert v.unit == spec.unit and v.unit in units, v.name
        if v.causality == "parameter" and v.name in SPECS and SPECS[v.name].low is not None \
                and SPECS[v.name].kind != "Boolean":
            assert v.min is not None, v.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert {u.variable.name for u in md.outputs} == {v.name for v in outputs}
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in outputs}
    if kind == "plant":  # no direct feedthrough: the states do not depend on tau
        assert all(u.dependencies == [] for u in md.outputs)
    else:
        tau = next(u for u in md.outputs if u.variable.name == "tau")
        deps = {d.name for d in tau.dependencies}
        assert {"th_b", "dth_w", "dth_b", "dth_w_ref"} <= deps
        assert ("th_w" in deps) == ("th_w" in REGISTRY[kind].uses)


@pytest.mark.parametrize("kind", KINDS)
def test_fmu_simulates_standalone(kind):
    start = {"noise_on": False} if kind == "plant" else {}
    res = simulate_fmu(str(fmu_path(kind)), stop_time=0.3, output_interval=1e-3, start_values=start)
    assert len(res) > 250
    if kind == "plant":  # tau = 0: the body tips forward from -0.175 rad towards its fall
        assert res["th_b"][-1] < res["th_b"][0] - 0.01
        assert np.all(np.isfinite(res["th_b"]))
    else:  # a constant measurement gives a finite torque, constant for a law without memory
        assert np.all(np.isfinite(res["tau"]))
        if not REGISTRY[kind].make().memory():
            assert np.ptp(res["tau"]) == 0.0


def test_every_fmu_carries_its_own_core():
    for kind in KINDS:
        with zipfile.ZipFile(fmu_path(kind)) as z:
            names = z.namelist()
            assert bundled_core(fmu_path(kind)) == core_id()
            assert f"resources/{core_id()}/core/plant.py" in names
            assert f"resources/mwip_{kind}_fmu.py" in names  # unique module per FMU (pythonfmu #228)
            assert not any(n.startswith("resources/mwip_fmi/") for n in names)


class Loop:
    """A small Gauss-Seidel loop straight over fmpy's FMU2Slave (through FmuComponent)."""

    def __init__(self, kind: str, sets: dict, t0: float = 0.0):
        self.plant = FmuComponent("plant", fmu_path("plant"), t0)
        self.ctrl = FmuComponent("controller", fmu_path(kind), t0)
        for k, v in sets.items():
            self.plant.set(k, v)
        self.plant.initialize()
        self.ctrl.initialize()
        self.y = self.plant.getter(list(MEASURED_NAMES))
        self.states = self.plant.getter(list(STATE_NAMES))
        self.feed = self.ctrl.setter(list(STATE_NAMES))
        self.tau = self.ctrl.getter(["tau"])
        self.apply = self.plant.setter(["tau"])

    def run(self, t0: float, h: float, n: int) -> list[tuple]:
        rows = []
        for k in range(n):
            t = t0 + k * h
            self.feed(self.y())
            tau = self.tau()
            self.apply(tau)
            rows.append((t, *self.states(), tau[0]))
            assert self.plant.do_step(t, h)[0] and self.ctrl.do_step(t, h)[0]
        return rows

    def close(self):
        self.plant.free()
        self.ctrl.free()


@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_fmu_loop_reproduces_reference(kind):
    """Same core, same hold, same operations: equal to 1e-9 (measured: 0.0), noise on."""
    loop = Loop(kind, {"seed": 7})
    rows = np.array(loop.run(0.0, 1e-3, 2000))
    loop.close()
    ref = simulate(REGISTRY[kind].make(), dist=DisturbanceParams(seed=7), t_stop=2.0)
    for i, name in enumerate((*STATE_NAMES, "tau"), start=1):
        col = "controller.tau" if name == "tau" else f"plant.{name}"
        assert max_abs_diff(rows[:, i], ref[col]) <= 1e-9, name


def test_three_plant_instances_are_independent():
    cases = [dict(m_b=310.6, alpha=0.0, seed=1), dict(m_b=200.0, alpha=0.05, seed=2),
             dict(m_b=137.6, alpha=-0.05, seed=3)]
    comps = [FmuComponent(f"p{i}", fmu_path("plant")) for i in range(3)]
    for comp, case in zip(comps, cases):
        for k, v in case.items():
            comp.set(k, v)
        comp.initialize()
    cores = [Plant(ACTUAL.replace(m_b=c["m_b"], alpha=c["alpha"]), DisturbanceParams(seed=c["seed"]))
             for c in cases]
    gets = [c.getter(["th_b", "dth_w", "th_b_meas"]) for c in comps]
    sets = [c.setter(["tau"]) for c in comps]
    for k in range(300):  # interleaved steps with different torques
        for i, (comp, core) in enumerate(zip(comps, cores)):
            tau = 20.0 * (i + 1) * math.sin(0.01 * k)
            sets[i]([tau])
            assert comp.do_step(k * 1e-3, 1e-3)[0]
            core.step(1e-3, tau)
            m = core.measured()
            assert gets[i]() == [core.q[1], core.q[2], m.th_b]
    finals = [g()[0] for g in gets]
    assert len(set(finals)) == 3
    for c in comps:
        c.free()


def test_save_restore_and_serialize_state():
    """Noise (RNG) and SMC2's memory are hidden state: restoring must replay exactly."""
    # small noise so that SMC2 stays up for 10 s (with Table III's variance it falls near 4 s)
    sets = {"seed": 3, "noise_var_th_b": 1e-5, "noise_var_dth_w": 1e-5, "noise_var_dth_b": 1e-5}
    loop = Loop("smc2", sets)
    loop.run(0.0, 1e-3, 5000)
    fmus = (loop.plant.fmu, loop.ctrl.fmu)
    saved = [f.getFMUstate() for f in fmus]
    blobs = [f.serializeFMUstate(s) for f, s in zip(fmus, saved)]
    first = loop.run(5.0, 1e-3, 5000)
    for f, s in zip(fmus, saved):
        f.setFMUstate(s)
    again = loop.run(5.0, 1e-3, 5000)
    assert again == first
    for f, b in zip(fmus, blobs):
        f.setFMUstate(f.deSerializeFMUstate(b))
    assert loop.run(5.0, 1e-3, 5000) == first
    state = json.loads(bytes(blobs[0]).decode())
    assert state["model"]["plant"]["dist"]["rng"]["bit_generator"] == "PCG64"
    loop.close()
    # into a fresh instance of each FMU, through the serialized bytes only
    fresh = Loop("smc2", {**sets, "seed": 999})
    for f, b in zip((fresh.plant.fmu, fresh.ctrl.fmu), blobs):
        f.setFMUstate(f.deSerializeFMUstate(b))
    assert fresh.run(5.0, 1e-3, 5000) == first
    fresh.close()


def _component(**sets):
    c = FmuComponent("p", fmu_path("plant"))
    for k, v in sets.items():
        c.set(k, v)
    c.initialize()
    return c


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_input_is_discarded_with_its_name(value):
    c = _component(noise_on=False)
    c.setter(["tau"])([value])
    ok, msg = c.do_step(0.0, 1e-3)
    assert not ok and "input tau" in msg and "not finite" in msg
    assert c.log[-1][0] == "DISCARD"
    c.setter(["tau"])([0.0])  # the instance is still usable
    assert c.do_step(0.0, 1e-3)[0]
    c.free()


@pytest.mark.parametrize("h", [0.0, -1e-3])
def test_bad_step_size_is_discarded(h):
    c = _component()
    ok, msg = c.do_step(0.0, h)
    assert not ok and "step size" in msg
    c.free()


def test_controller_rejects_nan_measurement():
    c = FmuComponent("c", fmu_path("smc1"))
    c.initialize()
    c.setter(["th_b"])([math.nan])
    assert math.isnan(c.getter(["tau"])()[0])
    ok, msg = c.do_step(0.0, 1e-3)
    assert not ok and "input th_b" in msg
    c.free()


@pytest.mark.parametrize("name,value", [("m_b", -1.0), ("I_w", 0.0), ("alpha", 2.0), ("D_b", -0.5)])
def test_invalid_parameter_fails_initialization_by_name(name, value):
    from mwip_fmi.cosim.errors import CosimError

    c = FmuComponent("p", fmu_path("plant"))
    c.set(name, value)
    with pytest.raises(CosimError, match=rf"parameter {name} = "):
        c.initialize()
    ok, msg = c.do_step(0.0, 1e-3)  # the instance refuses to step, and the host lives on
    assert not ok and f"parameter {name}" in msg
    c.free()


def test_invalid_controller_gain_fails_initialization():
    from mwip_fmi.cosim.errors import CosimError

    c = FmuComponent("c", fmu_path("smc2"))
    c.set("beta2", 1.0)
    with pytest.raises(CosimError, match="parameter beta2"):
        c.initialize()
    c.free()


def test_fall_sets_flag_discards_and_freezes():
    c = _component(noise_on=False, th_b0=1.5)
    get = c.getter(["th_b", "fallen", "th_w"])
    ok, t = True, 0.0
    while ok and t < 2.0:
        ok, msg = c.do_step(t, 1e-3)
        t += 1e-3
    assert not ok and "fell" in msg
    th_b, fallen, th_w = get()
    assert fallen == 1.0 and abs(th_b) >= math.pi / 2
    ok2, msg2 = c.do_step(t, 1e-3)
    assert not ok2 and "no further steps" in msg2
    assert get() == [th_b, fallen, th_w]  # nothing after the fall pretends to be physics
    c.free()


FRESH_HOST = r"""
import sys, json
try:
    import mwip_fmi
    print(json.dumps({"error": "mwip_fmi is importable: " + mwip_fmi.__file__}))
    sys.exit(1)
except ImportError:
    pass
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
def load(path, name):
    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    f.instantiate(); f.setupExperiment(startTime=0.0)
    return f, {v.name: v.valueReference for v in md.modelVariables}
plant, pv = load(sys.argv[1], "plant")
ctrl, cv = load(sys.argv[2], "controller")
for f in (plant, ctrl):
    f.enterInitializationMode(); f.exitInitializationMode()
meas = [pv[n + "_meas"] for n in ("th_w", "th_b", "dth_w", "dth_b")]
ins = [cv[n] for n in ("th_w", "th_b", "dth_w", "dth_b")]
out = []
for k in range(1000):
    t = k * 1e-3
    ctrl.setReal(ins, plant.getReal(meas))
    tau = ctrl.getReal([cv["tau"]])
    plant.setReal([pv["tau"]], tau)
    out.append([t] + plant.getReal([pv["th_b"], pv["dth_w"]]) + tau)
    plant.doStep(t, 1e-3); ctrl.doStep(t, 1e-3)
print(json.dumps({"rows": out}))
"""

# the same loop over the FMI 3.0 FMUs (pythonfmu3 embeds itself, like pythonfmu)
FRESH_HOST3 = (FRESH_HOST.replace("from fmpy.fmi2 import FMU2Slave", "from fmpy.fmi3 import FMU3Slave")
               .replace("FMU2Slave(", "FMU3Slave(").replace("f.instantiate(); f.setupExperiment(startTime=0.0)",
                                                            "f.instantiate()")
               .replace("getReal(", "getFloat64(").replace("setReal(", "setFloat64("))


@pytest.mark.slow
def test_fmus_run_in_fresh_venv_without_mwip_fmi(tmp_path):
    """A new virtual environment with only numpy, scipy and fmpy (from the package index),
    for the FMI 2.0 and the FMI 3.0 FMUs."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")
    # --no-compile: the .pyc of what is imported are written on import, not those of all of scipy
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-compile", "numpy", "scipy", "fmpy"], check=True,
                   timeout=600)
    script = tmp_path / "host.py"
    script.write_text(FRESH_HOST)
    proc = subprocess.run([str(py), str(script), str(fmu_path("plant")), str(fmu_path("smc2"))],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = np.array(json.loads(proc.stdout.strip().splitlines()[-1])["rows"])
    ref = simulate(SMC2(), t_stop=1.0)  # paper disturbances, seed 0: the FMU defaults
    assert max_abs_diff(rows[:, 1], ref["plant.th_b"]) <= 1e-9
    assert max_abs_diff(rows[:, 3], ref["controller.tau"]) <= 1e-9
    script.write_text(FRESH_HOST3)
    proc = subprocess.run([str(py), str(script), str(fmu_path("plant", fmi="3.0")),
                           str(fmu_path("smc2", fmi="3.0"))], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows3 = np.array(json.loads(proc.stdout.strip().splitlines()[-1])["rows"])
    assert np.array_equal(rows3, rows)  # FMI 3.0 = FMI 2.0 bit for bit


def test_fixed_parameter_change_after_initialization_is_refused():
    c = _component(noise_on=False)
    c.set("m_b", 100.0)
    assert c.log[-1][0] == "ERROR" and "parameter m_b is fixed after initialization" in c.log[-1][1]
    assert c.getter(["m_b"])() == [310.6]
    c.free()
