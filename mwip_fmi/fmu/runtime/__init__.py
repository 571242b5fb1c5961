"""The FMUs' native runtime: C sources here, compiled by ``mwip-fmi build`` for linux64 with the
system C compiler and for win64 with mingw-w64.

The portable part (``pyrt_find.c``: which Pythons to try; ``pyrt_start.c``: load and, only if
nobody has, start one; ``pyrt.c``: drive a slave object; ``pyrt_fmi.c``: what both FMI layers
do alike) sits over a platform part behind ``pyrt_os.h`` (``pyrt_posix.c``: dlopen and
posix_spawn; ``pyrt_win.c``: LoadLibraryEx, CreateProcess and the PEP 514 registry keys).
``fmi2.c`` (FMI 2.0) and ``fmi3.c`` (FMI 3.0, with stubs for the functions these FMUs do not
provide, generated from the standard's header) are the FMI functions.  They replace pythonfmu's
(pythonfmu3's) prebuilt libraries in every folder of :data:`BINARY_DIRS` this machine can build
for.  ``boot.py`` (run inside the FMU's interpreter) and ``pyinfo.py`` (describe a Python) are
compiled into the binary as text.

Each linux64 build is checked to need no glibc newer than 2.17 (:mod:`.elf_versions`; the
symbol versions are chosen by ``glibc_floor.h``), each win64 one to import only DLLs every
Windows has and to export only the FMI functions (:mod:`.pe_info`).  Without a compiler for a
platform the build keeps pythonfmu's binary there and says so.

``resources/mwip_python.txt`` names the FMU, the modules it imports and its GUID; only with
``record_python`` (``mwip-fmi build --record-python``, for FMUs used on the building machine)
does it also describe the building Python, a path no other machine has.  Without a record the
runtime asks ``MWIP_FMI_PYTHON``, else ``python3`` on PATH (Windows: the py launcher,
``python.exe`` on PATH, the registry).
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ...cosim.binaries import (BINARY_DIRS, CROSS_PLATFORMS, KIND_FILE, MARKER, NOT_RUN,  # noqa: F401
                               PLATFORM_DIRS, PLATFORMS, SUFFIX, binary_kind, binary_kinds, is_native)
from . import elf_versions, macho_info, pe_info

HERE = Path(__file__).resolve().parent
COMMON = ("pyrt.c", "pyrt_find.c", "pyrt_start.c", "pyrt_fmi.c")
LAYER = {"2.0": "fmi2.c", "3.0": "fmi3.c"}
OS_SOURCE = {"linux64": ("pyrt_posix.c", "pyrt_guard.c"), "win64": ("pyrt_win.c",)}
"""The platform part: pyrt_guard.c (checks of another program and of the environment before Python
starts) is POSIX only."""
SOURCES = ("pyrt.h", "pyrt_internal.h", "pyrt_os.h", "pyrt_guard.h", "glibc_floor.h", *COMMON,
           *(f for files in OS_SOURCE.values() for f in files), *LAYER.values(), "boot.py", "pyinfo.py")
TOKEN_ATTRIBUTES = {"2.0": rb'\sguid="([^"]*)"', "3.0": rb'\sinstantiationToken="([^"]*)"'}
ENV_PYTHON = "MWIP_FMI_PYTHON"
PYTHON_FLOOR = (3, 10)
"""The oldest Python the FMUs run in: pyproject's requires-python; the runtime refuses an older one."""
RECORD = "mwip_python.txt"
GLIBC_FLOOR = (2, 17)
"""manylinux2014 (CentOS 7): the oldest glibc the linux64 binaries load on."""


def runtime_id() -> str:
    """Hash of the runtime's sources (part of the marker in every binary built from them)."""
    h = hashlib.sha256(repr(PYTHON_FLOOR).encode())  # compiled into the binary too
    for name in SOURCES:
        h.update(name.encode())
        h.update((HERE / name).read_bytes())
    return h.hexdigest()[:12]


