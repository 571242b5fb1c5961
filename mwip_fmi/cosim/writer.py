"""Write SSP 1.0 documents (``.ssd``, ``.ssv``) and pack ``.ssp`` archives.

Generic: it knows SSP, not the MWIP.  The project's systems and parameter sets are
described in :mod:`mwip_fmi.fmu.systems`, which calls this module.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lxml import etree

from .si import base_units
from .ssp import BASE, NS


@dataclass(frozen=True)
class Connector:
    name: str
    causality: str  # input | output
    kind: str  # Real | Integer | Boolean
    unit: str | None = None


@dataclass(frozen=True)
class Parameter:
    name: str
    kind: str
    value: Any
    unit: str | None = None


@dataclass
class Element:
    """A component of a system: its FMU inside the archive, connectors and bound ``.ssv`` sets."""

    name: str
    source: str  # e.g. resources/MwipPlant.fmu
    connectors: list[Connector]
    bindings: list[str] = field(default_factory=list)  # e.g. resources/slope_0.ssv


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _typed(parent: etree._Element, prefix: str, kind: str, value: Any = None, unit: str | None = None):
    attrs = {}
    if value is not None:
        attrs["value"] = _literal(kind, value)
    if unit and unit != "1":
        attrs["unit"] = unit
    return etree.SubElement(parent, _q(prefix, kind), attrs)


def _literal(kind: str, value: Any) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))


def _units(parent: etree._Element, prefix: str, units: list[str], defs: dict[str, Any] | None = None) -> None:
    """The Units of ``units``: from ``defs`` (unit -> (exponents, factor, offset)) where given, else
    as products of SI base units (factor 1)."""
    if not units:
        return
    el = etree.SubElement(parent, _q(prefix, "Units"))
    for u in units:
        unit = etree.SubElement(el, _q("ssc", "Unit"), name=u)
        d = (defs or {}).get(u)
        if d is None:
            attrs = {k: str(v) for k, v in base_units(u).items()}
        else:
            attrs = {k: str(e) for k, e in zip(BASE, d[0]) if e}
            attrs.update({k: repr(v) for k, v, none in (("factor", d[1], 1.0), ("offset", d[2], 0.0)) if v != none})
        etree.SubElement(unit, _q("ssc", "BaseUnit"), attrs)


def _add_unit(units: list[str], kind: str, unit: str | None) -> str | None:
    """The unit to write (Reals only), collected once into ``units``."""
    if kind != "Real" or not unit or unit == "1":
        return None
    if unit not in units:
        units.append(unit)
    return unit


def ssv_document(name: str, comment: str, parameters: list[Parameter]) -> etree._ElementTree:
    """A ParameterSet with ``parameters`` and the Units they use."""
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
                         version="1.0", name=name)
    root.append(etree.Comment(f" {comment} "))
    params = etree.SubElement(root, _q("ssv", "Parameters"))
    units: list[str] = []
    for prm in parameters:
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=prm.name)
        _typed(p, "ssv", prm.kind, prm.value, _add_unit(units, prm.kind, prm.unit))
    _units(root, "ssv", units)
    return etree.ElementTree(root)


def _component(parent: etree._Element, el: Element, units: list[str]) -> None:
    comp = etree.SubElement(parent, _q("ssd", "Component"), name=el.name,
                            type="application/x-fmu-sharedlibrary", source=el.source)
    conns = etree.SubElement(comp, _q("ssd", "Connectors"))
    for c in el.connectors:
        node = etree.SubElement(conns, _q("ssd", "Connector"), name=c.name, kind=c.causality)
        _typed(node, "ssc", c.kind, unit=_add_unit(units, c.kind, c.unit))
    pb = etree.SubElement(comp, _q("ssd", "ParameterBindings")) if el.bindings else None
    for b in el.bindings:
        etree.SubElement(pb, _q("ssd", "ParameterBinding"), source=b)


def ssd_document(name: str, description: str, comment: str, elements: list[Element],
                 connections: list[tuple], step: float, stop: float, start: float = 0.0,
                 unit_defs: dict[str, Any] | None = None) -> etree._ElementTree:
    """A flat system of ``elements`` wired by ``connections`` (start element, connector, end
    element, connector; optionally a factor and offset, written as an ``ssc:LinearTransformation``
    that replaces any unit conversion), with a DefaultExperiment and the fixed step as OMSimulator
    and OSP (libcosim) annotations.  ``unit_defs``: definitions of units that are no plain
    products of SI base units (deg, rpm)."""
    root = etree.Element(_q("ssd", "SystemStructureDescription"),
                         nsmap={k: NS[k] for k in ("ssd", "ssc", "oms", "osp")}, version="1.0", name=name)
    root.append(etree.Comment(f" {comment} "))
    sys_el = etree.SubElement(root, _q("ssd", "System"), name=name, description=description)
    parent = etree.SubElement(sys_el, _q("ssd", "Elements"))
    units: list[str] = []
    for el in elements:
        _component(parent, el, units)
    conns = etree.SubElement(sys_el, _q("ssd", "Connections"))
    for a, ca, b, cb, *linear in connections:
        c = etree.SubElement(conns, _q("ssd", "Connection"), startElement=a, startConnector=ca, endElement=b,
                             endConnector=cb)
        if linear and tuple(linear) != (1.0, 0.0):
            c.set("suppressUnitConversion", "true")
            etree.SubElement(c, _q("ssc", "LinearTransformation"), factor=repr(linear[0]), offset=repr(linear[1]))
    ann = etree.SubElement(etree.SubElement(sys_el, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                           type="org.openmodelica")
    info = etree.SubElement(etree.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    etree.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=repr(step),
                     absoluteTolerance="0.0001", relativeTolerance="0.0001")
    _units(root, "ssd", units, unit_defs)
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(float(start)), stopTime=repr(stop))
    ann = etree.SubElement(etree.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                           type="com.opensimulationplatform")
    etree.SubElement(etree.SubElement(ann, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
                     baseStepSize=repr(step))
    return etree.ElementTree(root)


def write_if_changed(tree: etree._ElementTree, path: Path) -> bytes:
    data = etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="UTF-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_bytes() != data:
        path.write_bytes(data)
    return data


def pack(ssd: Path, fmu_dir: Path, dest: Path) -> Path:
    """``dest`` = SystemStructure.ssd + the FMUs and .ssv files it references."""
    from .archive import xml_parser
    from .files import atomic_file
    from .ssp import read_system

    tree = etree.parse(str(ssd), xml_parser())
    sources = {c.get("source") for c in tree.getroot().iter(_q("ssd", "Component"))}
    # every parameter set travels in every archive, so any can be bound with --ssv
    bindings = {f"resources/{p.name}" for p in (ssd.parent / "resources").glob("*.ssv")}
    bindings |= {b.get("source") for b in tree.getroot().iter(_q("ssd", "ParameterBinding"))}
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(dest) as tmp:  # a unique, exclusively created name beside dest
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(ssd, "SystemStructure.ssd")
            for src in sorted(sources):
                z.write(fmu_dir / Path(src).name, src)
            for src in sorted(bindings):
                z.write(ssd.parent / src, src)
        read_system(tmp).workdir.cleanup()  # schema and consistency check before it replaces dest
    return dest
