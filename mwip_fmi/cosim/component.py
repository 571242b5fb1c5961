"""One FMU instance in a co-simulation: fmpy's ``FMU2Slave`` or ``FMU3Slave`` with names,
types and a log.

Everything that differs between FMI 2.0 and FMI 3.0 is chosen once from the model
description (like fmpy's ``instantiate_fmu``): the [`Fmi`][mwip_fmi.cosim.component.Fmi] table of C functions and
`FmuComponent._instantiate`.  The master sees one interface, so a system may mix
FMI 2.0 and FMI 3.0 components.
"""
from __future__ import annotations

import ctypes
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .archive import model_description
from .binaries import binary_kind, is_native, is_standalone
from .errors import CosimError, SSPError
from .units import ssp_type

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def status_name(status: int) -> str:
    """"ERROR" for 3; a value that is no FMI status (99, -1) says so (the master treats it as an error)."""
    return _STATUS[status] if 0 <= status < len(_STATUS) else f"{status} (not an FMI status)"


def failed(status: int) -> bool:
    """Above Warning, or no FMI status at all."""
    return not 0 <= status <= 1
TOOL = "mwip-fmi"  # the tool name of our vendor annotations in a model description
# set once an FMU whose linux64 binary is not ours was loaded (pythonfmu's own, whose library
# destructor is unsafe at process exit, or another tool's we cannot vouch for; see
# mwip_fmi.cli.entry); the native runtime and the standalone C have no such destructor
pythonfmu_binary_loaded = False


@dataclass(frozen=True)
class Fmi:
    """What the master calls, per FMI version: the C functions for each SSP type and fmpy's
    method names (FMI 3.0 getters/setters take the number of values as one more argument)."""

    version: str
    get: dict[str, str]  # SSP type -> C getter
    set: dict[str, str]
    do_step: str
    c_types: dict[str, Any]  # SSP type -> ctypes value type
    py_set: dict[str, str]  # SSP type -> fmpy setter
    state: tuple[str, str, str, str]  # fmpy: get, set, serialize, deserialize the FMU state
    reset: str = ""  # the C function back to the instantiated state

    @property
    def fmi3(self) -> bool:
        return self.version == "3.0"


