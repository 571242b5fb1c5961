"""Read SSP 1.0 systems (``.ssp`` archives or ``.ssd`` + folder) into plain objects.

Generic: components, connectors, connections, parameter bindings (``.ssv``) and the
default experiment, including the fixed step from the OMSimulator (``org.openmodelica``)
or OSP (``com.opensimulationplatform``) annotation.  Structure is checked against the
SSP 1.0 schemas that fmpy ships (the same check as ``fmpy.ssp.ssd.read_ssd(validate=True)``).
"""
from __future__ import annotations

import io
import math
import os
import stat
import tempfile
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

from lxml import etree

from .archive import MAX_TOTAL_BYTES, extract, open_zip, parse_xml, read_member
from .binaries import KIND_FILE, KINDS_FILE, binary_kind, binary_kinds
from .errors import SSPError
from .si import BASE, UnitDef, conversion, define

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
TYPES = ("Real", "Integer", "Boolean", "String")


@dataclass
class Connector:
    name: str
    kind: str  # input | output | parameter | calculatedParameter | inout
    type: str = "Real"
    unit: str | None = None


@dataclass
class Component:
    name: str
    source: Path  # absolute path of the FMU
    connectors: dict[str, Connector] = field(default_factory=dict)
    bindings: list[Path] = field(default_factory=list)  # .ssv files, applied in order


