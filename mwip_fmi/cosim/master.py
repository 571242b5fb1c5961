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

import ctypes
import math
import os
import signal
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..results import SimResult
from .archive import model_description
from .component import ComponentPool, FmiCall, FmuComponent
from .errors import CosimError, SSPError
from .ssp import SystemDescription, read_ssv, read_system
from .units import check_unit, fmu_units, parameter_value, ssp_type, var_unit

ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass
class _Node:
    """One component in the loop; its columns in the row are ``real_out, other_out, wired_in, other_in``."""

    comp: FmuComponent
    real_out: list[str]  # Real outputs: one fmi2GetReal per step
    other_out: list[str]  # Boolean/Integer outputs: read only for recorded rows
    other_in: list[str]  # unconnected inputs: constant during the run, read once
    wired_names: list[str] = field(default_factory=list)  # connected (Real) inputs
    sources: list[tuple[str, str]] = field(default_factory=list)  # per connected input: (component, output)
    pre: int = 0  # the first ``pre`` connected inputs are set before this node's outputs are read
    col: int = 0  # this node's first column in the row

    @property
    def out_names(self) -> list[str]:
        return self.real_out + self.other_out

    @property
    def columns(self) -> list[str]:
        return self.real_out + self.other_out + self.wired_names + self.other_in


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


MAX_STEPS = 100_000_000
"""Communication steps of one run (1e5 s at 1 ms): beyond that a run is surely a typo."""