FMI = {
    "2.0": Fmi("2.0", {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"},
               {"Real": "fmi2SetReal", "Integer": "fmi2SetInteger", "Boolean": "fmi2SetBoolean"}, "fmi2DoStep",
               {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int},
               {"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean"},
               ("getFMUstate", "setFMUstate", "serializeFMUstate", "deSerializeFMUstate"), "fmi2Reset"),
    "3.0": Fmi("3.0", {"Real": "fmi3GetFloat64", "Integer": "fmi3GetInt32", "Boolean": "fmi3GetBoolean"},
               {"Real": "fmi3SetFloat64", "Integer": "fmi3SetInt32", "Boolean": "fmi3SetBoolean"}, "fmi3DoStep",
               {"Real": ctypes.c_double, "Integer": ctypes.c_int32, "Boolean": ctypes.c_bool},
               {"Real": "setFloat64", "Integer": "setInt32", "Boolean": "setBoolean"},
               ("getFMUState", "setFMUState", "serializeFMUState", "deserializeFMUState"), "fmi3Reset"),
}
_SUPPORTED = {"2.0": ("Real", "Integer", "Enumeration", "Boolean"), "3.0": ("Float64", "Int32", "Boolean")}


def unsupported(md: Any, label: str, model_exchange: bool = False) -> str:
    """Why the master cannot run the FMU of model description ``md`` ("" if it can): another FMI
    version, no co-simulation interface (Model Exchange or Scheduled Execution only; with
    ``model_exchange``, an FMU run alone, Model Exchange is fine: fmpy integrates it), or clocks.

    Variables of a type the master does not exchange (String, Binary, arrays, FMI 3.0's other
    number types: :func:`not_exchanged`) are no reason: they stay at their start values, and only
    connecting, setting or recording one is refused (:func:`refuse_not_exchanged`)."""
    interfaces = [k for k, a in (("Model Exchange", "modelExchange"), ("Scheduled Execution", "scheduledExecution"))
                  if getattr(md, a, None) is not None]
    if md.fmiVersion not in FMI:
        return f"{label} is an FMI {md.fmiVersion} FMU; the master runs FMI 2.0 and 3.0 co-simulation FMUs"
    if md.coSimulation is None and "Model Exchange" in interfaces and not model_exchange:
        return (f"{label} has no co-simulation interface (Model Exchange only): the master steps co-simulation "
                f"FMUs and has no ODE solver of its own (run it alone: `mwip-fmi run {label}` integrates it with "
                "fmpy's CVODE)")
    if md.coSimulation is None and "Model Exchange" not in interfaces:
        return (f"{label} has no co-simulation interface ({' and '.join(interfaces) or 'no interface'} only): the "
                "master steps co-simulation FMUs and does not run Scheduled Execution (FMI 3.0 clocks)")
    clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
    if clocks:
        return (f"{label} has clocks ({_names(clocks)}): the master does not support FMI 3.0 clocks "
                "(no Event Mode, no clock activation)")
    return ""


def not_exchanged(md: Any) -> dict[str, Any]:
    """The variables of ``md`` the master does not exchange, by name: arrays (FMI 3.0 ``Dimension``)
    and types other than Real, Integer, Enumeration, Boolean (FMI 2.0) or Float64, Int32, Boolean
    (FMI 3.0).  They keep their start values; none is connected, set or recorded."""
    ok = _SUPPORTED.get(md.fmiVersion, ())
    return {v.name: v for v in md.modelVariables
            if (getattr(v, "dimensions", None) or v.type not in ok) and v.type != "Clock"}


def kind_of(v: Any) -> str:
    """``String``, ``Float32``, ``Float64 array``: what a variable is, in a message."""
    return f"{v.type} array" if getattr(v, "dimensions", None) else v.type


def exchanged_types(md: Any) -> str:
    """``"scalar Float64, Int32, Boolean (FMI 3.0)"``: what the master exchanges, in a message."""
    return f"scalar {', '.join(_SUPPORTED.get(md.fmiVersion, ()))} (FMI {md.fmiVersion})"


def refuse_not_exchanged(md: Any, name: str, what: str) -> CosimError:
    """The error for ``what`` (``"--set x"``, ``"connection a.y -> b.x"``) on the variable ``name``
    that the master does not exchange."""
    v = not_exchanged(md)[name]
    return CosimError(f"{what}: {name} is {_a(kind_of(v))} variable, which the master does not exchange (it "
                      f"exchanges {exchanged_types(md)}); such a variable stays at its start value and cannot be "
                      "connected, set or recorded")


def not_exchanged_note(md: Any) -> str:
    """One line for ``info`` and a run's notes: which variables stay at their start values ("" if none)."""
    skipped = not_exchanged(md)
    if not skipped:
        return ""
    return (f"not exchanged by the master (they stay at their start values, not recorded; connecting or setting "
            f"one is refused): {_names([f'{n} ({kind_of(v)})' for n, v in skipped.items()], 6)}")


def _a(word: str) -> str:
    return f"{'an' if word[:1].lower() in 'aeiou' else 'a'} {word}"


def _names(items: list[str], n: int = 4) -> str:
    """The first ``n`` of ``items`` and how many more."""
    return ", ".join(items[:n]) + (f" and {len(items) - n} more" if len(items) > n else "")


@dataclass(frozen=True)
class FmiCall:
    """One prepared bare C call: ``fn(*args)`` returns the FMI status.  The master's loop calls
    ``fn`` itself (no Python frame in between); calling the object checks the status too."""

    fn: Callable[..., int]
    args: tuple
    what: str  # names the call in an error: "component 'plant': fmi2GetReal"
    comp: "FmuComponent"
    held: bool = False  # outputs the FMU changes only in a step it refuses or logs in (see held_outputs)
    side: ctypes.Array | None = None  # a get of booleans/integers goes to this buffer first,
    spots: tuple[tuple[int, int], ...] = ()  # then row[i] = side[j] for every (i, j)
    row: ctypes.Array | None = None

    def __call__(self) -> None:
        if failed(self.fn(*self.args)):
            raise self.failed()
        for i, j in self.spots:
            self.row[i] = self.side[j]  # the int (or bool) as a double

    def failed(self) -> CosimError:
        return CosimError(f"{self.what} failed{self.comp.last_log()}")


class ComponentPool:
    """Loaded FMU instances kept between runs: a run takes one (fmi2Reset instead of unzipping,
    loading and instantiating again) and gives it back.  One per process; not thread-safe.

    Pass it to [`run`][mwip_fmi.cosim.master.run] as ``pool``; a reset instance gives exactly the
    numbers of a fresh one.  [`close`][mwip_fmi.cosim.component.ComponentPool.close] frees them.

    Examples
    --------
    >>> from mwip_fmi.cosim import run
    >>> from mwip_fmi.cosim.component import ComponentPool
    >>> pool = ComponentPool()
    >>> a = run("build/ssp/plant_smc1.ssp", stop=0.2, pool=pool, progress=False)
    >>> b = run("build/ssp/plant_smc1.ssp", stop=0.2, pool=pool, progress=False)  # no reload
    >>> bool((a["plant.th_b"] == b["plant.th_b"]).all())
    True
    >>> pool.close()
    """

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
    """Load, parameterise, step and query one FMI 2.0 or 3.0 co-simulation FMU by variable name."""

    def __init__(self, name: str, fmu: str | Path, start_time: float = 0.0) -> None:
        from fmpy import extract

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
        problem = unsupported(self.md, self.path.name)
        if problem:
            raise CosimError(f"component {name!r}: {problem}")
        self.start_time = start_time
        self._describe()
        global pythonfmu_binary_loaded
        kind = binary_kind(self.path)
        pythonfmu_binary_loaded |= not (is_native(kind) or is_standalone(kind))
        self.unzipdir = extract(str(self.path))
        self.held_outputs = self._held_outputs()
        try:
            self.fmu = self._instantiate()
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot instantiate {self.path.name}: {e}{self.last_log()}") from None
        self._step = self.stepper()
        self._alive = True
        self.fatal = False  # after fmiXFatal no FMU call is allowed, not even fmiXFreeInstance

    def _instantiate(self):
        """fmpy's slave for this FMI version, instantiated (FMI 2.0: experiment set up; FMI 3.0
        gets the start time at fmi3EnterInitializationMode)."""
        args = dict(guid=self.md.guid, unzipDirectory=self.unzipdir,
                    modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        if self.api.fmi3:
            from fmpy.fmi3 import FMU3Slave

            fmu = FMU3Slave(**args)
            fmu.instantiate(loggingOn=True, logMessage=lambda env, status, category, message:
                            self._log(env, None, status, category, message))
            return fmu
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        fmu = FMU2Slave(**args)
        fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        fmu.setupExperiment(startTime=self.start_time)
        return fmu

    def _log(self, env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        self.log_count.value += 1
        self.log.append((_STATUS[status] if 0 <= status < len(_STATUS) else str(status),
                         message.decode("utf-8", "replace")))

    def _describe(self) -> None:
        """What the master reads off ``self.md``: the API, the variables by name and type, the
        exchanged inputs and outputs and their direct dependencies, and an empty log."""
        self.api = FMI[self.md.fmiVersion]
        self.fmi_version = self.api.version
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.types = {v.name: ssp_type(v) for v in self.md.modelVariables}  # Real, Integer, Boolean
        self.skipped = not_exchanged(self.md)  # at their start values: never connected, set or recorded
        scalars = [v for v in self.md.modelVariables if v.name not in self.skipped]
        self.outputs = [v.name for v in scalars if v.causality == "output"]
        self.inputs = [v.name for v in scalars if v.causality == "input"]
        self.feedthrough = self._feedthrough()
        self.log: list[tuple[str, str]] = []
        self.log_count = ctypes.c_long(0)  # messages the FMU has logged: the C loop reads it before a step

    def last_log(self, n: int = 2) -> str:
        msgs = [m for s, m in self.log[-n:] if s != "OK"]
        return ("; FMU says: " + " | ".join(msgs)) if msgs else ""

    def _held_outputs(self) -> frozenset[str]:
        """Outputs the FMU declares to change only in a step it refuses (fmiXDiscard or worse) or in
        a step in which it logs a message:
        ``<VendorAnnotations><Tool name="mwip-fmi"><HeldOutputs names="fallen"/>`` (FMI 2.0; in FMI
        3.0 ``<Annotations><Annotation type="mwip-fmi">``), the plant's ``fallen`` (its fall with
        fall_action = hold is an OK step that logs a Warning).  After a step that succeeded
        without a message the master need not read them again."""
        from .archive import parse_xml

        md_file = Path(self.unzipdir) / "modelDescription.xml"
        try:
            root = parse_xml(md_file, f"component {self.name!r}: {self.path.name}", "modelDescription.xml")
        except SSPError:
            return frozenset()  # then every kept row reads them
        names: set[str] = set()
        for el in [*root.iterfind(f"VendorAnnotations/Tool[@name='{TOOL}']/HeldOutputs"),
                   *root.iterfind(f"Annotations/Annotation[@type='{TOOL}']/HeldOutputs")]:
            names.update(el.get("names", "").split())
        return frozenset(names & set(self.outputs))

    def _feedthrough(self) -> dict[str, list[str]]:
        """Inputs each output depends on directly (all inputs if the FMU does not say)."""
        out = {}
        for u in self.md.outputs:
            if u.variable.name in self.skipped:
                continue
            deps = u.dependencies
            out[u.variable.name] = ([d.name for d in deps if d.name not in self.skipped] if deps is not None
                                    else list(self.inputs))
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
        if name in self.skipped:
            raise refuse_not_exchanged(self.md, name, f"component {self.name!r} ({self.path.name}): setting {name}")
        kind = "Integer" if self.types[name] == "Enumeration" else self.types[name]
        getattr(self.fmu, self.api.py_set[kind])(vr, [typed_value(v, value, where, f"{self.name}.{name}")])

    def getter(self, names: list[str]):
        """A fast function returning the values of ``names`` (floats; booleans as 0/1)."""
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for i, n in enumerate(names):
            v = self.var(n)
            kind = self._kind(n)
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

    def _kind(self, name: str) -> str:
        """Real, Integer or Boolean: how the master reads and writes ``name``."""
        t = self.types[self.var(name).name]
        return t if t in ("Real", "Boolean") else "Integer"

    def _bare(self, kind: str, getter: bool, vrs: list[int], values: ctypes.Array | Any
              ) -> tuple[Callable[..., int], tuple]:
        """The C function and arguments of a get/set call of ``kind`` for ``vrs`` on ``values``."""
        fname = (self.api.get if getter else self.api.set)[kind]
        raw, comp, n = self.fmi(fname), self.fmu.component, len(vrs)
        vr = (ctypes.c_uint * n)(*vrs)
        return raw, ((comp, vr, n, values, n) if self.api.fmi3 else (comp, vr, n, values))

    def _call(self, kind: str, getter: bool, vrs: list[int], values: ctypes.Array | Any) -> Callable[[], int]:
        """A bare get/set C call of ``kind`` for ``vrs`` on the buffer ``values``."""
        raw, args = self._bare(kind, getter, vrs, values)
        return lambda: raw(*args)

    def _reader(self, kind: str, vrs: list[int]):
        n = len(vrs)
        val = (self.api.c_types[kind] * n)()
        call = self._call(kind, True, vrs, val)  # the bare C function: no per-call wrapping
        fname = self.api.get[kind]

        def read():
            if failed(call()):
                raise CosimError(f"component {self.name!r}: {fname} failed{self.last_log()}")
            return val
        return read

    # the master's fast path: bare C calls into a shared row of doubles -----------------
    def fmi(self, function: str):
        """The bare C function ``function`` of this FMU (e.g. ``"fmi2GetReal"``, ``"fmi3DoStep"``).

        Every call of the master's loop goes through a function taken from here, so this is
        the one place a test wraps to record the loop's FMI calls."""
        return self.fmu._functions[function]

    def reader_into(self, names: list[str], row: ctypes.Array, offset: int) -> FmiCall:
        """A call writing the values of ``names`` to ``row[offset:offset + len(names)]``:
        one get call straight into ``row`` for Real names (booleans/integers via their own
        call, stored as 0/1 / floats)."""
        kinds = {self._kind(n) for n in names}
        if len(kinds) != 1:
            raise CosimError(f"component {self.name!r}: reader_into needs names of one type, got {sorted(kinds)}")
        kind = kinds.pop()
        n = len(names)
        vrs = [self.vars[k].valueReference for k in names]
        what = f"component {self.name!r}: {self.api.get[kind]}"
        held = all(k in self.held_outputs for k in names)
        if kind == "Real":
            target = ctypes.cast(ctypes.byref(row, offset * ctypes.sizeof(ctypes.c_double)),
                                 ctypes.POINTER(ctypes.c_double))
            return FmiCall(*self._bare(kind, True, vrs, target), what, self, held)
        val = (self.api.c_types[kind] * n)()
        return FmiCall(*self._bare(kind, True, vrs, val), what, self, held, val,
                       tuple((offset + i, i) for i in range(n)), row)

    def writer_from(self, names: list[str], row: ctypes.Array, offset: int) -> FmiCall:
        """A call setting the Real inputs ``names`` from ``row[offset:offset + len(names)]``
        with one set call (no copy)."""
        self._check_real(names)
        source = ctypes.cast(ctypes.byref(row, offset * ctypes.sizeof(ctypes.c_double)),
                             ctypes.POINTER(ctypes.c_double))
        return FmiCall(*self._bare("Real", False, [self.vars[k].valueReference for k in names], source),
                       f"component {self.name!r}: {self.api.set['Real']} of {', '.join(names)}", self)

    def _check_real(self, names: list[str]) -> None:
        for k in names:
            if self._kind(k) != "Real":
                raise CosimError(f"component {self.name!r}: input {k} is not Real")

    def stepper(self) -> Callable[[float, float], int]:
        """doStep(t, h) as a bare call returning the status (0 OK ... 4 fatal).  An FMI 3.0
        FMU that asks to terminate the simulation gets status 2 (discard): the run stops there with
        the FMU's message, or a log entry saying so.  The function's ``native`` attribute is
        (C function, instance, FMI 3.0?) for the master's loop in C."""
        raw, comp = self.fmi(self.api.do_step), self.fmu.component
        if not self.api.fmi3:
            def step2(t: float, h: float) -> int:
                return raw(comp, t, h, 1)
            step2.native = (raw, comp, False)  # type: ignore[attr-defined]
            return step2
        flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        event, terminate, early, last = (ctypes.byref(f) for f in flags)

        def step(t: float, h: float) -> int:
            n_log = len(self.log)
            status = raw(comp, t, h, True, event, terminate, early, last)
            if 0 <= status <= 1 and flags[1].value:
                self.asked_to_terminate(n_log, flags[3].value)
                return 2
            return status
        step.native = (raw, comp, True)  # type: ignore[attr-defined]
        return step

    def asked_to_terminate(self, n_log: int, last_time: float) -> None:
        """An FMI 3.0 step set terminateSimulation: an FMU that said why (the mwip plant's fall)
        is quoted alone, else a log entry says so."""
        if len(self.log) == n_log:
            self.log.append(("DISCARD", f"{self.name}: the FMU asked to terminate the simulation "
                                        f"at t = {last_time:.9g} s"))

    def step_failure(self, n_log: int, status: int) -> str:
        """The FMU's log messages since log entry ``n_log``, for a step that returned ``status``."""
        msgs = [m for s, m in self.log[n_log:]]
        if not msgs or not 0 <= status < len(_STATUS):  # a status that is none is said, whatever was logged
            msgs.append(f"doStep returned {status_name(status)}")
        return " | ".join(msgs)

    def setter(self, names: list[str]):
        """A fast function setting real inputs ``names`` from a list of floats."""
        self._check_real(names)
        n = len(names)
        val = (ctypes.c_double * n)()
        call = self._call("Real", False, [self.vars[k].valueReference for k in names], val)
        fname = self.api.set["Real"]

        def put(values: list[float]) -> None:
            for i, x in enumerate(values):
                val[i] = x
            if failed(call()):
                raise CosimError(f"component {self.name!r}: {fname} of {', '.join(names)} failed"
                                 f"{self.last_log()}")
        return put

    # FMU state ------------------------------------------------------------------------
    def get_state(self) -> Any:
        """The FMU's state (an opaque handle for [`set_state`][mwip_fmi.cosim.component.FmuComponent.set_state] and [`serialize`][mwip_fmi.cosim.component.FmuComponent.serialize])."""
        return getattr(self.fmu, self.api.state[0])()

    def set_state(self, state: Any) -> None:
        getattr(self.fmu, self.api.state[1])(state)

    def serialize(self, state: Any) -> bytes:
        return bytes(getattr(self.fmu, self.api.state[2])(state))

    def deserialize(self, blob: bytes) -> Any:
        """A state handle from [`serialize`][mwip_fmi.cosim.component.FmuComponent.serialize]'s bytes (also of another instance)."""
        return getattr(self.fmu, self.api.state[3])(blob)

    # life cycle -------------------------------------------------------------------------
    def initialize(self) -> None:
        n_log = len(self.log)
        try:
            if self.api.fmi3:
                self.fmu.enterInitializationMode(startTime=self.start_time)
            else:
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
        status = self._step(t, h)
        if not failed(status):
            return True, ""
        if status == 4:
            self.fatal, self._alive = True, False
        return False, self.step_failure(n_log, status)

    def reset(self, start_time: float = 0.0) -> None:
        """fmiXReset (then fmi2SetupExperiment): the instance is as if just instantiated (every
        variable at its start value), ready for parameters and initialization again."""
        status = self.fmi(self.api.reset)(self.fmu.component)
        if failed(status):
            raise CosimError(f"component {self.name!r}: {self.api.reset} failed{self.last_log()}")
        self.log.clear()
        self.start_time = start_time
        if not self.api.fmi3:  # FMI 3.0 takes the start time at fmi3EnterInitializationMode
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


def typed_value(v: Any, value: Any, where: str, name: str) -> float | int | bool:
    """``value`` (a number or the text of ``--set``) as the Python value of variable ``v``'s type,
    or a clear error naming ``where``."""
    kind = ssp_type(v)
    if kind == "Real":
        return _as_real(value, where)
    if kind in ("Integer", "Enumeration"):
        return _as_int(value, where)
    return _as_bool(value, name)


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
