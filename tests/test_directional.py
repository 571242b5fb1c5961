"""Exact directional derivatives: the forward mode generated in C from the trace, the plant FMUs'
fmi2GetDirectionalDerivative / fmi3GetDirectionalDerivative, and linearizing an FMU.

* the generated ``plant_jvp`` (the very lines of the plant's model file, compiled into a small
  harness) equals :meth:`Tape.jvp` bit for bit and the complex-step derivatives of
  core.dynamics.derivative over a grid of states and torques;
* each operation's C tangent rule equals the Python one (:data:`mwip_fmi.core.trace.TANGENTS`),
  on both sides of every branch;
* the co-simulation plant FMUs (FMI 2.0, 3.0) declare the capability and answer 0 for the
  outputs with respect to the inputs (no output depends on an input at a communication point);
* the Model Exchange plant's derivatives equal complex step over the grid, in Initialization
  Mode too; A and B at the LQR's equilibrium equal the core's linearization, and the LQR designed
  from them the built-in one; bad value references and sizes are refused by name;
* ``mwip-fmi linearize FMU`` on the ME plant, and (slow tier, when built) on the Reference-FMUs'
  VanDerPol and Dahlquist.
"""
from __future__ import annotations

import ctypes
import itertools
import math
import subprocess
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import ensure_built

from mwip_fmi.core.dynamics import derivative
from mwip_fmi.core.linearization import PLANT_NAMES
from mwip_fmi.core.params import NOMINAL, PlantParams
from mwip_fmi.core.trace import EVAL, OPS, TANGENTS, Tape
from mwip_fmi.fmu.runtime import compiler
from mwip_fmi.fmu.standalone import C_DIR, CFLAGS, standalone_dir
from mwip_fmi.fmu.standalone.generate import _wrap
from mwip_fmi.fmu.standalone.jvp import OUTPUTS, c_jvp_lines, plant_jvp, trace_plant_outputs
from mwip_fmi.fmu.standalone.me import plant_me_source

