"""First sliding-mode velocity controller, SMC1: eq. (5), (14), (15)."""
from __future__ import annotations

from ..equilibria import theorem2_conditions, x_hat_star
from ..params import NOMINAL, PlantParams, SMC1Params
from ..signals import Signal
from .base import Measured, SlidingMode, Surface
from .registry import ControllerRecord, GainSet, MonitorHooks


class SMC1(SlidingMode):
    """`s = lam1 (x1 - x^1*) + lam2 (x2 - x^2*) + x3` (5); tau from (15).

    Leaves the steady velocity error predicted by (21).
    """

    def __init__(self, gains: SMC1Params = SMC1Params(), nominal: PlantParams = NOMINAL) -> None:
        super().__init__(nominal)
        self.gains = gains

    @property
    def beta(self) -> float:
        return self.gains.beta1

    def surface(self, y: Measured, dth_w_ref: float) -> Surface:
        """s of eq. (5) at the nominal equilibrium estimate (6); w = lam2, v = lam1 x3."""
        xh1, xh2, _ = x_hat_star(self.nominal, dth_w_ref)
        g = self.gains
        return Surface(g.lam1 * (y.th_b - xh1) + g.lam2 * (y.dth_w - xh2) + y.dth_b, g.lam2, g.lam1 * y.dth_b)


RECORD = ControllerRecord(
    "smc1", SMC1, SMC1Params, "MwipSMC1",
    "SMC1 sliding-mode velocity controller of Huang et al. (2010), eq. (5), (14), (15)",
    Signal("s", "rad/s", "sliding variable s of eq. (5)"),
    gain_sets=(GainSet("smc1_lam1_5", "SMC1 gains of Fig. 3: lam1 = 5, lam2 = 0.1", SMC1Params(lam1=5.0).as_dict()),
               GainSet("smc1_lam1_15", "SMC1 gains of Fig. 3: lam1 = 15, lam2 = 0.1",
                       SMC1Params(lam1=15.0).as_dict())),
    monitor=MonitorHooks("lam2", "beta1", ("(12)", "(13)"), theorem2_conditions),
    modelica="MWIP.Controllers.SMC1", rank=1)
