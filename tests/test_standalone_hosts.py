"""The standalone FMUs in hosts we did not write, with no Python anywhere (``env -i
PATH=/nonexistent``): the compliance checker and fmusim exit 0 with the pythonfmu FMUs' outputs;
the binaries need libc and libm only; valgrind finds nothing over instantiate / run / free /
dlclose / reload."""
from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_chost import COLUMNS, EXIT_DISCARD, _bare_env, _read_csv, _run_host, host  # noqa: F401 (host: fixture)
from test_runtime import _host_tool
from test_fmi3 import host3  # noqa: F401 (fixture)
from test_standalone import standalone

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.fmu.build import fmu_path
from mwip_fmi.fmu.interface import PLANT, model_name
from mwip_fmi.fmu.runtime import fmi_include

KINDS = [PLANT, *REGISTRY.kinds()]
NO_PYTHON = {"PATH": "/nonexistent"}
"""The whole environment of the hosts (env -i PATH=/nonexistent)."""


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    head = [h.strip().strip('"') for h in lines[0].split(",")]
    rows = [[float({"true": 1, "false": 0}.get(x.strip().lower(), x)) for x in line.split(",")]
            for line in lines[1:] if line.strip()]
    return head, np.array(rows)


def _check(tool: Path, fmu: Path, tmp: Path, env: dict) -> tuple[list[str], np.ndarray]:
    out, log = tmp / f"{fmu.stem}.csv", tmp / f"{fmu.stem}.log"
    r = subprocess.run([str(tool), "-k", "cs", "-l", "3", "-h", "0.001", "-s", "2", "-o", str(out), "-e", str(log),
                        str(fmu)], capture_output=True, text=True, env=env, timeout=300, cwd=tmp)
    text = log.read_text()
    assert r.returncode == 0, text[-3000:] + r.stderr
    counts = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", text)
    # without a PATH the checker cannot run `rm` on its own temporary folder, and counts that (its
    # housekeeping, not the FMU: every other error is one)
    housekeeping = len(re.findall(r"\[ERROR\]\[JMPRT\] Error removing", text))
    assert counts and int(counts.group(2)) == housekeeping, text[-3000:]
    assert len(re.findall(r"\[ERROR\]", text)) == housekeeping, text[-3000:]
    assert "fatal" not in text.lower(), text[-3000:]
    return _csv(out)


@pytest.mark.parametrize("kind", KINDS)
def test_compliance_checker_without_python_equals_pythonfmu(kind, tmp_path):
    """fmuCheck -k cs, 2 s at 1 ms, on the standalone FMU with no PATH: exit 0, 0 errors, and the
    same output table as on the pythonfmu FMU (which needs this machine's Python)."""
    tool = _host_tool("fmuCheck")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    head, ours = _check(tool, standalone(kind), tmp_path / "a", NO_PYTHON)
    head_py, theirs = _check(tool, fmu_path(kind), tmp_path / "b", _bare_env())
    assert head == head_py and ours.shape == theirs.shape and len(ours) > 100
    assert np.array_equal(np.isnan(ours), np.isnan(theirs))
    assert np.nanmax(np.abs(ours - theirs)) <= 1e-12  # the CSV has 16 significant digits


def _fmusim(tool: Path, fmu: Path, tmp: Path, env: dict) -> tuple[list[str], np.ndarray]:
    out = tmp / f"{fmu.stem}_{len(list(tmp.iterdir()))}.csv"
    r = subprocess.run([str(tool), "--interface-type", "cs", "--stop-time", "0.8", "--output-interval", "0.001",
                        "--output-file", str(out), str(fmu)], capture_output=True, text=True, env=env,
                       timeout=300, cwd=tmp)
    assert r.returncode == 0, r.stderr[-3000:]
    return _csv(out)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", KINDS)
def test_fmusim_without_python_equals_pythonfmu(kind, fmi, tmp_path):
    """fmusim, 0.8 s (the plant alone, tau = 0, falls at 0.887 s), no PATH: the pythonfmu FMU's outputs."""
    tool = _host_tool("fmusim")
    head, ours = _fmusim(tool, standalone(kind, fmi), tmp_path, NO_PYTHON)
    head_py, theirs = _fmusim(tool, fmu_path(kind, fmi=fmi), tmp_path, _bare_env())
    assert head == head_py and ours.shape == theirs.shape == (801, len(head))
    assert np.array_equal(np.isnan(ours), np.isnan(theirs))
    assert np.nanmax(np.abs(ours - theirs)) <= 1e-12
    if kind == PLANT:
        assert np.nanmax(np.ptp(ours[:, 1:], axis=0)) > 0  # outputs that move (controllers: constant inputs)