H = 1e-30  # complex step
GRID = list(itertools.product((-1.2, -0.1, 0.0, 0.4, 1.4), (-9.0, 0.0, 7.0), (-3.0, 0.0, 2.5), (-40.0, 25.0)))
"""(th_b, dth_w, dth_b, tau) points, with th_w = 0.7 and tau1 = 1.5."""
SLOPE = PlantParams(alpha=0.05, D_w=0.3, D_b=0.2)

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "mw_math.h"
%s
/* stdin: per line pp[8] q[4] tau tau1 n[3] r th_w0 dq[4] dtau dtau1; stdout: err f[4] df[4] dy[10] */
int main(void) {
    double a[25];
    char word[64];
    for (;;) {
        for (int i = 0; i < 25; i++) {
            if (scanf("%%63s", word) != 1) return 0;
            a[i] = strtod(word, NULL);
        }
        double f[4], df[4], dy[10];
        int err = plant_jvp(a, a + 8, a[12], a[13], a + 14, a[17], a[18], a + 19, a[23], a[24], f, df, dy);
        printf("%%d", err);
        for (int i = 0; i < 4; i++) printf(" %%a", f[i]);
        for (int i = 0; i < 4; i++) printf(" %%a", df[i]);
        for (int i = 0; i < 10; i++) printf(" %%a", dy[i]);
        printf("\n");
    }
}
"""


def _cc() -> str:
    cc = compiler("linux64")
    if cc is None:
        pytest.skip("no C compiler for linux64 (gcc): apt-get install gcc")
    return cc


def _compile(tmp: Path, name: str, code: str) -> Path:
    src, exe = tmp / f"{name}.c", tmp / name
    src.write_text(code)
    subprocess.run([_cc(), *CFLAGS, f"-I{C_DIR}", str(src), "-o", str(exe), "-lm"], check=True,
                   capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> Path:
    """The generated plant_jvp, compiled with a main that reads points and directions."""
    code = "\n".join(plant_jvp(PLANT_NAMES, _wrap))
    assert code in plant_me_source("MwipPlantME", "token").c  # the lines the plant FMU is built from
    return _compile(tmp_path_factory.mktemp("jvp"), "jvp", HARNESS % code)


def _values(p: PlantParams, q, tau: float, tau1: float, n=(0.01, -0.02, 0.03)) -> dict[str, float]:
    return {**{f"p_{k}": float(getattr(p, k)) for k in PLANT_NAMES}, **{f"q{i}": v for i, v in enumerate(q)},
            "tau": tau, "tau1": tau1, **{f"n{i}": v for i, v in enumerate(n)}, "r": p.r, "th_w0": -0.3}


DIRECTIONS = np.eye(6)  # dq (4), dtau, dtau1


def _run(harness: Path, rows: list[list[float]]) -> list[list[float]]:
    text = "\n".join(" ".join(float(x).hex() for x in row) for row in rows) + "\n"
    out = subprocess.run([str(harness)], input=text, capture_output=True, text=True, check=True).stdout
    return [[float(w) if i == 0 else float.fromhex(w) for i, w in enumerate(line.split())] for line in out.splitlines()]


@pytest.fixture(scope="module", params=[NOMINAL, SLOPE], ids=["nominal", "slope"])
def grid(request, harness):
    """The C results over GRID x DIRECTIONS, and the points."""
    p = request.param
    rows, points = [], []
    for th_b, dth_w, dth_b, tau in GRID:
        v = _values(p, (0.7, th_b, dth_w, dth_b), tau, 1.5)
        head = [*(v[f"p_{k}"] for k in PLANT_NAMES), *(v[f"q{i}"] for i in range(4)), tau, 1.5,
                v["n0"], v["n1"], v["n2"], v["r"], v["th_w0"]]
        points.append(v)
        rows += [[*head, *d] for d in DIRECTIONS]
    return p, points, np.array(_run(harness, rows)).reshape(len(GRID), len(DIRECTIONS), 19)


def test_generated_c_equals_the_python_forward_mode_bit_for_bit(grid):
    p, points, out = grid
    tape = Tape("cj")
    f, y = trace_plant_outputs(PLANT_NAMES, tape)
    seeds = {name: DIRECTIONS[:, i] for i, name in enumerate(("q0", "q1", "q2", "q3", "tau", "tau1"))}
    for k, v in enumerate(points):
        vals, J = tape.jvp(v, seeds, [*f, *y])
        assert not out[k, :, 0].any()  # err
        assert np.array_equal(out[k, 0, 1:5], vals[:4])  # dq/dt, as core.dynamics.derivative computes it
        assert np.array_equal(out[k, :, 5:].T, J), (k, np.abs(out[k, :, 5:].T - J).max())


def _complex_step(p: PlantParams, q, tau: float, tau1: float) -> np.ndarray:
    """d(dq/dt)/d(q, tau, tau1), (4, 6), by complex step (no subtractive cancellation)."""
    J = np.empty((4, 6))
    for j in range(6):
        x = [complex(v) for v in (*q, tau, tau1)]
        x[j] += 1j * H
        J[:, j] = [complex(v).imag / H for v in derivative(p, tuple(x[:4]), x[4], x[5])]
    return J


def test_generated_c_equals_complex_step_of_the_core_rhs_over_a_grid(grid):
    p, points, out = grid
    worst = 0.0
    for k, v in enumerate(points):
        J = _complex_step(p, [v[f"q{i}"] for i in range(4)], v["tau"], v["tau1"])
        assert np.array_equal(out[k, 0, 1:5], derivative(p, tuple(v[f"q{i}"] for i in range(4)), v["tau"], 1.5))
        worst = max(worst, np.abs(out[k, :, 5:9].T - J).max() / np.abs(J).max())
    assert worst <= 1e-14, worst


def test_generated_output_derivatives_are_those_of_the_outputs(grid):
    """dy: the state's own rows, the measurement's (noise held), distance r dth_w, tau1's."""
    p, _, out = grid
    dy = out[0, :, 9:].T  # (10 outputs, 6 directions)
    expect = np.zeros((10, 6))
    expect[0:4, 0:4] = expect[4:8, 0:4] = np.eye(4)
    expect[8, 0] = p.r
    expect[9, 5] = 1.0
    assert OUTPUTS[8:] == ("distance", "tau1")
    assert np.array_equal(dy, expect)


