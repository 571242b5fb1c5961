"""Every binary in every FMU this project builds is its own and fit to ship.

* linux64: no symbol version newer than GLIBC_2.17 (read from each library's version needs,
  as auditwheel does for manylinux2014), so the FMUs load on CentOS 7 / RHEL 8 / Ubuntu 20.04;
* win64: built with mingw-w64, nothing of pythonfmu's DLLs left, only DLLs every Windows has;
  under wine with no Windows Python, instantiation fails with a message naming every place
  looked at (no crash, no hang), twice in one process (load, free, unload, reload);
* no file of a default build names a path of the building machine;
* the standalone FMUs (C, no Python): the same checks, and their win64 DLLs, stepped under wine
  in a Windows host, give their linux64 libraries' numbers in the same host compiled natively;
  so does the Model Exchange plant's, integrated with its events and differentiated by a Model
  Exchange host (tests/me_platform_host.c).

The FMUs checked are a default build (no ``--record-python``: pythonfmu FMUs, standalone FMUs and
the SSP archives of both) made once for this module.
"""
from __future__ import annotations

import hashlib
import io
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest

import numpy as np

from mwip_fmi.cosim.binaries import STANDALONE
from mwip_fmi.fmu import runtime
from mwip_fmi.fmu.runtime import elf_versions, pe_info

ROOT = Path(__file__).resolve().parents[1]
TEST_TAG = "3.12-mwiptest"
TEST_KEY = rf"HKCU\Software\Python\PythonCore\{TEST_TAG}"
"""The registry key the PEP 514 test writes (and removes: the prefix is shared)."""
WINE_PREFIX = Path(os.environ.get("MWIP_FMI_WINEPREFIX", Path.home() / ".cache" / "mwip-fmi" / "wine-prefix"))


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """A default build (FMUs, standalone FMUs and SSP archives) in a folder of its own."""
    from mwip_fmi.fmu import standalone
    from mwip_fmi.fmu.build import build_fmus, build_ssps

    out = tmp_path_factory.mktemp("shipped")
    infos = build_fmus(out, record_python=False)
    assert all(i.ok for i in infos), [i.problems for i in infos]
    assert all(i.ok for i in build_ssps(out))
    alone = standalone.build_standalone(out, validate=False)
    assert all(i.path is not None and i.ok for i in alone), [(i.kind, i.note, i.problems) for i in alone]
    assert all(i.ok for i in standalone.build_ssps(out, alone))
    return out


def _archives(out: Path):
    """(label, ZipFile) of every FMU built, also those inside the SSP archives."""
    for path in sorted(out.rglob("*.fmu")) + sorted(out.rglob("*.ssp")):
        z = zipfile.ZipFile(path)
        yield str(path.relative_to(out)), z
        for name in z.namelist():
            if name.endswith(".fmu"):
                yield f"{path.relative_to(out)}: {name}", zipfile.ZipFile(io.BytesIO(z.read(name)))


def _fmus(out: Path, standalone: bool = False) -> list[Path]:
    """The pythonfmu FMUs of a build (``standalone``: the standalone ones)."""
    return sorted(p for p in out.rglob("*.fmu") if ("standalone" in p.relative_to(out).parts) == standalone)


def _binaries(z: zipfile.ZipFile, platform: str) -> list[str]:
    folders = tuple(d for (_, p), d in runtime.PLATFORM_DIRS.items() if p == platform)
    return [n for n in z.namelist() if n.startswith(folders) and n.endswith(runtime.SUFFIX[platform])]


def _need(tool: str, why: str) -> str:
    path = shutil.which(tool)
    if not path:
        pytest.skip(f"{tool} is not installed ({why}); .ci/run installs it with apt-get")
    return path


# -- linux64: glibc 2.17 ------------------------------------------------------------------

def test_every_linux_binary_needs_no_glibc_newer_than_2_17(shipped, tmp_path):
    if runtime.compiler() is None:
        pytest.skip("no C compiler: the build keeps pythonfmu's linux64 binary (and says so)")
    readelf = shutil.which("readelf")
    seen = 0
    for label, z in _archives(shipped):
        for name in _binaries(z, "linux64"):
            lib = tmp_path / "lib.so"
            lib.write_bytes(z.read(name))
            assert elf_versions.too_new(lib, (2, 17)) == {}, f"{label}: {name}"
            needs = elf_versions.read_versions(lib).needs
            assert max(elf_versions._version_tuple(v) or (0,) for vs in needs.values() for v in vs) <= (2, 17)
            if readelf:  # an independent reading of the same section, and the libraries needed
                text = subprocess.run([readelf, "-V", "-W", str(lib)], capture_output=True, text=True).stdout
                section = text[text.find(".gnu.version_r"):]
                assert set(re.findall(r"Name: (GLIBC_[\w.]+)", section)) == {v for vs in needs.values() for v in vs}
                dynamic = subprocess.run([readelf, "-d", "-W", str(lib)], capture_output=True, text=True).stdout
                needed = set(re.findall(r"\(NEEDED\).*\[(.+?)\]", dynamic))
                if runtime.binary_kinds(z)["linux64"].startswith(STANDALONE.decode()):
                    assert "libc.so.6" in needed and needed <= {"libc.so.6", "libm.so.6"}, dynamic
                else:  # on a glibc before 2.34 the loader finds dlopen & co. in libdl.so.2
                    assert {"libdl.so.2", "libc.so.6"} <= needed, dynamic
            seen += 1
    # every FMU, standalone ones too, and again inside the SSP archives
    assert seen >= 2 * len(_fmus(shipped)) + len(_fmus(shipped, standalone=True)) + 8, seen


