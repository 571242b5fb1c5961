"""The FMI 3.0 FMUs: standards-clean, the FMI 2.0 interface, the same numbers, mixed systems."""
import ctypes
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from helpers import QUIET, ensure_built, fmu_path, initialized_plant, ssp_path

from mwip_fmi.core.controllers import SMC1
from mwip_fmi.core.params import DisturbanceParams
from mwip_fmi.cosim import CosimError, run
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.cosim.info import describe
from mwip_fmi.fmu.build import bundled_core, core_id, slaves
from mwip_fmi.fmu.glue3 import TYPES
from mwip_fmi.studies.reference import simulate

KINDS = list(slaves())
CONTROLLERS = [k for k in KINDS if k != "plant"]  # every registered controller
# Table III with the tau1 pulse moved into the short runs, so every disturbance acts
DISTURBED = {"plant.tau1_t_on": "0.5", "plant.tau1_t_off": "0.7", "plant.seed": "11"}
FMUSIM = Path(os.environ.get("HOME", "~")).expanduser() / ".cache" / "fmi-hosts" / "bin" / "fmusim"


def fmu3(kind: str) -> Path:
    return fmu_path(kind, fmi="3.0")


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


@pytest.mark.parametrize("kind", KINDS)
def test_fmi3_fmu_validates_with_zero_problems(kind):
    assert validate_fmu(str(fmu3(kind))) == []


@pytest.mark.parametrize("kind", KINDS)
def test_fmi3_interface_equals_fmi2(kind):
    """Same names, value references, causalities, variabilities, descriptions, units,
    start values (as doubles), ranges, dependencies and default experiment."""
    md2, md3 = (read_model_description(str(p)) for p in (fmu_path(kind), fmu3(kind)))
    assert (md2.fmiVersion, md3.fmiVersion) == ("2.0", "3.0")
    assert (md3.modelName, md3.description, md3.author, md3.version) == \
        (md2.modelName, md2.description, md2.author, md2.version)
    cs = md3.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    e2, e3 = md2.defaultExperiment, md3.defaultExperiment
    for attr in ("startTime", "stopTime", "stepSize"):
        assert float(getattr(e3, attr)) == float(getattr(e2, attr)), attr
    time = [v for v in md3.modelVariables if v.causality == "independent"]
    assert [(v.name, v.unit) for v in time] == [("time", "s")]  # FMI 3.0 requires one
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
    assert list(v3) == list(v2)
    display = {u.name: [d.name for d in u.displayUnits] for u in md3.unitDefinitions}
    for name, a in v2.items():
        b = v3[name]
        assert b.type == TYPES[a.type], name
        for attr in ("valueReference", "causality", "variability", "initial", "description", "unit"):
            assert getattr(b, attr) == getattr(a, attr), (name, attr)
        for attr in ("start", "min", "max"):
            x, y = getattr(a, attr), getattr(b, attr)
            assert (x is None) == (y is None), (name, attr)
            if x is not None and a.type != "Boolean":
                assert float(y) == float(x), (name, attr)
            elif x is not None:
                assert y == x, (name, attr)
        if a.unit in ("rad", "rad/s"):  # angles are shown in degrees
            assert b.displayUnit == {"rad": "deg", "rad/s": "deg/s"}[a.unit] and b.displayUnit in display[a.unit]
    deps = [(u.variable.name, [d.name for d in u.dependencies]) for u in md2.outputs]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md3.outputs] == deps


def test_fmi3_fmu_carries_its_own_core_and_pythonfmu3():
    for kind in KINDS:
        with zipfile.ZipFile(fmu3(kind)) as z:
            names = z.namelist()
        assert bundled_core(fmu3(kind)) == core_id() and f"resources/{core_id()}/fmu/glue3.py" in names
        assert f"resources/mwip_{kind}_fmu3.py" in names and "resources/pythonfmu3/fmi3slave.py" in names
        assert not any(n.startswith(("resources/mwip_fmi/", "resources/pythonfmu/")) for n in names)


