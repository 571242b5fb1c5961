"""Exact linearization from the trace (forward mode over the recorded right-hand side).

* over a grid of states and torques, A and B equal the complex-step derivatives of
  core.dynamics.derivative (exact to rounding: no subtractive cancellation);
* at the equilibrium the LQR is designed at, the reduced A, B equal the core's linearization
  (lqr.linearize, central differences) to its own error, and the LQR gain designed from them
  equals the built-in design;
* every operation's tangent rule equals its complex-step derivative.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mwip_fmi.core.controllers.lqr import LQR, linearize as fd_linearize, lqr
from mwip_fmi.core.dynamics import derivative
from mwip_fmi.core.equilibria import holding_torque, x_hat_star
from mwip_fmi.core.linearization import linearize, reduced
from mwip_fmi.core.params import NOMINAL, PlantParams
from mwip_fmi.core.trace import EVAL, OPS, TANGENTS, Tape

H = 1e-30  # complex step


def _complex_step(p: PlantParams, q, tau: float, tau1: float) -> tuple[np.ndarray, np.ndarray]:
    A, B = np.empty((4, 4)), np.empty((4, 2))
    for j in range(6):
        x = [complex(v) for v in (*q, tau, tau1)]
        x[j] += 1j * H
        f = derivative(p, tuple(x[:4]), x[4], x[5])
        col = np.array([complex(v).imag / H for v in f])
        (A if j < 4 else B)[:, j if j < 4 else j - 4] = col
    return A, B


@pytest.mark.parametrize("p", [NOMINAL, PlantParams(alpha=0.05, D_w=0.3, D_b=0.2)], ids=["nominal", "slope"])
def test_forward_mode_equals_complex_step_over_a_grid_of_states(p):
    worst = 0.0
    for th_b, dth_w, dth_b, tau in itertools.product((-1.2, -0.1, 0.0, 0.4, 1.4), (-9.0, 0.0, 7.0),
                                                     (-3.0, 0.0, 2.5), (-40.0, 0.0, 25.0)):
        q = (0.7, th_b, dth_w, dth_b)
        lin = linearize(p, q, tau, 1.5)
        A, B = _complex_step(p, q, tau, 1.5)
        assert np.allclose(lin.f0, derivative(p, q, tau, 1.5), rtol=0, atol=0)  # the same value, bit for bit
        scale = max(np.abs(A).max(), np.abs(B).max())
        err = max(np.abs(lin.A - A).max(), np.abs(lin.B - B).max()) / scale
        worst = max(worst, err)
    assert worst <= 1e-14, worst


def test_at_the_lqr_equilibrium_a_b_equal_the_cores_linearization_and_the_lqr_gain():
    """The reduced A, B at x*(7 rad/s) equal lqr.linearize's central differences to their error
    (measured about 3e-11 for A and 1e-9 for B relative, the FD's rounding at eps = 1e-6 on tau of
    order 100 N m), and K designed from them equals the built-in LQR's."""
    x = np.array(x_hat_star(NOMINAL, 7.0))
    tau = holding_torque(NOMINAL, 7.0)
    lin = linearize(NOMINAL, (0.0, *x), tau)
    A, B = reduced(lin)
    A_fd, B_fd = fd_linearize(NOMINAL, x, tau)
    assert np.linalg.norm(A - A_fd) / np.linalg.norm(A) <= 1e-9
    assert np.linalg.norm(B - B_fd) / np.linalg.norm(B) <= 2e-9
    assert np.abs(lin.f0[1:]).max() <= 1e-12 * np.abs(lin.A).max()  # an equilibrium: dq/dt = (7, 0, 0, 0)
    c = LQR()
    c.design(7.0)
    w = c.weights
    K, _ = lqr(A, B, np.diag([w.q_th_b, w.q_dth_w, w.q_dth_b]), np.array([[w.r_tau]]))
    assert np.allclose(K, c.K, rtol=1e-7, atol=0), (K, c.K)


