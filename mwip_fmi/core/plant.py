"""The stateful MWIP plant: dynamics + disturbances + measurement + fall detection.

One class used by the plant FMU and by the in-process reference simulator, so both
run the same floating-point operations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controllers.base import Measured
from .disturbances import Disturbances
from .dynamics import State, derivative, float_rk4
from .params import ACTUAL, DisturbanceParams, InitialState, ParameterError, PlantParams

FALL_ANGLE = math.pi / 2
"""|th_b| at which the body has fallen (90 deg)."""


def upright(q: State):
    """Finite state with |th_b| < 90 deg (elementwise on arrays of runs)."""
    if isinstance(q[1], float):  # spelled out: the scalar plant calls this every step
        isfinite = math.isfinite
        return isfinite(q[0]) and isfinite(q[1]) and isfinite(q[2]) and isfinite(q[3]) and abs(q[1]) < FALL_ANGLE
    return np.isfinite(q[0]) & np.isfinite(q[1]) & np.isfinite(q[2]) & np.isfinite(q[3]) & (np.abs(q[1]) < FALL_ANGLE)


def fall_margin(q: State):
    """How far the body is from the fall: 90 deg - |th_b| (rad), > 0 exactly while :func:`upright`
    holds for a finite state; the fall's event indicator in the Model Exchange plant."""
    return FALL_ANGLE - abs(q[1])


def measure(q: State, n) -> Measured:
    """What the controllers read: the state plus the held noise ``n`` on (th_b, dth_w, dth_b)."""
    th_w, th_b, dw, db = q
    return tuple.__new__(Measured, (th_w, th_b + n[0], dw + n[1], db + n[2]))  # as float_compact's Compact


class StepError(ValueError):
    """A step that cannot be taken (bad step size or input); names the culprit."""


def check_input(name: str, v: float) -> None:
    """Refuse a non-finite input; the message names it."""
    if not math.isfinite(v):
        raise StepError(f"input {name} = {v!r} is not finite")


@dataclass(frozen=True)
class StepReport:
    ok: bool
    message: str = ""


_STEPPED = StepReport(True)  # every successful step reports this one (no object per step)


