"""Parameters of the MWIP and its controllers: the single source of truth.

Tables I-III of Huang et al. (2010) with names, units, descriptions and valid
ranges.  FMU variables, ``.ssv`` parameter sets and the Modelica reference are
generated from [`SPECS`][mwip_fmi.core.params.SPECS]; every parameter set in this package validates
against it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, ClassVar, Iterator

__all__ = [
    "Spec", "SPECS", "Relation", "ParameterError", "ParamSet", "PlantParams", "DisturbanceParams",
    "InitialState", "SMC1Params", "SMC2Params", "LQRParams", "PIDParams", "ACTUAL", "NOMINAL", "READINGS",
]


class ParameterError(ValueError):
    """A parameter value outside its valid range (the message names it)."""


@dataclass(frozen=True)
class Spec:
    """Name, unit, description, default and valid range of one parameter.

    ``low``/``high`` are bounds; ``low_open``/``high_open`` make them strict.
    ``nominal`` is the value the controllers assume (Table II), if it differs.
    """

    name: str
    unit: str
    description: str
    default: float
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    kind: str = "Real"  # Real | Integer | Boolean
    nominal: float | None = None
    tunable: bool = False  # a controller gain: may change during a run (variability="tunable")

    def show(self, x: float) -> str:
        """A value as the messages print it: an Integer's in full (2147483647, not 2.14748e+09)."""
        return str(int(x)) if self.kind == "Integer" and float(x).is_integer() else f"{x:g}"

    def range_text(self) -> str:
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        a = "-inf" if self.low is None else self.show(self.low)
        lo = "(" if self.low is None else lo
        b = "inf" if self.high is None else self.show(self.high)
        hi = ")" if self.high is None else hi
        return f"{lo}{a}, {b}{hi}"

    def _unit(self, text: str) -> str:
        """``text`` followed by the unit; a dimensionless "1" is not printed ("beta1 = 1 1")."""
        return text if self.unit in ("", "1") else f"{text} {self.unit}"

    def check(self, value: Any) -> Any:
        """Return ``value`` if valid, else raise [`ParameterError`][mwip_fmi.core.params.ParameterError] naming it."""
        if self.kind == "Boolean":
            if isinstance(value, (bool, int)) and value in (0, 1):
                return bool(value)
            raise ParameterError(f"parameter {self.name} = {value!r} must be a Boolean")
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {self.name} = {value!r} is not a number") from None
        if not math.isfinite(x):
            raise ParameterError(
                f"parameter {self.name} = {value!r} is not finite; allowed range {self._unit(self.range_text())}"
            )
        bad_low = self.low is not None and (x <= self.low if self.low_open else x < self.low)
        bad_high = self.high is not None and (x >= self.high if self.high_open else x > self.high)
        if bad_low or bad_high:
            raise ParameterError(
                f"parameter {self.name} = {self._unit(self.show(x))} is out of range; "
                f"allowed {self._unit(self.range_text())}"
            )
        if self.kind == "Integer":
            if x != int(x):
                raise ParameterError(f"parameter {self.name} = {value!r} must be an integer")
            return int(x)
        return x