def _cc_on_glibc(at_least: tuple[int, int], otherwise: str) -> str:
    """The C compiler, on a glibc at least ``at_least`` (else skip: ``otherwise`` says why)."""
    import platform as _platform

    cc = runtime.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    if tuple(int(p) for p in _platform.libc_ver()[1].split(".")[:2] or (0,)) < at_least:
        pytest.skip(f"this glibc ({_platform.libc_ver()[1]}) {otherwise}")
    return cc


def test_the_glibc_check_catches_a_library_built_the_plain_way(tmp_path):
    """Without the build's choices (glibc_floor.h, libdl by name) a library that calls dlopen and
    stat needs this machine's glibc: the reader sees it, so the test above can fail."""
    cc = _cc_on_glibc((2, 34), "binds dlopen to GLIBC_2.2.5 anyway")
    src = tmp_path / "plain.c"
    src.write_text("#include <dlfcn.h>\n#include <sys/stat.h>\n"
                   "int f(const char *p) { struct stat s; return dlopen(p, RTLD_NOW) != 0 && stat(p, &s) == 0; }\n")
    lib = tmp_path / "plain.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", str(src), "-o", str(lib), "-ldl"], check=True)
    bad = elf_versions.too_new(lib, (2, 17))
    assert bad.get("dlopen") == "GLIBC_2.34" and bad.get("stat") == "GLIBC_2.33", bad


def test_glibc_floor_binds_libm_exp_log_pow_to_their_2_2_5_versions(tmp_path):
    """exp, log, pow, exp2, log2 are GLIBC_2.29 when linked the plain way on a glibc >= 2.29, and
    GLIBC_2.2.5 with glibc_floor.h force-included, as the standalone build does."""
    cc = _cc_on_glibc((2, 29), "has only the GLIBC_2.2.5 exp & co.")
    src = tmp_path / "m.c"
    src.write_text("#include <math.h>\ndouble f(double x, double y) "
                   "{ return exp(x) + log(y) + pow(x, y) + exp2(x) + log2(y); }\n")
    names = {"exp", "log", "pow", "exp2", "log2"}
    for floor, expected in ((False, "GLIBC_2.29"), (True, "GLIBC_2.2.5")):
        lib = tmp_path / f"m{int(floor)}.so"
        extra = ["-include", str(Path(runtime.__file__).parent / "glibc_floor.h")] if floor else []
        subprocess.run([cc, "-shared", "-fPIC", "-O2", *extra, str(src), "-o", str(lib), "-lm"], check=True)
        symbols = elf_versions.read_versions(lib).symbols
        assert {n: symbols.get(n) for n in names} == dict.fromkeys(names, expected), symbols


# -- win64: the project's DLLs ------------------------------------------------------------

def _upstream_hashes() -> set[str]:
    """sha256 of every binary pythonfmu and pythonfmu3 ship."""
    import pythonfmu
    import pythonfmu3

    return {hashlib.sha256(p.read_bytes()).hexdigest() for mod in (pythonfmu, pythonfmu3)
            for p in Path(mod.__file__).parent.rglob("*") if p.suffix in (".dll", ".so", ".dylib")}


def test_every_binary_is_the_projects_runtime(shipped, tmp_path):
    """Each FMU carries exactly one library per platform (a standalone FMU also one per cross
    platform built), each this runtime (its marker and hash; a standalone FMU: the standalone marker), none byte-identical to pythonfmu's, named
    after the modelIdentifier; the win64 ones import only DLLs every Windows has and export
    only the FMI functions of their version."""
    if runtime.compiler("win64") is None:
        pytest.skip("no mingw-w64 (x86_64-w64-mingw32-gcc): the build keeps pythonfmu's win64 DLLs, and says so")
    upstream = _upstream_hashes()
    assert upstream  # the comparison means something
    native = f"{runtime.MARKER.decode()}{runtime.runtime_id()}".encode()
    for path in _fmus(shipped) + _fmus(shipped, standalone=True):
        marker = STANDALONE if "standalone" in path.parts else native  # C generated from the core
        with zipfile.ZipFile(path) as z:
            binaries = [n for n in z.namelist() if n.startswith("binaries/") and not n.endswith("/")]
            # a standalone FMU also carries each cross platform's (aarch64, macOS) this machine builds
            cross = [p for p in runtime.CROSS_PLATFORMS if marker == STANDALONE and runtime.compiler(p)]
            platforms = [*runtime.PLATFORMS, *cross]
            assert [len(_binaries(z, p)) for p in platforms] == [1] * len(platforms), binaries
            assert len(binaries) == len(platforms), binaries
            for name in binaries:
                data = z.read(name)
                assert marker in data and b"pythonfmu-export" not in data, f"{path.name}: {name}"
                assert hashlib.sha256(data).hexdigest() not in upstream, f"{path.name}: {name}"
            (dll,) = _binaries(z, "win64")
            fmi = "2.0" if dll.startswith("binaries/win64/") else "3.0"
            model = re.search(rb'modelIdentifier="([^"]+)"', z.read("modelDescription.xml")).group(1).decode()
            assert dll == f"{runtime.PLATFORM_DIRS[(fmi, 'win64')]}{model}.dll", dll
            lib = tmp_path / "x.dll"
            lib.write_bytes(z.read(dll))
            assert pe_info.foreign_imports(lib) == [], pe_info.imports(lib)
            exports = pe_info.exports(lib)
            prefix = "fmi2" if fmi == "2.0" else "fmi3"
            assert exports and all(e.startswith(prefix) for e in exports), exports
            assert {f"{prefix}Instantiate" if fmi == "2.0" else "fmi3InstantiateCoSimulation",
                    f"{prefix}FreeInstance"} <= set(exports)