ZIG_TARGETS = {"darwin64": "x86_64-macos.10.13", "aarch64-darwin": "aarch64-macos.11.0"}
"""zig cc's target for each macOS platform (the oldest macOS each CPU's dylibs load on)."""


def zig() -> str | None:
    """The zig executable of the ``ziglang`` package (``pip install mwip-fmi[cross]``), else zig on PATH."""
    try:
        import ziglang
    except ImportError:
        return shutil.which("zig")
    exe = Path(ziglang.__file__).parent / ("zig.exe" if os.name == "nt" else "zig")
    return str(exe) if exe.is_file() else shutil.which("zig")


def compiler(platform: str = "linux64") -> str | None:
    """The C compiler for ``platform``: linux64 ``$CC``, else cc, gcc or clang on PATH (on a
    Linux x86-64 machine); win64 ``$MINGW_CC``, else x86_64-w64-mingw32-gcc(-win32); aarch64-linux
    ``$AARCH64_CC``, else aarch64-linux-gnu-gcc (Debian's gcc-aarch64-linux-gnu); darwin64 and
    aarch64-darwin: zig (its ``zig cc`` cross-compiles for macOS without an SDK)."""
    import platform as _platform
    import sys

    if platform in ZIG_TARGETS:
        return zig()
    if platform == "aarch64-linux":
        names: tuple[str | None, ...] = (os.environ.get("AARCH64_CC"), "aarch64-linux-gnu-gcc")
    elif platform == "linux64":
        if not (sys.platform.startswith("linux") and _platform.machine() in ("x86_64", "AMD64")):
            return None
        names = (os.environ.get("CC"), "cc", "gcc", "clang")
    else:
        # the win32-threads variant first: the posix one may pull in libwinpthread-1.dll
        names = (os.environ.get("MINGW_CC"), "x86_64-w64-mingw32-gcc-win32", "x86_64-w64-mingw32-gcc")
    for name in names:
        if name and shutil.which(name):
            return shutil.which(name)
    return None


NO_COMPILER = {"linux64": "no C compiler (cc, gcc or clang on Linux x86-64; or set CC)",
               "win64": "no mingw-w64 cross compiler (apt-get install gcc-mingw-w64-x86-64-win32; or set MINGW_CC)",
               "aarch64-linux": "no aarch64 cross compiler (apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross; "
                                "or set AARCH64_CC)",
               "darwin64": "no zig (pip install 'mwip-fmi[cross]', the ziglang package)",
               "aarch64-darwin": "no zig (pip install 'mwip-fmi[cross]', the ziglang package)"}
"""What the build says when :func:`compiler` finds none for a platform."""


def compiler_version(cc: str) -> str:
    """'gcc 12.2.0', 'x86_64-w64-mingw32-gcc-win32 12-win32': the compiler's name and version."""
    if Path(cc).stem == "zig":
        return f"zig cc {subprocess.run([cc, 'version'], capture_output=True, text=True).stdout.strip()}"
    version = subprocess.run([cc, "-dumpfullversion", "-dumpversion"], capture_output=True, text=True).stdout.split()
    return f"{Path(cc).name} {version[0] if version else ''}".strip()


