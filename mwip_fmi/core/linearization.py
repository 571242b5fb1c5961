"""Exact linearization of the plant: A = d(dq/dt)/dq and B = d(dq/dt)/d(tau, tau1) at an operating
point, by forward-mode differentiation of the traced right-hand side
(:func:`mwip_fmi.core.dynamics.derivative` recorded by :func:`mwip_fmi.core.trace.trace_derivative`,
differentiated by :meth:`mwip_fmi.core.trace.Tape.jvp`): the chain rule on each operation the core
performs, no finite differences and no second copy of the equations.

The LQR design (:func:`mwip_fmi.core.controllers.lqr.linearize`) differentiates the reduced
state x = (th_b, dth_w, dth_b) by central differences; :func:`reduced` gives the same matrices
from these (to its O(eps^2) and rounding error, about 1e-10 relative).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import signals as sig
from .dynamics import derivative
from .params import PlantParams
from .trace import Tape, trace_derivative

PLANT_NAMES = ("m11", "m12", "m22", "G_b", "Mt", "D_w", "D_b", "alpha")
"""The plant parameters the right-hand side reads (derived from the raw ones)."""
STATES = sig.STATE_NAMES
INPUTS = ("tau", "tau1")


@dataclass(frozen=True)
class Linearization:
    """dq/dt ~ f0 + A (q - q0) + B (u - u0) about (q0, u0), u = (tau, tau1)."""

    q0: tuple[float, ...]
    u0: tuple[float, ...]
    f0: np.ndarray
    A: np.ndarray  # (4, 4)
    B: np.ndarray  # (4, 2): columns tau, tau1


@lru_cache(maxsize=1)
def _tape() -> tuple[Tape, tuple[str, ...]]:
    tape = Tape("cd")
    return tape, tuple(trace_derivative(derivative, PLANT_NAMES, tape))


def linearize(p: PlantParams, q: tuple[float, ...], tau: float, tau1: float = 0.0) -> Linearization:
    """A and B of the plant ``p`` at the state ``q`` = (th_w, th_b, dth_w, dth_b) and inputs (eq. (1)).

    Parameters
    ----------
    p : PlantParams
        The plant (masses, inertias, friction, slope).
    q : tuple of float
        The operating state (th_w, th_b, dth_w, dth_b) in rad and rad/s.
    tau : float
        The wheel torque in N.m.
    tau1 : float, optional
        The external disturbance torque in N.m.

    Returns
    -------
    Linearization
        ``f0`` = dq/dt at the point, ``A`` (4x4) and ``B`` (4x2, columns tau and tau1), exact to
        rounding (forward mode through the traced core).

    Examples
    --------
    >>> from mwip_fmi.core.linearization import linearize
    >>> from mwip_fmi.core.params import NOMINAL
    >>> lin = linearize(NOMINAL, (0.0, 0.0, 0.0, 0.0), tau=0.0)
    >>> lin.A.shape, lin.B.shape, float(abs(lin.f0).max())
    ((4, 4), (4, 2), 0.0)
    >>> bool(lin.A[3, 1] > 0)  # upright is unstable: the body falls away from th_b = 0
    True
    """
    tape, out = _tape()
    values = {f"p_{k}": float(getattr(p, k)) for k in PLANT_NAMES}
    values.update({f"q{i}": float(v) for i, v in enumerate(q)})
    values.update(tau=float(tau), tau1=float(tau1))
    seeds = {name: np.eye(6)[i] for i, name in enumerate(("q0", "q1", "q2", "q3", "tau", "tau1"))}
    f0, J = tape.jvp(values, seeds, out)
    return Linearization(tuple(map(float, q)), (float(tau), float(tau1)), np.array(f0), J[:, :4], J[:, 4:])


def reduced(lin: Linearization) -> tuple[np.ndarray, np.ndarray]:
    """A (3x3) and B (3x1, tau) of the reduced state x = (th_b, dth_w, dth_b), eq. (10): th_w
    enters no right-hand side (checked), so its row and column drop out."""
    if np.any(lin.A[:, 0]):
        raise ValueError("the right-hand side depends on th_w: the reduced linearization does not apply")
    return lin.A[1:, 1:].copy(), lin.B[1:, :1].copy()
