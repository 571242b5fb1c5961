"""Batch engine: many closed-loop runs of one controller stepped together.

Nothing here restates the model.  The plant is :func:`mwip_fmi.core.dynamics.rk4_step`, the
controller is the core's own ``output``/``advance``, the disturbances are the runs' own
:class:`~mwip_fmi.core.disturbances.Disturbances` (the same seeded streams, drawn in blocks), and the
fall test is :func:`mwip_fmi.core.plant.upright`.  The runs are either stepped by a compiled loop
(:mod:`mwip_fmi.studies.kernel` traces those functions and numba compiles the record inside the
whole time loop over steps and runs, :class:`_Fused`: one call per block of noise samples) or, step
by step from Python, by those functions fed numpy arrays with one element per run.  The loop
mirrors :func:`mwip_fmi.studies.reference.simulate` (Gauss-Seidel sample and hold, RK4 with
``substeps``), so every run equals its reference run with either stepper (tests: 1e-12;
measured 0.0 on x86-64).  Runs that fall or fail leave the arrays at once.

Chosen by measurement (``benchmarks/numba_vs_numpy.py``, ``benchmarks/bench_sweep.py``; the
README quotes the numbers): the compiled step is faster per run-step than numpy, the more so the
fewer runs go together, and close to a numba loop written by hand; numba is an optional extra,
and without it the numpy stepper gives the same rows.
"""
from __future__ import annotations

import math
import warnings
from types import SimpleNamespace
from typing import Any, Callable, Sequence

import numpy as np

from ..core.controllers.base import Controller, Measured
from ..core.disturbances import TIME_EPS, Disturbances, in_window, sample_index
from ..core.dynamics import rk4_step
from ..core.params import DisturbanceParams, InitialState, PlantParams
from ..core.plant import StepError, check_input, upright
from ..core.scenarios import REF, T_STOP, H
from ..core.trace import TraceError
from .monitor import PEAK_SKIP
from .outcome import WINDOW, outcome

ENGINE_VERSION = 2
"""Of the stepping, not of the results (every version gives the same rows): 1 = the compiled step
called from Python once per communication step; 2 = the whole loop compiled, one call per noise
block (:class:`_Fused`).  Studies keep it with their cost."""
CLOCK_BLOCK = 4096
"""Steps whose clocks and controller memory the compiled loop gets at a time (memory: 4 x 8 B x block)."""
NOISE_BLOCK = 256
"""Noise samples drawn per run at a time (memory: 3 x 8 B x block x runs)."""
_PLANT = ("m11", "m12", "m22", "G_b", "Mt", "D_w", "D_b", "alpha")  # what dynamics reads


def _column(values: Sequence[Any]) -> Any:
    """One value per run: a float when all runs share it (cheaper arithmetic), else an array."""
    first = values[0]
    return float(first) if all(v == first for v in values) else np.array(values, dtype=np.float64)


class _Runs:
    """Per-run arrays of the runs still going, and how to drop the ones that stopped.

    The noise block is not compacted when runs stop (a copy of samples x 3 x runs at every fall):
    ``ncol`` holds each run's column in it, compacted like every other per-run array."""

    def __init__(self, **cols: Any) -> None:
        self.cols = cols

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["cols"][name]
        except KeyError:
            raise AttributeError(name) from None

    def keep(self, mask: np.ndarray) -> None:
        self.cols = {k: v[..., mask] if isinstance(v, np.ndarray) and k != "noise" else v
                     for k, v in self.cols.items()}

    def noise_at(self, row: int) -> np.ndarray:
        """The (3, runs) noise sample of block row ``row`` of the runs still going."""
        block = self.cols["noise"][row]
        return block if len(self.ncol) == block.shape[1] else block[:, self.ncol]


def measure(q: Sequence[Any], nz: Sequence[Any]) -> Measured:
    """What the controllers read: the state plus the held noise sample, as :meth:`Plant.measured`."""
    return Measured(q[0], q[1] + nz[0], q[2] + nz[1], q[3] + nz[2])


