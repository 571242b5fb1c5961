"""The variables of each FMU, generated from the parameter specs (no FMI library here).

Connector names are shared with the SSP files and the Modelica package:
the plant's measured outputs ``*_meas`` feed the controllers' inputs of the
same name without the suffix.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..core import signals as sig
from ..core.controllers import REGISTRY, Registry
from ..core.params import NOMINAL, SPECS, DisturbanceParams, InitialState, PlantParams, Spec

PLANT = sig.PLANT
PLANT_MODEL = "MwipPlant"
PLANT_TITLE = "MWIP plant of Huang et al. (2010), eq. (1): actual body, slope, Table III disturbances"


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
    initial_depends_on: tuple[str, ...] = ()  # the knowns its value in Initialization Mode depends on

    @property
    def initial(self) -> str | None:
        return "calculated" if self.causality == "output" else None


def _param(name: str, start: Any, description: str | None = None, spec: Spec | None = None,
           tunable: bool | None = None) -> Var:
    """A parameter variable from its spec: ``variability="tunable"`` where the spec says so (a
    controller's gains) or ``tunable`` is given, else "fixed"."""
    s = spec or SPECS[name]
    doc = description or s.description
    lo = hi = None
    if s.kind != "Boolean" and (s.low is not None or s.high is not None):
        # FMI min/max are inclusive; open bounds are written too and enforced strictly
        # when the FMU is initialised, so the description states the exact range
        lo, hi = s.low, s.high
        doc += f"; valid range {s.range_text()}"
    tune = s.tunable if tunable is None else tunable
    return Var(name, "parameter", s.kind, s.unit, doc, start, lo, hi, variability="tunable" if tune else "fixed")


MEASURED = sig.STATE_NAMES  # the controllers' measured inputs


def plant_variables() -> list[Var]:
    """Parameters, inputs and outputs of the plant FMU."""
    v: list[Var] = []
    plant = PlantParams()
    for name in PlantParams.names():
        v.append(_param(name, getattr(plant, name), f"actual {SPECS[name].description}", tunable=False))
    for cls in (DisturbanceParams, InitialState):
        inst = cls()
        v += [_param(n, getattr(inst, n)) for n in cls.names()]
    v.append(_param("substeps", SPECS["substeps"].default))
    v.append(_param("fall_action", SPECS["fall_action"].default))
    v += [Var(s.name, "input", "Real", s.unit, s.description, 0.0) for s in sig.PLANT_INPUTS]
    # no output depends on an input (tau acts through the integrator); at the start the state
    # is its initial value, the measurement adds the noise drawn from the disturbance
    # parameters, distance and the applied tau1 are 0 and ``fallen`` tests the initial state
    v += [Var(s.name, "output", "Real", s.unit, f"true {s.description}", initial_depends_on=(s.name + "0",))
          for s in sig.STATES]
    noise = tuple(DisturbanceParams.names())
    v += [Var(s.name + sig.MEASURED_SUFFIX, "output", "Real", s.unit,
              f"measured {s.description} (with Table III noise)", initial_depends_on=(s.name + "0", *noise))
          for s in sig.STATES]
    v += [Var(s.name, "output", "Real", s.unit, s.description) for s in sig.PLANT_EXTRA_OUTPUTS]
    v.append(Var(sig.FALLEN.name, "output", "Boolean", sig.FALLEN.unit, sig.FALLEN.description,
                 variability="discrete", initial_depends_on=tuple(InitialState.names())))
    return v


def controller_variables(kind: str, registry: Registry | None = None) -> list[Var]:
    """Parameters, inputs and outputs of the controller FMU ``kind`` (a record of the registry)."""
    rec = (registry or REGISTRY)[kind]
    gains = rec.params()
    v = [_param(n, getattr(gains, n), spec=rec.params.spec(n)) for n in rec.params.names()]
    for name in PlantParams.names():
        if name != "alpha":  # the nominal model is flat ground by definition
            # the controller's assumption, a design choice like its gains: tunable (the LQR redesigns)
            v.append(_param(name, getattr(NOMINAL, name), f"nominal {SPECS[name].description}", tunable=True))
    # every controller has the same inputs, so one can replace another in an SSP (--swap);
    # the ModelStructure says which inputs each output depends on (rec.uses)
    used = tuple(n for n in MEASURED if n in rec.uses)
    for s in sig.STATES:
        note = "" if s.name in used else f" (not used by {kind.upper()})"
        v.append(Var(s.name, "input", "Real", s.unit, f"measured {s.description}{note}", 0.0))
    ref = sig.REFERENCE
    v.append(Var(ref.name, "input", "Real", ref.unit, ref.description, 7.0))
    deps = used + (ref.name,)
    # at the start the law's memory comes from its gains, the nominal model and the reference
    init = (*(p.name for p in v if p.causality == "parameter"), *deps)
    v.append(Var(sig.TORQUE.name, "output", "Real", sig.TORQUE.unit, sig.TORQUE.description, depends_on=deps,
                 initial_depends_on=init))
    d = rec.diagnostic
    v.append(Var(d.name, "output", "Real", d.unit, d.description, depends_on=deps, initial_depends_on=init))
    return v


def variables(kind: str, registry: Registry | None = None) -> list[Var]:
    """Variables of the FMU ``kind``: ``plant`` or a controller kind of the registry."""
    return plant_variables() if kind == PLANT else controller_variables(kind, registry)


def model_name(kind: str, registry: Registry | None = None) -> str:
    """The FMU's model identifier (file ``<name>.fmu``, slave class ``<name>``)."""
    return PLANT_MODEL if kind == PLANT else (registry or REGISTRY)[kind].model_name


def title(kind: str, registry: Registry | None = None) -> str:
    """One line on what the FMU is (its modelDescription description)."""
    return PLANT_TITLE if kind == PLANT else (registry or REGISTRY)[kind].title



def kinds(registry: Registry | None = None) -> tuple[str, ...]:
    """Every FMU kind: the plant, then each registered controller."""
    return (PLANT, *(registry or REGISTRY).kinds())