@dataclass(frozen=True)
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float = 1.0  # end = factor * start + offset: unit conversion and ssc:LinearTransformation
    offset: float = 0.0

    @property
    def linear(self) -> bool:
        """Does the value change on its way (a unit conversion or a linear transformation)?"""
        return (self.factor, self.offset) != (1.0, 0.0)

    def __str__(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass
class Parameter:
    name: str
    type: str
    value: Any
    unit: str | None = None
    unit_def: UnitDef | None = None  # from the .ssv's own ssv:Units, when it defines the unit
    file: str = ""  # where it comes from, for messages
    line: int | None = None




def _elements(el: etree._Element) -> list[etree._Element]:
    """The child elements of el, without comments and processing instructions (schema-valid anywhere)."""
    return [c for c in el if isinstance(c.tag, str)]


def _unit_def(unit: etree._Element) -> UnitDef | None:
    base = unit.find("ssc:BaseUnit", NS)
    if base is None:
        return None
    try:
        exps, factor, offset = (tuple(int(base.get(k, 0)) for k in BASE), float(base.get("factor", 1.0)),
                                float(base.get("offset", 0.0)))
    except ValueError:
        raise SSPError(f"unit {unit.get('name')!r} (line {unit.sourceline}) has a malformed BaseUnit") from None
    if not (math.isfinite(factor) and factor != 0 and math.isfinite(offset)):
        # a factor of 0 would turn every value in this unit into the offset (3 of it -> 0 rad)
        raise SSPError(f"unit {unit.get('name')!r} (line {unit.sourceline}): BaseUnit factor {factor:g} and offset "
                       f"{offset:g} must be finite, the factor non-zero")
    return exps, factor, offset


@dataclass
class SystemDescription:
    """A flat SSP system: what the master needs to run it."""

    name: str
    ssd_path: Path
    components: dict[str, Component]
    connections: list[Connection]
    system_bindings: list[Path] = field(default_factory=list)  # names prefixed by component
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None
    workdir: tempfile.TemporaryDirectory | None = None  # keeps an extracted archive alive
    label: str = ""  # how messages name the system: the archive's or the SSD's file name
    extra_bindings: dict[str, list[Path]] = field(default_factory=dict)  # --ssv, applied last

    @staticmethod
    def parameters_from(ssv: Path) -> list[Parameter]:
        return read_ssv(ssv)

    def parameters(self, component: str) -> dict[str, Parameter]:
        """The component's parameters from all its bindings.

        Within a level later bindings override earlier ones; the system's bindings (names
        prefixed "component.") come after the component's own and override them: the outer
        level configures the inner one, which is how we read SSP 1.0.  Extra bindings given
        to the master (``--ssv``) come last.
        """
        out: dict[str, Parameter] = {}
        for ssv in self.components[component].bindings:
            for p in read_ssv(ssv):
                out[p.name] = p
        prefix = component + "."
        for ssv in self.system_bindings:
            for p in read_ssv(ssv):
                if p.name.startswith(prefix):
                    out[p.name[len(prefix):]] = replace(p, name=p.name[len(prefix):])
        for ssv in self.extra_bindings.get(component, []):
            for p in read_ssv(ssv):
                out[p.name] = p
        return out


def _parse(path: Path, what: str) -> etree._Element:
    return parse_xml(path, path.name, what)


def _validate(root: etree._Element, schema: str, path: Path) -> None:
    from fmpy.ssp.ssd import validate_tree

    try:
        validate_tree(root, schema)
    except Exception as e:  # fmpy raises a plain Exception with the schema errors
        text = str(e).split(":", 1)[-1].strip()
        for prefix, uri in NS.items():
            text = text.replace(f"{{{uri}}}", f"{prefix}:")
        raise SSPError(f"{path.name} fails the SSP 1.0 schema ({schema}): {text}") from None


def safe_extract(archive: Path, dest: Path, models_only: bool = False) -> set[Path]:
    """Check ``archive`` (limits, names, member types; see [`.archive`][mwip_fmi.cosim.archive]), then extract it.

    ``models_only``: an ``.fmu`` member becomes a folder holding only its
    ``modelDescription.xml`` (what ``info`` needs; no binaries are written).  Returns
    the paths of those folders.
    """
    label = archive.name
    models: set[Path] = set()
    with open_zip(archive, label) as zf:
        fmus = {i.filename for i in zf.infolist() if models_only and i.filename.lower().endswith(".fmu")
                and not i.is_dir()}
        extract(zf, dest, label, skip=fmus.__contains__)
        for name in sorted(fmus):
            inner_label = f"{label}: {name}"
            with open_zip(io.BytesIO(read_member(zf, name, label, MAX_TOTAL_BYTES)), inner_label) as inner:
                md = read_member(inner, "modelDescription.xml", inner_label)
                kind = binary_kind(inner)  # read from the archive: no binary is written
                kinds = binary_kinds(inner)
            folder = dest.resolve() / name
            folder.mkdir(parents=True)
            (folder / "modelDescription.xml").write_bytes(md)
            (folder / KIND_FILE).write_text(kind + "\n")
            (folder / KINDS_FILE).write_text("".join(f"{p}: {k}\n" for p, k in kinds.items()))
            models.add(folder)
    return models


def read_system(path: str | Path, fmu_dir: str | Path | None = None,
                models_only: bool = False) -> SystemDescription:
    """Read a ``.ssp`` archive (extracted to a temporary folder) or an ``.ssd`` file.

    Every source must resolve inside the archive (for an ``.ssd``: its folder, or ``fmu_dir``
    for FMUs) and be a regular file; a bad archive raises ``SSPError`` naming the problem.

    Parameters
    ----------
    path
        The ``.ssp`` archive or ``.ssd`` file.
    fmu_dir
        Where to look for a component's FMU (by file name) when it is not where the SSD says,
        e.g. ``build/fmus`` for the sources in ``ssp/``.
    models_only
        Extract only the FMUs' model descriptions (for ``mwip-fmi info``; such a system cannot be
        run).

    Returns
    -------
    SystemDescription
        The components, connections, parameter bindings and default experiment, ready for
        [`run`][mwip_fmi.cosim.master.run].

    Examples
    --------
    >>> from mwip_fmi.cosim import read_system
    >>> system = read_system("ssp/plant_smc2.ssd", fmu_dir="build/fmus")
    >>> sorted(system.components)
    ['controller', 'plant']
    """
    path = Path(path)
    if not path.exists():
        raise SSPError(f"{path}: no such SSP or SSD file")
    if not stat.S_ISREG(path.stat().st_mode):
        raise SSPError(f"{path}: not a regular file (a folder, FIFO or device); give an .ssp or .ssd file")
    workdir = None
    models: set[Path] = set()
    if path.suffix.lower() == ".ssp" or zipfile.is_zipfile(path):
        workdir = tempfile.TemporaryDirectory(prefix="mwip_ssp_")
        try:
            models = safe_extract(path, Path(workdir.name), models_only=models_only)
        except SSPError:
            workdir.cleanup()
            raise
        ssd = Path(workdir.name) / "SystemStructure.ssd"
        if not ssd.is_file():
            workdir.cleanup()
            raise SSPError(f"{path.name}: the archive has no SystemStructure.ssd at its root")
    else:
        ssd = path
    try:
        roots = _Roots(ssd.parent.resolve(), Path(fmu_dir).resolve() if fmu_dir else None, models)
        system = _read_ssd(ssd, origin=path, roots=roots)
    except SSPError as e:
        if workdir:
            workdir.cleanup()
            if not str(e).startswith(path.name):
                raise SSPError(f"{path.name}: {e}") from None
        raise
    system.workdir = workdir
    system.label = path.name
    return system


@dataclass
class _Roots:
    """Where sources may be: the archive's (or .ssd's) folder, and ``fmu_dir`` for FMUs."""

    base: Path
    fmu_dir: Path | None = None
    models: set[Path] = field(default_factory=set)  # FMUs extracted as their model description only


def resolve_source(src: str | None, roots: _Roots, label: str, what: str) -> Path | None:
    """The file ``src`` names inside ``roots.base``; None when it does not exist.

    Raises ``SSPError`` (naming ``what``) for an absolute or URI source, one that climbs out
    of the archive (``../``, or a symbolic link in an .ssd's folder), or one that is not a
    regular file (a folder, FIFO or device is never opened).
    """
    if not src:
        raise SSPError(f"{label}: {what} has no source")
    if PurePosixPath(src).is_absolute() or Path(src).is_absolute() or "://" in src or src.startswith("file:") \
            or "\0" in src:
        raise SSPError(f"{label}: {what}: source {src!r} is absolute or a URI; a source must be a path "
                       "relative to the system structure description, inside the archive")
    target = (roots.base / src).resolve()
    if not target.is_relative_to(roots.base):
        how = "through ../" if ".." in PurePosixPath(src).parts else "through a symbolic link"
        raise SSPError(f"{label}: {what}: source {src!r} resolves outside the archive ({how}); refusing it")
    return _regular(target, src, label, what, roots)


def _regular(target: Path, src: str, label: str, what: str, roots: _Roots) -> Path | None:
    if target in roots.models:
        return target
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return None
    except OSError as e:
        raise SSPError(f"{label}: {what}: source {src!r} cannot be read: {e}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO, device or socket"
        raise SSPError(f"{label}: {what}: source {src!r} is {kind}, not a regular file")
    return target


def _fmu_source(src: str | None, roots: _Roots, label: str, what: str, bare_ssd: bool) -> Path:
    found = resolve_source(src, roots, label, what)
    if found is None and roots.fmu_dir is not None:
        name = PurePosixPath(src).name
        target = (roots.fmu_dir / name).resolve()
        if name in ("", ".", "..") or not target.is_relative_to(roots.fmu_dir):
            raise SSPError(f"{label}: {what}: source {src!r} has no usable file name to look up in the FMU folder")
        found = _regular(target, src, label, what, roots)
    if found is None:
        hint = "; give fmu_dir= (--fmu-dir) if the FMUs are elsewhere" if bare_ssd and not roots.fmu_dir else ""
        raise SSPError(f"{label}: {what}: source {src!r} not found{hint}")
    return found


def _number(el: etree._Element, attr: str, label: str, default: float | None = None,
            positive: bool = False) -> float | None:
    """A finite number attribute, or an error naming the element, its line and the value."""
    raw = el.get(attr)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or (positive and value <= 0):
        need = "a finite number > 0" if positive else "a finite number"
        raise SSPError(f"{label}: {etree.QName(el).localname} {attr}={raw!r} (line {el.sourceline}) "
                       f"must be {need}")
    return value


def _read_ssd(ssd: Path, origin: Path, roots: _Roots) -> SystemDescription:
    root = _parse(ssd, "the system structure description")
    label = origin.name if origin != ssd else ssd.name
    if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
        raise SSPError(f"{label}: root element is {etree.QName(root).localname!r}, "
                       "not ssd:SystemStructureDescription")
    if root.get("version") != "1.0":
        raise SSPError(f"{label}: SSP version {root.get('version')!r} is not supported (need 1.0)")
    _validate(root, "SystemStructureDescription.xsd", ssd)
    sys_el = root.find("ssd:System", NS)
    if sys_el.find("ssd:Elements/ssd:System", NS) is not None:
        raise SSPError(f"{label}: nested systems are not supported; flatten system {sys_el.get('name')!r}")
    components: dict[str, Component] = {}
    for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name = el.get("name")
        what = f"component {name!r} (line {el.sourceline})"
        if name in components:
            raise SSPError(f"{label}: {what}: a component of that name already exists; names must be unique")
        src = _fmu_source(el.get("source"), roots, label, what, bare_ssd=origin == ssd)
        comp = Component(name, src, bindings=_bindings(el, roots, label))
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            if c.get("name") in comp.connectors:
                raise SSPError(f"{label}: {what}: connector {c.get('name')!r} (line {c.sourceline}) is "
                               "declared twice")
            typed = [t for t in _elements(c) if etree.QName(t).localname in TYPES]
            ctype = etree.QName(typed[0]).localname if typed else "Real"
            unit = typed[0].get("unit") if typed else None
            comp.connectors[c.get("name")] = Connector(c.get("name"), c.get("kind"), ctype, unit)
        components[name] = comp
    connections = []
    units = {u.get("name"): _unit_def(u) for u in root.findall("ssd:Units/ssc:Unit", NS)}
    fed: dict[tuple[str, str], Connection] = {}
    for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        conn = Connection(c.get("startElement", ""), c.get("startConnector"), c.get("endElement", ""),
                          c.get("endConnector"))
        for elem, cname in ((conn.start_element, conn.start_connector), (conn.end_element, conn.end_connector)):
            if elem not in components:
                raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) refers to unknown "
                               f"element {elem!r}" + ("" if elem else " (system connectors are not supported)"))
            if cname not in components[elem].connectors:
                raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) refers to unknown "
                               f"connector {cname!r} of component {elem!r}")
        a = components[conn.start_element].connectors[conn.start_connector]
        b = components[conn.end_element].connectors[conn.end_connector]
        if a.kind not in ("output", "calculatedParameter") or b.kind != "input":
            raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) must go from an output "
                           f"to an input, not from {a.kind} to {b.kind}")
        if a.type != b.type:
            raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) joins mismatched types "
                           f"{a.type} and {b.type}")
        conn = replace(conn, **_transform(c, a, b, units, f"{label}: connection {conn} (line {c.sourceline})"))
        end = (conn.end_element, conn.end_connector)
        if end in fed:
            raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) feeds input "
                           f"{conn.end_element}.{conn.end_connector}, which {fed[end]} already feeds; "
                           "an input takes one connection")
        fed[end] = conn
        connections.append(conn)
    de = root.find("ssd:DefaultExperiment", NS)
    start, stop, step = 0.0, None, None
    if de is not None:
        start = _number(de, "startTime", label, 0.0)
        stop = _number(de, "stopTime", label)
        step = _step_annotation(de, label)
    step = _step_annotation(sys_el, label) or step
    return SystemDescription(root.get("name") or sys_el.get("name"), ssd, components, connections,
                             _bindings(sys_el, roots, label), start, stop, step)


