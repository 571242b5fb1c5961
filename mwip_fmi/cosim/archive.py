"""Untrusted input, read defensively: zip archives (SSP, FMU) and XML.

An archive is checked before anything is extracted: member count, total uncompressed
size, compression ratio, duplicate names, names that would land outside the target
folder, and member types other than regular files and folders.  XML is parsed with a
parser that resolves no entities, loads no DTD and never touches the network, and a
document that declares a DOCTYPE is refused (neither SSP nor FMI uses one, and entity
declarations are how XXE and "billion laughs" documents work).
"""
from __future__ import annotations

import io
import stat
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from typing import IO

from lxml import etree

from .errors import SSPError

MAX_MEMBERS = 2_000
"""Members of one archive; ours have about 20 (an FMU about 40)."""
MAX_TOTAL_BYTES = 512 * 2**20
"""Uncompressed size of one archive; ours are about 5 MB."""
MAX_RATIO = 200
"""Uncompressed / compressed size of a member above 1 MiB; text compresses about 10:1."""
MAX_XML_BYTES = 32 * 2**20
"""One XML document (SSD, SSV, modelDescription.xml); ours are below 100 kB."""
_RATIO_FLOOR = 2**20
_BAD_MEMBER = (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, zlib.error)
_CHUNK = 2**20


def xml_parser() -> etree.XMLParser:
    """No entity expansion, no DTD, no network, no huge trees (explicit, whatever lxml defaults to)."""
    return etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True, huge_tree=False,
                           dtd_validation=False)


def parse_xml(source: Path | bytes, label: str, what: str) -> etree._Element:
    """Parse an XML file or bytes safely; ``SSPError`` names ``label`` on any problem."""
    try:
        if isinstance(source, Path):
            st = source.stat()
            if not stat.S_ISREG(st.st_mode):
                raise SSPError(f"{label}: {what} is not a regular file")
            if st.st_size > MAX_XML_BYTES:
                raise SSPError(f"{label}: {what} has {st.st_size} bytes, more than the limit of "
                               f"{MAX_XML_BYTES} for an XML document")
            data = source.read_bytes()
        else:
            data = source
        tree = etree.parse(io.BytesIO(data), xml_parser(), base_url=label)
    except etree.XMLSyntaxError as e:
        if b"<!doctype" in data[:4096].lower():
            raise SSPError(f"{label}: {what} declares a DOCTYPE (its entities are not resolved: {e}); "
                           "DTDs and entities are not allowed in SSP or FMI documents") from None
        raise SSPError(f"{label}: malformed XML in {what}: {e}") from None
    except OSError as e:
        raise SSPError(f"{label}: cannot read {what}: {e}") from None
    if tree.docinfo.doctype or tree.docinfo.internalDTD is not None:
        raise SSPError(f"{label}: {what} declares a DOCTYPE ({tree.docinfo.doctype[:80]!r}); "
                       "DTDs and entities are not allowed in SSP or FMI documents")
    return tree.getroot()


def open_zip(archive: Path | IO[bytes], label: str) -> zipfile.ZipFile:
    """Open and check an archive (see the module docstring); ``SSPError`` names the member at fault."""
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise SSPError(f"{label}: not a readable zip archive: {e}") from None
    try:
        check_members(zf, label)
    except SSPError:
        zf.close()
        raise
    return zf


def check_members(zf: zipfile.ZipFile, label: str) -> None:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise SSPError(f"{label}: {len(infos)} members, more than the limit of {MAX_MEMBERS}; refusing the archive")
    total, seen = 0, set()
    for info in infos:
        name = info.filename
        norm = name.rstrip("/")
        if norm in seen:
            raise SSPError(f"{label}: member {name!r} appears twice; refusing the archive")
        seen.add(norm)
        parts = PurePosixPath(name).parts
        if PurePosixPath(name).is_absolute() or ".." in parts or "\\" in name or "\0" in name \
                or (parts and ":" in parts[0]):
            raise SSPError(f"{label}: member {name!r} would be extracted outside the "
                           "extraction folder; refusing the archive")
        kind = stat.S_IFMT(info.external_attr >> 16)
        if kind == stat.S_IFLNK:
            raise SSPError(f"{label}: member {name!r} is a symbolic link; refusing the archive")
        if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise SSPError(f"{label}: member {name!r} is not a regular file or folder "
                           f"(mode {oct(info.external_attr >> 16)}); refusing the archive")
        total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise SSPError(f"{label}: members add up to more than {MAX_TOTAL_BYTES} bytes uncompressed "
                           f"(at {name!r}); refusing the archive")
        if info.file_size > _RATIO_FLOOR and info.file_size > MAX_RATIO * max(info.compress_size, 1):
            raise SSPError(f"{label}: member {name!r} expands {info.file_size / max(info.compress_size, 1):.0f}"
                           f" times ({info.file_size} bytes), more than the limit of {MAX_RATIO}; "
                           "refusing the archive")


def read_member(zf: zipfile.ZipFile, name: str, label: str, limit: int = MAX_XML_BYTES) -> bytes:
    """The bytes of one member, at most ``limit`` (CRC checked)."""
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise SSPError(f"{label}: no member {name!r}") from None
    if info.file_size > limit:
        raise SSPError(f"{label}: member {name!r} has {info.file_size} bytes, more than the limit of {limit}")
    try:
        return zf.read(info)
    except _BAD_MEMBER as e:
        raise SSPError(f"{label}: member {name!r} cannot be read: {e}") from None


def extract(zf: zipfile.ZipFile, dest: Path, label: str, skip=lambda name: False) -> None:
    """Extract every checked member not ``skip``-ped into ``dest``, in bounded chunks, CRC checked."""
    dest = dest.resolve()
    written = 0
    for info in zf.infolist():
        if skip(info.filename):
            continue
        target = (dest / info.filename).resolve()
        if not target.is_relative_to(dest):
            raise SSPError(f"{label}: member {info.filename!r} would be extracted outside the "
                           "extraction folder; refusing the archive")
        if info.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            with zf.open(info) as src, open(target, "xb") as dst:
                while chunk := src.read(_CHUNK):
                    written += len(chunk)
                    if written > MAX_TOTAL_BYTES:
                        raise SSPError(f"{label}: extracting {info.filename!r} exceeds {MAX_TOTAL_BYTES} "
                                       "bytes; refusing the archive")
                    dst.write(chunk)
        except FileExistsError:
            raise SSPError(f"{label}: member {info.filename!r} collides with another member") from None
        except _BAD_MEMBER as e:
            raise SSPError(f"{label}: member {info.filename!r} cannot be extracted: {e}") from None


def model_description(fmu: Path, label: str):
    """fmpy's ModelDescription of an FMU file (or a folder holding modelDescription.xml), read only
    after the archive passed :func:`open_zip` and the XML passed :func:`parse_xml`."""
    from fmpy import read_model_description

    fmu = Path(fmu)
    if fmu.is_dir():
        parse_xml(fmu / "modelDescription.xml", label, "modelDescription.xml")
    else:
        with open_zip(fmu, label) as zf:
            parse_xml(read_member(zf, "modelDescription.xml", label), label, "modelDescription.xml")
    try:
        return read_model_description(str(fmu), validate=False)
    except Exception as e:  # fmpy raises plain exceptions for a malformed description
        raise SSPError(f"{label}: cannot read modelDescription.xml: {e}") from None