POINTS = {1: [(0.3,), (-0.4,), (0.0,)], 2: [(0.3, 0.7), (0.7, 0.3), (0.0, 0.5), (-0.5, 0.0), (0.4, 0.4)],
          3: [(0.5, 0.1, 0.9), (-0.2, 0.1, 0.9), (1.5, 0.1, 0.9)]}
UNARY = {"neg", "abs", "not", "sin", "cos", "tan", "exp", "sqrt", "tanh", "atan", "asin", "isfinite"}


def test_each_operations_c_tangent_equals_the_python_rule(tmp_path):
    """Every operation the tracer records, at points on each side of its branches, along each
    operand and along all of them: the C rule (TANGENT_C) and TANGENTS give the same bits."""
    cases, funcs = [], []
    for key in sorted(OPS):
        arity = 3 if key == "clip" else 1 if key in UNARY else 2
        tape = Tape("c")
        names = ("a", "b", "c")[:arity]
        r = tape.emit(key, list(names)).name
        for seeded in [*({i} for i in range(arity)), set(range(arity))]:
            fn = f"t{len(funcs)}"
            lines, d = c_jvp_lines(tape, lambda n: n, lambda n, s=seeded: f"d{n}" if names.index(n) in s else None,
                                   [r])
            args = ", ".join(f"double {n}, double d{n}" for n in names)
            funcs.append(f"static double {fn}({args}) {{\n int err = 0; (void)err;\n "
                         + "\n ".join(lines) + f"\n return {d[r]};\n}}")
            for point in POINTS[arity]:
                tangents = [(x, np.array([1.0 if i in seeded else 0.0])) for i, x in enumerate(point)]
                try:
                    with np.errstate(divide="ignore", invalid="ignore"):  # sqrt at 0: inf, in C too
                        expect = float(TANGENTS[key](EVAL[key](*point), *tangents)[0])
                except (ValueError, ZeroDivisionError):  # outside the operation's domain (Python raises)
                    continue
                call = ", ".join(f"{x.hex()}, {1.0 if i in seeded else 0.0}" for i, x in enumerate(point))
                cases.append((key, point, sorted(seeded), expect, f'printf("%a\\n", {fn}({call}));'))
    code = ('#include <stdio.h>\n#include "mw_math.h"\n' + "\n".join(funcs)
            + "\nint main(void) {\n" + "\n".join(c for *_, c in cases) + "\nreturn 0;\n}\n")
    exe = _compile(tmp_path, "ops", code)
    got = [float.fromhex(w) for w in subprocess.run([str(exe)], capture_output=True, text=True,
                                                    check=True).stdout.split()]
    assert len(got) == len(cases)
    wrong = [(k, pt, s, g, e) for (k, pt, s, e, _), g in zip(cases, got) if not (g == e or (g != g and e != e))]
    assert not wrong, wrong[:5]
    assert {k for k, *_ in cases} == set(OPS)


# ---- the co-simulation plant FMUs (standalone C, FMI 2.0 and 3.0) ----

