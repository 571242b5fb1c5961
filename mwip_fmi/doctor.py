"""``mwip-fmi doctor``: what a non-Python FMI host will do with the FMUs on this machine.

The FMUs run Python *inside the host process*.  Their linux64 and win64 binaries are this
project's native runtime (:mod:`mwip_fmi.fmu.runtime`): in a Python host it uses the host's
interpreter; elsewhere it loads the one ``MWIP_FMI_PYTHON`` names, else the Python recorded
at build time (only ``mwip-fmi build --record-python`` records one), else ``python3`` on
``PATH`` (on Windows: the py launcher, ``python.exe`` on PATH, the registry) by itself.  So the
doctor says which Python that will be here and whether it has the modules the FMUs import, and
which binary each FMU carries for each platform.

An FMU that still carries pythonfmu's (pythonfmu3's) own binary (a build without a C compiler
or without mingw-w64 for Windows) is not linked against libpython and needs the host to
provide it:

* the shared Python library (``LD_PRELOAD=libpython3.X.so.1.0`` on Linux;
  ``python3.dll`` and ``python3X.dll`` on ``PATH`` on Windows),
* where that interpreter's standard library is (``PYTHONHOME``), and
* where the packages the FMUs import are (``PYTHONPATH``).

Only for those does the doctor print settings; ``--shell`` prints only the ``export``
lines for ``eval "$(mwip-fmi doctor --shell)"`` (none when no FMU needs them).
"""
from __future__ import annotations

import argparse
import ctypes
import importlib
import importlib.metadata
import os
import platform
import shlex
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from .cosim import exits
from .fmu import runtime
from .fmu.build import default_fmus, source_imports
from .fmu.inspect import FmuFacts, inspect_fmu, symbol_versions, version_key
from .fmu.runtime.pyinfo import LibPython, find_libpython

__all__ = ["Report", "diagnose", "doctor", "find_libpython", "register_cli", "main"]


@dataclass
class Package:
    name: str
    version: str | None = None
    location: str | None = None  # the sys.path entry it is imported from
    error: str | None = None


@dataclass
class RuntimePython:
    """The Python the native runtime will start in a host that has none."""
    origin: str  # "the Python recorded at build time", "MWIP_FMI_PYTHON=...", "python3 on PATH"
    info: dict[str, str]  # pyinfo's description (version, executable, libpython, home, stdlib)
    modules: list[Package]
    error: str | None = None  # why the runtime could not use it


@dataclass
class Report:
    python: str  # "CPython 3.11.7"
    executable: str
    version: tuple[int, int]
    requires_python: str | None
    fmus: list[FmuFacts]
    packages: list[Package]
    libpython: LibPython
    runtime: list[str]  # findings on glibc / libstdc++ (Linux)
    native_python: RuntimePython | None = None  # for the FMUs with the native runtime
    env: dict[str, str] = field(default_factory=dict)  # the settings a host needs (pythonfmu binaries)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


# -- what the FMUs need ------------------------------------------------------------------

def check_package(name: str) -> Package:
    """Import ``name`` here, as the embedded interpreter will, and say from where."""
    try:
        mod = importlib.import_module(name)
    except Exception as e:  # an ImportError, or a broken install raising anything else
        return Package(name, error=f"{type(e).__name__}: {e}")
    version = getattr(mod, "__version__", None)
    if version is None:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "?"
    file = getattr(mod, "__file__", None)
    location = None
    if file:
        p = Path(file).resolve()
        # a package's __init__.py sits one level deeper than a plain module
        location = str(p.parent.parent if p.name == "__init__.py" else p.parent)
    return Package(name, str(version), location)


# -- the Python the native runtime will use --------------------------------------------

_MODULES_SCRIPT = """
import importlib, json, sys
out = {}
for name in sys.argv[1:]:
    try:
        m = importlib.import_module(name)
        out[name] = [str(getattr(m, "__version__", "?")), getattr(m, "__file__", None) or "", None]
    except Exception as e:
        out[name] = [None, None, f"{type(e).__name__}: {e}"]
print(json.dumps(out))
"""


def _run_python(exe: str, args: list[str]) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return None


