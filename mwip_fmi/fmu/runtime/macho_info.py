"""What a Mach-O shared library (a macOS ``.dylib``) is, exports and links: read from its load
commands and symbol table, pure Python (``struct`` only), as :mod:`.pe_info` does for a DLL.

The standalone FMUs' macOS binaries are cross-compiled here (``zig cc``) and cannot be run here:
this is how the build checks them (an x86_64 or arm64 dylib, exporting only the FMI functions,
linking only libSystem).

    $ python -m mwip_fmi.fmu.runtime.macho_info LIB...   # CPU, dylibs, exports
"""
from __future__ import annotations

import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

MH_MAGIC_64 = 0xFEEDFACF
MH_DYLIB = 6
CPU = {0x01000007: "x86_64", 0x0100000C: "arm64"}
LC_SYMTAB = 0x2
DYLIB_COMMANDS = {0xC: "load", 0x80000018: "weak", 0x8000001F: "reexport", 0x80000023: "lazy", 0x20: "upward"}
N_STAB, N_PEXT, N_TYPE, N_EXT, N_SECT = 0xE0, 0x10, 0x0E, 0x01, 0x0E
LIBSYSTEM = "/usr/lib/libSystem.B.dylib"
"""The one library every macOS program links (libc, libm, libdyld): nothing else is needed."""
LINKER_SYMBOLS = ("_mh_dylib_header", "__dso_handle")
"""What the linker defines in every dylib (the image's own header), not the library's code."""


@dataclass
class MachO:
    cpu: str
    filetype: int
    dylibs: list[str] = field(default_factory=list)
    """the libraries it loads (LC_LOAD_DYLIB and its weak / re-export / lazy forms)"""
    exports: list[str] = field(default_factory=list)
    """external defined symbols, without Mach-O's leading underscore"""
    imports: list[str] = field(default_factory=list)
    """undefined external symbols, without the underscore"""


def read(path: str | Path) -> MachO:
    """The CPU, file type, linked libraries and symbols of a 64-bit little-endian Mach-O file."""
    data = Path(path).read_bytes()
    if len(data) < 32 or struct.unpack_from("<I", data, 0)[0] != MH_MAGIC_64:
        raise ValueError(f"{path}: not a 64-bit little-endian Mach-O file")
    _, cputype, _, filetype, ncmds, _, _, _ = struct.unpack_from("<IiiIIIII", data, 0)
    out = MachO(CPU.get(cputype & 0xFFFFFFFF, f"cpu {cputype:#x}"), filetype)
    pos = 32
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, pos)
        if size < 8 or pos + size > len(data):
            raise ValueError(f"{path}: a load command runs past the end of the file")
        if cmd in DYLIB_COMMANDS:
            off, = struct.unpack_from("<I", data, pos + 8)
            name = data[pos + off:pos + size].split(b"\0", 1)[0].decode("utf-8", "replace")
            out.dylibs.append(name)
        elif cmd == LC_SYMTAB:
            symoff, nsyms, stroff, _ = struct.unpack_from("<IIII", data, pos + 8)
            for i in range(nsyms):
                strx, ntype, _, _, _ = struct.unpack_from("<IBBHQ", data, symoff + 16 * i)
                if ntype & N_STAB or not ntype & N_EXT:
                    continue
                name = data[stroff + strx:data.index(b"\0", stroff + strx)].decode("utf-8", "replace")
                name = name[1:] if name.startswith("_") else name
                if ntype & N_TYPE == N_SECT and not ntype & N_PEXT:
                    out.exports.append(name)
                elif ntype & N_TYPE == 0:
                    out.imports.append(name)
        pos += size
    return out


def problem(path: str | Path, cpu: str, prefix: str) -> str | None:
    """Why ``path`` is not a macOS FMU library for ``cpu`` exporting only ``prefix``* functions and
    linking only libSystem, or None."""
    try:
        m = read(path)
    except ValueError as e:
        return str(e)
    if m.cpu != cpu or m.filetype != MH_DYLIB:
        return f"is a Mach-O file of {m.cpu}, type {m.filetype}, not a {cpu} dylib"
    extra = [d for d in m.dylibs if d != LIBSYSTEM]
    if extra:
        return f"links more than libSystem: {extra}"
    foreign = [e for e in m.exports if not e.startswith(prefix) and e not in LINKER_SYMBOLS]
    if foreign:
        return f"exports more than the {prefix} functions: {foreign}"
    return None if any(e.startswith(prefix) for e in m.exports) else f"exports no {prefix} functions"


def main(argv: list[str]) -> int:
    for p in argv:
        m = read(p)
        print(f"{p}: {m.cpu} (type {m.filetype}); links {m.dylibs}; {len(m.exports)} exports: "
              f"{' '.join(sorted(m.exports))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