class _Cs:
    """The standalone plant as a co-simulation instance (fmpy's low-level API), initialized; its
    log kept."""

    def __init__(self, fmi: str) -> None:
        from fmpy import extract, read_model_description

        ensure_built()
        path = standalone_dir(Path("build"), fmi) / "MwipPlant.fmu"
        self.path, self.fmi3 = path, fmi == "3.0"
        self.md = read_model_description(str(path), validate=False)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []
        args = dict(guid=self.md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="dd")
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**args)
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.log.append(msg.decode()))
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

            self.cb = fmi2CallbackFunctions()
            self.cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.log.append(msg.decode()))
            self.fmu = FMU2Slave(**args)
            self.fmu.instantiate(callbacks=self.cb)
            self.fmu.setupExperiment()
            self.fmu.enterInitializationMode()

    def raw(self, unknown, known, seed, n_seed=None, n_out=None) -> tuple[int, list[float]]:
        """fmiXGetDirectionalDerivative itself (fmpy raises on an error status; sizes as given)."""
        u = (ctypes.c_uint32 * max(1, len(unknown)))(*unknown)
        k = (ctypes.c_uint32 * max(1, len(known)))(*known)
        s = (ctypes.c_double * max(1, len(seed)))(*seed)
        out = (ctypes.c_double * max(1, len(unknown)))(*([7.0] * len(unknown)))
        if self.fmi3:
            fn = self.fmu.dll.fmi3GetDirectionalDerivative
            st = fn(self.fmu.component, u, len(unknown), k, len(known), s, len(seed) if n_seed is None else n_seed,
                    out, len(unknown) if n_out is None else n_out)
        else:
            fn = self.fmu.dll.fmi2GetDirectionalDerivative
            st = fn(self.fmu.component, u, len(unknown), k, len(known), s, out)
        return st, list(out[:len(unknown)])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def cs(request):
    inst = _Cs(request.param)
    inst.fmu.exitInitializationMode()
    yield inst
    inst.close()


def _real_outputs(inst: _Cs) -> list[str]:
    return [o.variable.name for o in inst.md.outputs if o.variable.type in ("Real", "Float64")]


def test_the_cs_plant_declares_directional_derivatives_and_no_output_on_an_input(cs):
    """providesDirectionalDerivative(s) in its CoSimulation element; the ModelStructure it keeps
    says no output depends on an input, which is what makes the answer 0."""
    with zipfile.ZipFile(cs.path) as z:
        md = z.read("modelDescription.xml").decode()
    attr = "providesDirectionalDerivatives" if cs.fmi3 else "providesDirectionalDerivative"
    assert f'<CoSimulation {attr}="true"' in md
    assert all(not o.dependencies for o in cs.md.outputs), [(o.variable.name, o.dependencies) for o in cs.md.outputs]


def test_the_cs_plant_outputs_do_not_move_with_the_inputs_at_a_communication_point(cs):
    """0 by structure, and true: setting tau and tau_ext changes no output before the next step."""
    outs, ins = _real_outputs(cs), ["tau", "tau_ext"]
    assert len(outs) == 10
    st, d = cs.raw([cs.vr[n] for n in outs], [cs.vr[n] for n in ins], [1.0, -2.0])
    assert st == 0 and d == [0.0] * len(outs), (st, d, cs.log[-1:])
    get = cs.fmu.getFloat64 if cs.fmi3 else cs.fmu.getReal
    set_ = cs.fmu.setFloat64 if cs.fmi3 else cs.fmu.setReal
    before = get([cs.vr[n] for n in outs])
    set_([cs.vr["tau"], cs.vr["tau_ext"]], [50.0, -5.0])
    assert get([cs.vr[n] for n in outs]) == before
    set_([cs.vr["tau"], cs.vr["tau_ext"]], [0.0, 0.0])
    assert cs.raw([], [], []) == (0, [])  # nothing asked: nothing to do


