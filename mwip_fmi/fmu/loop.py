"""The closed loop as one FMU: the plant and one controller in one standalone C model.

For a host that wants one block (a Simulink user's FMU Import block, say), ``mwip-fmi build``
makes ``MwipLoop_<kind>.fmu`` for every controller that has a standalone FMU, FMI 2.0 and 3.0,
in ``out/fmus/loop`` (``out/fmus/loop/fmi3``).  It is a standalone FMU like the others
(:mod:`.standalone`): one generated model file (:func:`.standalone.generate.loop_source`: the
plant's and the controller's traced C over one value table) under the shared FMI layers and
instance layer, coupled by ``standalone/c/mw_loop.h`` as the master couples
``plant_<kind>.ssp`` (Gauss-Seidel: the torque of the measurement at each communication point,
the initial exchange at the start), so that its outputs are the master's, bit for bit.  No
Python where it is received, libc and libm only (glibc >= 2.17), win64 with the Windows system
DLLs only.

Its variables are the plant's and the controller's, named ``plant.<name>`` and
``controller.<name>`` (the names of the master's columns and ``--set``), without the inputs the
loop connects inside; the modelDescription is made from the pythonfmu plant's and controller's
(:func:`loop_description`), so units, descriptions, ranges and start values are theirs.
"""
from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..core import signals as sig
from .interface import PLANT, Var, controller_variables, plant_variables
from .standalone import LOOP_ADAPTERS, StandaloneInfo, build_model
from .standalone.generate import Untraceable, loop_source, loop_variables

if TYPE_CHECKING:
    from ..core.controllers import ControllerRecord, Registry


def loop_dir(out: Path, fmi: str = "2.0") -> Path:
    """``out/fmus/loop`` (FMI 2.0) or ``out/fmus/loop/fmi3``."""
    base = Path(out) / "fmus" / "loop"
    return base if fmi == "2.0" else base / "fmi3"


def loop_name(kind: str) -> str:
    """The loop FMU's model identifier (and file stem) for controller ``kind``."""
    return f"MwipLoop_{kind}"


def exposed_units(kind: str, registry: "Registry | None" = None) -> dict[str, str]:
    """Every output of the loop FMU of ``kind`` with its unit (from the interface tables)."""
    out = {f"{sig.PLANT}.{v.name}": v.unit for v in plant_variables() if v.causality == "output"}
    out.update({f"{sig.CONTROLLER}.{v.name}": v.unit for v in controller_variables(kind, registry)
                if v.causality == "output"})
    return out


def loop_title(rec: "ControllerRecord") -> str:
    return f"closed loop in one FMU: MWIP plant + {rec.title} (the master's Gauss-Seidel coupling)"


def _variables(root: ET.Element, fmi: str) -> dict[str, ET.Element]:
    return {v.get("name"): v for v in root.find("ModelVariables")}


def _structure(rows: Sequence[tuple[str, str, Var]], fmi: str, constants: Sequence[str] = ()) -> ET.Element:
    """The loop's ModelStructure from the variables' dependencies (FMI 2.0: by 1-based index,
    FMI 3.0: by value reference), written as the pythonfmu FMUs write theirs; a constant (of a
    fixed design) is no dependency."""
    ref = {v.name: (i + 1 if fmi == "2.0" else i) for i, (_, _, v) in enumerate(rows)}
    outputs = [v for _, _, v in rows if v.causality == "output"]
    ms = ET.Element("ModelStructure")

    def unknown(parent: ET.Element, tag: str, v: Var, deps: tuple[str, ...]) -> None:
        deps = tuple(d for d in deps if d not in constants)
        attrs = {("index" if fmi == "2.0" else "valueReference"): str(ref[v.name]),
                 "dependencies": " ".join(str(ref[d]) for d in deps)}
        if deps:
            attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
        ET.SubElement(parent, tag, attrs)

    if fmi == "2.0":
        outs, inits = ET.SubElement(ms, "Outputs"), ET.SubElement(ms, "InitialUnknowns")
        for v in outputs:
            unknown(outs, "Unknown", v, v.depends_on)
        for v in outputs:
            unknown(inits, "Unknown", v, v.initial_depends_on)
    else:
        for v in outputs:
            unknown(ms, "Output", v, v.depends_on)
        for v in outputs:
            unknown(ms, "InitialUnknown", v, v.initial_depends_on)
    return ms


