"""Swap in an FMU with other names and units: ``--map th_b=theta_deg`` (or a mapping file).

A mapping says, for a swapped component, which variable of the new FMU stands for each of the
SSD's connectors (``ours -> theirs``).  Applied to a system it gives the system the master runs:
the component's connectors renamed to theirs, every connection kept with the unit conversion
between the two ends (from the FMUs' UnitDefinitions, the SSD's Units, or a unit the mapping
gives for a variable whose FMU declares none) as its factor and offset.  Refused, with both sides
named: a name unknown on either side, a causality or type that differs, units of different
dimensions or with no definition, an output of ours that feeds another component but has no
counterpart, and an input of theirs that nothing feeds (a forgotten measurement) and that no
``--set`` gives a value.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .archive import model_description
from .errors import CosimError
from .names import did_you_mean, with_article as _a
from .ssp import Component, Connection, Connector, SystemDescription, UnitDef
from .units import conversion, define, fmu_units, ssp_type, var_unit


@dataclass(frozen=True)
class Target:
    """Their variable for one of our connectors; ``unit``: its unit when their FMU declares none."""

    name: str
    unit: str | None = None

    def __str__(self) -> str:
        return self.name + (f"[{self.unit}]" if self.unit else "")


Mapping = dict[str, dict[str, Target]]
"""component -> our connector -> their variable."""

_ITEM = re.compile(r"^\s*(?:(?P<comp>[A-Za-z_][\w]*)\.)?(?P<ours>[^=.\s][^=]*?)\s*=\s*(?P<theirs>[^\[\]=]+?)"
                   r"\s*(?:\[(?P<unit>[^\[\]]+)\])?\s*$")


def parse_maps(items: list[str] | dict[str, Any] | None, files: list[str | Path] | None,
               swapped: list[str]) -> Mapping:
    """``--map [COMP.]OURS=THEIRS[UNIT]`` items and ``--map-file`` files -> a Mapping.

    Without ``COMP.`` an item belongs to the one swapped component (with two or more, the
    component must be named).  A file is TOML (``.toml``) or JSON: ``{"controller": {"th_b":
    "theta_deg", "tau": {"name": "u", "unit": "N.m"}}}``, or without the component level when one
    component is swapped.  A name mapped twice is an error."""
    out: Mapping = {}
    for f in files or []:
        for comp, table in _read_file(Path(f), swapped).items():
            for ours, value in table.items():
                _add(out, comp, ours, _target(value, f"--map-file {f}: {comp}.{ours}"), f"--map-file {f}")
    if isinstance(items, dict):
        items = [f"{k}={v}" for k, v in items.items()]
    if isinstance(items, str):
        raise CosimError(f"--map: expected a list of OURS=THEIRS strings, not the string {items!r}")
    for item in items or []:
        m = _ITEM.match(item) if isinstance(item, str) else None
        if m is None:
            raise CosimError(f"--map {item!r}: expected [COMPONENT.]OURS=THEIRS or OURS=THEIRS[UNIT], "
                             "e.g. th_b=theta_deg or th_b=theta_deg[deg]")
        comp = m["comp"] or _only(swapped, f"--map {item}")
        _add(out, comp, m["ours"], Target(m["theirs"], m["unit"]), "--map")
    for comp in out:
        if comp not in swapped:
            raise CosimError(f"--map {comp}.*: component {comp!r} is not swapped; a mapping renames the "
                             f"connectors of a swapped FMU: add --swap {comp}=THEIR.fmu"
                             + (f" (swapped: {', '.join(swapped)})" if swapped else ""))
    return out


def _only(swapped: list[str], what: str) -> str:
    if len(swapped) != 1:
        raise CosimError(f"{what}: say which swapped component it is for, COMPONENT.OURS=THEIRS"
                         + (f" (swapped: {', '.join(swapped)})" if swapped else "; and swap it with --swap"))
    return swapped[0]


def _add(out: Mapping, comp: str, ours: str, target: Target, what: str) -> None:
    table = out.setdefault(comp, {})
    if ours in table and table[ours] != target:
        raise CosimError(f"{what}: {comp}.{ours} is mapped twice ({table[ours]} and {target})")
    table[ours] = target


def _target(value: Any, what: str) -> Target:
    if isinstance(value, str) and value.strip():
        return Target(value.strip())
    if isinstance(value, dict) and isinstance(value.get("name"), str) and set(value) <= {"name", "unit"} \
            and isinstance(value.get("unit", ""), str):
        return Target(value["name"].strip(), value.get("unit") or None)
    raise CosimError(f"{what}: expected their variable's name, or {{name = ..., unit = ...}}, not {value!r}")


def _read_file(path: Path, swapped: list[str]) -> dict[str, dict[str, Any]]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise CosimError(f"--map-file {path}: cannot read it ({e.strerror or e})") from None
    try:
        if path.suffix.lower() == ".toml":
            try:
                import tomllib
            except ImportError:  # Python 3.10
                import tomli as tomllib  # type: ignore[no-redef]
            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except ValueError as e:  # tomllib.TOMLDecodeError and json.JSONDecodeError are ValueErrors
        raise CosimError(f"--map-file {path}: not valid {'TOML' if path.suffix.lower() == '.toml' else 'JSON'}: "
                         f"{e}") from None
    if not isinstance(data, dict) or not data:
        raise CosimError(f"--map-file {path}: expected a table of OURS = THEIRS (per component)")
    if all(isinstance(v, dict) and "name" not in v for v in data.values()):
        return data  # {component: {ours: theirs}}
    return {_only(swapped, f"--map-file {path}"): data}


@dataclass
class Mapped:
    """What a mapping did: the system to run and, for the results' JSON and the messages, the
    conversions applied and the connections dropped (a measurement their FMU does not take)."""

    system: SystemDescription
    maps: Mapping
    conversions: list[dict[str, Any]]
    dropped: list[str]
    units: dict[str, UnitDef]  # every unit a converted connector uses, for a written SSD's Units


def apply(desc: SystemDescription, swaps: dict[str, Path], maps: Mapping, sets: dict[str, Any]) -> Mapped:
    """``desc`` with each mapped component's FMU swapped and its connectors renamed (see the module)."""
    components = dict(desc.components)
    connections = list(desc.connections)
    conversions: list[dict[str, Any]] = []
    dropped: list[str] = []
    used_units: dict[str, UnitDef] = {}
    ssd_units = desc_units(desc)
    peer_defs: dict[str, dict[str, UnitDef]] = {}
    for comp, table in maps.items():
        fmu = swaps[comp]
        md = model_description(fmu, f"--swap {comp}={fmu}")
        theirs = {v.name: v for v in md.modelVariables}
        defs = fmu_units(md)
        ours = desc.components[comp].connectors
        where = f"--swap {comp}={fmu.name}"
        for name, t in table.items():
            _check_pair(desc, comp, fmu, ours, theirs, name, t)
        renamed: dict[str, Connector] = {}
        new_conns: list[Connection] = []
        for x in connections:
            if comp not in (x.start_element, x.end_element):
                new_conns.append(x)
                continue
            mine_is_end = x.end_element == comp
            cname = x.end_connector if mine_is_end else x.start_connector
            t = table.get(cname) or (Target(cname) if cname in theirs else None)
            if t is not None and cname not in table:  # the same name on both sides: checked as a mapping
                _check_pair(desc, comp, fmu, ours, theirs, cname, t)
            if t is None:
                if mine_is_end:  # a measurement their FMU has no input for: not fed
                    dropped.append(str(x))
                    continue
                outs = [v.name for v in md.modelVariables if v.causality == "output"]
                raise CosimError(f"{where}: {x.end_element}.{x.end_connector} is fed by {comp}.{cname}, which "
                                 f"has no counterpart in {fmu.name}: map it with --map {cname}=NAME, NAME one of "
                                 f"its outputs ({', '.join(outs) or 'none'})")
            v = theirs[t.name]
            unit = _their_unit(v, t, where, cname)
            renamed[t.name] = Connector(t.name, v.causality, ssp_type(v), var_unit(v))  # as the FMU declares
            peer = x.start_element if mine_is_end else x.end_element
            other = components[peer].connectors[x.start_connector if mine_is_end else x.end_connector]
            if peer not in peer_defs:  # (a peer swapped and mapped before is seen with its new names)
                peer_defs[peer] = fmu_units(model_description(components[peer].source, f"component {peer!r}"))
            # a peer connector without a unit (a unitless gain) was joined to our connector unconverted: it
            # takes values in our connector's unit, so their variable is converted to that
            other_unit = other.unit or (ours[cname].unit if cname in ours else None)
            ends = [(other_unit, (peer_defs[peer], ssd_units)), (unit, (defs, ssd_units))]
            (src_unit, src_defs), (dst_unit, dst_defs) = ends if mine_is_end else ends[::-1]
            factor, offset, defined = _convert(src_unit, dst_unit, src_defs, dst_defs, x, comp, t.name, where)
            used_units.update(defined)
            new = Connection(x.start_element, x.start_connector if mine_is_end else t.name, x.end_element,
                             t.name if mine_is_end else x.end_connector, factor, offset)
            if new.linear:
                conversions.append({"connection": str(new), "from": src_unit, "to": dst_unit,
                                    "factor": factor, "offset": offset, "unit_from_mapping": unit != var_unit(v)})
            new_conns.append(new)
        feeds: dict[str, list[str]] = {}
        for x in new_conns:
            if x.end_element == comp:
                feeds.setdefault(x.end_connector, []).append(f"{x.start_element}.{x.start_connector}")
        twice = {k: v for k, v in feeds.items() if len(v) > 1}
        if twice:
            k, v = next(iter(twice.items()))
            raise CosimError(f"{where}: input {k} of {fmu.name} would be fed twice, by {' and '.join(v)}: map "
                             "one of our connectors to it, not two")
        fed = set(feeds)
        loose = [v.name for v in md.modelVariables  # a measurement forgotten: continuous Real inputs
                 if v.causality == "input" and ssp_type(v) == "Real" and v.variability == "continuous"
                 and v.name not in fed and f"{comp}.{v.name}" not in sets]
        if loose:
            hint = ", ".join(f"--map OURS={n}" for n in loose[:2])
            raise CosimError(f"{where}: input{'s' if len(loose) > 1 else ''} {', '.join(loose)} of {fmu.name} "
                             f"{'are' if len(loose) > 1 else 'is'} fed by no connection of {desc.label} (ours: "
                             f"{', '.join(n for n, c in ours.items() if c.kind == 'input') or 'none'}): map "
                             f"one of our connectors to {'each' if len(loose) > 1 else 'it'} ({hint}) or give "
                             f"{'them values' if len(loose) > 1 else 'it a value'} (--set {comp}.{loose[0]}=VALUE)")
        connections = new_conns
        components[comp] = Component(comp, fmu, renamed, desc.components[comp].bindings)
    system = replace(desc, components=components, connections=connections)
    return Mapped(system, maps, conversions, dropped, used_units)


