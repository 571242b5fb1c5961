"""Second sliding-mode velocity controller, SMC2: eq. (32)-(38)."""
from __future__ import annotations

from ..equilibria import theorem4_conditions
from ..params import NOMINAL, PlantParams, SMC2Params
from ..signals import STATE_NAMES, Signal
from .base import ControlOutput, Controller, Measured, ReferenceIntegral, smc_torque
from .registry import ControllerRecord, GainSet, MonitorHooks


class SMC2(ReferenceIntegral, Controller):
    """s = mu1 z1 + z2 + mu2 z3 + mu3 z4 (32) with z3 = th_w - integral of dth_w*; tau from (38).

    The controller memory is ``th_w_ref``, the integral of the velocity reference, so
    that a time-varying reference is handled; for a constant one it equals dth_w* t.
    The z3 term acts as the integral part of a PID and removes the steady error.
    """

    def __init__(self, gains: SMC2Params = SMC2Params(), nominal: PlantParams = NOMINAL,
                 th_w_ref0: float = 0.0) -> None:
        super().__init__(nominal)
        self.gains = gains
        self.th_w_ref = th_w_ref0

    def z(self, y: Measured, dth_w_ref: float) -> tuple[float, float, float, float]:
        """z = [th_b, th_b', th_w - th_w_ref, th_w' - dth_w*] (32)."""
        return (y.th_b, y.dth_b, y.th_w - self.th_w_ref, y.dth_w - dth_w_ref)

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        g = self.gains
        z1, z2, z3, z4 = self.z(y, dth_w_ref)
        s = g.mu1 * z1 + z2 + g.mu2 * z3 + g.mu3 * z4
        tau = smc_torque(self.compact(y.th_b, y.dth_w, y.dth_b), w=g.mu3, v=g.mu1 * z2 + g.mu2 * z4,
                         s=s, beta=g.beta2, eta=g.eta, F_gain=g.F_gain, phi=g.phi)
        return ControlOutput(tau, s)



RECORD = ControllerRecord(
    "smc2", SMC2, SMC2Params, "MwipSMC2",
    "SMC2 sliding-mode velocity controller of Huang et al. (2010), eq. (32)-(38)",
    Signal("s", "rad/s", "sliding variable s of eq. (32)"),
    uses=STATE_NAMES,  # z3 = th_w - th_w_ref needs the wheel angle
    gain_sets=(GainSet("smc2_paper", "SMC2 gains of Fig. 5: mu1 = 1.5, mu2 = 0.01, mu3 = 0.05",
                       SMC2Params().as_dict()),),
    monitor=MonitorHooks("mu3", "beta2", ("(35)", "(36)"), theorem4_conditions),
    modelica="MWIP.Controllers.SMC2", rank=2)
