"""The stepping loop of the master: the FMI calls of each communication step planned once (which
values to copy, which component to call), the recorder of rows, a refused step, Ctrl-C, progress."""
from __future__ import annotations

import bisect
import ctypes
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import cloop
from .component import FmiCall, FmuComponent, status_name
from .errors import CosimError
from .results import SimResult


@dataclass
class Node:
    """One component in the loop; its columns in the row are ``real_out, other_out, wired_in, other_in``."""

    comp: FmuComponent
    real_out: list[str]  # Real outputs: one fmi2GetReal per step
    other_out: list[str]  # Boolean/Integer outputs: read only for recorded rows
    other_in: list[str]  # unconnected inputs: constant during the run, read once
    wired_names: list[str] = field(default_factory=list)  # connected (Real) inputs
    sources: list[tuple[str, str]] = field(default_factory=list)  # per connected input: (component, output)
    linear: dict[str, tuple[float, float]] = field(default_factory=dict)  # input -> (factor, offset) of its feed
    pre: int = 0  # the first ``pre`` connected inputs are set before this node's outputs are read
    col: int = 0  # this node's first column in the row

    @property
    def out_names(self) -> list[str]:
        return self.real_out + self.other_out

    @property
    def columns(self) -> list[str]:
        return self.real_out + self.other_out + self.wired_names + self.other_in


