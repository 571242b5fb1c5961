"""Which glibc an ELF shared library needs: read its version-needs section (auditwheel-style).

A library built on a new glibc records, for every versioned symbol it imports, the symbol
version it was linked against (``dlopen@GLIBC_2.34``, ``stat@GLIBC_2.33``).  The dynamic
loader refuses the library on any glibc that does not define every one of those versions,
so the highest ``GLIBC_x.y`` in the ``.gnu.version_r`` section (SHT_GNU_verneed) is the
oldest glibc the library can load on.  This is exactly what auditwheel checks for the
manylinux policies (manylinux2014 = GLIBC_2.17).

Pure Python (``struct`` only), no readelf needed: ELF32/ELF64, little and big endian.

    glibc_needs("libmwipfmi2.so") -> (2, 17)
    $ python -m mwip_fmi.fmu.runtime.elf_versions --max 2.17 LIB...   # exit 1 and the symbols if newer
"""
from __future__ import annotations

import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

SHT_DYNSYM = 11
SHT_GNU_VERNEED = 0x6FFFFFFE
SHT_GNU_VERSYM = 0x6FFFFFFF

FLOOR = (2, 17)
"""manylinux2014 / CentOS 7: the oldest glibc still in wide use."""


@dataclass
class ElfVersions:
    needs: dict[str, list[str]] = field(default_factory=dict)
    """library file name (libc.so.6) -> the version names needed from it (GLIBC_2.2.5, ...)"""
    symbols: dict[str, str] = field(default_factory=dict)
    """imported symbol -> the version it is bound to (only versioned imports)"""


SPECIAL = {"GLIBC_ABI_DT_RELR": (2, 36)}
"""Version names that are not numbers: GLIBC_ABI_DT_RELR is needed by a library linked with
``-z pack-relative-relocs`` (binutils >= 2.38, the default on some distributions) and only
glibc >= 2.36 defines it."""


def _version_tuple(name: str) -> tuple[int, ...] | None:
    """'GLIBC_2.2.5' -> (2, 2, 5); None for anything else (GLIBC_PRIVATE, GCC_3.0, ...)."""
    if name in SPECIAL:
        return SPECIAL[name]
    prefix, _, number = name.partition("_")
    if prefix != "GLIBC" or not number:
        return None
    try:
        return tuple(int(p) for p in number.split("."))
    except ValueError:
        return None


