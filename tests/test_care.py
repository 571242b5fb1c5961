"""The LQR's Riccati solver: mwip_fmi/core/care.py (what the Python FMUs design with) against
scipy's solve_continuous_are, and its C twin mw_care.c (what the standalone LQR designs with)
against it bit for bit, over a grid of weights, nominal masses and references."""
import ctypes
import itertools
import re
import subprocess

import numpy as np
import pytest

from mwip_fmi.core import care
from mwip_fmi.core.controllers.lqr import LQR, design_problem, solve_plan
from mwip_fmi.core.params import LQRParams, ParameterError, PlantParams
from mwip_fmi.fmu.standalone import C_DIR, CFLAGS
from mwip_fmi.fmu.runtime import compiler

WEIGHTS = [w for w in itertools.product([0.0, 1.0, 100.0, 1e4], [0.0, 1e-2, 100.0], [0.0, 1.0, 100.0],
                                        [1e-4, 1e-2, 100.0]) if sum(w[:3]) > 0]
MASSES = [(20.0, 10.0), (137.6, 35.0), (400.0, 80.0)]  # nominal (m_b, I_b)
REFS = [7.0, -3.0]
SCIPY_REL_TOL = 1e-9
"""K against scipy's solve_continuous_are, relative to its largest entry."""


def _grid():
    for (mb, ib), w, ref in itertools.product(MASSES, WEIGHTS, REFS):
        yield PlantParams(m_b=mb, I_b=ib), LQRParams(*w), ref


def test_design_equals_scipy_over_a_grid():
    """K to 1e-9 relative (measured: at most about 3e-10, where r_tau = 100 makes scipy's own
    Schur solution the less accurate one); x^* and tau^* are the formulas of (6)."""
    from scipy.linalg import solve_continuous_are

    worst = 0.0
    for nominal, w, ref in _grid():
        problem = design_problem(nominal, w, ref)
        A, B = np.array(problem[4:13]).reshape(3, 3), np.array(problem[13:16]).reshape(3, 1)
        plan = solve_plan(problem)
        P = solve_continuous_are(A, B, np.diag([w.q_th_b, w.q_dth_w, w.q_dth_b]), np.array([[w.r_tau]]))
        K0 = (B.T @ P / w.r_tau).ravel()
        worst = max(worst, float(np.max(np.abs(np.array(plan[:3]) - K0)) / np.max(np.abs(K0))))
        assert plan[3:6] == (float(np.arcsin(nominal.D_w * ref / nominal.G_b)), ref, 0.0)
        assert plan[6] == (nominal.D_w + nominal.D_b) * ref + nominal.Mt
    assert worst <= SCIPY_REL_TOL


def test_lqr_controller_designs_with_it():
    c = LQR()
    c.design(7.0)
    assert tuple(c.K.ravel()) == solve_plan(design_problem(c.nominal, c.weights, 7.0))[:3]


NO_SOLUTION_CASE = (PlantParams(m_b=137.6, I_b=35.0, D_w=0.0, D_b=0.0), LQRParams(q_dth_w=0.0), 7.0)
"""No damping in the nominal model: the wheel rate is a pure integrator (an eigenvalue 0 of A),
and with q_dth_w = 0 nothing weighs it: (Q, A) is not detectable."""


def test_no_stabilising_solution_is_refused_with_the_message():
    with pytest.raises(care.CareError) as e:
        solve_plan(design_problem(*NO_SOLUTION_CASE))
    assert str(e.value) == care.NO_SOLUTION
    with pytest.raises(ParameterError, match="at least one weight must be > 0"):
        LQRParams(q_th_b=0.0, q_dth_w=0.0, q_dth_b=0.0)


def test_c_header_has_the_python_constants():
    text = (C_DIR / "mw_care.h").read_text()
    for name in ("N", "SIGN_ITERATIONS", "SIGN_TOL", "SCALE_UNTIL", "NEWTON_STEPS"):
        m = re.search(rf"#define MW_CARE_{name} (\S+)", text)
        assert m and float(m.group(1)) == float(getattr(care, name)), name


@pytest.fixture(scope="module")
def c_care(tmp_path_factory):
    cc = compiler("linux64")
    if cc is None:
        pytest.skip("no C compiler for linux64")
    lib = tmp_path_factory.mktemp("care") / "care.so"
    subprocess.run([cc, "-shared", "-fPIC", *CFLAGS, str(C_DIR / "mw_care.c"), "-o", str(lib), "-lm"], check=True)
    f = ctypes.CDLL(str(lib)).mw_care
    d = ctypes.POINTER(ctypes.c_double)
    f.argtypes, f.restype = [d, d, d, ctypes.c_double, d, d], ctypes.c_int
    return f


def _c(f, A, B, q, r):
    arr = lambda v: (ctypes.c_double * len(v))(*v)  # noqa: E731
    K, P = arr([0.0] * 3), arr([0.0] * 9)
    ok = f(arr(A), arr(B), arr(q), r, K, P)
    return (list(K), list(P)) if ok else None


def test_c_twin_gives_the_same_bits(c_care):
    """mw_care.c is care.py in C: K and P equal to the last bit on the whole grid, and the case
    without a stabilising solution refused by both."""
    for nominal, w, ref in _grid():
        problem = design_problem(nominal, w, ref)
        A, B, q, r = problem[4:13], problem[13:16], problem[16:19], problem[19]
        assert _c(c_care, A, B, q, r) == care.care(A, B, q, r), (nominal.m_b, w, ref)
    problem = design_problem(*NO_SOLUTION_CASE)
    assert _c(c_care, problem[4:13], problem[13:16], problem[16:19], problem[19]) is None


def test_solver_is_bounded_and_checks_what_it_gets(c_care):
    """A singular or NaN problem fails (no hang, no exception other than CareError)."""
    for A in ([0.0] * 9, [float("nan")] * 9):
        with pytest.raises(care.CareError):
            care.care(A, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 1.0)
        assert _c(c_care, A, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 1.0) is None