def result_memory_limit() -> float:
    """Bytes the recorded results may take: half the physical memory (inf where unknown)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2
    except (ValueError, OSError, AttributeError):
        return math.inf


def run(system: str | Path | SystemDescription, *, start: float | None = None, stop: float | None = None,
        step: float | None = None, algorithm: str = "gauss-seidel",
        set: list[str] | dict[str, Any] | None = None, swap: list[str] | dict[str, Any] | None = None,
        ssv: list[str] | None = None, initial_exchange: bool = True,
        progress: bool | None = None, record_every: int = 1, pool: ComponentPool | None = None) -> SimResult:
    """Run an SSP system and return every output and input at every communication point.

    ``set`` overrides parameters (``"plant.alpha=0.0873"``); ``swap`` replaces a component's
    FMU (``"controller=build/fmus/MwipSMC2.fmu"``) when its connectors match; ``ssv`` binds
    extra parameter sets (``"plant=resources/slope_p5.ssv"``, a path inside the SSP or on
    disk) after the SSD's own bindings.  Precedence: the component's SSD bindings < the
    system's < ``ssv`` < ``set``.
    ``initial_exchange=False`` skips the exchange at the start time, so inputs start from
    their start values (what libcosim does).  ``record_every=K`` keeps every K-th
    communication point (and the last one); the loop itself is unchanged.  With a ``pool``
    (:class:`~mwip_fmi.cosim.component.ComponentPool`) the FMU instances are taken from it
    (reset with fmi2Reset) and given back after the run, instead of loaded and freed.  A run that
    stops early (a fall, an FMU error) returns the rows recorded so far with
    ``status`` and ``message`` saying when and why.
    """
    if algorithm not in ALGORITHMS:
        raise CosimError(f"algorithm {algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise CosimError(f"record_every (--record-every) = {record_every!r} must be an integer >= 1")
    desc = system if isinstance(system, SystemDescription) else read_system(system)
    try:
        return _run(desc, start, stop, step, algorithm, set, swap, ssv, initial_exchange, progress, record_every,
                    pool)
    finally:  # an archive extracted here is removed however the run ends
        if desc.workdir is not None and not isinstance(system, SystemDescription):
            desc.workdir.cleanup()


def _run(desc: SystemDescription, start: float | None, stop: float | None, step: float | None, algorithm: str,
         set: Any, swap: Any, ssv: Any, initial_exchange: bool, progress: bool | None,
         record_every: int, pool: ComponentPool | None = None) -> SimResult:
    sets = parse_assignments(set, "--set")
    swaps = {k: Path(v) for k, v in parse_assignments(swap, "--swap").items()}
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
    if n_steps < 1 or t0 + n_steps * h == t0 + (n_steps - 1) * h:
        raise CosimError(f"communication step {h!r} s is too small to advance time from {t0!r} s")
    if abs(n_steps * h - (t1 - t0)) > 1e-9 * max(1.0, abs(t1)):
        raise CosimError(f"(stop - start) = {t1 - t0!r} s is not a whole number of steps of {h!r} s")
    desc.extra_bindings = {}  # a description reused for another run starts clean
    bound = _bind_extra(desc, parse_assignments(ssv, "--ssv", repeat=True))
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
                                    ssv=bound, dropped_parameters={})
    stop_request = _InterruptFlag()
    try:
        for name, cd in desc.components.items():
            source = swaps.get(name, cd.source)
            comps[name] = (pool.take(name, source, start_time=t0) if pool is not None
                           else FmuComponent(name, source, start_time=t0))
            check_connectors(desc, name, comps[name].md, comps[name].path, swapped=name in swaps)
            _apply_parameters(desc, name, comps[name], sets, settings, swapped=name in swaps)
        for c in comps.values():
            c.initialize()
        nodes = _wire(desc, comps)
        order = _order(nodes) if algorithm == "gauss-seidel" else list(nodes)
        settings["initial_exchange"] = initial_exchange
        settings["record_every"] = record_every
        stop_request.check()  # Ctrl-C before the first step: nothing recorded yet
        return _loop(nodes, order, algorithm, t0, h, n_steps, settings, progress, initial_exchange,
                     record_every, stop_request)
    finally:
        for c in comps.values():
            if pool is not None:
                pool.give(c)
            else:
                c.free()
        stop_request.restore()  # only now: freeing runs FMU code too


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
            raise CosimError(f"--ssv {name}=...: no component {name!r} in {desc.label}")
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
    raise CosimError(f"--ssv {name}={f}: no such parameter set (neither in the SSP nor on disk)")


class _InterruptFlag:
    """Ctrl-C during a run sets a flag instead of raising KeyboardInterrupt.

    The signal arrives while Python code inside an FMU may be running; an exception there
    would become fmi2Fatal (after which no FMU call is safe).  The loop checks the flag
    between steps and stops with status "interrupted".  Only in the main thread, and only
    when SIGINT has Python's default handler (a caller's own handler is left alone).
    """

    def __init__(self) -> None:
        self.hit = False
        self._old = None
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._old = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        self.hit = True

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt

    def restore(self) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None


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
            raise err(f"{where}: connector {cname!r} does not exist in {fmu.name}")
        v = fmu_vars[cname]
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
            raise CosimError(f"--set {key}: component {name!r} ({comp.path.name}) has no variable {var!r}")
        if comp.vars[var].causality not in ("parameter", "input"):
            raise CosimError(f"--set {key}: {var!r} is an {comp.vars[var].causality}, not a parameter or input")
        comp.set(var, value)


def _wire(desc: SystemDescription, comps: dict[str, FmuComponent]) -> dict[str, _Node]:
    nodes: dict[str, _Node] = {}
    for name, c in comps.items():
        real = [v for v in c.outputs if c.types[v] == "Real"]
        nodes[name] = _Node(c, real, [v for v in c.outputs if v not in real], [])
    for name, node in nodes.items():
        for x in (x for x in desc.connections if x.end_element == name):
            src = nodes[x.start_element]
            if x.start_connector not in src.out_names:
                raise SSPError(f"{desc.label}: connection {x}: {x.start_connector!r} is not an output "
                               f"of {src.comp.path.name}")
            node.comp.var(x.end_connector)
            if node.comp.types[x.end_connector] != "Real":
                raise CosimError(f"component {name!r}: input {x.end_connector} is not Real")
            node.sources.append((x.start_element, x.start_connector))
            node.wired_names.append(x.end_connector)
        node.other_in = [v for v in node.comp.inputs if v not in node.wired_names]
    return nodes


def _order(nodes: dict[str, _Node]) -> list[str]:
    """Dependency order for Gauss-Seidel; an algebraic loop is an error."""
    needs: dict[str, set[str]] = {}
    for name, node in nodes.items():
        direct = set()
        for in_name, (src, _) in zip(node.wired_names, node.sources):
            if _direct(node, in_name):
                direct.add(src)
        needs[name] = direct - {name}
    order: list[str] = []
    while len(order) < len(nodes):
        ready = [n for n in nodes if n not in order and needs[n] <= set(order)]
        if not ready:
            rest = [n for n in nodes if n not in order]
            raise CosimError(f"algebraic loop between components {', '.join(rest)}: every one has "
                             "direct feedthrough; use algorithm='jacobi' (each then sees the others' "
                             "outputs of the previous step)")
        order += ready
    return order


def _direct(node: _Node, in_name: str) -> bool:
    """Does some output of ``node`` depend directly on its input ``in_name``?"""
    return any(in_name in deps for deps in node.comp.feedthrough.values())


def _layout(nodes: dict[str, _Node], order: list[str], algorithm: str) -> list[str]:
    """Columns of the row; with Gauss-Seidel, the connected inputs a node's outputs depend on
    and whose sources come earlier in ``order`` go first (``pre``): they are set before its
    outputs are read, all other connected inputs once after the sweep."""
    pos = {n: i for i, n in enumerate(order)}
    columns, col = ["time"], 1
    for name, node in nodes.items():
        if algorithm == "gauss-seidel":
            pairs = list(zip(node.wired_names, node.sources))
            first = [p for p in pairs if pos[p[1][0]] < pos[name] and _direct(node, p[0])]
            pairs = first + [p for p in pairs if p not in first]
            node.wired_names, node.sources = [p[0] for p in pairs], [p[1] for p in pairs]
            node.pre = len(first)
        node.col = col
        columns += [f"{name}.{v}" for v in node.columns]
        col += len(node.columns)
    return columns


Op = tuple[list[tuple[int, int]], FmiCall]  # (row copies dst <- src, then one FMI call)


class _Plan:
    """The loop's FMI calls, prepared once: each reads from or writes to one shared row of doubles."""

    def __init__(self, nodes: dict[str, _Node], columns: list[str]) -> None:
        self.nodes = nodes
        self.row = (ctypes.c_double * len(columns))()
        col = {c: i for i, c in enumerate(columns)}
        self.get: dict[str, FmiCall] = {}
        self.get_other: dict[str, list[FmiCall]] = {}
        self.record_other: list[FmiCall] = []
        self.set_in: dict[str, dict[str, Op]] = {}
        for name, n in nodes.items():
            c, row = n.comp, self.row
            if n.real_out:
                self.get[name] = c.reader_into(n.real_out, row, n.col)
            self.get_other[name] = self._readers(c, n.other_out, n.col + len(n.real_out))
            # what a kept row reads: not the outputs the FMU holds between refused steps
            self.record_other += [r for r in self.get_other[name] if not r.held]
            w0 = n.col + len(n.out_names)
            copies = [(w0 + i, col[f"{src}.{out}"]) for i, (src, out) in enumerate(n.sources)]
            parts = {"all": (0, len(copies)), "pre": (0, n.pre), "post": (n.pre, len(copies))}
            self.set_in[name] = {k: (copies[a:b], c.writer_from(n.wired_names[a:b], row, w0 + a))
                                 for k, (a, b) in parts.items() if b > a}
            for read in self._readers(c, n.other_in, w0 + len(n.wired_names)):
                read()  # nothing sets them during the run: read once

    def _readers(self, c: FmuComponent, names: list[str], first: int) -> list[FmiCall]:
        """One reader per run of consecutive names of the same FMI type (and held or not)."""
        out: list[FmiCall] = []
        i = 0
        while i < len(names):
            j = i
            kind = (c.types[names[i]], names[i] in c.held_outputs)
            while j < len(names) and (c.types[names[j]], names[j] in c.held_outputs) == kind:
                j += 1
            out.append(c.reader_into(names[i:j], self.row, first + i))
            i = j
        return out

    def exchange(self, order: list[str], algorithm: str, minimal: bool = True) -> list[Op]:
        """The calls of one exchange.  Gauss-Seidel: in ``order``, set the inputs a node's
        outputs depend on, read its outputs; then set the remaining inputs.  Jacobi: read
        every output, then set every input.  ``minimal=False`` is the initial exchange at
        t_0: a Gauss-Seidel sweep that feeds every node before reading it, then feeds all."""
        ops: list[Op] = []
        if algorithm == "jacobi":
            ops += [([], self.get[n]) for n in order if n in self.get]
            return ops + [self.set_in[n]["all"] for n in order if "all" in self.set_in[n]]
        first, rest = ("pre", "post") if minimal else ("all", "all")
        for n in order:
            if first in self.set_in[n]:
                ops.append(self.set_in[n][first])
            if n in self.get:
                ops.append(([], self.get[n]))
        return ops + [self.set_in[n][rest] for n in self.nodes if rest in self.set_in[n]]