def test_the_table_info_and_doctor_say_which_binary_each_platform_has(shipped):
    from mwip_fmi.cosim.info import describe
    from mwip_fmi.fmu.build import fmu_path, inspect_fmu, slaves, table
    from mwip_fmi.fmu.inspect import inspect_fmu as facts

    infos = [inspect_fmu(k, fmu_path(k, shipped)) for k in slaves()]
    header = table(infos).splitlines()[0]
    assert "linux64 binary" in header and "win64 binary" in header, header
    expected = {p: runtime.compiler(p) is not None for p in runtime.PLATFORMS}
    for i in infos:
        for platform, native in expected.items():
            assert runtime.is_native(i.binaries[platform]) == native, (i.path.name, i.binaries)
    text = describe(next(shipped.rglob("plant_smc2.ssp")))
    line = (f"binaries: linux64 {infos[0].binaries['linux64']}; win64 {infos[0].binaries['win64']}")
    assert text.count(line) == 2, text
    assert facts(infos[0].path).binaries == line.removeprefix("binaries: ")
    doctor = subprocess.run([sys.executable, "-m", "mwip_fmi.doctor", "--fmu", str(infos[0].path)],
                            capture_output=True, text=True, timeout=300).stdout
    assert re.search(rf"{infos[0].path.name} +{re.escape(line.removeprefix('binaries: '))}$", doctor, re.M), doctor
    if expected["win64"]:
        assert "the win64 binary is the native runtime, built with mingw-w64" in doctor, doctor
        assert "pythonfmu's win64 binaries" not in doctor, doctor


def test_without_mingw_the_build_says_which_binary_stays(monkeypatch, tmp_path, capsys):
    from mwip_fmi.fmu import build

    real = runtime.compiler
    monkeypatch.setattr(runtime, "compiler", lambda platform="linux64": None if platform == "win64" else real(platform))
    natives = build._build_natives(tmp_path)
    assert all("win64" not in n for n in natives.values())
    err = capsys.readouterr().err
    assert "runtime for win64 was not built (no mingw-w64" in err and "carry pythonfmu's win64 binary" in err
    assert "carry pythonfmu3's win64 binary" in err


# -- no build-machine path ----------------------------------------------------------------

def _machine_paths() -> list[str]:
    paths = {sys.prefix, sys.base_prefix, sys.executable, str(ROOT), str(Path.home()), str(Path(os.getcwd()))}
    return sorted(p for p in paths if len(p) > 1)


def test_no_file_of_a_default_build_names_a_path_of_this_machine(shipped):
    """The record names the FMU, its imports and GUID, not this machine's Python; no member of
    any archive (sources, binaries, model description, SSD) holds this machine's paths."""
    paths = [p.encode() for p in [*_machine_paths(), str(shipped)]]
    checked = 0
    for label, z in _archives(shipped):
        for name in z.namelist():
            data = z.read(name)
            for p in paths:
                assert p not in data, f"{label}: {name} holds {p.decode()!r}"
            checked += 1
        if f"resources/{runtime.RECORD}" in z.namelist():
            keys = {ln.split("=")[0] for ln in z.read(f"resources/{runtime.RECORD}").decode().splitlines()
                    if "=" in ln and not ln.startswith("#")}
            assert keys == {"fmu", "requires", "guid"}, (label, keys)
    assert checked > 100


def test_the_same_sources_give_the_same_binary_in_any_folder(tmp_path, monkeypatch):
    """Reproducible binaries: a standalone FMU's ``sources/`` compiled again in a folder of another
    name and length give the bytes the FMU ships (the build compiled them in a temporary folder),
    on every platform this machine has a compiler for; so does the native runtime compiled in two
    folders (before: the win64 image base was hashed from the output's path and the macOS install
    name was that path)."""
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.runtime import PLATFORM_DIRS, SUFFIX
    from mwip_fmi.fmu.standalone import STANDALONE_PLATFORMS, c_files, compile_binary, compiler, standalone_dir

    monkeypatch.delenv(runtime.COMPILE_CACHE_ENV, raising=False)  # compile, do not copy
    folders = [tmp_path / "a", tmp_path / "some_other_longer_folder" / "b"]
    with zipfile.ZipFile(standalone_dir(DEFAULT_OUT) / "MwipSMC1.fmu") as z:
        z.extractall(folders[1], [n for n in z.namelist() if n.startswith("sources/")])
        shipped = {n: z.read(n) for n in z.namelist() if n.startswith("binaries/")}
    src = folders[1] / "sources"
    compared = []
    for platform in STANDALONE_PLATFORMS:
        if compiler(platform) is None:
            continue
        out = folders[1] / platform / f"MwipSMC1{SUFFIX[platform]}"  # a DLL's export table names its file
        out.parent.mkdir()
        compile_binary(src, c_files({p.name: b"" for p in src.iterdir()}), out, platform)
        name = f"{PLATFORM_DIRS['2.0', platform]}{out.name}"
        assert out.read_bytes() == shipped[name], f"the standalone {platform} binary depends on the folder it is built in"
        compared.append(platform)
    for platform in runtime.PLATFORMS:
        built = [runtime.build(f / f"rt_{platform}", "2.0", platform) for f in folders]
        if built[0].path is None:
            continue
        assert built[0].path.read_bytes() == built[1].path.read_bytes(), f"the runtime's {platform} binary differs"
        compared.append(f"runtime {platform}")
    assert "linux64" in compared, compared
    print("reproducible:", ", ".join(compared))