@pytest.mark.parametrize("case,message", [
    ("unknown vr", "unknown 0: unknown value reference 999 (this FMU has 0 .. "),
    ("known vr", "known 0: unknown value reference 4096"),
    ("boolean", "(fallen) is not a Real/Float64 variable"),
    ("parameter known", "(m_b) is not a known of the directional derivatives (co-simulation: the inputs tau"),
    ("input unknown", "(tau) is not an unknown of the directional derivatives (co-simulation: the Real outputs)"),
    ("seed", "seed 0 (of tau) = nan is not finite"),
    ("sizes", "1 knowns but 2 seeds, 1 unknowns but 1 sensitivities"),
])
def test_bad_value_references_and_sizes_are_refused_by_name(cs, case, message):
    th, tau = cs.vr["th_b"], cs.vr["tau"]
    args = {"unknown vr": ([999], [tau], [1.0]), "known vr": ([th], [4096], [1.0]),
            "boolean": ([cs.vr["fallen"]], [tau], [1.0]), "parameter known": ([th], [cs.vr["m_b"]], [1.0]),
            "input unknown": ([tau], [tau], [1.0]), "seed": ([th], [tau], [math.nan]),
            "sizes": ([th], [tau], [1.0, 1.0])}[case]
    if case == "sizes" and not cs.fmi3:
        pytest.skip("FMI 2.0 passes no array sizes beyond the counts")
    st, out = cs.raw(*args, n_seed=2 if case == "sizes" else None)
    assert st == 3 and message in cs.log[-1], (st, cs.log[-1:])
    assert out == [7.0] * len(args[0])  # nothing written


def test_directional_derivatives_in_initialization_mode_and_not_before():
    """In Initialization Mode (as hosts solving the initial exchange ask) the CS plant answers 0
    too; before it, the call is refused and says why."""
    inst = _Cs("2.0")
    try:
        st, d = inst.raw([inst.vr["th_b"], inst.vr["th_b_meas"]], [inst.vr["tau"]], [1.0])
        assert st == 0 and d == [0.0, 0.0], (st, inst.log[-1:])
    finally:
        inst.fmu.exitInitializationMode()
        inst.close()
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    fmu = FMU2Slave(guid=inst.md.guid, unzipDirectory=extract(str(inst.path)),
                    modelIdentifier=inst.md.coSimulation.modelIdentifier, instanceName="early")
    inst.fmu = fmu
    fmu.instantiate(callbacks=inst.cb)
    try:
        st, _ = inst.raw([inst.vr["th_b"]], [inst.vr["tau"]], [1.0])
        assert st == 3 and "only in Initialization Mode and until termination (not in Initialization Mode yet)" \
            in inst.log[-1], inst.log[-1:]
    finally:
        fmu.freeInstance()


# ---- the Model Exchange plant (MwipPlantME.fmu, FMI 2.0 and 3.0) and linearizing an FMU ----

def _me_path(fmi: str) -> Path:
    ensure_built()
    return standalone_dir(Path("build"), fmi) / "MwipPlantME.fmu"


class _Me:
    """The Model Exchange plant in Continuous-Time Mode (linearize_fmu's instance), mean damping."""

    def __init__(self, fmi: str, params: dict | None = None) -> None:
        from fmpy import read_model_description

        from mwip_fmi.linearize_fmu import _Instance

        path = _me_path(fmi)
        self.md = read_model_description(str(path), validate=False)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[str] = []
        self.inst = _Instance(path, self.md, {"damping_random": False, **(params or {})}, self.log)
        self.fmi3 = self.inst.fmi3

    raw = _Cs.raw

    @property
    def fmu(self):
        return self.inst.fmu


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def me(request):
    m = _Me(request.param)
    yield m
    m.inst.close()


KNOWNS = ("th_w", "th_b", "dth_w", "dth_b", "tau", "tau_ext")
DERS = tuple(f"der({s})" for s in KNOWNS[:4])


def test_the_me_plant_directional_derivatives_equal_complex_step_over_a_grid(me):
    """d der(q) / d(q, tau, tau_ext) of the FMU over GRID against the complex-step derivatives of
    core.dynamics.derivative with the FMU's (mean-damping) parameters; the outputs' rows too."""
    p = PlantParams()
    outs = _real_outputs(me)
    worst = 0.0
    for th_b, dth_w, dth_b, tau in GRID:
        q = (0.7, th_b, dth_w, dth_b)
        me.inst.set_states(np.array(q))
        me.inst.set("tau", tau)
        me.inst.set("tau_ext", 1.5)
        J = np.array([me.raw([me.vr[n] for n in (*DERS, *outs)], [me.vr[k]], [1.0])[1] for k in KNOWNS]).T
        assert np.array_equal(me.inst.derivatives(), derivative(p, q, tau, 1.5))
        cs_ = _complex_step(p, q, tau, 1.5)
        worst = max(worst, np.abs(J[:4] - cs_).max() / np.abs(cs_).max())
        expect = np.zeros((len(outs), 6))
        for i, n in enumerate(outs):
            name = n.removesuffix("_meas")
            if name in KNOWNS[:4]:
                expect[i, KNOWNS.index(name)] = 1.0
        expect[outs.index("distance"), 0] = p.r
        expect[outs.index("tau1"), 5] = 1.0
        assert np.array_equal(J[4:], expect)
    assert worst <= 1e-14, worst