def _query(exe: str) -> tuple[dict[str, str], str | None]:
    """pyinfo of the interpreter ``exe``, as the runtime asks it (MWIP_FMI_PYTHON, python3)."""
    r = _run_python(exe, [str(Path(runtime.__file__).parent / "pyinfo.py")])
    if r is None or r.returncode != 0:
        return {}, f"cannot run {exe}" + (f": {r.stderr.strip()[-300:]}" if r is not None else "")
    info = {}
    for line in r.stdout.splitlines():
        key, _, value = line.partition("=")
        info.setdefault(key, value)
    return info, info.get("error") or None


def _unusable(info: dict[str, str]) -> str | None:
    """Why the runtime could not start this Python (the checks of pyrt.c's use_candidate)."""
    lib, stdlib = info.get("libpython", ""), info.get("stdlib", "")
    if info.get("error"):
        return info["error"]
    if not lib or not Path(lib).is_file():
        return f"its shared library {lib or '(none)'} does not exist"
    if not (Path(stdlib) / "os.py").is_file():
        return f"its standard library is not at {stdlib or '(not recorded)'}"
    if not info.get("executable") or not Path(info["executable"]).exists():
        return f"its interpreter {info.get('executable') or '(none)'} does not exist"
    return None


def runtime_python(record: dict[str, str], requires: list[str]) -> RuntimePython:
    """The Python the native runtime picks here (the order of pyrt.c's acquire_locked) and
    whether it can import the modules the FMUs need."""
    env = os.environ.get(runtime.ENV_PYTHON)
    if env:
        info, err = _query(env)
        choice = RuntimePython(f"{runtime.ENV_PYTHON}={env}", info, [], err or _unusable(info))
    else:
        choice = RuntimePython("the Python recorded at build time", record, [],
                               _unusable(record) if record.get("executable") else "none recorded (built without "
                               "--record-python)")
        if choice.error:
            info, err = _query("python3")
            fallback = RuntimePython("python3 on PATH", info, [], err or _unusable(info))
            if not fallback.error:
                choice = fallback
            else:
                choice.error += f"; python3 on PATH: {fallback.error}"
    exe = choice.info.get("executable")
    if not choice.error and exe and requires:
        r = _run_python(exe, ["-c", _MODULES_SCRIPT, *requires])
        try:
            import json

            found = json.loads(r.stdout) if r is not None else {}
        except ValueError:
            found = {}
        for name in requires:
            version, file, error = found.get(name, [None, None, "could not be checked"])
            location = str(Path(file).parent.parent if file.endswith("__init__.py") else Path(file).parent) \
                if file else None
            choice.modules.append(Package(name, version, location, error))
    return choice


# -- the C/C++ runtime the wrapper binary needs (Linux) ----------------------------------

def _loaded_path(soname: str) -> Path | None:
    """Where the dynamic loader finds ``soname`` (load it, then read /proc/self/maps)."""
    try:
        ctypes.CDLL(soname)
        with open("/proc/self/maps") as f:
            for line in f:
                path = line.split()[-1]
                if os.path.basename(path).startswith(soname):
                    return Path(path)
    except OSError:
        return None
    return None


def check_runtime(fmus: list[FmuFacts]) -> tuple[list[str], list[str]]:
    """(findings, problems) for the glibc and libstdc++ symbol versions the FMU binaries need."""
    needs: dict[str, str] = {}
    for f in fmus:
        for lib, v in f.binary_needs.items():
            if lib not in needs or version_key(v) > version_key(needs[lib]):
                needs[lib] = v
    findings, problems = [], []
    libs = {"GLIBC": "libc.so.6", "GLIBCXX": "libstdc++.so.6"}
    for lib in ("GLIBC", "GLIBCXX"):
        if lib not in needs:
            continue
        want = needs[lib]
        path = _loaded_path(libs[lib])
        have = symbol_versions(path.read_bytes()).get(lib, []) if path else []
        if want in have:
            findings.append(f"{lib}_{want} needed, provided by {path}")
        else:
            problems.append(f"the FMU binaries need {lib}_{want} but "
                            + (f"{path} provides up to {lib}_{have[-1]}" if have else f"{libs[lib]} was not found")
                            + (" (libstdc++ of GCC 12 or newer is needed)" if lib == "GLIBCXX" else
                               " (a newer Linux distribution is needed)"))
    return findings, problems


# -- the diagnosis ----------------------------------------------------------------------

