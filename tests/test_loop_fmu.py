"""The closed loop as one standalone FMU (mwip_fmi.fmu.loop: plant + controller in one generated C
model): its interface is the parts' (units, descriptions, ranges, dependencies); its rows equal the
master's Gauss-Seidel run of ``plant_<kind>_standalone.ssp`` bit for bit, with Table III on, on a
slope and through a fall, FMI 2.0 and 3.0; fmusim and the compliance checker run it cleanly; its
win64 DLL under wine steps to its linux64 library's numbers; the linux64 library needs glibc 2.17
at most; a bad value reference, size or value is refused with a message."""
from __future__ import annotations

import ctypes
import math
import re
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import ensure_built
from test_binaries import _library, _need, _rows, _windows_path, native_host, win_host, wine  # noqa: F401 (fixtures)
from test_runtime import _host_tool
from test_standalone_hosts import _csv

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.fmu.build import DEFAULT_OUT, FMI_VERSIONS
from mwip_fmi.fmu.interface import PLANT, model_name
from mwip_fmi.fmu.loop import exposed_units, loop_dir, loop_name
from mwip_fmi.fmu.runtime import elf_versions
from mwip_fmi.fmu.standalone import ssp_path, standalone_dir
from mwip_fmi.fmu.standalone.generate import loop_connections, loop_variables

H = 1e-3
KINDS = REGISTRY.kinds()
CASES = [(k, f) for f in FMI_VERSIONS for k in KINDS]
SCENARIOS = {
    # the SSP's own bindings: Table III on (damping drawn, noise every 1 ms, the push at 15-16 s
    # moved into the run)
    "table3": (3.0, {"plant.tau1_t_on": 1.0, "plant.tau1_t_off": 1.5}),
    # 5 deg uphill with every disturbance
    "slope": (3.0, {"plant.alpha": math.radians(5.0), "plant.tau1_t_on": 0.5, "plant.tau1_t_off": 1.0}),
    # a push no controller holds: the body falls inside the run, which ends there
    "fall": (3.0, {"plant.tau1_mean": 2000.0, "plant.tau1_t_on": 0.5, "plant.tau1_t_off": 1.0}),
}


@pytest.fixture(scope="module")
def built():
    ensure_built()


def _loop(kind: str, fmi: str) -> Path:
    return loop_dir(DEFAULT_OUT, fmi) / f"{loop_name(kind)}.fmu"


_MASTER: dict = {}


def _master(kind: str, scenario: str):
    """The master's Gauss-Seidel run of plant_<kind>_standalone.ssp in ``scenario``, once."""
    from mwip_fmi.cosim import run

    if (kind, scenario) not in _MASTER:
        stop, sets = SCENARIOS[scenario]
        _MASTER[kind, scenario] = run(ssp_path(f"plant_{kind}", DEFAULT_OUT), stop=stop, algorithm="gauss-seidel",
                                      set=[f"{k}={v!r}" for k, v in sets.items()], progress=False)
    return _MASTER[kind, scenario]