class InterruptFlag:
    """Ctrl-C (SIGINT) or SIGTERM during a run sets a flag instead of raising KeyboardInterrupt
    or ending the process.

    The signal arrives while Python code inside an FMU may be running; an exception there
    would become fmi2Fatal (after which no FMU call is safe).  The loop checks the flag
    between steps (the C loop between chunks of about 50 ms) and stops with status
    "interrupted", the rows kept.  Only in the main thread, and only for a signal that has its
    default handler (a caller's own handler is left alone).
    """

    def __init__(self) -> None:
        self.hit = False
        self.signum = 0  # the signal that stopped the run
        self._old: dict[int, Any] = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig, default in ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL)):
            if signal.getsignal(sig) is default:
                self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        self.hit = True
        self.signum = self.signum or signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else "SIGINT"

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def result_memory_limit() -> float:
    """Bytes the recorded results may take: half the physical memory (inf where unknown)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2
    except (ValueError, OSError, AttributeError):
        return math.inf


def dependency_order(nodes: dict[str, Node]) -> list[str]:
    """Dependency order for Gauss-Seidel; an algebraic loop is an error."""
    needs: dict[str, set[str]] = {}
    for name, node in nodes.items():
        direct = set()
        for in_name, (src, _) in zip(node.wired_names, node.sources):
            if direct_feedthrough(node, in_name):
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


def direct_feedthrough(node: Node, in_name: str) -> bool:
    """Does some output of ``node`` depend directly on its input ``in_name``?"""
    return any(in_name in deps for deps in node.comp.feedthrough.values())


def exchange_layout(nodes: dict[str, Node], order: list[str], algorithm: str) -> list[str]:
    """Columns of the row; with Gauss-Seidel, the connected inputs a node's outputs depend on
    and whose sources come earlier in ``order`` go first (``pre``): they are set before its
    outputs are read, all other connected inputs once after the sweep."""
    pos = {n: i for i, n in enumerate(order)}
    columns, col = ["time"], 1
    for name, node in nodes.items():
        if algorithm == "gauss-seidel":
            pairs = list(zip(node.wired_names, node.sources))
            first = [p for p in pairs if pos[p[1][0]] < pos[name] and direct_feedthrough(node, p[0])]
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

    def __init__(self, nodes: dict[str, Node], columns: list[str], changed: frozenset[str] = frozenset()) -> None:
        """``changed``: the unconnected inputs (``component.name``) that ``set_at`` changes during the run."""
        self.nodes = nodes
        self.row = (ctypes.c_double * len(columns))()
        col = {c: i for i, c in enumerate(columns)}
        self.get: dict[str, FmiCall] = {}
        self.get_other: dict[str, list[FmiCall]] = {}
        self.record_other: list[FmiCall] = []
        self.held: dict[str, list[FmiCall]] = {}  # read again after a step in which the FMU logged
        self.set_in: dict[str, dict[str, Op]] = {}
        for name, n in nodes.items():
            c, row = n.comp, self.row
            if n.real_out:
                self.get[name] = c.reader_into(n.real_out, row, n.col)
            self.get_other[name] = self._readers(c, n.other_out, n.col + len(n.real_out))
            # what a kept row reads: not the outputs the FMU holds (they change only in a refused step
            # or one in which it logs a message: read again after such a step)
            self.record_other += [r for r in self.get_other[name] if not r.held]
            self.held[name] = [r for r in self.get_other[name] if r.held]
            w0 = n.col + len(n.out_names)
            copies = [(w0 + i, col[f"{src}.{out}"]) for i, (src, out) in enumerate(n.sources)]
            parts = {"all": (0, len(copies)), "pre": (0, n.pre), "post": (n.pre, len(copies))}
            self.set_in[name] = {k: self._feed(n, copies, a, b, w0) for k, (a, b) in parts.items() if b > a}
            for i, inp in enumerate(n.other_in):
                read = self._readers(c, [inp], w0 + len(n.wired_names) + i)[0]
                read()
                if f"{name}.{inp}" in changed:  # set during the run: every kept row reads it
                    self.record_other.append(read)

    def _feed(self, n: Node, copies: list[tuple[int, int]], a: int, b: int, w0: int) -> Op:
        """Copy the sources of the connected inputs ``a:b`` of ``n`` into the row, then set them.
        A connection with a unit conversion or linear transformation copies ``factor * x + offset``
        in a Python call before the set (so such a plan runs the loop in Python)."""
        call = n.comp.writer_from(n.wired_names[a:b], self.row, w0 + a)
        maps = [(d, s, *n.linear[w]) for (d, s), w in zip(copies[a:b], n.wired_names[a:b]) if w in n.linear]
        if not maps:
            return copies[a:b], call
        row, fn, args = self.row, call.fn, call.args

        def convert_and_set() -> int:
            for dst, src, factor, offset in maps:
                row[dst] = factor * row[src] + offset
            return fn(*args)
        plain = [cp for cp, w in zip(copies[a:b], n.wired_names[a:b]) if w not in n.linear]
        return plain, FmiCall(convert_and_set, (), f"{call.what} (units converted)", call.comp)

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
        if n == self.cap:
            self.room(1)
        self._mat[n] = row
        self.n = n + 1

    def room(self, rows: int) -> None:
        """Make room for ``rows`` more rows (the C loop writes them itself): grow by half (at least
        a chunk), up to the rows a completed run has."""
        n = self.n
        if n + rows > self.cap:
            grow = min(self.expected, n + max(self.CHUNK, n // 2)) if n < self.expected else n + self.CHUNK
            self._resize(max(grow, n + rows))

    def address(self) -> int:
        """The address of the first of ``cap`` rows (valid until the next resize)."""
        return self._mat.ctypes.data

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


SetAt = dict[int, list[Callable[[], None]]]
"""Values set during a run: at communication point k (after the step into it, before its exchange)."""


def step_loop(nodes: dict[str, Node], order: list[str], algorithm: str, t0: float, h: float, n_steps: int,
          settings: dict[str, Any], progress: bool | None, initial_exchange: bool,
          record_every: int = 1, stop_request: InterruptFlag | None = None, set_at: SetAt | None = None) -> SimResult:
    columns = exchange_layout(nodes, order, algorithm)
    # every K > n_steps keeps the same rows (the first and the last): so it fits the C loop's int64
    record_every = min(record_every, n_steps + 1)
    rows = n_steps // record_every + 2
    if rows * len(columns) * 8 > result_memory_limit():
        raise CosimError(f"the results would hold {rows:.3g} rows of {len(columns)} columns "
                         f"({rows * len(columns) * 8 / 2**30:.3g} GiB), more than half of this machine's memory; "
                         f"keep fewer rows with record_every (--record-every), or shorten the run")
    plan = _Plan(nodes, columns, frozenset(d["variable"] for d in settings.get("set_at", ())))
    row = plan.row
    for name in nodes:  # every output once, so that the first feeds have values
        if name in plan.get:
            plan.get[name]()
        for read in plan.get_other[name]:
            read()
    if initial_exchange:
        try:
            gs = dependency_order(nodes) if algorithm == "jacobi" else order
        except CosimError:  # an algebraic loop: Jacobi has no ordering, so exchange as it does
            gs, how = list(nodes), "jacobi"
        else:
            how = "gauss-seidel"
        _run_ops(row, plan.exchange(gs, how, minimal=False))
    ops = plan.exchange(order, algorithm)
    steppers = [(name, nodes[name].comp, nodes[name].comp.stepper()) for name in nodes]
    rec = _Recorder(columns, n_steps // record_every + 1 + (1 if n_steps % record_every else 0))
    native, why = cloop.prepare(row, ops, plan.record_other, [s for _, _, s in steppers],
                                [c.log_count for _, c, _ in steppers], n_steps, record_every, h,
                                [plan.held[name] for name, _, _ in steppers])
    settings["loop"] = "C" if native is not None else f"Python ({why})"
    bar = _progress(n_steps, progress)
    try:
        args = (plan, ops, steppers, rec, t0, h, n_steps, record_every, stop_request, bar, set_at or {})
        try:
            status, message = _native_loop(native, *args) if native is not None else _python_loop(*args)
        except MemoryError:  # the recorder could not grow: what it holds is complete and is kept
            status, message = "error", (f"out of memory after {rec.n} rows (t = {rec.last_time():.9g} s); the rows "
                                        "up to there are complete: keep fewer with record_every (--record-every) "
                                        "or shorten the run")
    finally:
        if bar is not None:
            bar.close()
    stop_time = rec.last_time()
    return SimResult(rec.finish(), status, stop_time, message, settings)


Stepped = tuple[str, FmuComponent, Any]  # (name, component, its stepper)


def _python_loop(plan: _Plan, ops: list[Op], steppers: list[Stepped], rec: _Recorder, t0: float, h: float,
                 n_steps: int, record_every: int, stop_request: InterruptFlag | None, bar: Any,
                 set_at: SetAt) -> tuple[str, str]:
    row = plan.row
    hot = [(copies, call.fn, call.args, call) for copies, call in ops]  # Real gets/sets: no `then`
    recorded = [(c.fn, c.args, c.side, c.spots, c) for c in plan.record_other]
    held = {name: [(c.fn, c.args, c.side, c.spots, c) for c in plan.held[name]] for name, _, _ in steppers}
    add = rec.add
    for k in range(n_steps + 1):
        t = t0 + k * h
        for apply in set_at.get(k, ()):
            apply()
        for copies, fn, args, call in hot:  # _run_ops, inline and without a frame per call
            for dst, src in copies:
                row[dst] = row[src]
            code = fn(*args)
            if not 0 <= code <= 1:
                return _call_failed(rec, call, code, t)
        if k % record_every == 0 or k == n_steps:
            for fn, args, side, spots, call in recorded:  # the other outputs, for the record only
                code = fn(*args)
                if not 0 <= code <= 1:
                    return _call_failed(rec, call, code, t)
                for i, j in spots:
                    row[i] = side[j]
            row[0] = t
            add(row)
        if k == n_steps:
            break
        if stop_request is not None and stop_request.hit:  # Ctrl-C: stop between steps
            return _interrupted(plan, rec, k, t, record_every, stop_request)
        for name, comp, step in steppers:
            n_log = len(comp.log)
            code = step(t, h)
            if not 0 <= code <= 1:  # 99 or -1 is no FMI status: an error
                return _step_failed(plan, rec, name, comp, n_log, code, t, t0 + (k + 1) * h, k % record_every == 0)
            if len(comp.log) > n_log:  # it said something (the fall with fall_action = hold): read what it holds
                for fn, args, side, spots, call in held[name]:
                    code = fn(*args)
                    if not 0 <= code <= 1:
                        return _call_failed(rec, call, code, t0 + (k + 1) * h)
                    for i, j in spots:
                        row[i] = side[j]
        if bar is not None and k % 200 == 0:
            bar.update(min(200, n_steps - bar.n))
    return "completed", ""


CHUNK_SECONDS = 0.05
"""About this long per call of the C loop: Ctrl-C and the progress bar are seen between calls."""


def _native_loop(native: cloop.NativeLoop, plan: _Plan, ops: list[Op], steppers: list[Stepped], rec: _Recorder,
                 t0: float, h: float, n_steps: int, record_every: int, stop_request: InterruptFlag | None,
                 bar: Any, set_at: SetAt) -> tuple[str, str]:
    loop = native.loop
    k, chunk, resume = 0, 64, False
    points = sorted(p for p in set_at if p > 0)
    for apply in set_at.get(0, ()):
        apply()
    while True:
        i = bisect.bisect_right(points, k)  # the next point with a value to set (not a scan: inputs set at every point)
        nxt = points[i] if i < len(points) else None
        if resume and nxt == k + 1:
            # a value is set at the next point: step into it alone, set, then exchange there (as
            # the Python loop does at the top of point k)
            times = t0 + np.arange(k, k + 2, dtype=np.float64) * h
            code = native.run(times, k, k, rec.address(), rec.n, rec.cap, cloop.STEP_ONLY)
            if code == cloop.STEP_FAILED:
                return _native_step_failed(native, plan, steppers, rec, times, k, k, t0, h, record_every)
            if code == cloop.HELD_FAILED:
                return _native_held_failed(native, plan, steppers, rec, t0, h)
            if code != cloop.PAUSED:
                raise CosimError(f"the C loop refused its arguments at step {k} (code {code}); "
                                 f"rerun with {cloop.ENV}=python and report this")
            k = loop.k
            if bar is not None:
                bar.update(1)
            for apply in set_at[k]:
                apply()
            resume = False
            continue
        k_end = min(n_steps, k + chunk, *([nxt - 1] if nxt is not None else []))
        times = t0 + np.arange(k, k_end + 2, dtype=np.float64) * h  # as the Python loop's t0 + k * h
        rec.room(k_end // record_every - k // record_every + 2)
        started = time.perf_counter()
        code = native.run(times, k, k_end, rec.address(), rec.n, rec.cap, resume)
        elapsed = time.perf_counter() - started
        rec.n, k_before, k = loop.n_records, k, loop.k
        if code in (cloop.NO_ROOM, cloop.BAD_LOOP):  # a bug of this module, said so, rows kept
            what = "no room for a row" if code == cloop.NO_ROOM else "a size out of range"
            raise CosimError(f"the C loop refused its arguments at step {k} ({what}); "
                             f"rerun with {cloop.ENV}=python and report this")
        if code == cloop.CALL_FAILED:
            return _call_failed(rec, ops[loop.failed][1], loop.status, float(times[k - k_before]))
        if code == cloop.RECORD_FAILED:
            return _call_failed(rec, plan.record_other[loop.failed], loop.status, float(times[k - k_before]))
        if code == cloop.STEP_FAILED:
            return _native_step_failed(native, plan, steppers, rec, times, k, k_before, t0, h, record_every)
        if code == cloop.HELD_FAILED:
            return _native_held_failed(native, plan, steppers, rec, t0, h)
        if bar is not None:
            bar.update(k - k_before)
        if code == cloop.DONE:
            return "completed", ""
        if stop_request is not None and stop_request.hit:  # Ctrl-C: stop between steps
            return _interrupted(plan, rec, k, float(times[k - k_before]), record_every, stop_request)
        resume = True
        chunk = int(min(1 << 16, max(64, chunk * CHUNK_SECONDS / max(elapsed, 1e-6))))


def _native_step_failed(native: cloop.NativeLoop, plan: _Plan, steppers: list[Stepped], rec: _Recorder,
                        times: np.ndarray, k: int, k_first: int, t0: float, h: float,
                        record_every: int) -> tuple[str, str]:
    """The C loop's doStep at point ``k`` failed: its messages, as the Python loop reports them."""
    loop = native.loop
    name, comp, _ = steppers[loop.failed]
    st = native.steppers[loop.failed]
    n_log = len(comp.log) - (comp.log_count.value - st.log_before)  # the failed step's messages
    if st.terminated:
        comp.asked_to_terminate(n_log, st.last_time)
    return _step_failed(plan, rec, name, comp, n_log, loop.status, float(times[k - k_first]),
                        t0 + (k + 1) * h, k % record_every == 0)


