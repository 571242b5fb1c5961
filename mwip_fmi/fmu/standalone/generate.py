"""The model file of a standalone FMU: its variable table and the core's arithmetic in C.

The core is traced, not restated (:mod:`mwip_fmi.core.trace`, as for the batch engine): the
plant's parameters it steps with, one RK4 substep of :func:`mwip_fmi.core.dynamics.rk4_step`, the
fall test :func:`mwip_fmi.core.plant.upright` and the measurement :func:`mwip_fmi.core.plant.measure`;
a controller's own ``output`` and memory update (``advance``).  A controller is traced with its
gains, its nominal model and the reference as inputs, so that they stay parameters and an input
of the FMU ("parametric").  Where that cannot be traced (the LQR designs K from Q and R with an
eigen-solver; a parameter set with cross-field checks the C cannot make), it is traced with the
parameters and the reference fixed at their defaults ("fixed design"): the parameters become
constants of the FMU and the reference must stay at its start value.  A controller that cannot be
traced either way gets no standalone FMU (:class:`Untraceable` says why).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

from ...core import signals as sig
from ...core.controllers import ControllerRecord
from ...core.care import NO_SOLUTION, CareError
from ...core.controllers.base import Measured
from ...core.dynamics import rk4_step
from ...core.params import SPECS, ParamSet, PlantParams, Spec
from ...core.plant import measure, upright
from ...core.trace import Sym, Tape, TraceError, symbolic, trace_advance, trace_output, trace_substep
from ..interface import PLANT, Var, variables

PLANT_NAMES = ("m11", "m12", "m22", "G_b", "Mt", "D_w", "D_b", "alpha")
"""The plant parameters :func:`rk4_step` reads (derived from the raw ones at initialization)."""

PARAMETRIC, FIXED = "parametric", "fixed design"


class Untraceable(Exception):
    """A controller whose law the tracer cannot turn into C (the message says why)."""


@dataclass
class ModelSource:
    kind: str
    c: str  # the generated model file
    mode: str  # PARAMETRIC or FIXED (the plant: PARAMETRIC)
    note: str  # for the build table
    constants: tuple[str, ...] = ()  # parameters made constants (fixed design)
    directional: bool = False  # provides directional derivatives (the plant: plant_jvp, mw_directional)


def c_double(x: float) -> str:
    """A C literal for exactly ``x``."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return x.hex()


def c_name(name: str) -> str:
    """A variable's name as a C identifier: ``der(th_w)`` -> ``der_th_w``."""
    return re.sub(r"\W+", "_", name).strip("_")


def c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _spec(var: Var, specs: dict[str, Spec]) -> Spec | None:
    return specs.get(var.name) if var.causality == "parameter" else None


def var_table(vars_: Sequence[Var], specs: dict[str, Spec], constants: Sequence[str] = ()) -> list[str]:
    """The C rows of MW_VARS (one per variable, in value-reference order)."""
    causality = {"parameter": "MW_PARAMETER", "input": "MW_INPUT", "output": "MW_OUTPUT",
                 "independent": "MW_INDEPENDENT", "local": "MW_LOCAL"}
    rows = []
    for v in vars_:
        s = _spec(v, specs)
        start = v.start if v.start is not None else 0.0
        lo = s.low if s is not None and s.low is not None else None
        hi = s.high if s is not None and s.high is not None else None
        rows.append("    {%s, MW_%s, %s, %s, %d, %d, %d, %d, %s, %s, %s, %s, %d}," % (
            c_string(v.name), v.kind.upper(), "MW_CONSTANT" if v.name in constants else causality[v.causality],
            c_double(float(start)), lo is not None, bool(s and s.low_open), hi is not None, bool(s and s.high_open),
            c_double(lo if lo is not None else 0.0), c_double(hi if hi is not None else 0.0),
            c_string(s._unit(s.range_text()) if s else ""), c_string(s._unit("") if s else ""),
            v.variability == "tunable"))
    return rows


def _consts(tape: Tape, name: str) -> str:
    values = ", ".join(c_double(c) for c in tape.consts) or "0.0"
    return f"static const double {name}[] = {{{values}}};"


def _function(signature: str, tape: Tape, body_end: list[str], rename: Any, consts: str,
              results: Sequence[str]) -> list[str]:
    return _wrap(signature, tape, tape.c_lines(rename, results), body_end, consts)


