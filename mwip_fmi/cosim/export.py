"""Write the system a run used (FMUs swapped, names mapped, parameters set) as an SSP 1.0 archive.

``mwip-fmi run ... --write-ssp OUT.ssp``: what the master ran becomes an archive any SSP tool can
run.  The mapping becomes the SSD's own connections; a unit conversion between connectors whose
FMUs declare both units is left to the SSP tool (the connectors carry the units, ``ssd:Units``
defines them with factor and offset: SSP 1.0's implicit conversion), one that needed a unit the
mapping gave becomes an ``ssc:LinearTransformation`` with ``suppressUnitConversion``.  Each
component's effective parameters (its bindings, the system's, ``--ssv``, ``--set``) are one
``.ssv``, in the FMU's own units.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

from .archive import model_description
from .errors import CosimError, SSPError
from .ssp import SystemDescription, UnitDef
from .units import conversion, define, fmu_units, parameter_value, ssp_type, var_unit
from .writer import Connector, Element, Parameter, pack, ssd_document, ssv_document, write_if_changed


def write_system(desc: SystemDescription, dest: str | Path, sets: dict[str, Any], start: float, stop: float,
                 step: float) -> Path:
    """``desc`` (as the master runs it) with parameter values ``sets`` as the archive ``dest``;
    read back and schema-checked before it replaces ``dest``."""
    dest = Path(dest)
    if dest.suffix.lower() != ".ssp":
        raise CosimError(f"--write-ssp {dest}: the archive's name must end in .ssp")
    with tempfile.TemporaryDirectory(prefix="mwip_write_ssp_") as tmp:
        root, fmus = Path(tmp), Path(tmp) / "fmus"
        (root / "resources").mkdir()
        fmus.mkdir()
        elements, defs, names = [], {}, set()
        for name, comp in desc.components.items():
            md = model_description(comp.source, f"component {name!r}")
            fdefs = fmu_units(md)
            file = comp.source.name if comp.source.name not in names else f"{name}_{comp.source.name}"
            names.add(file)
            shutil.copyfile(comp.source, fmus / file)
            conns = []
            for c in comp.connectors.values():
                conns.append(Connector(c.name, c.kind, c.type, c.unit))
                d = define(c.unit, fdefs) if c.unit else None
                if d is not None:
                    defs.setdefault(c.unit, d)
            ssv = f"resources/{name}_parameters.ssv"
            params = _parameters(desc, name, md, fdefs, sets)
            if params:
                write_if_changed(ssv_document(f"{name}_parameters", f"the parameters of {name!r} as run", params),
                                 root / ssv)
            elements.append(Element(name, f"resources/{file}", conns, [ssv] if params else []))
        connections = [_connection(desc, x, defs) for x in desc.connections]
        swapped = ", ".join(f"{n} = {c.source.name}" for n, c in desc.components.items())
        tree = ssd_document(desc.name, f"{desc.name} as run by mwip-fmi ({swapped})",
                            "written by mwip-fmi run (option write-ssp)", elements, connections, step, stop, start, defs)
        write_if_changed(tree, root / "SystemStructure.ssd")
        try:
            return pack(root / "SystemStructure.ssd", fmus, dest)
        except SSPError as e:
            raise CosimError(f"--write-ssp {dest}: the archive written does not read back ({e}); please report this") \
                from None


def _connection(desc: SystemDescription, x: Any, defs: dict[str, UnitDef]) -> tuple:
    """A connection to write: four names, plus factor and offset when the SSP tool's own unit
    conversion (between the connectors' declared units) would not give the same values."""
    a = desc.components[x.start_element].connectors[x.start_connector]
    b = desc.components[x.end_element].connectors[x.end_connector]
    names = (x.start_element, x.start_connector, x.end_element, x.end_connector)
    implicit = (1.0, 0.0)
    if a.unit and b.unit and a.unit != b.unit and a.unit in defs and b.unit in defs:
        implicit = conversion(defs[a.unit], defs[b.unit])
    if implicit == (x.factor, x.offset):
        return names
    return (*names, x.factor, x.offset)


def _parameters(desc: SystemDescription, name: str, md: Any, fdefs: dict[str, UnitDef],
                sets: dict[str, Any]) -> list[Parameter]:
    """The values the master gives component ``name``: bound ones its FMU has, then ``--set``."""
    fvars = {v.name: v for v in md.modelVariables}
    values: dict[str, Any] = {}
    where = f"{desc.label}: component {name!r}"
    for pname, p in desc.parameters(name).items():
        if pname in fvars:
            values[pname] = parameter_value(p, fvars[pname], fdefs, where)
    for key, value in sets.items():
        comp, _, var = key.partition(".")
        if comp == name and var in fvars:
            values[var] = value
    out = []
    for pname, value in values.items():
        kind = ssp_type(fvars[pname])
        kind = "Integer" if kind == "Enumeration" else kind
        cast = {"Real": float, "Integer": int, "Boolean": lambda v: str(v).strip().lower() in ("true", "1"),
                "String": str}[kind]
        out.append(Parameter(pname, kind, cast(value), var_unit(fvars[pname]) if kind == "Real" and
                             _plain(var_unit(fvars[pname])) else None))
    return out


def _plain(unit: str | None) -> bool:
    """A unit the .ssv can define as a product of SI base units (others are left to the FMU's own)."""
    from .si import base_units

    try:
        base_units(unit or "")
        return bool(unit)
    except ValueError:
        return False
