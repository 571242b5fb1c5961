"""A small dense continuous algebraic Riccati solver in plain float arithmetic.

The LQR's design (:mod:`mwip_fmi.core.controllers.lqr`) solves A'P + PA - P B r^-1 B'P + Q = 0
with it for n = 3 states and one input.  It is written in IEEE double operations only (+, -, *,
/ and sqrt, which are correctly rounded everywhere), in a fixed order, so that its C twin
``mwip_fmi/fmu/standalone/c/mw_care.c`` (written after it, line for line) gives the same bits: the
standalone LQR then designs at run time exactly as the Python FMU does (as ``mwip_rng.c`` draws
numpy's numbers).  Agreement with scipy's ``solve_continuous_are`` is tested to 1e-9 relative
(tests/test_care.py).

Method: the matrix sign function of the Hamiltonian H = [[A, -G], [-Q, -A']] (G = B B'/r), by
the scaled Newton iteration Z <- (c Z + (c Z)^-1)/2 (Frobenius-norm scaling until the change is
small), gives the stable invariant subspace: [W12; W22 + I] P = -[W11 + I; W21] with W = sign(H)
(Roberts' method; least squares by the normal equations).  Three Newton-Kleinman steps (a
Lyapunov equation each, as a 9 x 9 linear system) then restore full accuracy; the closed loop
A - B K is checked stable (Routh-Hurwitz) before each.  No pivoting choice, no iteration count,
no branch depends on anything but the values, so the twin takes the same path.
"""
from __future__ import annotations

import math
from typing import Sequence

N = 3
"""States of the reduced model: the solver's size."""
SIGN_ITERATIONS = 100
SIGN_TOL = 1e-10
SCALE_UNTIL = 1e-2
NEWTON_STEPS = 3
NO_SOLUTION = ("the Riccati equation has no stabilising solution (Hamiltonian eigenvalues on the imaginary "
               "axis: (A, B) not stabilisable or (Q, A) not detectable)")
"""The message of a design that fails, the same in every FMU family (mw_care.c prints it)."""


class CareError(ValueError):
    """No stabilising solution (the message is :data:`NO_SOLUTION`)."""


def solve(M: list[float], n: int, R: list[float], m: int) -> list[float] | None:
    """X with M X = R (M n x n, R n x m, row-major lists): Gauss-Jordan with partial pivoting
    (the first largest |pivot|); None when a pivot is 0."""
    a = [0.0] * (n * (n + m))
    w = n + m
    for i in range(n):
        for j in range(n):
            a[i * w + j] = M[i * n + j]
        for j in range(m):
            a[i * w + n + j] = R[i * m + j]
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(a[r * w + c]) > abs(a[p * w + c]):
                p = r
        piv = a[p * w + c]
        if not piv != 0.0:  # 0 or NaN
            return None
        if p != c:
            for j in range(w):
                a[p * w + j], a[c * w + j] = a[c * w + j], a[p * w + j]
        for j in range(w):
            a[c * w + j] = a[c * w + j] / piv
        for r in range(n):
            if r != c:
                f = a[r * w + c]
                for j in range(w):
                    a[r * w + j] = a[r * w + j] - f * a[c * w + j]
    return [a[i * w + n + j] for i in range(n) for j in range(m)]


def _norm(x: Sequence[float]) -> float:
    s = 0.0
    for v in x:
        s = s + v * v
    return math.sqrt(s)


def _stable(Ak: list[float]) -> bool:
    """Routh-Hurwitz for 3 x 3: s^3 + a2 s^2 + a1 s + a0 with every root in the open left half plane."""
    a2 = -((Ak[0] + Ak[4]) + Ak[8])
    a1 = ((Ak[0] * Ak[4] - Ak[1] * Ak[3]) + (Ak[0] * Ak[8] - Ak[2] * Ak[6])) + (Ak[4] * Ak[8] - Ak[5] * Ak[7])
    det = (Ak[0] * (Ak[4] * Ak[8] - Ak[5] * Ak[7]) - Ak[1] * (Ak[3] * Ak[8] - Ak[5] * Ak[6])) \
        + Ak[2] * (Ak[3] * Ak[7] - Ak[4] * Ak[6])
    a0 = -det
    return a2 > 0.0 and a0 > 0.0 and a2 * a1 > a0


def _gain(B: Sequence[float], r: float, P: list[float]) -> list[float]:
    """K = r^-1 B' P (1 x 3)."""
    K = [0.0] * N
    for j in range(N):
        s = 0.0
        for i in range(N):
            s = s + B[i] * P[i * N + j]
        K[j] = s / r
    return K