def _wrap(signature: str, tape: Tape, lines: list[str], body_end: list[str], consts: str) -> list[str]:
    """A C function of the statements ``lines`` over the record's constants (``consts``)."""
    return [_consts(tape, consts), signature + " {", "    int err = 0;", f"    const double *{tape.prefix} = {consts};",
            f"    (void){tape.prefix};", *("    " + line for line in lines), *("    " + line for line in body_end),
            "}", ""]


def _header(kind: str, model: str, token: str, vars_: Sequence[Var], rows: list[str]) -> list[str]:
    idx = [f"    IX_{c_name(v.name)} = {i}," for i, v in enumerate(vars_)]
    return [f"/* Generated by mwip_fmi.fmu.standalone from the core ({kind}); do not edit. */",
            "#include <math.h>", "#include <stdio.h>", '#include "mw_model.h"', '#include "mw_math.h"', "",
            "enum {", *idx, "};", "", f"const char MW_TOKEN[] = {c_string(token)};",
            f"const char MW_MODEL_NAME[] = {c_string(model)};", f"const int MW_NVARS = {len(vars_)};",
            "const mw_var MW_VARS[] = {", *rows, "};", ""]


def _par(index: dict[str, int]):
    def rename(name: str) -> str:
        if name.startswith("par_"):
            return f"par[{index[name[4:]]}]"
        return name
    return rename


TIME = Var("time", "independent", "Real", "s", "simulation time")
"""pythonfmu3's independent variable, after the others."""


def fmu_variables(kind: str, fmi: str, registry: Any = None) -> list[Var]:
    """The variables in value-reference order, as the pythonfmu (pythonfmu3) FMU has them."""
    return [*variables(kind, registry), *([TIME] if fmi == "3.0" else [])]


def plant_source(model: str, token: str, fmi: str = "2.0") -> ModelSource:
    """The plant's model file."""
    vars_ = fmu_variables(PLANT, fmi)
    index = {v.name: i for i, v in enumerate(vars_)}
    out = _header(PLANT, model, token, vars_, var_table(vars_, SPECS)) + plant_body(index)
    return ModelSource(PLANT, "\n".join(out), PARAMETRIC, "traced: rk4_step, upright, measure",
                       directional=True)


def plant_body(index: dict[str, int], renamed: Sequence[str] = ()) -> list[str]:
    """The plant's traced functions and its step logic (``mw_plant.h``), each plant variable at
    ``index[name]`` of the value table (the plant FMU's own, or the loop FMU's); the step-logic
    functions ``renamed`` get the prefix ``mw_cs_`` (the Model Exchange plant defines its own)."""
    out: list[str] = []
    # the parameters rk4_step reads, from the raw ones (with the realised damping)
    tape = Tape("cd")
    raw = symbolic(PlantParams, tape, lambda f: f"par_{f}")
    derived = [tape.operand(getattr(raw, k)) for k in PLANT_NAMES]
    out += _function("static int plant_derived(const double *par, double *pp)", tape,
                     [f"pp[{i}] = {_par(index)(d)};" for i, d in enumerate(derived)] + ["return err;"],
                     _par(index), "CD", derived)
    out += [f"#define MW_NPP {len(PLANT_NAMES)}", ""]
    # one substep and the fall test after it
    tape = Tape("cs")
    new, ok = trace_substep(rk4_step, upright, PLANT_NAMES, tape)
    pnames = {f"p_{k}": f"pp[{i}]" for i, k in enumerate(PLANT_NAMES)}
    qnames = {f"q{i}": f"q[{i}]" for i in range(4)}
    ren = {**pnames, **qnames, "tau1_r": "tau1"}
    out += _function("static double plant_substep(const double *pp, double *q, double dt, double tau, double tau1, "
                     "int *errp)", tape,
                     [f"const double new{i} = {ren.get(n, n)};" for i, n in enumerate(new)]
                     + [f"q[{i}] = new{i};" for i in range(4)] + ["*errp = err;", f"return {ren.get(ok, ok)};"],
                     lambda n: ren.get(n, n), "CS", [*new, ok])
    # the fall test of a state (at initialization)
    tape = Tape("cu")
    up = tape.operand(upright(tuple(tape.inputs("q0", "q1", "q2", "q3"))))
    out += _function("static double plant_upright(const double *q)", tape,
                     ["(void)err;", f"return {qnames.get(up, up)};"],
                     lambda n: qnames.get(n, n), "CU", [up])
    # the measurement
    tape = Tape("cm")
    y = [tape.operand(v) for v in measure(tuple(tape.inputs("q0", "q1", "q2", "q3")), tape.inputs("n0", "n1", "n2"))]
    nnames = {**qnames, **{f"n{i}": f"n[{i}]" for i in range(3)}}
    out += _function("static void plant_measure(const double *q, const double *n, double *y)", tape,
                     [f"y[{i}] = {nnames.get(v, v)};" for i, v in enumerate(y)] + ["(void)err;"],
                     lambda n: nnames.get(n, n), "CM", y)
    define = [f"#define {f} mw_cs_{f[3:]}" for f in renamed]
    return out + [*define, '#include "mw_plant.h"', *(f"#undef {f}" for f in renamed), ""]


