"""A fall that hosts can live with (issue 21.3): stop (the default) ends the run cleanly in FMI
2.0 and 3.0, hold (``fall_action = 1``) keeps every step OK with the body lying still.  The stop
case of every FMU family (the statuses, fmpy simulate, fmusim) is in tests/test_conformance.py."""
import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Boolean, fmi2Real
from fmpy.fmi3 import FMU3Slave
from helpers import ensure_built, fmu_path

from mwip_fmi.core.params import FALL_ACTIONS, SPECS
from mwip_fmi.fmu.interface import variables

FMIS = ("2.0", "3.0")
H = 1e-3
FALLING = {"noise_on": False, "th_b0": 1.5}  # tau = 0: the body falls within a second
FMUSIM = Path(os.environ.get("HOME", "~")).expanduser() / ".cache" / "fmi-hosts" / "bin" / "fmusim"
HOLD = FALL_ACTIONS.index("hold")


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def test_fall_action_comes_from_the_specs_with_its_description():
    spec = SPECS["fall_action"]
    var = next(v for v in variables("plant") if v.name == "fall_action")
    assert (var.kind, var.start, var.min, var.max) == ("Integer", 0, 0, len(FALL_ACTIONS) - 1)
    assert FALL_ACTIONS[spec.default] == "stop"
    assert "0 = stop" in var.description and "1 = hold" in var.description


