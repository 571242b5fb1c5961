"""A compiled closed-loop step generated from the core's own functions (batch engine, issue 15).

The core is traced, not restated: :func:`mwip_fmi.dynamics.rk4_step`, the controller's own
``output`` and :func:`mwip_fmi.plant.upright` are called once with symbolic values (:class:`Sym`)
in place of the state, the noise, the per-run plant parameters and the controller memory.
Every arithmetic operation they perform is recorded in order; every plain number they use
(gains, the nominal model, 2.0 of RK4) becomes a slot of a constant vector.  The record is
emitted as one loop over runs and compiled with numba (``pip install 'mwip-fmi[batch]'``).
The emitted code performs the same IEEE operations in the same order as the scalar core
(``math.sin``/``math.cos`` of the C library, no fast-math, numpy's division rules), so a run
equals its reference run (tests: 1e-12; measured 0.0 on x86-64).

Only the structure of the loop is compiled; the numbers are arguments, so a new gain set, body
mass or slope reuses the compiled step.  Compiled steps are cached on disk
(``$MWIP_FMI_CACHE``, else ``$XDG_CACHE_HOME/mwip-fmi``, else ``~/.cache/mwip-fmi``).

A controller whose ``output`` branches on a measured value, or calls a function the tracer does
not know, cannot be traced: :class:`TraceError` says why, and the batch engine then steps the
runs with numpy (:mod:`mwip_fmi.batch`).
"""
from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Sequence

import numpy as np

INSTALL = "pip install 'mwip-fmi[batch]'"
"""How to get the compiled step (numba is an optional extra)."""
ENV = "MWIP_FMI_BATCH_KERNEL"
"""Environment variable choosing the batch engine's stepper: auto (default), numba or numpy."""
KERNELS = ("auto", "numba", "numpy")


class TraceError(TypeError):
    """The core cannot be traced into a compiled step (names the operation)."""


class KernelUnavailable(RuntimeError):
    """The compiled step was asked for but cannot be had (names what is missing)."""


class Tape:
    """The operations recorded while tracing, and the constants they used."""

    def __init__(self, consts: str) -> None:
        self.lines: list[str] = []
        self.consts: list[float] = []
        self.prefix = consts  # the name of the constant vector in the generated code

    def const(self, v: Any) -> str:
        if isinstance(v, (bool, np.bool_)):
            return "True" if v else "False"
        if isinstance(v, (int, float, np.integer, np.floating)):
            self.consts.append(float(v))
            return f"{self.prefix}[{len(self.consts) - 1}]"
        raise TraceError(f"cannot trace an operation on {type(v).__name__} {v!r}")

    def operand(self, v: Any) -> str:
        return v.name if isinstance(v, Sym) else self.const(v)

    def emit(self, expr: str) -> Sym:
        name = f"v{len(self.lines)}"
        self.lines.append(f"{name} = {expr}")
        return Sym(self, name)

    def inputs(self, *names: str) -> list[Sym]:
        return [Sym(self, n) for n in names]


_UNARY = {np.sin: "math.sin({})", np.cos: "math.cos({})", np.tan: "math.tan({})", np.exp: "math.exp({})",
          np.sqrt: "math.sqrt({})", np.tanh: "math.tanh({})", np.arctan: "math.atan({})",
          np.absolute: "abs({})", np.negative: "(-{})", np.isfinite: "math.isfinite({})",
          np.logical_not: "(not {})"}
_BINARY = {np.add: "({} + {})", np.subtract: "({} - {})", np.multiply: "({} * {})", np.true_divide: "({} / {})",
           np.arctan2: "math.atan2({}, {})", np.logical_and: "({} and {})", np.logical_or: "({} or {})",
           np.less: "({} < {})", np.less_equal: "({} <= {})", np.greater: "({} > {})",
           np.greater_equal: "({} >= {})",
           # numpy's rules: NaN wins
           np.maximum: "({0} if ({0} >= {1} or {0} != {0}) else {1})",
           np.minimum: "({0} if ({0} <= {1} or {0} != {0}) else {1})"}