def _overrides_relations(cls: type[ParamSet]) -> bool:
    return cls._check_relations is not ParamSet._check_relations


def designed(rec: ControllerRecord) -> bool:
    """Does ``rec``'s law read a design solved from a Riccati equation (the LQR: ``problem``,
    ``law``, ``plan_names``), which the standalone FMU solves in C (``mw_care.c``)?"""
    return all(hasattr(rec.cls, a) for a in ("problem", "law", "plan_names"))


def _trace_controller(rec: ControllerRecord, parametric: bool, registry: Any = None
                      ) -> tuple[Tape, tuple[str, str], Tape, list[str], float, list[float], Tape | None, list[str]]:
    """Trace ``rec``'s output and memory update (and, for a designed law, its design problem);
    raises TraceError (or another error of the law)."""
    ref0 = float(next(v.start for v in variables(rec.kind, registry) if v.name == sig.REFERENCE.name))

    def make(tape: Tape):
        if not parametric:
            c = rec.make()
            c.start(ref0)
            return c, ref0
        gains = symbolic(rec.params, tape, lambda f: f"par_{f}")
        nominal = symbolic(PlantParams, tape, lambda f: f"par_{f}", fixed={"alpha": 0.0})
        c = rec.cls(gains, nominal)
        return c, Sym(tape, "ref")

    real = rec.make()
    real.start(ref0)
    mem0 = [float(v) for v in real.memory().values()]
    out_tape, adv_tape = Tape("co"), Tape("ca")
    c, ref = make(out_tape)
    y = Measured(*out_tape.inputs("y0", "y1", "y2", "y3"))
    problem_tape, problem = None, []
    if parametric and designed(rec):
        # the law over the design (plan[i]); the design's problem from the parameters and the reference
        plan = out_tape.inputs(*(f"plan[{i}]" for i in range(len(rec.cls.plan_names))))
        o = rec.cls.law(y, ref, plan)
        names = (out_tape.operand(o[0]), out_tape.operand(o[1]))
        problem_tape = Tape("cp")
        pc, pref = make(problem_tape)
        problem = [problem_tape.operand(v) for v in rec.cls.problem(pc.nominal, pc.weights, pref)]
    else:
        names = trace_output(c, y, ref, out_tape)
    c2, _ = make(adv_tape)
    mem = trace_advance(c2, Sym(adv_tape, "ref"), adv_tape)
    return out_tape, names, adv_tape, mem, ref0, mem0, problem_tape, problem


def _relations(rec: ControllerRecord, ren: Any) -> list[str]:
    """``ctl_relations``: the parameter set's :attr:`~mwip_fmi.core.params.ParamSet.relations` in C,
    each refused with its message, as ParamSet refuses it."""
    tape = Tape("cr")
    gains = symbolic(rec.params, tape, lambda f: f"par_{f}")
    held = [tape.operand(rel.holds(*(getattr(gains, n) for n in rel.names))) for rel in rec.params.relations]
    checks = [f'if (!({ren(h)} != 0.0)) {{ snprintf(msg, MW_MSG, "invalid parameter: %s", '
              f'{c_string(rel.message)}); return 1; }}' for h, rel in zip(held, rec.params.relations)]
    return _function("static int ctl_relations(const double *par, char *msg)", tape,
                     ["(void)par, (void)msg, (void)err;", *checks, "return 0;"], ren, "CR", held)