_DEG90 = math.pi / 2
FALL_ACTIONS = ("stop", "hold")
"""Values of the plant FMU's ``fall_action`` (its index): after the body falls the FMU ends the
run (stop: FMI 2.0 fmi2Discard with fmi2Terminated, FMI 3.0 fmi3OK with terminateSimulation)
or the body lies still where it fell, ``fallen`` stays true and every step returns OK (hold:
for importers that treat a refused step as an error or cannot stop)."""
_S: list[Spec] = [
    # Table I: exactly known
    Spec("m_w", "kg", "wheel mass (Table I)", 29.0, 0.0, None, low_open=True),
    Spec("I_w", "kg.m2", "wheel moment of inertia (Table I)", 0.6, 0.0, None, low_open=True),
    Spec("r", "m", "wheel radius (Table I)", 0.254, 0.0, None, low_open=True),
    Spec("l", "m", "axle to body centre-of-gravity length (Table I)", 0.267, 0.0, None, low_open=True),
    Spec("g", "m/s2", "gravitational acceleration (not printed in the paper)", 9.81, 0.0, None, low_open=True),
    # Table II: uncertain body
    Spec("m_b", "kg", "body mass (Table II)", 310.6, 0.0, None, low_open=True, nominal=137.6),
    Spec("I_b", "kg.m2", "body moment of inertia about its CoG (Table II)", 65.0, 0.0, None,
         low_open=True, nominal=35.0),
    # ground and drive train (Table III means)
    Spec("D_w", "N.m.s/rad", "ground viscous resistance on the wheel rate (Table III mean)", 3.3, 0.0, None),
    Spec("D_b", "N.m.s/rad", "drive-train viscous resistance on the relative rate (Table III mean)", 0.1, 0.0, None),
    Spec("alpha", "rad", "ground slope, > 0 climbs as th_w grows", 0.0, -_DEG90, _DEG90, True, True),
    # Table III: random quantities
    Spec("seed", "1", "seed of the disturbance random generator", 0, 0, 2**31 - 1, kind="Integer"),
    Spec("damping_random", "1", "draw D_w and D_b once per run from N(mean, var) (clipped at 0)", True,
         kind="Boolean"),
    Spec("D_w_var", "(N.m.s/rad)2", "variance of D_w (Table III)", 1.0, 0.0, None),
    Spec("D_b_var", "(N.m.s/rad)2", "variance of D_b (Table III)", 0.03, 0.0, None),
    Spec("noise_on", "1", "add Gaussian measurement noise to th_b, dth_w, dth_b", True, kind="Boolean"),
    Spec("noise_var_th_b", "rad2", "variance of the th_b measurement noise (Table III)", 0.01, 0.0, None),
    Spec("noise_var_dth_w", "rad2/s2", "variance of the dth_w measurement noise (Table III)", 0.01, 0.0, None),
    Spec("noise_var_dth_b", "rad2/s2", "variance of the dth_b measurement noise (Table III)", 0.01, 0.0, None),
    Spec("noise_period", "s", "noise sample period: a new draw every period, held between", 0.001, 0.0, None,
         low_open=True),
    Spec("tau1_on", "1", "apply the body disturbance torque tau1 over [tau1_t_on, tau1_t_off)", True,
         kind="Boolean"),
    Spec("tau1_mean", "N.m", "mean of the disturbance torque tau1 (Table III)", 20.0, None, None),
    Spec("tau1_var", "N2.m2", "variance of tau1, drawn once per run (Table III)", 1.0, 0.0, None),
    Spec("tau1_t_on", "s", "time tau1 switches on", 15.0, None, None),
    Spec("tau1_t_off", "s", "time tau1 switches off", 16.0, None, None),
    # initial state (Section V)
    Spec("th_w0", "rad", "initial wheel angle", 0.0, None, None),
    Spec("th_b0", "rad", "initial body inclination", -0.175, -_DEG90, _DEG90, True, True),
    Spec("dth_w0", "rad/s", "initial wheel rate", 0.0, None, None),
    Spec("dth_b0", "rad/s", "initial body rate", 0.0, None, None),
    # integration
    Spec("substeps", "1", "RK4 substeps per communication step", 1, 1, 100000, kind="Integer"),
    # what the plant FMU does after a fall (FALL_ACTIONS)
    Spec("fall_action", "1", "after the body falls: 0 = stop (the step that finds the fall ends the run), "
         "1 = hold (the body lies still where it fell, fallen stays true, every step returns OK)",
         0, 0, len(FALL_ACTIONS) - 1, kind="Integer"),
    # SMC1 (5), (14), (15)
    Spec("lam1", "1/s", "SMC1 sliding-surface gain on th_b (5)", 5.0, 0.0, None, low_open=True, tunable=True),
    Spec("lam2", "1", "SMC1 sliding-surface gain on dth_w (5)", 0.1, 0.0, None, low_open=True, tunable=True),
    Spec("beta1", "1", "SMC1 bound on the input-gain uncertainty |Delta| (13)", 0.1, 0.0, 1.0, high_open=True,
         tunable=True),
    # SMC2 (32)-(38)
    Spec("mu1", "1/s", "SMC2 sliding-surface gain on th_b (32)", 1.5, 0.0, None, low_open=True, tunable=True),
    Spec("mu2", "1/s", "SMC2 sliding-surface gain on the wheel-angle error (32)", 0.01, 0.0, None,
         low_open=True, tunable=True),
    Spec("mu3", "1", "SMC2 sliding-surface gain on the wheel-rate error (32)", 0.05, 0.0, None, low_open=True,
         tunable=True),
    Spec("beta2", "1", "SMC2 bound on the input-gain uncertainty |Delta~| (36)", 0.1, 0.0, 1.0, high_open=True,
         tunable=True),
    # shared by both SMCs
    Spec("eta", "1/s2", "reaching-condition margin eta in s ds/dt <= -eta |s| (7)", 1.0, 0.0, None,
         low_open=True, tunable=True),
    Spec("F_gain", "1", "model-error bound factor: F = F_gain |f^| (12), (35)", 0.1, 0.0, None, tunable=True),
    Spec("phi", "rad/s", "boundary-layer width: sgn(s) -> sat(s/phi)", 0.05, 0.0, None, low_open=True, tunable=True),
    # LQR baseline
    Spec("q_th_b", "1/rad2", "LQR state weight on th_b - x^1*", 100.0, 0.0, None, tunable=True),
    Spec("q_dth_w", "s2/rad2", "LQR state weight on dth_w - x^2*", 1.0, 0.0, None, tunable=True),
    Spec("q_dth_b", "s2/rad2", "LQR state weight on dth_b", 1.0, 0.0, None, tunable=True),
    Spec("r_tau", "1/(N.m)2", "LQR input weight on tau - tau^*", 0.01, 0.0, None, low_open=True, tunable=True),
    # cascaded PID baseline (controllers/pid.py); defaults place the poles of the nominal
    # linearisation at -0.5, -1, -4, -6 1/s (rounded to 3 digits; tests/test_pid.py)
    Spec("kp_v", "s", "PID outer loop: body-angle set point per wheel-rate error", 0.043, 0.0, None, tunable=True),
    Spec("ki_v", "1", "PID outer loop: body-angle set point per wheel-angle error th_w - th_w_ref", 0.0143,
         0.0, None, tunable=True),
    Spec("kp_b", "N.m/rad", "PID inner loop: torque per body-angle error th_b - th_b_sp", 987.0, 0.0, None,
         low_open=True, tunable=True),
    Spec("kd_b", "N.m.s/rad", "PID inner loop: torque per body rate dth_b", 338.0, 0.0, None, tunable=True),
]
SPECS: dict[str, Spec] = {s.name: s for s in _S}