class _Loop:
    """One instance of a loop FMU over fmpy, its messages kept; the step's status and flags read
    from the FMU itself (fmpy raises on a Discard)."""

    def __init__(self, path: Path, fmi: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.fmi, self.md = fmi, read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []
        cls = FMU2Slave if fmi == "2.0" else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=extract(str(path)),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="loop")
        self.fmu.instantiate(loggingOn=False, logMessage=self._logged) if fmi == "3.0" else \
            self.fmu.instantiate(loggingOn=False, callbacks=self._callbacks())

    def _callbacks(self):
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
            fmi2CallbackFreeMemoryTYPE
        from fmpy import calloc, free

        def logger(env, name, status, category, message):
            self.log.append((status, message.decode()))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb
        return cb

    def _logged(self, env, status, category, message):
        self.log.append((status, message.decode()))

    def start(self, sets: dict[str, float]) -> int:
        f = self.fmu
        if self.fmi == "2.0":
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
        else:
            f.enterInitializationMode(startTime=0.0)
        for name, x in sets.items():
            self.set(name, x)
        return self.raw("ExitInitializationMode")

    def raw(self, fn: str, *args) -> int:
        """The status of fmi2<fn> / fmi3<fn>, called directly (fmpy raises on a bad one)."""
        prefix = "fmi2" if self.fmi == "2.0" else "fmi3"
        return getattr(self.fmu.dll, prefix + fn)(ctypes.c_void_p(self.fmu.component), *args)

    def set(self, name: str, x: float) -> int:
        vr = (ctypes.c_uint32 * 1)(self.vars[name].valueReference)
        val = (ctypes.c_double * 1)(x)
        one = ctypes.c_size_t(1)
        return self.raw("SetReal", vr, one, val) if self.fmi == "2.0" else self.raw("SetFloat64", vr, one, val, one)

    def get(self, names: list[str]) -> list[float]:
        """Real (Float64) values, and Booleans as 0.0 / 1.0."""
        out = []
        for n in names:
            ref, f = [self.vars[n].valueReference], self.fmu
            if self.vars[n].type == "Boolean":
                out += [float(x) for x in f.getBoolean(ref)]
            else:
                out += list(f.getReal(ref) if self.fmi == "2.0" else f.getFloat64(ref))
        return out

    def step(self, t: float, h: float) -> tuple[int, bool, float]:
        """(status, the run ends: terminateSimulation / fmi2Terminated, the last successful time)."""
        if self.fmi == "2.0":
            st = self.raw("DoStep", ctypes.c_double(t), ctypes.c_double(h), ctypes.c_int(1))
            done, last = ctypes.c_int(0), ctypes.c_double(math.nan)
            if st != 0:
                assert self.raw("GetBooleanStatus", ctypes.c_int(3), ctypes.byref(done)) == 0  # fmi2Terminated
                assert self.raw("GetRealStatus", ctypes.c_int(2), ctypes.byref(last)) == 0  # fmi2LastSuccessfulTime
            return st, bool(done.value), last.value
        event, term, early, last = (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double())
        st = self.raw("DoStep", ctypes.c_double(t), ctypes.c_double(h), ctypes.c_bool(True), ctypes.byref(event),
                      ctypes.byref(term), ctypes.byref(early), ctypes.byref(last))
        return st, term.value, last.value

    def free(self) -> None:
        self.fmu.freeInstance()


def _run_loop(path: Path, fmi: str, sets: dict[str, float], stop: float):
    """Every communication point's outputs, as the master records them (the last row after a
    step that ends the run), and how the run ended."""
    lp = _Loop(path, fmi)
    names = [n for n, v in lp.vars.items() if v.causality == "output"]
    assert lp.start(sets) == 0, lp.log
    rows, end, n = [], None, round(stop / H)
    for k in range(n + 1):
        t = k * H
        rows.append([t, *lp.get(names)])
        if k == n:
            break
        st, done, last = lp.step(t, H)
        if st != 0 or done:
            rows.append([(k + 1) * H, *lp.get(names)])
            end = (st, done, last, list(lp.log))
            break
    lp.free()
    return ["time", *names], np.array(rows), end


