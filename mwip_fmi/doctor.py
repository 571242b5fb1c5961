"""``mwip-fmi doctor``: what a non-Python FMI host needs on this machine to run the FMUs.

The FMUs are made with pythonfmu: their shared library is a thin C++ wrapper that
starts (or joins) a CPython interpreter *inside the host process* and runs the Python
sources bundled in the FMU's ``resources/``.  In fmpy the interpreter is already there.
A C/C++ host (OMSimulator, OMEdit, Simulink, a C program) has none, and the Linux
wrapper is not linked against libpython, so the host must be given

* the shared Python library (``LD_PRELOAD=libpython3.X.so.1.0`` on Linux;
  ``python3.dll`` and ``python3X.dll`` on ``PATH`` on Windows),
* where that interpreter's standard library is (``PYTHONHOME``), and
* where the packages the FMUs import (numpy, scipy) are (``PYTHONPATH``).

:func:`diagnose` works all of this out from the FMUs themselves (their imports and
binaries) and from the running interpreter; :func:`doctor` prints it, ``--shell``
prints only the ``export`` lines for ``eval "$(mwip-fmi doctor --shell)"``.
"""
from __future__ import annotations

import argparse
import ast
import ctypes
import importlib
import importlib.metadata
import os
import platform
import re
import shlex
import sys
import sysconfig
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

__all__ = ["Report", "diagnose", "doctor", "find_libpython", "register_cli", "main"]


@dataclass
class FmuFacts:
    path: Path
    generation_tool: str
    platforms: list[str]
    imports: list[str]  # top-level modules imported by the bundled sources, neither stdlib nor bundled
    binary_needs: dict[str, str]  # "GLIBC"/"GLIBCXX" -> highest symbol version the binary needs


@dataclass
class Package:
    name: str
    version: str | None = None
    location: str | None = None  # the sys.path entry it is imported from
    error: str | None = None


@dataclass
class LibPython:
    path: Path | None
    home: str | None  # PYTHONHOME for this library's standard library
    note: str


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
    env: dict[str, str] = field(default_factory=dict)  # the settings a host needs
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


# -- what the FMUs need ------------------------------------------------------------------

def default_fmus() -> list[Path]:
    """The FMUs ``mwip-fmi build`` makes, when they exist."""
    from .build import fmu_path, slaves

    return [p for p in (fmu_path(k) for k in slaves()) if p.exists()]