def _transform(c: etree._Element, a: Connector, b: Connector, units: dict[str, UnitDef | None],
               where: str) -> dict[str, float]:
    """factor and offset of a connection (SSP 1.0, 5.3.3): the unit conversion between its
    connectors' units (unless ``suppressUnitConversion``), then its ``ssc:LinearTransformation``.
    Units of different dimensions, or one not defined, are refused."""
    factor, offset = 1.0, 0.0
    suppress = c.get("suppressUnitConversion") in ("true", "1")
    if a.unit and b.unit and a.unit != b.unit and not suppress:
        ua, ub = define(a.unit, units), define(b.unit, units)
        if ua is None or ub is None:
            raise SSPError(f"{where} joins units {a.unit} and {b.unit}; {b.unit if ub is None else a.unit!r} "
                           "is defined neither in the SSD's Units nor as SI base units")
        if ua[0] != ub[0]:
            raise SSPError(f"{where} joins units {a.unit} and {b.unit} of different dimensions")
        factor, offset = conversion(ua, ub)
    lt = c.find("ssc:LinearTransformation", NS)
    if lt is not None:
        if a.type != "Real":
            raise SSPError(f"{where}: a LinearTransformation needs Real connectors, not {a.type}")
        f, o = _number(lt, "factor", where, 1.0), _number(lt, "offset", where, 0.0)
        factor, offset = f * factor, f * offset + o
    elif any(etree.QName(t).localname.endswith("MappingTransformation") for t in _elements(c)):
        raise SSPError(f"{where}: only ssc:LinearTransformation is supported on a connection")
    return {"factor": factor, "offset": offset}


