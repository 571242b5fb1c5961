"""Standalone C FMUs generated from the core: the same interface and the same numbers as the
pythonfmu FMUs and the in-process reference, bit for bit (asserted 1e-12, measured 0.0)."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.core.params import DisturbanceParams, PlantParams
from mwip_fmi.core.signals import MEASURED_NAMES, STATE_NAMES
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.fmu.build import DEFAULT_OUT, FMI_VERSIONS, fmu_path
from mwip_fmi.fmu.interface import PLANT, model_name
from mwip_fmi.fmu.standalone import build_ssps, build_standalone, standalone_dir
from mwip_fmi.studies.reference import simulate

from helpers import ensure_built

_INFOS: list = []


def standalone_built() -> list:
    """Build the pythonfmu FMUs and the standalone ones once per session."""
    if not _INFOS:
        ensure_built()
        _INFOS.extend(build_standalone(DEFAULT_OUT))
        assert all(i.ok for i in build_ssps(DEFAULT_OUT, _INFOS))
    return _INFOS


def standalone(kind: str, fmi: str = "2.0") -> Path:
    standalone_built()
    return standalone_dir(DEFAULT_OUT, fmi) / f"{model_name(kind)}.fmu"


SCENARIOS = {
    # every disturbance on, tau1 inside the run (Table III's window is at 15 s)
    "disturbed": (dict(seed=7, tau1_t_on=0.5, tau1_t_off=1.0), {}),
    "quiet_slope": (dict(damping_random=False, noise_on=False, tau1_on=False), dict(alpha=0.05)),
    "noisy_slope_substeps": (dict(seed=3, tau1_on=False), dict(alpha=-0.04)),
    # a heavy push: the body falls
    "falls": (dict(seed=11, tau1_t_on=0.2, tau1_t_off=0.9, tau1_mean=3000.0), {}),
}


def _run(plant_fmu: Path, ctrl_fmu: Path, sets: dict, t_stop: float, h: float = 1e-3) -> tuple[np.ndarray, float]:
    """Gauss-Seidel loop over two FMUs as the reference steps it; rows (t, q, tau) and the fall time."""
    plant, ctrl = FmuComponent("plant", plant_fmu), FmuComponent("controller", ctrl_fmu)
    try:
        for k, v in sets.items():
            plant.set(k, v)
        plant.initialize()
        ctrl.initialize()
        y, q = plant.getter(list(MEASURED_NAMES)), plant.getter(list(STATE_NAMES))
        feed, tau, apply = ctrl.setter(list(STATE_NAMES)), ctrl.getter(["tau"]), plant.setter(["tau"])
        rows, fell = [], float("nan")
        for k in range(int(round(t_stop / h)) + 1):
            t = k * h
            feed(y())
            u = tau()
            apply(u)
            rows.append((t, *q(), u[0]))
            if k == int(round(t_stop / h)):
                break
            ok_p = plant.do_step(t, h)[0]
            ok_c = ctrl.do_step(t, h)[0]
            if not ok_p:
                fell = t + h if plant.getter(["fallen"])()[0] else float("nan")
                rows.append((t + h, *q(), float("nan")))
                break
            assert ok_c
        return np.array(rows), fell
    finally:
        plant.free()
        ctrl.free()


def test_every_kind_has_a_standalone_fmu_with_zero_problems():
    from mwip_fmi.fmu.standalone.me import ME_KIND

    infos = standalone_built()
    kinds = (PLANT, *REGISTRY.kinds(), ME_KIND)  # ME_KIND: the Model Exchange plant
    assert {(i.kind, i.fmi_version) for i in infos} == {(k, f) for f in FMI_VERSIONS for k in kinds}
    for i in infos:
        assert i.path is not None and i.path.exists(), i.note
        assert i.ok, (i.path, i.problems)
    # every registered controller, the LQR too (its Riccati equation solved in C, mw_care.c)
    assert {i.kind: i.mode for i in infos if i.kind not in (PLANT, ME_KIND)} == {
        k: "parametric" for k in REGISTRY.kinds()}


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_the_token_comes_from_the_interface_and_the_code_not_the_build(fmi):
    """The same sources give the same token (and so the same C and binaries) in every build: the
    pythonfmu FMU's own guid and time, new in each build, are not part of it."""
    import uuid

    from mwip_fmi.fmu.standalone import token
    from mwip_fmi.fmu.standalone.generate import plant_source

    attr = "guid" if fmi == "2.0" else "instantiationToken"
    with zipfile.ZipFile(fmu_path(PLANT, fmi=fmi)) as z:
        xml = z.read("modelDescription.xml").decode()
    with zipfile.ZipFile(standalone(PLANT, fmi)) as z:
        built = re.search(rf'\s{attr}="([^"]*)"', z.read("modelDescription.xml").decode()).group(1)
    blank = plant_source(model_name(PLANT), "", fmi)
    assert token(xml.encode(), blank) == built  # what the build put in the FMU
    other = re.sub(rf'\s{attr}="[^"]*"', f' {attr}="{uuid.uuid4()}"', xml, count=1)
    other = re.sub(r'generationDateAndTime="[^"]*"', 'generationDateAndTime="2001-01-01T00:00:00Z"', other, count=1)
    assert other != xml and token(other.encode(), blank) == built  # another build of the same sources
    moved = xml.replace('description="', 'description="x', 2)  # another interface
    assert token(moved.encode(), blank) != built
    c = blank.c.replace("#include", "/* */\n#include", 1)
    assert token(xml.encode(), type(blank)(**{**blank.__dict__, "c": c})) != built  # other code


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
@pytest.mark.parametrize("kind", [PLANT, *REGISTRY.kinds()])
def test_interface_is_the_pythonfmu_fmus(kind, fmi):
    """Every variable with the same attributes; only the execution tool, the token and the
    generation tool differ (and the parameters of a fixed design, constants of the standalone FMU)."""
    from fmpy import read_model_description

    standalone_built()
    a = read_model_description(str(fmu_path(kind, fmi=fmi)))
    b = read_model_description(str(standalone(kind, fmi)))
    assert b.coSimulation.needsExecutionTool is False
    assert b.coSimulation.canGetAndSetFMUstate and b.coSimulation.canSerializeFMUstate
    assert b.coSimulation.canBeInstantiatedOnlyOncePerProcess is False
    assert (a.guid or "") != (b.guid or "")
    fixed = {i.kind: i.mode for i in standalone_built()}[kind] == "fixed design"
    assert len(a.modelVariables) == len(b.modelVariables)
    for va, vb in zip(a.modelVariables, b.modelVariables):
        for attr in ("name", "valueReference", "type", "unit", "displayUnit", "start", "min", "max", "initial"):
            assert getattr(va, attr) == getattr(vb, attr), (va.name, attr)
        if fixed and va.causality == "parameter":
            assert (vb.causality, vb.variability) == ("local", "constant")
        else:
            assert (va.causality, va.variability, va.description) == (vb.causality, vb.variability, vb.description)
    assert [(u.variable.name, [d.name for d in u.dependencies or []]) for u in a.outputs] == \
           [(u.variable.name, [d.name for d in u.dependencies or []]) for u in b.outputs]
    assert a.defaultExperiment.stopTime == b.defaultExperiment.stopTime
    assert a.defaultExperiment.stepSize == b.defaultExperiment.stepSize
    with zipfile.ZipFile(standalone(kind, fmi)) as z:
        names = z.namelist()
    assert "sources/model.c" in names and f"sources/{'fmi2' if fmi == '2.0' else 'fmi3'}.c" in names
    assert not any(n.startswith("resources/") for n in names)  # no Python, no interpreter path
    if fmi == "3.0":
        assert "sources/buildDescription.xml" in names