def _run_ops(row: ctypes.Array, ops: list[Op]) -> None:
    for copies, call in ops:
        for dst, src in copies:
            row[dst] = row[src]
        call()


class _Recorder:
    """Recorded rows in one structured array, grown in chunks: memory follows what was
    recorded (a run that stops early holds only its rows), never a second copy."""

    CHUNK = 1024

    def __init__(self, columns: list[str], expected: int) -> None:
        self.expected = max(1, expected)
        self.cap = min(self.expected, self.CHUNK)
        self.data = np.empty(self.cap, dtype=[(c, np.float64) for c in columns])
        self.n = 0
        self._mat = self.data.view(np.float64).reshape(self.cap, len(columns))

    def add(self, row: ctypes.Array) -> None:
        n = self.n
        if n == self.cap:  # grow by half (at least a chunk), up to the rows a completed run has
            self._resize(min(self.expected, n + max(self.CHUNK, n // 2)) if n < self.expected else n + self.CHUNK)
        self._mat[n] = row
        self.n = n + 1

    def _resize(self, rows: int) -> None:
        width = self._mat.shape[1]
        self._mat = None  # no view may outlive the reallocation
        self.data.resize(rows, refcheck=False)
        self._mat = self.data.view(np.float64).reshape(rows, width)
        self.cap = rows

    def last_time(self) -> float:
        return float(self._mat[self.n - 1, 0])

    def finish(self) -> np.ndarray:
        if self.n < len(self.data):
            self._resize(self.n)
        self._mat = None
        return self.data


def _loop(nodes: dict[str, _Node], order: list[str], algorithm: str, t0: float, h: float, n_steps: int,
          settings: dict[str, Any], progress: bool | None, initial_exchange: bool,
          record_every: int = 1, stop_request: _InterruptFlag | None = None) -> SimResult:
    columns = _layout(nodes, order, algorithm)
    rows = n_steps // record_every + 2
    if rows * len(columns) * 8 > result_memory_limit():
        raise CosimError(f"the results would hold {rows:.3g} rows of {len(columns)} columns "
                         f"({rows * len(columns) * 8 / 2**30:.3g} GiB), more than half of this machine's memory; "
                         f"keep fewer rows with record_every (--record-every), or shorten the run")
    plan = _Plan(nodes, columns)
    row = plan.row
    for name in nodes:  # every output once, so that the first feeds have values
        if name in plan.get:
            plan.get[name]()
        for read in plan.get_other[name]:
            read()
    if initial_exchange:
        try:
            gs = _order(nodes) if algorithm == "jacobi" else order
        except CosimError:  # an algebraic loop: Jacobi has no ordering, so exchange as it does
            gs, how = list(nodes), "jacobi"
        else:
            how = "gauss-seidel"
        _run_ops(row, plan.exchange(gs, how, minimal=False))
    ops = plan.exchange(order, algorithm)
    hot = [(copies, call.fn, call.args, call) for copies, call in ops]  # Real gets/sets: no `then`
    record_other = plan.record_other
    recorded = [(c.fn, c.args, c.side, c.spots, c) for c in record_other]
    steppers = [(name, nodes[name].comp, nodes[name].comp.stepper()) for name in nodes]
    rec = _Recorder(columns, n_steps // record_every + 1 + (1 if n_steps % record_every else 0))
    add = rec.add
    bar = _progress(n_steps, progress)
    status, message = "completed", ""
    for k in range(n_steps + 1):
        t = t0 + k * h
        for copies, fn, args, call in hot:  # _run_ops, inline and without a frame per call
            for dst, src in copies:
                row[dst] = row[src]
            if fn(*args) > 1:
                raise call.failed()
        if k % record_every == 0 or k == n_steps:
            for fn, args, side, spots, call in recorded:  # the other outputs, for the record only
                if fn(*args) > 1:
                    raise call.failed()
                for i, j in spots:
                    row[i] = side[j]
            row[0] = t
            add(row)
        if k == n_steps:
            break
        if stop_request is not None and stop_request.hit:  # Ctrl-C: stop between steps
            status, message = "interrupted", f"interrupted (SIGINT) at t = {t:.9g} s; rows up to there are complete"
            if k % record_every:  # the last completed point is always kept
                for read in record_other:
                    read()
                row[0] = t
                rec.add(row)
            break
        for name, comp, step in steppers:
            n_log = len(comp.log)
            code = step(t, h)
            if code > 1:
                if code == 4:  # after fmi2Fatal no FMU call is allowed, not even fmi2FreeInstance
                    comp.fatal, comp._alive = True, False
                status, message = _stopped(plan, name, comp.step_failure(n_log, code), t,
                                           t0 + (k + 1) * h)  # not t + h: no accumulated sums
                rec.add(row)
                break
        if status != "completed":
            break
        if bar is not None and k % 200 == 0:
            bar.update(min(200, n_steps - bar.n))
    if bar is not None:
        bar.close()
    stop_time = rec.last_time()
    return SimResult(rec.finish(), status, stop_time, message, settings)


def _stopped(plan: _Plan, name: str, msg: str, t: float, t_next: float) -> tuple[str, str]:
    """Fill the row with the failing component's outputs at the time it reached (the rest
    NaN); say why it stopped."""
    node, row = plan.nodes[name], plan.row
    for i in range(len(row)):
        row[i] = math.nan
    row[0] = t_next
    try:
        if node.comp.fatal:
            raise CosimError(f"component {name!r} reported fmi2Fatal")
        for read in ([plan.get[name]] if name in plan.get else []) + plan.get_other[name]:
            read()
    except CosimError:
        for i in range(len(node.out_names)):
            row[node.col + i] = math.nan
    names = node.out_names
    fallen = "fallen" in names and row[node.col + names.index("fallen")] == 1.0
    status = "fallen" if fallen else "error"
    return status, f"{msg} (in the step from t = {t:.9g} s to {t_next:.9g} s; the run stopped there)"


def _progress(n_steps: int, progress: bool | None):
    if progress is False:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=n_steps, unit="step", delay=2.0, mininterval=0.5, file=sys.stderr,
                disable=None if progress is None else not progress, leave=False)
