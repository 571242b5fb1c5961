"""One FMU instance in a co-simulation: fmpy's ``FMU2Slave`` with names, types and a log."""
from __future__ import annotations

import ctypes
import math
import shutil
from pathlib import Path
from typing import Any

from .errors import CosimError

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
# set once an FMU carrying pythonfmu's own linux64 binary was loaded: its library destructor
# is unsafe at process exit (see mwip_fmi.cli.entry); the native runtime has none
pythonfmu_binary_loaded = False


class FmuComponent:
    """Load, parameterise, step and query one FMI 2.0 co-simulation FMU by variable name."""

    def __init__(self, name: str, fmu: str | Path, start_time: float = 0.0) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.fmi1 import calloc, free

        self.name = name
        self.path = Path(fmu)
        if not self.path.exists():
            raise CosimError(f"component {name!r}: FMU {self.path} not found")
        try:
            self.md = read_model_description(str(self.path), validate=False)
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot read {self.path.name}: {e}") from None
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
        if v.type == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            if float(value) != int(float(value)):
                raise CosimError(f"component {self.name!r}: {name} = {value!r} must be an integer")
            self.fmu.setInteger(vr, [int(float(value))])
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
                self._alive = False  # after fmi2Fatal no call is allowed, not even fmi2FreeInstance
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
        msgs = [m for s, m in self.log[n_log:]] or [f"doStep returned {_STATUS[status]}"]
        return False, " | ".join(msgs)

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
