"""Batch engine: many closed-loop runs of one controller stepped together on numpy arrays.

Nothing here restates the model.  The plant is :func:`mwip_fmi.dynamics.rk4_step`, the
controller is the core's own ``output``/``advance``, the disturbances are the runs' own
:class:`~mwip_fmi.disturbances.Disturbances` (the same seeded streams, drawn in blocks), and the
fall test is :func:`mwip_fmi.plant.upright`; they are simply fed arrays with one element per
run instead of floats.  The loop mirrors :func:`mwip_fmi.reference.simulate` (Gauss-Seidel
sample and hold, RK4 with ``substeps``), so every run equals its reference run (tests: 1e-12;
measured 0.0 on x86-64).  Runs that fall or fail leave the arrays at once.

Numpy rather than numba, by measurement (``benchmarks/numba_vs_numpy.py``): a numba single-run
loop is 2-3x faster per run-step, but only as a hand copy of the equations; numpy with ~1000
runs together meets the per-core target while running the core's own source, with no extra
dependency.
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from .controllers.base import Controller, Measured
from .disturbances import Disturbances, in_window, sample_index
from .dynamics import rk4_step
from .outcome import WINDOW, outcome
from .params import DisturbanceParams, InitialState, PlantParams
from .plant import StepError, check_input, upright
from .scenarios import H, REF, T_STOP

NOISE_BLOCK = 256
"""Noise samples drawn per run at a time (memory: 3 x 8 B x block x runs)."""
_PLANT = ("m11", "m12", "m22", "G_b", "Mt", "D_w", "D_b", "alpha")  # what dynamics reads


def _column(values: Sequence[Any]) -> Any:
    """One value per run: a float when all runs share it (cheaper arithmetic), else an array."""
    first = values[0]
    return float(first) if all(v == first for v in values) else np.array(values, dtype=np.float64)


class _Runs:
    """Per-run arrays of the runs still going, and how to drop the ones that stopped."""

    def __init__(self, **cols: Any) -> None:
        self.cols = cols

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["cols"][name]
        except KeyError:
            raise AttributeError(name) from None

    def keep(self, mask: np.ndarray) -> None:
        self.cols = {k: v[..., mask] if isinstance(v, np.ndarray) else v for k, v in self.cols.items()}


def simulate_batch(controller: Controller, plants: Sequence[PlantParams], dists: Sequence[DisturbanceParams],
                   h: float = H, t_stop: float = T_STOP, dth_w_ref: float = REF,
                   init: InitialState = InitialState(), substeps: int = 1) -> list[dict[str, Any]]:
    """Run ``len(plants)`` closed loops of ``controller`` together; one :func:`outcome` row per run.

    ``dists`` must share ``noise_period`` (group runs by it).  The controller must keep no
    per-run memory that depends on the measurement (SMC1, SMC2, LQR keep none).
    """
    n = len(plants)
    if n == 0:
        return []
    if len(dists) != n:
        raise ValueError(f"{n} plants but {len(dists)} disturbance sets")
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
    P = SimpleNamespace(**{k: _column([getattr(p, k) for p in real]) for k in _PLANT})
    n_steps = int(round(t_stop / h))
    rows = int(math.ceil(WINDOW / h)) + 2  # ring buffer of dth_w rows: enough for the outcome window
    tail = np.empty((rows, n))
    peak = np.zeros(n)
    last_row = np.zeros(n, dtype=np.int64)
    ends: list[tuple[str, str] | None] = [None] * n
    q0 = init.vector()
    R = _Runs(idx=np.arange(n), q0=np.full(n, q0[0]), q1=np.full(n, q0[1]), q2=np.full(n, q0[2]),
              q3=np.full(n, q0[3]),
              noise_on=np.array([d.noise_on for d in dists]),
              tau1_on=np.array([d.tau1_on for d in dists]), t_on=np.array([d.tau1_t_on for d in dists]),
              t_off=np.array([d.tau1_t_off for d in dists]),
              amp=np.array([d.tau1_amplitude for d in draws]),
              noise=np.zeros((3, 0, n)), **{f"P_{k}": getattr(P, k) for k in _PLANT})
    if not np.all(upright((R.q0, R.q1, R.q2, R.q3))):
        raise ValueError("the initial state has already fallen")
    j_lo = 0  # noise sample index of R.noise[:, 0]
    j_max = sample_index(t_stop + h, 0.0, period)
    tp = 0.0  # the plant's own clock, accumulated like Plant.t
    dt = h / substeps

    def finish(mask: np.ndarray, status: str, message: Any, row: int) -> None:
        for pos in np.flatnonzero(mask):
            i = int(R.idx[pos])
            ends[i] = (status, message(pos) if callable(message) else message)
            last_row[i] = row
        keep = ~mask
        R.keep(keep)
        for k in _PLANT:
            setattr(P, k, R.cols[f"P_{k}"])

    def record(row: int, q1: np.ndarray, q2: np.ndarray) -> None:
        if len(R.idx) == n:  # nobody has left yet: plain slices, no gather/scatter
            tail[row % rows] = q2
            np.maximum(peak, np.abs(q1), out=peak)
        else:
            tail[row % rows, R.idx] = q2
            peak[R.idx] = np.maximum(peak[R.idx], np.abs(q1))

    with np.errstate(all="ignore"):  # fallen runs go through inf/nan before they leave
        for k in range(n_steps + 1):
            if not len(R.idx):
                break
            t = 0.0 + k * h
            j = sample_index(tp, 0.0, period)
            if j - j_lo >= R.noise.shape[1]:
                R.cols["noise"], j_lo = _noise_block(draws, R.idx, R.noise_on, j, min(j + NOISE_BLOCK - 1, j_max)), j
            nz = R.noise[:, j - j_lo]
            y = Measured(R.q0, R.q1 + nz[0], R.q2 + nz[1], R.q3 + nz[2])
            tau, _ = controller.output(t, y, dth_w_ref)
            record(k, R.q1, R.q2)
            if k == n_steps:
                finish(np.ones(len(R.idx), bool), "completed", "", k)
                break
            tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), R.idx.shape)
            bad = ~np.isfinite(tau)
            if bad.any():
                finish(bad, "error", lambda pos: _input_error(float(tau[pos])), k)
                tau = tau[~bad]
            if not len(R.idx):
                break
            tau1 = np.where(R.tau1_on & in_window(tp, R.t_on, R.t_off), R.amp, 0.0) + 0.0
            q = (R.q0, R.q1, R.q2, R.q3)
            for i in range(substeps):
                q = rk4_step(P, q, dt, tau, tau1)
                R.cols.update(q0=q[0], q1=q[1], q2=q[2], q3=q[3])
                fell = ~upright(q)
                if fell.any():
                    t_sub = tp + (i + 1) * dt
                    record(k + 1, np.where(fell, q[1], 0.0), q[2])  # the fall row of the reference
                    why = lambda pos: _fall_message(R, pos, t_sub)  # noqa: E731
                    keep = ~fell
                    tau, tau1 = tau[keep], tau1[keep]
                    finish(fell, "fallen", why, k + 1)
                    q = (R.q0, R.q1, R.q2, R.q3)
                    if not len(R.idx):
                        break
            controller.advance(h, dth_w_ref)
            tp += h
    return [_row(i, ends[i], int(last_row[i]), tail, rows, float(peak[i]), h, dth_w_ref) for i in range(n)]


def _noise_block(draws: list[Disturbances], idx: np.ndarray, on: np.ndarray, j: int, j_hi: int) -> np.ndarray:
    """Noise of sample indices j..j_hi for the runs still going: shape (3, samples, runs)."""
    m = j_hi - j + 1
    zero = np.zeros((m, 3))
    per_run = [draws[i].noise_samples(j_hi)[-m:] if on[pos] else zero for pos, i in enumerate(idx)]
    return np.ascontiguousarray(np.stack(per_run).transpose(2, 1, 0))  # one copy, not a strided write per run


def _input_error(v: float) -> str:
    try:
        check_input("tau", v)
    except StepError as e:
        return str(e)
    return ""


def _fall_message(R: _Runs, pos: int, t: float) -> str:
    finite = all(math.isfinite(float(R.cols[f"q{c}"][pos])) for c in range(4))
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