@pytest.mark.parametrize("kind,fmi", CASES)
def test_loop_fmu_has_the_interface_of_its_parts(built, kind, fmi):
    """fmpy.validate_fmu: 0 problems; every variable is the plant's or the controller's, named
    ``plant.<name>`` / ``controller.<name>``, with its unit, description, causality, variability,
    start and range, without the inputs the loop connects; the torque depends on dth_w_ref only
    (the plant's outputs on no input), at the start also on what the plant's initial measurement
    depends on; a standalone FMU: no execution tool, the sources inside."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = _loop(kind, fmi)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    got = {v.name: v for v in md.modelVariables}
    parts = {p: {v.name: v for v in read_model_description(str(standalone_dir(DEFAULT_OUT, fmi)
                                                                  / f"{model_name(k)}.fmu")).modelVariables}
             for p, k in (("plant", PLANT), ("controller", kind))}
    expected = [f"{p}.{n}" for p, vs in parts.items() for n in vs if (p, n) not in loop_connections()
                and n != "time"] + (["time"] if fmi == "3.0" else [])
    assert list(got) == expected == [v.name for _, _, v in loop_variables(kind, fmi)]
    for name, v in got.items():
        if name == "time":
            continue
        part, _, own = name.partition(".")
        w = parts[part][own]
        for attr in ("unit", "description", "causality", "variability", "start", "min", "max", "type"):
            assert getattr(v, attr) == getattr(w, attr), (name, attr)
    assert {n for n, v in got.items() if v.causality == "output"} == set(exposed_units(kind))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in md.outputs}
    assert deps.pop("controller.tau") == deps.pop(f"controller.{REGISTRY[kind].diagnostic.name}") == \
        ["controller.dth_w_ref"]
    assert all(d == [] for d in deps.values()), deps
    knowns = {n for n, v in got.items() if v.causality in ("parameter", "input")}  # (not a fixed design's constants)
    for u in [*md.outputs, *md.initialUnknowns]:
        assert {d.name for d in u.dependencies} <= knowns, u.variable.name
    init = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert {"plant.th_b0", "plant.noise_on", "controller.dth_w_ref"} <= init["controller.tau"]  # through the plant
    assert md.coSimulation.needsExecutionTool is False
    with zipfile.ZipFile(path) as z:
        assert {"sources/model.c", "sources/mw_loop.h", "sources/mw_plant.h", "sources/mw_controller.h"} <= \
            set(z.namelist())


@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("kind,fmi", CASES)
def test_loop_fmu_equals_the_masters_run_bit_for_bit(built, kind, fmi, scenario):
    """Every output at every communication point equals the master's run of
    plant_<kind>_standalone.ssp (0.0 difference), also the row of a fall; a fall ends the run as
    the standalone plant's does (FMI 2.0: Discard, fmi2Terminated true; FMI 3.0:
    terminateSimulation) with the plant's message."""
    stop, sets = SCENARIOS[scenario]
    ref = _master(kind, scenario)
    head, rows, end = _run_loop(_loop(kind, fmi), fmi, sets, stop)
    assert len(rows) == len(ref.data), (len(rows), len(ref.data), ref.status, end)
    for i, name in enumerate(head):
        theirs = ref[name] if name != "time" else ref["time"]
        ours = rows[:, i]
        if ref.status == "fallen" and name.startswith("controller."):  # the master's fall row: NaN there
            ours, theirs = ours[:-1], theirs[:-1]
        np.testing.assert_array_equal(ours, theirs, err_msg=name)
    assert np.ptp(ref["plant.th_w"]) > 0.05  # the loop moves
    if scenario == "fall":
        assert ref.status == "fallen" and end is not None, (ref.status, end)
        st, done, _, log = end
        assert done and rows[-1][head.index("plant.fallen")] == 1.0
        assert st in ((2,) if fmi == "2.0" else (0, 2)), st  # FMI 3.0: OK once the plant's fall says so
        assert any("the body fell" in m for _, m in log), log
    else:
        assert (ref.status == "fallen") == (end is not None), (ref.status, end)


def _host_table(head: list[str], rows: np.ndarray) -> dict[str, np.ndarray]:
    return {h: rows[:, i] for i, h in enumerate(head)}


def _compare(table: dict[str, np.ndarray], ref, rtol: float) -> float:
    """Largest difference of every output from the master's run at the same times, relative to
    the column's largest magnitude."""
    idx = np.rint(np.asarray(table["time"]) / H).astype(int)
    np.testing.assert_allclose(ref["time"][idx], table["time"], rtol=0, atol=1e-12)
    worst = 0.0
    for name, col in table.items():
        if name == "time":
            continue
        a, b = np.asarray(col, dtype=float), ref[name][idx]
        rel = np.abs(a - b) / max(float(np.max(np.abs(b))), np.finfo(float).tiny)
        worst = max(worst, float(np.max(np.where(a == b, 0.0, rel))))
    assert worst <= rtol, worst
    return worst


