"""Generate the project's SSP sources (``ssp/*.ssd``, ``ssp/resources/*.ssv``) and pack ``.ssp``.

Everything is derived from the parameter specs and the FMU interface tables, so the
SSP files can never disagree with the FMUs.  ``ssp/`` in the repository holds the
generated sources (a test checks they are current); ``mwip-fmi build`` packs them
with the FMUs into ``build/ssp/*.ssp``.
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Any

from lxml import etree

from ..fmu.interface import MEASURED, Var, variables
from ..fmu.units import base_units
from ..params import (NOMINAL, SPECS, DisturbanceParams, LQRParams, PlantParams, SMC1Params,
                      SMC2Params)
from ..readings import parameter_sets as reading_sets
from .ssp import NS

FMU_FILES = {"plant": "MwipPlant.fmu", "smc1": "MwipSMC1.fmu", "smc2": "MwipSMC2.fmu", "lqr": "MwipLQR.fmu"}
STEP = 1e-3
STOP = 20.0


def _deg(d: float) -> float:
    return math.radians(d)


def parameter_sets() -> dict[str, tuple[str, dict[str, Any]]]:
    """name -> (description, {parameter: value}) for every .ssv file."""
    plant_names = PlantParams.names()
    body = ("m_b", "I_b")
    nominal_ctrl = {n: getattr(NOMINAL, n) for n in plant_names if n != "alpha"}
    dist_on = DisturbanceParams().as_dict()
    return {
        "plant_actual": ("actual plant: Table I, Table II 'actual', mean damping (Table III)",
                         {n: getattr(PlantParams(), n) for n in plant_names if n != "alpha"}),
        "plant_nominal": ("plant with the nominal body of Table II (what the controllers assume)",
                          {n: getattr(NOMINAL, n) for n in body}),
        "slope_0": ("flat ground", {"alpha": 0.0}),
        "slope_p5": ("5 deg uphill", {"alpha": _deg(5.0)}),
        "slope_m5": ("5 deg downhill", {"alpha": _deg(-5.0)}),
        "disturbances_paper": ("Table III: D_w, D_b and tau1 drawn once per run; measurement noise "
                               "redrawn every 1 ms", dist_on),
        "disturbances_bias": ("Table III with the measurement noise drawn once per run (a constant bias)",
                              {**dist_on, "noise_period": 1e9}),
        "disturbances_off": ("no random quantities: mean damping, no noise, no tau1",
                             DisturbanceParams.OFF.as_dict()),
        "controller_nominal": ("nominal model of the controllers (Table I, Table II 'nominal')", nominal_ctrl),
        "smc1_lam1_5": ("SMC1 gains of Fig. 3: lam1 = 5, lam2 = 0.1", SMC1Params(lam1=5.0).as_dict()),
        "smc1_lam1_15": ("SMC1 gains of Fig. 3: lam1 = 15, lam2 = 0.1", SMC1Params(lam1=15.0).as_dict()),
        "smc2_paper": ("SMC2 gains of Fig. 5: mu1 = 1.5, mu2 = 0.01, mu3 = 0.05", SMC2Params().as_dict()),
        "lqr_default": ("LQR weights (the paper gives none; our documented defaults)", LQRParams().as_dict()),
        **reading_sets(),  # the readings of issue 12 (mwip_fmi.readings)
    }


SYSTEMS = {
    "plant_smc1": ("smc1", ["smc1_lam1_5"], "MWIP plant + SMC1 (Fig. 3/4 of Huang et al. 2010)"),
    "plant_smc2": ("smc2", ["smc2_paper"], "MWIP plant + SMC2 (Fig. 5 of Huang et al. 2010)"),
    "plant_lqr": ("lqr", ["lqr_default"], "MWIP plant + LQR baseline on the nominal linearisation"),
}
PLANT_BINDINGS = ["plant_actual", "slope_0", "disturbances_paper"]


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


def _units(parent: etree._Element, prefix: str, units: list[str]) -> None:
    if not units:
        return
    el = etree.SubElement(parent, _q(prefix, "Units"))
    for u in units:
        unit = etree.SubElement(el, _q("ssc", "Unit"), name=u)
        etree.SubElement(unit, _q("ssc", "BaseUnit"), {k: str(v) for k, v in base_units(u).items()})


def ssv_document(name: str, description: str, values: dict[str, Any]) -> etree._ElementTree:
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
                         version="1.0", name=name)
    root.append(etree.Comment(f" {description}; generated from mwip_fmi.params "))
    params = etree.SubElement(root, _q("ssv", "Parameters"))
    units = []
    for pname, value in values.items():
        spec = SPECS[pname]
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=pname)
        unit = spec.unit if spec.kind == "Real" else None
        _typed(p, "ssv", spec.kind, value, unit)
        if unit and unit != "1" and unit not in units:
            units.append(unit)
    _units(root, "ssv", units)
    return etree.ElementTree(root)


def _component(parent: etree._Element, name: str, kind: str, bindings: list[str],
               connected: set[str]) -> list[str]:
    """A component with its outputs and its *connected* inputs as connectors.

    Unconnected inputs (tau_ext, dth_w_ref) stay FMU inputs at their start values but are
    not declared: fmpy 0.3's ``simulate_ssp`` wires a declared input that has no connection
    to the source of the previous connection (a stale loop variable in
    ``fmpy.ssp.ssd.get_connections``).
    """
    comp = etree.SubElement(parent, _q("ssd", "Component"), name=name,
                            type="application/x-fmu-sharedlibrary", source=f"resources/{FMU_FILES[kind]}")
    conns = etree.SubElement(comp, _q("ssd", "Connectors"))
    units = []
    for v in variables(kind):
        if v.causality not in ("input", "output") or (v.causality == "input" and v.name not in connected):
            continue
        c = etree.SubElement(conns, _q("ssd", "Connector"), name=v.name, kind=v.causality)
        _typed(c, "ssc", v.kind, unit=v.unit if v.kind == "Real" else None)
        if v.kind == "Real" and v.unit and v.unit != "1" and v.unit not in units:
            units.append(v.unit)
    pb = etree.SubElement(comp, _q("ssd", "ParameterBindings"))
    for b in bindings:
        etree.SubElement(pb, _q("ssd", "ParameterBinding"), source=f"resources/{b}.ssv")
    return units


def ssd_document(system: str) -> etree._ElementTree:
    kind, gains, description = SYSTEMS[system]
    root = etree.Element(_q("ssd", "SystemStructureDescription"),
                         nsmap={k: NS[k] for k in ("ssd", "ssc", "oms", "osp")}, version="1.0", name=system)
    root.append(etree.Comment(f" {description}; generated from mwip_fmi (mwip-fmi generate-ssp) "))
    sys_el = etree.SubElement(root, _q("ssd", "System"), name=system, description=description)
    elements = etree.SubElement(sys_el, _q("ssd", "Elements"))
    units = _component(elements, "plant", "plant", PLANT_BINDINGS, {"tau"})
    for u in _component(elements, "controller", kind, gains + ["controller_nominal"], set(MEASURED)):
        if u not in units:
            units.append(u)
    connections = etree.SubElement(sys_el, _q("ssd", "Connections"))
    for name in MEASURED:
        etree.SubElement(connections, _q("ssd", "Connection"), startElement="plant",
                         startConnector=f"{name}_meas", endElement="controller", endConnector=name)
    etree.SubElement(connections, _q("ssd", "Connection"), startElement="controller", startConnector="tau",
                     endElement="plant", endConnector="tau")
    ann = etree.SubElement(etree.SubElement(sys_el, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                           type="org.openmodelica")
    info = etree.SubElement(etree.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    etree.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=repr(STEP),
                     absoluteTolerance="0.0001", relativeTolerance="0.0001")
    _units(root, "ssd", units)
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0", stopTime=repr(STOP))
    ann = etree.SubElement(etree.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                           type="com.opensimulationplatform")
    etree.SubElement(etree.SubElement(ann, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
                     baseStepSize=repr(STEP))
    return etree.ElementTree(root)


def _write(tree: etree._ElementTree, path: Path) -> bytes:
    data = etree.tostring(tree, pretty_print=True, xml_declaration=True, encoding="UTF-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_bytes() != data:
        path.write_bytes(data)
    return data


def generate_sources(folder: Path) -> list[Path]:
    """Write every .ssd and .ssv into ``folder`` (unchanged files are not touched)."""
    written = []
    for name, (description, values) in parameter_sets().items():
        path = folder / "resources" / f"{name}.ssv"
        _write(ssv_document(name, description, values), path)
        written.append(path)
    for system in SYSTEMS:
        path = folder / f"{system}.ssd"
        _write(ssd_document(system), path)
        written.append(path)
    return written


def pack(ssd: Path, fmu_dir: Path, dest: Path) -> Path:
    """``dest`` = SystemStructure.ssd + the FMUs and .ssv files it references."""
    from .ssp import read_system

    tree = etree.parse(str(ssd))
    sources = {c.get("source") for c in tree.getroot().iter(_q("ssd", "Component"))}
    # every parameter set travels in every archive, so any can be bound with --ssv
    bindings = {f"resources/{p.name}" for p in (ssd.parent / "resources").glob("*.ssv")}
    bindings |= {b.get("source") for b in tree.getroot().iter(_q("ssd", "ParameterBinding"))}
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(".ssp.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(ssd, "SystemStructure.ssd")
        for src in sorted(sources):
            z.write(fmu_dir / Path(src).name, src)
        for src in sorted(bindings):
            z.write(ssd.parent / src, src)
    read_system(tmp).workdir.cleanup()  # schema and consistency check before it replaces dest
    tmp.replace(dest)
    return dest
