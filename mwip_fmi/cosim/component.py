"""One FMU instance in a co-simulation: fmpy's ``FMU2Slave`` with names, types and a log."""
from __future__ import annotations

import ctypes
import math
import shutil
from pathlib import Path
from typing import Any, Callable

from .archive import model_description
from .errors import CosimError, SSPError

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
# set once an FMU carrying pythonfmu's own linux64 binary was loaded: its library destructor
# is unsafe at process exit (see mwip_fmi.cli.entry); the native runtime has none
pythonfmu_binary_loaded = False


class ComponentPool:
    """Loaded FMU instances kept between runs: a run takes one (fmi2Reset instead of unzipping,
    loading and instantiating again) and gives it back.  One per process; not thread-safe."""

    def __init__(self) -> None:
        self._idle: dict[tuple[str, str], FmuComponent] = {}

    def take(self, name: str, fmu: str | Path, start_time: float = 0.0) -> "FmuComponent":
        """A reset instance of ``fmu`` named ``name``, or a new one."""
        comp = self._idle.pop((name, str(Path(fmu).resolve())), None)
        if comp is not None:
            try:
                comp.reset(start_time)
                return comp
            except CosimError:
                comp.free()
        return FmuComponent(name, fmu, start_time=start_time)

    def give(self, comp: "FmuComponent") -> None:
        """Keep ``comp`` for the next run (an instance that went fatal is dropped: no call is allowed)."""
        if comp.fatal or not comp._alive:
            comp.free()
            return
        key = (comp.name, str(comp.path.resolve()))
        old = self._idle.pop(key, None)
        if old is not None:
            old.free()
        self._idle[key] = comp

    def close(self) -> None:
        """Free every kept instance."""
        while self._idle:
            self._idle.popitem()[1].free()