def _native_held_failed(native: cloop.NativeLoop, plan: _Plan, steppers: list[Stepped], rec: _Recorder,
                        t0: float, h: float) -> tuple[str, str]:
    """The C loop's read of a held output after the step from point ``loop.k`` failed: said as the
    Python loop says it."""
    loop = native.loop
    call = plan.held[steppers[loop.failed][0]][native.steppers[loop.failed].held_failed]
    return _call_failed(rec, call, loop.status, t0 + (loop.k + 1) * h)


def _interrupted(plan: _Plan, rec: _Recorder, k: int, t: float, record_every: int,
                 stop_request: InterruptFlag) -> tuple[str, str]:
    if k % record_every:  # the last completed point is always kept
        try:
            for read in plan.record_other:
                read()
        except CosimError:
            pass  # the row keeps what it had: the Real outputs of that point are in it
        plan.row[0] = t
        rec.add(plan.row)
    return "interrupted", (f"interrupted ({getattr(stop_request, 'name', 'SIGINT')}) at t = {t:.9g} s; "
                           "rows up to there are complete")


def _call_failed(rec: _Recorder, call: FmiCall, code: int, t: float) -> tuple[str, str]:
    """A get or set that failed (or returned no FMI status) at the exchange of point ``t``: the
    run stops there as for a failed doStep; the rows before it are kept."""
    if code == 4:  # after fmi2Fatal no FMU call is allowed, not even fmi2FreeInstance
        call.comp.fatal, call.comp._alive = True, False
    return "error", (f"{call.what} returned {status_name(code)} at t = {t:.9g} s{call.comp.last_log()} "
                     "(the run stopped there; the rows before it are complete)")


