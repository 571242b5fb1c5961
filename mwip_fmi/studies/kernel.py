"""A compiled closed-loop step generated from the core's own functions (the batch engine).

The core is traced, not restated: :func:`mwip_fmi.core.dynamics.rk4_step`, the controller's own
``output`` and :func:`mwip_fmi.core.plant.upright` are called once with symbolic values (:class:`mwip_fmi.core.trace.Sym`)
in place of the state, the noise, the per-run plant parameters and the controller memory.
Every arithmetic operation they perform is recorded in order; every plain number they use
(gains, the nominal model, 2.0 of RK4) becomes a slot of a constant vector.  The record is
emitted inside the batch engine's whole loop (steps, then runs; the rows recorded, falls and
refused torques ended, until a block of noise samples runs out) and compiled with numba
(``pip install 'mwip-fmi[batch]'``): no Python between steps.
The emitted code performs the same IEEE operations in the same order as the scalar core
(``math.sin``/``math.cos`` of the C library, no fast-math, numpy's division rules), so a run
equals its reference run (tests: 1e-12; measured 0.0 on x86-64).

Only the structure of the loop is compiled; the numbers are arguments, so a new gain set, body
mass or slope reuses the compiled step.  Compiled steps are cached on disk
(``$MWIP_FMI_CACHE``, else ``$XDG_CACHE_HOME/mwip-fmi``, else ``~/.cache/mwip-fmi``).

A controller whose ``output`` branches on a measured value, or calls a function the tracer does
not know, cannot be traced: :class:`TraceError` says why, and the batch engine then steps the
runs with numpy (:mod:`mwip_fmi.studies.batch`).
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..core.trace import Tape, trace_control, trace_substep

INSTALL = "pip install 'mwip-fmi[batch]'"
"""How to get the compiled step (numba is an optional extra)."""
ENV = "MWIP_FMI_BATCH_KERNEL"
"""Environment variable choosing the batch engine's stepper: auto (default), numba or numpy."""
KERNELS = ("auto", "numba", "numpy")


class KernelUnavailable(RuntimeError):
    """The compiled step was asked for but cannot be had (names what is missing)."""


_TEMPLATE = (Path(__file__).parent / "templates" / "numba_step.py.tmpl").read_text()
"""The step's source, filled in by :func:`generate`."""


def _indent(lines: list[str], n: int) -> str:
    return "\n".join(" " * n + line for line in lines) or " " * n + "pass"


def generate(controller: Any, measure: Callable[..., Any], ref: float, rk4: Callable[..., Any],
             upright: Callable[[Any], Any], plant_names: Sequence[str], cache: bool = True,
             per_run: bool = False) -> tuple[str, np.ndarray, np.ndarray]:
    """Source of the step for ``controller``, and its two constant vectors (control, substep).

    ``per_run``: the control constants are read per run (``cc[i, r]``, an array of constants x
    runs), so runs of controllers of one structure but different gains or nominal models (one
    source for all) go in one batch (:func:`mwip_fmi.studies.batch.simulate_batch` with a list of
    controllers)."""
    ctl, sst = Tape("cc", row="r" if per_run else None), Tape("cs")
    tau = trace_control(controller, measure, ref, ctl)
    new, ok = trace_substep(rk4, upright, plant_names, sst)
    params = [f"p_{k} = PP[{i}, r]" for i, k in enumerate(plant_names)]
    src = _TEMPLATE.format(cache=cache, control=_indent(ctl.lines, 12), tau=tau, params=_indent(params, 12),
                           substep=_indent(sst.lines, 16), new=", ".join(new), ok=ok)
    return src, np.array(ctl.consts, dtype=np.float64), np.array(sst.consts, dtype=np.float64)


def cache_dir() -> Path:
    base = os.environ.get("MWIP_FMI_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "mwip-fmi")
    return Path(base) / "kernels"


_COMPILED: dict[str, Callable[..., Any]] = {}


def compile_step(src: str, per_run: bool = False) -> Callable[..., Any]:
    """The compiled ``step`` of ``src`` (once per process; on disk across processes); ``per_run``:
    ``src`` was generated with per-run control constants (a 2-D ``cc``)."""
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
    try:  # compile now, on no runs, with the argument types of mwip_fmi.studies.batch (one compiled version)
        f, i, n, b = np.empty((0, 0)), np.empty(0), np.empty(0, np.int64), np.empty(0, np.bool_)
        module.run(f, f, f if per_run else i, i, i, i, f, n, 0, 0, np.empty((0, 3, 0)), n, 0, b, i, i, i, 1e-9, 1e-3,
                   1, 0, 0, n, 0, np.empty(0, np.int8), n, np.empty(0, np.int32), i, f, b, i, i, i, 0, 1.0, i)
    except Exception as e:  # noqa: BLE001 - a numba error is a generator bug: say so, let the caller fall back
        raise KernelUnavailable(f"numba could not compile the generated step {path.name}: "
                                f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from e
    _COMPILED[key] = module.run
    return module.run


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
