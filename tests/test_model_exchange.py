"""The Model Exchange plant ``MwipPlantME.fmu`` (FMI 2.0 and 3.0; issue 32 items 1 and 2).

Its derivatives are the core's right-hand side bit for bit; its ModelStructure is what the FMU
does (each unknown moves exactly with the knowns it lists); its noise samples and tau1 are time
events on the co-simulation plant's random stream; its fall is a state event at the time a
dense reference finds; fmpy's CVODE run equals ``MWIP.Examples.OpenLoop`` to the solvers'
tolerances; fmusim, the FMU Compliance Checker and OMSimulator (with a co-simulation controller)
run it.  The per-property checks every family shares (bad values, states, hold, ...) are the
``me`` column of tests/test_conformance.py.
"""
from __future__ import annotations

import math
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from helpers import ensure_built
from me_host import MeComponent
from test_runtime import _host_tool

from mwip_fmi.core import signals as sig
from mwip_fmi.core.dynamics import derivative
from mwip_fmi.core.params import DisturbanceParams, InitialState, PlantParams
from mwip_fmi.core.plant import FALL_ANGLE, Plant
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.fmu.standalone import standalone_dir
from mwip_fmi.fmu.standalone.me import ME_MODEL, RATE_UNIT, der

FMIS = ("2.0", "3.0")
H = 1e-3
FALLING = {"noise_on": False, "th_b0": 1.5}
"""Start values of a fall within 0.2 s (tau = 0)."""


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def me_fmu(fmi: str) -> Path:
    return standalone_dir(DEFAULT_OUT, fmi) / f"{ME_MODEL}.fmu"


def cs_fmu(fmi: str) -> Path:
    return standalone_dir(DEFAULT_OUT, fmi) / "MwipPlant.fmu"


def _start(c, sets: dict) -> None:
    for k, v in sets.items():
        c.set(k, v)
    c.initialize()


def _core_plant(sets: dict) -> Plant:
    """The core's plant with the start values ``sets`` (its realised damping is the FMUs')."""
    pick = lambda cls: cls(**{k: v for k, v in sets.items() if k in cls.names()})  # noqa: E731
    return Plant(pick(PlantParams), pick(DisturbanceParams), pick(InitialState))


# --- the right-hand side and the model structure -------------------------------------------------
@pytest.mark.parametrize("fmi", FMIS)
def test_derivatives_are_the_cores_right_hand_side_bit_for_bit(fmi):
    """Over a grid of states and torques (tau1 on), fmiXGetDerivatives and the der(...) variables
    equal mwip_fmi.core.dynamics.derivative with the realised parameters."""
    sets = {"seed": 3, "tau1_t_on": 0.0, "alpha": 0.05}
    c = MeComponent("plant", me_fmu(fmi))
    _start(c, sets)
    core = _core_plant(sets)
    tau1 = core.dist.tau1(0.0)
    assert tau1 != 0.0
    names = [der(n) for n in sig.STATE_NAMES]
    read, put = c.getter(names), c.setter(["tau", "tau_ext"])
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = [float(x) for x in rng.uniform(-1.5, 1.5, 4)]
        tau, ext = (float(x) for x in rng.uniform(-200, 200, 2))
        put([tau, ext])
        dx = c.derivatives(0.0, q)
        assert dx == list(derivative(core.params, tuple(q), tau, tau1 + ext)), (q, tau, ext)
        assert read() == dx
    c.free()


def _unknowns(fmi: str) -> dict[str, set[str]]:
    """Every output and derivative -> the states and inputs the model description lists."""
    md = read_model_description(str(me_fmu(fmi)))
    return {u.variable.name: {d.name for d in u.dependencies} for u in (*md.outputs, *md.derivatives)}