def _step_failed(plan: _Plan, rec: _Recorder, name: str, comp: FmuComponent, n_log: int, code: int, t: float,
                 t_next: float, recorded: bool) -> tuple[str, str]:
    """A doStep that returned ``code`` > Warning (or no FMI status) in the step from ``t``.  A
    refused step (Discard: the plant's fall) adds a row at ``t_next`` (not t + h) with the state
    it reached, Fatal one of NaN (nothing can be read); after an Error, or a status that is none,
    the FMU is still at ``t``: the row of ``t`` is kept (added when ``recorded`` says it was not)."""
    if code == 4:  # after fmi2Fatal no FMU call is allowed, not even fmi2FreeInstance
        comp.fatal, comp._alive = True, False
    msg = f"{comp.step_failure(n_log, code)} (in the step from t = {t:.9g} s to {t_next:.9g} s; the run stopped there)"
    if code not in (2, 4):  # after Fatal nothing can be read: the row of t_next says so with NaN
        if not recorded:
            plan.row[0] = t
            rec.add(plan.row)
        return "error", msg
    status = _stopped(plan, name, t_next)
    rec.add(plan.row)
    return status, msg


def _stopped(plan: _Plan, name: str, t_next: float) -> str:
    """Fill the row with the failing component's outputs at the time it reached (the rest NaN);
    "fallen" or "error"."""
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
    return "fallen" if fallen else "error"


def _progress(n_steps: int, progress: bool | None):
    if progress is False:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=n_steps, unit="step", delay=2.0, mininterval=0.5, file=sys.stderr,
                disable=None if progress is None else not progress, leave=False)
