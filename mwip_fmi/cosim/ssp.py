"""Read SSP 1.0 systems (``.ssp`` archives or ``.ssd`` + folder) into plain objects.

Generic: components, connectors, connections, parameter bindings (``.ssv``) and the
default experiment, including the fixed step from the OMSimulator (``org.openmodelica``)
or OSP (``com.opensimulationplatform``) annotation.  Structure is checked against the
SSP 1.0 schemas that fmpy ships (the same check as ``fmpy.ssp.ssd.read_ssd(validate=True)``).
"""
from __future__ import annotations

import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from lxml import etree

from .errors import SSPError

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

    def __str__(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass
class Parameter:
    name: str
    type: str
    value: Any
    unit: str | None = None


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
                    out[p.name[len(prefix):]] = Parameter(p.name[len(prefix):], p.type, p.value, p.unit)
        for ssv in self.extra_bindings.get(component, []):
            for p in read_ssv(ssv):
                out[p.name] = p
        return out


def _parse(path: Path, what: str) -> etree._Element:
    try:
        return etree.parse(str(path)).getroot()
    except etree.XMLSyntaxError as e:
        raise SSPError(f"{path.name}: malformed XML in {what}: {e}") from None
    except OSError as e:
        raise SSPError(f"{path}: cannot read {what}: {e}") from None


def _validate(root: etree._Element, schema: str, path: Path) -> None:
    from fmpy.ssp.ssd import validate_tree

    try:
        validate_tree(root, schema)
    except Exception as e:  # fmpy raises a plain Exception with the schema errors
        text = str(e).split(":", 1)[-1].strip()
        for prefix, uri in NS.items():
            text = text.replace(f"{{{uri}}}", f"{prefix}:")
        raise SSPError(f"{path.name} fails the SSP 1.0 schema ({schema}): {text}") from None


def safe_extract(archive: Path, dest: Path) -> None:
    """Extract ``archive`` into ``dest``, refusing members that would land outside it."""
    dest = dest.resolve()
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as e:
        raise SSPError(f"{archive}: not a readable SSP (zip) archive: {e}") from None
    with zf:
        for info in zf.infolist():
            name = info.filename
            target = (dest / name).resolve()
            if PurePosixPath(name).is_absolute() or ".." in PurePosixPath(name).parts \
                    or not target.is_relative_to(dest):
                raise SSPError(f"{archive.name}: member {name!r} would be extracted outside the "
                               "extraction folder; refusing the archive")
            if (info.external_attr >> 16) & 0o170000 == 0o120000:
                raise SSPError(f"{archive.name}: member {name!r} is a symbolic link; refusing the archive")
        zf.extractall(dest)


def read_system(path: str | Path, fmu_dir: str | Path | None = None) -> SystemDescription:
    """Read a ``.ssp`` archive (extracted to a temporary folder) or an ``.ssd`` file.

    ``fmu_dir``: where to look for a component's FMU (by file name) when it is not
    where the SSD says, e.g. ``build/fmus`` for the sources in ``ssp/``.
    """
    path = Path(path)
    if not path.exists():
        raise SSPError(f"{path}: no such SSP or SSD file")
    workdir = None
    if path.suffix.lower() == ".ssp" or zipfile.is_zipfile(path):
        workdir = tempfile.TemporaryDirectory(prefix="mwip_ssp_")
        safe_extract(path, Path(workdir.name))
        ssd = Path(workdir.name) / "SystemStructure.ssd"
        if not ssd.exists():
            workdir.cleanup()
            raise SSPError(f"{path.name}: the archive has no SystemStructure.ssd at its root")
    else:
        ssd = path
    try:
        system = _read_ssd(ssd, origin=path, fmu_dir=Path(fmu_dir) if fmu_dir else None)
    except SSPError as e:
        if workdir:
            workdir.cleanup()
            if not str(e).startswith(path.name):
                raise SSPError(f"{path.name}: {e}") from None
        raise
    system.workdir = workdir
    system.label = path.name
    return system


def _read_ssd(ssd: Path, origin: Path, fmu_dir: Path | None) -> SystemDescription:
    root = _parse(ssd, "the system structure description")
    label = origin.name if origin != ssd else ssd.name
    if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
        raise SSPError(f"{label}: root element is {etree.QName(root).localname!r}, "
                       "not ssd:SystemStructureDescription")
    if root.get("version") != "1.0":
        raise SSPError(f"{label}: SSP version {root.get('version')!r} is not supported (need 1.0)")
    _validate(root, "SystemStructureDescription.xsd", ssd)
    base = ssd.parent
    sys_el = root.find("ssd:System", NS)
    if sys_el.find("ssd:Elements/ssd:System", NS) is not None:
        raise SSPError(f"{label}: nested systems are not supported; flatten system {sys_el.get('name')!r}")
    components: dict[str, Component] = {}
    for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name = el.get("name")
        src = base / el.get("source")
        if not src.exists() and fmu_dir is not None:
            src = fmu_dir / PurePosixPath(el.get("source")).name
        if not src.exists():
            hint = "" if origin != ssd or fmu_dir else "; give fmu_dir= (--fmu-dir) if the FMUs are elsewhere"
            raise SSPError(f"{label}: component {name!r} (line {el.sourceline}): source "
                           f"{el.get('source')!r} not found{hint}")
        comp = Component(name, src, bindings=_bindings(el, base, label))
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            typed = [t for t in c if etree.QName(t).localname in TYPES]
            ctype = etree.QName(typed[0]).localname if typed else "Real"
            unit = typed[0].get("unit") if typed else None
            comp.connectors[c.get("name")] = Connector(c.get("name"), c.get("kind"), ctype, unit)
        components[name] = comp
    connections = []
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
        if a.unit and b.unit and a.unit != b.unit:
            raise SSPError(f"{label}: connection {conn} (line {c.sourceline}) joins mismatched units "
                           f"{a.unit} and {b.unit}")
        connections.append(conn)
    de = root.find("ssd:DefaultExperiment", NS)
    start, stop, step = 0.0, None, None
    if de is not None:
        start = float(de.get("startTime", 0.0))
        stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        step = _step_annotation(de)
    step = _step_annotation(sys_el) or step
    return SystemDescription(root.get("name") or sys_el.get("name"), ssd, components, connections,
                             _bindings(sys_el, base, label), start, stop, step)


def _bindings(el: etree._Element, base: Path, label: str) -> list[Path]:
    out = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        src = b.get("source")
        if src is None:
            raise SSPError(f"{label}: inline parameter values (line {b.sourceline}) are not supported; "
                           "use an .ssv file")
        if b.get("prefix"):
            raise SSPError(f"{label}: ParameterBinding prefix (line {b.sourceline}) is not supported")
        path = base / src
        if not path.exists():
            raise SSPError(f"{label}: parameter binding (line {b.sourceline}) source {src!r} not found")
        read_ssv(path)  # fail early on a malformed parameter set
        out.append(path)
    return out


def _step_annotation(el: etree._Element) -> float | None:
    for path, attr in (("ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/"
                        "oms:FixedStepMaster", "stepSize"),
                       ("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                        "baseStepSize")):
        found = el.find(path, NS)
        if found is not None and found.get(attr):
            return float(found.get(attr))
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
    params = []
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        typed = p[0]
        kind = etree.QName(typed).localname
        raw = typed.get("value")
        value: Any = {"Real": float, "Integer": int, "Boolean": lambda v: v in ("true", "1"),
                      "String": str}.get(kind, str)(raw)
        params.append(Parameter(p.get("name"), kind, value, typed.get("unit")))
    _SSV_CACHE[key] = params
    return params

