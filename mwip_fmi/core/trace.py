"""The tracer: the core's own functions run once on symbolic values, recording every arithmetic
operation they perform, in order, and turning every plain number into a constant slot.

:func:`trace_control` records a controller's ``output`` (and its memory, such as SMC2's th_w_ref);
:func:`trace_substep` records one RK4 substep of :func:`mwip_fmi.core.dynamics.rk4_step` and the
fall test after it.  The record is code over named values (``v0 = (q0 * cc[3])``), from which
the batch engine makes its compiled step (:mod:`mwip_fmi.studies.kernel`).  A controller whose
``output`` branches on a measured value, or calls a function the tracer does not know, cannot be
traced: :class:`TraceError` says why.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from types import SimpleNamespace
from typing import Any, Callable, Iterator, Sequence

import numpy as np


class TraceError(TypeError):
    """The core cannot be traced into a compiled step (names the operation)."""


class Tape:
    """The operations recorded while tracing, and the constants they used.

    Each operation is kept as a structure (its name, an operation key of :data:`OPS`, its
    operands), from which :attr:`lines` writes Python (the batch engine's numba step) and
    :meth:`c_lines` writes C (the standalone FMUs): the same operations in the same order."""

    def __init__(self, consts: str, row: str | None = None) -> None:
        self.ops: list[tuple[str, str, tuple[str, ...]]] = []
        self.lines: list[str] = []
        self.consts: list[float] = []
        self.prefix = consts  # the name of the constant vector in the generated code
        self.row = row  # with a row index: one column of constants per run (``cc[i, r]``)

    def const(self, v: Any) -> str:
        if isinstance(v, (bool, np.bool_)):
            return "True" if v else "False"
        if isinstance(v, (int, float, np.integer, np.floating)):
            self.consts.append(float(v))
            i = len(self.consts) - 1
            return f"{self.prefix}[{i}]" if self.row is None else f"{self.prefix}[{i}, {self.row}]"
        raise TraceError(f"cannot trace an operation on {type(v).__name__} {v!r}")

    def operand(self, v: Any) -> str:
        return v.name if isinstance(v, Sym) else self.const(v)

    def emit(self, key: str, operands: Sequence[str]) -> Sym:
        name = f"v{len(self.lines)}"
        self.ops.append((name, key, tuple(operands)))
        self.lines.append(f"{name} = {OPS[key][0].format(*operands)}")
        return Sym(self, name)

    def inputs(self, *names: str) -> list[Sym]:
        return [Sym(self, n) for n in names]

    def c_lines(self, rename: Callable[[str], str] = lambda n: n, results: Sequence[str] | None = None) -> list[str]:
        """The record as C statements over doubles (``rename`` maps input names to C names); with
        ``results``, only the operations they depend on.

        Where Python raises (math.sin(inf), a division by zero, an overflowing power, math.asin
        outside (-1, 1) as the core's equilibria check it), the C sets ``err`` instead, so that
        the caller can refuse the step as the Python FMU does."""
        def c(operand: str) -> str:
            return {"True": "1.0", "False": "0.0"}.get(operand) or rename(operand)
        live = set(results) if results is not None else {name for name, _, _ in self.ops}
        for name, _, args in reversed(self.ops):
            if name in live:
                live.update(args)
        return [f"const double {name} = {OPS[key][1].format(*map(c, args))};"
                for name, key, args in self.ops if name in live]


    def jvp(self, values: dict[str, float], seeds: dict[str, Sequence[float]], results: Sequence[str]
            ) -> tuple[list[float], np.ndarray]:
        """Forward-mode differentiation of the record: the ``results`` at the inputs ``values``
        and their directional derivatives along ``seeds`` ({input: its tangent, one entry per
        direction}; an input not seeded has tangent 0), exact (the chain rule on each recorded
        operation, :data:`TANGENTS`), not finite differences.  Returns the values and an array
        (len(results), directions).  A comparison, ``not`` or ``isfinite`` has derivative 0;
        ``and``/``or``/``clip``/``max``/``min`` carry the chosen operand's."""
        n = len(next(iter(seeds.values()))) if seeds else 0
        zero = np.zeros(n)
        val: dict[str, float] = {"True": 1.0, "False": 0.0}
        tan: dict[str, np.ndarray] = {}

        def get(name: str) -> tuple[float, np.ndarray]:
            if name.startswith(f"{self.prefix}["):
                return self.consts[int(name[len(self.prefix) + 1:-1])], zero
            if name not in val:
                if name not in values:
                    raise KeyError(f"no value for the traced input {name!r}")
                val[name] = float(values[name])
            return val[name], tan.get(name, np.asarray(seeds.get(name, zero), dtype=float))

        for name, key, args in self.ops:
            xs = [get(a) for a in args]
            v = EVAL[key](*(x for x, _ in xs))
            val[name] = v
            tan[name] = TANGENTS[key](v, *xs)
        out = [get(r) for r in results]
        return [v for v, _ in out], np.array([t for _, t in out]).reshape(len(results), n)


OPS: dict[str, tuple[str, str]] = {
    # key: (Python, C); the Python forms are those the batch engine's numba step was written in
    "add": ("({} + {})", "({} + {})"), "sub": ("({} - {})", "({} - {})"), "mul": ("({} * {})", "({} * {})"),
    "div": ("({} / {})", "mw_div({}, {}, &err)"), "pow": ("({} ** {})", "mw_pow({}, {}, &err)"),
    "neg": ("(-{})", "(-{})"), "abs": ("abs({})", "fabs({})"),
    "lt": ("({} < {})", "(double)({} < {})"), "le": ("({} <= {})", "(double)({} <= {})"),
    "gt": ("({} > {})", "(double)({} > {})"), "ge": ("({} >= {})", "(double)({} >= {})"),
    # Python's `and`/`or` return an operand, not a bool
    "and": ("({} and {})", "({0} != 0.0 ? {1} : {0})"), "or": ("({} or {})", "({0} != 0.0 ? {0} : {1})"),
    "not": ("(not {})", "(double)({} == 0.0)"),
    "clip": ("({2} if {0} > {2} else ({1} if {0} < {1} else {0}))", "({0} > {2} ? {2} : ({0} < {1} ? {1} : {0}))"),
    "sin": ("math.sin({})", "mw_sin({}, &err)"), "cos": ("math.cos({})", "mw_cos({}, &err)"),
    "tan": ("math.tan({})", "mw_tan({}, &err)"), "exp": ("math.exp({})", "mw_exp({}, &err)"),
    "sqrt": ("math.sqrt({})", "mw_sqrt({}, &err)"), "tanh": ("math.tanh({})", "tanh({})"),
    "atan": ("math.atan({})", "atan({})"), "asin": ("math.asin({})", "mw_asin({}, &err)"),
    "isfinite": ("math.isfinite({})", "(double)isfinite({})"),
    "atan2": ("math.atan2({}, {})", "atan2({}, {})"),
    # numpy's rules: NaN wins
    "max": ("({0} if ({0} >= {1} or {0} != {0}) else {1})", "(({0} >= {1} || {0} != {0}) ? {0} : {1})"),
    "min": ("({0} if ({0} <= {1} or {0} != {0}) else {1})", "(({0} <= {1} || {0} != {0}) ? {0} : {1})"),
}
"""Every operation the tracer records: its Python and its C form."""

def _chosen(pick: bool, a: tuple[float, np.ndarray], b: tuple[float, np.ndarray]) -> np.ndarray:
    return a[1] if pick else b[1]


EVAL: dict[str, Callable[..., float]] = {
    # the values, as the Python forms of OPS compute them
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b, "div": lambda a, b: a / b,
    "pow": lambda a, b: a ** b, "neg": lambda a: -a, "abs": abs,
    "lt": lambda a, b: float(a < b), "le": lambda a, b: float(a <= b), "gt": lambda a, b: float(a > b),
    "ge": lambda a, b: float(a >= b), "and": lambda a, b: b if a != 0.0 else a, "or": lambda a, b: a if a != 0.0 else b,
    "not": lambda a: float(a == 0.0), "clip": lambda a, lo, hi: hi if a > hi else (lo if a < lo else a),
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp, "sqrt": math.sqrt, "tanh": math.tanh,
    "atan": math.atan, "asin": math.asin, "isfinite": lambda a: float(math.isfinite(a)), "atan2": math.atan2,
    "max": lambda a, b: a if (a >= b or a != a) else b, "min": lambda a, b: a if (a <= b or a != a) else b,
}
"""Each operation's value on floats."""

_Z = 0.0
TANGENTS: dict[str, Callable[..., np.ndarray]] = {
    # (result, (a, da), (b, db), ...) -> d result: the chain rule of each operation
    "add": lambda r, a, b: a[1] + b[1], "sub": lambda r, a, b: a[1] - b[1],
    "mul": lambda r, a, b: a[1] * b[0] + a[0] * b[1], "div": lambda r, a, b: (a[1] - r * b[1]) / b[0],
    "pow": lambda r, a, b: (b[0] * a[0] ** (b[0] - 1.0) * a[1]
                            + (r * math.log(a[0]) * b[1] if np.any(b[1]) else _Z)),
    "neg": lambda r, a: -a[1], "abs": lambda r, a: math.copysign(1.0, a[0]) * a[1],
    **{k: (lambda r, *xs: xs[0][1] * 0.0) for k in ("lt", "le", "gt", "ge", "not", "isfinite")},
    "and": lambda r, a, b: _chosen(a[0] == 0.0, a, b), "or": lambda r, a, b: _chosen(a[0] != 0.0, a, b),
    "clip": lambda r, a, lo, hi: hi[1] if a[0] > hi[0] else (lo[1] if a[0] < lo[0] else a[1]),
    "sin": lambda r, a: math.cos(a[0]) * a[1], "cos": lambda r, a: -math.sin(a[0]) * a[1],
    "tan": lambda r, a: (1.0 + r * r) * a[1], "exp": lambda r, a: r * a[1], "sqrt": lambda r, a: a[1] / (2.0 * r),
    "tanh": lambda r, a: (1.0 - r * r) * a[1], "atan": lambda r, a: a[1] / (1.0 + a[0] * a[0]),
    "asin": lambda r, a: a[1] / math.sqrt(1.0 - a[0] * a[0]),
    "atan2": lambda r, y, x: (x[0] * y[1] - y[0] * x[1]) / (x[0] * x[0] + y[0] * y[0]),
    "max": lambda r, a, b: _chosen(a[0] >= b[0] or a[0] != a[0], a, b),
    "min": lambda r, a, b: _chosen(a[0] <= b[0] or a[0] != a[0], a, b),
}
"""Each operation's derivative (forward mode), beside its value."""

_UNARY = {np.sin: "sin", np.cos: "cos", np.tan: "tan", np.exp: "exp", np.sqrt: "sqrt", np.tanh: "tanh",
          np.arctan: "atan", np.arcsin: "asin", np.absolute: "abs", np.negative: "neg",
          np.isfinite: "isfinite", np.logical_not: "not"}
_BINARY = {np.add: "add", np.subtract: "sub", np.multiply: "mul", np.true_divide: "div", np.arctan2: "atan2",
           np.logical_and: "and", np.logical_or: "or", np.less: "lt", np.less_equal: "le", np.greater: "gt",
           np.greater_equal: "ge", np.maximum: "max", np.minimum: "min"}


class Sym:
    """A traced value: arithmetic on it records an operation on its :class:`Tape`."""

    __array_priority__ = 1000

    def __init__(self, tape: Tape, name: str) -> None:
        self.tape, self.name = tape, name

    def _op(self, key: str, *args: Any) -> Sym:
        return self.tape.emit(key, [self.tape.operand(a) for a in args])

    def __add__(self, o): return self._op("add", self, o)
    def __radd__(self, o): return self._op("add", o, self)
    def __sub__(self, o): return self._op("sub", self, o)
    def __rsub__(self, o): return self._op("sub", o, self)
    def __mul__(self, o): return self._op("mul", self, o)
    def __rmul__(self, o): return self._op("mul", o, self)
    def __truediv__(self, o): return self._op("div", self, o)
    def __rtruediv__(self, o): return self._op("div", o, self)
    def __pow__(self, o): return self._op("pow", self, o)
    def __rpow__(self, o): return self._op("pow", o, self)
    def __neg__(self): return self._op("neg", self)
    def __pos__(self): return self
    def __abs__(self): return self._op("abs", self)
    def __lt__(self, o): return self._op("lt", self, o)
    def __le__(self, o): return self._op("le", self, o)
    def __gt__(self, o): return self._op("gt", self, o)
    def __ge__(self, o): return self._op("ge", self, o)
    def __and__(self, o): return self._op("and", self, o)
    def __rand__(self, o): return self._op("and", o, self)
    def __or__(self, o): return self._op("or", self, o)
    def __ror__(self, o): return self._op("or", o, self)
    def __invert__(self): return self._op("not", self)

    def clip(self, lo: Any, hi: Any) -> Sym:
        """np.clip: NaN stays NaN, as numpy's."""
        return self._op("clip", self, lo, hi)

    def __bool__(self) -> bool:
        raise TraceError("the code branches on a measured or per-run value (an `if` on it)")

    def __float__(self) -> float:
        raise TraceError("the code converts a measured or per-run value to a Python float")

    __index__ = __int__ = __float__  # type: ignore[assignment]

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Sym:
        if method != "__call__" or kwargs:
            raise TraceError(f"cannot trace numpy.{ufunc.__name__}.{method} with {sorted(kwargs)}")
        table = _UNARY if len(inputs) == 1 else _BINARY
        if ufunc not in table:
            raise TraceError(f"cannot trace numpy.{ufunc.__name__}")
        return self._op(table[ufunc], *inputs)

    def __array_function__(self, func: Any, types: Any, args: Any, kwargs: Any) -> Any:
        if func is np.clip and not kwargs and len(args) == 3:
            x, lo, hi = args
            return x.clip(lo, hi) if isinstance(x, Sym) else Sym.clip(self, lo, hi)
        raise TraceError(f"cannot trace numpy.{func.__name__}")


def symbolic(cls: type, tape: Tape, names: Callable[[str], str], fixed: dict[str, Any] | None = None) -> Any:
    """An instance of the parameter dataclass ``cls`` whose fields are traced inputs ``names(field)``
    (not validated: the standalone FMUs check the ranges themselves); ``fixed`` fields stay numbers."""
    from dataclasses import fields

    obj = object.__new__(cls)
    for f in fields(cls):
        value = (fixed or {}).get(f.name)
        object.__setattr__(obj, f.name, value if value is not None else Sym(tape, names(f.name)))
    return obj


@contextmanager
def symbolic_memory(controller: Any, tape: Tape) -> Iterator[list[str]]:
    """The controller memory (``controller.memory()``, e.g. SMC2's th_w_ref) as traced inputs
    ``mem[i]`` while tracing, restored afterwards; yields the memory keys."""
    memory = controller.memory()
    for key, v in memory.items():
        if not isinstance(v, (int, float)) or getattr(controller, key, None) != v:
            raise TraceError(f"controller memory {key!r} is not a number held as an attribute of the controller")
    try:
        for i, key in enumerate(memory):
            setattr(controller, key, Sym(tape, f"mem[{i}]"))
        yield list(memory)
    finally:
        for key, v in memory.items():
            setattr(controller, key, v)


def trace_output(controller: Any, y: Any, ref: Any, tape: Tape) -> tuple[str, str]:
    """Record ``controller.output(t, y, ref)`` (memory traced as ``mem[i]``); the names of tau and
    of the diagnostic."""
    with symbolic_memory(controller, tape):
        tau, diag = controller.output(Sym(tape, "t"), y, ref)[:2]
        return tape.operand(tau), tape.operand(diag)


def trace_advance(controller: Any, ref: Any, tape: Tape) -> list[str]:
    """Record ``controller.advance(h, ref)``: the names of the new memory values, in order."""
    with symbolic_memory(controller, tape) as keys:
        controller.advance(Sym(tape, "h"), ref)
        return [tape.operand(getattr(controller, k)) for k in keys]


def trace_control(controller: Any, measure: Callable[..., Any], ref: float, tape: Tape) -> str:
    """Record ``controller.output`` at the measurement ``measure(q, n)``; the name of tau.

    The controller memory (``controller.memory()``, e.g. SMC2's th_w_ref) is traced as inputs
    ``mem[i]`` and restored afterwards."""
    q, n = tape.inputs("q0", "q1", "q2", "q3"), tape.inputs("n0", "n1", "n2")
    with symbolic_memory(controller, tape):
        tau = controller.output(Sym(tape, "t"), measure(q, n), ref)[0]
    return tape.operand(tau)


def trace_substep(rk4: Callable[..., Any], upright: Callable[[Any], Any], plant_names: Sequence[str],
                  tape: Tape) -> tuple[list[str], str]:
    """Record one RK4 substep and the fall test after it; the names of the new state and of "upright"."""
    P = SimpleNamespace(**{k: Sym(tape, f"p_{k}") for k in plant_names})
    q = tuple(tape.inputs("q0", "q1", "q2", "q3"))
    new = rk4(P, q, Sym(tape, "dt"), Sym(tape, "tau"), Sym(tape, "tau1_r"))
    return [tape.operand(v) for v in new], tape.operand(upright(tuple(new)))



def trace_derivative(derivative: Callable[..., Any], plant_names: Sequence[str], tape: Tape) -> list[str]:
    """Record the right-hand side ``derivative(P, q, tau, tau1)`` (plant parameters ``p_<name>``,
    state ``q0..q3``, inputs ``tau``, ``tau1``); the names of dq/dt."""
    P = SimpleNamespace(**{k: Sym(tape, f"p_{k}") for k in plant_names})
    q = tuple(tape.inputs("q0", "q1", "q2", "q3"))
    return [tape.operand(v) for v in derivative(P, q, Sym(tape, "tau"), Sym(tape, "tau1"))]
