"""The Modelica package ``modelica/MWIP`` and the rumoca compiler over it.

:func:`classes` walks the package through its ``package.order`` files (and checks the
layout); :class:`Compiler` loads and simulates models with rumoca, imported lazily so
that importing this module never requires it; :func:`compile_all` compiles every model
and block.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MODELICA_DIR = ROOT / "modelica"
PACKAGE = "MWIP"

SOLVER = "rk-like"
"""rumoca's explicit adaptive Runge-Kutta: the loops are not stiff, and at equal tolerance it
was 8-27x more accurate than rumoca's default (BDF) on the open-loop test (docs/modelica.md)."""
RTOL_CLOSED = 1e-10
"""Closed-loop solver tolerance: its error (measured against rtol 1e-12: <= 1.2e-7 in the states,
4e-5 N.m in tau) is four orders below the O(h) sampling differences at h = 0.5 ms."""

_DECL = re.compile(r"^\s*(?:encapsulated\s+)?(partial\s+)?"
                   r"(model|block|function|package|type|record|connector|class)\s+(\w+)", re.M)


@dataclass(frozen=True)
class ModelicaClass:
    """One class of the package, as found through the package.order files."""

    name: str  # fully qualified, e.g. MWIP.Controllers.SMC1
    kind: str  # model | block | function | package | type | ...
    partial: bool
    path: Path

    @property
    def simulatable(self) -> bool:
        """A model or block that a compiler can instantiate on its own."""
        return self.kind in ("model", "block") and not self.partial


def package_file(root: Path = MODELICA_DIR) -> Path:
    return Path(root) / PACKAGE / "package.mo"


def classes(root: Path = MODELICA_DIR) -> list[ModelicaClass]:
    """Every class of the package in package.order order; checks the directory layout.

    Raises ValueError when a file is missing from package.order, an entry has no file,
    or a file declares a class under another name: a Modelica tool would reject those.
    """
    out: list[ModelicaClass] = []

    def walk(directory: Path, prefix: str) -> None:
        order_file = directory / "package.order"
        order = [x.strip() for x in order_file.read_text().splitlines() if x.strip()]
        files = {p.stem for p in directory.glob("*.mo") if p.name != "package.mo"}
        dirs = {p.name for p in directory.iterdir() if (p / "package.mo").exists()}
        unlisted = (files | dirs) - set(order)
        if unlisted:
            raise ValueError(f"{order_file.relative_to(root)}: does not list {', '.join(sorted(unlisted))}")
        for entry in order:
            if entry in dirs:
                path, sub = directory / entry / "package.mo", True
            elif entry in files:
                path, sub = directory / f"{entry}.mo", False
            else:
                raise ValueError(f"{order_file.relative_to(root)}: {entry!r} has no file")
            m = _DECL.search(_strip_comments(path.read_text()))
            if m is None or m.group(3) != entry:
                raise ValueError(f"{path.relative_to(root)}: does not declare class {entry!r}")
            out.append(ModelicaClass(f"{prefix}.{entry}", m.group(2), bool(m.group(1)), path))
            if sub:
                walk(directory / entry, f"{prefix}.{entry}")

    walk(Path(root) / PACKAGE, PACKAGE)
    return out


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def models(root: Path = MODELICA_DIR) -> list[str]:
    """Names of every model and block that can be compiled on its own."""
    return [c.name for c in classes(root) if c.simulatable]


def _rumoca():
    try:
        import rumoca
    except ImportError:
        raise ImportError("the Modelica comparison needs the rumoca compiler: pip install 'rumoca>=0.10.2'") from None
    return rumoca


def compiler_version() -> str:
    return f"rumoca {_rumoca().version()}"


class Compiler:
    """A rumoca session over the package; loads (compiles) each model once."""

    def __init__(self, root: Path = MODELICA_DIR) -> None:
        self.rm = _rumoca()
        self.root = Path(root)
        self.session = self.rm.Session()
        self._models: dict[str, Any] = {}

    def load(self, name: str):
        if name not in self._models:
            self._models[name] = self.session.load(str(package_file(self.root)), model=name)
        return self._models[name]

    def simulate(self, name: str, stop: float, dt: float, params: dict[str, float] | None = None,
                 rtol: float = RTOL_CLOSED, solver: str = SOLVER) -> "ModelicaRun":
        """Simulate ``name`` on [0, stop] with output every ``dt`` (event instants are dropped).

        The plant asserts |th_b| < 90 deg; when it fails the run is repeated up to just
        before the reported time, and the result says ``fallen`` with that time.
        """
        model = self.load(name)
        cfg = self.rm.SimConfig(solver=solver, rtol=rtol, atol=rtol)
        try:
            res = model.simulate(t=(0.0, stop), dt=dt, config=cfg, params=params or None)
            return ModelicaRun(name, *_on_grid(res, stop, dt), "completed", math.nan, "")
        except self.rm.SimulationError as e:
            m = re.search(r"assert failed at t=([-+0-9.eE]+): (.*)", str(e))
            if m is None or "fell" not in m.group(2):
                raise
            t_fall = float(m.group(1))
            short = math.floor((t_fall - dt) / dt) * dt
            res = model.simulate(t=(0.0, short), dt=dt, config=cfg, params=params or None)
            return ModelicaRun(name, *_on_grid(res, short, dt), "fallen", t_fall, m.group(2))


@dataclass
class ModelicaRun:
    model: str
    time: np.ndarray
    data: dict[str, np.ndarray]
    status: str
    fall_time: float
    message: str

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]


def _on_grid(res: Any, stop: float, dt: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The result on the output grid k dt.

    rumoca adds rows at event instants (in OpenLoop just before each torque switch); at the
    grid times the values after the event are the right ones, so take the last row at or
    just before each grid time (within a 1e-9 s rounding margin) and check it is on the grid.
    """
    t = np.asarray(res.time, dtype=float)
    n = int(round(stop / dt))
    grid = np.arange(n + 1) * dt
    idx = np.searchsorted(t, grid + 1e-9, side="right") - 1
    if np.any(idx < 0) or np.max(np.abs(t[idx] - grid)) > 1e-9:
        raise RuntimeError(f"{res.model}: result rows are not on the {dt:g} s output grid")
    return grid, {name: np.asarray(res[name], dtype=float)[idx] for name in res.names}


@dataclass
class CompileReport:
    name: str
    ok: bool
    message: str = ""
    states: int = 0
    equations: int = 0
    balanced: bool = False


def compile_all(root: Path = MODELICA_DIR, compiler: Compiler | None = None) -> dict[str, CompileReport]:
    """Compile every model and block of the package; name -> report (ok, size, balance)."""
    comp = compiler or Compiler(root)
    reports = {}
    for name in models(root):
        try:
            m = comp.load(name)
            s = m.structure()
            ok = bool(s.is_balanced and s.is_matched)
            reports[name] = CompileReport(name, ok, "" if ok else "not balanced", s.n_states, s.n_equations,
                                          bool(s.is_balanced))
        except comp.rm.RumocaError as e:
            reports[name] = CompileReport(name, False, str(e).splitlines()[0])
    return reports