def _nominal_check(rename: Any, parametric: bool) -> list[str]:
    """``ctl_nominal``: the nominal model's derived parameters a controller computes when it is made
    (Controller.__init__: PlantParams.m11 ... Mt), traced; non-zero where Python raises there (an
    overflowing power: r = 1e300), so that initialization refuses what the Python FMU refuses."""
    if not parametric:  # the design's parameters are constants: it was made at build time
        return ["static int ctl_nominal(const double *par) { (void)par; return 0; }", ""]
    tape = Tape("cn")
    nominal = symbolic(PlantParams, tape, lambda f: f"par_{f}", fixed={"alpha": 0.0})
    derived = [tape.operand(getattr(nominal, k)) for k in PLANT_NAMES if k != "alpha"]
    body = [*(f"(void){d};" for d in derived if d[:1] == "v" and d[1:].isdigit()), "return err;"]  # the unused results
    return _function("static int ctl_nominal(const double *par)", tape, ["(void)par;", *body], rename, "CN", derived)


@dataclass
class _TracedLaw:
    """A controller's law traced (:func:`_trace_law`): what its C functions are written from."""

    parametric: bool
    out_tape: Tape
    tau: str
    diag: str
    adv_tape: Tape
    mem: list[str]
    ref0: float
    mem0: list[float]
    why: list[str]
    problem_tape: Tape | None = None  # a designed law's (the LQR's) design problem, solved in C by mw_care
    problem: list[str] = field(default_factory=list)


def _trace_law(rec: ControllerRecord, registry: Any = None) -> _TracedLaw:
    """``rec``'s law traced parametric, else as a fixed design; raises :class:`Untraceable`."""
    why = []
    for parametric in (True, False):
        if parametric and _overrides_relations(rec.params):
            why.append(f"parametric: {rec.params.__name__} has cross-field checks")
            continue
        try:
            out_tape, (tau, diag), adv_tape, mem, ref0, mem0, problem_tape, problem = _trace_controller(
                rec, parametric, registry)
            return _TracedLaw(parametric, out_tape, tau, diag, adv_tape, mem, ref0, mem0, why, problem_tape, problem)
        except (TraceError, TypeError, ValueError, ArithmeticError, AttributeError) as e:
            why.append(f"{'parametric' if parametric else 'fixed design'}: {type(e).__name__}: {e}")
    raise Untraceable("; ".join(why))


def controller_constants(rec: ControllerRecord, law: _TracedLaw, registry: Any = None) -> tuple[str, ...]:
    """The parameters a fixed design makes constants (none when parametric)."""
    return () if law.parametric else tuple(v.name for v in variables(rec.kind, registry) if v.causality == "parameter")


def controller_specs(rec: ControllerRecord) -> dict[str, Spec]:
    return {**SPECS, **{n: rec.params.spec(n) for n in rec.params.names()}}


def controller_source(rec: ControllerRecord, token: str, fmi: str = "2.0", registry: Any = None) -> ModelSource:
    """A controller's model file; raises :class:`Untraceable`."""
    law = _trace_law(rec, registry)
    vars_ = fmu_variables(rec.kind, fmi, registry)
    index = {v.name: i for i, v in enumerate(vars_)}
    constants = controller_constants(rec, law, registry)
    out = _header(rec.kind, rec.model_name, token, vars_, var_table(vars_, controller_specs(rec), constants))
    out += controller_body(rec, law, index, lambda name: f"IX_{name}")
    return ModelSource(rec.kind, "\n".join(out), PARAMETRIC if law.parametric else FIXED, controller_note(law, constants),
                       constants)


def controller_note(law: _TracedLaw, constants: Sequence[str]) -> str:
    if law.parametric and law.problem_tape is not None:
        return ("traced: design problem, law over the design, advance; the Riccati equation solved in C "
                "(mw_care.c) at initialization and when a gain, the nominal model or dth_w_ref changes")
    if law.parametric:
        return "traced: output, advance (gains, nominal model and dth_w_ref stay parameters / an input)"
    return (f"fixed design: designed at build time for {sig.REFERENCE.name} = {law.ref0:g} (which must stay so), "
            f"{', '.join(constants)} constants ({law.why[0]})")


