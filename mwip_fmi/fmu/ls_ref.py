"""The fmi-ls-ref manifest every FMU we build carries, as the Reference-FMUs put one in theirs:
``extra/org.fmi-standard.fmi-ls-ref/fmi-ls-manifest.xml``, an ``fmiReferences`` element (FMI-LS-REF
1.0.0-alpha.1) with one ``Related`` entry per file of the FMU that says what the model is: its
generated C (standalone and loop FMUs) or its Python slave (pythonfmu FMUs).  Sources are URIs
relative to the manifest's folder.  ``mwip-fmi compat`` writes the reference results beside the FMU
(the Cross-Check layout), not into it."""
from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath
from xml.sax.saxutils import quoteattr

MANIFEST = "extra/org.fmi-standard.fmi-ls-ref/fmi-ls-manifest.xml"
VERSION = "1.0.0-alpha.1"
_KINDS = {".c": ("text/x-c", "the model's C source, generated from the Python physics core"),
          ".py": ("text/x-python", "the model's Python slave (pythonfmu), over the physics core in resources/")}


def related(members: list[str]) -> list[tuple[str, str, str]]:
    """(type, source relative to the manifest, description) of the files that are the model."""
    picks = [m for m in members if m == "sources/model.c"]
    picks += [m for m in members if m.startswith("resources/mwip_") and m.endswith(".py") and "/" not in m[10:]
              and "_fmu" in m and "base" not in m and "common" not in m]
    return [(_KINDS[PurePosixPath(m).suffix][0], f"../../{m}", _KINDS[PurePosixPath(m).suffix][1]) for m in picks]


def manifest(members: list[str]) -> bytes:
    entries = "".join(f"\n    <Related type={quoteattr(t)} source={quoteattr(s)} role=\"model\" "
                      f"description={quoteattr(d)}/>" for t, s, d in related(members))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiReferences\n'
            '    xmlns:fmi-ls="http://fmi-standard.org/fmi-ls-manifest"\n'
            '    fmi-ls:fmi-ls-name="org.fmi-standard.fmi-ls-ref"\n'
            f'    fmi-ls:fmi-ls-version="{VERSION}"\n'
            '    fmi-ls:fmi-ls-description="Layered Standard providing information on related files included in '
            f'an FMU.">{entries}\n</fmiReferences>\n').encode()


def add(fmu: Path) -> None:
    """Put the manifest into the FMU archive ``fmu`` (one it has already is kept)."""
    with zipfile.ZipFile(fmu) as z:
        members = z.namelist()
    if MANIFEST in members:
        return
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr(MANIFEST, manifest(members))
