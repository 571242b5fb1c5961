"""LQR baseline designed on the linearised nominal flat-ground model (Section V)."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..care import care
from ..dynamics import compact
from ..equilibria import holding_torque, x_hat_star
from ..params import NOMINAL, LQRParams, PlantParams
from ..signals import Signal
from .base import Controller, ControlOutput, Measured
from .registry import ControllerRecord, GainSet


def reduced_derivative(p: PlantParams, x: Sequence[Any], tau: Any) -> list[Any]:
    """dx/dt of the reduced state x = (x1, x2, x3), eq. (10) (floats, or traced values)."""
    cm = compact(p, x[0], x[1], x[2])
    return [x[2], (cm.M2 * tau - cm.b) / cm.Mbar, (-cm.M1 * tau - cm.a) / cm.Mbar]


def linear_model(p: PlantParams, x_eq: Sequence[Any], tau_eq: Any, eps: float = 1e-6
                 ) -> tuple[list[Any], list[Any]]:
    """A (row-major, 9 values) and B (3) of dx/dt about (x_eq, tau_eq) by central differences
    (error O(eps^2)), in scalar operations: the LQR's design runs it on floats and the standalone
    generator traces it into C (the same operations)."""
    cols = []
    for j in range(3):
        xp, xm = list(x_eq), list(x_eq)
        xp[j], xm[j] = x_eq[j] + eps, x_eq[j] - eps
        fp, fm = reduced_derivative(p, xp, tau_eq), reduced_derivative(p, xm, tau_eq)
        cols.append([(fp[i] - fm[i]) / (2 * eps) for i in range(3)])
    fp, fm = reduced_derivative(p, x_eq, tau_eq + eps), reduced_derivative(p, x_eq, tau_eq - eps)
    return [cols[j][i] for i in range(3) for j in range(3)], [(fp[i] - fm[i]) / (2 * eps) for i in range(3)]


def linearize(p: PlantParams, x_eq: np.ndarray, tau_eq: float, eps: float = 1e-6
              ) -> tuple[np.ndarray, np.ndarray]:
    """A, B of dx/dt about (x_eq, tau_eq) as arrays (`linear_model`)."""
    A, B = linear_model(p, [float(v) for v in x_eq], float(tau_eq), eps)
    return np.array(A).reshape(3, 3), np.array(B).reshape(3, 1)


def design_problem(nominal: PlantParams, w: LQRParams, dth_w_ref: Any) -> tuple[Any, ...]:
    """What the LQR's Riccati equation is solved for at the reference: x^* (6), tau^*, A, B of the
    nominal linearisation about them, Q's diagonal and R, as a flat tuple
    (x1*, x2*, x3*, tau*, A (9), B (3), q (3), r).  Straight-line (traceable): the standalone LQR
    computes it in C from the same operations, then solves the equation with ``mw_care.c``."""
    x_eq = x_hat_star(nominal, dth_w_ref)
    tau_eq = holding_torque(nominal, dth_w_ref)
    A, B = linear_model(nominal, x_eq, tau_eq)
    return (*x_eq, tau_eq, *A, *B, w.q_th_b, w.q_dth_w, w.q_dth_b, w.r_tau)


PLAN = ("K1", "K2", "K3", "x1_eq", "x2_eq", "x3_eq", "tau_eq")
"""The LQR's design at one reference, what its law reads ([`LQR.law`][mwip_fmi.core.controllers.lqr.LQR.law])."""


def solve_plan(problem: Sequence[float]) -> tuple[float, ...]:
    """`PLAN` from `design_problem`'s values: K by `care`
    (raises `CareError` without a stabilising solution)."""
    x_eq, tau_eq = problem[0:3], problem[3]
    A, B, q, r = problem[4:13], problem[13:16], problem[16:19], problem[19]
    K, _ = care(A, B, q, r)
    return (*K, *x_eq, tau_eq)


