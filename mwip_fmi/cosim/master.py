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
from pathlib import Path
from typing import Any

from .archive import model_description
from .component import ComponentPool, FmuComponent, kind_of, not_exchanged, refuse_not_exchanged
from .errors import CosimError, SSPError, UnknownVariable
from .names import did_you_mean
from .loop import InterruptFlag, Node, dependency_order, step_loop
from .results import SimResult
from .ssp import SystemDescription, read_ssv, read_system
from .units import check_unit, fmu_units, parameter_value, ssp_type, var_unit

ALGORITHMS = ("gauss-seidel", "jacobi")


def parse_assignments(items: list[str] | tuple[str, ...] | dict[str, Any] | None, what: str,
                      repeat: bool = False) -> dict[str, Any]:
    """``["plant.alpha=0.1", ...]`` -> ``{"plant.alpha": "0.1"}`` with a clear error on bad syntax.

    ``repeat``: a key may be given more than once; its values are kept in order as a list
    (``--ssv plant=a.ssv --ssv plant=b.ssv``).  Otherwise a repeated key is an error, since
    silently keeping the last one hides a mistake.
    """
    if not items:
        return {}
    if isinstance(items, dict):
        return {k: (list(v) if repeat and isinstance(v, (list, tuple)) else [v] if repeat else v)
                for k, v in items.items()}
    if isinstance(items, (str, bytes)):
        raise CosimError(f"{what}: expected a list of NAME=VALUE strings or a dict, not the string {items!r}")
    out: dict[str, Any] = {}
    for item in items:
        if not isinstance(item, str):
            raise CosimError(f"{what} {item!r}: expected a NAME=VALUE string")
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise CosimError(f"{what} {item!r}: expected NAME=VALUE")
        key, value = key.strip(), value.strip()
        if repeat:
            out.setdefault(key, []).append(value)
        elif key in out and out[key] != value:
            raise CosimError(f"{what} {key} is given twice ({out[key]!r} and {value!r})")
        else:
            out[key] = value
    return out


def parse_set_at(items: Any) -> list[tuple[float, str, Any]]:
    """``["5:controller.mu1=2", ...]`` (or ``(5.0, "controller.mu1", 2)`` tuples) -> ``[(5.0,
    "controller.mu1", "2"), ...]`` in time order, with a clear error on bad syntax."""
    if not items:
        return []
    if isinstance(items, (str, bytes, dict)):
        raise CosimError(f"--set-at: expected a list of TIME:COMPONENT.NAME=VALUE strings, not {items!r}")
    out = []
    for item in items:
        if isinstance(item, (tuple, list)) and len(item) == 3:
            t, key, value = item
        elif isinstance(item, str):
            when, sep, rest = item.partition(":")
            key, sep2, value = rest.partition("=")
            if not (sep and sep2 and when.strip() and key.strip() and value.strip()):
                raise CosimError(f"--set-at {item!r}: expected TIME:COMPONENT.NAME=VALUE, e.g. 5:controller.mu1=2")
            t, key, value = when.strip(), key.strip(), value.strip()
        else:
            raise CosimError(f"--set-at {item!r}: expected a TIME:COMPONENT.NAME=VALUE string or a "
                             "(time, name, value) tuple")
        out.append((_time(t, f"--set-at {key}: time"), str(key), value))
    return sorted(out, key=lambda x: x[0])


MAX_STEPS = 100_000_000
"""Communication steps of one run (1e5 s at 1 ms): beyond that a run is surely a typo."""