def test_the_me_plant_takes_a_combined_seed_and_refuses_what_is_no_known_or_unknown(me):
    """A seed over several knowns is the sum of the columns; a parameter as a known, the event
    indicator as an unknown, and a non-finite input are refused by name; nothing is written."""
    me.inst.set_states(np.array([0.0, 0.2, 3.0, -0.5]))
    me.inst.set("tau", 10.0)
    d = [me.vr[n] for n in DERS]
    cols = [np.array(me.raw(d, [me.vr[k]], [1.0])[1]) for k in KNOWNS]
    st, both = me.raw(d, [me.vr["th_b"], me.vr["tau"], me.vr["th_b"]], [2.0, -1.0, 0.5])
    assert st == 0 and np.allclose(both, 2.5 * cols[1] - cols[4], rtol=1e-15, atol=1e-12)
    for unknown, known, message in [
            (d, [me.vr["m_b"]], "(m_b) is not a known of the directional derivatives (model exchange: the states"),
            ([me.vr["fall_margin"]], [me.vr["tau"]], "(fall_margin) is not an unknown of the directional derivatives"),
            (d, [9999], "unknown value reference 9999")]:
        st, out = me.raw(unknown, known, [1.0])
        assert st == 3 and message in me.log[-1] and out == [7.0] * len(unknown), (st, me.log[-1:])
    me.inst.set("tau", math.inf)
    st, _ = me.raw(d, [me.vr["tau"]], [1.0])
    assert st == 3 and "input tau = inf is not finite" in me.log[-1]
    me.inst.set("tau", 0.0)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_the_me_plant_in_initialization_mode_answers_for_the_inputs_at_the_initial_state(fmi):
    """Before exitInitializationMode: the derivatives at the state initialization will make (the
    initial state, mean damping), with respect to the inputs; a state is no known there."""
    from fmpy import extract, read_model_description

    from mwip_fmi.core.linearization import linearize
    from mwip_fmi.core.params import InitialState

    path = _me_path(fmi)
    md = read_model_description(str(path), validate=False)
    inst = SimpleNamespace(fmi3=fmi == "3.0", log=[], vr={v.name: v.valueReference for v in md.modelVariables})
    args = dict(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.modelExchange.modelIdentifier,
                instanceName="init")
    if inst.fmi3:
        from fmpy.fmi3 import FMU3Model

        inst.fmu = FMU3Model(**args)
        inst.fmu.instantiate(logMessage=lambda env, status, cat, msg: inst.log.append(msg.decode()))
        inst.fmu.setBoolean([inst.vr["damping_random"]], [False])
        inst.fmu.enterInitializationMode()
    else:
        from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: inst.log.append(msg.decode()))
        inst.fmu = FMU2Model(**args)
        inst.fmu.instantiate(callbacks=cb)
        inst.fmu.setBoolean([inst.vr["damping_random"]], [False])
        inst.fmu.setupExperiment()
        inst.fmu.enterInitializationMode()
    try:
        d = [inst.vr[n] for n in DERS]
        cols = [_Cs.raw(inst, d, [inst.vr[k]], [1.0]) for k in ("tau", "tau_ext")]
        assert all(st == 0 for st, _ in cols), inst.log[-1:]
        core = linearize(PlantParams(), InitialState().vector(), 0.0, 0.0)
        assert np.array_equal(np.array([c for _, c in cols]).T, core.B)
        st, _ = _Cs.raw(inst, d, [inst.vr["th_b"]], [1.0])
        assert st == 3 and "(th_b) is not a known in Initialization Mode (a state: its start comes from the " \
            "parameter th_b0" in inst.log[-1], inst.log[-1:]
    finally:
        inst.fmu.exitInitializationMode()
        inst.fmu.terminate()
        inst.fmu.freeInstance()