def simulate_batch(controller: Controller | Sequence[Controller], plants: Sequence[PlantParams],
                   dists: Sequence[DisturbanceParams], h: float = H, t_stop: float = T_STOP,
                   dth_w_ref: float = REF, init: InitialState = InitialState(), substeps: int = 1,
                   kernel: str | None = None, overshoot: bool = False) -> list[dict[str, Any]]:
    """Run ``len(plants)`` closed loops of ``controller`` together; one :func:`outcome` row per run.

    ``dists`` must share ``noise_period`` (group runs by it).  The controller must keep no
    per-run memory that depends on the measurement (SMC1, SMC2, LQR, PID keep none).
    ``controller`` may be a list, one controller per run (gains and nominal models differ; the
    class and the memory are shared): the compiled step then reads each run's own constants
    (:func:`mwip_fmi.studies.kernel.generate` with ``per_run``), and the numpy stepper runs
    each controller's run on its own (the same rows).
    ``kernel``: "numba" (the compiled step of :mod:`mwip_fmi.studies.kernel`), "numpy" (the core's
    functions on arrays) or "auto"/None ($MWIP_FMI_BATCH_KERNEL, else numba when installed and
    the controller can be traced); both give the same rows.  ``overshoot``: each row also has
    ``max_dth_w``, the largest true dth_w of the run (for :class:`~mwip_fmi.studies.monitor.Metrics`'
    overshoot).
    """
    n = len(plants)
    if n == 0:
        return []
    if len(dists) != n:
        raise ValueError(f"{n} plants but {len(dists)} disturbance sets")
    if not isinstance(controller, Controller):
        ctrls = list(controller)
        if len(ctrls) != n:
            raise ValueError(f"{n} plants but {len(ctrls)} controllers")
        if len({type(c) for c in ctrls}) > 1 or len({tuple(c.memory().items()) for c in ctrls}) > 1:
            raise ValueError("the controllers of one batch must be of one class with the same memory")
        traced = None
        if stepper_choice(kernel) == "numba":
            try:
                traced = _per_run_source(ctrls, dth_w_ref)
            except TraceError:  # gains that change the traced operations: each run on its own
                pass
        if traced is None:  # (the numpy stepper shares one controller)
            return [simulate_batch(c, [p], [d], h, t_stop, dth_w_ref, init, substeps, kernel, overshoot)[0]
                    for c, p, d in zip(ctrls, plants, dists)]
        controller = _Traced(ctrls, traced)
    periods = {d.noise_period for d in dists}
    if len(periods) > 1:
        raise ValueError(f"runs of one batch must share noise_period; got {sorted(periods)}")
    if not (math.isfinite(h) and h > 0):
        raise StepError(f"communication step size h = {h!r} must be finite and > 0")
    if not t_stop > 0:
        raise ValueError(f"t_stop = {t_stop!r} must be greater than t_start = 0.0")
    period = periods.pop()
    draws = [Disturbances(d, p) for d, p in zip(dists, plants)]
    real = [p.replace(D_w=d.D_w, D_b=d.D_b) for p, d in zip(plants, draws)]  # as Plant does
    n_steps = int(round(t_stop / h))
    rows = int(math.ceil(WINDOW / h)) + 2  # ring buffer of dth_w rows: enough for the outcome window
    tail = np.empty((rows, n))
    peak = _TransientPeak(n, init.th_b0, _first_row_at(PEAK_SKIP, h))
    last_row = np.zeros(n, dtype=np.int64)
    ends: list[tuple[str, str] | None] = [None] * n
    R = _Runs(idx=np.arange(n), Q=np.repeat(np.array(init.vector(), dtype=np.float64)[:, None], n, axis=1),
              noise_on=np.array([d.noise_on for d in dists]),
              tau1_on=np.array([d.tau1_on for d in dists]), t_on=np.array([d.tau1_t_on for d in dists]),
              t_off=np.array([d.tau1_t_off for d in dists]),
              amp=np.array([d.tau1_amplitude for d in draws]),
              noise=np.zeros((0, 3, n)), ncol=np.arange(n), **{f"P_{k}": _column([getattr(p, k) for p in real]) for k in _PLANT})
    if not np.all(upright(tuple(R.Q))):
        raise ValueError("the initial state has already fallen")
    wmax = np.full(n, -np.inf)  # the largest dth_w of each run (with ``overshoot``)
    step = _stepper(controller, dth_w_ref, kernel, R, n)
    controller = controller if isinstance(controller, Controller) else controller[0]  # memory: shared
    j_lo = 0  # noise sample index of R.noise[0]
    j_max = sample_index(t_stop + h, 0.0, period)
    tp = 0.0  # the plant's own clock, accumulated like Plant.t
    dt = h / substeps

    def finish(mask: np.ndarray, status: str, message: Any, row: int) -> None:
        for pos in np.flatnonzero(mask):
            i = int(R.idx[pos])
            ends[i] = (status, message(pos) if callable(message) else message)
            last_row[i] = row
        R.keep(~mask)

    def record(row: int, q1: np.ndarray, q2: np.ndarray, who: Any = None) -> None:
        if who is None and len(R.idx) == n:  # nobody has left yet: plain slices, no gather/scatter
            tail[row % rows] = q2
            peak.add(row, q1, slice(None), live=True)
            if overshoot:
                np.maximum(wmax, q2, out=wmax)
        else:
            idx = R.idx if who is None else R.idx[who]
            tail[row % rows, idx] = q2
            peak.add(row, q1, idx, live=who is None)
            if overshoot:
                wmax[idx] = np.maximum(wmax[idx], q2)

    def refuse(bad: np.ndarray, tau: np.ndarray, k: int) -> None:
        """Runs whose controller gave a non-finite torque end as errors (the plant refuses it)."""
        finish(bad, "error", lambda pos: _input_error(float(tau[pos])), k)

    def fall(fell: np.ndarray, sub: Any, k: int) -> None:
        """Runs that fell in substep ``sub`` (per run or one for all) leave with the reference's fall row."""
        record(k + 1, R.Q[1][fell], R.Q[2][fell], fell)
        t_sub = tp + (np.broadcast_to(sub, fell.shape) + 1) * dt
        finish(fell, "fallen", lambda pos: _fall_message(R.Q[:, pos], float(t_sub[pos])), k + 1)

    if isinstance(step, _Fused):  # the whole loop compiled
        step.simulate(controller, R, draws, n_steps, h, dt, substeps, period, j_max, dth_w_ref, tail, peak, wmax,
                      ends, last_row)
    else:
        with np.errstate(all="ignore"):  # fallen runs go through inf/nan before they leave
            for k in range(n_steps + 1):
                if not len(R.idx):
                    break
                t = 0.0 + k * h
                j = sample_index(tp, 0.0, period)
                if j - j_lo >= R.noise.shape[0]:
                    j_lo = j
                    R.cols["noise"] = _noise_block(draws, R.idx, R.noise_on, j, min(j + NOISE_BLOCK - 1, j_max))
                    R.cols["ncol"] = np.arange(len(R.idx))
                record(k, R.Q[1], R.Q[2])
                if k == n_steps:
                    finish(np.ones(len(R.idx), bool), "completed", "", k)
                    break
                step(t, tp, R.noise_at(j - j_lo), dt, substeps, k, refuse, fall)
                controller.advance(h, dth_w_ref)
                tp += h
    out = [_row(i, ends[i], int(last_row[i]), tail, rows, peak.value(i, int(last_row[i])), h, dth_w_ref)
           for i in range(n)]
    if overshoot:
        for i, row in enumerate(out):
            row["max_dth_w"] = float(wmax[i]) if row["status"] != "error" else math.nan
    return out