def test_record_python_writes_the_interpreter_only_when_asked():
    plain = runtime.record("MwipPlant", ["numpy"])
    recorded = runtime.record("MwipPlant", ["numpy"], record_python=True)
    assert sys.executable not in plain and "executable=" not in plain and "requires=numpy" in plain
    assert {"executable", "libpython", "stdlib"} <= {ln.split("=")[0] for ln in recorded.splitlines()}


# -- win64 under wine ---------------------------------------------------------------------

@pytest.fixture(scope="session")
def wine() -> dict[str, str]:
    """The environment to run wine in: a prefix made once (in a cache folder) and reused, no
    MWIP_FMI_PYTHON (wine passes the Linux environment on) and so no Python at all."""
    _need("wine", "to run the win64 binaries")
    env = {k: v for k, v in os.environ.items() if k not in ("MWIP_FMI_PYTHON", "PYTHONHOME", "PYTHONPATH")}
    env.update(WINEPREFIX=str(WINE_PREFIX), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    if not (WINE_PREFIX / "system.reg").exists():
        WINE_PREFIX.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["wineboot", "-i"], env=env, capture_output=True, text=True, timeout=600)
        subprocess.run(["wineserver", "-w"], env=env, timeout=600)
        if not (WINE_PREFIX / "system.reg").exists():
            pytest.skip(f"wineboot could not make a prefix in {WINE_PREFIX}: {r.stderr[-1000:]}")
    if TEST_TAG in (WINE_PREFIX / "user.reg").read_text(errors="replace"):  # left by an interrupted session
        subprocess.run(["wine", "reg", "delete", TEST_KEY, "/f"], env=env, capture_output=True, timeout=120)
    return env


HOST_NO_COMPILER = {
    "win64": "no mingw-w64 (x86_64-w64-mingw32-gcc) to build the Windows host",
    "linux64": "no C compiler to build the host natively",
}


def build_host(platform: str, source: str, dest: Path) -> Path:
    """A test host (``tests/<source>``) built for ``platform`` (linux64, win64, aarch64-linux) into
    ``dest``, with the flags the FMUs' own binaries have for their arithmetic (no FMA contraction:
    the ME host integrates, and aarch64's gcc contracts by default); skip when there is no compiler."""
    cc = runtime.compiler(platform)
    if cc is None:
        pytest.skip(HOST_NO_COMPILER.get(platform) or f"{runtime.NO_COMPILER[platform]}: no host for {platform}")
    exe = dest / (Path(source).stem + (".exe" if platform == "win64" else ""))
    # win64: C99 printf, the rows' %.17g from libmingwex, not msvcrt's
    extra = ["-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc"] if platform == "win64" else ["-ldl", "-lm"]
    subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-std=gnu99", "-ffp-contract=off", "-fno-fast-math",
                    f"-I{runtime.fmi_include()}", str(ROOT / "tests" / source), "-o", str(exe), *extra], check=True)
    return exe


@pytest.fixture(scope="session")
def win_host(tmp_path_factory) -> Path:
    return build_host("win64", "win_host.c", tmp_path_factory.mktemp("win_host"))


def _windows_path(p: Path) -> str:
    return "Z:" + str(p).replace("/", "\\")


def _wine_run(fmu: Path, tmp_path: Path, win_host: Path, env: dict[str, str], runs: int = 2
              ) -> subprocess.CompletedProcess:
    """Extract ``fmu`` and run its win64 binary in the Windows host under wine ``runs`` times."""
    fmi = "2.0" if fmu.parent.name != "fmi3" else "3.0"
    with zipfile.ZipFile(fmu) as z:
        kinds = runtime.binary_kinds(z)
        if not runtime.is_native(kinds["win64"]):
            pytest.skip(f"{fmu.name} carries {kinds['win64']} for win64 (built without mingw-w64)")
        z.extractall(tmp_path / fmu.stem)
        md = z.read("modelDescription.xml").decode()
    token = re.search(r'\s(?:guid|instantiationToken)="([^"]*)"', md).group(1)
    (dll,) = (tmp_path / fmu.stem).glob("binaries/*/*.dll")
    resources = tmp_path / fmu.stem / "resources"
    location = f"file:///Z:{resources.as_posix()}" if fmi == "2.0" else _windows_path(resources) + "\\"
    return subprocess.run(["wine", str(win_host), fmi[0], _windows_path(dll), location, token, str(runs)],
                          capture_output=True, text=True, env=env, timeout=300)


def _outcome(r: subprocess.CompletedProcess, runs: int = 2) -> list[str]:
    """The error messages of a host run in which every instantiation failed cleanly."""
    out = r.stdout
    assert r.returncode == 3, f"exit {r.returncode}\n{out}\n{r.stderr[-2000:]}"
    assert re.findall(r"^run \d: .*$", out, re.M) == [f"run {i}: instantiation failed" for i in range(1, runs + 1)]
    assert not re.search(r"^log 4 ", out, re.M), out  # never Fatal
    errors = re.findall(r"^log 3 \[\w*\] (.*)$", out, re.M)
    assert len(errors) == runs and len(set(errors)) == 1, out  # the same answer on the reload
    return errors


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_under_wine_without_python_instantiation_fails_twice_naming_what_was_looked_for(
        shipped, wine, win_host, tmp_path, fmi):
    """Each win64 FMU, in a Windows host under wine (no Windows Python installed): load,
    instantiate, free, unload, twice.  Each instantiation returns NULL (fmi2Error /
    fmi3Error logged: the message names the FMU and every place looked at), the host completes
    both runs and exits with its own 'instantiation failed' status: no crash, no hang."""
    folder = shipped / "fmus" if fmi == "2.0" else shipped / "fmus" / "fmi3"
    fmus = sorted(folder.glob("*.fmu"))
    assert fmus
    for fmu in fmus:
        (error,) = set(_outcome(_wine_run(fmu, tmp_path, win_host, wine)))
        assert f"{fmu.stem} cannot run: no usable Python was found" in error, error
        for looked in ("the py launcher: py.exe not found", "python.exe on PATH: no python.exe",
                       r"the registry: no 64-bit Python 3 under HKCU\SOFTWARE\Python", "set MWIP_FMI_PYTHON"):
            assert looked in error, (looked, error)
        assert "%SystemRoot%" in error  # FMI 2.0: '%' escaped for the host's printf; FMI 3.0: plain text