def read_versions(path: str | Path) -> ElfVersions:
    """The version needs of an ELF file and the version each imported symbol is bound to."""
    data = Path(path).read_bytes()
    if data[:4] != b"\x7fELF":
        raise ValueError(f"{path}: not an ELF file")
    is64 = data[4] == 2
    end = "<" if data[5] == 1 else ">"
    if is64:
        shoff, = struct.unpack_from(end + "Q", data, 0x28)
        shentsize, shnum = struct.unpack_from(end + "HH", data, 0x3A)
        sh_fmt, sym_fmt, sym_size = end + "IIQQQQIIQQ", end + "IBBHQQ", 24
    else:
        shoff, = struct.unpack_from(end + "I", data, 0x20)
        shentsize, shnum = struct.unpack_from(end + "HH", data, 0x2E)
        sh_fmt, sym_fmt, sym_size = end + "IIIIIIIIII", end + "IIIBBH", 16
    # (name, type, flags, addr, offset, size, link, info, addralign, entsize)
    sections = [struct.unpack_from(sh_fmt, data, shoff + i * shentsize) for i in range(shnum)]

    def cstr(strtab: int, off: int) -> str:
        start = sections[strtab][4] + off
        return data[start:data.index(b"\0", start)].decode("ascii", "replace")

    out = ElfVersions()
    index_names: dict[int, str] = {}  # vna_other (the index .gnu.version uses) -> version name
    for sh in sections:
        if sh[1] != SHT_GNU_VERNEED:
            continue
        strtab, pos = sh[6], sh[4]
        for _ in range(sh[7]):  # sh_info: number of Verneed entries
            _ver, cnt, file_off, aux, nxt = struct.unpack_from(end + "HHIII", data, pos)
            names = out.needs.setdefault(cstr(strtab, file_off), [])
            apos = pos + aux
            for _ in range(cnt):
                _hash, _flags, other, name_off, anext = struct.unpack_from(end + "IHHII", data, apos)
                names.append(cstr(strtab, name_off))
                index_names[other] = names[-1]
                apos += anext
            if not nxt:
                break
            pos += nxt
    dynsym = next((s for s in sections if s[1] == SHT_DYNSYM), None)
    versym = next((s for s in sections if s[1] == SHT_GNU_VERSYM), None)
    if dynsym and versym:
        for i in range(dynsym[5] // sym_size):
            fields = struct.unpack_from(sym_fmt, data, dynsym[4] + i * sym_size)
            name_off, shndx = fields[0], (fields[3] if is64 else fields[5])
            idx, = struct.unpack_from(end + "H", data, versym[4] + 2 * i)
            idx &= 0x7FFF
            if shndx == 0 and idx in index_names:  # an import (SHN_UNDEF) bound to a needed version
                out.symbols[cstr(dynsym[6], name_off)] = index_names[idx]
    return out


MACHINES = {0x3E: "x86_64", 0xB7: "aarch64", 0x03: "i386", 0x28: "arm"}


def machine(path: str | Path) -> str:
    """The CPU an ELF file is for ('x86_64', 'aarch64'; e_machine)."""
    data = Path(path).read_bytes()[:20]
    if data[:4] != b"\x7fELF":
        raise ValueError(f"{path}: not an ELF file")
    value, = struct.unpack_from("<H" if data[5] == 1 else ">H", data, 18)
    return MACHINES.get(value, f"machine {value:#x}")


def exports(path: str | Path) -> list[str]:
    """The global (and weak) functions and objects an ELF shared library defines in .dynsym."""
    data = Path(path).read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2:
        raise ValueError(f"{path}: not an ELF64 file")
    end = "<" if data[5] == 1 else ">"
    shoff, = struct.unpack_from(end + "Q", data, 0x28)
    shentsize, shnum = struct.unpack_from(end + "HH", data, 0x3A)
    sections = [struct.unpack_from(end + "IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    out = []
    for sh in sections:
        if sh[1] != SHT_DYNSYM:
            continue
        strtab = sections[sh[6]][4]
        for i in range(1, sh[5] // 24):
            name_off, info, _, shndx, _, _ = struct.unpack_from(end + "IBBHQQ", data, sh[4] + 24 * i)
            if shndx != 0 and info >> 4 in (1, 2):  # defined, STB_GLOBAL or STB_WEAK
                out.append(data[strtab + name_off:data.index(b"\0", strtab + name_off)].decode("ascii", "replace"))
    return out


def glibc_needs(path: str | Path) -> tuple[int, ...]:
    """The newest GLIBC_x.y version the library needs, e.g. (2, 34); (0,) if it needs none."""
    versions = [_version_tuple(v) for names in read_versions(path).needs.values() for v in names]
    return max((v for v in versions if v), default=(0,))


def too_new(path: str | Path, floor: tuple[int, ...] = FLOOR) -> dict[str, str]:
    """What keeps the library from loading on glibc ``floor``: imported symbols bound to a newer
    version ({'dlopen': 'GLIBC_2.34'}), and needed versions no symbol names (GLIBC_ABI_DT_RELR,
    listed as {'(version need)': name}).  Empty: it loads on that glibc."""
    info = read_versions(path)
    bad = {sym: ver for sym, ver in info.symbols.items() if (_version_tuple(ver) or (0,)) > floor}
    for names in info.needs.values():
        for ver in names:
            if (_version_tuple(ver) or (0,)) > floor and ver not in bad.values():
                bad[f"(version need {ver})"] = ver
    return bad


def _text(v: tuple[int, ...]) -> str:
    return ".".join(map(str, v))


def main(argv: list[str]) -> int:
    """python -m mwip_fmi.fmu.runtime.elf_versions [--max 2.17] LIB...: exit 1 if any LIB needs a newer glibc."""
    floor, paths = FLOOR, list(argv)
    if paths[:1] == ["--max"]:
        floor, paths = tuple(int(p) for p in paths[1].split(".")), paths[2:]
    rc = 0
    for p in paths:
        need, bad = glibc_needs(p), too_new(p, floor)
        needs = {lib: sorted(v, key=lambda n: _version_tuple(n) or (0,)) for lib, v in read_versions(p).needs.items()}
        print(f"{p}: needs GLIBC_{_text(need)} ({'ok' if not bad else 'newer than ' + _text(floor)}); {needs}")
        for sym, ver in sorted(bad.items()):
            print(f"    {sym}@{ver}" if not sym.startswith("(") else f"    {sym}")
        rc |= bool(bad)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