def stepper_choice(kernel: str | None) -> str:
    """The stepper the batch engine will use for ``kernel`` (:func:`mwip_fmi.studies.kernel.choice`)."""
    from . import kernel as K

    return K.choice(K.requested(kernel))


class _TransientPeak:
    """:func:`mwip_fmi.studies.monitor.transient_peak` of every run, kept row by row: max |th_b| from the
    first row whose sign differs from th_b(0)'s (or from row ``k_skip``, at PEAK_SKIP, if none does)."""

    def __init__(self, n: int, th_b0: float, k_skip: int) -> None:
        self.sign0, self.k_skip = float(np.sign(th_b0)), k_skip
        self.crossed = np.zeros(n, bool)
        self.after_cross = np.zeros(n)  # max |th_b| from the crossing row on (0 before it)
        self.after_skip = np.zeros(n)  # max |th_b| from row k_skip on
        self.last = np.zeros(n)  # |th_b| of the latest row
        self.all_crossed = False  # then only after_cross still matters

    def add(self, row: int, th_b: np.ndarray, who: Any, live: bool) -> None:
        """Row ``row`` of the runs ``who`` (``live``: every run still going)."""
        a = np.abs(th_b)
        if self.all_crossed:
            self.after_cross[who] = np.maximum(self.after_cross[who], a)
            return
        self.last[who] = a
        if row >= 1:
            self.crossed[who] |= np.sign(th_b) * self.sign0 <= 0
            self.all_crossed = live and bool(self.crossed[who].all())
        self.after_cross[who] = np.where(self.crossed[who], np.maximum(self.after_cross[who], a), 0.0)
        if row >= self.k_skip:
            self.after_skip[who] = np.maximum(self.after_skip[who], a)

    def value(self, i: int, last_row: int) -> float:
        if self.crossed[i]:
            return float(self.after_cross[i])
        return float(self.after_skip[i] if last_row >= self.k_skip else self.last[i])  # transient_peak's tail