class Plant:
    """MWIP with the actual parameters, Table III disturbances and measurement noise.

    ``integrator`` is "rk4" (fixed step, ``substeps`` per communication step) or
    "scipy" (DOP853 per step, rtol 1e-11: the high-accuracy reference).
    """

    def __init__(self, params: PlantParams = ACTUAL, dist: DisturbanceParams = DisturbanceParams(),
                 init: InitialState = InitialState(), substeps: int = 1, t0: float = 0.0,
                 integrator: str = "rk4") -> None:
        if integrator not in ("rk4", "scipy"):
            raise ValueError(f"integrator must be 'rk4' or 'scipy', not {integrator!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise StepError(f"substeps = {substeps!r} must be an integer >= 1")
        self.nominal_params = params
        self.dist = Disturbances(dist, params, t0)
        self._set_params(params.replace(D_w=self.dist.D_w, D_b=self.dist.D_b))
        self.substeps = substeps
        self.integrator = integrator
        self.t = float(t0)
        self.q: State = init.vector()
        self.th_w0 = init.th_w0
        self.fallen = False
        self.fall_time = math.nan
        self.tau1_applied = 0.0
        self._check_fall(self.t)

    @property
    def distance(self) -> float:
        """Distance travelled along the ground since t0: r (th_w - th_w0)."""
        return self.params.r * (self.q[0] - self.th_w0)

    def measured(self) -> Measured:
        """Measured signals at the current time (noise per :mod:`disturbances`)."""
        return measure(self.q, self.dist.measurement_noise(self.t))

    def step(self, h: float, tau: float, tau_ext: float = 0.0) -> StepReport:
        """Advance by ``h`` with ``tau`` (and an external body torque) held."""
        if not (math.isfinite(h) and h > 0):
            raise StepError(f"communication step size h = {h!r} must be finite and > 0")
        if not (math.isfinite(tau) and math.isfinite(tau_ext)):  # the usual case costs no call
            check_input("tau", tau)
            check_input("tau_ext", tau_ext)
        if self.fallen:
            return StepReport(False, f"the body fell at t = {self.fall_time:.6g} s; no further steps")
        tau1 = self.dist.tau1(self.t) + tau_ext
        self.tau1_applied = tau1
        if self.integrator == "rk4":
            dt = h / self.substeps
            for i in range(self.substeps):
                t_sub = self.t + (i + 1) * dt
                try:
                    self.q = self._rk4(self.q, dt, tau, tau1)
                except (ValueError, ArithmeticError):
                    # a finite but huge input overflows inside a stage (sin(inf): "math domain
                    # error"): the state is not finite, which is a fall; q keeps the last state
                    self.fallen, self.fall_time, self.t = True, t_sub, t_sub
                    return StepReport(False, f"the body fell (non-finite state: the step with tau = "
                                             f"{tau:.6g} N m overflowed) at t = {t_sub:.6g} s")
                if not upright(self.q):
                    self._fell(t_sub)
                    self.t = t_sub
                    return StepReport(False, self._fall_message())
        else:
            self.q = self._scipy_step(h, tau, tau1)
            if self._check_fall(self.t + h):
                self.t = self.fall_time
                return StepReport(False, self._fall_message())
        self.t += h
        return _STEPPED

    def lie_still(self, h: float) -> None:
        """After a fall: the body lies where it fell, at rest, while time advances by ``h``
        (no torque acts any more: what a plant FMU told to hold shows)."""
        if not (math.isfinite(h) and h > 0):
            raise StepError(f"communication step size h = {h!r} must be finite and > 0")
        th_w, th_b, _, _ = self.q
        self.q = (th_w, th_b, 0.0, 0.0)
        self.tau1_applied = 0.0
        self.t += h

    def _scipy_step(self, h: float, tau: float, tau1: float) -> State:
        from scipy.integrate import solve_ivp

        def fall(t: float, q: Any) -> float:
            return abs(q[1]) - FALL_ANGLE
        fall.terminal = True  # type: ignore[attr-defined]
        sol = solve_ivp(lambda t, q: derivative(self.params, tuple(q), tau, tau1), (self.t, self.t + h),
                        self.q, method="DOP853", rtol=1e-11, atol=1e-12, events=fall)
        if sol.status == 1:
            self.fall_time = float(sol.t_events[0][0])
        return tuple(float(v) for v in sol.y[:, -1])  # type: ignore[return-value]

    def _check_fall(self, t: float) -> bool:
        if upright(self.q):
            return False
        self._fell(t)
        return True

    def _fell(self, t: float) -> None:
        self.fallen = True
        if math.isnan(self.fall_time):
            self.fall_time = t

    def _fall_message(self) -> str:
        why = "non-finite state" if not all(math.isfinite(v) for v in self.q) else "|th_b| >= 90 deg"
        return f"the body fell ({why}) at t = {self.fall_time:.6g} s"

    def get_state(self) -> dict[str, Any]:
        """Everything needed to resume exactly (JSON-serialisable)."""
        return {"t": self.t, "q": list(self.q), "fallen": self.fallen, "fall_time": self.fall_time,
                "tau1_applied": self.tau1_applied, "dist": self.dist.get_state(),
                "realized": {"D_w": self.dist.D_w, "D_b": self.dist.D_b,
                             "tau1_amplitude": self.dist.tau1_amplitude}}

    def set_state(self, s: dict[str, Any]) -> None:
        """Restore :meth:`get_state`; a state no run can reach (non-finite time or angles, a tau1
        amplitude more than 10 standard deviations from its mean) is refused before anything changes."""
        q, real, d = [float(v) for v in s["q"]], s["realized"], self.dist.params
        amp, spread = float(real["tau1_amplitude"]), 10 * math.sqrt(d.tau1_var) + 1e-9 * max(1.0, abs(d.tau1_mean))
        if (len(q) != 4 or not all(map(math.isfinite, [*q, float(s["t"]), float(s["tau1_applied"])]))
                or not all(math.isfinite(float(real[k])) and float(real[k]) >= 0 for k in ("D_w", "D_b"))
                or not abs(amp - d.tau1_mean) <= spread):
            raise ParameterError(f"not a state of a run of this plant (t {s['t']}, q {q}, realised {real})")
        self.t = float(s["t"])
        self.q = tuple(float(v) for v in s["q"])  # type: ignore[assignment]
        self.fallen = bool(s["fallen"])
        self.fall_time = float(s["fall_time"])
        self.tau1_applied = float(s["tau1_applied"])
        self.dist.set_state(s["dist"])
        real = s["realized"]
        self.dist.D_w, self.dist.D_b = float(real["D_w"]), float(real["D_b"])
        self.dist.tau1_amplitude = float(real["tau1_amplitude"])
        self._set_params(self.params.replace(D_w=self.dist.D_w, D_b=self.dist.D_b))

    def _set_params(self, params: PlantParams) -> None:
        """The parameters in use (with the realised damping) and the RK4 step bound to them."""
        self.params = params
        self._rk4 = float_rk4(params)