def solve_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, refine: int = 2) -> np.ndarray:
    """Stabilising solution P of A'P + PA - PBR^-1B'P + Q = 0, with numpy only.

    The FMUs need no scipy for it: P = U2 U1^-1 from the stable invariant subspace
    [U1; U2] of the Hamiltonian H = [[A, -BR^-1B'], [-Q, -A']] (Laub's method, with
    numpy's eigenvectors instead of a Schur basis), then ``refine`` Newton-Kleinman steps
    (a Lyapunov solve each, by Kronecker products: n = 3 here) that restore full accuracy
    where the eigenvectors are ill-conditioned.  Agrees with scipy's
    solve_continuous_are to 1e-12 relative on this model (tests/test_runtime.py).
    """
    n = A.shape[0]
    g = B @ np.linalg.solve(R, B.T)
    H = np.block([[A, -g], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    stable = V[:, w.real < 0]
    if stable.shape[1] != n:
        raise ValueError("the Riccati equation has no stabilising solution (Hamiltonian eigenvalues on the "
                         "imaginary axis: (A, B) not stabilisable or (Q, A) not detectable)")
    P = np.real(np.linalg.solve(stable[:n].T, stable[n:].T).T)
    P = (P + P.T) / 2
    eye = np.eye(n)
    for _ in range(refine):
        K = np.linalg.solve(R, B.T @ P)
        Ak = A - B @ K
        # Ak' X + X Ak = -(Q + K'RK), vectorised column-major: (I (x) Ak' + Ak' (x) I) vec X
        lhs = np.kron(eye, Ak.T) + np.kron(Ak.T, eye)
        rhs = -(Q + K.T @ R @ K)
        X = np.linalg.solve(lhs, rhs.reshape(-1, order="F")).reshape(n, n, order="F")
        P = (X + X.T) / 2
    return P


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous LQR gain K (u = -K x) and the Riccati solution P (python-control's naming)."""
    P = solve_care(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P), P


class LQR(Controller):
    """`tau = tau^* - K (x - x^*)`, K from the nominal linearisation about `x^*` (6).

    The design is redone whenever the reference changes; the diagnostic is the
    velocity error dth_w - dth_w*.
    """

    def __init__(self, weights: LQRParams = LQRParams(), nominal: PlantParams = NOMINAL) -> None:
        super().__init__(nominal)
        self.weights = weights
        self._design_ref: float | None = None

    def design(self, dth_w_ref: float) -> None:
        """Linearise the nominal model at x^*(dth_w_ref) and solve the Riccati equation
        (`design_problem`, `solve_plan`: plain float operations, as the standalone
        LQR's C, so that both design the same bits)."""
        problem = design_problem(self.nominal, self.weights, dth_w_ref)
        self.plan = solve_plan(problem)
        self.x_eq = np.array(self.plan[3:6])
        self.tau_eq = self.plan[6]
        self.A, self.B = np.array(problem[4:13]).reshape(3, 3), np.array(problem[13:16]).reshape(3, 1)
        self.K = np.array(self.plan[0:3]).reshape(1, 3)
        self._design_ref = dth_w_ref

    def start(self, dth_w_ref: float) -> None:
        """Design at initialization, so that a reference without equilibrium fails there."""
        self.design(dth_w_ref)

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        if dth_w_ref != self._design_ref:
            self.design(dth_w_ref)
        return self.law(y, dth_w_ref, self.plan)

    @staticmethod
    def law(y: Measured, dth_w_ref: Any, plan: Sequence[Any]) -> ControlOutput:
        """tau = tau^* - K (x - x^*) with the design ``plan`` (`PLAN`)."""
        k1, k2, k3, x1, x2, x3, tau_eq = plan
        tau = tau_eq - (k1 * (y.th_b - x1) + k2 * (y.dth_w - x2) + k3 * (y.dth_b - x3))
        return ControlOutput(tau, y.dth_w - dth_w_ref)

    # what the standalone generator traces (generate.py): the problem, then the law over the plan
    problem = staticmethod(design_problem)
    plan_names = PLAN


def design_parameters(dth_w_ref: float = 7.0) -> dict[str, float]:
    """K1..K3, x_eq and tau_eq of the default design: the parameters of MWIP.Controllers.LQR,
    whose Modelica block takes the gain (solving the Riccati equation is out of its scope)."""
    c = LQR()
    c.design(dth_w_ref)
    k, x = c.K.ravel(), c.x_eq
    return {"K1": float(k[0]), "K2": float(k[1]), "K3": float(k[2]), "x1_eq": float(x[0]),
            "x2_eq": float(x[1]), "x3_eq": float(x[2]), "tau_eq": float(c.tau_eq)}


RECORD = ControllerRecord(
    "lqr", LQR, LQRParams, "MwipLQR",
    "LQR baseline on the linearised nominal MWIP (Huang et al. 2010, Section V)",
    Signal("e", "rad/s", "velocity error dth_w - dth_w_ref"),
    gain_sets=(GainSet("lqr_default", "LQR weights (the paper gives none; our documented defaults)",
                       LQRParams().as_dict()),),
    baseline=True, modelica="MWIP.Controllers.LQR", modelica_parameters=design_parameters, rank=3)