def _first_row_at(t: float, h: float) -> int:
    """The first row k with time 0.0 + k h >= t (numpy.searchsorted on the rows' times, as monitor does)."""
    k = max(0, math.ceil(t / h))
    while k > 0 and 0.0 + (k - 1) * h >= t:
        k -= 1
    while 0.0 + k * h < t:
        k += 1
    return k


def _tau1(R: _Runs, tp: float) -> np.ndarray:
    """tau1 of every run still going at plant time ``tp`` (the same rule as Disturbances.tau1)."""
    return np.where(R.tau1_on & in_window(tp, R.t_on, R.t_off), R.amp, 0.0) + 0.0


def _stepper(controller: Controller | _Traced, ref: float, kernel: str | None, R: _Runs,
             n: int) -> _Fused | Callable[..., None]:
    """The compiled loop over every step (:class:`_Fused`), or one communication step of the runs
    still going with the core on arrays.

    With one controller per run the step is compiled with per-run constants (required: the
    caller has checked that numba is the stepper)."""
    from . import kernel as K

    asked = K.requested(kernel)
    per_run = isinstance(controller, _Traced)
    if per_run:
        asked = "numba"
    if K.choice(asked) == "numba":
        try:
            if per_run:
                src, cc, cs = controller.source
            else:
                src, cc, cs = K.generate(controller, measure, ref, rk4_step, upright, _PLANT)
        except TraceError as e:
            if asked == "numba":
                raise K.KernelUnavailable(f"controller {controller.name!r} cannot be compiled: {e}") from e
        else:
            try:
                run = K.compile_step(src, per_run=True) if per_run else K.compile_step(src)
                return _Fused(run, cc, cs, R, n)
            except K.KernelUnavailable as e:
                if asked == "numba":
                    raise
                warnings.warn(f"{e}; stepping the runs with numpy instead", RuntimeWarning, stacklevel=3)
    assert not per_run
    return _numpy(controller, ref, R)


