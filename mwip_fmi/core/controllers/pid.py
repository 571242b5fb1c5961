"""Cascaded PID baseline: wheel-rate error -> body-angle set point -> torque.

Not in the paper: a classical design to compare the sliding-mode controllers with.
Outer loop (PI on the wheel rate, the integral being the wheel-angle error
z = th_w - th_w_ref with th_w_ref = integral of dth_w*, as z3 of SMC2 (32)):

    th_b_sp = x^1* - kp_v (dth_w - dth_w*) - ki_v z

Inner loop (PD on the body angle), about the nominal equilibrium (6):

    tau = tau^* + kp_b (th_b - th_b_sp) + kd_b dth_b

The default gains place the four poles of the nominal flat-ground linearisation (the LQR's
A, B augmented with z) at -0.5, -1, -4 and -6 1/s; [`closed_loop_poles`][mwip_fmi.core.controllers.pid.closed_loop_poles] computes them.
"""
from __future__ import annotations

import numpy as np

from ..equilibria import holding_torque, x_hat_star
from ..params import NOMINAL, PIDParams, PlantParams
from ..signals import STATE_NAMES, Signal
from .base import Controller, ControlOutput, Measured, ReferenceIntegral
from .lqr import linearize
from .registry import ControllerRecord, GainSet


class PID(ReferenceIntegral, Controller):
    """The cascade above; its memory is th_w_ref, the integral of the reference."""

    def __init__(self, gains: PIDParams = PIDParams(), nominal: PlantParams = NOMINAL,
                 th_w_ref0: float = 0.0) -> None:
        super().__init__(nominal)
        self.gains = gains
        self.th_w_ref = th_w_ref0

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        g = self.gains
        e = y.dth_w - dth_w_ref
        th_b_sp = x_hat_star(self.nominal, dth_w_ref)[0] - g.kp_v * e - g.ki_v * (y.th_w - self.th_w_ref)
        tau = holding_torque(self.nominal, dth_w_ref) + g.kp_b * (y.th_b - th_b_sp) + g.kd_b * y.dth_b
        return ControlOutput(tau, e)



def closed_loop_poles(gains: PIDParams = PIDParams(), nominal: PlantParams = NOMINAL,
                      dth_w_ref: float = 7.0) -> np.ndarray:
    """Eigenvalues of the nominal linearisation (x1, x2, x3, z) closed by the PID (the tuning's basis)."""
    x_eq = np.array(x_hat_star(nominal, dth_w_ref))
    A, B = linearize(nominal, x_eq, holding_torque(nominal, dth_w_ref))
    g = gains
    Aa = np.zeros((4, 4))
    Aa[:3, :3], Aa[3, 1] = A, 1.0  # dz/dt = x2 - x2*
    K = np.array([[g.kp_b, g.kp_b * g.kp_v, g.kd_b, g.kp_b * g.ki_v]])  # tau - tau^* = K (x - x^*, z)
    return np.linalg.eigvals(Aa + np.vstack([B, [[0.0]]]) @ K)


RECORD = ControllerRecord(
    "pid", PID, PIDParams, "MwipPID",
    "cascaded PID baseline (wheel rate -> body-angle set point -> torque) tuned on the nominal linearisation",
    Signal("e", "rad/s", "velocity error dth_w - dth_w_ref"),
    uses=STATE_NAMES,  # the integral part is th_w - th_w_ref
    gain_sets=(GainSet("pid_default", "PID gains placing the nominal poles at -0.5, -1, -4, -6 1/s",
                       PIDParams().as_dict()),),
    baseline=True, modelica="MWIP.Controllers.PID", rank=4)
