"""Equilibria (4), (6), (21) and the surface-stability conditions (22), (42)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .dynamics import compact
from .params import PlantParams, SMC1Params, SMC2Params

Equilibrium = tuple[float, float, float]  # (x1, x2, x3) = (th_b, dth_w, dth_b)


class NoEquilibrium(ValueError):
    """The requested equilibrium does not exist (e.g. the slope is too steep)."""


def _asin_checked(v: float, what: str) -> float:
    if not isinstance(v, (int, float)):  # a traced value: its C form makes the same check
        import numpy as np

        return np.arcsin(v)
    if not -1.0 < v < 1.0:
        raise NoEquilibrium(f"{what}: G_b sin(x1) would have to be {v:.4g} G_b; no upright equilibrium")
    return math.asin(v)


def x_star(p: PlantParams, dth_w_ref: float) -> Equilibrium:
    """Desired equilibrium (4): x3* = 0, x2* = ref, G_b sin(x1*) = D_w x2* + Mt."""
    return (_asin_checked((p.D_w * dth_w_ref + p.Mt) / p.G_b, "eq. (4)"), dth_w_ref, 0.0)


def x_hat_star(nominal: PlantParams, dth_w_ref: float) -> Equilibrium:
    """Nominal estimate (6): flat ground, G^_b sin(x^1*) = D^_w x^2*."""
    return (_asin_checked(nominal.D_w * dth_w_ref / nominal.G_b, "eq. (6)"), dth_w_ref, 0.0)


def holding_torque(p: PlantParams, x2: float) -> float:
    """Torque that holds a steady state with wheel rate x2: tau = (D_w + D_b) x2 + Mt."""
    return (p.D_w + p.D_b) * x2 + p.Mt


def x_bar_star_smc1(p: PlantParams, nominal: PlantParams, gains: SMC1Params,
                    dth_w_ref: float) -> Equilibrium:
    """Real equilibrium under SMC1, eq. (21), for the ideal (phi -> 0) sliding mode.

    Solves `x3 = 0, lam1 (x1 - x^1*) + lam2 (x2 - x^2*) = 0, G_b sin x1 = D_w x2 + Mt`.

    Parameters
    ----------
    p
        The real plant (``ACTUAL``, with its slope ``alpha``).
    nominal
        The model the controller is designed with (``NOMINAL``).
    gains
        SMC1's gains (lam1, lam2, ...).
    dth_w_ref
        The desired wheel rate (rad/s).

    Returns
    -------
    tuple of float
        (x1, x2, x3) = (th_b in rad, dth_w in rad/s, dth_b in rad/s); ``NoEquilibrium`` is raised
        where the slope leaves no upright equilibrium.

    Examples
    --------
    >>> from mwip_fmi.core.equilibria import x_bar_star_smc1
    >>> from mwip_fmi.core.params import ACTUAL, NOMINAL, SMC1Params
    >>> x1, x2, x3 = x_bar_star_smc1(ACTUAL, NOMINAL, SMC1Params(lam1=5.0), 7.0)
    >>> round(x2, 3), x3  # SMC1 leaves a steady wheel-rate error: 8.486 rad/s, not 7
    (8.486, 0.0)
    """
    from scipy.optimize import brentq

    xh1, xh2, _ = x_hat_star(nominal, dth_w_ref)
    k = gains.lam1 / gains.lam2

    def residual(x1: float) -> float:
        x2 = xh2 - k * (x1 - xh1)
        return p.G_b * math.sin(x1) - p.D_w * x2 - p.Mt

    lo, hi = -math.pi / 2 + 1e-9, math.pi / 2 - 1e-9
    if residual(lo) * residual(hi) > 0:
        raise NoEquilibrium("eq. (21) has no solution with |x1| < 90 deg")
    x1 = brentq(residual, lo, hi, xtol=1e-15, maxiter=200)
    return (x1, xh2 - k * (x1 - xh1), 0.0)


@dataclass(frozen=True)
class Condition:
    """One inequality ``lhs > rhs``: whether it holds and by how much (margin = lhs - rhs)."""

    name: str
    lhs: float
    rhs: float

    @property
    def margin(self) -> float:
        return self.lhs - self.rhs

    @property
    def holds(self) -> bool:
        return self.margin > 0

    def __str__(self) -> str:
        return f"{self.name}: {self.lhs:.6g} > {self.rhs:.6g} {'holds' if self.holds else 'FAILS'} (margin {self.margin:.4g})"


def theorem2_conditions(p: PlantParams, gains: SMC1Params, x_bar: Equilibrium) -> list[Condition]:
    """Condition (22) at the equilibrium ``x_bar``: lam1, lam2 > 0 and lam2 M2 - M1 < 0.

    Parameters
    ----------
    p
        The plant the equilibrium is of.
    gains
        SMC1's gains.
    x_bar
        The equilibrium, from [`x_bar_star_smc1`][mwip_fmi.core.equilibria.x_bar_star_smc1].

    Returns
    -------
    list of Condition
        One per inequality, each with its ``name``, both sides, ``holds`` and ``margin``.

    Examples
    --------
    >>> from mwip_fmi.core.equilibria import theorem2_conditions, x_bar_star_smc1
    >>> from mwip_fmi.core.params import ACTUAL, NOMINAL, SMC1Params
    >>> x = x_bar_star_smc1(ACTUAL, NOMINAL, SMC1Params(), 7.0)
    >>> [(c.name, c.holds) for c in theorem2_conditions(ACTUAL, SMC1Params(), x)]
    [('lam1 > 0', True), ('lam2 > 0', True), ('M1 > lam2 M2  (22)', True)]
    """
    cm = compact(p, *x_bar)
    return [
        Condition("lam1 > 0", gains.lam1, 0.0),
        Condition("lam2 > 0", gains.lam2, 0.0),
        Condition("M1 > lam2 M2  (22)", cm.M1, gains.lam2 * cm.M2),
    ]


def theorem4_conditions(p: PlantParams, gains: SMC2Params, q_star: Equilibrium) -> list[Condition]:
    """Conditions (42) at q*: mu1 M1 + D_w > mu2 M2, mu3 M2 < M1, mu_i > 0, mu1 mu3 > mu2."""
    cm = compact(p, *q_star)
    return [
        Condition("mu1 M1 + D_w > mu2 M2  (42)", gains.mu1 * cm.M1 + p.D_w, gains.mu2 * cm.M2),
        Condition("M1 > mu3 M2  (42)", cm.M1, gains.mu3 * cm.M2),
        Condition("mu1 > 0", gains.mu1, 0.0),
        Condition("mu2 > 0", gains.mu2, 0.0),
        Condition("mu3 > 0", gains.mu3, 0.0),
        Condition("mu1 mu3 > mu2  (42)", gains.mu1 * gains.mu3, gains.mu2),
    ]


def closed_loop_equilibrium(p: PlantParams, controller, dth_w_ref: float,
                            guess: Equilibrium | None = None) -> Equilibrium:
    """Steady state of plant ``p`` under a memoryless controller (SMC1, LQR), noise-free.

    Unlike (21) this keeps the boundary layer: it solves x3 = 0,
    G_b sin x1 = D_w x2 + Mt and tau(x) = (D_w + D_b) x2 + Mt for (x1, x2).
    """
    from scipy.optimize import fsolve

    from .controllers.base import Measured

    def residual(v):
        x1, x2 = float(v[0]), float(v[1])
        tau = controller.output(0.0, Measured(0.0, x1, x2, 0.0), dth_w_ref).tau
        return [p.G_b * math.sin(x1) - p.D_w * x2 - p.Mt, tau - holding_torque(p, x2)]

    x0 = guess or x_star(p, dth_w_ref)
    sol, _, ier, msg = fsolve(residual, [x0[0], x0[1]], xtol=1e-13, full_output=True)
    if ier != 1 or not abs(sol[0]) < math.pi / 2:
        raise NoEquilibrium(f"closed-loop equilibrium not found: {msg}")
    return (float(sol[0]), float(sol[1]), 0.0)