@pytest.fixture(scope="session")
def fake_python(tmp_path_factory) -> Path:
    """A stand-in Windows Python (tests/win_fake_python.c): python.exe, python312.dll, fakedep.dll, Lib\\os.py."""
    cc = runtime.compiler("win64")
    if cc is None:
        pytest.skip("no mingw-w64 (x86_64-w64-mingw32-gcc) to build the stand-in Python")
    d = tmp_path_factory.mktemp("fakepy")
    src = str(ROOT / "tests" / "win_fake_python.c")
    subprocess.run([cc, "-O2", "-DFAKE_DEP", "-shared", src, "-o", str(d / "fakedep.dll"),
                    f"-Wl,--out-implib,{d / 'libfakedep.a'}"], check=True)
    subprocess.run([cc, "-O2", "-DFAKE_DLL", "-shared", src, "-o", str(d / "python312.dll"), f"-L{d}", "-lfakedep"],
                   check=True)
    subprocess.run([cc, "-O2", "-DFAKE_EXE", src, "-o", str(d / "python.exe")], check=True)
    (d / "Lib").mkdir()
    (d / "Lib" / "os.py").write_text("")
    return d


def test_under_wine_mwip_fmi_python_is_asked_and_its_dll_loaded_by_full_path_and_pinned(
        shipped, wine, win_host, fake_python, tmp_path):
    """MWIP_FMI_PYTHON names the stand-in python.exe: the runtime runs it, loads the
    python312.dll it names (whose dependency is found only in the DLL's own folder), once for
    both runs (pinned: the unload of the FMU's library does not unload it), and reports that it is
    no CPython as fmi2Error, naming the variable."""
    env = {**wine, "MWIP_FMI_PYTHON": _windows_path(fake_python / "python.exe"), "FAKE_PYTHON": "describe"}
    r = _wine_run(shipped / "fmus" / "MwipPlant.fmu", tmp_path, win_host, env)
    (error,) = set(_outcome(r))
    assert f"tried: (1) MWIP_FMI_PYTHON={env['MWIP_FMI_PYTHON']}: its library has no Py_InitializeEx" in error, error
    assert r.stdout.count("fake python312.dll loaded; fakedep says 42") == 1, r.stdout
    assert "UNLOADED" not in r.stdout, r.stdout


def test_under_wine_a_python_in_the_registry_is_found(shipped, wine, win_host, fake_python, tmp_path):
    """PEP 514: a Python registered under HKCU\\SOFTWARE\\Python\\PythonCore\\<tag>\\InstallPath is
    asked after the py launcher and PATH (the key is removed again: the prefix is shared)."""
    key = TEST_KEY + r"\InstallPath"
    env = {**wine, "FAKE_PYTHON": "describe"}
    subprocess.run(["wine", "reg", "add", key, "/v", "ExecutablePath", "/d", _windows_path(fake_python / "python.exe"),
                    "/f"], env=env, check=True, capture_output=True, timeout=120)
    try:
        r = _wine_run(shipped / "fmus" / "fmi3" / "MwipPlant.fmu", tmp_path, win_host, env)
    finally:
        subprocess.run(["wine", "reg", "delete", TEST_KEY, "/f"], env=env, capture_output=True, timeout=120)
    (error,) = set(_outcome(r))
    assert (rf"(3) the registry (HKCU\SOFTWARE\Python\PythonCore\{TEST_TAG}: "
            f"{_windows_path(fake_python / 'python.exe')}): its library has no Py_InitializeEx") in error, error
    assert "fmi3InstantiateCoSimulation" in error and r.stdout.count("fake python312.dll loaded") == 1


# -- standalone FMUs: the win64 DLL under wine gives the linux64 library's numbers ----------

@pytest.fixture(scope="session")
def native_host(tmp_path_factory) -> Path:
    """tests/win_host.c compiled for this machine (dlopen in place of LoadLibrary)."""
    return build_host("linux64", "win_host.c", tmp_path_factory.mktemp("native_host"))


