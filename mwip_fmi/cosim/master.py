"""Fixed-step co-simulation master over fmpy for any flat SSP system.

Algorithms (``algorithm=``):

* ``"gauss-seidel"`` (default): at each communication point t_k the components are
  visited in dependency order (a component whose outputs depend directly on its
  inputs comes after the components feeding it); each gets its inputs from values
  already exchanged at t_k, then all step over [t_k, t_k + h).  For plant + controller
  this is the zero-delay sample and hold of the reference simulator.
* ``"jacobi"``: all outputs are read first, then all inputs are set; a direct-
  feedthrough controller therefore sees the measurement of t_(k-1): one step of delay.

Before the loop both do one Gauss-Seidel exchange at the start time (the initial
exchange), so the first applied torque is consistent with the initial state.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..results import SimResult
from .component import FmuComponent
from .errors import CosimError, SSPError
from .ssp import SystemDescription, read_system

ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass
class _Node:
    comp: FmuComponent
    out_names: list[str]
    in_names: list[str]  # all inputs, recorded
    get_out: Callable[[], list[float]]
    get_in: Callable[[], list[float]]
    wired: list[tuple[str, int]]  # for each connected real input: (source component, output index)
    set_wired: Callable[[list[float]], None] | None
    values: list[float]
    wired_names: list[str] = field(default_factory=list)


def parse_assignments(items: list[str] | dict[str, Any] | None, what: str) -> dict[str, Any]:
    """``["plant.alpha=0.1", ...]`` -> ``{"plant.alpha": "0.1"}`` with a clear error on bad syntax."""
    if not items:
        return {}
    if isinstance(items, dict):
        return dict(items)
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise CosimError(f"{what} {item!r}: expected NAME=VALUE")
        out[key.strip()] = value.strip()
    return out


def run(system: str | Path | SystemDescription, *, start: float | None = None, stop: float | None = None,
        step: float | None = None, algorithm: str = "gauss-seidel",
        set: list[str] | dict[str, Any] | None = None, swap: list[str] | dict[str, Any] | None = None,
        ssv: list[str] | None = None, initial_exchange: bool = True,
        progress: bool | None = None) -> SimResult:
    """Run an SSP system and return every output and input at every communication point.

    ``set`` overrides parameters (``"plant.alpha=0.0873"``); ``swap`` replaces a component's
    FMU (``"controller=build/fmus/MwipSMC2.fmu"``) when its connectors match; ``ssv`` binds
    extra parameter sets (``"plant=resources/slope_p5.ssv"``, a path inside the SSP or on
    disk) after the SSD's own bindings.  Precedence: the component's SSD bindings < the
    system's < ``ssv`` < ``set``.
    ``initial_exchange=False`` skips the exchange at the start time, so inputs start from
    their start values (what libcosim does).  A run that
    stops early (a fall, an FMU error) returns the rows recorded so far with
    ``status`` and ``message`` saying when and why.
    """
    if algorithm not in ALGORITHMS:
        raise CosimError(f"algorithm {algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    desc = system if isinstance(system, SystemDescription) else read_system(system)
    sets = parse_assignments(set, "--set")
    swaps = {k: Path(v) for k, v in parse_assignments(swap, "--swap").items()}
    t0 = desc.start_time if start is None else float(start)
    t1 = desc.stop_time if stop is None else float(stop)
    h = desc.step_size if step is None else float(step)
    if t1 is None:
        raise CosimError(f"{desc.label}: no stop time in the DefaultExperiment; pass stop=")
    if h is None:
        raise CosimError(f"{desc.label}: no step size annotation; pass step=")
    if not (math.isfinite(h) and h > 0):
        raise CosimError(f"communication step {h!r} must be finite and > 0")
    if not t1 > t0:
        raise CosimError(f"stop time {t1!r} must be greater than start time {t0!r}")
    n_steps = int(round((t1 - t0) / h))
    if abs(n_steps * h - (t1 - t0)) > 1e-9 * max(1.0, abs(t1)):
        raise CosimError(f"(stop - start) = {t1 - t0!r} s is not a whole number of steps of {h!r} s")
    desc.extra_bindings = {}  # a description reused for another run starts clean
    _bind_extra(desc, parse_assignments(ssv, "--ssv"))
    for name in swaps:
        if name not in desc.components:
            raise CosimError(f"--swap {name}=...: no component {name!r} in {desc.label}; "
                             f"components: {', '.join(desc.components)}")
    for key in sets:
        comp = key.partition(".")[0]
        if comp not in desc.components or "." not in key:
            raise CosimError(f"--set {key}: expected COMPONENT.PARAMETER with COMPONENT one of "
                             f"{', '.join(desc.components)}")
    comps: dict[str, FmuComponent] = {}
    settings: dict[str, Any] = dict(system=str(desc.label), start=t0, stop=t1, step=h,
                                    algorithm=algorithm, sets=sets, swaps={k: str(v) for k, v in swaps.items()},
                                    dropped_parameters={})
    try:
        for name, cd in desc.components.items():
            comps[name] = FmuComponent(name, swaps.get(name, cd.source), start_time=t0)
            _check_connectors(desc, name, comps[name], swapped=name in swaps)
            _apply_parameters(desc, name, comps[name], sets, settings, swapped=name in swaps)
        for c in comps.values():
            c.initialize()
        nodes = _wire(desc, comps)
        order = _order(nodes) if algorithm == "gauss-seidel" else list(nodes)
        settings["initial_exchange"] = initial_exchange
        return _loop(nodes, order, algorithm, t0, h, n_steps, settings, progress, initial_exchange)
    finally:
        for c in comps.values():
            c.free()
        if desc.workdir is not None and not isinstance(system, SystemDescription):
            desc.workdir.cleanup()


def _bind_extra(desc: SystemDescription, extra: dict[str, Any]) -> None:
    from .ssp import read_ssv

    for name, file in extra.items():
        if name not in desc.components:
            raise CosimError(f"--ssv {name}=...: no component {name!r} in {desc.label}")
        for f in str(file).split(","):
            path = desc.ssd_path.parent / f
            path = path if path.exists() else Path(f)
            if not path.exists():
                raise CosimError(f"--ssv {name}={f}: no such parameter set (neither in the SSP nor on disk)")
            read_ssv(path)
            desc.extra_bindings.setdefault(name, []).append(path)


def _check_connectors(desc: SystemDescription, name: str, comp: FmuComponent, swapped: bool) -> None:
    where = (f"--swap {name}={comp.path}: the FMU does not match the connectors of component {name!r}"
             if swapped else f"{desc.label}: component {name!r}")
    used = {c.end_connector for c in desc.connections if c.end_element == name} | \
           {c.start_connector for c in desc.connections if c.start_element == name}
    for cname, conn in desc.components[name].connectors.items():
        if cname not in comp.vars:
            if swapped and cname not in used:
                continue
            raise (CosimError if swapped else SSPError)(
                f"{where}: connector {cname!r} does not exist in {comp.path.name}")
        v = comp.vars[cname]
        if conn.kind in ("input", "output") and v.causality != conn.kind:
            raise (CosimError if swapped else SSPError)(
                f"{where}: connector {cname!r} is declared {conn.kind} but is {v.causality} in {comp.path.name}")
        if conn.type != comp.types[cname]:
            raise (CosimError if swapped else SSPError)(
                f"{where}: connector {cname!r} is declared {conn.type} but is {v.type} in {comp.path.name}")


def _apply_parameters(desc: SystemDescription, name: str, comp: FmuComponent, sets: dict[str, Any],
                      settings: dict[str, Any], swapped: bool) -> None:
    dropped = []
    for pname, p in desc.parameters(name).items():
        if pname not in comp.vars:
            if swapped:  # the bindings were written for the FMU that was swapped out
                dropped.append(pname)
                continue
            raise SSPError(f"{desc.label}: parameter {pname!r} bound to component {name!r} "
                           f"does not exist in {comp.path.name}")
        comp.set(pname, p.value)
    if dropped:
        settings["dropped_parameters"][name] = dropped
    if swapped:
        from fmpy import read_model_description

        old = read_model_description(str(desc.components[name].source), validate=False)
        old_inputs = {v.name for v in old.modelVariables if v.causality == "input"}
        loose = [i for i in comp.inputs if i not in old_inputs]  # inputs the SSD never had to feed
        if loose:
            settings.setdefault("unconnected_inputs", {})[name] = loose
    for key, value in sets.items():
        cname, _, var = key.partition(".")
        if cname != name:
            continue
        if var not in comp.vars:
            raise CosimError(f"--set {key}: component {name!r} ({comp.path.name}) has no variable {var!r}")
        if comp.vars[var].causality not in ("parameter", "input"):
            raise CosimError(f"--set {key}: {var!r} is an {comp.vars[var].causality}, not a parameter or input")
        comp.set(var, value)


def _wire(desc: SystemDescription, comps: dict[str, FmuComponent]) -> dict[str, _Node]:
    nodes: dict[str, _Node] = {}
    for name, c in comps.items():
        nodes[name] = _Node(c, list(c.outputs), list(c.inputs), c.getter(c.outputs), c.getter(c.inputs),
                            [], None, [])
    for name, node in nodes.items():
        ins = [x for x in desc.connections if x.end_element == name]
        names = []
        for x in ins:
            src = nodes[x.start_element]
            if x.start_connector not in src.out_names:
                raise SSPError(f"{desc.label}: connection {x}: {x.start_connector!r} is not an output "
                               f"of {src.comp.path.name}")
            node.wired.append((x.start_element, src.out_names.index(x.start_connector)))
            names.append(x.end_connector)
        node.set_wired = node.comp.setter(names) if names else None
        node.wired_names = names
    return nodes


def _order(nodes: dict[str, _Node]) -> list[str]:
    """Dependency order for Gauss-Seidel; an algebraic loop is an error."""
    needs: dict[str, set[str]] = {}
    for name, node in nodes.items():
        direct = set()
        for in_name, (src, _) in zip(node.wired_names, node.wired):
            if any(in_name in deps for deps in node.comp.feedthrough.values()):
                direct.add(src)
        needs[name] = direct - {name}
    order: list[str] = []
    while len(order) < len(nodes):
        ready = [n for n in nodes if n not in order and needs[n] <= set(order)]
        if not ready:
            rest = [n for n in nodes if n not in order]
            raise CosimError(f"algebraic loop between components {', '.join(rest)}: every one has "
                             "direct feedthrough; use algorithm='jacobi'")
        order += ready
    return order


def _exchange(nodes: dict[str, _Node], names: list[str]) -> None:
    """Gauss-Seidel sweep in ``names`` order, then hand the newest values to every input
    (inputs of components earlier in the order are fed by outputs computed after them)."""
    for name in names:
        _feed(nodes, nodes[name])
        nodes[name].values = nodes[name].get_out()
    for node in nodes.values():
        _feed(nodes, node)


def _feed(nodes: dict[str, _Node], node: _Node) -> None:
    if node.set_wired is not None:
        node.set_wired([nodes[src].values[i] for src, i in node.wired])


def _loop(nodes: dict[str, _Node], order: list[str], algorithm: str, t0: float, h: float, n_steps: int,
          settings: dict[str, Any], progress: bool | None, initial_exchange: bool) -> SimResult:
    columns = ["time"]
    for name, node in nodes.items():
        columns += [f"{name}.{v}" for v in node.out_names] + [f"{name}.{v}" for v in node.in_names]
    data = np.full((n_steps + 2, len(columns)), np.nan)
    gs = _order(nodes) if algorithm == "jacobi" else order
    for node in nodes.values():
        node.values = node.get_out()
    if initial_exchange:
        _exchange(nodes, gs)
    bar = _progress(n_steps, progress)
    status, message, rows = "completed", "", 0
    names = list(nodes)
    for k in range(n_steps + 1):
        t = t0 + k * h
        if algorithm == "jacobi":
            for node in nodes.values():
                node.values = node.get_out()
            for node in nodes.values():
                _feed(nodes, node)
        else:
            _exchange(nodes, order)
        row = [t]
        for node in nodes.values():
            row += node.values
            row += node.get_in()
        data[rows] = row
        rows += 1
        if k == n_steps:
            break
        for name in names:
            ok, msg = nodes[name].comp.do_step(t, h)
            if not ok:
                status, message = _stopped(nodes, name, msg, t + h, data, rows, columns)
                rows += 1
                break
        if status != "completed":
            break
        if bar is not None and k % 200 == 0:
            bar.update(min(200, n_steps - bar.n))
    if bar is not None:
        bar.close()
    result = SimResult(_structured(columns, data[:rows]), status, float(data[rows - 1, 0]), message, settings)
    return result


def _stopped(nodes: dict[str, _Node], name: str, msg: str, t: float, data: np.ndarray, row: int,
             columns: list[str]) -> tuple[str, str]:
    """Record the failing component's outputs at the time it reached; say why it stopped."""
    node = nodes[name]
    data[row, 0] = t
    try:
        values = node.get_out()
    except CosimError:
        values = [math.nan] * len(node.out_names)
    start = columns.index(f"{name}.{node.out_names[0]}") if node.out_names else 0
    data[row, start:start + len(values)] = values
    fallen = "fallen" in node.out_names and values[node.out_names.index("fallen")] == 1.0
    status = "fallen" if fallen else "error"
    return status, f"{msg} (in the step from t = {data[row - 1, 0]:.9g} s to {t:.9g} s; the run stopped there)"


def _structured(columns: list[str], data: np.ndarray) -> np.ndarray:
    arr = np.empty(len(data), dtype=np.dtype([(c, np.float64) for c in columns]))
    for i, c in enumerate(columns):
        arr[c] = data[:, i]
    return arr


def _progress(n_steps: int, progress: bool | None):
    if progress is False:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=n_steps, unit="step", delay=2.0, mininterval=0.5, file=sys.stderr,
                disable=None if progress is None else not progress, leave=False)