CASES = [(k, s, "2.0") for k in REGISTRY.kinds() for s in SCENARIOS] + \
        [(k, s, "3.0") for k in REGISTRY.kinds() for s in ("disturbed", "falls")]


@pytest.mark.parametrize("kind, scenario, fmi", CASES)
def test_closed_loop_standalone_equals_pythonfmu_equals_reference(kind, scenario, fmi):
    """Bit for bit with every disturbance on (numpy's PCG64 and ziggurat in C), on slopes, with
    substeps, and in a run that falls (same fall time); FMI 2.0 and 3.0."""
    dist, plant = SCENARIOS[scenario]
    substeps = 3 if "substeps" in scenario else 1
    sets = {**dist, **plant, "substeps": substeps}
    t_stop = 1.5
    ours, fell = _run(standalone(PLANT, fmi), standalone(kind, fmi), sets, t_stop)
    theirs, fell_py = _run(fmu_path(PLANT, fmi=fmi), fmu_path(kind, fmi=fmi), sets, t_stop)
    assert ours.shape == theirs.shape
    assert np.nanmax(np.abs(ours - theirs)) <= 1e-12
    assert np.array_equal(np.isnan(ours), np.isnan(theirs))
    assert fell == fell_py or (np.isnan(fell) and np.isnan(fell_py))
    if scenario == "falls":
        assert not np.isnan(fell)  # the scenario does what it says
    ref = simulate(REGISTRY[kind].make(), plant=PlantParams(**plant), dist=DisturbanceParams(**dist), t_stop=t_stop,
                   substeps=substeps)
    cols = np.column_stack([ref["time"], *(ref[f"plant.{n}"] for n in STATE_NAMES), ref["controller.tau"]])
    assert cols.shape == ours.shape
    assert np.nanmax(np.abs(ours - cols)) <= 1e-12
    assert np.array_equal(np.isnan(ours), np.isnan(cols))
    assert (ref.status == "fallen") == (not np.isnan(fell))
    if not np.isnan(fell):
        assert ref.stop_time == fell


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_standalone_ssp_runs_in_the_master_like_the_pythonfmu_one(kind, fmi):
    """plant_<kind>_standalone.ssp and plant_<kind>_standalone_fmi3.ssp (built beside
    plant_<kind>.ssp and plant_<kind>_fmi3.ssp) through the master, 1 s with the paper's
    disturbances: the pythonfmu system's result table, bit for bit."""
    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.build import ssp_path
    from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp

    standalone_built()
    system = REGISTRY[kind].system
    path = standalone_ssp(system, DEFAULT_OUT, fmi)
    assert path.exists() and path.name == f"{system}_standalone{'_fmi3' if fmi == '3.0' else ''}.ssp"
    import io

    with zipfile.ZipFile(path) as z:  # the standalone FMUs of its FMI version
        for name in (PLANT, kind):
            inner = zipfile.ZipFile(io.BytesIO(z.read(f"resources/{model_name(name)}.fmu")))
            md = inner.read("modelDescription.xml").decode()
            assert f'fmiVersion="{fmi}"' in md and 'needsExecutionTool="false"' in md, name
    ours = run(path, stop=1.0, progress=False)
    theirs = run(ssp_path(system, fmi=fmi), stop=1.0, progress=False)
    assert ours.status == theirs.status == "completed"
    assert ours.names == theirs.names and np.array_equal(ours.data, theirs.data)


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
def test_a_fall_is_told_in_the_words_of_the_pythonfmu_plant(fmi):
    """SMC2 falls at 3.894 s with the paper's noise: the master quotes the same message for the
    standalone plant as for the pythonfmu one (FMI 2.0: the message reaches a logger that takes
    no C varargs, as fmpy's, whole and not as "%s")."""
    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.build import ssp_path
    from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp

    standalone_built()
    ours = run(standalone_ssp("plant_smc2", DEFAULT_OUT, fmi), stop=5.0, progress=False)
    theirs = run(ssp_path("plant_smc2", fmi=fmi), stop=5.0, progress=False)
    assert ours.status == theirs.status == "fallen"
    assert ours.message == theirs.message and "the body fell (|th_b| >= 90 deg) at t = 3.894 s" in ours.message