def _run(system: str, fmi: str, swap: dict[str, str] | None = None, **kw):
    swaps = [f"{comp}={fmu_path(kind, fmi=v)}" for comp, (kind, v) in (swap or {}).items()]
    return run(ssp_path(system, fmi=fmi), swap=swaps, progress=False, **kw)


def _equal(a, b) -> None:
    assert a.status == b.status and a.stop_time == b.stop_time
    assert a.data.dtype.names == b.data.dtype.names
    for name in a.data.dtype.names:  # bit for bit, NaN where NaN
        np.testing.assert_array_equal(a.data[name], b.data[name], err_msg=name)


@pytest.mark.parametrize("disturbed", [True, False], ids=["table3", "quiet"])
@pytest.mark.parametrize("kind", CONTROLLERS)
def test_fmi3_loop_equals_fmi2_loop_mixed_systems_and_reference(kind, disturbed):
    """The same core behind both versions and the same calls from the master: bit for bit,
    also with an FMI 3.0 plant and an FMI 2.0 controller and the other way round."""
    system = f"plant_{kind}"
    sets = DISTURBED if disturbed else QUIET
    stop = 1.0
    fmi2 = _run(system, "2.0", set=sets, stop=stop)
    _equal(_run(system, "3.0", set=sets, stop=stop), fmi2)
    _equal(_run(system, "2.0", {"plant": ("plant", "3.0")}, set=sets, stop=stop), fmi2)
    _equal(_run(system, "3.0", {"plant": ("plant", "2.0")}, set=sets, stop=stop), fmi2)
    dist = DisturbanceParams(tau1_t_on=0.5, tau1_t_off=0.7, seed=11) if disturbed else \
        DisturbanceParams(damping_random=False, noise_on=False, tau1_on=False)
    ref = simulate(kind, dist=dist, t_stop=stop)
    assert fmi2.status == ref.status == "completed"
    for name in ("th_w", "th_b", "dth_w", "dth_b", "th_b_meas"):  # measured: 0.0
        np.testing.assert_array_equal(fmi2[f"plant.{name}"], ref[f"plant.{name}"], err_msg=name)
    np.testing.assert_array_equal(fmi2["controller.tau"], ref["controller.tau"])
    if disturbed:  # the pulse acted and the noise is on
        assert np.any(fmi2["plant.tau1"] != 0.0) and np.any(fmi2["plant.th_b_meas"] != fmi2["plant.th_b"])


def test_fmi3_start_time_is_honoured():
    """The native runtime passes fmi3EnterInitializationMode's startTime on (pythonfmu3 0.3.4's
    library drops it, and the glue then re-bases the model at the first step): a run from
    t = 1 s equals the FMI 2.0 one and the reference."""
    fmi2 = _run("plant_smc1", "2.0", start=1.0, stop=1.3)
    _equal(_run("plant_smc1", "3.0", start=1.0, stop=1.3), fmi2)
    ref = simulate(SMC1(), t_start=1.0, t_stop=1.3)
    np.testing.assert_array_equal(fmi2["plant.th_b_meas"], ref["plant.th_b_meas"])


def _loop(comps, t0: float, n: int) -> list[tuple]:
    plant, ctrl = comps
    y = plant.getter(["th_w_meas", "th_b_meas", "dth_w_meas", "dth_b_meas"])
    feed, tau, apply = ctrl.setter(["th_w", "th_b", "dth_w", "dth_b"]), ctrl.getter(["tau"]), plant.setter(["tau"])
    states = plant.getter(["th_w", "th_b", "dth_w", "dth_b"])
    rows = []
    for k in range(n):
        t = t0 + k * 1e-3
        feed(y())
        u = tau()
        apply(u)
        rows.append((t, *states(), u[0]))
        assert plant.do_step(t, 1e-3)[0] and ctrl.do_step(t, 1e-3)[0]
    return rows