def _bindings(el: etree._Element, roots: _Roots, label: str) -> list[Path]:
    out = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        src = b.get("source")
        if src is None:
            raise SSPError(f"{label}: inline parameter values (line {b.sourceline}) are not supported; "
                           "use an .ssv file")
        if b.get("prefix"):
            raise SSPError(f"{label}: ParameterBinding prefix (line {b.sourceline}) is not supported")
        what = f"parameter binding (line {b.sourceline})"
        path = resolve_source(src, roots, label, what)
        if path is None or path in roots.models:
            raise SSPError(f"{label}: {what} source {src!r} not found")
        read_ssv(path)  # fail early on a malformed parameter set
        out.append(path)
    return out


def _step_annotation(el: etree._Element, label: str) -> float | None:
    for path, attr in (("ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/"
                        "oms:FixedStepMaster", "stepSize"),
                       ("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                        "baseStepSize")):
        found = el.find(path, NS)
        if found is not None and found.get(attr):
            return _number(found, attr, label, positive=True)
    return None


_SSV_CACHE: dict[tuple[Path, float], list[Parameter]] = {}


def read_ssv(path: Path) -> list[Parameter]:
    """Parameters of an ``.ssv`` file (schema-checked)."""
    key = (path.resolve(), path.stat().st_mtime)
    if key in _SSV_CACHE:
        return _SSV_CACHE[key]
    root = _parse(path, "a parameter set")
    if root.tag != f"{{{NS['ssv']}}}ParameterSet":
        raise SSPError(f"{path.name}: root element is {etree.QName(root).localname!r}, not ssv:ParameterSet")
    _validate(root, "SystemStructureParameterValues.xsd", path)
    units = {u.get("name"): _unit_def(u) for u in root.findall("ssv:Units/ssc:Unit", NS)}
    params, seen = [], set()
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        typed = next(iter(_elements(p)), None)  # comments and processing instructions are no values
        if typed is None:
            raise SSPError(f"{path.name}: parameter {p.get('name')!r} (line {p.sourceline}) has no value element")
        kind = etree.QName(typed).localname
        if p.get("name") in seen:
            raise SSPError(f"{path.name}: parameter {p.get('name')!r} (line {p.sourceline}) is given twice")
        seen.add(p.get("name"))
        raw = typed.get("value")
        try:
            value: Any = {"Real": float, "Integer": int, "Boolean": lambda v: v in ("true", "1"),
                          "String": str}.get(kind, str)(raw)
        except (TypeError, ValueError):
            raise SSPError(f"{path.name}: parameter {p.get('name')!r} (line {p.sourceline}): "
                           f"{kind} value {raw!r} is not valid") from None
        unit = typed.get("unit")
        params.append(Parameter(p.get("name"), kind, value, unit, units.get(unit), path.name, p.sourceline))
    _SSV_CACHE[key] = params
    return params

