"""Forward-mode derivatives in C, generated from the trace: the C twin of
:meth:`mwip_fmi.core.trace.Tape.jvp`.

:func:`c_jvp_lines` writes, after a record's value statements (:meth:`Tape.c_lines`), one
tangent statement per operation that depends on a seeded input: the chain rule of that
operation (:data:`TANGENT_C`, the same rules and the same order of floating-point operations as
:data:`mwip_fmi.core.trace.TANGENTS`), for one direction.  A tangent that is zero by structure
(a constant, an input not seeded, a comparison) is left out, so the code has no term ``0 * x``.
No finite differences and no hand-written derivative: the plant's ``plant_jvp``
(:func:`plant_jvp`) is the traced right-hand side :func:`mwip_fmi.core.dynamics.derivative`
and the traced outputs (:func:`mwip_fmi.core.plant.measure`, ``Plant.distance``), differentiated.

The tangents use plain libm (``cos``, ``log``, ``pow``): the value statements already set
``err`` where Python raises, and the FMI layer refuses a tangent that is not finite.
"""
from __future__ import annotations

import re
from types import SimpleNamespace
from typing import Callable, Optional, Sequence

from ...core import signals as sig
from ...core.dynamics import derivative
from ...core.plant import Plant, measure
from ...core.trace import OPS, Tape, trace_derivative

T = Optional[str]  # a tangent's C expression, None where it is zero by structure


def _plus(x: T, y: T) -> T:
    return y if x is None else x if y is None else f"({x} + {y})"


def _minus(x: T, y: T) -> T:
    return x if y is None else f"(-{y})" if x is None else f"({x} - {y})"


def _times(c: str, d: T) -> T:
    return None if d is None else f"({c} * {d})"


def _over(d: T, c: str) -> T:
    return None if d is None else f"({d} / {c})"


def _pick(cond: str, x: T, y: T) -> T:
    return None if x is None and y is None else f"({cond} ? {x or '0.0'} : {y or '0.0'})"


def _zero(*_: object) -> T:
    return None


Rule = Callable[..., T]
TANGENT_C: dict[str, Rule] = {
    # key: (result, operand values..., operand tangents...) -> the result's tangent in C
    "add": lambda r, a, b, da, db: _plus(da, db),
    "sub": lambda r, a, b, da, db: _minus(da, db),
    "mul": lambda r, a, b, da, db: _plus(_times(b, da), _times(a, db)),
    "div": lambda r, a, b, da, db: _over(_minus(da, _times(r, db)), b),
    "pow": lambda r, a, b, da, db: _plus(_times(f"({b} * pow({a}, ({b} - 1.0)))", da),
                                         _times(f"({r} * log({a}))", db)),
    "neg": lambda r, a, da: None if da is None else f"(-{da})",
    "abs": lambda r, a, da: _times(f"copysign(1.0, {a})", da),
    **{k: _zero for k in ("lt", "le", "gt", "ge", "not", "isfinite")},
    # the operand the C value picks (OPS: `a != 0 ? b : a` and `a != 0 ? a : b`)
    "and": lambda r, a, b, da, db: _pick(f"{a} != 0.0", db, da),
    "or": lambda r, a, b, da, db: _pick(f"{a} != 0.0", da, db),
    "clip": lambda r, a, lo, hi, da, dlo, dhi: (
        None if da is None and dlo is None and dhi is None
        else f"({a} > {hi} ? {dhi or '0.0'} : ({a} < {lo} ? {dlo or '0.0'} : {da or '0.0'}))"),
    "sin": lambda r, a, da: _times(f"cos({a})", da),
    "cos": lambda r, a, da: _times(f"(-sin({a}))", da),
    "tan": lambda r, a, da: _times(f"(1.0 + {r} * {r})", da),
    "exp": lambda r, a, da: _times(r, da),
    "sqrt": lambda r, a, da: _over(da, f"(2.0 * {r})"),
    "tanh": lambda r, a, da: _times(f"(1.0 - {r} * {r})", da),
    "atan": lambda r, a, da: _over(da, f"(1.0 + {a} * {a})"),
    "asin": lambda r, a, da: _over(da, f"sqrt(1.0 - {a} * {a})"),
    "atan2": lambda r, y, x, dy, dx: _over(_minus(_times(x, dy), _times(y, dx)), f"({x} * {x} + {y} * {y})"),
    "max": lambda r, a, b, da, db: _pick(f"({a} >= {b} || {a} != {a})", da, db),
    "min": lambda r, a, b, da, db: _pick(f"({a} <= {b} || {a} != {a})", da, db),
}
"""Each operation's tangent in C: the chain rule of :data:`mwip_fmi.core.trace.TANGENTS`."""

