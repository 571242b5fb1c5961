"""The variables of each FMU, generated from the parameter specs (no FMI library here).

Connector names are shared with the SSP files and the Modelica package:
the plant's measured outputs ``*_meas`` feed the controllers' inputs of the
same name without the suffix.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .. import signals as sig
from ..params import (NOMINAL, SPECS, DisturbanceParams, InitialState, LQRParams, PlantParams,
                      SMC1Params, SMC2Params)


DEFAULT_EXPERIMENT = (0.0, 20.0, 1e-3)
"""start time, stop time and communication step (s) of the FMUs' DefaultExperiment."""


@dataclass(frozen=True)
class Var:
    """One FMU variable: FMI attributes plus the unit and range from the specs."""

    name: str
    causality: str  # parameter | input | output
    kind: str  # Real | Integer | Boolean
    unit: str
    description: str
    start: Any = None
    min: float | None = None
    max: float | None = None
    variability: str = "continuous"
    depends_on: tuple[str, ...] = ()  # inputs an output depends on directly

    @property
    def initial(self) -> str | None:
        return "calculated" if self.causality == "output" else None


def _param(name: str, start: Any, description: str | None = None) -> Var:
    s = SPECS[name]
    doc = description or s.description
    lo = hi = None
    if s.kind != "Boolean" and (s.low is not None or s.high is not None):
        # FMI min/max are inclusive; open bounds are written too and enforced strictly
        # when the FMU is initialised, so the description states the exact range
        lo, hi = s.low, s.high
        doc += f"; valid range {s.range_text()}"
    return Var(name, "parameter", s.kind, s.unit, doc, start, lo, hi, variability="fixed")


MEASURED = sig.STATE_NAMES  # the controllers' measured inputs


def plant_variables() -> list[Var]:
    """Parameters, inputs and outputs of the plant FMU."""
    v: list[Var] = []
    plant = PlantParams()
    for name in PlantParams.names():
        v.append(_param(name, getattr(plant, name), f"actual {SPECS[name].description}"))
    for cls in (DisturbanceParams, InitialState):
        inst = cls()
        v += [_param(n, getattr(inst, n)) for n in cls.names()]
    v.append(_param("substeps", SPECS["substeps"].default))
    v += [Var(s.name, "input", "Real", s.unit, s.description, 0.0) for s in sig.PLANT_INPUTS]
    v += [Var(s.name, "output", "Real", s.unit, f"true {s.description}") for s in sig.STATES]
    v += [Var(s.name + sig.MEASURED_SUFFIX, "output", "Real", s.unit, f"measured {s.description} (with Table III noise)")
          for s in sig.STATES]
    v += [Var(s.name, "output", "Real", s.unit, s.description) for s in sig.PLANT_EXTRA_OUTPUTS]
    v.append(Var(sig.FALLEN.name, "output", "Boolean", sig.FALLEN.unit, sig.FALLEN.description,
                 variability="discrete"))
    return v


_GAINS = {"smc1": SMC1Params, "smc2": SMC2Params, "lqr": LQRParams}
_DIAG = {"smc1": ("s", "rad/s", "sliding variable s of eq. (5)"),
         "smc2": ("s", "rad/s", "sliding variable s of eq. (32)"),
         "lqr": ("e", "rad/s", "velocity error dth_w - dth_w_ref")}


def controller_variables(kind: str) -> list[Var]:
    """Parameters, inputs and outputs of the controller FMU ``kind`` (smc1, smc2, lqr)."""
    gains = _GAINS[kind]()
    v = [_param(n, getattr(gains, n)) for n in type(gains).names()]
    for name in PlantParams.names():
        if name != "alpha":  # the nominal model is flat ground by definition
            v.append(_param(name, getattr(NOMINAL, name), f"nominal {SPECS[name].description}"))
    # every controller has the same inputs, so one can replace another in an SSP (--swap);
    # only SMC2 uses th_w, and the ModelStructure says which inputs each output depends on
    used = MEASURED if kind == "smc2" else MEASURED[1:]
    for s in sig.STATES:
        note = "" if s.name in used else f" (not used by {kind.upper()})"
        v.append(Var(s.name, "input", "Real", s.unit, f"measured {s.description}{note}", 0.0))
    ref = sig.REFERENCE
    v.append(Var(ref.name, "input", "Real", ref.unit, ref.description, 7.0))
    deps = used + (ref.name,)
    v.append(Var(sig.TORQUE.name, "output", "Real", sig.TORQUE.unit, sig.TORQUE.description, depends_on=deps))
    name, unit, doc = _DIAG[kind]
    v.append(Var(name, "output", "Real", unit, doc, depends_on=deps))
    return v


def variables(kind: str) -> list[Var]:
    """Variables of the FMU ``kind``: plant, smc1, smc2 or lqr."""
    return plant_variables() if kind == "plant" else controller_variables(kind)