def _pair(seed: int) -> list[FmuComponent]:
    comps = [FmuComponent("plant", fmu3("plant")), FmuComponent("controller", fmu3("smc2"))]
    for k, v in {"seed": seed, "noise_var_th_b": 1e-5, "noise_var_dth_w": 1e-5, "noise_var_dth_b": 1e-5}.items():
        comps[0].set(k, v)
    for c in comps:
        c.initialize()
    return comps


def test_fmi3_state_save_restore_and_serialize():
    """Noise (RNG) and SMC2's reference integral are hidden state: restoring replays exactly,
    also through the serialized bytes into fresh instances built with another seed."""
    comps = _pair(3)
    _loop(comps, 0.0, 500)
    saved = [c.get_state() for c in comps]
    blobs = [c.serialize(s) for c, s in zip(comps, saved)]
    first = _loop(comps, 0.5, 500)
    for c, s in zip(comps, saved):
        c.set_state(s)
    assert _loop(comps, 0.5, 500) == first
    for c in comps:
        c.free()
    fresh = _pair(999)
    for c, b in zip(fresh, blobs):
        c.set_state(c.deserialize(b))
    assert _loop(fresh, 0.5, 500) == first
    for c in fresh:
        c.free()


def test_fmi3_bad_input_is_discarded_or_refused_by_name_never_fatal():
    plant = FmuComponent("p", fmu3("plant"))
    plant.set("noise_on", False)
    plant.initialize()
    plant.setter(["tau"])([math.nan])
    ok, msg = plant.do_step(0.0, 1e-3)
    assert not ok and "input tau = nan is not finite" in msg and plant.log[-1][0] == "DISCARD"
    ok, msg = plant.do_step(0.0, 0.0)
    assert not ok and "step size" in msg
    plant.setter(["tau"])([0.0])  # still usable
    assert plant.do_step(0.0, 1e-3)[0]
    plant.set("m_b", 100.0)
    assert plant.log[-1][0] == "ERROR" and "parameter m_b is fixed after initialization" in plant.log[-1][1]
    assert plant.getter(["m_b"])() == [310.6]
    bad = FmuComponent("q", fmu3("smc2"))
    bad.set("beta2", 1.0)
    with pytest.raises(CosimError, match="invalid parameter: parameter beta2 = 1"):
        bad.initialize()
    ok, msg = bad.do_step(0.0, 1e-3)
    assert not ok and "parameter beta2" in msg
    assert all(s != "FATAL" for c in (plant, bad) for s, _ in c.log)
    for c in (plant, bad):
        c.free()


def test_fmi3_archives_and_info_show_the_version():
    text = describe(ssp_path("plant_smc2", fmi="3.0"))
    assert "MwipPlant.fmu (FMI 3.0" in text and "MwipSMC2.fmu (FMI 3.0" in text
    assert "FMI 2.0" not in text
    assert "MwipPlant.fmu (FMI 2.0" in describe(ssp_path("plant_smc2"))


def test_model_exchange_only_fmu_is_refused_with_its_version(tmp_path):
    bad = tmp_path / "Me.fmu"
    with zipfile.ZipFile(fmu3("smc1")) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"<CoSimulation ", b"<ModelExchange ")
            dst.writestr(item, data)
    with pytest.raises(CosimError, match=r"Me.fmu has no co-simulation interface \(Model Exchange only\)"):
        FmuComponent("c", bad)


def _host_env(fmu: Path) -> dict[str, str]:
    """No preparation for an FMU with the native runtime (nothing of Python in the
    environment); the doctor's settings for pythonfmu3's binary (a build without a compiler)."""
    from mwip_fmi.fmu import runtime

    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    if runtime.is_native(runtime.binary_kind(fmu)):
        return env
    from mwip_fmi.doctor import diagnose, host_environment

    return {**env, **host_environment(diagnose())}