def _binary(fmu: Path, tmp: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        name = next(n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so"))
        return Path(z.extract(name, tmp))


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_binaries_need_libc_and_libm_only(fmi, tmp_path):
    if shutil.which("readelf") is None:
        pytest.skip("readelf not installed (binutils)")
    for kind in KINDS:
        so = _binary(standalone(kind, fmi), tmp_path / kind)
        dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
        needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn))
        assert needed <= {"libc.so.6", "libm.so.6"} and "libc.so.6" in needed, (kind, needed)
        syms = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                              check=True).stdout.split()
        exported = [s for s in syms[2::3]]
        prefix = "fmi2" if fmi == "2.0" else "fmi3"
        assert exported and all(s.startswith(prefix) for s in exported), (kind, exported)


def test_valgrind_memcheck_instantiate_run_free_dlclose_reload(tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    host = tmp_path / "host"
    subprocess.run([cc, "-O1", "-g", f"-I{fmi_include()}", str(Path(__file__).parent / "standalone_host.c"), "-o",
                    str(host), "-ldl"], check=True)
    from fmpy import read_model_description

    for kind in KINDS:
        fmu = standalone(kind)
        so = _binary(fmu, tmp_path / kind)
        guid = read_model_description(str(fmu)).guid
        r = subprocess.run([shutil.which("valgrind"), "--error-exitcode=9", "--leak-check=full",
                            "--errors-for-leak-kinds=all",
                            "--show-leak-kinds=definite,indirect,possible", "-q", str(host), str(so), guid, "300"],
                           capture_output=True, text=True, timeout=300, env=NO_PYTHON)
        assert r.returncode == 0, (kind, r.stderr[-3000:])
        assert r.stderr.strip() == "", (kind, r.stderr[-3000:])
        assert len(r.stdout.splitlines()) == 2  # the run and the reload


@pytest.mark.parametrize("kind", [PLANT, "smc2", "lqr"])
def test_fuzz_random_call_sequences_under_sanitizers(kind, tmp_path):
    """5,000 random FMI 2.0 call sequences per FMU (15,000 in all; measured 96,069 calls and 49,882 Errors
    for the plant) against an
    AddressSanitizer + UBSan build of its sources: no crash, no sanitizer report, no status outside
    OK..Error, and every refused call an Error with a logged message."""
    counts = fuzz(standalone(kind), tmp_path)
    print(kind, counts)


def fuzz(fmu: Path, tmp_path: Path) -> dict[str, int]:
    """5,000 random FMI 2.0 call sequences against an AddressSanitizer + UBSan build of the
    sources of ``fmu`` (tests/standalone_fuzz.c); the counts, checked as the docstring above says."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    from fmpy import read_model_description

    src = tmp_path / "src"
    with zipfile.ZipFile(fmu) as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                z.extract(n, tmp_path)
    (tmp_path / "sources").rename(src)
    exe = tmp_path / "fuzz"
    files = sorted(str(p) for p in src.glob("*.c"))
    r = subprocess.run([cc, "-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                        "-fno-sanitize-recover=all", "-ffp-contract=off", f"-I{src}",
                        str(Path(__file__).parent / "standalone_fuzz.c"), *files, "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    guid = read_model_description(str(fmu)).guid
    env = {"PATH": "/nonexistent", "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
    r = subprocess.run([str(exe), guid, "22", "5000"], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0 and r.stderr == "", r.stderr[-3000:]
    counts = dict(zip(r.stdout.split()[::2], map(int, r.stdout.split()[1::2])))
    assert counts["sequences"] == 5000 and counts["calls"] > 50000 and counts["errors"] > 1000, counts
    assert counts["silent"] == 0, counts
    return counts


@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_standalone_ssp_in_libcosim_equals_the_master(kind):
    """libcosim runs plant_<kind>_standalone.ssp as it is (its .ssv bindings, Table III on, 3 s):
    our Jacobi with its initial exchange, to rounding (libcosim reads the outputs the FMUs give
    in Initialization Mode; measured <= 5e-12)."""
    from mwip_fmi.cosim import run
    from mwip_fmi.cosim.external import run_libcosim
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path

    pytest.importorskip("libcosimpy", reason="libcosimpy (the test extra) is not installed")
    ssp = ssp_path(REGISTRY[kind].system, DEFAULT_OUT)
    theirs = run_libcosim(ssp, 3.0, 1e-3, {"plant": ["th_b", "dth_w", "m_b"], "controller": ["tau"]})
    assert np.all(theirs["plant.m_b"] == 310.6)  # the SSP's binding, applied by libcosim
    ours = run(ssp, stop=3.0, algorithm="jacobi", progress=False)
    idx = np.round(theirs["time"] / 1e-3).astype(int)
    assert len(idx) >= 3000
    for name in ("plant.th_b", "plant.dth_w", "controller.tau"):
        assert np.abs(theirs[name] - ours[name][idx]).max() <= 1e-9, name


@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_c_host_runs_the_standalone_fmus_with_nothing_installed(kind, host, tmp_path):
    """chost/mwip_host.c (dlopen, FMI 2.0) on the standalone plant and controller, extracted, with
    no PATH at all: the master's rows for plant_<kind>_standalone.ssp, bit for bit (the host
    prints 17 digits), 5 s with Table III on (SMC2 falls at 3.894 s: the host stops there, exit 3)."""
    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path

    folders = {}
    for k in (PLANT, kind):
        folders[k] = tmp_path / k
        with zipfile.ZipFile(standalone(k)) as z:
            z.extractall(folders[k])
    csv = tmp_path / "out.csv"
    r = _run_host(host, folders[PLANT], folders[kind], NO_PYTHON, "--stop", "5", out=csv)
    ref = run(ssp_path(REGISTRY[kind].system, DEFAULT_OUT), stop=5.0, progress=False)
    c = _read_csv(csv)
    n = len(c["time"])
    if ref.status == "fallen":
        assert r.returncode == EXIT_DISCARD and "the body fell" in r.stderr, r.stderr
        assert n == len(ref.data) - 1  # the master also keeps the row after the refused step
    else:
        assert r.returncode == 0 and ref.ok, r.stderr
        assert n == len(ref.data) == 5001
    for col in COLUMNS:
        assert np.array_equal(c[col], ref.data[col][:n]), col


@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_standalone_fmi3_ssp_in_omsimulator_equals_the_master(kind, tmp_path):
    """OMSimulator's CLI runs plant_<kind>_standalone_fmi3.ssp as it runs the pythonfmu FMI 3.0
    archives, with its own switch --directionalDerivatives=false (tests/test_judges.py says why):
    the master's Gauss-Seidel rows to OMSimulator's 12 digits, 1 s with Table III on."""
    from test_judges import H, STOP, _assert_gauss_seidel, _oms, _oms_rows

    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path

    exe = _oms("OMSimulator")
    ssp = ssp_path(REGISTRY[kind].system, DEFAULT_OUT, "3.0")
    csv = tmp_path / "out.csv"
    r = subprocess.run([str(exe), str(ssp), f"--stopTime={STOP}", f"--stepSize={H}", f"--intervals={round(STOP / H)}",
                        f"--resultFile={csv}", "--directionalDerivatives=false"], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path, env=_bare_env())
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "error:" not in log and "warning:" not in log, log[-3000:]
    _assert_gauss_seidel(_oms_rows(csv), ssp)


@pytest.mark.parametrize("kind", REGISTRY.kinds())
def test_c_host3_runs_the_standalone_fmi3_system_with_nothing_installed(kind, tmp_path, host3):
    """chost/mwip_host3.c (dlopen, FMI 3.0) on the FMUs of plant_<kind>_standalone_fmi3.ssp,
    extracted, no PATH at all: the master's rows of that system bit for bit, 5 s with Table III on
    (SMC2 falls at 3.894 s: fmi3OK with terminateSimulation, the host stops there, exit 3, with the
    rows up to the fall step)."""
    import io

    from mwip_fmi.cosim import run
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path

    ssp = ssp_path(REGISTRY[kind].system, DEFAULT_OUT, "3.0")
    folders = {}
    with zipfile.ZipFile(ssp) as z:  # the archive's own FMUs
        for k in (PLANT, kind):
            folders[k] = tmp_path / k
            fmu = z.read(f"resources/{model_name(k)}.fmu")
            zipfile.ZipFile(io.BytesIO(fmu)).extractall(folders[k])
    csv = tmp_path / "out.csv"
    r = subprocess.run([str(host3), "--stop", "5", "--out", str(csv), str(folders[PLANT]), str(folders[kind])],
                       capture_output=True, text=True, timeout=300, env=NO_PYTHON, cwd=tmp_path)
    ref = run(ssp, stop=5.0, progress=False)
    theirs = np.genfromtxt(csv, delimiter=",", names=True)
    n = len(theirs)
    if ref.status == "fallen":
        assert r.returncode == EXIT_DISCARD, r.stderr
        assert "[Warning]" in r.stderr and "the body fell" in r.stderr, r.stderr  # fmi3OK: the fall is a Warning
        assert n == len(ref.data) - 1  # the master also keeps the row of the fall time
    else:
        assert r.returncode == 0 and ref.ok, r.stderr
        assert n == len(ref.data) == 5001
    for csv_name, name in (("plantth_b", "plant.th_b"), ("plantdth_w", "plant.dth_w"),
                           ("controllertau", "controller.tau")):
        np.testing.assert_array_equal(theirs[csv_name], ref.data[name][:n], err_msg=name)  # %.17g: exact
