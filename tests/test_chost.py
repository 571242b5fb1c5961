"""The FMUs in a C host (chost/mwip_host.c), with no Python settings in its environment.

A C program has no Python in it, unlike fmpy: the FMUs' native runtime loads and starts
the Python recorded at build time by itself, and the host must reproduce the fmpy
master.  The agreement asked for is 1e-9, and it is reachable (here it is exact)
because nothing differs numerically between the two hosts: the same FMU binaries run
the same bundled Python sources with the same numpy, the C host makes the same
sequence of set/get/doStep calls as the Gauss-Seidel master with the same doubles
(t_k = t0 + k*h in IEEE double in both, values crossing the FMI API unchanged).
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import venv_with, with_pythonfmu_binary

from mwip_fmi import cosim
from mwip_fmi.core import signals
from mwip_fmi.doctor import find_libpython
from mwip_fmi.studies.engine import quiet

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "chost" / "mwip_host.c"
COLUMNS = ["time", *map(signals.plant, signals.STATE_NAMES), signals.controller("tau")]
QUIET = quiet()
PY_VARS = ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH", "VIRTUAL_ENV", "MWIP_FMI_PYTHON", "PYTHONMALLOC")
EXIT_DISCARD, EXIT_PYTHON = 3, 1  # mwip_host's exit codes (mwip_fmi.cosim.exits): stopped early; bad input


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="session")
def built():
    from mwip_fmi.fmu.build import build_fmus, build_ssps, fmu_path, slaves, ssp_path

    infos = build_fmus()  # skips the build when nothing changed
    assert all(i.ok for i in infos), [i.problems for i in infos]
    assert all(i.ok for i in build_ssps())
    return {k: fmu_path(k) for k in slaves()}, ssp_path("plant_smc2")


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    if not sys.platform.startswith("linux"):
        pytest.skip("the C host loads linux64 binaries with dlopen; other platforms are not covered")
    cc = _compiler()
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the C host cannot be built")
    import fmpy

    include = Path(fmpy.__file__).parent / "c-code"  # FMI 2.0 headers shipped with fmpy
    exe = tmp_path_factory.mktemp("chost") / "mwip_host"
    # -Werror: the host is small enough to stay warning-free; not linked with libpython on purpose
    r = subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{include}", "-o", str(exe),
                        str(SOURCE), "-ldl", "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


@pytest.fixture(scope="session")
def folders(built, tmp_path_factory) -> dict[str, Path]:
    """Each FMU extracted, as a tool does before loading it."""
    fmus, _ = built
    out = {}
    for kind, path in fmus.items():
        d = tmp_path_factory.mktemp(kind)
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        out[kind] = d
    return out


def _bare_env(**extra: str) -> dict[str, str]:
    """This process's environment without any Python runtime settings for the host, and a
    PATH without this virtual environment (as a tool started from a desktop has)."""
    env = {k: v for k, v in os.environ.items() if k not in PY_VARS}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and not Path(p, "activate").exists()) or "/usr/bin:/bin"
    env.update(extra)
    return env


def _doctor(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mwip_fmi.doctor", *args], capture_output=True, text=True,
                          env=env or _bare_env())


def _exports(stdout: str) -> dict[str, str]:
    """The settings ``mwip-fmi doctor --shell`` prints, applied as eval would."""
    env = {}
    for line in stdout.splitlines():
        if line.startswith("#"):
            continue
        words = shlex.split(line)
        assert words[0] == "export" and "=" in words[1], line  # --shell prints only export lines
        key, _, value = words[1].partition("=")
        env[key] = value
    return env


def _run_host(host: Path, plant: Path, controller: Path, env: dict[str, str], *args: str,
              out: Path | None = None) -> subprocess.CompletedProcess:
    cmd = [str(host), str(plant), str(controller), *args] + (["--out", str(out)] if out else [])
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    assert header == COLUMNS
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {c: data[:, i] for i, c in enumerate(header)}


def _sets(d: dict[str, str]) -> list[str]:
    return [a for k, v in d.items() for a in ("--set", f"{k}={v}")]


def test_doctor_says_which_python_the_native_runtime_uses(built, tmp_path):
    fmus, _ = built
    paths = [str(fmus["plant"]), str(fmus["lqr"])]
    r = _doctor(*[a for p in paths for a in ("--fmu", p)])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "the Python recorded at build time; usable" in r.stdout and sys.executable in r.stdout
    assert re.search(r"module numpy +\S+ +from ", r.stdout) and "scipy" not in r.stdout  # numpy only
    shell = _doctor("--shell", *[a for p in paths for a in ("--fmu", p)])
    assert shell.returncode == 0 and _exports(shell.stdout) == {}  # nothing to set
    bare = venv_with(tmp_path / "bare", [])
    r = _doctor("--fmu", paths[0], env=_bare_env(MWIP_FMI_PYTHON=str(bare)))
    assert r.returncode == 1 and re.search(r"module numpy +MISSING", r.stdout), r.stdout
    assert f"{bare} -m pip install numpy" in r.stdout


def test_doctor_settings_for_pythonfmus_binary(built, host, folders, tmp_path):
    """An FMU with pythonfmu's own binary (a build without a C compiler) needs libpython
    preloaded: the C host says so and exits 4 without the doctor's settings, and runs with them.
    (Unloading that binary may then abort the process: pythonfmu finalises Python in its
    library destructor, upstream #229, the reason for the native runtime.)"""
    fmus, _ = built
    old = with_pythonfmu_binary(fmus["plant"], tmp_path / "old")
    r = _doctor("--shell", "--fmu", str(old))
    assert r.returncode == 0, r.stderr
    env = _exports(r.stdout)
    lib = Path(env["LD_PRELOAD"])
    assert lib.exists() and lib.name.startswith(f"libpython{sys.version_info.major}.{sys.version_info.minor}")
    import numpy

    assert any(Path(numpy.__file__).resolve().is_relative_to(Path(p)) for p in env["PYTHONPATH"].split(os.pathsep))
    assert (Path(env["PYTHONHOME"]) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
            / "os.py").exists()
    r = _run_host(host, old, folders["smc2"], _bare_env(), "--stop", "0.01", out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON and "undefined symbol" in r.stderr, r.stderr
    assert "Run `mwip-fmi doctor`" in r.stderr
    csv = tmp_path / "x.csv"
    r = _run_host(host, old, folders["smc2"], _bare_env(**env), "--stop", "0.01", out=csv)
    assert r.returncode == 0 or "corrupted" in r.stderr, r.stderr
    assert len(csv.read_text().splitlines()) == 12  # the run itself completed


def test_a_missing_python_is_explained(host, folders, tmp_path):
    """MWIP_FMI_PYTHON names a Python that is not there: fmi2Instantiate fails (no crash) and
    the log says what was tried; the host adds the doctor hint and its Python exit code."""
    env = _bare_env(MWIP_FMI_PYTHON=str(tmp_path / "no-such-python"))
    r = _run_host(host, folders["plant"], folders["smc2"], env, "--stop", "0.01", out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "no usable Python was found; tried: (1) MWIP_FMI_PYTHON=" in r.stderr
    assert "no-such-python: cannot run it" in r.stderr
    assert "Run `mwip-fmi doctor`" in r.stderr


def test_run_free_unload_reload_run_is_identical(host, folders, tmp_path):
    """As a tool's second simulation: load, instantiate, 2 s, free, dlclose; again; exit 0."""
    csv = tmp_path / "run.csv"
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "2", "--repeat", "2", out=csv)
    assert r.returncode == 0, r.stderr
    first, second = csv.read_text(), Path(f"{csv}.2").read_text()
    assert first == second and len(first.splitlines()) == 2002


def test_c_host_matches_the_fmpy_master_for_20_s(host, built, folders, tmp_path):
    _, ssp = built
    csv = tmp_path / "smc2.csv"
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "20", *_sets(QUIET), out=csv)
    assert r.returncode == 0, r.stderr
    c = _read_csv(csv)
    ref = cosim.run(ssp, stop=20.0, set=QUIET, progress=False)
    assert ref.status == "completed"
    assert len(c["time"]) == len(ref.data) == 20001
    diffs = {col: float(np.max(np.abs(c[col] - ref.data[col]))) for col in COLUMNS}
    assert max(diffs.values()) <= 1e-9, diffs
    assert abs(c["plant.dth_w"][-1] - 7.0) < 0.05  # and it is the SMC2 run: tracking 7 rad/s


def test_seeded_noisy_run_agrees_up_to_the_fall(host, built, folders, tmp_path):
    """The paper's disturbances (seed 0): SMC2 falls at ~3.9 s in both hosts, at the same step."""
    _, ssp = built
    csv = tmp_path / "noisy.csv"
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "20", out=csv)
    assert r.returncode == EXIT_DISCARD, r.stderr
    assert "fell" in r.stderr and "fmi2Discard" in r.stderr  # the FMU's own log message is quoted
    c = _read_csv(csv)
    ref = cosim.run(ssp, stop=20.0, progress=False)
    assert ref.status == "fallen"
    n = len(c["time"])
    # the master also records the plant's state after the refused step; the C host stops before it
    assert n == len(ref.data) - 1
    diffs = {col: float(np.max(np.abs(c[col] - ref.data[col][:n]))) for col in COLUMNS}
    assert max(diffs.values()) <= 1e-9, diffs


