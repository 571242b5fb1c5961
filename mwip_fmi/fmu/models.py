"""Step logic of the FMUs over the core, free of any FMI library.

Each model keeps every FMU variable in ``values`` (name -> value), builds the
core objects from the parameters at initialization and forwards each step.
Errors are returned as messages that name the variable; the glue turns them
into FMI statuses.
"""
from __future__ import annotations

import math
from typing import Any

from ..core import signals as sig
from ..core.controllers import REGISTRY, Controller, ControllerRecord, Measured, Registry
from ..core.params import FALL_ACTIONS, SPECS, DisturbanceParams, InitialState, ParameterError, PlantParams
from ..core.plant import Plant, StepError
from .interface import PLANT, Var, variables


NOT_INITIALIZED = "not initialized"
"""``Model.invalid`` from instantiation to exitInitializationMode."""


class StepRejected(Exception):
    """A step that was not taken; the message names the reason."""


class Fell(StepRejected):
    """The step in which the body fell (``fall_action`` stop): it was taken, the outputs
    describe the state at the fall (``Model.time``), and it ends the run."""


class Model:
    kind = ""

    def __init__(self, registry: Registry | None = None) -> None:
        self.vars: list[Var] = variables(self.kind, registry)
        # outputs are undefined until initialization; 0 / false until then
        self.values: dict[str, Any] = {
            v.name: v.start if v.start is not None else (False if v.kind == "Boolean" else 0.0)
            for v in self.vars}
        self.inputs = [v.name for v in self.vars if v.causality == "input"]
        self.time = 0.0
        self.invalid = NOT_INITIALIZED  # why steps are refused; "" once initialized
        self.ignored = 0  # values set and ignored (logged), so that the setter can warn
        self.refused = 0  # tunable values set and refused (logged), so that the setter can say Error
        self.tunable = {v.name for v in self.vars if v.variability == "tunable"}
        self.stale = True  # a value, the time or the memory changed since outputs were computed

    def preview(self, start_time: float) -> str:
        """Initialization Mode: the outputs from the parameters, start values and inputs set so
        far (FMI 2.0 section 3.2.3), by building the core objects as exitInitializationMode
        will; again only after a value changed.  Returns why they cannot be computed ("" when
        they are): the outputs then keep their values and exitInitializationMode fails."""
        if not self.stale:
            return ""
        try:
            self.initialize(start_time)
        except Exception as e:  # noqa: BLE001 - an FMI getter must not raise (see glue)
            self.stale = False  # said once per change of the values
            return f"{type(e).__name__}: {e}"
        self.stale = False
        return ""

    def _pick(self, cls):
        """Build a ParamSet from the parameter values (raises ParameterError naming the culprit)."""
        return cls(**{n: self.values[n] for n in cls.names()})

    def check_step(self, h: float, t: float | None = None) -> None:
        if not (math.isfinite(h) and h > 0):
            raise StepRejected(f"communication step size {h!r} must be finite and > 0")
        if t is not None and not math.isfinite(t):
            raise StepRejected(f"communication point {t!r} is not finite")
        if t is not None and t < self.time - 1e-9 * max(1.0, abs(self.time)):
            raise StepRejected(f"communication point t = {t!r} s goes back in time (this instance is at "
                               f"t = {self.time!r} s; restore an FMU state to go back)")
        for n in self.inputs:
            if not math.isfinite(self.values[n]):
                raise StepRejected(f"input {n} = {self.values[n]!r} is not finite")

    def get_state(self) -> dict[str, Any]:
        return {"values": dict(self.values), "time": self.time}

    def tune(self, name: str, value: Any) -> str:
        """A tunable parameter set after initialization; "" when taken, else why it is refused
        (the value then stays).  No model but a controller has tunable parameters."""
        return f"{name} is not tunable"

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore values and rebuild the core objects from the restored parameters, so a
        state also transfers into an instance that was initialised differently."""
        time = float(state["time"])
        if not math.isfinite(time):  # checked before anything changes (a crafted state)
            raise ValueError(f"its time {time} is not finite")
        self.values.update(state["values"])
        self.initialize(time)


class PlantModel(Model):
    """The plant FMU: inputs tau, tau_ext; outputs true and measured state."""

    kind = PLANT
    plant: Plant
    held_outputs = (sig.FALLEN.name,)
    """Outputs that change only in a step the model refuses (a fall is fmi2Discard) or in a step in
    which it logs a message (the fall with fall_action = hold: an OK step, said as a Warning): the
    model description says so, so that a master need not read them after a step that succeeded
    without a message."""

    def initialize(self, start_time: float) -> None:
        self.time = start_time
        substeps = SPECS["substeps"].check(self.values["substeps"])
        self.hold = FALL_ACTIONS[SPECS["fall_action"].check(self.values["fall_action"])] == "hold"
        self.plant = Plant(self._pick(PlantParams), self._pick(DisturbanceParams),
                           self._pick(InitialState), substeps=substeps, t0=start_time)
        self.plant.dist.check_draws(start_time)  # a ParameterError, as the standalone plant says it
        self._publish()

    def _publish(self) -> None:
        p, v = self.plant, self.values
        v.update(zip(sig.STATE_NAMES, p.q))
        v.update(zip(sig.MEASURED_NAMES, p.measured()))
        v["distance"] = p.distance
        v["tau1"] = p.tau1_applied
        v["fallen"] = p.fallen

    def step(self, t: float, h: float) -> str:
        """One step; returns a message for the log ("" for none).  Raises :class:`Fell` in the
        step that finds a fall (unless ``fall_action`` is hold), StepRejected for a step not taken."""
        if self.plant.fallen:
            if not self.hold:
                raise StepRejected(f"the body fell at t = {self.plant.fall_time:.6g} s; no further steps")
            self.check_step(h, t)
            self.plant.t = t
            self.plant.lie_still(h)
            self.time = t + h
            self._publish()
            return ""
        self.check_step(h, t)
        try:  # refused before the step is taken, as the standalone plant does
            self.plant.dist.check_draws(t + h)
        except ParameterError as e:
            raise StepRejected(str(e)) from None
        self.plant.t = t  # the master's communication point is the time base
        try:
            report = self.plant.step(h, self.values["tau"], self.values["tau_ext"])
        except StepError as e:
            raise StepRejected(str(e)) from None
        self.time = t + h
        self._publish()
        if not report.ok:
            self.time = self.plant.t  # the fall's time, which the outputs describe
            if not self.hold:
                raise Fell(report.message)
            return f"{report.message}; the body lies still from here (fall_action = hold)"
        return ""

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "plant": self.plant.get_state()}

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self.plant.set_state(state["plant"])
        self._publish()


class ControllerModel(Model):
    """A controller FMU of any registered kind: tau and the diagnostic are a direct
    feedthrough of the current inputs (sample and hold)."""

    controller: Controller | None = None
    output_error = ""

    def __init__(self, record: ControllerRecord, registry: Registry | None = None) -> None:
        self.kind = record.kind
        self.record = record
        super().__init__(registry)
        self.diag = record.diagnostic.name  # the name of its second output (s, e, ...)
        self.outputs = (sig.TORQUE.name, self.diag)

    def initialize(self, start_time: float) -> None:
        self.time = start_time
        nominal = PlantParams(**{n: self.values[n] for n in PlantParams.names() if n != "alpha"})
        self.controller = self.record.make(self._pick(self.record.params), nominal)
        self.controller.start(self.values[sig.REFERENCE.name])
        self.stale = True
        self.evaluate()

    def evaluate(self) -> tuple[float, float]:
        """tau and the diagnostic for the current inputs and memory: computed again only when
        something changed (``stale``: set by every value set, a step, a restored state)."""
        v = self.values
        if self.controller is None or not self.stale:
            return v[sig.TORQUE.name], v[self.diag]
        ref = v[sig.REFERENCE.name]
        y = Measured(*(v[n] for n in sig.STATE_NAMES))
        tau = s = math.nan  # a NaN input is reported by step(); the plant rejects a NaN tau
        self.output_error = ""
        if all(math.isfinite(x) for x in (*y, ref, self.time, *self.controller.memory().values())):
            try:
                tau, s = self.controller.output(self.time, y, ref)
            except (ValueError, ArithmeticError) as e:  # no equilibrium (6); a huge input overflowing
                self.output_error = f"{type(e).__name__}: {e}"
        v[sig.TORQUE.name], v[self.diag] = tau, s
        self.stale = False
        return tau, s

    def step(self, t: float, h: float) -> str:
        self.check_step(h, t)
        self.evaluate()  # the output of the current inputs (and its error, if any)
        if self.output_error:
            raise StepRejected(f"the control law failed: {self.output_error}")
        self.controller.advance(h, self.values[sig.REFERENCE.name])
        self.time = t + h
        self.stale = True
        return ""

    def tune(self, name: str, value: Any) -> str:
        """A new gain, or nominal-model value, from now on (the outputs on read, the next step): the
        controller is made again from the parameters, as at initialization, with its memory kept
        (the LQR designs again here).  Refused, and nothing changes, where initialization would fail."""
        old, memory = self.values[name], self.controller.memory()
        self.values[name] = value
        try:
            nominal = PlantParams(**{n: self.values[n] for n in PlantParams.names() if n != "alpha"})
            controller = self.record.make(self._pick(self.record.params), nominal)
            controller.set_memory(memory)
            controller.start(self.values[sig.REFERENCE.name])
        except ParameterError as e:
            self.values[name] = old
            return f"invalid parameter: {e}"
        except (ValueError, ArithmeticError) as e:  # no equilibrium (6), no stabilising design
            self.values[name] = old
            return f"{type(e).__name__}: {e}"
        self.controller = controller
        self.stale = True
        return ""

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "memory": self.controller.memory()}

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self.controller.set_memory(state["memory"])
        self.stale = True


def make_model(kind: str, registry: Registry | None = None) -> Model:
    """The step model of the FMU ``kind``: the plant or a registered controller."""
    if kind == PLANT:
        return PlantModel(registry)
    return ControllerModel((registry or REGISTRY)[kind], registry)