def _closed_loop(A: Sequence[float], B: Sequence[float], K: list[float]) -> list[float]:
    return [A[i * N + j] - B[i] * K[j] for i in range(N) for j in range(N)]


def _lyapunov(Ak: list[float], Qk: list[float]) -> list[float] | None:
    """X with Ak' X + X Ak = -Qk, symmetrised: (I (x) Ak' + Ak' (x) I) vec X = -vec Qk, column-major."""
    nn = N * N
    L = [0.0] * (nn * nn)
    rhs = [0.0] * nn
    for j in range(N):
        for i in range(N):
            row = j * N + i
            for k in range(N):
                L[row * nn + j * N + k] = L[row * nn + j * N + k] + Ak[k * N + i]
            for k in range(N):
                L[row * nn + k * N + i] = L[row * nn + k * N + i] + Ak[k * N + j]
            rhs[row] = -Qk[i * N + j]
    x = solve(L, nn, rhs, 1)
    if x is None:
        return None
    return [0.5 * (x[j * N + i] + x[i * N + j]) for i in range(N) for j in range(N)]


def care(A: Sequence[float], B: Sequence[float], q: Sequence[float], r: float) -> tuple[list[float], list[float]]:
    """K (u = -K x) and P of the LQR for dx/dt = A x + B u, Q = diag(q), R = r (A row-major 3 x 3,
    B of 3).  Raises :class:`CareError` when there is no stabilising solution."""
    n2 = 2 * N
    H = [0.0] * (n2 * n2)
    for i in range(N):
        for j in range(N):
            H[i * n2 + j] = A[i * N + j]
            H[i * n2 + N + j] = -(B[i] * B[j] / r)
            H[(N + i) * n2 + j] = -q[i] if i == j else 0.0
            H[(N + i) * n2 + N + j] = -A[j * N + i]
    eye = [1.0 if i == j else 0.0 for i in range(n2) for j in range(n2)]
    Z, scale, converged = H, True, False
    for _ in range(SIGN_ITERATIONS):
        Zi = solve(Z, n2, eye, n2)
        if Zi is None:
            raise CareError(NO_SOLUTION)
        c = math.sqrt(_norm(Zi) / _norm(Z)) if scale else 1.0
        if not (c > 0.0 and math.isfinite(c)):  # an overflowing norm
            raise CareError(NO_SOLUTION)
        Zn = [0.5 * (c * Z[k] + Zi[k] / c) for k in range(n2 * n2)]
        change = _norm([Zn[k] - Z[k] for k in range(n2 * n2)])
        size = _norm(Zn)
        Z = Zn
        if not math.isfinite(size):
            raise CareError(NO_SOLUTION)
        if change <= SIGN_TOL * size:
            converged = True
            break
        scale = change > SCALE_UNTIL * size
    if not converged:
        raise CareError(NO_SOLUTION)
    # normal equations of [W12; W22 + I] P = -[W11 + I; W21]
    Nm = [Z[i * n2 + N + j] + (1.0 if i >= N and i - N == j else 0.0) for i in range(n2) for j in range(N)]
    Mm = [Z[i * n2 + j] + (1.0 if i == j else 0.0) for i in range(n2) for j in range(N)]
    NtN, NtM = [0.0] * (N * N), [0.0] * (N * N)
    for i in range(N):
        for j in range(N):
            s, t = 0.0, 0.0
            for k in range(n2):
                s = s + Nm[k * N + i] * Nm[k * N + j]
                t = t + Nm[k * N + i] * Mm[k * N + j]
            NtN[i * N + j], NtM[i * N + j] = s, -t
    P = solve(NtN, N, NtM, N)
    if P is None:
        raise CareError(NO_SOLUTION)
    P = [0.5 * (P[i * N + j] + P[j * N + i]) for i in range(N) for j in range(N)]
    for _ in range(NEWTON_STEPS):
        K = _gain(B, r, P)
        Ak = _closed_loop(A, B, K)
        if not _stable(Ak):
            raise CareError(NO_SOLUTION)
        Qk = [(q[i] if i == j else 0.0) + K[i] * r * K[j] for i in range(N) for j in range(N)]
        X = _lyapunov(Ak, Qk)
        if X is None:
            raise CareError(NO_SOLUTION)
        P = X
    K = _gain(B, r, P)
    if not (all(math.isfinite(v) for v in P) and _stable(_closed_loop(A, B, K))):
        raise CareError(NO_SOLUTION)
    return K, P