def fmi_include() -> Path:
    """The FMI headers (fmpy ships the standard's headers for FMI 1, 2 and 3)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _c_bytes(name: str, data: bytes) -> str:
    body = ",".join(str(b) for b in data)
    # unused: each part of the runtime includes the header for the one text it needs
    return f"__attribute__((unused)) static const char {name}[] = {{{body},0}};\n"


@dataclass
class Binary:
    path: Path | None  # the compiled library, or None when it could not be built
    note: str          # "gcc 12.2.0, needs GLIBC_2.17" or why there is none


def fmi3_stubs(impl: "Path | tuple[Path, ...]" = HERE / "fmi3.c", unsupported: str = "mwip_fmi3_unsupported") -> str:
    """C definitions of every FMI 3.0 function ``impl`` (a C file, or several) does not implement:
    each calls ``unsupported`` (which logs that it is not supported and returns fmi3Error; hosts
    such as fmusim look every function up)."""
    types = (fmi_include() / "fmi3FunctionTypes.h").read_text()
    text = "\n".join(f.read_text() for f in (impl if isinstance(impl, tuple) else (impl,)))
    done = set(re.findall(r"^\S.*?\b(fmi3\w+)\s*\(", text, re.M))
    out = ['#include "fmi3Functions.h"', f"fmi3Status {unsupported}(fmi3Instance c, const char *what);",
           '#pragma GCC diagnostic ignored "-Wunused-parameter"']
    for name, params in re.findall(r"typedef\s+fmi3Status\s+(fmi3\w+)TYPE\s*\((.*?)\);", types, re.S):
        if name in done:
            continue
        first = params.split(",")[0].split()[-1]
        out.append(f'fmi3Status {name}({" ".join(params.split())})\n{{\n    return {unsupported}({first}, '
                   f'"{name}");\n}}')
    return "\n\n".join(out) + "\n"


COMPILE_CACHE_ENV = "MWIP_FMI_COMPILE_CACHE"
"""A folder where builds keep each binary they compile, by what it is compiled from, and copy it from
there when the same binary is asked for again (the test suite sets it for its run, so that its
builds into several folders, side by side, compile each binary once: a build that asks for a
binary another is compiling waits for it).  Unset: every build compiles."""


def compile_cached(cmd: list[str], out: Path, inputs: Iterable[Path], folders: Iterable[Path] = ()
                   ) -> subprocess.CompletedProcess:
    """Run the compile command ``cmd``, which writes ``out``; with ``$MWIP_FMI_COMPILE_CACHE`` set,
    copy ``out`` from there instead when the same command, the same compiler executable and the
    same bytes of ``inputs`` made it before.  ``folders``: where the command's files are, which
    the binary does not name (a temporary folder, the package's own sources): left out of the
    command, so that a build from an installed wheel finds what the checkout's build compiled."""
    cache = os.environ.get(COMPILE_CACHE_ENV)
    if not cache:
        return subprocess.run(cmd, capture_output=True, text=True)
    line = "\0".join(cmd)
    for folder in folders:
        line = line.replace(str(folder), "<folder>")
    cc = Path(cmd[0]).resolve().stat()
    h = hashlib.sha256(f"{line}\0{cc.st_size} {cc.st_mtime_ns}".encode())
    for path in sorted({Path(p) for p in inputs}):
        h.update(f"\0{path.name}\0".encode() + path.read_bytes())
    kept = Path(cache) / h.hexdigest()
    from ...cosim.files import folder_lock

    # one compile of a binary at a time: a second build asking for it waits, then copies it
    with folder_lock(kept.parent, f"{kept.name}.lock"):
        if kept.is_file():
            shutil.copyfile(kept, out)
            return subprocess.CompletedProcess(cmd, 0, "", "")
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode == 0 and out.is_file():
            part = kept.with_name(f"{kept.name}.{os.getpid()}.{id(r)}.part")
            shutil.copyfile(out, part)
            os.replace(part, kept)  # whole files only, also for a reader without the lock
    return r


def _command(cc: str, dest: Path, sources: list[str], out: Path, platform: str) -> list[str]:
    """The compile-and-link command for one platform."""
    # -ffile-prefix-map: no build-machine path (assert's __FILE__, debug info) in the binary
    common = ["-shared", "-O2", "-std=gnu99", "-Wall", "-Wextra", f"-I{dest}", f"-I{HERE}", f"-I{fmi_include()}",
              f"-ffile-prefix-map={HERE}=runtime", f"-ffile-prefix-map={dest}=build"]
    if platform == "linux64":
        # hidden visibility + -Bsymbolic: only the fmi2* (fmi3*) functions are exported, and calls
        # inside the library never bind to another FMU's copy of the same names; --no-undefined
        # proves the library needs no libpython at link time.  glibc 2.17 floor: glibc_floor.h
        # (force-included) binds dlopen & co. to GLIBC_2.2.5 and stat to __xstat; libdl.so.2 and
        # libpthread.so.0 are NEEDED by name (-l:, a glibc >= 2.34 has no libdl.so to link with)
        # so that an old glibc, where dlopen lives in libdl, finds them; -z nopack-relative-relocs
        # is not passed: binutils 2.40 does not pack by default (elf_versions checks it anyway).
        return [cc, *common, "-fPIC", "-fvisibility=hidden", "-include", str(HERE / "glibc_floor.h"), *sources,
                "-o", str(out), "-Wl,-Bsymbolic", "-Wl,--no-undefined",
                "-Wl,--no-as-needed", "-l:libdl.so.2", "-l:libpthread.so.0", "-Wl,--as-needed"]
    # win64: FMI2_Export / FMI3_Export are __declspec(dllexport), so only those are exported;
    # -static-libgcc: no libgcc_s_seh-1.dll; __USE_MINGW_ANSI_STDIO: C99 printf (%zu) from the
    # static libmingwex, not msvcrt's; --no-insert-timestamp and the default image base (not one
    # hashed from the output's path; DYNAMIC_BASE relocates it): the same sources give the same
    # bytes in any folder; -s: no symbol table (the marker string stays).  Imports: KERNEL32,
    # ADVAPI32, msvcrt.
    return [cc, *common, "-D__USE_MINGW_ANSI_STDIO=1", "-D_WIN32_WINNT=0x0601", *sources, "-o", str(out),
            "-static-libgcc", "-s", "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base", "-ladvapi32"]


def check(out: Path, platform: str, fmi: str) -> str | None:
    """Why a built library is not fit to ship, or None."""
    prefix = "fmi2" if fmi == "2.0" else "fmi3"
    if platform in ("linux64", "aarch64-linux"):
        machine = elf_versions.machine(out)
        if machine != ELF_MACHINES[platform]:
            return f"is an ELF file for {machine}, not {ELF_MACHINES[platform]}"
        bad = elf_versions.too_new(out, GLIBC_FLOOR)
        if bad:
            return f"needs a glibc newer than 2.17: {bad}"
        extra = [e for e in elf_versions.exports(out) if not e.startswith(prefix)]
        return f"exports more than the {prefix} functions: {extra}" if extra else None
    if platform in ZIG_TARGETS:
        return macho_info.problem(out, ZIG_TARGETS[platform].split("-")[0].replace("aarch64", "arm64"), prefix)
    foreign = pe_info.foreign_imports(out)
    extra = [e for e in pe_info.exports(out) if not e.startswith(prefix)]
    if foreign:
        return f"imports DLLs Windows does not have: {foreign}"
    return f"exports more than the {prefix} functions: {extra}" if extra else None


ELF_MACHINES = {"linux64": "x86_64", "aarch64-linux": "aarch64"}


def describe_binary(path: Path, platform: str) -> str:
    """What a built library needs: 'needs GLIBC_2.17' or 'imports KERNEL32.dll, ...'."""
    if platform in ("linux64", "aarch64-linux"):
        return f"needs GLIBC_{'.'.join(map(str, elf_versions.glibc_needs(path)))}"
    if platform in ZIG_TARGETS:
        return f"links {', '.join(Path(d).name for d in macho_info.read(path).dylibs)} (built, not run)"
    return f"imports {', '.join(pe_info.imports(path))}"


def build(dest: Path, fmi: str = "2.0", platform: str = "linux64") -> Binary:
    """Compile the runtime of FMI ``fmi`` for ``platform`` into ``dest/libmwipfmi{2,3}.so`` or
    ``dest/mwipfmi{2,3}.dll`` and check it (:func:`check`); a Binary without a path says why not."""
    cc = compiler(platform)
    if cc is None:
        return Binary(None, NO_COMPILER[platform])
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "pyrt_sources.h").write_text(_c_bytes("MWIP_BOOT_PY", (HERE / "boot.py").read_bytes())
                                         + _c_bytes("MWIP_PYINFO_PY", (HERE / "pyinfo.py").read_bytes())
                                         + f'#define MWIP_RUNTIME_ID "{MARKER.decode()}{runtime_id()}"\n'
                                         + "#define MWIP_PYTHON_MAJOR %d\n#define MWIP_PYTHON_MINOR %d\n" % PYTHON_FLOOR)
    v = fmi[0]
    out = dest / (f"libmwipfmi{v}.so" if platform == "linux64" else f"mwipfmi{v}.dll")
    sources = [str(HERE / s) for s in (*COMMON, *OS_SOURCE[platform], LAYER[fmi])]
    if fmi == "3.0":
        (dest / "fmi3_stubs.c").write_text(fmi3_stubs())
        sources.append(str(dest / "fmi3_stubs.c"))
    inputs = [HERE / n for n in SOURCES] + [*dest.iterdir()] + [*fmi_include().glob("*.h")]
    r = compile_cached(_command(cc, dest, sources, out, platform), out, (p for p in inputs if p.is_file()),
                       [dest, HERE])  # -ffile-prefix-map: neither in the binary
    if r.returncode != 0:
        return Binary(None, f"{Path(cc).name} failed: {r.stderr.strip()[-2000:]}")
    problem = check(out, platform, fmi)
    if problem:
        return Binary(None, f"{out.name} {problem}")
    return Binary(out, f"{compiler_version(cc)}, {describe_binary(out, platform)}")


