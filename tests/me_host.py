"""A small Model Exchange host for the tests: the ME plant behind FmuComponent's interface.

``do_step(t, h)`` integrates [t, t + h] with classical RK4 (``substeps`` per step) over the
FMU's own derivatives, stops at every time event (``nextEventTime``), and finds a state event
(an event indicator changing sign within a substep) by bisection on the substep to ``EVENT_TOL``;
at each event it runs the event iteration.  It returns what FmuComponent.do_step returns (ok,
message): not ok where a call was refused or the FMU asked to terminate (the fall).  Written
from the FMI standard's Model Exchange pseudo-code; it is a test host, not a master.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

from fmpy import extract

from mwip_fmi.cosim.archive import model_description
from mwip_fmi.cosim.component import FmuComponent, failed

EVENT_TOL = 1e-12
"""Width (s) to which a state event is located."""


class MeComponent(FmuComponent):
    """One instance of a Model Exchange FMU, stepped as a co-simulation component."""

    def __init__(self, name: str, fmu: str | Path, start_time: float = 0.0, substeps: int = 1) -> None:
        self.name, self.path, self.start_time, self.substeps = name, Path(fmu), start_time, substeps
        self.md = model_description(self.path, self.path.name)
        assert self.md.modelExchange is not None, f"{self.path.name} is not a Model Exchange FMU"
        self._describe()  # as FmuComponent: variables, inputs, outputs, dependencies, log
        self.unzipdir = extract(str(self.path))
        self.held_outputs = frozenset()
        self.nx = len(self.md.derivatives)
        self.nz = self.md.numberOfEventIndicators or len(getattr(self.md, "eventIndicators", []) or [])
        self.fmu = self._instantiate_me()
        self._alive, self.fatal = True, False
        self.terminated = False
        self.next_event: float | None = None
        self.events: list[float] = []  # the times of the events handled in steps (time and state events)

    def _instantiate_me(self):
        args = dict(guid=self.md.guid, unzipDirectory=self.unzipdir,
                    modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=self.name)
        if self.api.fmi3:
            from fmpy.fmi3 import FMU3Model

            fmu = FMU3Model(**args)
            fmu.instantiate(loggingOn=True, logMessage=lambda env, status, category, message:
                            self._log(env, None, status, category, message))
            return fmu
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (FMU2Model, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        fmu = FMU2Model(**args)
        fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        fmu.setupExperiment(startTime=self.start_time)
        return fmu

    # the Model Exchange calls, raw (status returned, no exception) ----------------------------
    def _c(self, fn: str, *args) -> int:
        return self.fmu._functions[fn](self.fmu.component, *args)

    def _vec(self, fn2: str, fn3: str, n: int, values: list[float] | None = None) -> tuple[int, list[float]]:
        buf = (ctypes.c_double * max(n, 1))(*(values or []))
        status = self._c(fn3 if self.api.fmi3 else fn2, buf, ctypes.c_size_t(n))
        return status, list(buf[:n])

    def states(self) -> list[float]:
        return self._vec("fmi2GetContinuousStates", "fmi3GetContinuousStates", self.nx)[1]

    def derivatives(self, t: float, x: list[float]) -> list[float] | None:
        """dx/dt at (t, x), or None where a call was refused."""
        if failed(self._c("fmi3SetTime" if self.api.fmi3 else "fmi2SetTime", ctypes.c_double(t))):
            return None
        if failed(self._vec("fmi2SetContinuousStates", "fmi3SetContinuousStates", self.nx, x)[0]):
            return None
        status, dx = self._vec("fmi2GetDerivatives", "fmi3GetContinuousStateDerivatives", self.nx)
        return None if failed(status) else dx

    def indicators(self) -> list[float]:
        return self._vec("fmi2GetEventIndicators", "fmi3GetEventIndicators", self.nz)[1]

    def event(self) -> bool:
        """Event Mode and the event iteration; True when the FMU asked to terminate."""
        if self.api.fmi3:
            flags = [ctypes.c_bool() for _ in range(5)] + [ctypes.c_double()]
            while True:
                status = self._c("fmi3UpdateDiscreteStates", *(ctypes.byref(f) for f in flags))
                if failed(status) or not flags[0].value:
                    break
            terminate, defined, nxt = flags[1].value, flags[4].value, flags[5].value
        else:
            from fmpy.fmi2 import fmi2EventInfo

            info = fmi2EventInfo()
            while True:
                status = self._c("fmi2NewDiscreteStates", ctypes.byref(info))
                if failed(status) or not info.newDiscreteStatesNeeded:
                    break
            terminate, defined, nxt = info.terminateSimulation, info.nextEventTimeDefined, info.nextEventTime
        self.next_event = nxt if defined else None
        return bool(terminate) or failed(status)

    def _mode(self, event: bool) -> None:
        fn = ("fmi3EnterEventMode" if event else "fmi3EnterContinuousTimeMode") if self.api.fmi3 else \
            ("fmi2EnterEventMode" if event else "fmi2EnterContinuousTimeMode")
        self._c(fn)

    # FmuComponent's interface -----------------------------------------------------------------
    def initialize(self) -> None:
        super().initialize()  # enter and exit Initialization Mode: Event Mode now
        self.time = self.start_time
        self.terminated = self.event()
        self._mode(False)

    def _rk4(self, t: float, x: list[float], dt: float) -> list[float] | None:
        f = self.derivatives
        k1 = f(t, x)
        k2 = k1 and f(t + dt / 2, [a + dt / 2 * b for a, b in zip(x, k1)])
        k3 = k2 and f(t + dt / 2, [a + dt / 2 * b for a, b in zip(x, k2)])
        k4 = k3 and f(t + dt, [a + dt * b for a, b in zip(x, k3)])
        if k4 is None:
            return None
        return [a + dt / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]

    def _put(self, t: float, x: list[float]) -> bool:
        ok = not failed(self._c("fmi3SetTime" if self.api.fmi3 else "fmi2SetTime", ctypes.c_double(t)))
        return ok and not failed(self._vec("fmi2SetContinuousStates", "fmi3SetContinuousStates", self.nx, x)[0])

    def do_step(self, t: float, h: float) -> tuple[bool, str]:
        n_log = len(self.log)
        if self.terminated:
            ok = self.derivatives(t + h, self.states()) is not None  # the FMU refuses to go on
            return ok, " | ".join(m for _, m in self.log[n_log:])
        end, dt_max = t + h, h / self.substeps
        now = t
        while now < end - 1e-15 * max(1.0, abs(end)):
            target = min(end, now + dt_max)
            timed = self.next_event is not None and self.next_event <= target + 1e-15
            if timed:
                target = self.next_event
            x0, z0 = self.states(), self.indicators()
            x1 = self._rk4(now, x0, target - now)
            if x1 is None or not self._put(target, x1):
                return False, " | ".join(m for _, m in self.log[n_log:])
            z1 = self.indicators()
            crossed = any(a > 0 >= b or a < 0 <= b for a, b in zip(z0, z1))
            if crossed:  # bisection on the substep: the first point past the crossing
                lo, hi = 0.0, target - now
                while hi - lo > EVENT_TOL:
                    mid = (lo + hi) / 2
                    xm = self._rk4(now, x0, mid)
                    self._put(now + mid, xm)
                    zm = self.indicators()
                    if any(a > 0 >= b or a < 0 <= b for a, b in zip(z0, zm)):
                        hi = mid
                    else:
                        lo = mid
                target, x1 = now + hi, self._rk4(now, x0, hi)
                self._put(target, x1)
            now = target
            step = [ctypes.c_int(), ctypes.c_int()] if not self.api.fmi3 else [ctypes.c_bool(), ctypes.c_bool()]
            self._c(f"fmi{3 if self.api.fmi3 else 2}CompletedIntegratorStep", 1, *(ctypes.byref(s) for s in step))
            if crossed or timed:
                self.events.append(now)
                self._mode(True)
                self.terminated = self.event()
                self._mode(False)
                if self.terminated:
                    self.time = now
                    return False, " | ".join(m for _, m in self.log[n_log:])
        self.time = end
        return True, ""

    def set_state(self, state) -> None:
        """fmiXSetFMUstate, then the event iteration at the restored time: the host learns the next
        time event there (no sample is drawn twice: the state holds the index it drew up to)."""
        super().set_state(state)
        self._mode(True)
        self.terminated = self.event()
        self._mode(False)

    def reset(self, start_time: float = 0.0) -> None:
        """fmiXReset: as just instantiated (the host forgets its events too)."""
        super().reset(start_time)
        self.terminated, self.next_event, self.events = False, None, []
