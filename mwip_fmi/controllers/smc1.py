"""First sliding-mode velocity controller, SMC1: eq. (5), (14), (15)."""
from __future__ import annotations

from ..equilibria import x_hat_star
from ..params import NOMINAL, PlantParams, SMC1Params
from .base import Measured, SlidingMode, Surface


class SMC1(SlidingMode):
    """s = lam1 (x1 - x^1*) + lam2 (x2 - x^2*) + x3 (5); tau from (15).

    Leaves the steady velocity error predicted by (21).
    """

    name = "smc1"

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
