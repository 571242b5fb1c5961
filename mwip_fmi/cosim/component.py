"""One FMU instance in a co-simulation: fmpy's ``FMU2Slave`` or ``FMU3Slave`` with names,
types and a log.

Everything that differs between FMI 2.0 and FMI 3.0 is in :class:`_Fmi` (one table per
version, chosen from the model description, like fmpy's ``instantiate_fmu``); the rest
of the master sees one interface, so systems may mix FMI 2.0 and 3.0 components.
"""
from __future__ import annotations

import ctypes
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import CosimError

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
loaded_in_process = False  # set once any FMU binary was loaded (see mwip_fmi.cli.entry)

SSP_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
             "Enumeration": "Enumeration", "Float64": "Real", "Float32": "Real", "Int8": "Integer",
             "UInt8": "Integer", "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
             "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer", "Binary": "Binary"}
"""SSP 1.0 connector type of each FMI 2.0 / 3.0 variable type."""


@dataclass(frozen=True)
class _Fmi:
    """The calls the master makes, per FMI version (fmpy method and C function names)."""

    version: str
    get_real: str  # C function: (instance, vrs, nvr, values[, nvalues]) -> status
    set_real: str
    do_step: str
    get_integer: str  # fmpy methods for the FMI 2.0 Integer / FMI 3.0 Int32 variables
    set_integer: str
    set_real_py: str
    get_state: str  # fmpy methods for FMU states: get, set, serialize, deserialize
    set_state: str
    serialize: str
    deserialize: str

    @property
    def fmi3(self) -> bool:
        return self.version == "3.0"


_FMI = {"2.0": _Fmi("2.0", "fmi2GetReal", "fmi2SetReal", "fmi2DoStep", "getInteger", "setInteger", "setReal",
                    "getFMUstate", "setFMUstate", "serializeFMUstate", "deSerializeFMUstate"),
        "3.0": _Fmi("3.0", "fmi3GetFloat64", "fmi3SetFloat64", "fmi3DoStep", "getInt32", "setInt32",
                    "setFloat64", "getFMUState", "setFMUState", "serializeFMUState", "deserializeFMUState")}
_INTEGER_TYPES = ("Integer", "Enumeration", "Int32")