class Plant:
    """The plant FMU in fmpy's own slave classes, stepped by hand (no master of this project)."""

    def __init__(self, fmi: str, tmp_path, **sets):
        path = str(fmu_path("plant", fmi=fmi))
        md = read_model_description(path)
        self.fmi3 = fmi == "3.0"
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.f = cls(guid=md.instantiationToken if self.fmi3 else md.guid,
                     unzipDirectory=extract(path, str(tmp_path / f"plant{fmi}")),
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
        self.f.instantiate()
        if self.fmi3:
            self.f.enterInitializationMode(startTime=0.0)
        else:
            self.f.setupExperiment(startTime=0.0)
            self.f.enterInitializationMode()
        for k, v in {**FALLING, **sets}.items():
            if isinstance(v, bool):
                self.f.setBoolean([self.vr[k]], [v])
            elif isinstance(v, int):
                (self.f.setInt32 if self.fmi3 else self.f.setInteger)([self.vr[k]], [v])
            else:
                (self.f.setFloat64 if self.fmi3 else self.f.setReal)([self.vr[k]], [v])
        self.f.exitInitializationMode()

    def state(self) -> tuple:
        get = self.f.getFloat64 if self.fmi3 else self.f.getReal
        return (*get([self.vr[n] for n in ("th_w", "th_b", "dth_w", "dth_b")]),
                bool(self.f.getBoolean([self.vr["fallen"]])[0]))

    def step(self, t: float):
        """(status, terminate, last successful time) of doStep(t, H), fmpy's checks bypassed."""
        if self.fmi3:
            flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
            status = self.f.dll.fmi3DoStep(self.f.component, ctypes.c_double(t), ctypes.c_double(H), True,
                                           *(ctypes.byref(x) for x in flags))
            return status, flags[1].value, flags[3].value
        status = self.f.dll.fmi2DoStep(self.f.component, fmi2Real(t), fmi2Real(H), fmi2Boolean(1))
        term, last = fmi2Boolean(), fmi2Real()
        if status == 2:  # fmi2GetXStatus is for a step that did not complete
            assert self.f.dll.fmi2GetBooleanStatus(self.f.component, 3, ctypes.byref(term)) == 0  # fmi2Terminated
            assert self.f.dll.fmi2GetRealStatus(self.f.component, 2, ctypes.byref(last)) == 0  # LastSuccessfulTime
        return status, bool(term.value), last.value

    def close(self) -> None:
        self.f.terminate()
        self.f.freeInstance()


def _until_fall(p: Plant):
    for k in range(2000):
        t = k * H
        status, term, last = p.step(t)
        if status != 0 or term or p.state()[-1]:
            return k, t, status, term, last
    raise AssertionError("the body did not fall")


@pytest.mark.parametrize("fmi", FMIS)
def test_fall_action_hold_lies_still_and_every_step_is_ok(fmi, tmp_path):
    stop = Plant(fmi, tmp_path / "stop")
    k_stop, _, _, _, _ = _until_fall(stop)
    fell = stop.state()
    stop.close()
    p = Plant(fmi, tmp_path, fall_action=HOLD)
    k, t, status, term, _ = _until_fall(p)
    assert (k, status, term) == (k_stop, 0, False)
    assert p.state() == fell  # the fall step itself is the same in both modes
    th_w, th_b = fell[:2]
    for j in range(1, 50):
        status, term, _ = p.step(t + j * H)
        assert (status, term) == (0, False)
        assert p.state() == (th_w, th_b, 0.0, 0.0, True)  # at rest where it fell, still fallen
    p.close()


def _fmusim():
    exe = shutil.which("fmusim") or (str(FMUSIM) if FMUSIM.exists() else None)
    if exe is None:
        pytest.skip("fmusim not found (.ci/run builds it into ~/.cache/fmi-hosts)")
    return exe


def test_master_fall_rows_and_message_are_the_same_in_fmi2_and_fmi3():
    """The master reads FMI 3.0's fmi3OK + terminateSimulation as the end of the run, with the
    plant's own message (no extra "asked to terminate" entry) and the rows of FMI 2.0's Discard."""
    from helpers import ssp_path

    from mwip_fmi.cosim import run

    sets = {"plant.noise_on": "false", "plant.th_b0": "1.5"}
    a, b = (run(ssp_path("plant_smc1", fmi=v), set=sets, stop=2.0, progress=False) for v in FMIS)
    assert a.status == b.status == "fallen"
    assert a.message == b.message and "the body fell" in a.message and "terminate" not in b.message
    assert a.stop_time == b.stop_time
    for name in a.data.dtype.names:
        np.testing.assert_array_equal(a.data[name], b.data[name], err_msg=name)


@pytest.mark.parametrize("fmi", FMIS)
def test_fmusim_with_fall_action_hold_runs_to_the_stop_time(fmi, tmp_path):
    """hold: fmusim never sees a refused step; after the fall every row shows the body at rest
    where it fell, with fallen true."""
    exe = _fmusim()
    out = tmp_path / "out.csv"
    starts = [a for k, v in {**FALLING, "fall_action": HOLD}.items()
              for a in ("--start-value", k, str(v).lower())]
    r = subprocess.run([exe, "--interface-type", "cs", "--stop-time", "2", "--output-interval", str(H),
                        *starts, "--output-file", str(out), str(fmu_path("plant", fmi=fmi))],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = np.genfromtxt(out, delimiter=",", names=True)
    assert len(rows) == 2001 and rows["time"][-1] == pytest.approx(2.0)
    k = int(np.argmax(rows["fallen"] == 1))
    assert 10 < k < 1000 and np.all(rows["fallen"][k:] == 1)
    after = rows[k + 1:]
    assert np.all(after["th_b"] == rows["th_b"][k]) and np.all(after["dth_b"] == 0.0)


FALLING_SETS = {f"plant.{k}": str(v).lower() for k, v in {**FALLING, "fall_action": HOLD}.items()}
"""The SMC1 loop's plant falling within 2 s, with fall_action = hold (the run goes on)."""


@pytest.mark.parametrize("loop", ["c", "python"])
@pytest.mark.parametrize("family", ["pythonfmu", "standalone"])
@pytest.mark.parametrize("fmi", FMIS)
def test_the_master_records_fallen_from_the_fall_on_with_fall_action_hold(fmi, family, loop, monkeypatch):
    """`fallen` is a held output (HeldOutputs: the master reads it only after a step that is refused
    or in which the FMU logs a message); with hold the fall's step is OK and says the fall as a
    Warning, so the master reads `fallen` there: true in every row from the first with |th_b| >=
    90 deg on, false before (it stayed false before the master read held outputs after such a step)."""
    from mwip_fmi.cosim import run
    from mwip_fmi.fmu import standalone
    from mwip_fmi.fmu.build import DEFAULT_OUT, ssp_path

    monkeypatch.setenv("MWIP_FMI_LOOP", loop)
    path = ssp_path("plant_smc1", fmi=fmi) if family == "pythonfmu" else standalone.ssp_path("plant_smc1", DEFAULT_OUT, fmi)
    r = run(path, set=FALLING_SETS, stop=2.0, progress=False)
    assert r.status == "completed" and r.settings["loop"].lower().startswith(loop), (r.status, r.settings["loop"])
    fallen, down = r.data["plant.fallen"] == 1.0, np.abs(r.data["plant.th_b"]) >= np.pi / 2
    assert 10 < down.sum() < len(down) - 100, down.sum()
    assert np.array_equal(fallen, down) and np.all(fallen[int(np.argmax(fallen)):]), (fallen.sum(), down.sum())


@pytest.mark.parametrize("fmi", FMIS)
def test_the_loop_fmu_run_alone_records_fallen_from_the_fall_on_with_fall_action_hold(fmi):
    """The same for the closed loop as one FMU (its held output is plant.fallen), run alone."""
    from mwip_fmi.cosim.single import run_fmu
    from mwip_fmi.fmu.build import DEFAULT_OUT

    fmu = DEFAULT_OUT / "fmus" / "loop" / ("fmi3" if fmi == "3.0" else "") / "MwipLoop_smc1.fmu"
    r = run_fmu(fmu, set=FALLING_SETS, stop=2.0, progress=False)
    fallen = r.data["MwipLoop_smc1.plant.fallen"] == 1.0
    down = np.abs(r.data["MwipLoop_smc1.plant.th_b"]) >= np.pi / 2
    assert r.status == "completed" and 10 < down.sum() < len(down) - 100, (r.status, down.sum())
    assert np.array_equal(fallen, down)
