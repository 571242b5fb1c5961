"""Step logic of the FMUs over the core, free of any FMI library.

Each model keeps every FMU variable in ``values`` (name -> value), builds the
core objects from the parameters at initialization and forwards each step.
Errors are returned as messages that name the variable; the glue turns them
into FMI statuses.
"""
from __future__ import annotations

import math
from typing import Any

from ..controllers import LQR, SMC1, SMC2, Controller, Measured
from ..params import (DisturbanceParams, InitialState, LQRParams, PlantParams, SMC1Params,
                      SMC2Params, SPECS)
from .. import signals as sig
from ..plant import Plant, StepError
from .interface import Var, variables


class StepRejected(Exception):
    """A step that was not taken; the message names the reason."""


class Model:
    kind = ""

    def __init__(self) -> None:
        self.vars: list[Var] = variables(self.kind)
        # outputs are undefined until initialization; 0 / false until then
        self.values: dict[str, Any] = {
            v.name: v.start if v.start is not None else (False if v.kind == "Boolean" else 0.0)
            for v in self.vars}
        self.inputs = [v.name for v in self.vars if v.causality == "input"]
        self.time = 0.0
        self.invalid = "not initialized"  # why steps are refused; "" once initialized

    def _pick(self, cls):
        """Build a ParamSet from the parameter values (raises ParameterError naming the culprit)."""
        return cls(**{n: self.values[n] for n in cls.names()})

    def check_step(self, h: float) -> None:
        if not (math.isfinite(h) and h > 0):
            raise StepRejected(f"communication step size {h!r} must be finite and > 0")
        for n in self.inputs:
            if not math.isfinite(self.values[n]):
                raise StepRejected(f"input {n} = {self.values[n]!r} is not finite")

    def get_state(self) -> dict[str, Any]:
        return {"values": dict(self.values), "time": self.time}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore values and rebuild the core objects from the restored parameters, so a
        state also transfers into an instance that was initialised differently."""
        self.values.update(state["values"])
        self.initialize(float(state["time"]))


class PlantModel(Model):
    """The plant FMU: inputs tau, tau_ext; outputs true and measured state."""

    kind = "plant"
    plant: Plant

    def initialize(self, start_time: float) -> None:
        self.time = start_time
        substeps = SPECS["substeps"].check(self.values["substeps"])
        self.plant = Plant(self._pick(PlantParams), self._pick(DisturbanceParams),
                           self._pick(InitialState), substeps=substeps, t0=start_time)
        self._publish()

    def _publish(self) -> None:
        p, v = self.plant, self.values
        v.update(zip(sig.STATE_NAMES, p.q))
        v.update(zip(sig.MEASURED_NAMES, p.measured()))
        v["distance"] = p.distance
        v["tau1"] = p.tau1_applied
        v["fallen"] = p.fallen

    def step(self, t: float, h: float) -> None:
        if self.plant.fallen:
            raise StepRejected(f"the body fell at t = {self.plant.fall_time:.6g} s; no further steps")
        self.check_step(h)
        self.plant.t = t  # the master's communication point is the time base
        try:
            report = self.plant.step(h, self.values["tau"], self.values["tau_ext"])
        except StepError as e:
            raise StepRejected(str(e)) from None
        self.time = t + h
        self._publish()
        if not report.ok:
            raise StepRejected(report.message)

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "plant": self.plant.get_state()}

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self.plant.set_state(state["plant"])
        self._publish()


class ControllerModel(Model):
    """A controller FMU: tau is a direct feedthrough of the current inputs (sample and hold)."""

    controller: Controller | None = None
    controller_cls: type[Controller]

    def __init__(self) -> None:
        super().__init__()
        self.diag = self.controller_cls.diagnostic  # the output name of s (or e for the LQR)
        self._key: tuple | None = None

    def initialize(self, start_time: float) -> None:
        self.time = start_time
        nominal = PlantParams(**{n: self.values[n] for n in PlantParams.names() if n != "alpha"})
        self.controller = self.make(nominal)
        self._key = None
        self.evaluate()

    def make(self, nominal: PlantParams) -> Controller:
        raise NotImplementedError

    def evaluate(self) -> tuple[float, float]:
        """tau and the diagnostic for the current inputs and memory (cached)."""
        v = self.values
        if self.controller is None:
            return v["tau"], v[self.diag]
        y = Measured(v.get("th_w", 0.0), v["th_b"], v["dth_w"], v["dth_b"])
        key = (*y, v["dth_w_ref"], self.time, *self.controller.memory().values())
        if key != self._key:
            tau = s = math.nan  # a NaN input is reported by step(); the plant rejects a NaN tau
            if all(math.isfinite(x) for x in key):
                try:
                    tau, s = self.controller.output(self.time, y, v["dth_w_ref"])
                except ValueError as e:  # e.g. no equilibrium (6) for this reference
                    self.output_error = str(e)
            v["tau"], v[self.diag] = tau, s
            self._key = key
        return v["tau"], v[self.diag]

    output_error = ""

    def step(self, t: float, h: float) -> None:
        self.check_step(h)
        if self.output_error:
            raise StepRejected(f"the control law failed: {self.output_error}")
        self.controller.advance(h, self.values["dth_w_ref"])
        self.time = t + h

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "memory": self.controller.memory()}

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self.controller.set_memory(state["memory"])
        self._key = None


class SMC1Model(ControllerModel):
    kind = "smc1"
    controller_cls = SMC1

    def make(self, nominal: PlantParams) -> Controller:
        return SMC1(self._pick(SMC1Params), nominal)


class SMC2Model(ControllerModel):
    kind = "smc2"
    controller_cls = SMC2

    def make(self, nominal: PlantParams) -> Controller:
        return SMC2(self._pick(SMC2Params), nominal)


class LQRModel(ControllerModel):
    kind = "lqr"
    controller_cls = LQR

    def make(self, nominal: PlantParams) -> Controller:
        ctrl = LQR(self._pick(LQRParams), nominal)
        ctrl.design(self.values["dth_w_ref"])
        return ctrl


MODELS = {m.kind: m for m in (PlantModel, SMC1Model, SMC2Model, LQRModel)}