def controller_body(rec: ControllerRecord, law: _TracedLaw, index: dict[str, int], ix: Any) -> list[str]:
    """The controller's traced functions and its step logic (``mw_controller.h``), each of its
    variables at ``index[name]`` of the value table and named in C by ``ix(name)``."""
    ren = _par(index)
    ynames = {f"y{i}": f"y[{i}]" for i in range(4)}
    tau, diag, mem = law.tau, law.diag, law.mem
    problem_tape, problem = law.problem_tape, law.problem
    nplan = len(rec.cls.plan_names) if problem_tape is not None else 0
    out: list[str] = []
    if problem_tape is not None:
        out += _function("static int ctl_problem(const double *par, double ref, double *prob)", problem_tape,
                         ["(void)par, (void)ref;", *(f"prob[{i}] = {ren(v)};" for i, v in enumerate(problem)),
                          "return err;"], ren, "CP", problem)
    out += _relations(rec, ren) if law.parametric else []
    out += _function("static int ctl_output(const double *par, const double *y, double ref, double t, "
                     "const double *mem, const double *plan, double *tau, double *diag)", law.out_tape,
                     ["(void)par, (void)y, (void)ref, (void)t, (void)mem, (void)plan;",
                      f"*tau = {ynames.get(tau, ren(tau))};", f"*diag = {ynames.get(diag, ren(diag))};", "return err;"],
                     lambda n: ynames.get(n, ren(n)), "CO", [tau, diag])
    out += _function("static int ctl_advance(const double *par, double h, double ref, double *mem)", law.adv_tape,
                     ["(void)par, (void)h, (void)ref;", *(f"const double m{i} = {ren(m)};" for i, m in enumerate(mem)),
                      *(f"mem[{i}] = m{i};" for i in range(len(mem))), "(void)mem;", "return err;"], ren, "CA", mem)
    out += _nominal_check(ren, law.parametric)
    y_ix = ", ".join(ix(n) for n in sig.STATE_NAMES)
    out += [f"static const int IX_Y[4] = {{{y_ix}}};", f"#define IX_REF {ix(sig.REFERENCE.name)}",
            f"#define IX_TAU {ix(sig.TORQUE.name)}", f"#define IX_DIAG {ix(rec.diagnostic.name)}",
            f"#define CTL_NMEM {len(law.mem0)}",
            f"static const double CTL_MEM0[] = {{{', '.join(map(c_double, law.mem0)) or '0.0'}}};",
            f"#define CTL_FIXED {0 if law.parametric else 1}", f"#define CTL_DESIGN_REF {c_double(law.ref0)}",
            f"#define CTL_NPLAN {nplan}", f"#define CTL_NPROBLEM {len(problem)}",
            f"#define CTL_DESIGN_FAILED {c_string(f'{CareError.__name__}: {NO_SOLUTION}')}",
            '#include "mw_controller.h"', ""]
    return out


def loop_connections() -> dict[tuple[str, str], tuple[str, str]]:
    """The couplings of ``plant_<kind>.ssp`` that the loop FMU makes inside: each connected input
    (part, name) -> the output (part, name) that feeds it."""
    links = {(sig.CONTROLLER, n): (sig.PLANT, m) for m, n in zip(sig.MEASURED_NAMES, sig.STATE_NAMES)}
    links[(sig.PLANT, sig.TORQUE.name)] = (sig.CONTROLLER, sig.TORQUE.name)
    return links


def loop_variables(kind: str, fmi: str = "2.0", registry: Any = None) -> list[tuple[str, str, Var]]:
    """The loop FMU's variables in value-reference order as (part, name in the part, variable named
    ``<part>.<name>``): the plant's, then the controller's, without the connected inputs (the
    plant's torque is the controller's output, the controller's measurements are the plant's
    ``*_meas``); FMI 3.0: ``time`` last.  The dependencies are the loop's: an output that depended
    on a connected input depends on what that input's source depends on."""
    links = loop_connections()
    parts = {sig.PLANT: variables(PLANT), sig.CONTROLLER: variables(kind, registry)}
    own = {(p, v.name): v for p, vs in parts.items() for v in vs}

    def knowns(part: str, names: Sequence[str], initial: bool) -> tuple[str, ...]:
        out: list[str] = []
        for n in names:
            if (part, n) in links:  # through the connection to its source's own dependencies
                sp, sn = links[part, n]
                src = own[sp, sn]
                out += knowns(sp, src.initial_depends_on if initial else src.depends_on, initial)
            else:
                out.append(f"{part}.{n}")
        return tuple(dict.fromkeys(out))

    rows = []
    for part, vs in parts.items():
        for v in vs:
            if (part, v.name) in links:
                continue
            rows.append((part, v.name, replace(v, name=f"{part}.{v.name}",
                                               depends_on=knowns(part, v.depends_on, False),
                                               initial_depends_on=knowns(part, v.initial_depends_on, True))))
    if fmi == "3.0":
        rows.append(("", TIME.name, TIME))
    return rows