@pytest.fixture(scope="module", params=["2.0", "3.0"])
def at_lqr_point(request):
    """The ME plant linearized at x*(7 rad/s) with the nominal body (the LQR's design model)."""
    from mwip_fmi.linearize_fmu import linearize_fmu

    nominal = {n: getattr(NOMINAL, n) for n in NOMINAL.names()}
    return linearize_fmu(_me_path(request.param), {"dth_w": 7.0}, nominal)


def test_a_and_b_at_the_equilibrium_equal_the_cores_linearization(at_lqr_point):
    from mwip_fmi.core.equilibria import holding_torque, x_star
    from mwip_fmi.core.linearization import linearize

    lin = at_lqr_point
    assert lin.method.startswith("exact: the FMU's directional derivatives")
    assert not [n for n in lin.notes if n.startswith("warning")], lin.notes  # finite differences agree
    core = linearize(NOMINAL, (0.0, *x_star(NOMINAL, 7.0)), holding_torque(NOMINAL, 7.0))
    A = lin.block(lin.states, lin.states)
    B = lin.block(lin.states, ["tau", "tau_ext"])
    assert lin.states == list(KNOWNS[:4]) and np.allclose(lin.x0, core.q0, rtol=0, atol=0)
    assert np.linalg.norm(A - core.A) <= 1e-9 * np.linalg.norm(core.A)
    assert np.linalg.norm(B - core.B) <= 1e-9 * np.linalg.norm(core.B)
    assert np.abs(lin.dx0[1:]).max() <= 1e-12 * np.abs(A).max()  # an equilibrium: dq/dt = (7, 0, 0, 0)


def test_the_lqr_designed_from_the_fmus_matrices_equals_the_built_in_design(at_lqr_point):
    from mwip_fmi.core.controllers.lqr import LQR, lqr

    lin = at_lqr_point
    x = ["th_b", "dth_w", "dth_b"]
    A, B = lin.block(x, x), lin.block(x, ["tau"])
    c = LQR()
    c.design(7.0)
    w = c.weights
    K, _ = lqr(A, B, np.diag([w.q_th_b, w.q_dth_w, w.q_dth_b]), np.array([[w.r_tau]]))
    # the built-in design linearizes by central differences (about 1e-9 relative): K to 1e-7
    assert np.allclose(K, c.K, rtol=1e-7, atol=0), (K, c.K)