def test_fmi_errors_are_reported_with_the_fmu_message(host, folders, tmp_path):
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "0.01", "--set", "plant.m_b=-1",
                  out=tmp_path / "x.csv")
    assert r.returncode == 1, r.stderr  # fmi2ExitInitializationMode returned fmi2Error
    assert "fmi2ExitInitializationMode returned fmi2Error" in r.stderr
    assert "m_b = -1 kg is out of range" in r.stderr and "plant (MwipPlant) says" in r.stderr
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--set", "controller.nope=1")
    assert r.returncode == 1 and "MwipSMC2 has no variable nope" in r.stderr  # a wrong name is bad input


def test_exit_codes_are_the_cli_ones(host, folders, tmp_path):
    """One meaning per code, as every mwip-fmi command: 2 the command line, 1 bad input."""
    from mwip_fmi.cosim import exits

    assert (EXIT_DISCARD, EXIT_PYTHON) == (exits.STOPPED, exits.BAD_INPUT)
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stpo", "1")
    assert r.returncode == exits.USAGE and "usage" in r.stderr and "3 stopped early" in r.stderr, r.stderr
    r = _run_host(host, folders["plant"], tmp_path / "nothere", _bare_env())
    assert r.returncode == exits.BAD_INPUT and "nothere" in r.stderr, r.stderr
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--set", "plant.m_b=heavy")
    assert r.returncode == exits.BAD_INPUT and "not a number" in r.stderr, r.stderr