FMUSIM_RTOL = 1e-10
"""fmusim steps from its own communication points (the step size it passes is the difference of
two of them, 1 ms to a few ulps, and its times differ from the master's t0 + k h in the last bit)
and writes 16 significant digits: 3 s of Table III differ from the master's run by 3.9e-14 of a
column's largest magnitude (measured, both FMI versions); an FMU that coupled differently (a step
of delay, the wrong initial exchange) is off by far more."""
CLEAN = ("smc1", "table3")  # a run without a fall: the FMU logs nothing


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_fmusim_runs_the_loop_fmu(built, fmi, tmp_path):
    """fmusim (Reference FMUs), 3 s at 1 ms, Table III on: exit 0, no message, every row and the
    master's numbers to the CSV's precision."""
    tool = _host_tool("fmusim")
    kind, scenario = CLEAN
    stop, sets = SCENARIOS[scenario]
    out = tmp_path / "fmusim.csv"
    starts = [a for k, v in sets.items() for a in ("--start-value", k, repr(v))]
    r = subprocess.run([str(tool), "--interface-type", "cs", "--stop-time", str(stop), "--output-interval", str(H),
                        *starts, "--log-fmi-calls", "--output-file", str(out), str(_loop(kind, fmi))],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path, env={"PATH": "/nonexistent"})
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert not re.search(r"(?i)\b(error|warning|discard)\b", r.stdout + r.stderr), (r.stdout + r.stderr)[-3000:]
    head, rows = _csv(out)
    assert set(head) == {"time", *exposed_units(kind)} and len(rows) == round(stop / H) + 1
    print(f"fmusim FMI {fmi}: largest difference from the master, relative to each column's largest magnitude: "
          f"{_compare(_host_table(head, rows), _master(kind, scenario), FMUSIM_RTOL):.3g}")