def test_fmi3_fmus_carry_the_native_runtime():
    from mwip_fmi.fmu import runtime

    if runtime.compiler() is None:
        pytest.skip("no C compiler: the FMUs keep pythonfmu3's binary")
    kinds = {k: runtime.binary_kind(fmu3(k)) for k in KINDS}
    assert all(runtime.is_native(v) and v.endswith(runtime.runtime_id()) for v in kinds.values()), kinds


@pytest.mark.parametrize("kind", KINDS)
def test_fmusim_runs_fmi3_fmu_standalone_like_fmpy(kind, tmp_path):
    """The Reference-FMUs' fmusim (FMI 3.0 C API, no environment preparation with the native
    runtime) against fmpy's simulate_fmu, 0.2 s: equal to 1e-12 (fmusim's CSV has 16
    significant digits)."""
    exe = shutil.which("fmusim") or (str(FMUSIM) if FMUSIM.exists() else None)
    if exe is None:
        pytest.skip("fmusim not found (build it with ../shared/tools/fmi-hosts/build.sh)")
    out = tmp_path / "out.csv"
    r = subprocess.run([exe, "--interface-type", "cs", "--stop-time", "0.2", "--output-interval", "0.001",
                        "--output-file", str(out), str(fmu3(kind))],
                       capture_output=True, text=True, timeout=300, env=_host_env(fmu3(kind)), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    theirs = np.genfromtxt(out, delimiter=",", names=True)
    ours = simulate_fmu(str(fmu3(kind)), stop_time=0.2, output_interval=1e-3)
    assert len(theirs) == len(ours) == 201
    names = [n for n in ours.dtype.names if n != "time"]
    assert names == [n for n in theirs.dtype.names if n != "time"]
    np.testing.assert_allclose(theirs["time"], ours["time"], rtol=0, atol=1e-12)
    for n in names:
        np.testing.assert_allclose(theirs[n], ours[n].astype(float), rtol=0, atol=1e-12, err_msg=n)
    if kind == "plant":  # tau = 0: the body tips over, the noise acts
        assert ours["th_b"][-1] < ours["th_b"][0] and np.any(ours["th_b_meas"] != ours["th_b"])


HOST3 = Path(__file__).resolve().parents[1] / "chost" / "mwip_host3.c"


@pytest.fixture(scope="module")
def host3(tmp_path_factory) -> Path:
    import sys

    from mwip_fmi.fmu import runtime

    if not sys.platform.startswith("linux"):
        pytest.skip("the FMI 3.0 C host loads x86_64-linux binaries with dlopen; other platforms are not covered")
    cc = runtime.compiler()
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the FMI 3.0 C host cannot be built")
    exe = tmp_path_factory.mktemp("host3") / "mwip_host3"
    # -Werror: small enough to stay warning-free; not linked with libpython on purpose
    r = subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{runtime.fmi_include()}",
                        "-o", str(exe), str(HOST3), "-ldl"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


def test_c_host_loads_runs_twice_frees_and_unloads_the_fmi3_fmus(host3, tmp_path):
    """The host bar of the FMI 2.0 FMUs: a plain C host (dlopen, no Python in its environment)
    loads plant + SMC2, runs 1 s, frees, dlcloses, and again; both runs equal each other
    bit for bit (checked by the host) and the fmpy master; exit 0 after the last unload."""
    folders = {}
    for kind in ("plant", "smc2"):
        folders[kind] = tmp_path / kind
        with zipfile.ZipFile(fmu3(kind)) as z:
            z.extractall(folders[kind])
    out = tmp_path / "host3.csv"
    r = subprocess.run([str(host3), "--repeat", "2", "--stop", "1", "--out", str(out), str(folders["plant"]),
                        str(folders["smc2"])], capture_output=True, text=True, timeout=300,
                       env=_host_env(fmu3("plant")), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    theirs = np.genfromtxt(out, delimiter=",", names=True)
    ours = _run("plant_smc2", "3.0", stop=1.0)
    assert len(theirs) == len(ours.data) == 1001
    for csv_name, name in (("plantth_b", "plant.th_b"), ("plantdth_w", "plant.dth_w"),
                           ("controllertau", "controller.tau")):
        np.testing.assert_array_equal(theirs[csv_name], ours[name], err_msg=name)  # %.17g: exact


def test_c_host3_given_fmu_files_says_it_needs_folders(host3, tmp_path):
    """A .fmu archive is not a folder: the host says to unzip it (exit 1, bad input), and a
    missing folder is named; a wrong option is a usage error (2)."""
    from mwip_fmi.cosim import exits

    r = subprocess.run([str(host3), str(fmu3("plant")), str(fmu3("smc2"))], capture_output=True, text=True, timeout=60)
    assert r.returncode == exits.BAD_INPUT, r.stderr
    assert "needs an extracted FMU folder" in r.stderr and "unzip" in r.stderr, r.stderr
    r = subprocess.run([str(host3), str(tmp_path / "nothere"), str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == exits.BAD_INPUT and "nothere: no such FMU folder" in r.stderr, r.stderr
    r = subprocess.run([str(host3)], capture_output=True, text=True)
    assert r.returncode == exits.USAGE and "usage" in r.stderr and "3 stopped early" in r.stderr


@pytest.mark.skipif(shutil.which("valgrind") is None,
                    reason="valgrind is not installed (Debian: apt-get install valgrind; .ci/run installs it)")
def test_valgrind_fmi3_run_free_unload_reload(host3, tmp_path):
    """memcheck over the FMI 3.0 layer: load, instantiate, run, free, dlclose, twice (10 ms:
    Python under valgrind is slow); no bad access in the FMUs' or the host's frames."""
    from test_chost import _valgrind_errors

    folders = {}
    for kind in ("plant", "smc2"):
        folders[kind] = tmp_path / kind
        with zipfile.ZipFile(fmu3(kind)) as z:
            z.extractall(folders[kind])
    env = {**_host_env(fmu3("plant")), "PYTHONMALLOC": "malloc"}
    cmd = ["valgrind", "--error-exitcode=99", "--leak-check=no", "--num-callers=12", str(host3), "--stop", "0.01",
           "--repeat", "2", "--out", str(tmp_path / "v.csv"), str(folders["plant"]), str(folders["smc2"])]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert "ERROR SUMMARY" in r.stderr, r.stderr[-3000:]
    bad = _valgrind_errors(r.stderr, (str(folders["plant"]), str(folders["smc2"]), str(host3), "mwip_host3.c"))
    assert not bad, "\n\n".join(bad)
    assert r.returncode in (0, 99), r.stderr[-3000:]  # 99: memcheck saw Python's own noise
    assert "Process terminating" not in r.stderr and "differs from run 1" not in r.stderr


def _plant3(**sets) -> FmuComponent:
    return initialized_plant(fmu3("plant"), **sets)


def _native3() -> bool:
    from mwip_fmi.fmu import runtime

    return runtime.is_native(runtime.binary_kind(fmu3("plant")))


def test_fmi3_hostile_calls_as_for_fmi2():
    """The FMI 2.0 FMUs' hostile-call cases (tests/test_fmu_bad_input.py) on the FMI 3.0 plant:
    a huge input is a fall, NaN and backward communication points and steps after terminate are
    refused, the instance goes on; never fmi3Fatal."""
    c = _plant3()
    c.setter(["tau"])([1e300])
    ok, msg = c.do_step(0.0, 1e-3)
    assert not ok and "the body fell" in msg and "internal error" not in msg, msg
    assert c.getter(["fallen"])() == [1.0]
    c.free()
    c = _plant3()
    ok, msg = c.do_step(math.nan, 1e-3)
    assert not ok and "communication point nan is not finite" in msg
    assert c.do_step(0.0, 1e-3)[0] and c.do_step(1e-3, 1e-3)[0]
    ok, msg = c.do_step(0.0, 1e-3)
    assert not ok and "goes back in time" in msg
    c.fmu.terminate()
    ok, msg = c.do_step(2e-3, 1e-3)
    assert not ok and "terminated (fmi3Terminate)" in msg  # the FMI 3.0 names in an FMI 3.0 FMU's log
    assert all(s != "FATAL" and "fmi2" not in m for s, m in c.log)
    c.free()
    c = _plant3(noise_on=True)  # a first step at NaN leaves the noise clock alone
    assert not c.do_step(math.nan, 1e-3)[0] and c.do_step(0.0, 1e-3)[0]
    c.free()


def test_glue3_rebases_on_the_first_step_without_a_start_time():
    """The path for pythonfmu3's library (no start time reaches Python): initialised at 0 and
    stepped from t = 1 s, the plant equals one initialised at 1 s (noise and pulse clocks)."""
    from mwip_fmi.fmu import glue3
    from mwip_fmi.fmu.models import make_model

    class Slave:
        instance_name, start_known = "p", False

        def log(self, msg, status):
            raise AssertionError(msg)

    rebased, reference = make_model("plant"), make_model("plant")
    a, b = Slave(), Slave()
    b.start_known = True
    glue3.initialize(a, rebased, 0.0)
    glue3.initialize(b, reference, 1.0)
    assert a.rebase_on_first_step and not b.rebase_on_first_step
    for k in range(50):
        t = 1.0 + k * 1e-3
        assert glue3.do_step(a, rebased, t, 1e-3) and glue3.do_step(b, reference, t, 1e-3)
        assert rebased.values == reference.values


def test_fmi3_foreign_or_corrupt_states_and_ignored_sets():
    """A corrupt serialized state is refused (fmi3Error) and one of another FMU type ignored
    (fmi3Warning), the instance keeping its own state; an ignored set is fmi3Warning (the native
    runtime passes the slave's status on; pythonfmu3's library returns fmi3OK whatever)."""
    ctrl = FmuComponent("c", fmu3("smc1"))
    ctrl.initialize()
    foreign = ctrl.serialize(ctrl.get_state())
    ctrl.free()
    c = _plant3()
    assert c.do_step(0.0, 1e-3)[0]
    before = c.getter(["th_b", "dth_w"])()
    set_state = c.fmi("fmi3SetFMUState")
    status = set_state(c.fmu.component, c.deserialize(b"[" * 1000))
    assert "fmi3SetFMUState ignored a state it cannot use" in c.log[-1][1] and status == (3 if _native3() else 0)
    status = set_state(c.fmu.component, c.deserialize(foreign))
    assert "it is a state of a 'smc1' FMU, not of this 'plant' one" in c.log[-1][1]
    assert status == (1 if _native3() else 0)
    assert c.getter(["th_b", "dth_w"])() == before and c.do_step(1e-3, 1e-3)[0]
    vr = (ctypes.c_uint * 1)(c.vars["m_b"].valueReference)
    status = c.fmi("fmi3SetFloat64")(c.fmu.component, vr, 1, (ctypes.c_double * 1)(100.0), 1)
    assert "parameter m_b is fixed after initialization" in c.log[-1][1] and status == (1 if _native3() else 0)
    c.free()


def test_fmi3_instantiate_checks_the_instantiation_token():
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave

    if not _native3():
        pytest.skip("the FMU carries pythonfmu3's binary (no C compiler at build time), which ignores the token")
    md = read_model_description(str(fmu3("plant")), validate=False)
    messages = []
    f = FMU3Slave(guid="wrong-token", unzipDirectory=extract(str(fmu3("plant"))),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    with pytest.raises(Exception, match="instantiate"):
        f.instantiate(logMessage=lambda env, status, category, message: messages.append(message.decode()))
    assert any(f"instantiation token wrong-token does not match MwipPlant's {md.guid}" in m for m in messages), messages
    f.guid = md.guid  # the right one still works
    f.instantiate()
    f.freeInstance()