def test_lqr_from_the_fmu_archive_runs_and_exits_cleanly(host, built, folders, tmp_path):
    """The .fmu itself (the host unzips it) and a clean exit after free and dlclose
    (pythonfmu 0.7's binary corrupted the heap at this point)."""
    fmus, _ = built
    controller = fmus["lqr"] if shutil.which("unzip") else folders["lqr"]
    csv = tmp_path / "lqr.csv"
    r = _run_host(host, folders["plant"], controller, _bare_env(), "--stop", "0.5", out=csv)
    assert r.returncode == 0, r.stderr
    assert len(_read_csv(csv)["time"]) == 501


@pytest.mark.skipif(sys.platform == "win32", reason="the libpython search is the Linux/POSIX one")
def test_doctor_for_a_static_interpreter(tmp_path):
    """Py_ENABLE_SHARED=0: a system libpython of the same X.Y, with its own standard library;
    none at all: say how to get one."""
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    cfg = dict(sysconfig.get_config_vars(), Py_ENABLE_SHARED=0)
    libdir = tmp_path / "usr" / "lib" / "x86_64-linux-gnu"
    libdir.mkdir(parents=True)
    (libdir / f"libpython{ver}.so.1.0").write_bytes(b"")
    (tmp_path / "usr" / "lib" / f"python{ver}").mkdir()
    (tmp_path / "usr" / "lib" / f"python{ver}" / "os.py").write_text("")
    found = find_libpython(cfg, system_dirs=[str(libdir)])
    assert found.path == libdir / f"libpython{ver}.so.1.0" and found.home == str((tmp_path / "usr").resolve())
    missing = find_libpython(cfg, system_dirs=[])
    assert missing.path is None and f"apt-get install libpython{ver}" in missing.note