def _variables(fmu: Path) -> tuple[str, dict[str, int]]:
    """The FMU's token and {name: value reference} of its Real (Float64) variables."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    return md.guid, {v.name: v.valueReference for v in md.modelVariables if v.type in ("Real", "Float64")}


def _library(fmu: Path, platform: str, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        (name,) = _binaries(z, platform)
        return Path(z.extract(name, dest / fmu.stem))


def _rows(r: subprocess.CompletedProcess, runs: int) -> tuple[np.ndarray, list[str]]:
    """The rows and the stop lines of a stepping run that completed ``runs`` times; both runs
    (load, step, free, unload, and again) give the same rows."""
    out = r.stdout
    assert r.returncode == 0, f"exit {r.returncode}\n{out[-3000:]}\n{r.stderr[-2000:]}"
    assert not re.search(r"^log [34] ", out, re.M), out[-3000:]  # never Error or Fatal
    assert re.findall(r"^run \d: .*$", out, re.M) == [f"run {i}: instantiated" for i in range(1, runs + 1)]
    parts = re.split(r"^run \d: instantiated$", out, flags=re.M)[:runs]
    tables = [[[float(x) for x in ln[4:].split(",")] for ln in p.splitlines() if ln.startswith("row ")] for p in parts]
    stops = [re.findall(r"^stop .*$", p, re.M) for p in parts]
    assert all(t == tables[0] for t in tables) and all(st == stops[0] for st in stops)
    return np.array(tables[0]), stops[0]


WINE_CASES = {
    # the plant alone, a constant wheel torque, Table III's push moved into the run (and so every
    # disturbance drawn: damping, noise, the push): it falls at 0.885 s
    "plant": [("plant", {"tau": 5.0, "tau1_t_on": 0.2, "tau1_t_off": 0.6})],
    # a controller alone, constant measurements (a tilted body, a turning wheel)
    "controller": [("controller", {"th_w": 0.3, "th_b": 0.05, "dth_w": 1.0, "dth_b": -0.1})],
    # the closed loop: measurements to the controller, its torque to the plant (every disturbance on)
    "closed loop": [("plant", {"tau1_t_on": 0.2, "tau1_t_off": 0.6}), ("controller", {})],
}
MEASURED = {"th_w_meas": "th_w", "th_b_meas": "th_b", "dth_w_meas": "dth_w", "dth_b_meas": "dth_b"}
PLANT_OUTS = ("th_w", "th_b", "dth_w", "dth_b", "th_b_meas", "dth_w_meas", "tau1")
MEASURED_DIFFERENCE: dict[str, float] = {}
"""The largest relative difference measured per case (printed; docs/standalone.md quotes it)."""


def _host_args(fmus: list[tuple[Path, dict[str, float]]], libs: list[str]) -> tuple[list[str], list[str]]:
    """The host's arguments before <runs> (library, resources, token) and after it: 1 s at 1 ms,
    the sets and outputs, and for a second FMU its own and the connections."""
    entries, refs = [], []
    for (fmu, sets), lib in zip(fmus, libs):
        token, vr = _variables(fmu)
        refs.append(vr)
        outs = [vr[n] for n in (PLANT_OUTS if "th_b_meas" in vr else ("tau",))]
        entries.append([lib, "", token, ",".join(f"{vr[n]}={v!r}" for n, v in sets.items()) or "-",
                        ",".join(map(str, outs))])
    rest = ["1.0", "0.001", *entries[0][3:]]
    if len(fmus) == 2:  # 1 = plant, 2 = controller: measurements to it, then its torque back
        plant, ctrl = refs
        conn = [f"1:{plant[m]}>2:{ctrl[n]}" for m, n in MEASURED.items()] + [f"2:{ctrl['tau']}>1:{plant['tau']}"]
        rest += [*entries[1], ",".join(conn)]
    return entries[0][:3], rest


def standalone_cases(folder: Path) -> list[tuple[str, list[tuple[Path, dict]]]]:
    """:data:`WINE_CASES` over the standalone FMUs in ``folder``: the plant once, each controller
    alone and in a loop with the plant, as (label, [(fmu, start values), ...])."""
    from mwip_fmi.core.controllers import REGISTRY
    from mwip_fmi.fmu.interface import PLANT, model_name

    cases = []
    for kind in REGISTRY.kinds():
        fmu = {"plant": folder / f"{model_name(PLANT)}.fmu", "controller": folder / f"{model_name(kind)}.fmu"}
        for case, parts in WINE_CASES.items():
            if case != "plant" or kind == REGISTRY.kinds()[0]:
                cases.append((f"{case} {kind}" if case != "plant" else case, [(fmu[p], sets) for p, sets in parts]))
    return cases


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_under_wine_each_standalone_dll_steps_to_its_linux_librarys_numbers(
        shipped, wine, win_host, native_host, tmp_path, fmi):
    """Each standalone FMU's win64 DLL, stepped under wine in the Windows host (tests/win_host.c),
    1 s at 1 ms, twice in one process: the plant with a constant torque, each controller with
    constant inputs, and each plant + controller loop; the same source compiled natively steps
    the linux64 libraries.  The same rows (the same fall), within 1e-12 of each column's largest
    magnitude: the C libraries' sin, cos, exp may round differently in the last bit."""
    from mwip_fmi.fmu.standalone import standalone_dir

    cases = standalone_cases(standalone_dir(shipped, fmi))
    worst = 0.0
    for label, fmus in cases:
        tables = {}
        for platform, host, env in (("win64", win_host, wine), ("linux64", native_host, None)):
            libs = [_library(f, platform, tmp_path / platform) for f, _ in fmus]
            names = [_windows_path(p) if platform == "win64" else str(p) for p in libs]
            first, rest = _host_args(fmus, names)
            cmd = ([_need("wine", "to run the win64 binaries"), str(host)] if platform == "win64" else [str(host)])
            r = subprocess.run([*cmd, fmi[0], *first, "2", *rest], capture_output=True, text=True, env=env,
                               timeout=300)
            tables[platform] = _rows(r, 2)
        (win, win_stop), (lin, lin_stop) = tables["win64"], tables["linux64"]
        assert win_stop == lin_stop and win.shape == lin.shape and len(lin) > 500, (label, win_stop, win.shape)
        if not label.startswith("controller"):  # a controller with constant inputs: a constant torque
            assert np.ptp(lin[:, 1:], axis=0).max() > 0, label  # outputs that move
        scale = np.maximum(np.abs(lin).max(axis=0), np.finfo(float).tiny)
        rel = float((np.abs(win - lin) / scale).max())
        MEASURED_DIFFERENCE[f"{fmi} {label}"] = rel
        assert rel <= 1e-12, (label, rel)
        worst = max(worst, rel)
    print(f"FMI {fmi}: {len(cases)} runs, largest relative difference win64 - linux64: {worst:.3g}",
          {k: f"{v:.3g}" for k, v in MEASURED_DIFFERENCE.items() if k.startswith(fmi)})