def loop_index(rows: Sequence[tuple[str, str, Var]], part: str) -> dict[str, int]:
    """Where each variable of ``part`` is in the loop's value table, the connected inputs at their
    sources' places (the plant reads its torque where the controller writes it)."""
    at = {(p, n): i for i, (p, n, _) in enumerate(rows)}
    index = {n: i for (p, n), i in at.items() if p == part}
    for (p, n), src in loop_connections().items():
        if p == part:
            index[n] = at[src]
    return index


MODEL_H = Path(__file__).resolve().parent / "c" / "mw_model.h"


def max_variables() -> int:
    """MW_MAXV of ``c/mw_model.h``: the values one standalone FMU's state holds."""
    return int(re.search(r"#define MW_MAXV (\d+)", MODEL_H.read_text()).group(1))


def step_functions() -> tuple[str, ...]:
    """The functions ``mw_model.h`` declares for the step logic (mw_plant.h, mw_controller.h) to
    define: each part of a loop model defines them under its own prefix, mw_loop.h once."""
    text = MODEL_H.read_text()
    block = text[text.index("through mw_plant.h or mw_controller.h"):]
    block = block[:block.index("mw_hash")]
    return tuple(re.findall(r"^\w[\w\s*]*?\b(mw_\w+)\(", block, re.M))


LOOP_PARTS = {sig.PLANT: "mw_plant", sig.CONTROLLER: "mw_ctl"}
"""The prefix each part's step-logic functions (mw_reset, mw_initialize, ...) get in a loop model."""


def _renamed(prefix: str, body: list[str]) -> list[str]:
    """``body`` with the step logic's functions renamed ``<prefix>_reset`` ...: two parts' step
    logic in one model file (mw_loop.h calls them)."""
    functions = step_functions()
    define = [f"#define {f} {prefix}_{f[3:]}" for f in functions]
    return [*define, *body, *(f"#undef {f}" for f in functions), ""]


def loop_source(rec: ControllerRecord, model: str, token: str, fmi: str = "2.0", registry: Any = None
                ) -> ModelSource:
    """The model file of the closed loop of ``rec`` as one FMU: the plant's and the controller's
    traced functions and step logic over one value table, coupled by ``mw_loop.h`` as the master
    couples ``plant_<kind>.ssp``; raises :class:`Untraceable`."""
    law = _trace_law(rec, registry)
    rows = loop_variables(rec.kind, fmi, registry)
    vars_ = [v for _, _, v in rows]
    if len(vars_) > max_variables():
        raise Untraceable(f"plant + {rec.kind} have {len(vars_)} variables, more than the {max_variables()} one "
                          "standalone FMU's state holds (MW_MAXV in standalone/c/mw_model.h)")
    specs = {v.name: s for p, n, v in rows if (s := (SPECS if p == sig.PLANT else controller_specs(rec)).get(n))}
    constants = tuple(f"{sig.CONTROLLER}.{n}" for n in controller_constants(rec, law, registry))
    plant_ix, ctl_ix = loop_index(rows, sig.PLANT), loop_index(rows, sig.CONTROLLER)
    out = [f"/* Generated by mwip_fmi.fmu.standalone from the core (loop: plant + {rec.kind}); do not edit. */",
           "#include <math.h>", '#include "mw_model.h"', '#include "mw_math.h"', "",
           "/* the plant's variables in the loop's value table (its torque is the controller's) */",
           "enum {", *(f"    IX_{n} = {i}," for n, i in plant_ix.items()), "};", "",
           f"const char MW_TOKEN[] = {c_string(token)};", f"const char MW_MODEL_NAME[] = {c_string(model)};",
           f"const int MW_NVARS = {len(vars_)};",
           "const mw_var MW_VARS[] = {", *var_table(vars_, specs, constants), "};",
           f"typedef char mw_table_fits[{len(vars_)} <= MW_MAXV ? 1 : -1]; /* both parts' values in one state */", ""]
    out += _renamed(LOOP_PARTS[sig.PLANT], plant_body(plant_ix))
    out += _renamed(LOOP_PARTS[sig.CONTROLLER], controller_body(rec, law, ctl_ix, lambda n: str(ctl_ix[n])))
    out += ['#include "mw_loop.h"', ""]
    return ModelSource(rec.kind, "\n".join(out), PARAMETRIC if law.parametric else FIXED,
                       f"plant + {rec.kind}: {controller_note(law, constants)}", constants)