def test_info_and_doctor_say_the_standalone_fmus_need_nothing():
    from mwip_fmi.cosim.info import describe
    from mwip_fmi.doctor import diagnose, format_report
    from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp

    standalone_built()
    text = describe(standalone_ssp("plant_smc2", DEFAULT_OUT))
    from mwip_fmi.fmu.runtime import compiler

    win64 = "mwip-fmi standalone C (needs KERNEL32 and msvcrt only)" if compiler("win64") else "none"
    assert text.count(f"binaries: linux64 mwip-fmi standalone C (needs libc and libm only); win64 {win64}") == 2
    report = diagnose([standalone(k, f) for f in FMI_VERSIONS for k in (PLANT, *REGISTRY.kinds())])
    assert report.ok and report.native_python is None and not report.env  # no Python, nothing to set
    assert "they need nothing on the host" in format_report(report)


def test_without_cross_compilers_the_fmus_have_only_the_linux64_binary_and_the_table_says_so(monkeypatch, tmp_path):
    """No mingw-w64, no aarch64 gcc, no zig: the standalone FMU is built with its linux64 library
    only (no problem: the validation is clean), its row says 'none' for each other platform and a
    line under the table says why for each; an unknown target is refused by name."""
    from mwip_fmi.fmu import standalone as sa
    from mwip_fmi.fmu.runtime import NO_COMPILER

    ensure_built()
    real = sa.compiler
    monkeypatch.setattr(sa, "compiler", lambda platform="linux64": real(platform) if platform == "linux64" else None)
    info = sa.build_one("smc2", fmu_path("smc2"), tmp_path, "2.0")
    assert info.path is not None and info.ok, info.problems
    others = [p for p in sa.STANDALONE_PLATFORMS if p != "linux64"]
    assert others == ["win64", "aarch64-linux", "darwin64", "aarch64-darwin"]
    for p in others:
        assert info.binaries[p] == f"none: {NO_COMPILER[p]}"
    needs = re.fullmatch(r".+, needs GLIBC_(\d+)\.(\d+)(?:\.\d+)?", info.binaries["linux64"])
    assert needs and (int(needs.group(1)), int(needs.group(2))) <= (2, 17), info.binaries
    with zipfile.ZipFile(info.path) as z:
        binaries = [n for n in z.namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/linux64/MwipSMC2.so"], binaries
    text = sa.table([info])
    header, row = text.splitlines()[:2]
    assert header.split()[6:10] == ["linux64", "binary", "win64", "binary"] and " none " in row, text
    assert text.splitlines()[-len(others):] == [f"no {p} binary in the standalone FMUs: {NO_COMPILER[p]}"
                                                for p in others]
    with pytest.raises(RuntimeError, match="no compile step for target 'sparc-solaris' \\(one of linux64, win64, "
                                           "aarch64-linux, darwin64, aarch64-darwin\\)"):
        sa.compile_binary(tmp_path, ["model.c"], tmp_path / "x.so", "sparc-solaris")