# -- the Model Exchange plant: the same integration on every platform that runs here --------

ME_H = 2.5e-3
"""The ME host's fixed step (s): the noise samples (every 1 ms) fall inside the steps, as time events."""
ME_STOP = 1.0
ME_CASES = {
    # the co-simulation "plant" case's torque and push (every disturbance on): the fall is the
    # state event that ends the run (terminateSimulation)
    "fall": {"tau": 5.0, "tau1_t_on": 0.2, "tau1_t_off": 0.6},
    # the same with fall_action = hold: past the state event the body lies still and the run goes on
    "hold": {"tau": 5.0, "tau1_t_on": 0.2, "tau1_t_off": 0.6, "fall_action": 1},
}
ME_OUTS = ("th_b_meas", "dth_w_meas", "dth_b_meas", "distance", "tau1")
ME_JAC_EVERY = 40
"""The Jacobian of the derivatives and outputs by the states and inputs every 40 steps (0.1 s)."""
ME_WINE_REL_TOL = 1e-12
"""The largest difference win64 - linux64 of the ME host's rows and Jacobians, relative to each
column's largest magnitude, that the wine test allows (the Windows math functions may round a
result differently in the last bit)."""


def me_host_args(fmu: Path, library: str, sets: dict[str, float], runs: int = 2) -> list[str]:
    """tests/me_platform_host.c's arguments after the FMI version for ``fmu``'s ``library``: its
    token, sizes, 1 s at :data:`ME_H` with ``sets``, the outputs :data:`ME_OUTS`, the Jacobian of
    every derivative and those outputs by every state and input."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    vr = {v.name: v for v in md.modelVariables}
    kind = {"Real": "r", "Float64": "r", "Integer": "i", "Int32": "i", "Boolean": "b"}
    states = [d.variable.derivative.name for d in md.derivatives]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    refs = lambda names: ",".join(str(vr[n].valueReference) for n in names)  # noqa: E731
    entry = ",".join(f"{kind[vr[n].type]}{vr[n].valueReference}={float(v)!r}" for n, v in sets.items()) or "-"
    nz = md.numberOfEventIndicators or len(getattr(md, "eventIndicators", None) or [])
    return [library, md.guid, str(len(states)), str(nz), str(runs), repr(ME_STOP), repr(ME_H), entry,
            refs(ME_OUTS), refs([*states, *inputs]), refs([*(d.variable.name for d in md.derivatives), *ME_OUTS]),
            str(ME_JAC_EVERY)]


def me_rows(r: subprocess.CompletedProcess, runs: int = 2) -> dict[str, Any]:
    """What a run of tests/me_platform_host.c that completed ``runs`` times wrote: ``rows`` (time,
    states, derivatives, event indicator, outputs), ``jac`` (time, then one column of the Jacobian
    per known), ``events`` [(time, kind)], ``stop`` (the time the FMU asked to terminate, or None)
    and ``log`` (its messages); every run (load, integrate, free, unload, and again) the same."""
    out = r.stdout.replace("\r\n", "\n")
    assert r.returncode == 0, f"exit {r.returncode}\n{out[-3000:]}\n{r.stderr[-2000:]}"
    assert not re.search(r"^(log [34] |failed )", out, re.M), out[-3000:]  # never Error or Fatal
    assert re.findall(r"^run \d: .*$", out, re.M) == [f"run {i}: completed" for i in range(1, runs + 1)], out[-3000:]
    parts = re.split(r"^run \d: completed$", out, flags=re.M)[:runs]
    assert all(p.strip() == parts[0].strip() for p in parts), "the runs differ"
    lines = parts[0].strip().splitlines()
    table = lambda tag: np.array([[float(x) for x in ln[len(tag) + 1:].split(",")]  # noqa: E731
                                  for ln in lines if ln.startswith(tag + " ")])
    events = [(float(ln.split()[1]), ln.split()[2]) for ln in lines if ln.startswith("event ")]
    stops = [float(ln.split()[1]) for ln in lines if ln.startswith("stop ")]
    return {"rows": table("row"), "jac": table("jac"), "events": events, "stop": stops[0] if stops else None,
            "log": [ln for ln in lines if ln.startswith("log ")]}


def me_run_is_a_real_one(run: dict[str, Any], case: str) -> None:
    """The linux64 run of ``case`` did what the case is for: every noise sample a time event, tau1's
    two edges, the fall a state event (a Warning said once) that ends the run ("fall") or after which
    the body lies still to the stop time ("hold"), and Jacobians that move along the run."""
    rows, times = run["rows"], [t for t, kind in run["events"] if kind == "time"]
    (fall,) = [t for t, kind in run["events"] if kind == "state"]
    assert len(times) > 0.8 * fall / 1e-3 and any(abs(t - 0.2) < 1e-12 for t in times), len(times)
    assert any(abs(t - 0.6) < 1e-12 for t in times)
    (said,) = run["log"]
    assert said.startswith("log 1 ") and "the body fell" in said, said
    assert 0.8 < fall < ME_STOP and abs(rows[:, 2][rows[:, 0] >= fall]).min() >= np.pi / 2  # th_b
    jac_t = run["jac"][:, 0]
    if case == "fall":
        assert run["stop"] == fall and rows[-1, 0] == fall
    else:
        assert run["stop"] is None and rows[-1, 0] == ME_STOP
        after = rows[rows[:, 0] > fall]
        assert len(after) > 40 and np.all(after[:, 3:5] == 0.0) and np.all(after[:, 5:9] == 0.0)  # rates, derivatives
        jac = run["jac"][jac_t > fall][:, 1:].reshape(-1, 6, 4 + len(ME_OUTS))  # [time, known, unknown]
        assert len(jac) and np.all(jac[:, :, :4] == 0.0)  # d der / d (states, inputs): 0 while it lies still
    before = run["jac"][jac_t < fall]
    assert len(before) >= 8 and np.ptp(before[:, 1:], axis=0).max() > 1.0


def me_difference(a: dict[str, Any], b: dict[str, Any]) -> float:
    """The largest difference of the rows and Jacobians of two runs of one case, relative to each
    column's largest magnitude; the same events, stop and log (times to that relative difference)."""
    assert [k for _, k in a["events"]] == [k for _, k in b["events"]] and a["log"] == b["log"]
    assert a["rows"].shape == b["rows"].shape and a["jac"].shape == b["jac"].shape
    assert (a["stop"] is None) == (b["stop"] is None)
    worst = 0.0
    for key in ("rows", "jac"):
        scale = np.maximum(np.abs(b[key]).max(axis=0), np.finfo(float).tiny)
        worst = max(worst, float((np.abs(a[key] - b[key]) / scale).max()))
    return worst