def diagnose(fmus: list[Path] | None = None) -> Report:
    """Inspect the FMUs (default: the built ones) and this machine; say what a host needs."""
    paths = default_fmus() + _standalone_fmus() if fmus is None else [Path(p) for p in fmus]
    problems: list[str] = []
    facts = []
    for p in paths:
        try:
            facts.append(inspect_fmu(p))
        except (OSError, KeyError, zipfile.BadZipFile, SyntaxError) as e:
            problems.append(f"cannot inspect {p}: {e}")
    native = [f for f in facts if f.native]
    legacy = [f for f in facts if not f.native and not f.standalone]
    short = _shortener([f.path for f in facts])
    if facts:
        imports = sorted({n for f in legacy for n in f.requires})
    else:
        imports = source_imports()
    try:
        requires = importlib.metadata.metadata("mwip-fmi").get("Requires-Python")
    except importlib.metadata.PackageNotFoundError:
        requires = None
    ver = (sys.version_info.major, sys.version_info.minor)
    report = Report(python=f"{platform.python_implementation()} {platform.python_version()}",
                    executable=sys.executable, version=ver, requires_python=requires, fmus=facts,
                    packages=[check_package(n) for n in imports], libpython=find_libpython(), runtime=[],
                    problems=problems)
    if native:
        needed = sorted({n for f in native for n in f.requires})
        report.native_python = choice = runtime_python(native[0].record, needed)
        names = ", ".join(short(f.path) for f in native)
        if choice.error:
            problems.append(f"the native runtime of {names} finds no usable Python here ({choice.origin}: "
                            f"{choice.error}); set {runtime.ENV_PYTHON} to a Python 3 with {', '.join(needed)}")
        for pkg in choice.modules:
            if pkg.error:
                problems.append(f"{names} import {pkg.name}, which {choice.info.get('executable')} cannot import "
                                f"({pkg.error}); install it: {choice.info.get('executable')} -m pip install "
                                f"{pkg.name}, or set {runtime.ENV_PYTHON} to a Python that has it")
    if legacy or not facts:
        if platform.python_implementation() != "CPython":
            problems.append("pythonfmu's wrapper embeds CPython; run doctor with the CPython that has numpy")
        for pkg in report.packages:
            if pkg.error:
                problems.append(f"the FMUs import {pkg.name}, which this Python cannot import ({pkg.error}); "
                                f"install it: {sys.executable} -m pip install {pkg.name}")
        if report.libpython.path is None:
            problems.append(report.libpython.note)
    plat = {"linux": ("linux64", "x86_64-linux"), "win32": ("win64", "x86_64-windows"),
            "darwin": ("darwin64", "x86_64-darwin", "aarch64-darwin")}.get(sys.platform, (sys.platform,))
    for f in facts:
        if not set(plat) & set(f.platforms):
            problems.append(f"{short(f.path)} has no {plat[0]} binary (it has {', '.join(f.platforms) or 'none'}): "
                            f"{f.generation_tool} does not ship one, so no host on this platform can load it")
    if sys.platform.startswith("linux"):
        report.runtime, runtime_problems = check_runtime(facts)
        problems += runtime_problems
    report.env = host_environment(report) if (legacy or not facts) else {}
    report.problems[:] = list(dict.fromkeys(problems))  # one line per problem, however many FMUs share it
    return report


def _shortener(paths: list[Path]):
    """A path below the folder all ``paths`` share (fmi3/MwipPlant.fmu: FMI 2.0 and 3.0 FMUs have one name)."""
    root = Path(os.path.commonpath([p.parent for p in paths])) if paths else Path()
    return lambda p: str(p.relative_to(root)) if p.is_relative_to(root) else str(p)


def _standalone_fmus() -> list[Path]:
    """The standalone FMUs ``mwip-fmi build`` made (every FMI version), when they exist."""
    from .fmu.build import DEFAULT_OUT, FMI_VERSIONS, slaves
    from .fmu.interface import model_name
    from .fmu.standalone import standalone_dir

    return [p for fmi in FMI_VERSIONS for p in (standalone_dir(DEFAULT_OUT, fmi) / f"{model_name(k)}.fmu"
                                              for k in slaves()) if p.exists()]


def host_environment(report: Report) -> dict[str, str]:
    """The environment variables a host process needs (empty entries are left out)."""
    path = []
    for pkg in report.packages:
        if pkg.location and pkg.location not in path:
            path.append(pkg.location)
    env: dict[str, str] = {}
    lib = report.libpython
    if sys.platform == "win32":
        # python3.dll forwards to python3X.dll; both sit beside python.exe of a python.org install
        env["PATH"] = f"{sys.base_prefix};%PATH%"
    elif lib.path is not None:
        env["LD_PRELOAD" if sys.platform != "darwin" else "DYLD_INSERT_LIBRARIES"] = str(lib.path)
    if lib.home and sys.platform != "win32":
        env["PYTHONHOME"] = lib.home
    if path:
        env["PYTHONPATH"] = os.pathsep.join(path)
    return env