class Sym:
    """A traced value: arithmetic on it records an operation on its :class:`Tape`."""

    __array_priority__ = 1000

    def __init__(self, tape: Tape, name: str) -> None:
        self.tape, self.name = tape, name

    def _op(self, fmt: str, *args: Any) -> Sym:
        return self.tape.emit(fmt.format(*(self.tape.operand(a) for a in args)))

    def __add__(self, o): return self._op("({} + {})", self, o)
    def __radd__(self, o): return self._op("({} + {})", o, self)
    def __sub__(self, o): return self._op("({} - {})", self, o)
    def __rsub__(self, o): return self._op("({} - {})", o, self)
    def __mul__(self, o): return self._op("({} * {})", self, o)
    def __rmul__(self, o): return self._op("({} * {})", o, self)
    def __truediv__(self, o): return self._op("({} / {})", self, o)
    def __rtruediv__(self, o): return self._op("({} / {})", o, self)
    def __pow__(self, o): return self._op("({} ** {})", self, o)
    def __rpow__(self, o): return self._op("({} ** {})", o, self)
    def __neg__(self): return self._op("(-{})", self)
    def __pos__(self): return self
    def __abs__(self): return self._op("abs({})", self)
    def __lt__(self, o): return self._op("({} < {})", self, o)
    def __le__(self, o): return self._op("({} <= {})", self, o)
    def __gt__(self, o): return self._op("({} > {})", self, o)
    def __ge__(self, o): return self._op("({} >= {})", self, o)
    def __and__(self, o): return self._op("({} and {})", self, o)
    def __rand__(self, o): return self._op("({} and {})", o, self)
    def __or__(self, o): return self._op("({} or {})", self, o)
    def __ror__(self, o): return self._op("({} or {})", o, self)
    def __invert__(self): return self._op("(not {})", self)

    def clip(self, lo: Any, hi: Any) -> Sym:
        """np.clip: NaN stays NaN, as numpy's."""
        return self._op("({2} if {0} > {2} else ({1} if {0} < {1} else {0}))", self, lo, hi)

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


def trace_control(controller: Any, measure: Callable[..., Any], ref: float, tape: Tape) -> str:
    """Record ``controller.output`` at the measurement ``measure(q, n)``; the name of tau.

    The controller memory (``controller.memory()``, e.g. SMC2's th_w_ref) is traced as inputs
    ``mem[i]`` and restored afterwards."""
    memory = controller.memory()
    for key, v in memory.items():
        if not isinstance(v, (int, float)) or getattr(controller, key, None) != v:
            raise TraceError(f"controller memory {key!r} is not a number held as an attribute of the controller")
    q, n = tape.inputs("q0", "q1", "q2", "q3"), tape.inputs("n0", "n1", "n2")
    try:
        for i, key in enumerate(memory):
            setattr(controller, key, Sym(tape, f"mem[{i}]"))
        tau = controller.output(Sym(tape, "t"), measure(q, n), ref)[0]
    finally:
        for key, v in memory.items():
            setattr(controller, key, v)
    return tape.operand(tau)


def trace_substep(rk4: Callable[..., Any], upright: Callable[[Any], Any], plant_names: Sequence[str],
                  tape: Tape) -> tuple[list[str], str]:
    """Record one RK4 substep and the fall test after it; the names of the new state and of "upright"."""
    P = SimpleNamespace(**{k: Sym(tape, f"p_{k}") for k in plant_names})
    q = tuple(tape.inputs("q0", "q1", "q2", "q3"))
    new = rk4(P, q, Sym(tape, "dt"), Sym(tape, "tau"), Sym(tape, "tau1_r"))
    return [tape.operand(v) for v in new], tape.operand(upright(tuple(new)))


_TEMPLATE = '''\
"""Generated by mwip_fmi.kernel from the core's functions; do not edit (regenerated by hash)."""
import math

import numba


@numba.njit(cache={cache}, nogil=True, error_model="numpy", boundscheck=False)
def step(Q, N, tau1, PP, t, mem, cc, cs, dt, substeps, status, sub, tau_out):
    """One communication step of every run: controller, then ``substeps`` RK4 substeps."""
    for r in range(Q.shape[1]):
        q0, q1, q2, q3 = Q[0, r], Q[1, r], Q[2, r], Q[3, r]
        n0, n1, n2 = N[0, r], N[1, r], N[2, r]
{control}
        tau = {tau}
        tau_out[r] = tau
        if not math.isfinite(tau):
            status[r] = 2
            continue
{params}
        tau1_r = tau1[r]
        for i in range(substeps):
{substep}
            q0, q1, q2, q3 = {new}
            if not {ok}:
                status[r] = 1
                sub[r] = i
                break
        Q[0, r], Q[1, r], Q[2, r], Q[3, r] = q0, q1, q2, q3
'''