def record(fmu: str, requires: list[str], record_python: bool = False) -> str:
    """``resources/mwip_python.txt``: what the FMU imports and, with ``record_python``, the building
    Python (pyinfo: absolute paths of this machine, so only for FMUs used where they were built)."""
    from .pyinfo import describe

    lines = [f"# what the native runtime reads; the Python: {ENV_PYTHON}, else python3 on PATH "
             "(Windows: py launcher, python.exe on PATH, registry)" if not record_python else
             f"# the Python this FMU runs when the host has none; {ENV_PYTHON}=/path/to/python overrides it",
             f"fmu={fmu}", f"requires={','.join(requires)}"]
    if record_python:
        lines += [f"{k}={v}" for k, v in describe()]
    return "\n".join(lines) + "\n"


def install(fmu_path: Path, binaries: Path | dict[str, Path], model_identifier: str, record_text: str,
            fmi: str = "2.0") -> None:
    """Put each of ``binaries`` ({platform: library}; a bare path is the linux64 one) in place of
    pythonfmu's (pythonfmu3's) library for that platform and add the record (rewrites the zip)."""
    libs = binaries if isinstance(binaries, dict) else {"linux64": binaries}
    folders = {platform: PLATFORM_DIRS[(fmi, platform)] for platform in libs}
    tmp = fmu_path.with_suffix(".tmp")
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        # the runtime checks the GUID (FMI 3.0: instantiation token) the host passes against
        # this one (fmi2.c / fmi3.c, check_guid / check_token)
        guid = re.search(TOKEN_ATTRIBUTES[fmi], src.read("modelDescription.xml"))
        record_text += f"guid={guid.group(1).decode()}\n" if guid else ""
        for item in src.infolist():
            name = item.filename
            replaced = any(name.startswith(folders[p]) and name.endswith(SUFFIX[p]) for p in libs)
            if replaced or name == f"resources/{RECORD}":
                continue
            dst.writestr(item, src.read(name))
        for platform, lib in libs.items():
            dst.write(lib, f"{folders[platform]}{model_identifier}{SUFFIX[platform]}")
        dst.writestr(f"resources/{RECORD}", record_text)
    os.replace(tmp, fmu_path)
