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
ME_RTOLS = (1e-6, 1e-8, 1e-10)
"""CVODE tolerances of the ME plant against the Modelica OpenLoop at rtol 1e-12."""


@pytest.mark.slow
@pytest.mark.parametrize("fmi", FMIS)
def test_me_open_loop_equals_modelica_and_follows_the_tolerance(fmi, tmp_path):
    """fmpy simulate (CVODE) of the ME plant under OpenLoop's piecewise-constant torque (its steps
    as fmpy input events) equals MWIP.Examples.OpenLoop (rumoca, rtol 1e-12) to CVODE's tolerance,
    and the difference falls with it: 1e-6 -> 1e-10 shrinks it >= 100x."""
    M = pytest.importorskip("mwip_fmi.modelica")
    try:
        compiler = M.Compiler()
    except ImportError as e:
        pytest.skip(str(e))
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
    diff = {}
    for rtol in ME_RTOLS:
        res = simulate_fmu(str(me_fmu(fmi)), fmi_type="ModelExchange", solver="CVode", relative_tolerance=rtol,
                           stop_time=stop, output_interval=H, start_values=sets, input=u, output=signals)
        t = res["time"]
        keep = np.r_[np.diff(t) > 1e-12, True]  # fmpy writes an event's time twice: the row after it
        t = t[keep]
        assert np.allclose(t, mo.time, atol=1e-9), (len(t), len(mo.time))
        diff[rtol] = {s: float(np.max(np.abs(res[s.split(".", 1)[1]][keep] - mo[s]))) for s in M.OPEN_LOOP_SIGNALS}
    scale = {s: float(np.max(np.abs(mo[s]))) for s in M.OPEN_LOOP_SIGNALS}
    for rtol, d in diff.items():
        for s, e in d.items():
            assert e <= 100 * rtol * max(1.0, scale[s]), (rtol, s, e)
    for s in M.OPEN_LOOP_SIGNALS:
        assert diff[1e-6][s] >= 100 * diff[1e-10][s], (s, diff)
    print({r: {s: f"{e:.1e}" for s, e in d.items()} for r, d in diff.items()})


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


def me_ssp(system: str, dest: Path, rtol: float = 1e-10) -> Path:
    """``<system>_standalone.ssp`` with its plant replaced by the ME plant: OMSimulator takes a
    Model Exchange FMU only in a strongly coupled sub-system (its CVODE, ``rtol``, steps up to
    the communication step), which sits in the weakly coupled system beside the CS controller;
    the connections go through the sub-system's connectors."""
    from mwip_fmi.fmu.standalone import ssp_path

    with zipfile.ZipFile(ssp_path(system, DEFAULT_OUT)) as z:
        files = {n: z.read(n) for n in z.namelist()}
    ET.register_namespace("ssd", SSD[1:-1])
    ET.register_namespace("ssc", SSC[1:-1])
    ET.register_namespace("oms", OMS_NS)
    root = ET.fromstring(files.pop("SystemStructure.ssd"))
    top = root.find(f"{SSD}System")
    elements = top.find(f"{SSD}Elements")
    plant = next(c for c in elements if c.get("name") == sig.PLANT)
    plant.set("source", f"resources/{ME_MODEL}.fmu")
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
                   "maximumStepSize": repr(H), "initialStepSize": "1e-6"})
    del files["resources/MwipPlant.fmu"]
    files[f"resources/{ME_MODEL}.fmu"] = me_fmu("2.0").read_bytes()
    out = dest / f"{system}_me.ssp"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ET.tostring(root, encoding="utf-8", xml_declaration=True))
        for n, data in files.items():
            z.writestr(n, data)
    return out


OMS_RK4_FACTOR = (8.0, 24.0)
"""Halving the CS plant's RK4 step (substeps 1 -> 2) divides its difference from the ME plant
under OMSimulator's CVODE by 2^4 = 16 (a fourth-order method's global error) within this range."""


def test_omsimulator_runs_the_me_plant_with_a_cs_controller(tmp_path):
    """OMSimulator: the ME plant (FMI 2.0; CVODE rtol 1e-10 in a strongly coupled sub-system) and the
    standalone SMC1 (CS, h = 1 ms, Gauss-Seidel) equal the master's CS loop plant_smc1 (RK4 in the
    plant) to the RK4 step's error: halving the RK4 step divides the difference by about 16."""
    if not OMS.exists():
        pytest.skip(f"OMSimulator is not built ({OMS}; .ci/run builds it with ../shared/tools/omsimulator/build.sh)")
    from test_judges import _oms_rows

    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.standalone import ssp_path

    csv = tmp_path / "out.csv"
    r = subprocess.run([str(OMS), str(me_ssp("plant_smc1", tmp_path)), f"--stopTime={OMS_STOP}", f"--stepSize={H}",
                        f"--intervals={round(OMS_STOP / H)}", f"--resultFile={csv}"], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "error" not in log.lower() and "warning" not in log.lower(), log[-3000:]
    oms = _oms_rows(csv)
    names = [sig.plant(n) for n in sig.STATE_NAMES]
    diffs = {}
    for substeps in (1, 2):
        ours = run(ssp_path("plant_smc1", DEFAULT_OUT), stop=OMS_STOP, set={"plant.substeps": str(substeps)},
                   progress=False)
        assert len(ours["time"]) == len(oms["time"])
        np.testing.assert_allclose(oms["time"], ours["time"], rtol=0, atol=1e-12)
        diffs[substeps] = {n: float(np.max(np.abs(oms[n] - ours[n]))) for n in names}
    for n in names:
        lo, hi = OMS_RK4_FACTOR
        assert lo <= diffs[1][n] / diffs[2][n] <= hi, (n, diffs)
    print({k: {n: f"{e:.2e}" for n, e in d.items()} for k, d in diffs.items()})
