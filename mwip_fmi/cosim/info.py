"""``mwip-fmi info``: what an SSP system contains, in words."""
from __future__ import annotations

from pathlib import Path

from .ssp import SystemDescription, read_system


def describe(path: str | Path | SystemDescription) -> str:
    """Components, connectors, connections, default experiment and every parameter with its
    value, unit and where the value comes from (an .ssv file or the FMU's start value)."""
    from fmpy import read_model_description

    desc = path if isinstance(path, SystemDescription) else read_system(path)
    lines = [f"system {desc.name} ({desc.ssd_path.name})",
             f"default experiment: start {desc.start_time:g} s, stop {desc.stop_time} s, step {desc.step_size} s",
             "", "components:"]
    for name, comp in desc.components.items():
        md = read_model_description(str(comp.source), validate=False)
        lines.append(f"  {name}: {comp.source.name} (FMI {md.fmiVersion}, {len(md.modelVariables)} variables)"
                     f" - {md.description or ''}")
        for c in comp.connectors.values():
            lines.append(f"    {c.kind:<6} {c.name:<12} {c.type:<7} {c.unit or ''}")
    lines += ["", "connections:"] + [f"  {c}" for c in desc.connections]
    lines += ["", "parameters (value, unit, source):"]
    for name, comp in desc.components.items():
        md = read_model_description(str(comp.source), validate=False)
        bound = {}
        for ssv in comp.bindings:
            for p in desc.parameters_from(ssv):
                bound[p.name] = (p.value, ssv.name)
        prefix = name + "."
        for ssv in desc.system_bindings:
            for p in desc.parameters_from(ssv):
                if p.name.startswith(prefix):
                    bound[p.name[len(prefix):]] = (p.value, f"{ssv.name} (system)")
        for v in md.modelVariables:
            if v.causality != "parameter":
                continue
            value, source = bound.get(v.name, (v.start, "FMU start value"))
            unit = v.unit or v.declaredType and v.declaredType.unit or ""
            lines.append(f"  {name + '.' + v.name:<26} {value!s:<22} {unit:<14} {source}")
    if desc.workdir is not None and not isinstance(path, SystemDescription):
        desc.workdir.cleanup()
    return "\n".join(lines)