def _valgrind_errors(text: str, ours: tuple[str, ...]) -> list[str]:
    """The memcheck errors whose faulting frame is in our code (the FMU binaries, the host).

    An error's first frame outside valgrind's malloc wrappers and the C library's string
    and memory functions says where the bad access happened.  Python's own start-up noise (uninitialised bytes in int.from_bytes) and
    glibc's strncmp over-reads while loading extension modules (SSE reads past a short
    string) fault in libpython and ld.so, and are not counted; Python runs with
    PYTHONMALLOC=malloc so that pymalloc's arena checks do not flood the report."""
    found = []
    for block in re.split(r"\n==\d+== \n", text):
        head = re.search(r"==\d+== (Invalid (read|write|free)|Mismatched free|.*(freed|uninitialised).*)", block)
        if not head:
            continue
        frames = [ln for ln in re.findall(r"==\d+==    (?:at|by) 0x[0-9A-F]+: (.*)", block)
                  if "vgpreload" not in ln and not re.match(r"(str|mem|wcs)\w* \(", ln)]
        if frames and any(o in frames[0] for o in ours):
            found.append(block)
    return found


@pytest.mark.skipif(shutil.which("valgrind") is None,
                    reason="valgrind is not installed (Debian: apt-get install valgrind; .ci/run installs it)")