class FmuComponent:
    """Load, parameterise, step and query one FMI 2.0 or 3.0 co-simulation FMU by variable name."""

    def __init__(self, name: str, fmu: str | Path, start_time: float = 0.0) -> None:
        from fmpy import extract, read_model_description

        self.name = name
        self.path = Path(fmu)
        if not self.path.exists():
            raise CosimError(f"component {name!r}: FMU {self.path} not found")
        try:
            self.md = read_model_description(str(self.path), validate=False)
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot read {self.path.name}: {e}") from None
        if self.md.fmiVersion not in _FMI or self.md.coSimulation is None:
            raise CosimError(f"component {name!r}: {self.path.name} is not an FMI 2.0 or 3.0 co-simulation FMU "
                             f"(FMI {self.md.fmiVersion})")
        self.fmi = _FMI[self.md.fmiVersion]
        self.fmi_version = self.fmi.version
        self.start_time = start_time
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.types = {v.name: SSP_TYPES.get(v.type, v.type) for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.feedthrough = self._feedthrough()
        self.log: list[tuple[str, str]] = []
        global loaded_in_process
        loaded_in_process = True
        self.unzipdir = extract(str(self.path))
        try:
            self.fmu = self._instantiate()
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot instantiate {self.path.name}: {e}{self.last_log()}") from None
        self._do_step = self.fmu._functions[self.fmi.do_step]
        self._alive = True

    def _instantiate(self):
        """Instantiate (and for FMI 2.0 set up the experiment); the only version switch
        outside the :class:`_Fmi` tables."""
        args = dict(guid=self.md.guid, unzipDirectory=self.unzipdir,
                    modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        if self.fmi.fmi3:
            from fmpy.fmi3 import FMU3Slave

            fmu = FMU3Slave(**args)
            fmu.instantiate(loggingOn=True, logMessage=lambda env, status, category, message:
                            self._log(env, None, status, category, message))
            self._step_flags = tuple(ctypes.c_bool() for _ in range(3)) + (ctypes.c_double(),)
            return fmu
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        fmu = FMU2Slave(**args)
        fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        fmu.setupExperiment(startTime=self.start_time)
        return fmu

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
        if self.types[name] == "Real":
            getattr(self.fmu, self.fmi.set_real_py)(vr, [float(value)])
        elif v.type in _INTEGER_TYPES:
            if float(value) != int(float(value)):
                raise CosimError(f"component {self.name!r}: {name} = {value!r} must be an integer")
            getattr(self.fmu, self.fmi.set_integer)(vr, [int(float(value))])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [_as_bool(value, f"{self.name}.{name}")])
        else:
            raise CosimError(f"component {self.name!r}: variable {name} of type {v.type} is not supported")

    def getter(self, names: list[str]):
        """A fast function returning the values of ``names`` (floats; booleans as 0/1)."""
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for i, n in enumerate(names):
            v = self.var(n)
            kind = self.types[n] if self.types[n] in ("Real", "Boolean") else "Integer"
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
            vr_arr, val = (ctypes.c_uint * n)(*vrs), (ctypes.c_double * n)()
            fname = self.fmi.get_real
            raw = lib._functions[fname]  # the bare C function: no per-call wrapping
            args = (lib.component, vr_arr, n, val) + ((n,) if self.fmi.fmi3 else ())

            def read():
                if raw(*args) > 1:
                    raise CosimError(f"component {self.name!r}: {fname} failed{self.last_log()}")
                return val
            return read
        if kind == "Boolean":
            return lambda: lib.getBoolean(vrs)
        get_integer = getattr(lib, self.fmi.get_integer)
        return lambda: get_integer(vrs)

    def setter(self, names: list[str]):
        """A fast function setting real inputs ``names`` from a list of floats."""
        for n in names:
            self.var(n)
            if self.types[n] != "Real":
                raise CosimError(f"component {self.name!r}: input {n} is not Real")
        n = len(names)
        vr_arr = (ctypes.c_uint * n)(*[self.vars[k].valueReference for k in names])
        val = (ctypes.c_double * n)()
        lib = self.fmu
        fname = self.fmi.set_real
        raw = lib._functions[fname]
        args = (lib.component, vr_arr, n, val) + ((n,) if self.fmi.fmi3 else ())

        def put(values: list[float]) -> None:
            for i, x in enumerate(values):
                val[i] = x
            if raw(*args) > 1:
                raise CosimError(f"component {self.name!r}: {fname} of {', '.join(names)} failed"
                                 f"{self.last_log()}")
        return put

    # life cycle -------------------------------------------------------------------------
    def initialize(self) -> None:
        n_log = len(self.log)
        try:
            if self.fmi.fmi3:
                self.fmu.enterInitializationMode(startTime=self.start_time)
            else:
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
        if self.fmi.fmi3:
            event, terminate, early, last = self._step_flags
            status = self._do_step(self.fmu.component, t, h, True, ctypes.byref(event), ctypes.byref(terminate),
                                   ctypes.byref(early), ctypes.byref(last))
            if status <= 1 and terminate.value:
                return False, " | ".join(m for _, m in self.log[n_log:]) or "the FMU asked to terminate the simulation"
        else:
            status = self._do_step(self.fmu.component, t, h, 1)
        if status <= 1:
            return True, ""
        msgs = [m for s, m in self.log[n_log:]] or [f"doStep returned {_STATUS[status]}"]
        return False, " | ".join(msgs)

    # FMU state ------------------------------------------------------------------------
    def get_state(self) -> Any:
        """The FMU's state (an opaque handle, for :meth:`set_state` and :meth:`serialize`)."""
        return getattr(self.fmu, self.fmi.get_state)()

    def set_state(self, state: Any) -> None:
        getattr(self.fmu, self.fmi.set_state)(state)

    def serialize(self, state: Any) -> bytes:
        return bytes(getattr(self.fmu, self.fmi.serialize)(state))

    def deserialize(self, blob: bytes) -> Any:
        """A state handle from :meth:`serialize`'s bytes (also from another instance)."""
        return getattr(self.fmu, self.fmi.deserialize)(blob)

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