def desc_units(desc: SystemDescription) -> dict[str, UnitDef | None]:
    """The SSD's own ``ssd:Units`` (read again: the reader keeps only the factors it derived)."""
    from .archive import parse_xml
    from .ssp import NS, _unit_def

    root = parse_xml(desc.ssd_path, desc.ssd_path.name, "the system structure description")
    return {u.get("name"): _unit_def(u) for u in root.findall("ssd:Units/ssc:Unit", NS)}


def _check_pair(desc: SystemDescription, comp: str, fmu: Path, ours: dict[str, Connector], theirs: dict[str, Any],
                name: str, t: Target) -> None:
    """One ``--map`` item: both names exist, same causality and type."""
    item = f"--map {comp}.{name}={t}"
    if name not in ours:
        raise CosimError(f"{item}: component {comp!r} of {desc.label} has no connector {name!r}"
                         f"{did_you_mean(name, ours)}; its connectors: {', '.join(ours)}")
    if t.name not in theirs:
        known = [n for n, v in theirs.items() if v.causality in ("input", "output")]
        raise CosimError(f"{item}: {fmu.name} has no variable {t.name!r}{did_you_mean(t.name, known)}; its "
                         f"inputs and outputs: {', '.join(known) or 'none'}")
    v, c = theirs[t.name], ours[name]
    if v.causality != c.kind:
        raise CosimError(f"{item}: our {name} is {_a(c.kind)} of {comp!r} but {t.name} is {_a(v.causality)} "
                         f"of {fmu.name}")
    if ssp_type(v) != c.type:
        raise CosimError(f"{item}: our {name} is {c.type} but {t.name} of {fmu.name} is {v.type}")


