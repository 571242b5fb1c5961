"""Which binary an FMU carries for each platform, read from the archive: a library of pythonfmu or
pythonfmu3, or one that names itself with a marker string (``<name> native runtime <id>``), without
loading it."""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Callable

PLATFORMS = ("linux64", "win64")
"""The platforms this project builds binaries for (FMI 2.0 folder names)."""
CROSS_PLATFORMS = ("aarch64-linux", "darwin64", "aarch64-darwin")
"""The platforms only the standalone FMUs have binaries for (cross-compiled from their C)."""
NOT_RUN = ("darwin64", "aarch64-darwin")
"""Platforms whose binaries are built and checked structurally here, but not run (no Mac)."""
PLATFORM_DIRS = {("2.0", "linux64"): "binaries/linux64/", ("3.0", "linux64"): "binaries/x86_64-linux/",
                 ("2.0", "win64"): "binaries/win64/", ("3.0", "win64"): "binaries/x86_64-windows/",
                 # FMI 2.0 names only x86 platforms; for others FMI 2.0.4 (section 2.3) says: the
                 # FMI 3.0 platform tuple.  fmpy <= 0.3.32 on an ARM Linux looks in linux64 (docs)
                 ("2.0", "aarch64-linux"): "binaries/aarch64-linux/", ("3.0", "aarch64-linux"): "binaries/aarch64-linux/",
                 ("2.0", "darwin64"): "binaries/darwin64/", ("3.0", "darwin64"): "binaries/x86_64-darwin/",
                 ("2.0", "aarch64-darwin"): "binaries/aarch64-darwin/",
                 ("3.0", "aarch64-darwin"): "binaries/aarch64-darwin/"}
"""Where each FMI version keeps each platform's library."""
SUFFIX = {"linux64": ".so", "win64": ".dll", "aarch64-linux": ".so", "darwin64": ".dylib", "aarch64-darwin": ".dylib"}
BINARY_DIRS = {fmi: PLATFORM_DIRS[(fmi, "linux64")] for fmi in ("2.0", "3.0")}
"""Where each FMI version keeps the Linux x86-64 library."""
MARKER = b"mwip-fmi native runtime "
"""The marker a native runtime's library carries, followed by the hash of its sources."""
STANDALONE = b"mwip-fmi standalone C"
"""The marker of a standalone FMU's library (C generated from the core: no Python needed)."""


KIND_FILE = "binary-kind.txt"  # what binary_kind said, beside a folder that holds only the model description
KINDS_FILE = "binary-kinds.txt"  # what binary_kinds said ("<platform>: <kind>" lines), beside it


def _kind(data: bytes) -> str:
    for marker in (STANDALONE, MARKER):
        i = data.find(marker)
        if i >= 0:
            return data[i:data.find(b"\0", i)].decode()
    if b"pythonfmu" not in data:  # another tool's binary (the Reference-FMUs', a vendor's)
        return "unknown"
    # pythonfmu3's exporter carries the FMI 3.0 entry points, pythonfmu's the FMI 2.0 ones
    return "pythonfmu3 (libpythonfmu-export)" if b"fmi3InstantiateCoSimulation" in data else \
        "pythonfmu (libpythonfmu-export)"


def binary_kinds(fmu: Path | zipfile.ZipFile) -> dict[str, str]:
    """Which binary an FMU (archive or open zip) carries per platform of :data:`PLATFORMS`:
    'mwip-fmi native runtime <id>', 'pythonfmu (...)', 'pythonfmu3 (...)', 'unknown' or 'none'."""
    if not isinstance(fmu, zipfile.ZipFile):
        with zipfile.ZipFile(fmu) as z:
            return binary_kinds(z)

    def read(name: str) -> bytes:
        with fmu.open(name) as f:  # bounded: an archive's declared sizes may lie
            return f.read(16 << 20)

    return {platform: _first(fmu.namelist(), platform, read) for platform in (*PLATFORMS, *CROSS_PLATFORMS)}


def _first(names: list[str], platform: str, read: Callable[[str], bytes]) -> str:
    folders = tuple(d for (_, p), d in PLATFORM_DIRS.items() if p == platform)
    libs = [n for n in names if n.startswith(folders) and n.endswith(SUFFIX[platform])]
    return _kind(read(libs[0])) if libs else "none"


def binary_kind(fmu: Path | zipfile.ZipFile) -> str:
    """Which Linux binary an FMU (archive, open zip or extracted folder) carries: 'mwip-fmi native
    runtime <id>', 'pythonfmu', 'pythonfmu3' (an FMI 3.0 FMU's binaries/x86_64-linux), or 'none'."""
    if not isinstance(fmu, zipfile.ZipFile) and Path(fmu).is_dir():
        folder = Path(fmu)
        if (folder / KIND_FILE).is_file():  # extracted without binaries (mwip-fmi info)
            return (folder / KIND_FILE).read_text().strip()
        names = [p.relative_to(folder).as_posix() for p in folder.glob("binaries/*/*.so")]
        return _first(names, "linux64", lambda n: (folder / n).read_bytes())
    return binary_kinds(fmu)["linux64"]


def describe_binaries(fmu: Path | zipfile.ZipFile) -> str:
    """'linux64 <kind>; win64 <kind>' for an FMU (archive, open zip, or a folder that
    mwip_fmi.cosim.ssp extracted with :data:`KINDS_FILE`), then each platform of
    :data:`CROSS_PLATFORMS` it has a binary for (macOS ones marked 'built, not run')."""
    if not isinstance(fmu, zipfile.ZipFile) and Path(fmu).is_dir():
        folder = Path(fmu)
        if (folder / KINDS_FILE).is_file():
            kinds = dict(line.split(": ", 1) for line in (folder / KINDS_FILE).read_text().splitlines() if ": " in line)
        else:
            kinds = {}
            for platform in (*PLATFORMS, *CROSS_PLATFORMS):
                libs = sorted(p for d in {d for (_, pl), d in PLATFORM_DIRS.items() if pl == platform}
                              for p in folder.glob(f"{d}*{SUFFIX[platform]}"))
                kinds[platform] = _kind(libs[0].read_bytes()) if libs else "none"
    else:
        kinds = binary_kinds(fmu)
    extra = [p for p in CROSS_PLATFORMS if kinds.get(p, "none") != "none"]
    return "; ".join([*(f"{p} {kinds.get(p, 'none')}" for p in PLATFORMS),
                      *(f"{p} {kinds[p]}{' (built, not run)' if p in NOT_RUN else ''}" for p in extra)])


def is_native(kind: str) -> bool:
    return kind.startswith(MARKER.decode())


def is_standalone(kind: str) -> bool:
    """A standalone FMU's binary: it needs nothing on the host."""
    return kind.startswith(STANDALONE.decode())