class _Traced(list):
    """One controller per run and the step source traced from them (constants x runs)."""

    def __init__(self, ctrls: list[Controller], source: tuple[str, np.ndarray, np.ndarray]) -> None:
        super().__init__(ctrls)
        self.source = source


def _per_run_source(ctrls: list[Controller], ref: float) -> tuple[str, np.ndarray, np.ndarray]:
    """One source for controllers that differ only in their numbers; their constants as columns."""
    from . import kernel as K

    src, cc, cs, cols = None, None, None, []
    for c in ctrls:
        s, cc_i, cs_i = K.generate(c, measure, ref, rk4_step, upright, _PLANT, per_run=True)
        if src is None:
            src, cs = s, cs_i
        elif s != src:  # a gain that changes the traced operations (a branch on a gain)
            raise TraceError(f"controller {c.name!r}: its gains change the traced operations; batch such runs "
                             "separately")
        cols.append(cc_i)
    assert src is not None and cs is not None
    return src, np.ascontiguousarray(np.array(cols, dtype=np.float64).T), cs


class _Fused:
    """The compiled loop (:func:`mwip_fmi.studies.kernel.compile_step`): every step of every run in
    one call per noise block, the rows recorded as they are made (the arrays of :class:`_TransientPeak`,
    the ring buffer of dth_w, the largest dth_w), without Python between the steps.

    What the stepped loop of :func:`simulate_batch` computes in Python between steps is computed
    here for :data:`CLOCK_BLOCK` steps at a time, by the same code: the clocks (``0.0 + k h``, the
    plant's accumulated ``tp``), the noise sample index of each step and the controller memory (its
    own ``advance``)."""

    def __init__(self, run: Callable[..., Any], cc: np.ndarray, cs: np.ndarray, R: _Runs, n: int) -> None:
        self.run, self.cs = run, cs
        self.PP = np.array([np.broadcast_to(R.cols[f"P_{k}"], (n,)) for k in _PLANT], dtype=np.float64)
        self.cc = cc  # constants (x runs, with one controller per run): runs are never compacted here

    def simulate(self, controller: Controller, R: _Runs, draws: list[Disturbances], n_steps: int, h: float,
                 dt: float, substeps: int, period: float, j_max: int, ref: float, tail: np.ndarray,
                 peak: _TransientPeak, wmax: np.ndarray, ends: list, last_row: np.ndarray) -> None:
        n = len(R.idx)
        mem = list(controller.memory())
        B = min(CLOCK_BLOCK, n_steps + 1)
        TP, J, MEM = np.empty(B), np.empty(B, np.int64), np.zeros((B, len(mem)))
        tp, fall_tp = 0.0, np.zeros(n)  # fall_tp: the plant time at the start of a run's last step
        status, sub, tau = np.zeros(n, np.int8), np.zeros(n, np.int32), np.zeros(n)
        live, n_live, k, k_base, k_end = np.arange(n, dtype=np.int64), n, 0, 0, 0
        noise, ncol, j_lo = np.zeros((0, 3, n)), np.zeros(n, np.int64), 0
        while k <= n_steps and n_live:
            if k == k_end:  # the clocks of the next steps
                k_base, k_end = k, min(n_steps + 1, k + CLOCK_BLOCK)
                for i in range(k_end - k_base):
                    TP[i], J[i] = tp, sample_index(tp, 0.0, period)
                    if mem:
                        MEM[i] = [float(v) for v in controller.memory().values()]
                    controller.advance(h, ref)
                    tp += h
                T = np.arange(k_base, k_base + B) * h + 0.0  # 0.0 + k h
            was = status.copy()
            k, n_live = self.run(R.Q, self.PP, self.cc, self.cs, T, TP, MEM, J, k_base, k_end, noise, ncol, j_lo,
                                 R.tau1_on, R.t_on, R.t_off, R.amp, TIME_EPS, dt, substeps, k, n_steps, live, n_live,
                                 status, last_row, sub, tau, tail, peak.crossed, peak.after_cross, peak.after_skip,
                                 peak.last, peak.k_skip, peak.sign0, wmax)
            fell = (status == 1) & (was == 0)
            fall_tp[fell] = TP[last_row[fell] - 1 - k_base]
            if k < k_end and n_live:  # the noise block ran out: the next one, for the runs still going
                j_lo, idx = int(J[k - k_base]), live[:n_live]
                noise = _noise_block(draws, idx, R.noise_on[idx], j_lo, min(j_lo + NOISE_BLOCK - 1, j_max))
                ncol[idx] = np.arange(n_live)
        for i in range(n):
            if status[i] == 2:
                ends[i] = ("error", _input_error(float(tau[i])))
            elif status[i] == 1:  # at plant time tp + (sub + 1) dt of the step before its last row
                ends[i] = ("fallen", _fall_message(R.Q[:, i], float(fall_tp[i] + (int(sub[i]) + 1) * dt)))
            else:
                ends[i] = ("completed", "")