class FmuComponent:
    """Load, parameterise, step and query one FMI 2.0 co-simulation FMU by variable name."""

    def __init__(self, name: str, fmu: str | Path, start_time: float = 0.0) -> None:
        from fmpy import extract
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.fmi1 import calloc, free

        self.name = name
        self.path = Path(fmu)
        if not self.path.exists():
            raise CosimError(f"component {name!r}: FMU {self.path} not found")
        if not self.path.is_file():
            raise CosimError(f"component {name!r}: FMU {self.path} is not a regular file")
        try:
            self.md = model_description(self.path, f"component {name!r}: {self.path.name}")
        except SSPError as e:
            raise CosimError(str(e)) from None
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise CosimError(f"component {name!r}: {self.path.name} is not an FMI 2.0 co-simulation FMU")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.feedthrough = self._feedthrough()
        self.log: list[tuple[str, str]] = []
        from .. import runtime

        global pythonfmu_binary_loaded
        pythonfmu_binary_loaded |= not runtime.is_native(runtime.binary_kind(self.path))
        self.unzipdir = extract(str(self.path))
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
            self.fmu.setupExperiment(startTime=start_time)
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot instantiate {self.path.name}: {e}{self.last_log()}") from None
        self._do_step = self.fmu._functions["fmi2DoStep"]
        self._alive = True
        self.fatal = False  # after fmi2Fatal no FMU call is allowed, not even fmi2FreeInstance

    def _log(self, env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        self.log.append((_STATUS[status] if 0 <= status < len(_STATUS) else str(status),
                         message.decode("utf-8", "replace")))

    def last_log(self, n: int = 2) -> str:
        msgs = [m for s, m in self.log[-n:] if s != "OK"]
        return ("; FMU says: " + " | ".join(msgs)) if msgs else ""

    def _feedthrough(self) -> dict[str, list[str]]:
        """Inputs each output depends on directly (all inputs if the FMU does not say)."""
        out = {}
        for u in self.md.outputs:
            deps = u.dependencies
            out[u.variable.name] = [d.name for d in deps] if deps is not None else list(self.inputs)
        return out

    # values by name ---------------------------------------------------------------------
    def var(self, name: str):
        try:
            return self.vars[name]
        except KeyError:
            raise CosimError(f"component {self.name!r} ({self.path.name}) has no variable {name!r}") from None

    def set(self, name: str, value: Any) -> None:
        v = self.var(name)
        vr = [v.valueReference]
        where = f"component {self.name!r}: {name}"
        if v.type == "Real":
            self.fmu.setReal(vr, [_as_real(value, where)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger(vr, [_as_int(value, where)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [_as_bool(value, f"{self.name}.{name}")])
        else:
            raise CosimError(f"component {self.name!r}: variable {name} of type {v.type} is not supported")

    def getter(self, names: list[str]):
        """A fast function returning the values of ``names`` (floats; booleans as 0/1)."""
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for i, n in enumerate(names):
            v = self.var(n)
            kind = "Real" if v.type == "Real" else "Boolean" if v.type == "Boolean" else "Integer"
            groups.setdefault(kind, ([], []))[0].append(i)
            groups[kind][1].append(v.valueReference)
        calls = [(idx, self._reader(kind, vrs)) for kind, (idx, vrs) in groups.items()]
        size = len(names)

        def get() -> list[float]:
            out = [0.0] * size
            for idx, read in calls:
                for i, value in zip(idx, read()):
                    out[i] = float(value)
            return out
        return get

    def _reader(self, kind: str, vrs: list[int]):
        n = len(vrs)
        lib = self.fmu
        if kind == "Real":
            from fmpy.fmi2 import fmi2Real, fmi2ValueReference
            vr_arr, val = (fmi2ValueReference * n)(*vrs), (fmi2Real * n)()
            raw = lib._functions["fmi2GetReal"]  # the bare C function: no per-call wrapping

            def read():
                if raw(lib.component, vr_arr, n, val) > 1:
                    raise CosimError(f"component {self.name!r}: fmi2GetReal failed{self.last_log()}")
                return val
            return read
        if kind == "Boolean":
            return lambda: lib.getBoolean(vrs)
        return lambda: lib.getInteger(vrs)

    # the master's fast path: bare C calls into a shared row of doubles -----------------
    def fmi(self, function: str):
        """The bare C function ``function`` of this FMU (e.g. ``"fmi2GetReal"``).

        Every call of the master's loop goes through a function taken from here, so this is
        the one place a test wraps to record the loop's FMI calls."""
        return self.fmu._functions[function]

    def reader_into(self, names: list[str], row: ctypes.Array, offset: int) -> Callable[[], None]:
        """A function writing the values of ``names`` to ``row[offset:offset + len(names)]``:
        one fmi2GetReal straight into ``row`` for Real names (booleans/integers via their own
        call, stored as 0/1 / floats)."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        kinds = {("Real" if self.var(n).type == "Real" else
                  "Boolean" if self.var(n).type == "Boolean" else "Integer") for n in names}
        if len(kinds) != 1:
            raise CosimError(f"component {self.name!r}: reader_into needs names of one type, got {sorted(kinds)}")
        kind = kinds.pop()
        n = len(names)
        vr = (fmi2ValueReference * n)(*[self.vars[k].valueReference for k in names])
        raw, comp = self.fmi(f"fmi2Get{kind}"), self.fmu.component
        if kind == "Real":
            target = ctypes.cast(ctypes.byref(row, offset * ctypes.sizeof(fmi2Real)), ctypes.POINTER(fmi2Real))

            def read() -> None:
                if raw(comp, vr, n, target) > 1:
                    raise CosimError(f"component {self.name!r}: fmi2GetReal failed{self.last_log()}")
            return read
        val = ((fmi2Boolean if kind == "Boolean" else fmi2Integer) * n)()

        def read_other() -> None:
            if raw(comp, vr, n, val) > 1:
                raise CosimError(f"component {self.name!r}: fmi2Get{kind} failed{self.last_log()}")
            for i in range(n):
                row[offset + i] = val[i]  # the int as a double

        def read_one() -> None:
            if raw(comp, vr, 1, val) > 1:
                raise CosimError(f"component {self.name!r}: fmi2Get{kind} failed{self.last_log()}")
            row[offset] = val[0]
        return read_one if n == 1 else read_other

    def writer_from(self, names: list[str], row: ctypes.Array, offset: int) -> Callable[[], None]:
        """A function setting the Real inputs ``names`` from ``row[offset:offset + len(names)]``
        with one fmi2SetReal (no copy)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        for k in names:
            if self.var(k).type != "Real":
                raise CosimError(f"component {self.name!r}: input {k} is not Real")
        n = len(names)
        vr = (fmi2ValueReference * n)(*[self.vars[k].valueReference for k in names])
        source = ctypes.cast(ctypes.byref(row, offset * ctypes.sizeof(fmi2Real)), ctypes.POINTER(fmi2Real))
        raw, comp = self.fmi("fmi2SetReal"), self.fmu.component

        def write() -> None:
            if raw(comp, vr, n, source) > 1:
                raise CosimError(f"component {self.name!r}: fmi2SetReal of {', '.join(names)} failed"
                                 f"{self.last_log()}")
        return write

    def stepper(self) -> Callable[[float, float], int]:
        """fmi2DoStep(t, h) as a bare call returning the status (0 OK ... 4 fatal)."""
        raw, comp = self.fmi("fmi2DoStep"), self.fmu.component
        return lambda t, h: raw(comp, t, h, 1)

    def step_failure(self, n_log: int, status: int) -> str:
        """The FMU's log messages since log entry ``n_log``, for a step that returned ``status``."""
        msgs = [m for s, m in self.log[n_log:]] or [f"doStep returned {_STATUS[status]}"]
        return " | ".join(msgs)

    def setter(self, names: list[str]):
        """A fast function setting real inputs ``names`` from a list of floats."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        for n in names:
            if self.var(n).type != "Real":
                raise CosimError(f"component {self.name!r}: input {n} is not Real")
        n = len(names)
        vr_arr = (fmi2ValueReference * n)(*[self.vars[k].valueReference for k in names])
        val = (fmi2Real * n)()
        lib = self.fmu
        raw = lib._functions["fmi2SetReal"]

        def put(values: list[float]) -> None:
            for i, x in enumerate(values):
                val[i] = x
            if raw(lib.component, vr_arr, n, val) > 1:
                raise CosimError(f"component {self.name!r}: fmi2SetReal of {', '.join(names)} failed"
                                 f"{self.last_log()}")
        return put

    # life cycle -------------------------------------------------------------------------
    def initialize(self) -> None:
        n_log = len(self.log)
        try:
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except Exception as e:
            if "fatal" in str(e):
                self.fatal, self._alive = True, False  # after fmi2Fatal no call is allowed
            raise CosimError(f"component {self.name!r}: initialization failed{self.last_log(3)} ({e})") from None
        errors = [m for s, m in self.log[n_log:] if s in ("ERROR", "FATAL")]
        if errors:  # an FMU may report a failed initialisation in its log only
            raise CosimError(f"component {self.name!r} ({self.path.name}): {' | '.join(errors)}")

    def do_step(self, t: float, h: float) -> tuple[bool, str]:
        """Step; returns (ok, message from the FMU's log when not ok)."""
        n_log = len(self.log)
        status = self._do_step(self.fmu.component, t, h, 1)
        if status <= 1:
            return True, ""
        if status == 4:
            self.fatal, self._alive = True, False
        return False, self.step_failure(n_log, status)

    def reset(self, start_time: float = 0.0) -> None:
        """fmi2Reset, then fmi2SetupExperiment: the instance is as if just instantiated (every
        variable at its start value), ready for parameters and initialization again."""
        status = self.fmi("fmi2Reset")(self.fmu.component)
        if status > 1:
            raise CosimError(f"component {self.name!r}: fmi2Reset failed{self.last_log()}")
        self.log.clear()
        self.fmu.setupExperiment(startTime=start_time)

    def free(self) -> None:
        if getattr(self, "_alive", False):
            self._alive = False
            try:
                self.fmu.terminate()
            except Exception:
                pass  # a discarded or failed FMU may refuse terminate; free it anyway
            self.fmu.freeInstance()
            shutil.rmtree(self.unzipdir, ignore_errors=True)


def _as_bool(value: Any, name: str) -> bool:
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("true", "1"):
            return True
        if v in ("false", "0"):
            return False
        raise CosimError(f"{name} = {value!r} is not a Boolean (true/false/1/0)")
    if isinstance(value, float) and math.isnan(value):
        raise CosimError(f"{name} = nan is not a Boolean")
    return bool(value)


INT_MIN, INT_MAX = -2**31, 2**31 - 1
"""fmi2Integer is a 32-bit C int: a larger value would wrap (4294967301 -> 5)."""


def _as_real(value: Any, where: str) -> float:
    if isinstance(value, bool):
        return float(value)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise CosimError(f"{where} = {value!r} is not a number") from None


def _as_int(value: Any, where: str) -> int:
    """An exact integer in fmi2Integer's range; "7", 7 and 7.0 are fine, "7.5", nan and 1e30 are not."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, str):
        text = value.strip()
        try:
            n = int(text)
        except ValueError:
            try:
                x = float(text)
            except ValueError:
                raise CosimError(f"{where} = {value!r} is not an integer") from None
            n = _integral(x, value, where)
    elif isinstance(value, float):
        n = _integral(value, value, where)
    else:
        try:
            n = int(value)
        except (TypeError, ValueError):
            raise CosimError(f"{where} = {value!r} is not an integer") from None
        if n != value:
            raise CosimError(f"{where} = {value!r} is not an integer")
    if not INT_MIN <= n <= INT_MAX:
        raise CosimError(f"{where} = {value!r} is outside the range of an FMI Integer "
                         f"[{INT_MIN}, {INT_MAX}]")
    return n


def _integral(x: float, value: Any, where: str) -> int:
    if not math.isfinite(x) or x != int(x):
        raise CosimError(f"{where} = {value!r} is not an integer")
    return int(x)