def loop_description(plant_xml: bytes, controller_xml: bytes, rec: "ControllerRecord", fmi: str,
                     registry: "Registry | None" = None, constants: Sequence[str] = ()) -> bytes:
    """The loop FMU's modelDescription.xml in the pythonfmu FMUs' form (what
    :func:`.standalone.model_description` turns into a standalone one): the plant's header, the
    unit definitions of both, each variable of :func:`loop_variables` copied from its part's
    description (renamed, renumbered), the loop's ModelStructure (``constants``: the loop's
    names of a fixed design's constants, no dependencies), the held outputs renamed."""
    plant, ctl = ET.fromstring(plant_xml), ET.fromstring(controller_xml)
    name = loop_name(rec.kind)
    root = copy.deepcopy(plant)
    root.set("modelName", name)
    root.set("description", loop_title(rec))
    root.find("CoSimulation").set("modelIdentifier", name)
    units = root.find("UnitDefinitions")
    have = {u.get("name") for u in units}
    for u in ctl.find("UnitDefinitions") or []:
        if u.get("name") not in have:
            units.append(copy.deepcopy(u))
    parts = {sig.PLANT: _variables(plant, fmi), sig.CONTROLLER: _variables(ctl, fmi)}
    mv = root.find("ModelVariables")
    for old in list(mv):
        mv.remove(old)
    rows = loop_variables(rec.kind, fmi, registry)
    for vr, (part, own, var) in enumerate(rows):
        el = copy.deepcopy(parts[part or sig.PLANT][own])
        el.set("name", var.name)
        el.set("valueReference", str(vr))
        mv.append(el)
    ms = root.find("ModelStructure")
    at = list(root).index(ms)
    root.remove(ms)
    root.insert(at, _structure(rows, fmi, constants))
    for held in root.iter("HeldOutputs"):
        held.set("names", " ".join(f"{sig.PLANT}.{n}" for n in held.get("names", "").split()))
    ET.indent(root, "\t")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_loop(rec: "ControllerRecord", plant_fmu: Path, controller_fmu: Path, dest_dir: Path, fmi: str,
               registry: "Registry | None" = None) -> StandaloneInfo:
    """``MwipLoop_<kind>.fmu`` of controller ``rec`` in ``dest_dir`` from the pythonfmu plant's and
    controller's descriptions (``plant_fmu``, ``controller_fmu``)."""
    name = loop_name(rec.kind)
    xmls = []
    for f in (plant_fmu, controller_fmu):
        with zipfile.ZipFile(f) as z:
            xmls.append(z.read("modelDescription.xml"))

    def source(tok: str):
        return loop_source(rec, name, tok, fmi, registry)

    try:
        blank = source("")
    except Untraceable as e:
        return StandaloneInfo(rec.kind, fmi, None, "none",
                              f"no loop FMU: the tracer cannot turn the controller's law into C ({e})")
    xml = loop_description(*xmls, rec, fmi, registry, blank.constants)
    return build_model(rec.kind, name, xml, source, blank, dest_dir, fmi, LOOP_ADAPTERS)


def build_loops(out: Path, registry: "Registry | None" = None, validate: bool = True) -> list[StandaloneInfo]:
    """``MwipLoop_<kind>.fmu`` of every registered controller for each FMI version, beside the
    standalone FMUs, each validated with fmpy (kept when unchanged: a stamp beside it)."""
    from ..core.controllers import REGISTRY
    from .build import FMI_VERSIONS, fmu_path

    infos = []
    for fmi in FMI_VERSIONS:
        for rec in registry or REGISTRY:
            info = build_loop(rec, fmu_path(PLANT, out, registry, fmi), fmu_path(rec.kind, out, registry, fmi),
                              loop_dir(out, fmi), fmi, registry)
            if validate and info.path is not None:
                from fmpy.validation import validate_fmu

                info.problems += list(validate_fmu(str(info.path)))
            infos.append(info)
    return infos


def table(infos: list[StandaloneInfo]) -> str:
    """The build table of the loop FMUs (as the standalone FMUs')."""
    from .standalone import table as standalone_table

    return standalone_table(infos, "loop FMU")