def run_me_case(cmd: list[str], fmu: Path, library: str, sets: dict[str, float], fmi: str,
                env: dict[str, str] | None = None) -> dict[str, Any]:
    r = subprocess.run([*cmd, fmi[0], *me_host_args(fmu, library, sets)], capture_output=True, text=True, env=env,
                       timeout=300)
    return me_rows(r)


ME_MEASURED: dict[str, float] = {}
"""The largest relative difference win64 - linux64 per FMI version and ME case (printed)."""


@pytest.fixture(scope="session")
def win_me_host(tmp_path_factory) -> Path:
    return build_host("win64", "me_platform_host.c", tmp_path_factory.mktemp("win_me_host"))


@pytest.fixture(scope="session")
def native_me_host(tmp_path_factory) -> Path:
    """tests/me_platform_host.c compiled for this machine."""
    return build_host("linux64", "me_platform_host.c", tmp_path_factory.mktemp("native_me_host"))


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_under_wine_the_me_plant_integrates_and_differentiates_to_its_linux_librarys_numbers(
        shipped, wine, win_me_host, native_me_host, native_host, tmp_path, fmi):
    """MwipPlantME.fmu's win64 DLL under wine in tests/me_platform_host.c (RK4 at 2.5 ms over the
    FMU's derivatives, the noise samples and tau1's edges as time events, the fall a state event
    located by bisection; the Jacobian by fmiXGetDirectionalDerivative every 0.1 s), 1 s twice in
    one process, with the fall ending the run and with fall_action = hold; the same host source
    compiled natively on the linux64 library: the same events, rows and Jacobians, within
    ME_WINE_REL_TOL of each column's largest magnitude.  The linux64 run is checked for what it is
    for, and its fall is within the co-simulation plant's step of that plant's fall in the same case."""
    from mwip_fmi.fmu.standalone import standalone_dir
    from mwip_fmi.fmu.standalone.me import ME_MODEL

    folder = standalone_dir(shipped, fmi)
    fmu = folder / f"{ME_MODEL}.fmu"
    wine_cmd = [_need("wine", "to run the win64 binaries"), str(win_me_host)]
    falls = {}
    for case, sets in ME_CASES.items():
        runs = {}
        for platform, cmd, env in (("win64", wine_cmd, wine), ("linux64", [str(native_me_host)], None)):
            lib = _library(fmu, platform, tmp_path / platform)
            runs[platform] = run_me_case(cmd, fmu, _windows_path(lib) if platform == "win64" else str(lib), sets, fmi,
                                         env)
        me_run_is_a_real_one(runs["linux64"], case)
        falls[case] = next(t for t, kind in runs["linux64"]["events"] if kind == "state")
        ME_MEASURED[f"{fmi} {case}"] = rel = me_difference(runs["win64"], runs["linux64"])
        assert rel <= ME_WINE_REL_TOL, (case, rel)
    # the co-simulation plant in the same case (1 ms steps) reports the fall at the end of its step
    cs = [(folder / "MwipPlant.fmu", dict(ME_CASES["fall"]))]
    first, rest = _host_args(cs, [str(_library(cs[0][0], "linux64", tmp_path / "cs"))])
    _, (stop,) = _rows(subprocess.run([str(native_host), fmi[0], *first, "1", *rest], capture_output=True, text=True,
                                      timeout=300), 1)
    cs_fall = float(stop.split()[1])
    assert falls["fall"] == falls["hold"] and cs_fall - 1e-3 < falls["fall"] <= cs_fall, (cs_fall, falls)
    print(f"FMI {fmi}: ME plant under wine, largest relative difference win64 - linux64:",
          {k: f"{v:.3g}" for k, v in ME_MEASURED.items() if k.startswith(fmi)})