def test_valgrind_run_free_unload_reload(host, folders, tmp_path):
    """memcheck over load, instantiate, run, free, dlclose, twice (short: Python under valgrind
    is slow): no invalid read or write and no use of freed memory in the FMUs' or the host's
    frames; the process exits 0 and both runs agree."""
    csv = tmp_path / "v.csv"
    env = _bare_env(PYTHONMALLOC="malloc")
    cmd = ["valgrind", "--error-exitcode=99", "--leak-check=no", "--num-callers=12", str(host),
           str(folders["plant"]), str(folders["smc2"]), "--stop", "0.01", "--repeat", "2", "--out", str(csv)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert "ERROR SUMMARY" in r.stderr, r.stderr[-3000:]
    ours = (str(folders["plant"]), str(folders["smc2"]), str(host), "mwip_host.c")
    bad = _valgrind_errors(r.stderr, ours)
    assert not bad, "\n\n".join(bad)
    assert r.returncode in (0, 99), r.stderr[-3000:]  # 99: memcheck saw Python's own noise (above)
    assert "Process terminating" not in r.stderr
    assert csv.read_text() == Path(f"{csv}.2").read_text()


def test_another_preloaded_libpython_is_refused_not_mixed(host, folders, tmp_path):
    """A host that already has a different libpython loaded (here LD_PRELOADed, not started):
    the runtime does not load a second one beside it (their symbols would mix); it says so."""
    from mwip_fmi.fmu.runtime.pyinfo import find_libpython as ours

    own = ours().path
    other = next((p for p in Path("/usr/lib").glob("*/libpython3*.so.1.0")
                  if own is None or not p.samefile(own)), None)
    if other is None:
        pytest.skip("no second libpython on this machine")
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(LD_PRELOAD=str(other)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert f"the process already has another libpython loaded ({other}" in r.stderr


def test_a_foreign_pythonhome_is_refused_not_aborted(host, folders, tmp_path):
    """Python would abort the host at start-up with a PYTHONHOME that holds no standard library;
    the runtime refuses it with a message instead."""
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(PYTHONHOME=str(tmp_path)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert f"PYTHONHOME={tmp_path} in the environment has no standard library" in r.stderr


def test_messages_for_receivers_need_nothing_of_this_project(host, folders, tmp_path):
    """Issue 21.4: a Python without numpy gets advice that works on an externally managed Python
    (a virtual environment plus MWIP_FMI_PYTHON), and no FMU message names `mwip-fmi doctor`."""
    bare = venv_with(tmp_path / "bare", [])
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(MWIP_FMI_PYTHON=str(bare)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode != 0
    fmu_lines = [line for line in r.stderr.splitlines() if "needs the Python module 'numpy'" in line]
    assert fmu_lines, r.stderr
    text = " ".join(fmu_lines)
    assert f"`{bare} -m venv DIR && DIR/bin/python -m pip install numpy`" in text
    assert "MWIP_FMI_PYTHON=DIR/bin/python" in text and "fmi2Instantiate" in text
    assert "doctor" not in text


def test_missing_python_advice_is_a_venv_not_the_doctor(host, folders, tmp_path):
    env = _bare_env(MWIP_FMI_PYTHON=str(tmp_path / "no-such-python"))
    r = _run_host(host, folders["plant"], folders["smc2"], env, "--stop", "0.01", out=tmp_path / "x.csv")
    line = next(x for x in r.stderr.splitlines() if "no usable Python was found" in x)
    assert "`python3 -m venv DIR && DIR/bin/python -m pip install numpy`" in line
    assert "MWIP_FMI_PYTHON=DIR/bin/python" in line and "doctor" not in line


def test_python_below_the_floor_is_refused_by_name(host, folders, tmp_path):
    """One floor: pyproject's requires-python, compiled into the runtime (PYTHON_FLOOR).  An
    interpreter that says it is 3.8 is refused before anything of it is loaded."""
    from mwip_fmi.fmu.runtime import PYTHON_FLOOR

    floor = re.search(r'^requires-python = "(.*)"$', (ROOT / "pyproject.toml").read_text(), re.MULTILINE)
    assert floor and floor[1] == ">=%d.%d" % PYTHON_FLOOR
    old = tmp_path / "python3.8"
    old.write_text("#!/bin/sh\necho version=3.8.18\necho executable=$0\necho libpython=/nonexistent.so\n")
    old.chmod(0o755)
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(MWIP_FMI_PYTHON=str(old)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "it is Python 3.8.18; the FMUs need Python >= %d.%d" % PYTHON_FLOOR in r.stderr


def test_record_every_keeps_every_kth_row_and_the_last(host, folders, tmp_path):
    """--record-every K writes the rows of steps 0, K, 2K, ... and the last, the same bytes as those
    rows of a run that writes every row; K < 1 is a usage error."""
    every, sparse = tmp_path / "every.csv", tmp_path / "sparse.csv"
    args = ("--stop", "1.003", *_sets(QUIET))
    assert _run_host(host, folders["plant"], folders["smc2"], _bare_env(), *args, out=every).returncode == 0
    assert _run_host(host, folders["plant"], folders["smc2"], _bare_env(), *args, "--record-every", "250",
                     out=sparse).returncode == 0
    rows = every.read_text().splitlines()
    assert len(rows) == 1 + 1004
    assert sparse.read_text().splitlines() == [rows[0], *(rows[1 + k] for k in (0, 250, 500, 750, 1000, 1003))]
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--record-every", "0")
    assert r.returncode == 2 and "--record-every 0" in r.stderr, r.stderr