@pytest.mark.parametrize("key", sorted(OPS))
def test_each_operations_tangent_equals_its_complex_step_or_is_zero(key):
    """The chain rule of each operation the tracer records, at a point inside its domain."""
    import cmath

    unary = {"neg", "abs", "not", "sin", "cos", "tan", "exp", "sqrt", "tanh", "atan", "asin", "isfinite"}
    arity = 3 if key == "clip" else 1 if key in unary else 2
    point = {1: (0.3,), 2: (0.3, 0.7), 3: (0.5, 0.1, 0.9)}[arity]
    cfun = {"sin": cmath.sin, "cos": cmath.cos, "tan": cmath.tan, "exp": cmath.exp, "sqrt": cmath.sqrt,
            "tanh": cmath.tanh, "atan": cmath.atan, "asin": cmath.asin}
    for j in range(arity):
        seeds = [(x, np.array([1.0 if i == j else 0.0])) for i, x in enumerate(point)]
        r = EVAL[key](*point)
        d = float(TANGENTS[key](r, *seeds)[0])
        if key in ("lt", "le", "gt", "ge", "not", "isfinite"):
            assert d == 0.0
            continue
        if key in cfun:
            expect = cfun[key](point[0] + 1j * H).imag / H
        elif key == "atan2":
            y, x = point
            expect = (x if j == 0 else -y) / (x * x + y * y)
        elif key in ("and", "or", "clip", "max", "min", "abs", "neg", "add", "sub", "mul", "div", "pow"):
            h = 1e-7
            hi = list(point)
            lo = list(point)
            hi[j] += h
            lo[j] -= h
            expect = (EVAL[key](*hi) - EVAL[key](*lo)) / (2 * h)
        else:
            raise AssertionError(f"no check for {key}")
        assert math.isclose(d, expect, rel_tol=1e-7, abs_tol=1e-9), (key, j, d, expect)


def test_an_input_without_a_value_is_named():
    tape = Tape("c")
    (x,) = tape.inputs("x")
    y = x * 2.0 + 1.0
    with pytest.raises(KeyError, match="'x'"):
        tape.jvp({}, {"x": [1.0]}, [y.name])
    values, J = tape.jvp({"x": 3.0}, {"x": [1.0, 0.5]}, [y.name])
    assert values == [7.0] and J.tolist() == [[2.0, 1.0]]


def _printed(text: str, name: str) -> np.ndarray:
    """The matrix ``name`` as `mwip-fmi linearize` prints it."""
    block = text.split(f"\n{name} ", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    return np.array([[float(x) for x in line.split("[")[0].split()[1:]] for line in block])


def test_the_linearize_command_prints_a_b_c_d_with_units_at_the_equilibrium(capsys):
    from mwip_fmi.cli import main
    from mwip_fmi.core.equilibria import x_star
    from mwip_fmi.linearize import output_matrices

    assert main(["linearize", "--at", "dth_w=7"]) == 0
    out = capsys.readouterr().out
    p = PlantParams()
    x = x_star(p, 7.0)
    lin = linearize(p, (0.0, *x), holding_torque(p, 7.0))
    assert np.allclose(_printed(out, "A"), lin.A, rtol=1e-5, atol=0)
    assert np.allclose(_printed(out, "B"), lin.B, rtol=1e-5, atol=0)
    C, D = output_matrices()
    assert np.array_equal(C, np.eye(4)) and not D.any()
    assert np.array_equal(_printed(out, "C"), C) and np.array_equal(_printed(out, "D"), D)
    assert "dth_w = 7 rad/s" in out and "tau = 23.8 N.m" in out
    assert "der(dth_w) " in out and "[1/s2, 1/s2, 1/s, 1/s]" in out and "rad/(s2.N.m)" in out
    assert main(["linearize", "--at", "dth_w=7", "--set", "m_b=200"]) == 0
    heavier = _printed(capsys.readouterr().out, "A")
    assert not np.allclose(heavier, lin.A)


@pytest.mark.parametrize("args,message", [
    (["--at", "foo=1"], "--at foo: not a state or input"),
    (["--at", "dth_w"], "--at 'dth_w': expected NAME=NUMBER"),
    (["--set", "m_b=-1"], "m_b"),
    (["--set", "nope=1"], "unknown parameter(s) nope"),
    (["--at", "dth_w=1e6"], "no upright equilibrium"),
])
def test_the_linearize_command_refuses_bad_input_by_name(args, message, capsys):
    from mwip_fmi.cli import main

    assert main(["linearize", *args]) == 1
    assert message in capsys.readouterr().err
