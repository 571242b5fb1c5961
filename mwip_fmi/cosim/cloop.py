"""The master's loop in C (``cloop.c``, compiled on ``pip install`` as ``mwip_fmi.cosim._cloop``):
the plan of :mod:`mwip_fmi.cosim.loop` as C structures, run a chunk of steps per call.

Python's own cost of an FMI call through ctypes (about 1-3 us here) is larger than a step of
the standalone C FMUs (0.3 us), so a loop of six calls per step in Python would cost 15-20 us
per step whatever the FMUs do; in C it costs the FMUs' work.  The loop is used when every
call of the plan is a bare C function (fmpy's); a plan with a Python call in it (a test
recording calls, say) runs in Python.  ``MWIP_FMI_LOOP=python`` forces the Python loop.
"""
from __future__ import annotations

import ctypes
import importlib.util
import os
from functools import lru_cache
from typing import Any, Sequence

from .component import FmiCall
from .errors import CosimError

DONE, PAUSED, CALL_FAILED, RECORD_FAILED, STEP_FAILED, NO_ROOM, BAD_LOOP, HELD_FAILED = range(8)
AS_IS, FROM_INT, FROM_BOOL = range(3)
STEP_ONLY = 2
"""``resume`` of ``mwc_run``: one step, then a pause before the exchange (a value set at that point)."""
ENV = "MWIP_FMI_LOOP"


class Call(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("instance", ctypes.c_void_p), ("vr", ctypes.c_void_p),
                ("n", ctypes.c_size_t), ("values", ctypes.c_void_p), ("fmi3", ctypes.c_int32),
                ("convert", ctypes.c_int32), ("first", ctypes.c_int32), ("n_copies", ctypes.c_int32),
                ("copies", ctypes.POINTER(ctypes.c_int32))]


class Stepper(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("instance", ctypes.c_void_p), ("fmi3", ctypes.c_int32),
                ("terminated", ctypes.c_int32), ("log_count", ctypes.POINTER(ctypes.c_long)),
                ("log_before", ctypes.c_long), ("last_time", ctypes.c_double), ("held", ctypes.POINTER(Call)),
                ("n_held", ctypes.c_int32), ("held_failed", ctypes.c_int32)]


class Loop(ctypes.Structure):
    _fields_ = [("row", ctypes.POINTER(ctypes.c_double)), ("width", ctypes.c_int32),
                ("n_hot", ctypes.c_int32), ("n_record", ctypes.c_int32), ("n_steppers", ctypes.c_int32),
                ("hot", ctypes.POINTER(Call)), ("record", ctypes.POINTER(Call)),
                ("steppers", ctypes.POINTER(Stepper)), ("n_steps", ctypes.c_int64),
                ("record_every", ctypes.c_int64), ("h", ctypes.c_double),
                ("records", ctypes.POINTER(ctypes.c_double)), ("n_records", ctypes.c_int64),
                ("k", ctypes.c_int64), ("failed", ctypes.c_int32), ("status", ctypes.c_int32),
                ("records_cap", ctypes.c_int64)]


@lru_cache(maxsize=None)
def _load() -> tuple[Any, str]:
    spec = importlib.util.find_spec("mwip_fmi.cosim._cloop")
    if spec is None or not spec.origin:
        return None, ("mwip_fmi.cosim._cloop was not compiled when mwip-fmi was installed (no C compiler "
                      "then?); reinstall with one to get the C loop")
    try:
        lib = ctypes.CDLL(spec.origin)  # releases the GIL: the FMUs that run Python take it per call
    except OSError as e:
        return None, f"cannot load {spec.origin}: {e}"
    try:
        lib.mwc_abi.restype = ctypes.c_int64
        abi = lib.mwc_abi()
        want = ctypes.sizeof(Stepper) * 1000000 + ctypes.sizeof(Loop) * 1000 + ctypes.sizeof(Call)
    except AttributeError:
        return None, f"{spec.origin} is not the loop library of this mwip-fmi (no mwc_abi): reinstall mwip-fmi"
    if abi != want:
        return None, (f"{spec.origin} was compiled from another version of cloop.c (layout {abi}, this one "
                      f"needs {want}): reinstall mwip-fmi (`pip install -e .` in a checkout)")
    lib.mwc_run.argtypes = [ctypes.POINTER(Loop), ctypes.POINTER(ctypes.c_double), ctypes.c_int64,
                            ctypes.c_int64, ctypes.c_int]
    lib.mwc_run.restype = ctypes.c_int
    return lib, ""


def library() -> tuple[Any, str]:
    """The compiled loop and "", or None and why not (``MWIP_FMI_LOOP``: "c", the default, or "python").
    With ``MWIP_FMI_LOOP=c`` a loop that cannot be used is an error (unset, the Python loop runs
    and the results' settings say why)."""
    choice = os.environ.get(ENV, "").strip().lower()
    if choice == "python":
        return None, f"{ENV}=python"
    if choice not in ("", "c"):
        raise CosimError(f"{ENV}={os.environ[ENV]!r}: expected 'c' (the default) or 'python'")
    lib, why = _load()
    if lib is None and choice == "c":  # asked for by name: no silent fallback
        raise CosimError(f"{ENV}=c but the C loop cannot be used: {why}")
    return lib, why