def test_the_linearize_command_on_the_me_plant_prints_a_b_c_d_with_units_and_its_method(capsys):
    from mwip_fmi.cli import main
    from mwip_fmi.core.equilibria import holding_torque, x_star
    from mwip_fmi.core.linearization import linearize

    from test_linearization import _printed

    path = _me_path("2.0")
    assert main(["linearize", str(path), "--at", "dth_w=7"]) == 0
    out = capsys.readouterr().out
    p = PlantParams()
    core = linearize(p, (0.0, *x_star(p, 7.0)), holding_torque(p, 7.0))
    assert np.allclose(_printed(out, "A"), core.A, rtol=1e-5, atol=0)
    assert np.allclose(_printed(out, "B"), core.B, rtol=1e-5, atol=0)
    assert "method: exact: the FMU's directional derivatives (fmi2GetDirectionalDerivative, 6 calls)" in out
    assert "damping_random = false" in out and "dth_w = 7 rad/s" in out
    assert "der(dth_w) " in out and "[1/s2, 1/s2, 1/s, 1/s]" in out and "rad/(s2.N.m)" in out
    C = _printed(out, "C")
    assert C.shape == (10, 4) and np.array_equal(C[:8], np.vstack([np.eye(4)] * 2))
    assert main(["linearize", str(path), "--at", "dth_w=7", "--method", "fd"]) == 0
    fd = capsys.readouterr().out
    assert "method: central finite differences (asked for;" in fd
    assert np.allclose(_printed(fd, "A"), core.A, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("args,message", [
    (["--at", "foo=1"], "--at foo: not a state or Real input of MwipPlantME.fmu (its states: th_w, th_b"),
    (["--set", "nope=1"], "--set nope: not a parameter of MwipPlantME.fmu"),
    (["--set", "m_b=-1"], "m_b"),
])
def test_the_linearize_command_refuses_bad_fmu_input_by_name(args, message, capsys):
    from mwip_fmi.cli import main

    assert main(["linearize", str(_me_path("3.0")), *args]) == 1
    assert message in capsys.readouterr().err


def test_a_cs_only_fmu_is_refused_with_the_reason(capsys):
    from mwip_fmi.cli import main

    ensure_built()
    assert main(["linearize", str(standalone_dir(Path("build"), "2.0") / "MwipPlant.fmu")]) == 1
    assert "MwipPlant.fmu (FMI 2.0) has no Model Exchange interface" in capsys.readouterr().err


def _reference(fmi: str, name: str) -> Path:
    """A Reference-FMU 0.0.39 (tests/third_party.py builds them into the cache, as .ci/run does)."""
    import third_party

    try:
        built = third_party.reference_fmus()[fmi]
    except FileNotFoundError as e:
        pytest.skip(f"the Reference-FMUs cannot be built: {e}")
    path = next((p for p in built if p.stem == name), None)
    if path is None:
        pytest.skip(f"{name}.fmu (FMI {fmi}) is not among the built Reference-FMUs in {third_party.RF_DIR}")
    return path


@pytest.mark.slow
@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_a_foreign_me_fmu_linearizes_through_its_own_directional_derivatives(fmi):
    """The Reference-FMUs' VanDerPol: A from its directional derivatives is the Van der Pol
    Jacobian [[0, 1], [-2 mu x0 x1 - 1, mu (1 - x0^2)]]; its outputs x0, x1 it answers 0 for
    (its getPartialDerivative covers the derivatives only), which the cross-check says."""
    from mwip_fmi.linearize_fmu import linearize_fmu

    lin = linearize_fmu(_reference(fmi, "VanDerPol"), {"x0": 0.5, "x1": 0.3}, {"mu": 2.0})
    assert lin.method.startswith("exact") and lin.states == ["x0", "x1"] and lin.inputs == []
    assert np.allclose(lin.A, [[0.0, 1.0], [-2 * 2.0 * 0.5 * 0.3 - 1.0, 2.0 * (1 - 0.25)]], rtol=1e-15, atol=0)
    assert [n for n in lin.notes if n.startswith("warning: C ")], lin.notes
    fd = linearize_fmu(_reference(fmi, "VanDerPol"), {"x0": 0.5, "x1": 0.3}, {"mu": 2.0}, method="fd")
    assert np.allclose(fd.A, lin.A, rtol=0, atol=1e-8) and np.allclose(fd.C, np.eye(2), atol=1e-8)


@pytest.mark.slow
def test_a_foreign_me_fmu_without_directional_derivatives_falls_back_to_finite_differences_and_says_so(capsys):
    from mwip_fmi.cli import main

    assert main(["linearize", str(_reference("2.0", "Dahlquist")), "--set", "k=3", "--at", "x=2"]) == 0
    out = capsys.readouterr().out
    assert "method: central finite differences (the FMU does not provide directional derivatives" in out
    assert abs(float(out.split("\nder(x)")[1].split()[0]) + 3.0) <= 1e-8  # dx/dt = -k x
    assert main(["linearize", str(_reference("2.0", "Dahlquist")), "--method", "directional"]) == 1
    assert "Dahlquist.fmu does not provide directional derivatives" in capsys.readouterr().err