def _their_unit(v: Any, t: Target, where: str, ours: str) -> str | None:
    declared = var_unit(v)
    if t.unit and declared and t.unit != declared:
        raise CosimError(f"{where}: --map {ours}={t} gives unit {t.unit!r}, but the FMU declares {t.name} in "
                         f"{declared!r}; leave the unit out (the declared one is used)")
    return declared or t.unit


def _convert(src: str | None, dst: str | None, src_defs: tuple[dict[str, Any], ...],
             dst_defs: tuple[dict[str, Any], ...], x: Connection, comp: str, their_name: str, where: str) -> tuple[float, float, dict[str, UnitDef]]:
    """factor, offset (dst = factor * src + offset) between two connectors' units, and their definitions."""
    if (src or "1") == (dst or "1"):
        return 1.0, 0.0, {}
    side = f"{x.start_element}.{x.start_connector} -> {x.end_element}.{x.end_connector} (their {their_name})"
    if not src or not dst:
        missing = their_name if (x.end_element == comp and not dst) or (x.start_element == comp and not src) \
            else "ours"
        has = dst or src
        raise CosimError(f"{where}: {side} joins unit {has!r} and no unit ({missing} declares none): give its unit "
                         f"in the mapping, e.g. --map {x.end_connector if x.end_element == comp else x.start_connector}"
                         f"={their_name}[{has}] if it is in {has}")
    a, b = define(src, *src_defs), define(dst, *dst_defs)
    for unit, d in ((src, a), (dst, b)):
        if d is None:
            raise CosimError(f"{where}: {side}: unit {unit!r} is defined neither by the FMUs' UnitDefinitions nor the "
                             "SSD's Units, and is no product of SI base units")
    try:
        factor, offset = conversion(a, b)
    except ValueError:
        raise CosimError(f"{where}: {side} joins {src!r} and {dst!r}, units of different dimensions") from None
    return factor, offset, {src: a, dst: b}



def notes(settings: dict[str, Any]) -> list[str]:
    """What ``mwip-fmi run`` says about a mapping: the conversions, the connections left out, the archive."""
    out = [f"converted: {c['connection']}: {c['from']} -> {c['to']} (x {c['factor']:.10g}"
           + (f" {c['offset']:+.10g})" if c["offset"] else ")") for c in settings.get("conversions", [])]
    out += [f"note: not connected (the swapped FMU has no input for it): {c}"
            for c in settings.get("dropped_connections", [])]
    if settings.get("wrote_ssp"):
        out.append(f"wrote the system as run: {settings['wrote_ssp']}")
    return out
