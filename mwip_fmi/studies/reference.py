"""In-process closed-loop reference simulation with the co-simulation's semantics.

Every communication step ``h`` the controller reads the plant's measured signals
at t_k and its torque is held over [t_k, t_k + h) while the plant integrates
(zero-order hold).  ``algorithm="gauss-seidel"`` is this zero-delay sample and hold;
``algorithm="jacobi"`` gives the controller the measurement of the previous
communication point (a one-step delay), as a Jacobi master does; at t_0 both use
the initial exchange.  ``integrator="scipy"`` replaces RK4 by DOP853 at tight
tolerances with the same hold, to measure the fixed-step error.
"""
from __future__ import annotations

import math
from typing import Callable

from ..core import signals as sig
from ..core.controllers import Controller, make_controller
from ..core.controllers.base import Measured
from ..core.params import ACTUAL, DisturbanceParams, InitialState, PlantParams
from ..core.plant import Plant, StepError
from ..cosim.master import ALGORITHMS  # the master's couplings, reproduced here in process
from ..cosim.results import SimResult, to_structured


def columns(diagnostic: str) -> tuple[str, ...]:
    """The result columns: the master's names for the same signals (``plant.th_b``, ...)."""
    return ((sig.TIME,) + tuple(sig.plant(n) for n in sig.PLANT_RECORDED)
            + tuple(sig.controller(n) for n in (sig.TORQUE.name, diagnostic, sig.REFERENCE.name)))

Reference = float | Callable[[float], float]


def simulate(controller: Controller | str = "smc2", plant: PlantParams = ACTUAL,
             dist: DisturbanceParams = DisturbanceParams(), init: InitialState = InitialState(),
             h: float = 1e-3, t_stop: float = 20.0, t_start: float = 0.0,
             dth_w_ref: Reference = 7.0, substeps: int = 1, algorithm: str = "gauss-seidel",
             integrator: str = "rk4") -> SimResult:
    """Run the closed loop in process (no FMI) from ``t_start`` to ``t_stop``; stop early on a fall.

    The reference the FMUs are checked against: the same core, the same sample and hold.

    Parameters
    ----------
    controller
        A controller, or its kind (``"smc1"``, ``"smc2"``, ``"lqr"``, ``"pid"``) with its default
        gains and the nominal model.
    plant
        The plant's parameters (default ``ACTUAL``, Table II).
    dist
        The disturbances (Table III) and the random seed.
    init
        The initial state.
    h
        Communication step (s).
    t_stop, t_start
        Stop and start time (s).
    dth_w_ref
        The desired wheel rate (rad/s): a number, or a function of time.
    substeps
        Integrator steps per communication step.
    algorithm
        ``"gauss-seidel"`` or ``"jacobi"``, as the master's.
    integrator
        ``"rk4"`` (the FMUs') or another of the core's integrators.

    Returns
    -------
    SimResult
        One row per communication point t_k = t_start + k h, with the co-simulation master's
        column names (`columns`).

    Examples
    --------
    >>> from mwip_fmi.studies.reference import simulate
    >>> from mwip_fmi.core.params import NOMINAL
    >>> res = simulate("smc1", plant=NOMINAL, t_stop=1.0)
    >>> res.status, round(float(res["plant.th_b"][0]), 3)
    ('completed', -0.175)
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, not {algorithm!r}")
    if not (math.isfinite(h) and h > 0):
        raise StepError(f"communication step size h = {h!r} must be finite and > 0")
    if not t_stop > t_start:
        raise ValueError(f"t_stop = {t_stop!r} must be greater than t_start = {t_start!r}")
    ctrl = make_controller(controller) if isinstance(controller, str) else controller
    ref = dth_w_ref if callable(dth_w_ref) else (lambda t, v=float(dth_w_ref): v)
    p = Plant(plant, dist, init, substeps=substeps, t0=t_start, integrator=integrator)
    n_steps = int(round((t_stop - t_start) / h))
    rows: list[tuple[float, ...]] = []
    settings = dict(controller=ctrl.name, h=h, t_start=t_start, t_stop=t_stop, substeps=substeps,
                    algorithm=algorithm, integrator=integrator, D_w=p.params.D_w, D_b=p.params.D_b,
                    tau1_amplitude=p.dist.tau1_amplitude)
    y_prev: Measured | None = None
    status, message = "completed", ""
    for k in range(n_steps + 1):
        t = t_start + k * h
        y = p.measured()
        r = ref(t)
        y_ctrl = y if algorithm == "gauss-seidel" or y_prev is None else y_prev
        tau, s = ctrl.output(t, y_ctrl, r)
        rows.append((t, *p.q, *y, p.distance, p.dist.tau1(t), tau, s, r))
        if p.fallen:
            status, message = "fallen", f"the body fell (|th_b| >= 90 deg) at t = {p.fall_time:.6g} s"
            break
        if k == n_steps:
            break
        report = p.step(h, tau)
        ctrl.advance(h, r)
        y_prev = y
        if not report.ok:
            status, message = "fallen", report.message
            rows.append((t_start + (k + 1) * h, *p.q, *p.measured(), p.distance, p.tau1_applied,
                         math.nan, math.nan, r))
            break
    data = to_structured(columns(ctrl.diagnostic), rows)
    return SimResult(data, status, float(data["time"][-1]), message, settings)