def _indent(lines: list[str], n: int) -> str:
    return "\n".join(" " * n + line for line in lines) or " " * n + "pass"


def generate(controller: Any, measure: Callable[..., Any], ref: float, rk4: Callable[..., Any],
             upright: Callable[[Any], Any], plant_names: Sequence[str], cache: bool = True
             ) -> tuple[str, np.ndarray, np.ndarray]:
    """Source of the step for ``controller``, and its two constant vectors (control, substep)."""
    ctl, sst = Tape("cc"), Tape("cs")
    tau = trace_control(controller, measure, ref, ctl)
    new, ok = trace_substep(rk4, upright, plant_names, sst)
    params = [f"p_{k} = PP[{i}, r]" for i, k in enumerate(plant_names)]
    src = _TEMPLATE.format(cache=cache, control=_indent(ctl.lines, 8), tau=tau, params=_indent(params, 8),
                           substep=_indent(sst.lines, 12), new=", ".join(new), ok=ok)
    return src, np.array(ctl.consts, dtype=np.float64), np.array(sst.consts, dtype=np.float64)


def cache_dir() -> Path:
    base = os.environ.get("MWIP_FMI_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "mwip-fmi")
    return Path(base) / "kernels"


_COMPILED: dict[str, Callable[..., Any]] = {}


def compile_step(src: str) -> Callable[..., Any]:
    """The compiled ``step`` of ``src`` (once per process; on disk across processes)."""
    key = hashlib.sha256(src.encode()).hexdigest()[:16]
    if key in _COMPILED:
        return _COMPILED[key]
    try:
        import numba  # noqa: F401
    except ImportError as e:
        raise KernelUnavailable(f"the compiled batch step needs numba ({INSTALL})") from e
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=folder, delete=True)
        probe.close()
    except OSError:  # no writable cache: compile in a private folder, for this process only
        folder = Path(tempfile.mkdtemp(prefix="mwip-fmi-kernels-"))
        src = src.replace("cache=True", "cache=False")
    path = folder / f"mwip_step_{key}.py"
    if not (path.is_file() and path.read_text() == src):
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".py.tmp")
        with os.fdopen(fd, "w") as f:
            f.write(src)
        os.replace(tmp, path)  # atomic: workers compiling the same step side by side see whole files
    spec = importlib.util.spec_from_file_location(f"mwip_step_{key}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's disk cache finds the step's globals by module name
    spec.loader.exec_module(module)
    try:  # compile now, on no runs, with the argument types of mwip_fmi.batch (one compiled version)
        f, i = np.empty((0, 0)), np.empty(0)
        module.step(f, f, i, f, 0.0, i, i, i, 1e-3, 1, np.empty(0, np.int8), np.empty(0, np.int32), i)
    except Exception as e:  # noqa: BLE001 - a numba error is a generator bug: say so, let the caller fall back
        raise KernelUnavailable(f"numba could not compile the generated step {path.name}: "
                                f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from e
    _COMPILED[key] = module.step
    return module.step


def requested(kernel: str | None = None) -> str:
    """The stepper asked for: ``kernel``, else $MWIP_FMI_BATCH_KERNEL, else "auto"."""
    k = kernel or os.environ.get(ENV) or "auto"
    if k not in KERNELS:
        raise ValueError(f"batch kernel {k!r} ({ENV}): choose one of {', '.join(KERNELS)}")
    return k


def choice(kernel: str | None = None) -> str:
    """The stepper to use: :func:`requested`, with auto meaning numba when it is installed."""
    k = requested(kernel)
    if k == "auto":
        return "numba" if numba_available() else "numpy"
    return k


def numba_available() -> bool:
    """numba importable here (the batch extra)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True
