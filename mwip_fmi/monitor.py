"""What the theorems assume, measured along a run: Delta (13)/(36), |f - f^| <= F (12)/(35),
the reaching condition (7) and the surface-stability conditions (22)/(42).

All quantities are evaluated at the *true* state with the actual plant (its slope and
the realised damping of the run) against the nominal model the controller uses; the
measurement noise is a separate effect and shows in the trajectories.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .disturbances import Disturbances
from .controllers import REGISTRY
from .dynamics import compact
from .engine import dist
from .equilibria import Condition, x_hat_star
from .params import ACTUAL, NOMINAL, PlantParams
from .results import SimResult
from .signals import STATE_NAMES, plant as col
from .scenarios import REF, Scenario


@dataclass
class Metrics:
    """Outcome of one run, computed from its recorded trajectory."""

    status: str
    stop_time: float
    final_dth_w: float  # mean over the last second
    steady_error: float  # final_dth_w - dth_w*
    settled: bool  # ptp(dth_w) over the last 2 s < SETTLE_PTP
    settling_time: float  # from then on |dth_w - final| < 2 % of dth_w*
    peak_th_b: float  # max |th_b|
    overshoot: float  # max(dth_w) - final (>= 0)


SETTLE_PTP = 0.1  # rad/s; with the paper's noise the true dth_w still wanders ~0.05 rad/s


def metrics(res: SimResult) -> Metrics:
    t, w = res["time"], res[col("dth_w")]
    last1 = t >= t[-1] - 1.0
    last2 = t >= t[-1] - 2.0
    final = float(np.mean(w[last1]))
    ok = res.status == "completed"
    band = 0.02 * REF
    outside = np.nonzero(np.abs(w - final) >= band)[0]
    ts = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else float(t[0])
    return Metrics(res.status, float(res.stop_time), final, final - REF,
                   ok and float(np.ptp(w[last2])) < SETTLE_PTP, ts if ok else math.nan,
                   float(np.max(np.abs(res[col("th_b")]))), max(0.0, float(np.max(w) - final)))


@dataclass
class Monitor:
    """Worst values of the theorems' assumptions seen along one SMC run."""

    delta_max: float  # max |Delta|, (13) / (36)
    beta: float  # the bound it is assumed to respect
    f_ratio_median: float  # median of |f - f^| / F over the run; > 1 violates (12) / (35)
    f_violated: float  # fraction of samples with |f - f^| > F
    reach_violated: float  # fraction of samples with |s| > phi where s ds/dt > -eta |s|  (7)
    reach_worst: float  # max of s ds/dt + eta |s| there
    surface: list[Condition] = field(default_factory=list)  # (22) / (42) at the reached equilibrium
    equilibrium: tuple[float, float, float] | None = None

    @property
    def delta_ok(self) -> bool:
        return self.delta_max <= self.beta

    @property
    def f_ok(self) -> bool:
        return self.f_violated == 0.0

    @property
    def surface_ok(self) -> bool | None:
        return None if not self.surface else all(c.holds for c in self.surface)


def realized_plant(sc: Scenario) -> PlantParams:
    """The actual plant of a scenario with the run's realised D_w, D_b (same draw as the FMU)."""
    base = ACTUAL.replace(**sc.plant)
    d = Disturbances(dist(sc), base)
    return base.replace(D_w=d.D_w, D_b=d.D_b)


def monitor(sc: Scenario, res: SimResult, m: Metrics) -> Monitor | None:
    """The assumption monitor for sliding-mode scenarios (None for a controller without monitor hooks)."""
    rec = REGISTRY[sc.controller]
    hooks = rec.monitor
    if hooks is None:
        return None
    p = realized_plant(sc)
    smc1 = sc.controller == "smc1"
    g = rec.params(**sc.gains)
    w, beta = getattr(g, hooks.weight), getattr(g, hooks.beta)
    t = res["time"]
    thw, x1, x2, x3 = (res[col(n)] for n in STATE_NAMES)
    n = len(t) - (1 if res.status != "completed" else 0)  # the fall row is past the physics
    delta = np.empty(n)
    ferr = np.empty(n)
    F = np.empty(n)
    for i in range(n):
        a = compact(p, x1[i], x2[i], x3[i])
        b = compact(NOMINAL, x1[i], x2[i], x3[i])
        delta[i] = ((w * a.M2 - a.M1) / a.Mbar) / ((w * b.M2 - b.M1) / b.Mbar) - 1.0
        f_hat = (b.a + w * b.b) / b.Mbar
        ferr[i] = abs((a.a + w * a.b) / a.Mbar - f_hat)
        F[i] = g.F_gain * abs(f_hat)
    # F = F_gain |f^| vanishes where f^ changes sign, so the maximum ratio says little;
    # the share of violating samples and the median ratio are reported instead
    ratio = ferr / np.maximum(F, 1e-12)
    if smc1:
        xh1, xh2, _ = x_hat_star(NOMINAL, REF)
        s = g.lam1 * (x1[:n] - xh1) + g.lam2 * (x2[:n] - xh2) + x3[:n]
    else:
        s = g.mu1 * x1[:n] + x3[:n] + g.mu2 * (thw[:n] - REF * t[:n]) + g.mu3 * (x2[:n] - REF)
    ds = np.gradient(s, t[:n])
    outside = np.abs(s) > g.phi
    reach = s * ds + g.eta * np.abs(s)
    bad = outside & (reach > 0)
    mon = Monitor(float(np.max(np.abs(delta))), beta, float(np.median(ratio)), float(np.mean(ferr > F)),
                  float(np.mean(bad[outside])) if outside.any() else 0.0,
                  float(np.max(reach[outside])) if outside.any() else -math.inf)
    if m.settled:
        last = t >= t[-1] - 1.0
        eq = (float(np.mean(x1[last])), float(np.mean(x2[last])), 0.0)
        mon.equilibrium = eq
        mon.surface = hooks.surface(p, g, eq)
    return mon