def _top_imports(source: str, module_level: bool = False) -> set[str]:
    """Top-level package names imported by ``source``; with ``module_level`` only the imports
    run when the module is imported (not those inside functions, which are optional)."""
    names: set[str] = set()
    tree = ast.parse(source)
    nodes = [n for top in tree.body if not isinstance(top, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
             for n in ast.walk(top)] if module_level else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _external(names: set[str], bundled: set[str]) -> list[str]:
    return sorted(n for n in names if n not in sys.stdlib_module_names and n not in bundled)


_VERSION_RE = re.compile(rb"(GLIBCXX|GLIBC)_(\d+(?:\.\d+)+)")


def _vkey(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in v.split("."))


def _symbol_versions(data: bytes) -> dict[str, list[str]]:
    """Symbol versions named in an ELF file (its version needs, or what a library provides)."""
    found: dict[str, set[str]] = {}
    for m in _VERSION_RE.finditer(data):
        found.setdefault(m.group(1).decode(), set()).add(m.group(2).decode())
    return {k: sorted(v, key=_vkey) for k, v in found.items()}


def inspect_fmu(path: Path) -> FmuFacts:
    """Imports and binaries of one FMU archive, read from the archive itself."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        root = ET.fromstring(z.read("modelDescription.xml"))
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                            and not n.endswith("/")})
        imports = archive_imports(z)
        needs: dict[str, str] = {}
        so = [n for n in names if n.startswith("binaries/linux64/") and n.endswith(".so")]
        if so:
            for lib, versions in _symbol_versions(z.read(so[0])).items():
                needs[lib] = versions[-1]
    return FmuFacts(path, root.get("generationTool", "?"), platforms, imports, needs)


def archive_imports(z: zipfile.ZipFile, module_level: bool = False) -> list[str]:
    """Modules the Python sources in an FMU's resources/ import that it does not bundle itself
    (neither standard library nor its own top-level modules and packages); ``module_level``:
    only those imported when the modules load (what the FMU cannot start without)."""
    names = z.namelist()
    bundled = {n.split("/")[1].removesuffix(".py") for n in names
               if n.startswith("resources/") and (n.count("/") >= 2 or n.endswith(".py"))}
    imports: set[str] = set()
    for n in names:
        if n.startswith("resources/") and n.endswith(".py"):
            imports |= _top_imports(z.read(n).decode("utf-8"), module_level)
    return _external(imports, bundled)


def source_imports() -> list[str]:
    """Imports of the sources the build bundles (when no built FMU is at hand)."""
    from .build import FMU_SRC, PACKAGE, core_files

    names: set[str] = set()
    files = [PACKAGE / rel for rel in core_files()] + sorted(FMU_SRC.glob("*.py"))
    for f in files:
        names |= _top_imports(f.read_text(encoding="utf-8"))
    bundled = {"pythonfmu", "mwip_fmi"} | {f.stem for f in FMU_SRC.glob("*.py")}
    return _external(names, bundled)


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


# -- the shared Python library -----------------------------------------------------------

def _stdlib_home(libfile: Path, ver: str) -> str | None:
    """The prefix above ``libfile`` that holds ``lib/pythonX.Y/os.py`` (its standard library)."""
    for parent in libfile.resolve().parents:
        if (parent / "lib" / f"python{ver}" / "os.py").exists():
            return str(parent)
    return None


def find_libpython(config: dict[str, Any] | None = None, system_dirs: list[str] | None = None) -> LibPython:
    """This interpreter's shared libpython or, for a static build, a system one of the same X.Y.

    ``config`` (sysconfig variables) and ``system_dirs`` are parameters so that the
    static-interpreter case can be tested on a machine whose Python is shared.
    """
    cfg = config if config is not None else sysconfig.get_config_vars()
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    home = sys.base_prefix if sys.base_exec_prefix == sys.base_prefix else \
        f"{sys.base_prefix}{os.pathsep}{sys.base_exec_prefix}"
    if sys.platform == "win32":
        dll = Path(sys.base_prefix) / f"python{sys.version_info.major}{sys.version_info.minor}.dll"
        return LibPython(dll if dll.exists() else None, None,
                         "this interpreter's DLL" if dll.exists() else f"{dll.name} not found in {sys.base_prefix}")
    if cfg.get("Py_ENABLE_SHARED"):
        names = [cfg.get("INSTSONAME"), cfg.get("LDLIBRARY")]
        dirs = [cfg.get("LIBDIR"), os.path.join(cfg.get("LIBDIR") or "", cfg.get("MULTIARCH") or ""),
                cfg.get("LIBPL")]
        for d in filter(None, dirs):
            for n in filter(None, names):
                p = Path(d) / n
                if p.exists() and p.suffix != ".a":
                    return LibPython(p, home, "the shared library of this interpreter")
    # A static interpreter (e.g. some python.org or conda-free builds): a packaged
    # libpython of the same minor version has the same ABI, so this environment's
    # numpy/scipy work with it; its standard library is its own (another PYTHONHOME).
    multiarch = cfg.get("MULTIARCH") or f"{platform.machine()}-linux-gnu"
    dirs = system_dirs if system_dirs is not None else [f"/usr/lib/{multiarch}", "/usr/lib64", "/usr/lib",
                                                        "/usr/local/lib"]
    for d in dirs:
        for n in (f"libpython{ver}.so.1.0", f"libpython{ver}.so"):
            p = Path(d) / n
            if p.exists():
                return LibPython(p, _stdlib_home(p, ver),
                                 f"this interpreter is statically linked (Py_ENABLE_SHARED=0); using the system's "
                                 f"libpython{ver} instead, with its own standard library")
    hint = (f"this interpreter ({sys.executable}) has no shared library (Py_ENABLE_SHARED=0) and no "
            f"libpython{ver}.so was found. Install one: on Debian/Ubuntu `apt-get install libpython{ver}` "
            f"(if the release packages Python {ver}: `apt-cache policy libpython{ver}`), or rebuild this "
            f"Python with --enable-shared (pyenv: `env PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install -f "
            f"{platform.python_version()}`)")
    return LibPython(None, None, hint)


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
            if lib not in needs or _vkey(v) > _vkey(needs[lib]):
                needs[lib] = v
    findings, problems = [], []
    libs = {"GLIBC": "libc.so.6", "GLIBCXX": "libstdc++.so.6"}
    for lib in ("GLIBC", "GLIBCXX"):
        if lib not in needs:
            continue
        want = needs[lib]
        path = _loaded_path(libs[lib])
        have = _symbol_versions(path.read_bytes()).get(lib, []) if path else []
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
    paths = default_fmus() if fmus is None else [Path(p) for p in fmus]
    problems: list[str] = []
    facts = []
    for p in paths:
        try:
            facts.append(inspect_fmu(p))
        except (OSError, KeyError, zipfile.BadZipFile, SyntaxError) as e:
            problems.append(f"cannot inspect {p}: {e}")
    if facts:
        imports = sorted({n for f in facts for n in f.imports})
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
    if platform.python_implementation() != "CPython":
        problems.append("pythonfmu's wrapper embeds CPython; run doctor with the CPython that has numpy and scipy")
    for pkg in report.packages:
        if pkg.error:
            problems.append(f"the FMUs import {pkg.name}, which this Python cannot import ({pkg.error}); "
                            f"install it: {sys.executable} -m pip install {pkg.name}")
    plat = {"linux": "linux64", "win32": "win64", "darwin": "darwin64"}.get(sys.platform, sys.platform)
    for f in facts:
        if plat not in f.platforms:
            problems.append(f"{f.path.name} has no {plat} binary (it has {', '.join(f.platforms) or 'none'}): "
                            f"{f.generation_tool} does not ship one, so no host on this platform can load it")
    if report.libpython.path is None:
        problems.append(report.libpython.note)
    if sys.platform.startswith("linux"):
        report.runtime, runtime_problems = check_runtime(facts)
        problems += runtime_problems
    report.env = host_environment(report)
    return report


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

def format_report(r: Report) -> str:
    out = ["mwip-fmi doctor: what an FMI host (C/C++ program, OMSimulator/OMEdit, Simulink, ...) needs "
           "to run these FMUs", ""]
    if r.fmus:
        tools = sorted({f.generation_tool for f in r.fmus})
        plats = sorted({p for f in r.fmus for p in f.platforms})
        out.append(f"FMUs: {', '.join(f.path.name for f in r.fmus)} ({', '.join(tools)}; binaries: "
                   f"{', '.join(plats)}) in {r.fmus[0].path.parent}")
    else:
        out.append("FMUs: none built yet (run `mwip-fmi build`); imports taken from the sources they bundle")
    out += ["  They run Python inside the host process: the pythonfmu wrapper uses the CPython C API of the",
            "  libpython loaded in the host and runs the Python sources bundled in the FMU.", ""]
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
    if sys.platform != "win32":
        out.append("")
        out.append("Windows hosts: put the folder with python3.dll and python3X.dll of a Python "
                   f"{r.version[0]}.{r.version[1]} that has numpy and scipy on PATH (for a python.org install: "
                   "its installation folder) and, for a virtual environment, its Lib\\site-packages on "
                   "PYTHONPATH. Simulink: run the FMU out of process (pythonfmu issue #222).")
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
            print("\n".join(shell_lines(report)), file=file)
        else:
            for p in report.problems:
                print(f"mwip-fmi doctor: {p}", file=sys.stderr)
        return 0 if report.ok else 1
    print(format_report(report), file=file)
    return 0 if report.ok else 1


def _run(args: argparse.Namespace) -> int:
    return doctor(shell=args.shell, fmus=args.fmu or None)


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``doctor`` subcommand to ``mwip-fmi``'s subparsers."""
    p = subparsers.add_parser("doctor", help="say what a C/C++/OpenModelica/Simulink host needs to run the FMUs",
                              description="Say what a non-Python FMI host (C/C++ program, OMSimulator, "
                                          "OMEdit, Simulink) needs on this machine to run the FMUs.")
    p.add_argument("--shell", action="store_true",
                   help='print only the export lines, for eval "$(mwip-fmi doctor --shell)"')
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