def shell_lines(report: Report) -> list[str]:
    if sys.platform == "win32":
        return [f"set {k}={v}" for k, v in report.env.items()]
    return [f"export {k}={shlex.quote(v)}" for k, v in report.env.items()]


# -- output -----------------------------------------------------------------------------

def _names(r: Report, native: bool) -> str:
    return ", ".join(_short(r, f) for f in r.fmus if f.native == native)


def _short(r: Report, f: FmuFacts) -> str:
    """The FMU's path below the folder all inspected FMUs share (fmi3/MwipPlant.fmu)."""
    return _shortener([g.path for g in r.fmus])(f.path)


def _native_lines(r: Report) -> list[str]:
    rp = r.native_python
    names = _names(r, True)
    out = [f"Native runtime ({names}): what it does in a host without Python (a C/C++ program, fmuCheck,",
           "fmusim, OMSimulator, Simulink); in a Python host (fmpy, libcosim) it uses the host's interpreter."]
    if rp is None:
        return out
    info = rp.info
    state = f"NOT USABLE: {rp.error}" if rp.error else "usable"
    out.append(f"  Python:    {info.get('version', '?')} {info.get('executable', '?')} ({rp.origin}; {state})")
    if info.get("libpython"):
        out.append(f"  library:   {info['libpython']} (loaded by the runtime itself: no LD_PRELOAD)")
    if info.get("stdlib"):
        out.append(f"  stdlib:    {info['stdlib']}")
    for p in rp.modules:
        out.append(f"  module {p.name:<8} MISSING  {p.error}" if p.error else
                   f"  module {p.name:<8} {p.version:<10} from {p.location}")
    out.append(f"  Nothing to set. {runtime.ENV_PYTHON}=/path/to/python picks another interpreter.")
    return out


def _legacy_lines(r: Report) -> list[str]:
    out: list[str] = []
    out.append("Python")
    out.append(f"  this interpreter:  {r.python} ({r.executable}), prefix {sys.base_prefix}")
    need = f"CPython {r.requires_python}" if r.requires_python else "CPython 3"
    out.append(f"  the FMUs need:     {need} with the packages below, built for that same Python "
               f"{r.version[0]}.{r.version[1]}")
    out.append("")
    out.append("Packages the FMUs import (beyond the standard library and what they bundle)")
    for p in r.packages:
        if p.error:
            out.append(f"  {p.name:<8} MISSING  {p.error}")
        else:
            out.append(f"  {p.name:<8} {p.version:<10} from {p.location}")
    out.append("")
    if sys.platform != "win32":
        out.append("Shared Python library")
        lib = r.libpython
        out.append(f"  {lib.path}: {lib.note}" if lib.path else f"  MISSING: {lib.note}")
        if lib.path and lib.home:
            out.append(f"  its standard library: {lib.home}")
        for line in r.runtime:
            out.append(f"  C/C++ runtime: {line}")
        out.append("")
        out.append("Host settings: set them in the environment that starts the host (the shell that runs")
        out.append("OMEdit/OMSimulator/MATLAB or your program), not globally, since PYTHONHOME and PYTHONPATH")
        out.append("also steer every other Python started from there:")
        for line in shell_lines(r):
            out.append(f"  {line}")
        out.append('  or: eval "$(mwip-fmi doctor --shell)"')
    else:
        out.append("Windows host settings (not verified by this project's tests)")
        out.append(f"  python3.dll and python{r.version[0]}{r.version[1]}.dll must be found on PATH:")
        for line in shell_lines(r):
            out.append(f"  {line}")
    return out