if set(TANGENT_C) != set(OPS):  # a new operation of the tracer needs its rule here
    raise ImportError(f"jvp.TANGENT_C lacks {sorted(set(OPS) - set(TANGENT_C))}")


def c_jvp_lines(tape: Tape, rename: Callable[[str], str], seeded: Callable[[str], T], results: Sequence[str],
                values: Sequence[str] = ()) -> tuple[list[str], dict[str, str]]:
    """The statements of one direction's tangents of ``results``, with ``seeded(input)`` the C
    expression of an input's tangent (None: zero), after the value statements they read and those
    of ``values``; returns the statements and {result: its tangent's C expression ("0.0" if zero)}."""
    def c(name: str) -> str:
        return {"True": "1.0", "False": "0.0"}.get(name) or rename(name)

    live = set(results)
    for name, _, args in reversed(tape.ops):
        if name in live:
            live.update(args)
    tangent: dict[str, T] = {}
    lines, read = [], set(values)

    def tan_of(name: str) -> T:
        if name in tangent:
            return tangent[name]
        if name.startswith(f"{tape.prefix}[") or name in ("True", "False"):
            return None
        return seeded(name)

    for name, key, args in tape.ops:
        if name not in live:
            continue
        d = TANGENT_C[key](name, *map(c, args), *map(tan_of, args))
        if d is not None:
            lines.append(f"const double d_{name} = {d};")
            read.update(v for v in (name, *args) if re.search(rf"(?<!\w){re.escape(c(v))}(?![\w\[])", d))
            d = f"d_{name}"
        tangent[name] = d
    return tape.c_lines(rename, sorted(read)) + lines, {r: tan_of(r) or "0.0" for r in results}


STATE_IN = ("q0", "q1", "q2", "q3")
OUTPUTS = (*sig.STATE_NAMES, *sig.MEASURED_NAMES, "distance", "tau1")
"""The plant's Real outputs ``plant_jvp`` differentiates, in this order (``dy[i]``)."""


def trace_plant_outputs(plant_names: Sequence[str], tape: Tape) -> tuple[list[str], list[str]]:
    """Record dq/dt (:func:`trace_derivative`) and the Real outputs of :data:`OUTPUTS` at a state:
    the state, the measurement with the held noise ``n0..n2``, the distance r (th_w - th_w0)
    (``Plant.distance``, raw ``r`` and ``th_w0`` as inputs) and the body torque ``tau1`` (the
    input itself: the plant adds ``tau_ext`` to it, ``Plant.step``).  Returns their names."""
    f = trace_derivative(derivative, plant_names, tape)
    q = tape.inputs(*STATE_IN)
    y = [tape.operand(v) for v in measure(tuple(q), tape.inputs("n0", "n1", "n2"))]
    me = SimpleNamespace(params=SimpleNamespace(r=tape.inputs("r")[0]), q=q, th_w0=tape.inputs("th_w0")[0])
    distance = tape.operand(Plant.distance.fget(me))  # type: ignore[attr-defined]
    return f, [*STATE_IN, *y, distance, "tau1"]


def plant_jvp(plant_names: Sequence[str], function: Callable[..., list[str]]) -> list[str]:
    """The C function ``plant_jvp``: dq/dt (``f``), its tangent ``df`` and the outputs' ``dy``
    (:data:`OUTPUTS`) at the state ``q``, torques ``tau``, ``tau1``, held noise ``n``, raw ``r``
    and ``th_w0``, along the direction (``dq``, ``dtau``, ``dtau1``); returns ``err`` (non-zero
    where Python raises).  ``function`` wraps the statements (generate._function)."""
    tape = Tape("cj")
    f, y = trace_plant_outputs(plant_names, tape)
    names = {**{f"p_{k}": f"pp[{i}]" for i, k in enumerate(plant_names)},
             **{q: f"q[{i}]" for i, q in enumerate(STATE_IN)}, **{f"n{i}": f"n[{i}]" for i in range(3)}}
    seeds = {**{q: f"dq[{i}]" for i, q in enumerate(STATE_IN)}, "tau": "dtau", "tau1": "dtau1"}
    lines, d = c_jvp_lines(tape, lambda n: names.get(n, n), seeds.get, [*f, *y], values=f)
    body = [*(f"f[{i}] = {names.get(v, v)};" for i, v in enumerate(f)),
            *(f"df[{i}] = {d[v]};" for i, v in enumerate(f)),
            *(f"dy[{i}] = {d[v]};" for i, v in enumerate(y)), "return err;"]
    return function("static int plant_jvp(const double *pp, const double *q, double tau, double tau1, "
                    "const double *n, double r, double th_w0, const double *dq, double dtau, double dtau1, "
                    "double *f, double *df, double *dy)", tape, lines, body, "CJ")