@pytest.mark.parametrize("fmi", FMIS)
def test_model_structure_is_what_the_fmu_does(fmi):
    """Moving one state or input at a time: exactly the outputs and derivatives that list it move
    (the ModelStructure is neither short of a dependency nor over-claims one)."""
    listed = _unknowns(fmi)
    knowns = [*sig.STATE_NAMES, "tau", "tau_ext"]
    assert set().union(*listed.values()) == set(knowns)
    c = MeComponent("plant", me_fmu(fmi))
    _start(c, {"seed": 5, "tau1_t_on": 0.0})
    unknowns = sorted(listed)
    read, put = c.getter(unknowns), c.setter(["tau", "tau_ext"])
    x0, u0 = [0.01, 0.2, 1.5, -0.3], [12.0, 3.0]

    def at(x, u):
        put(u)
        c.derivatives(0.0, x)
        return np.array(read())
    base = at(x0, u0)
    for i, k in enumerate(knowns):
        x, u = list(x0), list(u0)
        if i < 4:
            x[i] += 0.1
        else:
            u[i - 4] += 5.0
        moved = {n for n, a, b in zip(unknowns, base, at(x, u)) if a != b}
        assert moved == {n for n in unknowns if k in listed[n]}, k
    c.free()


@pytest.mark.parametrize("fmi", FMIS)
def test_description_has_the_states_units_and_the_event_indicator(fmi):
    md = read_model_description(str(me_fmu(fmi)))
    assert md.modelExchange is not None and md.coSimulation is None
    assert md.modelExchange.modelIdentifier == ME_MODEL
    states = [d.variable.derivative for d in md.derivatives]
    assert [s.name for s in states] == list(sig.STATE_NAMES)
    units = {s.name: s.unit for s in sig.STATES}
    for d in md.derivatives:
        assert d.variable.name == der(d.variable.derivative.name) and d.variable.description
        assert d.variable.unit == RATE_UNIT[units[d.variable.derivative.name]]
    assert md.numberOfEventIndicators == 1
    assert {u.variable.name for u in md.initialUnknowns} >= {der(n) for n in sig.STATE_NAMES}
    with zipfile.ZipFile(me_fmu(fmi)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    if fmi == "3.0":
        (ind,) = root.findall("ModelStructure/EventIndicator")
        var = next(v for v in root.find("ModelVariables") if v.get("valueReference") == ind.get("valueReference"))
        assert var.get("name") == "fall_margin" and ind.get("dependencies") == next(
            v.get("valueReference") for v in root.find("ModelVariables") if v.get("name") == "th_b")
    else:
        assert root.get("numberOfEventIndicators") == "1"


@pytest.mark.parametrize("fmi", FMIS)
def test_bad_model_exchange_calls_are_refused_with_a_message(fmi):
    """A wrong count, NULL, a non-finite state or time, a call in the wrong mode: refused (Error or
    Discard) with a message naming it; the instance keeps its state and goes on."""
    import ctypes

    c = MeComponent("plant", me_fmu(fmi))
    get = "fmi3GetContinuousStateDerivatives" if fmi == "3.0" else "fmi2GetDerivatives"
    buf = (ctypes.c_double * 4)()
    assert c._c(get, buf, ctypes.c_size_t(4)) == 3  # before initialization
    assert "before initialization" in c.log[-1][1]
    _start(c, {})
    x = c.states()
    cases = [(lambda: c._vec("fmi2SetContinuousStates", "fmi3SetContinuousStates", 3, [0.0] * 3)[0], 3,
              "3 values, this FMU has 4"),
             (lambda: c._vec("fmi2SetContinuousStates", "fmi3SetContinuousStates", 4, [0.0, math.nan, 0.0, 0.0])[0],
              2, "continuous state th_b = nan is not finite"),
             (lambda: c._c("fmi3SetTime" if fmi == "3.0" else "fmi2SetTime", ctypes.c_double(math.inf)), 2,
              "time inf is not finite"),
             (lambda: c._c(get, None, ctypes.c_size_t(4)), 3, "NULL array"),
             (lambda: c._vec("fmi2GetEventIndicators", "fmi3GetEventIndicators", 2)[0], 3, "2 values, this FMU has 1")]
    for call, status, words in cases:
        n = len(c.log)
        assert call() == status, words
        assert any(words in m for _, m in c.log[n:]), (words, c.log[n:])
    assert c.states() == x
    assert c.do_step(0.0, H)[0]  # still usable
    c.free()


# --- time events: the noise samples and tau1 --------------------------------------------------------
@pytest.mark.parametrize("fmi", FMIS)
def test_noise_and_tau1_are_time_events_with_the_co_simulation_stream(fmi):
    """Noise on (a sample every 2 ms), tau1 over [0.2505, 0.4995) s (edges off the 1 ms grid): at
    every communication point the ME plant's noise (measured - true) is the CS plant's bit for bit,
    and its tau1 the CS plant's (which applies the window at each step's start); the time events
    are the sample instants and the window's edges, nothing else."""
    t_on, t_off = 0.2505, 0.4995
    sets = {"seed": 7, "tau1_t_on": t_on, "tau1_t_off": t_off, "noise_period": 0.002}
    me, cs = MeComponent("plant", me_fmu(fmi)), FmuComponent("plant", cs_fmu(fmi))
    for c in (me, cs):
        _start(c, sets)
    pairs = list(zip(sig.MEASURED_NAMES, sig.STATE_NAMES))
    reads = [c.getter([n for p in pairs for n in p] + ["tau1"]) for c in (me, cs)]
    tau1_me, tau1_cs, drawn = [], [], []
    for k in range(700):
        t = k * H
        a, b = (r() for r in reads)
        # (state + noise) - state: the noise up to the rounding of the sum (the two plants' states
        # differ in their last bits: RK4 on the host's side vs inside the CS plant)
        noise = [a[i] - a[i + 1] for i in range(0, 8, 2)]
        np.testing.assert_allclose(noise, [b[i] - b[i + 1] for i in range(0, 8, 2)], rtol=0, atol=1e-13)
        drawn.append(noise)
        tau1_me.append(a[-1])
        assert me.do_step(t, H)[0] and cs.do_step(t, H)[0]
        tau1_cs.append(cs.getter(["tau1"])()[0])  # applied over [t, t + h): the window at t
    amp = _core_plant(sets).dist.tau1_amplitude
    times = np.arange(700) * H
    np.testing.assert_array_equal(tau1_me, np.where((times >= t_on) & (times < t_off), amp, 0.0))
    np.testing.assert_array_equal(tau1_me, tau1_cs)
    samples = {round(2 * j * H, 9) for j in range(1, 351)}
    assert [round(e, 9) for e in me.events] == sorted(samples | {t_on, t_off})
    drawn = np.array(drawn)
    assert np.all(drawn[:, 0] == 0.0)  # th_w has no noise
    np.testing.assert_allclose(drawn[0::2, 1:], drawn[1::2, 1:], rtol=0, atol=1e-13)  # held for 2 ms
    assert np.all(np.abs(drawn[2::2, 1:] - drawn[1:-1:2, 1:]) > 1e-6)  # a new draw at each sample
    me.free(), cs.free()


# --- the fall: a state event ----------------------------------------------------------------------------
def dense_fall_time(sets: dict) -> float:
    """The fall time of the core's right-hand side by scipy's DOP853 with event location
    (rtol 1e-12): the reference for the state event."""
    from scipy.integrate import solve_ivp

    core = _core_plant(sets)

    def fall(t, q):
        return FALL_ANGLE - abs(q[1])
    fall.terminal = True
    sol = solve_ivp(lambda t, q: derivative(core.params, tuple(q), 0.0, 0.0), (0.0, 2.0), core.q,
                    method="DOP853", rtol=1e-12, atol=1e-12, events=fall)
    return float(sol.t_events[0][0])


def cvode_fall_time(fmi: str, sets: dict, rtol: float) -> tuple[float, float]:
    """fmpy's CVODE run of the ME plant: (the time of its last row, the state event; |th_b| there).
    fmpy writes that row before the event update and stops at its terminateSimulation."""
    res = simulate_fmu(str(me_fmu(fmi)), fmi_type="ModelExchange", solver="CVode", relative_tolerance=rtol,
                       stop_time=2.0, output_interval=H, start_values=sets, output=["th_b", "fallen"])
    assert res["time"][-1] < 2.0 and not res["fallen"].any()
    return float(res["time"][-1]), float(abs(res["th_b"][-1]))


def cs_fall_time(fmi: str, sets: dict) -> float:
    c = FmuComponent("plant", cs_fmu(fmi))
    _start(c, sets)
    k = 0
    while c.do_step(k * H, H)[0]:
        k += 1
    c.free()
    return (k + 1) * H  # the end of the step in which the CS plant found it


FALL_EVENT_TOL = {1e-8: 5e-8, 1e-10: 2e-9}
"""|t_fall(ME, CVODE at rtol) - t_fall(dense)| bound: CVODE locates the root of the indicator on
its solution to ~1e-14 s, so what remains is the solution's error, which the tolerance sets:
measured 5.1e-9 s at rtol 1e-8 and 2.1e-10 s at 1e-10 (both FMI versions), the bounds ~10x that."""


@pytest.mark.parametrize("fmi", FMIS)
def test_fall_is_a_state_event_at_the_dense_reference_time(fmi):
    """The fall of the ME plant (fmpy, CVODE) is at the time the dense reference finds, to the
    solver's tolerance, and the difference falls with it; the CS plant finds it at the end of its
    step, within one step after; |th_b| at the event is 90 deg to 1e-9."""
    ref = dense_fall_time(FALLING)
    errors = {}
    for rtol, bound in FALL_EVENT_TOL.items():
        t, th_b = cvode_fall_time(fmi, FALLING, rtol)
        errors[rtol] = abs(t - ref)
        assert errors[rtol] <= bound, (rtol, t, ref)
        assert abs(th_b - FALL_ANGLE) <= 1e-9, th_b
    assert errors[1e-10] < errors[1e-8] or errors[1e-8] < 1e-12, errors
    t_cs = cs_fall_time(fmi, FALLING)
    assert ref <= t_cs <= ref + H, (t_cs, ref)
    print(f"FMI {fmi}: dense {ref:.12f} s; CVODE |dt| {errors}; CS {t_cs:.3f} s")


# --- the Modelica reference -------------------------------------------------------------------------------
ME_RTOLS = (1e-8, 1e-10, 1e-12)
"""CVODE tolerances of the ME plant against the Modelica OpenLoop at rtol 1e-12."""
CVODE_ERROR_PER_RTOL = 5000
"""fmpy's CVODE (BDF) keeps its global error over the 1 s run within ~300 (rtol 1e-8) to ~3300
(rtol 1e-12) times rtol max(1, |x|), measured; allowed 5000."""


@pytest.mark.slow
@pytest.mark.parametrize("fmi", FMIS)
def test_me_open_loop_equals_modelica_and_follows_the_tolerance(fmi, tmp_path):
    """fmpy simulate (CVODE) of the ME plant under OpenLoop's piecewise-constant torque (its steps
    as fmpy input events) equals MWIP.Examples.OpenLoop (rumoca, rtol 1e-12) to CVODE's error, and
    the difference falls with the tolerance: rtol 1e-8 -> 1e-12 shrinks it >= 300x (measured
    ~900x); a 1 % change of the drive-train damping D_b in the Modelica plant is far outside."""
    M = pytest.importorskip("mwip_fmi.modelica")
    try:
        compiler = M.Compiler()
    except ImportError as e:
        pytest.skip(str(e))
    from mwip_fmi.core.params import SPECS

    prof = M.open_loop_profile(compiler)
    stop, T = prof["stop"], prof["T_hold"]
    mo = compiler.simulate(M.OPEN_LOOP, stop, H, rtol=1e-12)
    # the torque: level i on [i T, (i + 1) T), each step a repeated time (an input event in fmpy)
    rows = []
    for i, level in enumerate(prof["levels"]):
        rows += [(i * T, level), (min((i + 1) * T, stop), level)]
    u = np.array(rows, dtype=[("time", float), ("tau", float)])
    sets = {**DisturbanceParams.OFF.as_dict(), **prof["plant"], "tau_ext": prof["tau_ext"]}
    signals = [s.split(".", 1)[1] for s in M.OPEN_LOOP_SIGNALS]
    diff, last = {}, None
    for rtol in ME_RTOLS:
        res = simulate_fmu(str(me_fmu(fmi)), fmi_type="ModelExchange", solver="CVode", relative_tolerance=rtol,
                           stop_time=stop, output_interval=H, start_values=sets, input=u, output=signals)
        t = res["time"]
        keep = np.r_[np.diff(t) > 1e-12, True]  # fmpy writes an event's time twice: the row after it
        assert np.allclose(t[keep], mo.time, rtol=0, atol=1e-9), (len(t), len(mo.time))
        last = {s: res[s.split(".", 1)[1]][keep] for s in M.OPEN_LOOP_SIGNALS}
        diff[rtol] = {s: float(np.max(np.abs(last[s] - mo[s]))) for s in M.OPEN_LOOP_SIGNALS}
    scale = {s: float(np.max(np.abs(mo[s]))) for s in M.OPEN_LOOP_SIGNALS}
    for rtol, d in diff.items():
        for s, e in d.items():
            assert e <= CVODE_ERROR_PER_RTOL * rtol * max(1.0, scale[s]), (rtol, s, e)
    for s in M.OPEN_LOOP_SIGNALS:
        assert diff[1e-8][s] >= 300 * diff[1e-12][s], (s, diff)
    wrong = compiler.simulate(M.OPEN_LOOP, stop, H, rtol=1e-12, params={"plant.D_b": 1.01 * SPECS["D_b"].default})
    e = float(np.max(np.abs(wrong["plant.dth_w"] - last["plant.dth_w"])))
    assert e > 100 * CVODE_ERROR_PER_RTOL * 1e-12 * max(1.0, scale["plant.dth_w"]), e
    print({r: {s: f"{e:.1e}" for s, e in d.items()} for r, d in diff.items()}, f"1 % D_b: {e:.1e}")


# --- foreign hosts -----------------------------------------------------------------------------------------
CLEAN_STOP = 0.5


def _clean(text: str) -> None:
    """No warning or error in a host's log (case-insensitive)."""
    bad = [ln for ln in text.splitlines() if re.search(r"warning|error|discard|fatal", ln, re.I)]
    assert not bad, bad[:5]


@pytest.mark.parametrize("fmi", FMIS)
@pytest.mark.parametrize("solver", ["euler", "cvode"])
def test_fmusim_me_clean_run_exits_0_with_a_clean_log(fmi, solver, tmp_path):
    exe = _host_tool("fmusim")
    out = tmp_path / "out.csv"
    r = subprocess.run([str(exe), "--interface-type", "me", "--solver", solver, "--stop-time", str(CLEAN_STOP),
                        "--output-interval", str(H), "--start-value", "tau", "3", "--log-fmi-calls",
                        "--output-file", str(out), str(me_fmu(fmi))], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path, env={"PATH": "/nonexistent"})
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    _clean("\n".join(ln for ln in (r.stdout + r.stderr).splitlines() if not ln.startswith("fmi")))
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(CLEAN_STOP) and np.all(np.isfinite(data["th_b"]))
    # every FMI call returned OK (fmusim logs each with its status)
    calls = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.startswith("fmi")]
    assert calls and all(re.search(r"-> (fmi[23])?OK", ln) for ln in calls if "->" in ln), \
        [ln for ln in calls if "->" in ln and "OK" not in ln][:5]


