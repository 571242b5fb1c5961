"""Seeded Gaussian disturbances of Table III and their sampling rules.

The paper does not say how its random quantities evolve in time.  Our reading
(each part can be switched off):

* ``D_w``, ``D_b``: drawn **once per run** from N(mean, variance), clipped at 0
  (negative damping is not physical; with variance 0.03, D_b < 0 would occur in
  28 % of draws).
* ``tau1``: one amplitude drawn once per run from N(tau1_mean, tau1_var), applied
  on ``tau1_t_on <= t < tau1_t_off`` (evaluated at each communication step's start).
* measurement noise on th_b, dth_w, dth_b: a new N(0, var) triple every
  ``noise_period`` seconds (sample index floor((t - t0) / noise_period)), held in between;
  th_w is measured without noise (Table III lists none for it).

The random stream does not depend on the switches or on the step size: the
per-run values are always drawn first, in the order D_w, D_b, tau1; then one
noise triple per noise sample index, skipped indices included.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .params import DisturbanceParams, ParameterError, PlantParams

MAX_DRAWS = 5_000_000  # noise samples drawn at once (120 MB): more is a mistake in noise_period, h or a state

# Tolerance on event times: communication points t0 + k h carry rounding errors of
# order 1e-13; 1e-9 s keeps window edges and sample indices unambiguous.
TIME_EPS = 1e-9


def sample_index(t: float, t0: float, period: float) -> int:
    """Index of the noise sample held at time t: floor((t - t0) / period), robust to rounding."""
    return math.floor((t - t0 + TIME_EPS) / period)


def in_window(t, t_on, t_off):
    """t_on <= t < t_off with the event tolerance; elementwise on arrays of windows."""
    return (t_on <= t + TIME_EPS) & (t + TIME_EPS < t_off)


class Disturbances:
    """The realisation of Table III for one run."""

    def __init__(self, dist: DisturbanceParams, plant: PlantParams, t0: float = 0.0) -> None:
        self.params = dist
        self.t0 = t0
        self.rng = np.random.default_rng(dist.seed)
        z = self.rng.standard_normal(3)
        if dist.damping_random:
            self.D_w = max(0.0, plant.D_w + math.sqrt(dist.D_w_var) * float(z[0]))
            self.D_b = max(0.0, plant.D_b + math.sqrt(dist.D_b_var) * float(z[1]))
        else:
            self.D_w, self.D_b = plant.D_w, plant.D_b
        self.tau1_amplitude = dist.tau1_mean + math.sqrt(dist.tau1_var) * float(z[2])
        self._sd = np.array([math.sqrt(dist.noise_var_th_b), math.sqrt(dist.noise_var_dth_w),
                             math.sqrt(dist.noise_var_dth_b)])
        self.noise_index = -1
        self.noise = (0.0, 0.0, 0.0)

    def tau1(self, t: float) -> float:
        """Disturbance torque on the body at time t (held over a step)."""
        p = self.params
        if p.tau1_on and in_window(t, p.tau1_t_on, p.tau1_t_off):
            return self.tau1_amplitude
        return 0.0

    def measurement_noise(self, t: float) -> tuple[float, float, float]:
        """Noise on (th_b, dth_w, dth_b) at time t; draws the samples up to t's index."""
        if not self.params.noise_on:
            return (0.0, 0.0, 0.0)
        k = sample_index(t, self.t0, self.params.noise_period)
        if k > self.noise_index:
            self.noise = tuple(float(v) for v in self.noise_samples(k)[-1])  # type: ignore[assignment]
        return self.noise

    def noise_samples(self, upto: int) -> np.ndarray:
        """The noise triples of sample indices noise_index + 1 .. ``upto``, drawn now (rows).

        The stream is the same whichever way the draws are grouped: the batch engine takes
        many samples at once, a single run one at a time.
        """
        n = upto - self.noise_index
        if n > MAX_DRAWS:  # refused before anything is allocated
            raise self._too_many(n, upto)
        z = self.rng.standard_normal((n, 3)) * self._sd
        self.noise_index = upto
        return z

    def check_draws(self, t: float) -> None:
        """Raise ParameterError if the noise at time ``t`` would need more than MAX_DRAWS samples
        at once (a step checks its end before it is taken; the standalone plant does the same)."""
        if not self.params.noise_on:
            return
        q = (t - self.t0 + TIME_EPS) / self.params.noise_period  # inf for noise_period = 5e-324
        k = math.floor(q) if math.isfinite(q) else q
        if not k - self.noise_index <= MAX_DRAWS:
            raise self._too_many(k - self.noise_index, k)

    def _too_many(self, n: int, upto: int) -> ParameterError:
        return ParameterError(f"the measurement noise would need {n:.3g} samples at once (noise_period = "
                              f"{self.params.noise_period:g} s, up to sample {upto:.3g} from {self.noise_index:.3g}); "
                              f"at most {MAX_DRAWS:.0e}: choose a larger noise_period or a shorter step")

    def get_state(self) -> dict[str, Any]:
        """JSON-serialisable hidden state (RNG position and the held noise sample)."""
        return {"rng": self.rng.bit_generator.state, "noise_index": self.noise_index,
                "noise": list(self.noise), "t0": self.t0}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`; a state no run can reach (a crafted one) is refused unchanged."""
        index, t0 = int(state["noise_index"]), float(state["t0"])
        noise = tuple(float(v) for v in state["noise"])
        if index < -1 or not math.isfinite(t0) or len(noise) != 3 or not all(map(math.isfinite, noise)):
            raise ParameterError(f"not a disturbance state of a run (noise_index {index}, t0 {t0}, noise {noise})")
        self.rng.bit_generator.state = state["rng"]
        self.noise_index, self.t0, self.noise = index, t0, noise  # type: ignore[assignment]