def _fmucheck(path: Path, tmp_path: Path, stop: float) -> tuple[str, Path]:
    tool = _host_tool("fmuCheck")
    out, log = tmp_path / "check.csv", tmp_path / "check.log"
    r = subprocess.run([str(tool), "-k", "cs", "-l", "3", "-h", str(H), "-s", str(stop), "-n", str(round(stop / H)),
                        "-o", str(out), "-e",
                        str(log), str(path)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    text = log.read_text()
    assert r.returncode == 0, text[-3000:] + r.stderr
    counts = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", text)
    assert counts and counts.groups() == ("0", "0"), text[-3000:]
    return text, out


def test_compliance_checker_runs_the_loop_fmu_cleanly(built, tmp_path):
    """fmuCheck -k cs (FMI 2.0), 2 s at 1 ms (its defaults: Table III on, no push yet): exit 0,
    0 warnings and 0 errors, no message of the FMU, the master's numbers to every bit."""
    kind = CLEAN[0]
    text, out = _fmucheck(_loop(kind, "2.0"), tmp_path, 2.0)
    assert re.search(r"FMU reported:\s*0 warning\(s\) and error\(s\)", text), text[-3000:]
    head, rows = _csv(out)
    assert set(head) == {"time", *exposed_units(kind)}
    ref = _master(kind, "table3")  # the push starts at 1 s there: compare the rows before it
    table = {h: c[rows[:, 0] < 1.0] for h, c in _host_table(head, rows).items()}
    assert len(table["time"]) > 900
    _compare(table, ref, 0.0)


def test_compliance_checker_sees_the_fall_as_the_plants(built, tmp_path):
    """fmuCheck over the paper's SMC2 run (defaults, 5 s): the fall at 3.894 s is the FMU's one
    Discard (its message the plant's), 0 checker warnings and 0 errors."""
    text, _ = _fmucheck(_loop("smc2", "2.0"), tmp_path, 5.0)
    fmu_lines = re.findall(r"^\s*\[FMU\]\[(\w+)\].*$", text, re.M)
    assert fmu_lines == ["logStatusDiscard"], text[-3000:]
    assert "the body fell (|th_b| >= 90 deg) at t = 3.894 s" in text


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_loop_fmu_linux_library_needs_glibc_2_17_libc_and_libm_only(built, fmi, tmp_path):
    """Every loop FMU's linux64 library: no symbol version newer than GLIBC_2.17, and it needs
    libc and libm only (as the other standalone FMUs)."""
    for kind in KINDS:
        lib = _library(_loop(kind, fmi), "linux64", tmp_path)
        assert elf_versions.too_new(lib, (2, 17)) == {}, lib
        assert set(elf_versions.read_versions(lib).needs) <= {"libc.so.6", "libm.so.6"}


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_under_wine_the_loop_dll_steps_to_its_linux_librarys_numbers(built, wine, win_host, native_host, fmi,
                                                                     tmp_path):
    """Each loop FMU's win64 DLL under wine (tests/win_host.c), 1 s at 1 ms, twice in one process,
    every disturbance on (the push at 0.2 .. 0.6 s), against its linux64 library in the same host
    compiled natively: the same rows within 1e-12 of each column's largest magnitude (the
    Windows C library may round sin, cos, exp differently in the last bit)."""
    from fmpy import read_model_description

    worst = 0.0
    for kind in KINDS:
        fmu = _loop(kind, fmi)
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outs = ",".join(str(vr[n]) for n, v in exposed_units(kind).items() if n != "plant.fallen")
        sets = f"{vr['plant.tau1_t_on']}=0.2,{vr['plant.tau1_t_off']}=0.6"
        tables = {}
        for platform, host, env in (("win64", win_host, wine), ("linux64", native_host, None)):
            lib = _library(fmu, platform, tmp_path / platform)
            name = _windows_path(lib) if platform == "win64" else str(lib)
            cmd = [_need("wine", "to run the win64 binaries"), str(host)] if platform == "win64" else [str(host)]
            r = subprocess.run([*cmd, fmi[0], name, "", md.guid, "2", "1.0", str(H), sets, outs],
                               capture_output=True, text=True, env=env, timeout=300)
            tables[platform] = _rows(r, 2)
        (win, win_stop), (lin, lin_stop) = tables["win64"], tables["linux64"]
        assert win_stop == lin_stop and win.shape == lin.shape and len(lin) > 500, (kind, win_stop, win.shape)
        assert np.ptp(lin[:, 1:], axis=0).max() > 0
        scale = np.maximum(np.abs(lin).max(axis=0), np.finfo(float).tiny)
        rel = float((np.abs(win - lin) / scale).max())
        assert rel <= 1e-12, (kind, rel)
        worst = max(worst, rel)
    print(f"FMI {fmi}: largest relative difference win64 - linux64 of the loop FMUs: {worst:.3g}")


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_loop_fmu_refuses_bad_references_sizes_and_values_with_a_message(built, fmi):
    """Through the shared instance layer: an undeclared value reference, (FMI 3.0) a count of values
    that is not the count of references, a NaN parameter and a NaN input are refused (Error, or
    Discard for the step) with a message that names them; nothing crashes."""
    lp = _Loop(_loop("smc2", fmi), fmi)
    n = len(lp.vars)
    bad = (ctypes.c_uint32 * 1)(n + 7)
    out = (ctypes.c_double * 2)()
    one, two = ctypes.c_size_t(1), ctypes.c_size_t(2)
    st = lp.raw("GetReal", bad, one, out) if fmi == "2.0" else lp.raw("GetFloat64", bad, one, out, one)
    assert st == 3 and f"unknown value reference {n + 7}" in lp.log[-1][1], lp.log
    if fmi == "3.0":
        ok = (ctypes.c_uint32 * 1)(lp.vars["plant.th_b"].valueReference)
        assert lp.raw("GetFloat64", ok, one, out, two) == 3 and "1 value references but 2 values" in lp.log[-1][1]
    st = lp.start({"plant.alpha": math.nan})
    assert st == 3 and any("plant.alpha" in m and "nan" in m for s, m in lp.log if s >= 2), lp.log
    lp.free()
    lp = _Loop(_loop("smc2", fmi), fmi)
    assert lp.start({}) == 0
    st = lp.set("controller.dth_w_ref", math.nan)  # refused here, or by the next step
    if st == 0:
        st, _, _ = lp.step(0.0, H)
    assert st >= 2 and any("controller.dth_w_ref" in m for _, m in lp.log), lp.log
    lp.free()


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_loop_fmu_outputs_in_initialization_mode_and_its_state_round_trip(built, fmi):
    """In Initialization Mode every output is already its value after initialization (the torque
    of the initial measurement too); an FMU state taken at 0.5 s, serialized and read back, and
    set after the run went on, gives the same rows again; a corrupt serialized state is refused
    with a message."""
    lp = _Loop(_loop("smc1", fmi), fmi)
    f = lp.fmu
    names = [n for n, v in lp.vars.items() if v.causality == "output"]
    if fmi == "2.0":
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
    else:
        f.enterInitializationMode(startTime=0.0)
    assert lp.set("plant.th_b0", -0.1) == 0
    during = lp.get(names)
    assert lp.raw("ExitInitializationMode") == 0
    assert lp.get(names) == during and during[names.index("controller.tau")] != 0.0

    def rows(k0: int, k1: int) -> list[list[float]]:
        out = []
        for k in range(k0, k1):
            out.append(lp.get(names))
            assert lp.step(k * H, H)[0] == 0
        return out

    rows(0, 500)
    data = f.serializeFMUState(f.getFMUState())
    first = rows(500, 1000)
    f.setFMUState(f.deserializeFMUState(data))
    assert rows(500, 1000) == first
    corrupt = bytearray(data)
    corrupt[len(corrupt) // 2] ^= 0xFF
    with pytest.raises(Exception):
        f.deserializeFMUState(bytes(corrupt))
    assert "corrupt serialized state" in lp.log[-1][1], lp.log
    lp.free()


def test_a_loop_with_more_variables_than_one_state_holds_gets_no_loop_fmu_and_says_why(built, monkeypatch,
                                                                                      tmp_path):
    """A controller whose loop would not fit one standalone FMU's value table (MW_MAXV): no loop
    FMU, and the build table's note says why (not a C compiler's error)."""
    from mwip_fmi.fmu.build import fmu_path
    from mwip_fmi.fmu.loop import build_loop
    from mwip_fmi.fmu.standalone import generate

    monkeypatch.setattr(generate, "max_variables", lambda: 40)
    info = build_loop(REGISTRY["smc1"], fmu_path(PLANT), fmu_path("smc1"), tmp_path, "2.0")
    assert info.path is None and not any(tmp_path.iterdir())
    assert "more than the 40 one standalone FMU's state holds (MW_MAXV" in info.note, info.note


@pytest.mark.parametrize("kind", ["smc2", "lqr"])
def test_fuzz_random_call_sequences_on_the_loop_fmu_under_sanitizers(built, kind, tmp_path):
    """The standalone FMUs' fuzzer (tests/standalone_fuzz.c: wrong order, NULL pointers, bad value
    references, NaN and infinite values, bad steps, foreign and corrupt states) on the loop FMU's
    sources under AddressSanitizer and UBSan: no crash, no report, every refused call an Error
    with a message (the LQR's: a fixed design, its constants refused too)."""
    from test_standalone_hosts import fuzz

    print(kind, fuzz(_loop(kind, "2.0"), tmp_path))


def test_valgrind_memcheck_on_the_loop_fmu(built, tmp_path):
    """tests/standalone_host.c under valgrind on MwipLoop_smc2's linux64 library, no PATH:
    instantiate, 300 steps, FMU state get / serialize / de-serialize / set, free, dlclose, and
    again: no memory error, no leak."""
    import shutil

    from fmpy import read_model_description

    from mwip_fmi.fmu.runtime import compiler, fmi_include

    valgrind, cc = shutil.which("valgrind"), compiler()
    if valgrind is None or cc is None:
        pytest.skip("valgrind or a C compiler is not installed")
    host = tmp_path / "host"
    subprocess.run([cc, "-O1", "-g", f"-I{fmi_include()}", str(Path(__file__).parent / "standalone_host.c"), "-o",
                    str(host), "-ldl"], check=True)
    fmu = _loop("smc2", "2.0")
    r = subprocess.run([valgrind, "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=all",
                        "--show-leak-kinds=definite,indirect,possible", "-q", str(host),
                        str(_library(fmu, "linux64", tmp_path)), read_model_description(str(fmu)).guid, "300"],
                       capture_output=True, text=True, timeout=300, env={"PATH": "/nonexistent"})
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr[-3000:]
    assert len(r.stdout.splitlines()) == 2  # the run and the reload