def _default(name: str, nominal: bool = False, specs: dict[str, Spec] = SPECS) -> Any:
    s = specs[name]
    value = s.nominal if nominal and s.nominal is not None else s.default
    return dataclasses.field(default=value)


@dataclass(frozen=True)
class Relation:
    """A cross-field condition of a parameter set: ``holds(*values of names)`` must be true.

    ``holds`` is straight-line arithmetic (a comparison, no ``if``), so that the standalone
    generator traces it into C, which refuses with the same ``message``."""

    names: tuple[str, ...]
    holds: Any
    message: str


class ParamSet:
    """Frozen dataclass whose fields are validated against [`SPECS`][mwip_fmi.core.params.SPECS].

    A parameter set defined outside this module (a controller of one's own) may bring its
    own specs: ``specs = {**SPECS, **mine}`` as a class attribute.
    """

    specs: ClassVar[dict[str, Spec]] = SPECS
    relations: ClassVar[tuple[Relation, ...]] = ()

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            object.__setattr__(self, f.name, self.specs[f.name].check(getattr(self, f.name)))
        self._check_relations()

    @classmethod
    def spec(cls, name: str) -> Spec:
        return cls.specs[name]

    def _check_relations(self) -> None:
        """Cross-field checks: the :attr:`relations` (overridden where a check needs more)."""
        for rel in self.relations:
            if not rel.holds(*(getattr(self, n) for n in rel.names)):
                raise ParameterError(rel.message)

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied (validated)."""
        unknown = set(changes) - {f.name for f in fields(self)}  # type: ignore[arg-type]
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(sorted(unknown))} for {type(self).__name__}"
            )
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]  # type: ignore[arg-type]

    def __iter__(self) -> Iterator[tuple[str, Any]]:
        return iter(self.as_dict().items())


@dataclass(frozen=True)
class PlantParams(ParamSet):
    """Physical parameters of the MWIP, eq. (1)-(2); defaults are the actual system.

    The derived m11, m12, m22, G_b, Mt are computed once per parameter set (on first use).
    """

    m_w: float = _default("m_w")
    I_w: float = _default("I_w")
    r: float = _default("r")
    l: float = _default("l")
    g: float = _default("g")
    m_b: float = _default("m_b")
    I_b: float = _default("I_b")
    D_w: float = _default("D_w")
    D_b: float = _default("D_b")
    alpha: float = _default("alpha")

    @cached_property
    def m11(self) -> float:
        """m11 = (m_b + m_w) r^2 + I_w, eq. (2)."""
        return (self.m_b + self.m_w) * self.r**2 + self.I_w

    @cached_property
    def m12(self) -> float:
        """m12 = m_b l r, eq. (2)."""
        return self.m_b * self.l * self.r

    @cached_property
    def m22(self) -> float:
        """m22 = m_b l^2 + I_b, eq. (2)."""
        return self.m_b * self.l**2 + self.I_b

    @cached_property
    def G_b(self) -> float:
        """G_b = m_b g l, eq. (2)."""
        return self.m_b * self.g * self.l

    @cached_property
    def Mt(self) -> float:
        """Mt = (m_b + m_w) r g sin(alpha), eq. (2)."""
        # numpy's sin on a traced value (the standalone FMUs compute Mt from the parameters)
        sin = math.sin if isinstance(self.alpha, float) else _traced_sin
        return (self.m_b + self.m_w) * self.r * self.g * sin(self.alpha)



def _traced_sin(x: Any) -> Any:
    import numpy as np

    return np.sin(x)


ACTUAL = PlantParams()
"""The actual system (Table I, Table II 'actual', flat ground, mean damping)."""
NOMINAL = PlantParams(m_b=SPECS["m_b"].nominal, I_b=SPECS["I_b"].nominal)
"""The nominal model the controllers assume (Table II 'nominal', alpha = 0)."""


@dataclass(frozen=True)
class DisturbanceParams(ParamSet):
    """Table III random quantities and their sampling rules (see [`disturbances`][mwip_fmi.core.disturbances])."""

    seed: int = _default("seed")
    damping_random: bool = _default("damping_random")
    D_w_var: float = _default("D_w_var")
    D_b_var: float = _default("D_b_var")
    noise_on: bool = _default("noise_on")
    noise_var_th_b: float = _default("noise_var_th_b")
    noise_var_dth_w: float = _default("noise_var_dth_w")
    noise_var_dth_b: float = _default("noise_var_dth_b")
    noise_period: float = _default("noise_period")
    tau1_on: bool = _default("tau1_on")
    tau1_mean: float = _default("tau1_mean")
    tau1_var: float = _default("tau1_var")
    tau1_t_on: float = _default("tau1_t_on")
    tau1_t_off: float = _default("tau1_t_off")

    OFF: ClassVar["DisturbanceParams"]
    BIAS: ClassVar["DisturbanceParams"]

    def _check_relations(self) -> None:
        if self.tau1_t_off < self.tau1_t_on:
            raise ParameterError(
                f"parameter tau1_t_off = {self.tau1_t_off:g} s must be >= tau1_t_on = {self.tau1_t_on:g} s"
            )


DisturbanceParams.OFF = DisturbanceParams(damping_random=False, noise_on=False, tau1_on=False)
"""No random quantities: mean damping, no noise, no tau1."""
DisturbanceParams.BIAS = DisturbanceParams(noise_period=1e9)
"""Table III with the measurement noise drawn once per run (a constant sensor bias)."""
READINGS: dict[str, DisturbanceParams] = {"paper": DisturbanceParams(), "bias": DisturbanceParams.BIAS,
                                          "off": DisturbanceParams.OFF}
"""The readings of Table III by name (``disturbances_<name>.ssv`` in the SSP archives)."""


@dataclass(frozen=True)
class InitialState(ParamSet):
    """Initial state [th_w, th_b, dth_w, dth_b]; default x(0) = [-0.175, 0, 0] of Section V."""

    th_w0: float = _default("th_w0")
    th_b0: float = _default("th_b0")
    dth_w0: float = _default("dth_w0")
    dth_b0: float = _default("dth_b0")

    def vector(self) -> tuple[float, float, float, float]:
        return (self.th_w0, self.th_b0, self.dth_w0, self.dth_b0)


@dataclass(frozen=True)
class SMC1Params(ParamSet):
    """Gains of the first sliding-mode controller, eq. (5), (14), (15)."""

    lam1: float = _default("lam1")
    lam2: float = _default("lam2")
    beta1: float = _default("beta1")
    eta: float = _default("eta")
    F_gain: float = _default("F_gain")
    phi: float = _default("phi")


@dataclass(frozen=True)
class SMC2Params(ParamSet):
    """Gains of the second sliding-mode controller, eq. (32)-(38)."""

    mu1: float = _default("mu1")
    mu2: float = _default("mu2")
    mu3: float = _default("mu3")
    beta2: float = _default("beta2")
    eta: float = _default("eta")
    F_gain: float = _default("F_gain")
    phi: float = _default("phi")


@dataclass(frozen=True)
class LQRParams(ParamSet):
    """Weights of the LQR baseline: Q = diag(q_th_b, q_dth_w, q_dth_b), R = r_tau."""

    q_th_b: float = _default("q_th_b")
    q_dth_w: float = _default("q_dth_w")
    q_dth_b: float = _default("q_dth_b")
    r_tau: float = _default("r_tau")

    relations: ClassVar[tuple[Relation, ...]] = (
        Relation(("q_th_b", "q_dth_w", "q_dth_b"), lambda a, b, c: a + b + c > 0,
                 "parameters q_th_b, q_dth_w, q_dth_b: at least one weight must be > 0"),)


@dataclass(frozen=True)
class PIDParams(ParamSet):
    """Gains of the cascaded PID baseline: wheel-rate error -> body-angle set point -> torque."""

    kp_v: float = _default("kp_v")
    ki_v: float = _default("ki_v")
    kp_b: float = _default("kp_b")
    kd_b: float = _default("kd_b")
