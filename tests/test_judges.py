"""Importers nobody here wrote, as judges of the archives (issue 21.5): Ecos' Python API, also
with each FMU in its own proxyfmu process, and OMSimulator's CLI and Python API.  Each is built
or installed into ~/.cache by .ci/run (../shared/tools/<host>/build.sh); a test skips with the
reason when its host is not there."""
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import ensure_built, fmu_path, ssp_path

from mwip_fmi.cosim import run

CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
ECOS_PYTHON = CACHE / "ecos" / "bin" / "python"
OMS = CACHE / "omsimulator" / "bin"
FMIS = ("2.0", "3.0")
STOP = 1.0
H = 1e-3

# Ecos' Python API: init, then step by step, reading every signal after each step (full doubles)
ECOS_DRIVER = r"""
import json, sys
from ecospy import EcosSimulation, EcosSimulationStructure
ssp, plant, controller, stop, h = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
if plant:  # each FMU in its own proxyfmu process, connected as in the SSD
    ss = EcosSimulationStructure()
    ss.add_model("plant", "proxyfmu://localhost?file=" + plant)
    ss.add_model("controller", "proxyfmu://localhost?file=" + controller)
    for a in ("th_w", "th_b", "dth_w", "dth_b"):
        ss.make_real_connection("plant::" + a + "_meas", "controller::" + a)
    ss.make_real_connection("controller::tau", "plant::tau")
    sim = EcosSimulation(structure=ss, step_size=h)
else:
    sim = EcosSimulation(ssp_path=ssp, step_size=h)
sim.init()
rows = []
def rec():
    rows.append([sim.get_real(s) for s in ("plant::th_b", "plant::dth_w", "controller::tau")])
rec()
for _ in range(int(round(stop / h))):
    sim.step(1)
    rec()
sim.terminate()
sim.free()
print("ECOS-ROWS " + json.dumps(rows))
"""


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def _ecos(args: list[str], tmp_path) -> np.ndarray:
    if not ECOS_PYTHON.exists():
        pytest.skip(f"Ecos is not installed ({ECOS_PYTHON}; .ci/run installs it with ../shared/tools/ecos/build.sh)")
    script = tmp_path / "ecos_driver.py"
    script.write_text(ECOS_DRIVER)
    r = subprocess.run([str(ECOS_PYTHON), str(script), *args, str(STOP), str(H)], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    line = next(x for x in r.stdout.splitlines() if x.startswith("ECOS-ROWS "))
    return np.array(json.loads(line.split(" ", 1)[1]))


def _assert_jacobi(theirs: np.ndarray, fmi: str) -> None:
    """Bit for bit our Jacobi with its initial exchange (Ecos reads the outputs the FMUs compute
    in Initialization Mode); its controller's tau read after a step is the torque of the next."""
    ours = run(ssp_path("plant_lqr", fmi=fmi), stop=STOP, algorithm="jacobi", progress=False)
    mine = np.column_stack([ours["plant.th_b"], ours["plant.dth_w"], ours["controller.tau"]])
    assert theirs.shape == mine.shape
    np.testing.assert_array_equal(theirs[:, :2], mine[:, :2])
    np.testing.assert_array_equal(theirs[:-1, 2], mine[1:, 2])
    without = run(ssp_path("plant_lqr", fmi=fmi), stop=STOP, algorithm="jacobi", initial_exchange=False,
                  progress=False)
    assert not np.array_equal(theirs[:, 0], without["plant.th_b"])  # the coupling is told apart


@pytest.mark.parametrize("fmi", FMIS)
def test_ecos_python_api_equals_our_jacobi_bit_for_bit(fmi, tmp_path):
    _assert_jacobi(_ecos([str(ssp_path("plant_lqr", fmi=fmi)), "", ""], tmp_path), fmi)


@pytest.mark.parametrize("fmi", FMIS)
def test_ecos_per_process_execution_equals_our_jacobi_bit_for_bit(fmi, tmp_path):
    """proxyfmu: each FMU in a process of its own, the same numbers."""
    _assert_jacobi(_ecos(["", str(fmu_path("plant", fmi=fmi)), str(fmu_path("lqr", fmi=fmi))], tmp_path), fmi)


OMS_RTOL = 1e-10
"""OMSimulator's CSV has 12 significant digits (rounding <= 5e-12 relative): 20 times that."""
OMS_SYSTEMS = ["plant_lqr", "plant_smc1", "plant_smc2", "plant_pid"]
"""The FMI 2.0 archives.  The FMI 3.0 ones do not initialize in OMSimulator v3.0.0-114: its FMI 3.0
reader looks for <InitialUnknowns> (the FMI 2.0 element) instead of FMI 3.0's <InitialUnknown>
(src/OMSimulatorLib/Values.cpp), so it takes every output to depend on every input, finds an
algebraic loop and fails in KINSOL for want of directional derivatives: a bug of that host."""


def _oms(name: str) -> Path:
    exe = OMS / name
    if not exe.exists():
        pytest.skip(f"OMSimulator is not built ({exe}; .ci/run builds it with ../shared/tools/omsimulator/build.sh)")
    return exe


def _oms_rows(csv: Path) -> dict[str, np.ndarray]:
    """The CSV's columns by short name (plant.th_b), one row per time: the last of the two
    OMSimulator writes (after the input update)."""
    head = [h.strip().strip('"') for h in csv.read_text().splitlines()[0].split(",")]
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    last = np.r_[np.diff(data[:, 0]) != 0, True]
    return {".".join(h.split(".")[-2:]) if h != "time" else h: data[last, i] for i, h in enumerate(head)}


def _assert_gauss_seidel(theirs: dict[str, np.ndarray], system: str | Path) -> None:
    """``theirs`` is the master's Gauss-Seidel run of ``system`` (a name, or an archive's path)."""
    ours = run(system if isinstance(system, Path) else ssp_path(system), stop=STOP, progress=False)
    assert len(theirs["time"]) == len(ours["time"])
    np.testing.assert_allclose(theirs["time"], ours["time"], rtol=0, atol=1e-12)
    for name in ("plant.th_w", "plant.th_b", "plant.dth_w", "plant.dth_b", "controller.tau"):
        np.testing.assert_allclose(theirs[name], ours[name], rtol=OMS_RTOL, atol=0, err_msg=name)


@pytest.mark.parametrize("system", OMS_SYSTEMS)
def test_omsimulator_cli_equals_our_gauss_seidel_without_an_algebraic_loop(system, tmp_path):
    exe = _oms("OMSimulator")
    csv = tmp_path / "out.csv"
    r = subprocess.run([str(exe), str(ssp_path(system)), f"--stopTime={STOP}", f"--stepSize={H}",
                        f"--intervals={round(STOP / H)}", f"--resultFile={csv}"], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "error:" not in log, log[-3000:]
    assert "Alg. loop" not in log  # every dependency declared: nothing to solve at initialization
    _assert_gauss_seidel(_oms_rows(csv), system)


@pytest.mark.parametrize("system", [f"{s}_fmi3" for s in OMS_SYSTEMS])
def test_omsimulator_cli_runs_the_fmi3_archives_with_its_workaround(system, tmp_path):
    """The FMI 3.0 archives, with OMSimulator's own switch --directionalDerivatives=false: its FMI 3.0
    reader still misses the dependencies (see OMS_SYSTEMS), so it reports the spurious loop and
    solves it without directional derivatives; the numbers are the master's Gauss-Seidel all the same."""
    exe = _oms("OMSimulator")
    csv = tmp_path / "out.csv"
    r = subprocess.run([str(exe), str(ssp_path(system)), f"--stopTime={STOP}", f"--stepSize={H}",
                        f"--intervals={round(STOP / H)}", f"--resultFile={csv}", "--directionalDerivatives=false"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "error:" not in log, log[-3000:]
    _assert_gauss_seidel(_oms_rows(csv), system)


OMS_DRIVER = r"""
import sys
from OMSimulator import SSP
ssp, out, stop, h = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
for k in (1, 2):  # twice in one process, as a tool's second run
    model = SSP(ssp)
    im = model.instantiate()
    im.setResultFile(f"{out}{k}.csv")
    im.setStopTime(stop)
    im.setFixedStepSize(h)
    im.setLoggingInterval(h)
    im.initialize()
    im.simulate()
    im.terminate()
    im.delete()
    del model
print("OMS-DONE")
"""


def test_omsimulator_python_api_equals_our_gauss_seidel_twice(tmp_path):
    exe = _oms("omspython")
    script = tmp_path / "oms_driver.py"
    script.write_text(OMS_DRIVER)
    r = subprocess.run([str(exe), str(script), str(ssp_path("plant_smc2")), str(tmp_path / "run"), str(STOP), str(H)],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "OMS-DONE" in r.stdout and "error:" not in log, log[-3000:]
    assert "Alg. loop" not in log
    first, second = (_oms_rows(tmp_path / f"run{k}.csv") for k in (1, 2))
    _assert_gauss_seidel(first, "plant_smc2")
    for name in first:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)