def _numpy(controller: Controller, ref: float, R: _Runs) -> Callable[..., None]:
    def run(t: float, tp: float, nz: np.ndarray, dt: float, substeps: int, k: int, refuse: Any, fall: Any) -> None:
        tau, _ = controller.output(t, measure(tuple(R.Q), nz), ref)
        tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), R.idx.shape)
        bad = ~np.isfinite(tau)
        if bad.any():
            refuse(bad, tau, k)
            tau = tau[~bad]
        if not len(R.idx):
            return
        tau1 = _tau1(R, tp)
        P = SimpleNamespace(**{k: R.cols[f"P_{k}"] for k in _PLANT})
        for i in range(substeps):
            q = rk4_step(P, tuple(R.Q), dt, tau, tau1)
            R.Q[:] = q
            fell = ~upright(q)
            if fell.any():
                keep = ~fell
                tau, tau1 = tau[keep], tau1[keep]
                fall(fell, i, k)
                if not len(R.idx):
                    return
                P = SimpleNamespace(**{k: R.cols[f"P_{k}"] for k in _PLANT})
    return run


def _noise_block(draws: list[Disturbances], idx: np.ndarray, on: np.ndarray, j: int, j_hi: int) -> np.ndarray:
    """Noise of sample indices j..j_hi for the runs still going: shape (samples, 3, runs), so that
    one sample of every run is one contiguous (3, runs) block."""
    m = j_hi - j + 1
    if not on.any():  # no noise at all (Table III off): zeros, without building them run by run
        return np.zeros((m, 3, len(idx)))
    zero = np.zeros((m, 3))
    per_run = [draws[i].noise_samples(j_hi)[-m:] if on[pos] else zero for pos, i in enumerate(idx)]
    return np.stack(per_run, axis=-1)  # one copy into the layout (measured faster than stack + transpose)


def _input_error(v: float) -> str:
    try:
        check_input("tau", v)
    except StepError as e:
        return str(e)
    return ""


def _fall_message(q: np.ndarray, t: float) -> str:
    """The reference's fall message, from the state ``q`` the run fell in."""
    finite = bool(np.all(np.isfinite(q)))
    return f"the body fell ({'|th_b| >= 90 deg' if finite else 'non-finite state'}) at t = {t:.6g} s"


def _row(i: int, end: tuple[str, str] | None, last: int, tail: np.ndarray, rows: int, peak: float,
         h: float, ref: float) -> dict[str, Any]:
    assert end is not None
    status, message = end
    if status == "error":
        from .outcome import failed
        return failed(message)
    ks = np.arange(max(0, last - rows + 1), last + 1)
    return outcome(0.0 + ks * h, tail[ks % rows, i], peak, status, message, ref)
