"""Common controller interface and the sliding-mode law shared by SMC1 and SMC2."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

from ..dynamics import compact
from ..params import PlantParams


class Measured(NamedTuple):
    """What a controller reads: the measured (possibly noisy) plant signals."""

    th_w: float
    th_b: float
    dth_w: float
    dth_b: float


class ControlOutput(NamedTuple):
    """Motor torque and the controller's diagnostic (sliding variable s, or LQR error)."""

    tau: float
    s: float


class Controller(ABC):
    """A sampled controller: ``output`` is a pure function of time, measurement and memory."""

    name: str = "controller"
    diagnostic: str = "s"

    def __init__(self, nominal: PlantParams) -> None:
        if nominal.alpha != 0.0:
            raise ValueError("the controllers' nominal model assumes flat ground (alpha = 0)")
        self.nominal = nominal

    @abstractmethod
    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        """tau and the diagnostic at time ``t`` for measurement ``y``."""

    def advance(self, h: float, dth_w_ref: float) -> None:
        """Update the controller memory over one communication step (none by default)."""

    def memory(self) -> dict[str, Any]:
        return {}

    def set_memory(self, memory: dict[str, Any]) -> None:
        pass


def sat(v: float) -> float:
    """Saturation replacing sgn: sat(v) = v for |v| <= 1, else sgn(v)."""
    return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v


class Surface(NamedTuple):
    """A sliding surface evaluated at one measurement: ds/dt = v + w x2' + x3' (5)/(32)."""

    s: float
    w: float  # weight of x2 in s: lam2 (SMC1) or mu3 (SMC2)
    v: float  # the rest of ds/dt: lam1 x3 (SMC1) or mu1 z2 + mu2 z4 (SMC2)


def drift_and_gain(p: PlantParams, x1: float, x2: float, x3: float, w: float) -> tuple[float, float]:
    """f = (a + w b)/Mbar and g = (w M2 - M1)/Mbar of ds/dt = v - f + g tau, eq. (10) with (5)/(32).

    With the nominal model this is f^ of (14)/(37); with the actual plant the true f."""
    cm = compact(p, x1, x2, x3)
    return (cm.a + w * cm.b) / cm.Mbar, (w * cm.M2 - cm.M1) / cm.Mbar


def smc_torque(nominal: PlantParams, x1: float, x2: float, x3: float, w: float, v: float,
               s: float, beta: float, eta: float, F_gain: float, phi: float) -> float:
    """The sliding-mode law shared by (15) and (38).

    With ds/dt = v + w x2' + x3' (``w`` = lam2 or mu3, ``v`` = lam1 x3 or mu1 z2 + mu2 z4):
    f^ = (a^ + w b^)/Mbar^, r = f^ - v, k = -(F_gain |f^| + beta |r| + eta)/(1 - beta) - 1 and
    tau = [a^ + w b^ - Mbar^ v + Mbar^ k sat(s/phi)] / (w M2^ - M1^).
    """
    cm = compact(nominal, x1, x2, x3)
    f = (cm.a + w * cm.b) / cm.Mbar  # f^ of drift_and_gain, kept in (15)'s arithmetic
    k = -(F_gain * abs(f) + beta * abs(f - v) + eta) / (1.0 - beta) - 1.0
    return (cm.a + w * cm.b - cm.Mbar * v + cm.Mbar * k * sat(s / phi)) / (w * cm.M2 - cm.M1)


class SlidingMode(Controller):
    """SMC1 and SMC2: a surface (:meth:`surface`) and the shared law :func:`smc_torque`.

    The assumption monitor evaluates the same :meth:`surface` and :func:`drift_and_gain`."""

    gains: Any

    @property
    def beta(self) -> float:
        """The bound on |Delta|: beta1 (13) or beta2 (36)."""
        raise NotImplementedError

    @abstractmethod
    def surface(self, y: Measured, dth_w_ref: float) -> Surface:
        """s, w and v at measurement ``y`` (uses the controller memory)."""

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        g = self.gains
        sf = self.surface(y, dth_w_ref)
        tau = smc_torque(self.nominal, y.th_b, y.dth_w, y.dth_b, w=sf.w, v=sf.v, s=sf.s, beta=self.beta,
                         eta=g.eta, F_gain=g.F_gain, phi=g.phi)
        return ControlOutput(tau, sf.s)