def test_fmucheck_me_clean_run_has_0_errors_and_0_warnings(tmp_path):
    tool = _host_tool("fmuCheck")
    out, log = tmp_path / "out.csv", tmp_path / "check.log"
    r = subprocess.run([str(tool), "-k", "me", "-l", "3", "-h", str(H), "-s", str(CLEAN_STOP), "-o", str(out),
                        "-e", str(log), str(me_fmu("2.0"))], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path)
    text = log.read_text()
    assert r.returncode == 0, text[-3000:]
    counts = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", text)
    assert counts and (int(counts.group(1)), int(counts.group(2))) == (0, 0), text[-3000:]
    assert not re.search(r"\[FMU\]\[(Error|Warning)\]", text), text[-3000:]
    rows = np.genfromtxt(out, delimiter=",", names=True)
    assert rows["time"][-1] == pytest.approx(CLEAN_STOP)


# --- OMSimulator: the ME plant with a co-simulation controller ----------------------------------------------
OMS = Path.home() / ".cache" / "omsimulator" / "bin" / "OMSimulator"
OMS_STOP = 2.0
SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSC = "{http://ssp-standard.org/SSP1/SystemStructureCommon}"
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"


UPRIGHT_SSV = """<?xml version='1.0' encoding='UTF-8'?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="upright">
  <ssv:Parameters>
    <ssv:Parameter name="th_b0"><ssv:Real value="0.0"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""
"""The plant starting upright at rest (see :func:`me_ssp`)."""
OMS_SETS = {"th_b0": 0.0}


def me_ssp(system: str, dest: Path, h: float = H, rtol: float = 1e-10) -> Path:
    """``<system>_standalone.ssp`` with its plant replaced by the ME plant: OMSimulator takes a
    Model Exchange FMU only in a strongly coupled sub-system (its CVODE, ``rtol``, steps up to
    the communication step), which sits in the weakly coupled system beside the CS controller;
    the connections go through the sub-system's connectors.  OMSimulator passes no output of such
    a sub-system to the controller before the first step (the controller's first torque is that of
    its start inputs, 0, where the master's initial exchange gives it the plant's measurement), so
    the plant starts where those inputs are: upright at rest (th_b0 = 0, OMS_SETS) and with the
    disturbances off."""
    from mwip_fmi.fmu.standalone import ssp_path

    with zipfile.ZipFile(ssp_path(system, DEFAULT_OUT)) as z:
        files = {n: z.read(n) for n in z.namelist()}
    ET.register_namespace("ssd", SSD[1:-1])
    ET.register_namespace("ssc", SSC[1:-1])
    ET.register_namespace("oms", OMS_NS)
    root = ET.fromstring(files.pop("SystemStructure.ssd"))
    top = root.find(f"{SSD}System")
    top.find(f".//{{{OMS_NS}}}FixedStepMaster").set("stepSize", repr(h))
    elements = top.find(f"{SSD}Elements")
    plant = next(c for c in elements if c.get("name") == sig.PLANT)
    plant.set("source", f"resources/{ME_MODEL}.fmu")
    bindings = plant.find(f"{SSD}ParameterBindings")
    for b in bindings:
        b.set("source", b.get("source").replace("disturbances_paper.ssv", "disturbances_off.ssv"))
    ET.SubElement(bindings, f"{SSD}ParameterBinding", {"source": "resources/upright.ssv"})
    elements.remove(plant)
    sc = ET.SubElement(elements, f"{SSD}System", {"name": "sc"})
    sc.append(plant.find(f"{SSD}Connectors").__copy__())
    ET.SubElement(sc, f"{SSD}Elements").append(plant)
    inner = ET.SubElement(sc, f"{SSD}Connections")
    for c in top.find(f"{SSD}Connections"):
        for end in ("start", "end"):
            if c.get(f"{end}Element") == sig.PLANT:
                c.set(f"{end}Element", "sc")
                kw = {"startConnector": c.get(f"{end}Connector"), "endElement": sig.PLANT,
                      "endConnector": c.get(f"{end}Connector")}
                if end == "start":  # an output of the plant: from the plant to the sub-system
                    kw = {"startElement": sig.PLANT, "startConnector": c.get("startConnector"),
                          "endConnector": c.get("startConnector")}
                ET.SubElement(inner, f"{SSD}Connection", kw)
    info = ET.SubElement(ET.SubElement(ET.SubElement(ET.SubElement(sc, f"{SSD}Annotations"), f"{SSC}Annotation",
                                                     {"type": "org.openmodelica"}), f"{{{OMS_NS}}}Annotations"),
                         f"{{{OMS_NS}}}SimulationInformation")
    ET.SubElement(info, f"{{{OMS_NS}}}VariableStepSolver",
                  {"description": "cvode", "relativeTolerance": repr(rtol), "minimumStepSize": "1e-12",
                   "maximumStepSize": repr(h), "initialStepSize": "1e-6"})
    del files["resources/MwipPlant.fmu"]
    files[f"resources/{ME_MODEL}.fmu"] = me_fmu("2.0").read_bytes()
    files["resources/upright.ssv"] = UPRIGHT_SSV.encode()
    out = dest / f"{system}_me_{h:g}.ssp"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ET.tostring(root, encoding="utf-8", xml_declaration=True))
        for n, data in files.items():
            z.writestr(n, data)
    return out


OMS_STEPS = (2e-3, 1e-3)
OMS_BOUND_PER_H = {"plant.th_b": 0.6, "plant.dth_w": 10.0, "plant.dth_b": 3.0}
"""max |OMSimulator - master| <= K h over the 2 s run (th_b, dth_w, dth_b: rad/s, rad/s2, rad/s2):
measured K = 0.46, 8.1, 2.3 at h = 2 ms, 0.44, 7.8, 2.2 at 1 ms and 0.45, 8.0, 2.2 at 0.5 ms."""


def test_omsimulator_runs_the_me_plant_with_a_cs_controller(tmp_path):
    """OMSimulator runs the ME plant (FMI 2.0; CVODE rtol 1e-10 in a strongly coupled sub-system)
    with the standalone SMC1 (CS, Gauss-Seidel), exit 0 and a clean log.  Against the master's CS
    loop (RK4 in the plant): the first step agrees to the integrators' error (< 1e-9); after it
    OMSimulator couples the sub-system differently (its torque input lags the master's by up to a
    step), so the runs differ by a first-order term: halving h halves it (ratio 1.7 .. 2.3), it is
    within OMS_BOUND_PER_H h, and RK4's step is not it (8 substeps instead of 1 change it by < 1e-8)."""
    if not OMS.exists():
        pytest.skip(f"OMSimulator is not built ({OMS}; .ci/run builds it with ../shared/tools/omsimulator/build.sh)")
    from test_judges import _oms_rows

    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.standalone import ssp_path
    from mwip_fmi.studies.engine import quiet

    names = [sig.plant(n) for n in sig.STATE_NAMES]
    sets = {**{k: str(v).lower() for k, v in quiet().items()}, **{sig.plant(n): repr(v) for n, v in OMS_SETS.items()}}
    diffs = {}
    for h in OMS_STEPS:
        csv = tmp_path / f"out_{h:g}.csv"
        r = subprocess.run([str(OMS), str(me_ssp("plant_smc1", tmp_path, h)), f"--stopTime={OMS_STOP}",
                            f"--stepSize={h}", f"--intervals={round(OMS_STOP / h)}", f"--resultFile={csv}"],
                           capture_output=True, text=True, timeout=600, cwd=tmp_path)
        log = r.stdout + r.stderr
        assert r.returncode == 0 and not re.search(r"error|warning", log, re.I), log[-3000:]
        oms = _oms_rows(csv)
        for substeps in ((1, 8) if h == H else (1,)):
            ours = run(ssp_path("plant_smc1", DEFAULT_OUT), stop=OMS_STOP, step=h,
                       set={**sets, "plant.substeps": str(substeps)}, progress=False)
            assert len(ours["time"]) == len(oms["time"])
            np.testing.assert_allclose(oms["time"], ours["time"], rtol=0, atol=1e-12)
            diffs[h, substeps] = {n: np.abs(oms[n] - ours[n]) for n in names}
    for n in names:
        assert diffs[H, 1][n][1] <= 1e-9, (n, diffs[H, 1][n][:3])  # the first step: integration error only
        e = {h: float(diffs[h, 1][n].max()) for h in OMS_STEPS}
        if n in OMS_BOUND_PER_H:
            assert all(e[h] <= OMS_BOUND_PER_H[n] * h for h in OMS_STEPS), (n, e)
        assert 1.7 <= e[2e-3] / e[1e-3] <= 2.3, (n, e)
        assert abs(float(diffs[H, 8][n].max()) - e[H]) <= 1e-8 * max(e[H], 1e-3), n
    print({f"{h:g}": {n: f"{float(diffs[h, 1][n].max()):.2e}" for n in names} for h in OMS_STEPS})