def format_report(r: Report) -> str:
    out = ["mwip-fmi doctor: what an FMI host (C/C++ program, OMSimulator/OMEdit, Simulink, ...) does with "
           "these FMUs here", ""]
    legacy = [f for f in r.fmus if not f.native and not f.standalone]
    if r.fmus:
        root = os.path.commonpath([f.path.parent for f in r.fmus])
        out.append(f"FMUs in {root}, and their binaries:")
        width = max(len(_short(r, f)) for f in r.fmus)
        for f in r.fmus:
            out.append(f"  {_short(r, f):<{width}}  {f.binaries or f.binary or '?'}")
    else:
        out.append("FMUs: none built yet (run `mwip-fmi build`); imports taken from the sources they bundle")
    out.append("")
    alone = [f for f in r.fmus if f.standalone]
    if alone:
        out += [f"Standalone FMUs ({', '.join(_short(r, f) for f in alone)}): C generated from the core; "
                "they need nothing on the host (libc and libm only: no Python, no environment variables).", ""]
    if r.native_python is not None:
        out += _native_lines(r) + [""]
    if legacy or not r.fmus:
        out.append("FMUs with pythonfmu's own binary" + (f" ({_names(r, False)})" if legacy else ""))
        out += ["  They use the CPython C API of the libpython loaded in the host and run the Python sources",
                "  bundled in the FMU, so a host without Python must be given that library and paths.", ""]
        out += _legacy_lines(r)
    win_native = [f for f in r.fmus if f"win64 {runtime.MARKER.decode()}" in f.binaries]
    if sys.platform != "win32" and win_native:
        out.append("")
        out.append(f"Windows hosts ({_short(r, win_native[0])}{' and the others' if len(win_native) > 1 else ''}: "
                   "the win64 binary is the native runtime, built with mingw-w64, run under wine only): it "
                   "finds a 64-bit CPython >= 3.10 with numpy itself: "
                   f"{runtime.ENV_PYTHON}, else the py launcher, python.exe on PATH, the registry (PEP 514); "
                   "nothing to put on PATH.")
    win_legacy = [f for f in legacy if "win64" in f.binaries]
    if sys.platform != "win32" and win_legacy:
        out.append("")
        out.append("Windows hosts of pythonfmu's win64 binaries (a build without mingw-w64): put the folder "
                   "with python3.dll and "
                   f"python3X.dll of a Python {r.version[0]}.{r.version[1]} that has numpy on PATH (for a "
                   "python.org install: its installation folder) and, for a virtual environment, its "
                   "Lib\\site-packages on PYTHONPATH. Simulink: run the FMU out of process (a re-run in process can crash).")
    out.append("")
    if r.ok:
        out.append("Everything the FMUs need was found on this machine.")
    else:
        out.append("Missing:")
        out += [f"  - {p}" for p in r.problems]
    return "\n".join(out)


def doctor(shell: bool = False, fmus: list[Path] | None = None, file: IO[str] | None = None) -> int:
    """Print the diagnosis (or only the export lines); 0 when nothing is missing."""
    file = file or sys.stdout
    report = diagnose(fmus)
    if shell:
        if report.ok:
            lines = shell_lines(report) or [f"# nothing to set: the FMUs' native runtime finds Python itself "
                                            f"({runtime.ENV_PYTHON} overrides its choice)"]
            print("\n".join(lines), file=file)
        else:
            for p in report.problems:
                print(f"mwip-fmi doctor: {p}", file=sys.stderr)
        return 0 if report.ok else 1
    print(format_report(report), file=file)
    return 0 if report.ok else 1


def _run(args: argparse.Namespace) -> int:
    for path in args.fmu or ():
        if not path.is_file():  # before the advice: a typo should not scroll away under it
            print(f"mwip-fmi doctor: error: {path}: no such FMU file", file=sys.stderr)
            return exits.BAD_INPUT
    return doctor(shell=args.shell, fmus=args.fmu or None)


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``doctor`` subcommand to ``mwip-fmi``'s subparsers."""
    p = subparsers.add_parser("doctor", help="say which Python the FMUs run in a C/C++/OpenModelica/Simulink host",
                              description="Say which Python the FMUs' native runtime will use in a non-Python "
                                          "FMI host (C/C++ program, OMSimulator, OMEdit, Simulink) on this "
                                          "machine, whether it has the modules the FMUs import, and what FMUs "
                                          "with pythonfmu's own binary need.")
    p.add_argument("--shell", action="store_true",
                   help='print only the export lines (for FMUs with pythonfmu\'s binary), for '
                        'eval "$(mwip-fmi doctor --shell)"')
    p.add_argument("--fmu", action="append", type=Path, metavar="PATH",
                   help="inspect this FMU (repeatable; default: the FMUs in build/fmus)")
    p.set_defaults(func=_run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mwip-fmi")
    register_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["doctor", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
