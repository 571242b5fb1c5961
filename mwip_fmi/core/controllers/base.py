"""Common controller interface and the sliding-mode law shared by SMC1 and SMC2."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np

from ..dynamics import Compact, compact, float_compact
from ..params import PlantParams
from ..signals import STATE_NAMES

Measured = NamedTuple("Measured", [(name, float) for name in STATE_NAMES])
Measured.__doc__ = "What a controller reads: the measured (possibly noisy) plant state, as in signals.STATES."


class ControlOutput(NamedTuple):
    """Motor torque and the controller's diagnostic (sliding variable s, or LQR error)."""

    tau: float
    s: float


class Controller(ABC):
    """A sampled controller: ``output`` is a pure function of time, measurement and memory.

    A host (the controller FMU, the reference simulator) calls ``start`` once, then per
    communication step ``output`` and ``advance``; ``memory``/``set_memory`` are its FMU state.

    Parameters
    ----------
    nominal
        The plant model the controller is designed with (``NOMINAL``); flat ground only.

    Examples
    --------
    >>> from mwip_fmi.core.controllers import make_controller
    >>> from mwip_fmi.core.controllers.base import Measured
    >>> ctrl = make_controller("smc1")
    >>> ctrl.start(7.0)
    >>> out = ctrl.output(0.0, Measured(th_w=0.0, th_b=-0.175, dth_w=0.0, dth_b=0.0), dth_w_ref=7.0)
    >>> out._fields
    ('tau', 's')
    """

    name: str = "controller"  # the kind, set by its ControllerRecord
    diagnostic: str = "s"  # the name of its second output, set by its ControllerRecord

    def __init__(self, nominal: PlantParams) -> None:
        if nominal.alpha != 0.0:
            raise ValueError("the controllers' nominal model assumes flat ground (alpha = 0)")
        self.nominal = nominal
        self._float_compact = float_compact(nominal)

    def compact(self, x1: float, x2: float, x3: float) -> Compact:
        """a^, b^, M1^, M2^, Mbar^ of the nominal model, eq. (8)-(10) (floats or arrays of runs)."""
        if isinstance(x1, float):
            return self._float_compact(x1, x2, x3)
        return compact(self.nominal, x1, x2, x3)

    @abstractmethod
    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        """tau and the diagnostic at time ``t`` for measurement ``y``.

        Parameters
        ----------
        t
            Time (s).
        y
            The measured state: th_w, th_b (rad), dth_w, dth_b (rad/s).
        dth_w_ref
            The desired wheel rate (rad/s).

        Returns
        -------
        ControlOutput
            ``tau`` (N.m) and the diagnostic ``s`` (the sliding variable, or the LQR/PID error).
        """

    def start(self, dth_w_ref: float) -> None:
        """Called once when an FMU initialises (none by default; the LQR designs here)."""

    def advance(self, h: float, dth_w_ref: float) -> None:
        """Update the controller memory over one communication step (none by default)."""

    def memory(self) -> dict[str, Any]:
        return {}

    def set_memory(self, memory: dict[str, Any]) -> None:
        pass



class ReferenceIntegral:
    """Controller memory ``th_w_ref``, the integral of the reference dth_w* over the steps.

    th_w - th_w_ref is then the integral of the wheel-rate error: z3 of SMC2 (32) and the
    integral part of the PID; a time-varying reference is handled, and for a constant one
    th_w_ref equals dth_w* t.  Mixed in before [`Controller`][mwip_fmi.core.controllers.base.Controller].
    """

    th_w_ref: float = 0.0

    def advance(self, h: float, dth_w_ref: float) -> None:
        self.th_w_ref += dth_w_ref * h

    def memory(self) -> dict[str, Any]:
        return {"th_w_ref": self.th_w_ref}

    def set_memory(self, memory: dict[str, Any]) -> None:
        self.th_w_ref = float(memory["th_w_ref"])


def sat(v: float) -> float:
    """Saturation replacing sgn: sat(v) = v for |v| <= 1, else sgn(v) (elementwise on arrays)."""
    if isinstance(v, float):
        return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v
    return np.clip(v, -1.0, 1.0)


def smc_torque(cm: Compact, w: float, v: float, s: float, beta: float, eta: float, F_gain: float,
               phi: float) -> float:
    """The sliding-mode law shared by (15) and (38).

    With ds/dt = v + w x2' + x3' (``w`` = lam2 or mu3, ``v`` = lam1 x3 or mu1 z2 + mu2 z4):
    f^ = (a^ + w b^)/Mbar^, r = f^ - v, k = -(F_gain |f^| + beta |r| + eta)/(1 - beta) - 1 and
    tau = [a^ + w b^ - Mbar^ v + Mbar^ k sat(s/phi)] / (w M2^ - M1^), with ``cm`` the nominal
    model's (8)-(10) at the measured state ([`Controller.compact`][mwip_fmi.core.controllers.base.Controller.compact]).
    """
    f = (cm.a + w * cm.b) / cm.Mbar
    k = -(F_gain * abs(f) + beta * abs(f - v) + eta) / (1.0 - beta) - 1.0
    return (cm.a + w * cm.b - cm.Mbar * v + cm.Mbar * k * sat(s / phi)) / (w * cm.M2 - cm.M1)


class Surface(NamedTuple):
    """A sliding surface evaluated at one measurement: ds/dt = v + w x2' + x3' (5)/(32)."""

    s: Any
    w: float  # weight of x2 in s: lam2 (SMC1) or mu3 (SMC2)
    v: Any  # the rest of ds/dt: lam1 x3 (SMC1) or mu1 z2 + mu2 z4 (SMC2)


def drift_and_gain(cm: Compact, w: float) -> tuple[Any, Any]:
    """f = (a + w b)/Mbar and g = (w M2 - M1)/Mbar of ds/dt = v - f + g tau, eq. (10) with (5)/(32).

    With the nominal model's ``cm`` this is f^ of (14)/(37) (as in [`smc_torque`][mwip_fmi.core.controllers.base.smc_torque]); with the
    actual plant's the true f."""
    return (cm.a + w * cm.b) / cm.Mbar, (w * cm.M2 - cm.M1) / cm.Mbar


class SlidingMode(Controller):
    """SMC1 and SMC2: a surface ([`surface`][mwip_fmi.core.controllers.base.SlidingMode.surface]) and the shared law [`smc_torque`][mwip_fmi.core.controllers.base.smc_torque].

    The assumption monitor evaluates the same [`surface`][mwip_fmi.core.controllers.base.SlidingMode.surface] and [`drift_and_gain`][mwip_fmi.core.controllers.base.drift_and_gain]."""

    gains: Any

    @property
    def beta(self) -> float:
        """The bound on |Delta|: beta1 (13) or beta2 (36)."""
        raise NotImplementedError

    @abstractmethod
    def surface(self, y: Measured, dth_w_ref: float) -> Surface:
        """s, w and v at measurement ``y`` (uses the controller memory; floats or arrays of runs)."""

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        g = self.gains
        sf = self.surface(y, dth_w_ref)
        # positional: this runs every step in the FMUs and the reference (keywords cost more)
        tau = smc_torque(self.compact(y.th_b, y.dth_w, y.dth_b), sf.w, sf.v, sf.s, self.beta, g.eta, g.F_gain, g.phi)
        return tuple.__new__(ControlOutput, (tau, sf.s))  # as float_compact's Compact