def run(system: str | Path | SystemDescription, *, start: float | None = None, stop: float | None = None,
        step: float | None = None, algorithm: str = "gauss-seidel",
        set: list[str] | dict[str, Any] | None = None, swap: list[str] | dict[str, Any] | None = None,
        ssv: list[str] | None = None, initial_exchange: bool = True,
        progress: bool | None = None, record_every: int = 1, pool: ComponentPool | None = None,
        set_at: list[str] | list[tuple[float, str, Any]] | None = None,
        map: list[str] | dict[str, Any] | None = None, map_file: list[str | Path] | None = None,
        write_ssp: str | Path | None = None) -> SimResult:
    """Run an SSP system and return every output and input at every communication point.

    The Python side of ``mwip-fmi run``.  Precedence of the parameter values: the component's
    SSD bindings < the system's < ``ssv`` < ``set``.

    Parameters
    ----------
    system
        An ``.ssp`` archive, an ``.ssd`` file, or a system read by
        [`read_system`][mwip_fmi.cosim.ssp.read_system].
    start, stop, step
        Start time, stop time and communication step (s); by default from the SSD (its
        DefaultExperiment and step annotation).
    algorithm
        ``"gauss-seidel"`` (the controller sees this step's measurement) or ``"jacobi"`` (the last
        step's: a one-step delay).
    set
        Parameter or input start values, ``["plant.alpha=0.0873"]`` or ``{"plant.alpha": 0.0873}``.
    swap
        Replacement FMUs by component, ``["controller=build/fmus/MwipSMC2.fmu"]``, taken when their
        connectors match.
    ssv
        Extra parameter sets bound after the SSD's own, ``["plant=resources/slope_p5.ssv"]`` (a
        path inside the SSP or on disk).
    initial_exchange
        ``False`` skips the exchange at the start time, so inputs start from their start values (a
        master that reads no outputs in Initialization Mode).
    progress
        A progress bar on stderr; ``None``: only for a terminal.
    record_every
        Keep every K-th communication point (and the last one); the loop itself is unchanged.
    pool
        A [`ComponentPool`][mwip_fmi.cosim.component.ComponentPool]: the FMU instances are taken
        from it (reset with fmi2Reset) and given back after the run, instead of loaded and freed.
    set_at
        Changes of a tunable parameter (a controller's gain) or an unconnected input during the
        run, ``["5:controller.mu1=2"]`` or ``[(5.0, "controller.mu1", 2.0)]``: set at the
        communication point t = 5 s, after the step into it and before its exchange, so the
        outputs of t = 5 s and the step from it use the new value.
    map, map_file
        Names (and units) of a swapped FMU that differ from the SSD's connectors, ``["th_b=theta_deg"]``
        (``[COMPONENT.]OURS=THEIRS[UNIT]``) and TOML/JSON files of them (``mwip_fmi.cosim.mapping``;
        the guide: docs/swap.md).
    write_ssp
        Also write the system as run (swaps, mapping, parameters, experiment) as this ``.ssp``
        archive before the run (``mwip_fmi.cosim.export``).

    Returns
    -------
    SimResult
        One row per communication point; a run that stops early (a fall, an FMU error) returns
        the rows recorded so far, with ``status`` and ``message`` saying when and why.

    Examples
    --------
    >>> from mwip_fmi.cosim import run
    >>> res = run("build/ssp/plant_lqr.ssp", stop=0.5, set=["plant.m_b=137.6"], progress=False)
    >>> res.status, len(res.data), res.names[:3]
    ('completed', 501, ('time', 'plant.th_w', 'plant.th_b'))
    """
    if algorithm not in ALGORITHMS:
        raise CosimError(f"algorithm {algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise CosimError(f"record_every (--record-every) = {record_every!r} must be an integer >= 1")
    desc = system if isinstance(system, SystemDescription) else read_system(system)
    try:
        return _run(desc, start, stop, step, algorithm, set, swap, ssv, initial_exchange, progress, record_every,
                    pool, set_at, (map, map_file), write_ssp)
    finally:  # an archive extracted here is removed however the run ends
        if desc.workdir is not None and not isinstance(system, SystemDescription):
            desc.workdir.cleanup()


def _run(desc: SystemDescription, start: float | None, stop: float | None, step: float | None, algorithm: str,
         set: Any, swap: Any, ssv: Any, initial_exchange: bool, progress: bool | None,
         record_every: int, pool: ComponentPool | None = None, set_at: Any = None,
         maps: tuple[Any, Any] = (None, None), write_ssp: Any = None) -> SimResult:
    sets = parse_assignments(set, "--set")
    timed = parse_set_at(set_at)
    swaps = {k: Path(v) for k, v in parse_assignments(swap, "--swap").items()}
    t0, t1, h, n_steps = check_times(desc, start, stop, step)
    desc.extra_bindings = {}  # a description reused for another run starts clean
    bound = _bind_extra(desc, parse_assignments(ssv, "--ssv", repeat=True))
    for name in swaps:
        if name not in desc.components:
            raise CosimError(f"--swap {name}=...: no component {name!r} in {desc.label}"
                             f"{did_you_mean(name, desc.components)}; components: {', '.join(desc.components)}")
    for key in sets:
        comp = key.partition(".")[0]
        if comp not in desc.components or "." not in key:
            hint = did_you_mean(comp, desc.components) if "." in key else ""
            raise CosimError(f"--set {key}: expected COMPONENT.PARAMETER with COMPONENT one of "
                             f"{', '.join(desc.components)}{hint}")
    comps: dict[str, FmuComponent] = {}
    settings: dict[str, Any] = dict(system=str(desc.label), start=t0, stop=t1, step=h,
                                    algorithm=algorithm, sets=sets, swaps={k: str(v) for k, v in swaps.items()},
                                    ssv=bound, dropped_parameters={})
    if any(maps):  # the swapped FMUs' own names and units (mwip_fmi.cosim.mapping)
        from .mapping import apply, parse_maps

        mapped = apply(desc, swaps, parse_maps(*maps, swapped=list(swaps)), sets)
        desc = mapped.system
        settings.update(maps={c: {k: str(v) for k, v in t.items()} for c, t in mapped.maps.items()},
                        conversions=mapped.conversions, dropped_connections=mapped.dropped)
    if write_ssp:
        from .export import write_system

        settings["wrote_ssp"] = str(write_system(desc, write_ssp, sets, t0, t1, h))
    timed_points = _set_at_points(timed, desc, t0, t1, h, n_steps)
    stop_request = InterruptFlag()
    try:
        for name, cd in desc.components.items():
            source = swaps.get(name, cd.source)
            comps[name] = (pool.take(name, source, start_time=t0) if pool is not None
                           else FmuComponent(name, source, start_time=t0))
            check_connectors(desc, name, comps[name].md, comps[name].path, swapped=name in swaps)
            if comps[name].skipped:  # at their start values (refused below if connected or set)
                settings.setdefault("not_exchanged", {})[name] = [f"{n} ({kind_of(v)})"
                                                                  for n, v in comps[name].skipped.items()]
            _apply_parameters(desc, name, comps[name], sets, settings, swapped=name in swaps)
        for c in comps.values():
            c.initialize()
        nodes = _wire(desc, comps)
        changes = _set_at_calls(timed, timed_points, comps, nodes, settings)
        order = dependency_order(nodes) if algorithm == "gauss-seidel" else list(nodes)
        settings["initial_exchange"] = initial_exchange
        settings["record_every"] = record_every
        stop_request.check()  # Ctrl-C before the first step: nothing recorded yet
        result = step_loop(nodes, order, algorithm, t0, h, n_steps, settings, progress, initial_exchange,
                           record_every, stop_request, changes)
    finally:
        for c in comps.values():
            if pool is not None:
                pool.give(c)
            else:
                c.free()
        stop_request.restore()  # only now: freeing runs FMU code too
    if result.status == "completed" and stop_request.hit:  # Ctrl-C after the last step: said, not lost
        result = SimResult(result.data, "interrupted", result.stop_time, f"interrupted ({stop_request.name}) at "
                           f"t = {result.stop_time:.9g} s, after the last step; the rows are complete", settings)
    if result.status == "interrupted" or stop_request.hit:  # also one in the step of a fall or an error
        settings["signal"] = getattr(stop_request, "name", "SIGINT")  # SIGINT or SIGTERM: the exit code follows it
    return result


def check_times(desc: SystemDescription, start: Any, stop: Any, step: Any) -> tuple[float, float, float, int]:
    """Start, stop and step of a run (given, else the system's) and its number of steps, checked:
    finite, stop after start, a whole number of steps, not more than :data:`MAX_STEPS`."""
    t0 = desc.start_time if start is None else _time(start, "start time")
    t1 = desc.stop_time if stop is None else _time(stop, "stop time")
    h = desc.step_size if step is None else _time(step, "communication step")
    if t1 is None:
        raise CosimError(f"{desc.label}: no stop time in the DefaultExperiment; pass stop=")
    if h is None:
        raise CosimError(f"{desc.label}: no step size annotation; pass step=")
    if not (math.isfinite(h) and h > 0):
        raise CosimError(f"communication step {h!r} must be finite and > 0")
    if not t1 > t0:
        raise CosimError(f"stop time {t1!r} must be greater than start time {t0!r}")
    steps = (t1 - t0) / h
    if not steps <= MAX_STEPS:
        raise CosimError(f"(stop - start) / step = {steps:.4g} communication steps, more than the limit of "
                         f"{MAX_STEPS:.0e}; shorten the run or use a larger step")
    n_steps = int(round(steps))
    if n_steps < 1:
        raise CosimError(f"communication step {h!r} s is longer than the run (stop - start = {t1 - t0!r} s)")
    if t0 + n_steps * h == t0 + (n_steps - 1) * h:
        raise CosimError(f"communication step {h!r} s is too small to advance time from {t0!r} s")
    if abs(n_steps * h - (t1 - t0)) > 1e-9 * max(1.0, abs(t1)):
        raise CosimError(f"(stop - start) = {t1 - t0!r} s is not a whole number of steps of {h!r} s")
    return t0, t1, h, n_steps


def _set_at_points(timed: list[tuple[float, str, Any]], desc: SystemDescription, t0: float, t1: float, h: float,
                   n_steps: int) -> list[int]:
    """The communication point of each ``--set-at`` (its time must be one, in [start, stop))."""
    points = []
    for t, key, value in timed:
        comp = key.partition(".")[0]
        if comp not in desc.components or "." not in key:
            hint = did_you_mean(comp, desc.components) if "." in key else ""
            raise CosimError(f"--set-at {t:g}:{key}: expected COMPONENT.PARAMETER with COMPONENT one of "
                             f"{', '.join(desc.components)}{hint}")
        k = round((t - t0) / h)
        if not (t0 <= t < t1) or abs(t0 + k * h - t) > 1e-9 * max(1.0, abs(t)) or not 0 <= k < n_steps:
            raise CosimError(f"--set-at {t:g}:{key}: t = {t!r} s is not a communication point of this run "
                             f"(t0 + k h with t0 = {t0:g} s, h = {h:g} s, before the stop time {t1:g} s)")
        points.append(k)
    return points


def _set_at_calls(timed: list[tuple[float, str, Any]], points: list[int], comps: dict[str, FmuComponent],
                  nodes: dict[str, Any], settings: dict[str, Any]) -> dict[int, list[Any]]:
    """The values to set during the run, checked now: a tunable parameter, or an input no connection
    feeds; a fixed parameter is refused saying so.  Recorded in ``settings["set_at"]``."""
    calls: dict[int, list[Any]] = {}
    settings["set_at"] = []
    for (t, key, value), k in zip(timed, points):
        name, _, var = key.partition(".")
        comp = comps[name]
        if var not in comp.vars:
            settable = {n: v.description for n, v in comp.vars.items()
                        if v.causality == "input" or v.variability == "tunable"}
            raise UnknownVariable(f"--set-at {t:g}:{key}: component {name!r} ({comp.path.name}) has no variable "
                                  f"{var!r}{did_you_mean(var, settable, settable)}", component=name, variable=var)
        v = comp.vars[var]
        if var in comp.skipped:
            raise refuse_not_exchanged(comp.md, var, f"--set-at {t:g}:{key}")
        if v.causality == "parameter" and v.variability != "tunable":
            raise CosimError(f"--set-at {t:g}:{key}: {var} is a {v.variability} parameter of {comp.path.name}: it "
                             "cannot change during a run (set it for the whole run with --set)")
        if v.causality == "input" and var in nodes[name].wired_names:
            raise CosimError(f"--set-at {t:g}:{key}: input {var} is fed by a connection at every step")
        if v.causality not in ("parameter", "input"):
            raise CosimError(f"--set-at {t:g}:{key}: {var!r} is {_a(v.causality)} variable, not a parameter or input")
        calls.setdefault(k, []).append(_setter(comp, var, value, f"--set-at {t:g}:{key}={value}"))
        settings["set_at"].append({"time": t, "variable": key, "value": value, "step": k})
    return calls


def _setter(comp: FmuComponent, var: str, value: Any, what: str) -> Any:
    def apply() -> None:
        try:
            comp.set(var, value)
        except CosimError:
            raise
        except Exception as e:  # fmpy raises on an FMI status above Warning
            raise CosimError(f"{what}: the FMU refused it ({type(e).__name__}: {e}){comp.last_log()}") from None
    return apply


def _time(value: Any, what: str) -> float:
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise CosimError(f"{what} {value!r} is not a number") from None
    if not math.isfinite(t):
        raise CosimError(f"{what} {value!r} must be finite")
    return t


def _bind_extra(desc: SystemDescription, extra: dict[str, list[str]]) -> dict[str, list[str]]:
    """Bind the ``--ssv`` files, every one in the order given; returns what was bound (for the JSON)."""
    bound: dict[str, list[str]] = {}
    for name, files in extra.items():
        if name not in desc.components:
            raise CosimError(f"--ssv {name}=...: no component {name!r} in {desc.label}"
                             f"{did_you_mean(name, desc.components)}")
        for f in (x for value in files for x in str(value).split(",")):
            path, shown = _find_ssv(desc, name, f.strip())
            read_ssv(path)
            desc.extra_bindings.setdefault(name, []).append(path)
            bound.setdefault(name, []).append(shown)
    return bound


def _find_ssv(desc: SystemDescription, name: str, f: str) -> tuple[Path, str]:
    """An ``--ssv`` file: a path inside the SSP (``resources/x.ssv``), a bare name that matches one
    file of the SSP (``x.ssv``), or a file on disk.  Returns the path and how the JSON records it."""
    base = desc.ssd_path.parent.resolve()
    inside = (base / f).resolve()
    in_archive = desc.workdir is not None
    if inside.is_relative_to(base) and inside.is_file():
        return inside, (f"{inside.relative_to(base).as_posix()} (in {desc.label})" if in_archive
                        else str(inside))
    matches = sorted(p for p in base.rglob(f) if p.is_file()) if in_archive and "/" not in f and f else []
    disk = Path(f)
    if len(matches) > 1:
        raise CosimError(f"--ssv {name}={f}: ambiguous, {len(matches)} files of that name in {desc.label}: "
                         + ", ".join(p.relative_to(base).as_posix() for p in matches))
    if matches:
        if disk.is_file():
            raise CosimError(f"--ssv {name}={f}: ambiguous, both {matches[0].relative_to(base).as_posix()} in "
                             f"{desc.label} and ./{f} on disk; give the full name")
        return matches[0], f"{matches[0].relative_to(base).as_posix()} (in {desc.label})"
    if disk.exists():
        if not disk.is_file():
            raise CosimError(f"--ssv {name}={f}: not a regular file")
        return disk.resolve(), str(disk.resolve())
    known = sorted(p.relative_to(base).as_posix() for p in base.rglob("*.ssv")) if in_archive else []
    hint = did_you_mean(f, known) or did_you_mean(f, [Path(k).name for k in known])
    raise CosimError(f"--ssv {name}={f}: no such parameter set (neither in the SSP nor on disk){hint}")


def check_connectors(desc: SystemDescription, name: str, md: Any, fmu: Path, swapped: bool = False) -> None:
    """The SSD's connectors of component ``name`` against the FMU's variables: existence,
    causality, type and unit (``md``: the FMU's fmpy model description)."""
    err = CosimError if swapped else SSPError
    where = (f"--swap {name}={fmu}: the FMU does not match the connectors of component {name!r}"
             if swapped else f"{desc.label}: component {name!r}")
    fmu_vars = {v.name: v for v in md.modelVariables}
    defs = fmu_units(md)
    used = {c.end_connector for c in desc.connections if c.end_element == name} | \
           {c.start_connector for c in desc.connections if c.start_element == name}
    for cname, conn in desc.components[name].connectors.items():
        if cname not in fmu_vars:
            if swapped and cname not in used:
                continue
            hint = f"; if it has another name there, map it: --map {name}.{cname}=THEIR_NAME" if swapped else ""
            raise err(f"{where}: connector {cname!r} does not exist in {fmu.name}{hint}")
        v = fmu_vars[cname]
        if cname in used and cname in not_exchanged(md):
            raise err(str(refuse_not_exchanged(md, cname, f"{where}: connector {cname!r} of {fmu.name} is connected")))
        if conn.kind in ("input", "output") and v.causality != conn.kind:
            raise err(f"{where}: connector {cname!r} is declared {conn.kind} but is {v.causality} in {fmu.name}")
        if conn.type != ssp_type(v):
            raise err(f"{where}: connector {cname!r} is declared {conn.type} but is {v.type} in {fmu.name}")
        if conn.type == "Real":
            try:
                check_unit(conn.unit, var_unit(v), f"{where}: connector {cname!r}", defs)
            except SSPError as e:
                raise err(f"{e} in {fmu.name}") from None


def _apply_parameters(desc: SystemDescription, name: str, comp: FmuComponent, sets: dict[str, Any],
                      settings: dict[str, Any], swapped: bool) -> None:
    dropped = []
    defs = fmu_units(comp.md)
    for pname, p in desc.parameters(name).items():
        if pname not in comp.vars:
            if swapped:  # the bindings were written for the FMU that was swapped out
                dropped.append(pname)
                continue
            raise SSPError(f"{desc.label}: parameter {pname!r} bound to component {name!r} "
                           f"does not exist in {comp.path.name}")
        comp.set(pname, parameter_value(p, comp.vars[pname], defs, f"{desc.label}: component {name!r}"))
    if dropped:
        settings["dropped_parameters"][name] = dropped
    if swapped:
        old = model_description(desc.components[name].source, f"{desc.label}: component {name!r}")
        old_inputs = {v.name for v in old.modelVariables if v.causality == "input"}
        loose = [i for i in comp.inputs if i not in old_inputs]  # inputs the SSD never had to feed
        if loose:
            settings.setdefault("unconnected_inputs", {})[name] = loose
    for key, value in sets.items():
        cname, _, var = key.partition(".")
        if cname != name:
            continue
        if var not in comp.vars:
            settable = {n: v.description for n, v in comp.vars.items() if v.causality in ("parameter", "input")}
            raise UnknownVariable(f"--set {key}: component {name!r} ({comp.path.name}) has no variable {var!r}"
                                  f"{did_you_mean(var, settable, settable)}", component=name, variable=var)
        if comp.vars[var].causality not in ("parameter", "input"):
            raise CosimError(f"--set {key}: {var!r} is {_a(comp.vars[var].causality)} variable, "
                             "not a parameter or input")
        if var in comp.skipped:
            raise refuse_not_exchanged(comp.md, var, f"--set {key}")
        comp.set(var, value)


def _wire(desc: SystemDescription, comps: dict[str, FmuComponent]) -> dict[str, Node]:
    nodes: dict[str, Node] = {}
    for name, c in comps.items():
        real = [v for v in c.outputs if c.types[v] == "Real"]
        nodes[name] = Node(c, real, [v for v in c.outputs if v not in real], [])
    for name, node in nodes.items():
        for x in (x for x in desc.connections if x.end_element == name):
            src = nodes[x.start_element]
            for comp, var in ((src.comp, x.start_connector), (node.comp, x.end_connector)):
                if var in comp.skipped:
                    raise refuse_not_exchanged(comp.md, var, f"{desc.label}: connection {x}")
            if x.start_connector not in src.out_names:
                raise SSPError(f"{desc.label}: connection {x}: {x.start_connector!r} is not an output "
                               f"of {src.comp.path.name}")
            node.comp.var(x.end_connector)
            if node.comp.types[x.end_connector] != "Real":
                raise CosimError(f"component {name!r}: input {x.end_connector} is not Real")
            node.sources.append((x.start_element, x.start_connector))
            node.wired_names.append(x.end_connector)
            if x.linear:
                node.linear[x.end_connector] = (x.factor, x.offset)
        node.other_in = [v for v in node.comp.inputs if v not in node.wired_names]
    return nodes


def _a(word: str) -> str:
    """``word`` with its article: "an output", "a local"."""
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"
