"""LQR baseline designed on the linearised nominal flat-ground model (Section V)."""
from __future__ import annotations

import numpy as np

from ..dynamics import compact
from ..equilibria import holding_torque, x_hat_star
from ..params import NOMINAL, LQRParams, PlantParams
from ..signals import Signal
from .base import Controller, ControlOutput, Measured
from .registry import ControllerRecord, GainSet


def reduced_derivative(p: PlantParams, x: np.ndarray, tau: float) -> np.ndarray:
    """dx/dt of the reduced state x = (x1, x2, x3), eq. (10)."""
    cm = compact(p, float(x[0]), float(x[1]), float(x[2]))
    return np.array([x[2], (cm.M2 * tau - cm.b) / cm.Mbar, (-cm.M1 * tau - cm.a) / cm.Mbar])


def linearize(p: PlantParams, x_eq: np.ndarray, tau_eq: float, eps: float = 1e-6
              ) -> tuple[np.ndarray, np.ndarray]:
    """A, B of dx/dt about (x_eq, tau_eq), by central differences (error O(eps^2))."""
    A = np.empty((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        A[:, j] = (reduced_derivative(p, x_eq + d, tau_eq) - reduced_derivative(p, x_eq - d, tau_eq)) / (2 * eps)
    B = (reduced_derivative(p, x_eq, tau_eq + eps) - reduced_derivative(p, x_eq, tau_eq - eps)) / (2 * eps)
    return A, B.reshape(3, 1)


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
        """Linearise the nominal model at x^*(dth_w_ref) and solve the Riccati equation."""
        w = self.weights
        self.x_eq = np.array(x_hat_star(self.nominal, dth_w_ref))
        self.tau_eq = holding_torque(self.nominal, dth_w_ref)
        self.A, self.B = linearize(self.nominal, self.x_eq, self.tau_eq)
        Q = np.diag([w.q_th_b, w.q_dth_w, w.q_dth_b])
        self.K, _ = lqr(self.A, self.B, Q, np.array([[w.r_tau]]))
        self._k = tuple(float(v) for v in self.K.ravel())
        self._xe = tuple(float(v) for v in self.x_eq)
        self._design_ref = dth_w_ref

    def start(self, dth_w_ref: float) -> None:
        """Design at initialization, so that a reference without equilibrium fails there."""
        self.design(dth_w_ref)

    def output(self, t: float, y: Measured, dth_w_ref: float) -> ControlOutput:
        if dth_w_ref != self._design_ref:
            self.design(dth_w_ref)
        k, xe = self._k, self._xe
        tau = self.tau_eq - (k[0] * (y.th_b - xe[0]) + k[1] * (y.dth_w - xe[1]) + k[2] * (y.dth_b - xe[2]))
        return ControlOutput(tau, y.dth_w - dth_w_ref)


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