def _bare(call: FmiCall) -> Call | None:
    """``call`` as a C structure, or None when it is not a bare C call of the known shapes."""
    if not isinstance(call.fn, ctypes._CFuncPtr) or len(call.args) not in (4, 5):
        return None
    instance, vr, n, values = call.args[:4]
    convert, first = AS_IS, 0
    if call.side is not None:
        kind = call.side._type_
        if kind is ctypes.c_bool:
            convert = FROM_BOOL
        elif ctypes.sizeof(kind) == ctypes.sizeof(ctypes.c_int) and kind(-1).value == -1:
            convert = FROM_INT
        else:
            return None
        first = call.spots[0][0] if call.spots else 0
        if list(call.spots) != [(first + j, j) for j in range(n)]:
            return None
    return Call(fn=ctypes.cast(call.fn, ctypes.c_void_p).value, instance=_address(instance),
                vr=ctypes.cast(vr, ctypes.c_void_p).value, n=n, values=ctypes.cast(values, ctypes.c_void_p).value,
                fmi3=len(call.args) == 5, convert=convert, first=first)


def _address(instance: Any) -> int | None:
    return instance.value if isinstance(instance, ctypes.c_void_p) else instance


class NativeLoop:
    """A plan as C structures, ready for :meth:`run`; keeps alive every buffer they point to."""

    def __init__(self, lib: Any, row: ctypes.Array, hot: list[Call], record: list[Call],
                 steppers: list[Stepper], n_steps: int, record_every: int, h: float,
                 keep: list[Any]) -> None:
        for what, value in (("steps", n_steps), ("record_every", record_every)):
            if not 0 <= value < 2**63 or (what == "record_every" and value < 1):  # the C fields are int64
                raise CosimError(f"the C loop cannot take {what} = {value}")
        self.lib, self._keep = lib, keep
        self.hot = (Call * max(1, len(hot)))(*hot)
        self.record = (Call * max(1, len(record)))(*record)
        self.steppers = (Stepper * max(1, len(steppers)))(*steppers)
        self.loop = Loop(row=ctypes.cast(row, ctypes.POINTER(ctypes.c_double)), width=len(row), n_hot=len(hot),
                         n_record=len(record), n_steppers=len(steppers), hot=self.hot, record=self.record,
                         steppers=self.steppers, n_steps=n_steps, record_every=record_every, h=h)

    def run(self, times: Any, k_first: int, k_end: int, records: int, n_records: int, cap: int,
            resume: bool | int) -> int:
        """Steps from point ``loop.k`` to ``k_end`` (see ``mwc_run``); ``times`` is a float64
        array of the times of points ``k_first ...``, ``records`` the address of ``cap`` rows
        (the C writes none beyond them); ``resume`` = :data:`STEP_ONLY`: only the step from
        ``loop.k``, paused before the next exchange."""
        if len(times) < k_end - k_first + 1:
            raise CosimError(f"the C loop needs the times of points {k_first} .. {k_end}, got {len(times)}")
        self.loop.records = ctypes.cast(records, ctypes.POINTER(ctypes.c_double))
        self.loop.n_records = n_records
        self.loop.records_cap = cap
        return self.lib.mwc_run(ctypes.byref(self.loop), times.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                                k_first, k_end, int(resume))


def prepare(row: ctypes.Array, ops: Sequence[tuple[list[tuple[int, int]], FmiCall]],
            record: Sequence[FmiCall], steppers: Sequence[Any], log_counts: Sequence[ctypes.c_long],
            n_steps: int, record_every: int, h: float,
            held: Sequence[Sequence[FmiCall]] = ()) -> tuple[NativeLoop | None, str]:
    """The loop in C for these calls, or None and why it runs in Python.  ``held[i]``: the reads
    of stepper i's held outputs, made after a step in which it logged a message."""
    lib, why = library()
    if lib is None:
        return None, why
    keep: list[Any] = []
    hot: list[Call] = []
    for copies, call in ops:
        c = _bare(call)
        if c is None:
            return None, f"{call.what} is not a bare C call"
        flat = (ctypes.c_int32 * max(1, 2 * len(copies)))(*[i for pair in copies for i in pair])
        keep.append(flat)
        c.n_copies, c.copies = len(copies), flat
        hot.append(c)
    rec = []
    for call in record:
        c = _bare(call)
        if c is None:
            return None, f"{call.what} is not a bare C call"
        rec.append(c)
    steps = []
    held = list(held) or [[] for _ in steppers]
    for step, count, reads in zip(steppers, log_counts, held):
        native = getattr(step, "native", None)
        if native is None:
            return None, "a doStep is not a bare C call"
        calls = [_bare(call) for call in reads]
        if None in calls:
            return None, f"{reads[calls.index(None)].what} is not a bare C call"
        array = (Call * max(1, len(calls)))(*calls)
        keep.append(array)
        fn, instance, fmi3 = native
        steps.append(Stepper(fn=ctypes.cast(fn, ctypes.c_void_p).value, instance=_address(instance), fmi3=fmi3,
                             log_count=ctypes.pointer(count), held=array, n_held=len(calls)))
    return NativeLoop(lib, row, hot, rec, steps, n_steps, record_every, h, keep), ""
