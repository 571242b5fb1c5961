"""Cross-validation of the FMUs against the Modelica reference package ``modelica/MWIP``.

The Modelica package is compiled and simulated with rumoca (a Modelica compiler in Rust
with a Python API, ``pip install rumoca``); everything else here is numpy and the
project's own fmpy master.  Three comparisons:

* :func:`compile_all`: every model and block of ``modelica/`` compiles (balanced DAE).
* :func:`open_loop`: the plant FMU and ``MWIP.Examples.OpenLoop`` under the same
  piecewise-constant torque.  The torque levels change only at communication points,
  so the FMU's zero-order hold is exact and the two results differ by integration
  error only: the difference follows the Modelica solver tolerance.
* :func:`closed_loop`: the continuous-time Modelica SMC1/SMC2/LQR loops against the FMU
  co-simulation, whose controller samples the plant every ``h`` and holds tau.  The
  sample and hold makes the difference O(h); it is measured for several ``h`` and
  checked three ways (first-order ratio, Richardson limit, bound at h = 1 ms).

:func:`compare_modelica` runs all of it and writes an overlay plot, a convergence plot
and a table (markdown + CSV); :func:`register_cli` adds ``mwip-fmi compare-modelica``.
rumoca is imported lazily, so importing this module never requires it.
"""
from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from . import signals as sig
from .engine import quiet
from .params import DisturbanceParams

ROOT = Path(__file__).resolve().parents[1]
MODELICA_DIR = ROOT / "modelica"
PACKAGE = "MWIP"

SOLVER = "rk-like"
"""rumoca's explicit adaptive Runge-Kutta: the loops are not stiff, and at equal tolerance it
was 8-27x more accurate than rumoca's default (BDF) on the open-loop test (docs/modelica.md)."""
RTOL_CLOSED = 1e-10
"""Closed-loop solver tolerance: its error (measured against rtol 1e-12: <= 1.2e-7 in the states,
4e-5 N.m in tau) is four orders below the O(h) sampling differences at h = 0.5 ms."""
RTOLS_OPEN = (1e-8, 1e-10, 1e-12)
"""Open loop: three tolerances, to show that the FMU-Modelica difference follows the tolerance."""

STEPS = (2e-3, 1e-3, 5e-4)
"""FMU communication steps h of the closed-loop comparison: each is half the previous one."""
STOP = 20.0
"""Horizon of the paper's plots (Section V)."""
QUIET = quiet()
"""FMU settings that switch Table III off: the Modelica plant has no random quantities."""

STATE_SIGNALS = tuple(sig.plant(n) for n in sig.STATE_NAMES)
SIGNALS = STATE_SIGNALS + (sig.controller(sig.TORQUE.name),)
"""Signals compared in the closed loop (FMU result column names = Modelica variable names)."""
UNITS = {**{sig.plant(s.name): s.unit for s in (*sig.STATES, *sig.PLANT_EXTRA_OUTPUTS)},
         sig.controller(sig.TORQUE.name): sig.TORQUE.unit}

CLOSED_LOOP_BOUND_PER_H = {
    "plant.th_b": 4.0,        # rad/s   -> 4 mrad (0.23 deg) at h = 1 ms
    "plant.dth_w": 200.0,     # rad/s2  -> 0.2 rad/s at h = 1 ms (measured <= 0.04 where the body stays up)
    "plant.dth_b": 12.0,      # rad/s2  -> 12 mrad/s at h = 1 ms
    "plant.th_w": 300.0,      # rad/s   -> 0.3 rad (7.6 cm of the ~40 m travelled in 20 s) at h = 1 ms
    "controller.tau": 2.5e4,  # N.m/s   -> 25 N.m at h = 1 ms (peak |tau| is several hundred N.m)
}
"""Stated closed-loop tolerance: max |FMU(h) - Modelica| <= K h, for every scenario and h.

Why linear in h: the FMU loop holds tau over each step, i.e. it applies the continuous law
to a state up to h old (a mean delay of h/2), so its difference from the continuous loop is
first order in h; RATIO_RANGE and RICHARDSON_FRACTION check exactly that.  The constants K
are not derived: they are about 1.5x the largest e(h)/h measured over the eight scenarios
(which is the same at all three steps to 1 %, see docs/modelica.md).  The largest values come from
the runs that fall, where the states run away before the fall."""
RATIO_RANGE = (1.8, 2.2)
"""Halving h must halve the difference: e(h)/e(h/2) = 2 + O(h).  Measured 1.90-2.01 (tau) and
1.99-2.01 (states).  A model that differs from the FMU's (1 % more body mass, say) leaves a
difference that does not vanish with h, and the ratio drops towards 1."""
RICHARDSON_FRACTION = 0.25
"""2 FMU(h/2) - FMU(h) cancels the O(h) term and leaves O(h^2); it must match the Modelica
result to within 25 % of e(h/2).  Measured <= 16 % (SMC1 -5 deg, dth_b, h/2 = 1 ms) and <= 9 %
at h/2 = 0.5 ms; a 1 % change of m_b in the Modelica plant gives 86-114 %.  Checked for the
states only: tau = law(x) has slope jumps where |s| crosses phi, and there (measured: exactly
at those instants) the O(h^2) expansion does not hold; tau is checked by bound and ratio."""
FALL_TIME_BOUND_PER_H = 10.0
"""|t_fall FMU(h) - t_fall Modelica| <= 10 h when a run falls: the fall time moves with the
O(h) state difference and the FMU reports it at the end of the step (up to h late).
Measured 2.3 h (SMC2 on slopes) to 6.9 h (SMC1 +5 deg)."""


# --------------------------------------------------------------------------------------
# the package's classes and the compiler
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# open loop: plant FMU vs MWIP.Examples.OpenLoop
# --------------------------------------------------------------------------------------
OPEN_LOOP = "MWIP.Examples.OpenLoop"
OPEN_LOOP_SIGNALS = STATE_SIGNALS + (sig.plant("distance"),)
OPEN_LOOP_H = 1e-3
"""FMU step; the OpenLoop hold time 0.1 s is 100 steps, so its torque switches on the grid."""
OPEN_LOOP_SUBSTEPS = 4
"""RK4 substeps in the plant FMU: its error drops from 5e-12 (1 substep) to 2e-14, below the
tightest Modelica tolerance, so what remains is the Modelica solver's error."""


@dataclass
class OpenLoopComparison:
    time: np.ndarray
    fmu: dict[str, np.ndarray]
    modelica: dict[float, ModelicaRun]  # by rtol
    max_diff: dict[float, dict[str, float]]  # rtol -> signal -> max |FMU - Modelica|
    scale: dict[str, float]  # max |signal|
    profile: dict[str, Any]


def open_loop_profile(compiler: Compiler) -> dict[str, Any]:
    """Torque levels, hold time, tau_ext and plant modifiers, read from the compiled OpenLoop."""
    m = compiler.load(OPEN_LOOP)
    p = {x.name: x.value for x in m.parameters}
    # the array and the modifier expressions are not evaluated in rumoca's parameter view
    # (value None), so they are read from the source: OpenLoop.mo is the one place they live
    text = _strip_comments((compiler.root / PACKAGE / "Examples" / "OpenLoop.mo").read_text())
    levels = re.search(r"tau_levels\s*\[\s*\d+\s*\]\s*=\s*\{([^}]*)\}", text)
    mods = re.search(r"MWIP\.Plant\s+plant\s*\((.*?)\)\s*;", text, re.S)
    stop = re.search(r"StopTime\s*=\s*([0-9.eE+-]+)", text)
    plant = {}
    for item in mods.group(1).split(","):
        key, _, expr = item.partition("=")
        if key.strip() != "tau_ext":  # an input, set on its own below
            plant[key.strip()] = _number(expr.strip())
    return dict(levels=[float(v) for v in levels.group(1).split(",")], T_hold=p["T_hold"],
                tau_ext=p["tau_ext"], plant=plant, stop=float(stop.group(1)))


def _number(expr: str) -> float:
    """A literal or a product/quotient of literals (``3.0/180*3.141592653589793``)."""
    if not re.fullmatch(r"[-+0-9.eE*/ ]+", expr):
        raise ValueError(f"not a constant expression: {expr!r}")
    value, op = 1.0, "*"
    for tok in re.split(r"([*/])", expr.replace(" ", "")):
        if tok in "*/":
            op = tok
        else:
            value = value * float(tok) if op == "*" else value / float(tok)
    return value


def run_plant_fmu(fmu: Path, levels: Sequence[float], T_hold: float, stop: float, h: float,
                  parameters: dict[str, Any], tau_ext: float = 0.0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Drive the plant FMU with the piecewise-constant torque, one level per ``T_hold``."""
    from .cosim.component import FmuComponent

    per_level = int(round(T_hold / h))
    if abs(per_level * h - T_hold) > 1e-12:
        raise ValueError(f"T_hold = {T_hold} s is not a whole number of steps of {h} s: the hold would not be exact")
    n = int(round(stop / h))
    comp = FmuComponent("plant", fmu)
    try:
        for k, v in {**DisturbanceParams.OFF.as_dict(), **parameters}.items():
            comp.set(k, v)
        comp.initialize()
        names = [s.split(".", 1)[1] for s in OPEN_LOOP_SIGNALS]
        get = comp.getter(names)
        comp.set("tau_ext", tau_ext)
        rows = [get()]
        for k in range(n):
            comp.set("tau", levels[min(k // per_level, len(levels) - 1)])
            ok, msg = comp.do_step(k * h, h)
            if not ok:
                raise RuntimeError(f"plant FMU step at t = {k * h:g} s failed: {msg}")
            rows.append(get())
    finally:
        comp.free()
    arr = np.array(rows)
    return np.arange(n + 1) * h, {f"plant.{x}": arr[:, i] for i, x in enumerate(names)}


def open_loop(compiler: Compiler | None = None, rtols: Iterable[float] = RTOLS_OPEN,
              build_dir: Path | None = None) -> OpenLoopComparison:
    """Plant FMU vs the Modelica plant under OpenLoop's torque profile, for each tolerance."""
    from .build import DEFAULT_OUT, fmu_path

    comp = compiler or Compiler()
    prof = open_loop_profile(comp)
    t, fmu = run_plant_fmu(fmu_path("plant", build_dir or DEFAULT_OUT), prof["levels"], prof["T_hold"],
                           prof["stop"], OPEN_LOOP_H, {**prof["plant"], "substeps": OPEN_LOOP_SUBSTEPS},
                           prof["tau_ext"])
    runs, diffs = {}, {}
    for rtol in rtols:
        mo = comp.simulate(OPEN_LOOP, prof["stop"], OPEN_LOOP_H, rtol=rtol)
        runs[rtol] = mo
        diffs[rtol] = {s: float(np.max(np.abs(mo[s] - fmu[s]))) for s in OPEN_LOOP_SIGNALS}
    scale = {s: float(np.max(np.abs(fmu[s]))) for s in OPEN_LOOP_SIGNALS}
    return OpenLoopComparison(t, fmu, runs, diffs, scale, prof)


# --------------------------------------------------------------------------------------
# closed loop: continuous Modelica controller vs sampled FMU controller
# --------------------------------------------------------------------------------------
FALL_MARGIN = 0.5
"""A run that falls is compared up to FALL_MARGIN s before the earliest fall: in the last half
second th_b diverges exponentially and any O(h) difference with it; the fall times are
compared instead (FMU: end of the step in which |th_b| reached 90 deg; Modelica: the assert)."""


def _deg(d: float) -> str:
    return repr(math.radians(d))


@dataclass(frozen=True)
class Scenario:
    name: str
    model: str  # Modelica example
    system: str  # SSP system
    fmu_set: dict[str, str]  # on top of QUIET
    title: str


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("smc1_lam1_5_flat", "MWIP.Examples.Fig3_SMC1_lam1_5", "plant_smc1", {},
             "SMC1 lam1 = 5, flat (Fig. 3, Fig. 4 0 deg)"),
    Scenario("smc1_lam1_15_flat", "MWIP.Examples.Fig3_SMC1_lam1_15", "plant_smc1", {"controller.lam1": "15"},
             "SMC1 lam1 = 15, flat (Fig. 3)"),
    # with the actual body, SMC1 cannot hold 5 deg uphill and SMC2 neither slope: the FMU
    # co-simulation and the Modelica loop both fall (|th_b| >= 90 deg), see FALL_MARGIN
    Scenario("smc1_up5", "MWIP.Examples.Fig4_SMC1_up5", "plant_smc1", {"plant.alpha": _deg(5.0)},
             "SMC1 lam1 = 5, +5 deg (Fig. 4)"),
    Scenario("smc1_down5", "MWIP.Examples.Fig4_SMC1_down5", "plant_smc1", {"plant.alpha": _deg(-5.0)},
             "SMC1 lam1 = 5, -5 deg (Fig. 4)"),
    Scenario("smc2_flat", "MWIP.Examples.Fig5_SMC2_flat", "plant_smc2", {}, "SMC2, flat (Fig. 5)"),
    Scenario("smc2_up5", "MWIP.Examples.Fig5_SMC2_up5", "plant_smc2", {"plant.alpha": _deg(5.0)},
             "SMC2, +5 deg (Fig. 5)"),
    Scenario("smc2_down5", "MWIP.Examples.Fig5_SMC2_down5", "plant_smc2", {"plant.alpha": _deg(-5.0)},
             "SMC2, -5 deg (Fig. 5)"),
    Scenario("lqr_flat", "MWIP.Examples.LQRLoop", "plant_lqr", {}, "LQR, flat (baseline)"),
)}


def lqr_parameters(dth_w_ref: float = 7.0) -> dict[str, float]:
    """K1..K3, x_eq and tau_eq of MWIP.Controllers.LQR from mwip_fmi.controllers.LQR.

    The FMU designs the same LQR (nominal model, default weights) at initialization.
    """
    from .controllers import LQR

    c = LQR()
    c.design(dth_w_ref)
    k, x = c.K.ravel(), c.x_eq
    return {"K1": float(k[0]), "K2": float(k[1]), "K3": float(k[2]), "x1_eq": float(x[0]),
            "x2_eq": float(x[1]), "x3_eq": float(x[2]), "tau_eq": float(c.tau_eq)}


def modelica_parameters(scenario: Scenario) -> dict[str, float]:
    if scenario.system == "plant_lqr":
        return {f"controller.{k}": v for k, v in lqr_parameters().items()}
    return {}


@dataclass
class ClosedLoopComparison:
    scenario: Scenario
    steps: tuple[float, ...]
    modelica: ModelicaRun
    fmu: dict[float, Any]  # h -> SimResult
    window: float
    max_diff: dict[float, dict[str, float]]  # h -> signal -> max |FMU(h) - Modelica| on [0, window]
    richardson: dict[float, dict[str, float]]  # h/2 -> signal -> max |2 FMU(h/2) - FMU(h) - Modelica|
    fall_time: dict[str, float] = field(default_factory=dict)  # "modelica" / "fmu h=..." -> t

    def ratio(self, h: float, signal: str) -> float:
        """e(h) / e(h/2)."""
        return self.max_diff[h][signal] / self.max_diff[h / 2][signal]

    def pairs(self) -> list[float]:
        """Steps h whose half is also compared."""
        return [h for h in self.steps if any(math.isclose(h / 2, g) for g in self.steps)]


def _on(result_time: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Indices of the times ``t`` in ``result_time`` (checked)."""
    idx = np.clip(np.searchsorted(result_time, t - 1e-9), 0, len(result_time) - 1)
    if np.max(np.abs(result_time[idx] - t)) > 1e-9:
        raise RuntimeError("the FMU and Modelica output grids do not line up")
    return idx


def closed_loop(scenario: Scenario | str, steps: Sequence[float] = STEPS, stop: float = STOP,
                compiler: Compiler | None = None, build_dir: Path | None = None,
                modelica_params: dict[str, float] | None = None) -> ClosedLoopComparison:
    """Modelica (continuous controller) vs FMU co-simulation (sample and hold every h).

    ``modelica_params`` overrides Modelica parameters (used by the tests' negative control).
    """
    from .build import DEFAULT_OUT, ssp_path
    from .cosim import run

    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    steps = tuple(sorted(steps, reverse=True))
    dt = min(steps)
    for h in steps:
        if abs(round(h / dt) * dt - h) > 1e-12:
            raise ValueError(f"step {h} is not a multiple of the smallest step {dt}")
    comp = compiler or Compiler()
    mo = comp.simulate(sc.model, stop, dt, params={**modelica_parameters(sc), **(modelica_params or {})})
    ssp = ssp_path(sc.system, build_dir or DEFAULT_OUT)
    fmu = {h: run(ssp, stop=stop, step=h, set={**QUIET, **sc.fmu_set}, progress=False) for h in steps}
    return compare_closed_loop(sc, mo, fmu, stop)


def compare_closed_loop(scenario: Scenario, mo: ModelicaRun, fmu: dict[float, Any],
                        stop: float = STOP) -> ClosedLoopComparison:
    """The differences between one Modelica run and FMU runs at several steps ``fmu[h]``."""
    sc = scenario
    steps = tuple(sorted(fmu, reverse=True))
    falls = {}
    if mo.status == "fallen":
        falls["modelica"] = mo.fall_time
    for h, f in fmu.items():
        if f.status == "fallen":
            falls[f"fmu h={h:g}"] = float(f.stop_time)
    end = min([stop, float(mo.time[-1])] + [float(f["time"][-1]) for f in fmu.values()])
    if falls:
        end = min(end, min(falls.values()) - FALL_MARGIN)
    diffs: dict[float, dict[str, float]] = {}
    on_grid: dict[float, dict[str, np.ndarray]] = {}
    for h, f in fmu.items():
        keep = f["time"] <= end + 1e-9
        tf = f["time"][keep]
        idx = _on(mo.time, tf)
        on_grid[h] = {s: f[s][keep] for s in SIGNALS}
        diffs[h] = {s: float(np.max(np.abs(f[s][keep] - mo[s][idx]))) for s in SIGNALS}
    rich: dict[float, dict[str, float]] = {}
    for h in steps:
        half = next((g for g in steps if math.isclose(g, h / 2)), None)
        if half is None:
            continue
        coarse = fmu[h]["time"][fmu[h]["time"] <= end + 1e-9]
        i_half = _on(fmu[half]["time"], coarse)
        i_mo = _on(mo.time, coarse)
        rich[half] = {s: float(np.max(np.abs(2 * fmu[half][s][i_half] - on_grid[h][s] - mo[s][i_mo])))
                      for s in SIGNALS}
    return ClosedLoopComparison(sc, steps, mo, fmu, end, diffs, rich, falls)


def check_closed_loop(c: ClosedLoopComparison) -> list[str]:
    """Violations of the stated closed-loop tolerances (empty when all hold)."""
    bad = []
    for h in c.steps:
        for s, e in c.max_diff[h].items():
            if e > CLOSED_LOOP_BOUND_PER_H[s] * h:
                bad.append(f"{c.scenario.name} h={h:g}: max|d {s}| = {e:.3g} > {CLOSED_LOOP_BOUND_PER_H[s] * h:.3g}")
    mo_fell = "modelica" in c.fall_time
    for h, f in c.fmu.items():
        if (f.status == "fallen") != mo_fell:
            bad.append(f"{c.scenario.name} h={h:g}: the FMU run {f.status}, the Modelica run "
                       f"{'fell' if mo_fell else 'did not fall'}")
        elif mo_fell and abs(f.stop_time - c.fall_time["modelica"]) > FALL_TIME_BOUND_PER_H * h:
            bad.append(f"{c.scenario.name} h={h:g}: fall at {f.stop_time:.6g} s vs Modelica "
                       f"{c.fall_time['modelica']:.6g} s")
    for h in c.pairs():
        for s in SIGNALS:
            r = c.ratio(h, s)
            if not RATIO_RANGE[0] <= r <= RATIO_RANGE[1]:
                bad.append(f"{c.scenario.name}: e({h:g})/e({h / 2:g}) of {s} = {r:.3f} not in {RATIO_RANGE}")
        for s in STATE_SIGNALS:
            limit = RICHARDSON_FRACTION * c.max_diff[h / 2][s]
            if c.richardson[h / 2][s] > limit:
                bad.append(f"{c.scenario.name}: Richardson residual of {s} at h={h / 2:g} = "
                           f"{c.richardson[h / 2][s]:.3g} > {limit:.3g}")
    return bad


# --------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------
def compare_modelica(out_dir: str | Path, scenarios: Iterable[str] | None = None,
                     steps: Sequence[float] = STEPS, stop: float = STOP, build: bool = True,
                     build_dir: Path | None = None) -> dict[str, Any]:
    """Compile, compare open and closed loop, write plots and tables; return the numbers.

    Writes ``modelica_overlay.png``, ``modelica_convergence.png``, ``modelica_differences.md``
    and ``modelica_differences.csv`` into ``out_dir``.
    """
    from .build import DEFAULT_OUT, build_fmus, build_ssps

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bdir = Path(build_dir or DEFAULT_OUT)
    if build:
        infos = build_fmus(bdir)
        problems = [p for i in infos for p in i.problems] + [p for i in build_ssps(bdir) for p in i.problems]
        if problems:
            raise RuntimeError("FMU/SSP build failed: " + "; ".join(problems))
    comp = Compiler()
    compiled = compile_all(compiler=comp)
    ol = open_loop(comp, build_dir=bdir)
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    cls = {n: closed_loop(n, steps, stop, comp, bdir) for n in names}
    numbers = _numbers(compiled, ol, cls)
    rows = _rows(ol, cls)
    files = {
        "csv": _write_csv(out / "modelica_differences.csv", rows),
        "markdown": _write_markdown(out / "modelica_differences.md", numbers, rows, ol, cls),
        "overlay": _plot_overlay(out / "modelica_overlay.png", ol, cls),
        "convergence": _plot_convergence(out / "modelica_convergence.png", cls),
    }
    numbers["files"] = {k: str(v) for k, v in files.items()}
    return numbers


def _numbers(compiled: dict[str, CompileReport], ol: OpenLoopComparison,
             cls: dict[str, ClosedLoopComparison]) -> dict[str, Any]:
    return {
        "compiler": compiler_version(),
        "solver": SOLVER,
        "compiled": {n: r.ok for n, r in compiled.items()},
        "open_loop": {"h": OPEN_LOOP_H, "substeps": OPEN_LOOP_SUBSTEPS,
                      "max_diff": {rtol: d for rtol, d in ol.max_diff.items()}, "scale": ol.scale},
        "closed_loop": {n: {"window": c.window, "max_diff": c.max_diff, "richardson": c.richardson,
                            "ratio": {h: {s: c.ratio(h, s) for s in SIGNALS} for h in c.pairs()},
                            "fall_time": c.fall_time, "violations": check_closed_loop(c)}
                        for n, c in cls.items()},
    }


_CSV_FIELDS = ("comparison", "h_s", "rtol", "signal", "unit", "max_abs_diff", "ratio_to_h_over_2",
               "richardson_residual", "bound", "window_s")


def _rows(ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> list[dict[str, Any]]:
    rows = []
    for rtol, d in ol.max_diff.items():
        for s, e in d.items():
            rows.append(dict(comparison="open_loop", h_s=OPEN_LOOP_H, rtol=rtol, signal=s, unit=UNITS[s],
                             max_abs_diff=e, ratio_to_h_over_2="", richardson_residual="", bound="",
                             window_s=ol.profile["stop"]))
    for n, c in cls.items():
        for h in c.steps:
            for s in SIGNALS:
                ratio = c.ratio(h, s) if h in c.pairs() else ""
                rich = c.richardson.get(h, {}).get(s, "")
                rows.append(dict(comparison=n, h_s=h, rtol=RTOL_CLOSED, signal=s, unit=UNITS[s],
                                 max_abs_diff=c.max_diff[h][s], ratio_to_h_over_2=ratio,
                                 richardson_residual=rich, bound=CLOSED_LOOP_BOUND_PER_H[s] * h,
                                 window_s=c.window))
    return rows


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def _g(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _write_markdown(path: Path, numbers: dict[str, Any], rows: list[dict[str, Any]],
                    ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> Path:
    ok = sum(numbers["compiled"].values())
    lines = [f"# Modelica reference vs FMUs ({numbers['compiler']}, solver {SOLVER})", "",
             f"Compiled {ok}/{len(numbers['compiled'])} models and blocks of modelica/MWIP.", "",
             "## Open loop: plant FMU vs MWIP.Examples.OpenLoop", "",
             f"FMU step {OPEN_LOOP_H:g} s (exact zero-order hold of the piecewise-constant torque), "
             f"RK4 with {OPEN_LOOP_SUBSTEPS} substeps; horizon {ol.profile['stop']:g} s.", "",
             "| rtol = atol | " + " | ".join(f"{s} ({UNITS[s]})" for s in OPEN_LOOP_SIGNALS) + " |",
             "|---|" + "---|" * len(OPEN_LOOP_SIGNALS)]
    for rtol, d in ol.max_diff.items():
        lines.append(f"| {rtol:g} | " + " | ".join(f"{d[s]:.2e}" for s in OPEN_LOOP_SIGNALS) + " |")
    lines += ["", "## Closed loop: continuous Modelica controller vs FMU co-simulation (sample and hold every h)",
              "", "Each cell: e(h) = max |FMU(h) - Modelica| over the window; (xR) = e(h)/e(h/2), 2 for a "
              "first-order difference; [R r] in the row of h: r = max |2 FMU(h) - FMU(2h) - Modelica|, "
              "the Richardson residual (O(h^2)). Runs that fall are compared up to "
              f"{FALL_MARGIN:g} s before the fall.", "",
              "| scenario | window (s) | h (s) | " + " | ".join(SIGNALS) + " |",
              "|---|---|---|" + "---|" * len(SIGNALS)]
    for n, c in cls.items():
        for h in c.steps:
            cells = []
            for s in SIGNALS:
                cell = f"{c.max_diff[h][s]:.3g}"
                if h in c.pairs():
                    cell += f" (x{c.ratio(h, s):.2f})"
                if h in c.richardson:
                    cell += f" [R {c.richardson[h][s]:.1e}]"
                cells.append(cell)
            lines.append(f"| {n} | {c.window:g} | {h:g} | " + " | ".join(cells) + " |")
    lines += ["", "Stated bound: max |FMU(h) - Modelica| <= K h with K = "
              + ", ".join(f"{K:g} for {s}" for s, K in CLOSED_LOOP_BOUND_PER_H.items()) + "."]
    falls = [(n, c.fall_time) for n, c in cls.items() if c.fall_time]
    if falls:
        lines += ["", "Falls (|th_b| >= 90 deg): " + "; ".join(
            f"{n}: " + ", ".join(f"{k} {v:.4f} s" for k, v in f.items()) for n, f in falls)]
    viol = [v for c in cls.values() for v in check_closed_loop(c)]
    lines += ["", "Violations: " + ("none" if not viol else "; ".join(viol)), ""]
    path.write_text("\n".join(lines))
    return path


def _plot_overlay(path: Path, ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 1 + len(cls)
    fig, axes = plt.subplots(n, 3, figsize=(14, 2.3 * n), squeeze=False)
    rtol = min(ol.max_diff)
    mo = ol.modelica[rtol]
    ax = axes[0]
    ax[0].plot(ol.time, np.degrees(ol.fmu["plant.th_b"]), "C0", label="plant FMU")
    ax[0].plot(mo.time, np.degrees(mo["plant.th_b"]), "k:", label="Modelica")
    ax[1].plot(ol.time, ol.fmu["plant.dth_w"], "C0", mo.time, mo["plant.dth_w"], "k:")
    for r, m in ol.modelica.items():
        ax[2].semilogy(ol.time, np.abs(m["plant.th_b"] - ol.fmu["plant.th_b"]) + 1e-18, label=f"rtol {r:g}")
    ax[0].set_title("open loop: th_b (deg)")
    ax[1].set_title("open loop: dth_w (rad/s)")
    ax[2].set_title("|th_b FMU - Modelica| (rad)")
    ax[0].legend(fontsize=7)
    ax[2].legend(fontsize=7)
    for row, (name, c) in zip(axes[1:], cls.items()):
        h_mid = sorted(c.steps)[len(c.steps) // 2]
        f = c.fmu[h_mid]
        row[0].plot(f["time"], np.degrees(f["plant.th_b"]), "C0", label=f"FMU co-sim h = {h_mid:g} s")
        row[0].plot(c.modelica.time, np.degrees(c.modelica["plant.th_b"]), "k:", label="Modelica (continuous)")
        row[1].plot(f["time"], f["plant.dth_w"], "C0", c.modelica.time, c.modelica["plant.dth_w"], "k:")
        for h in c.steps:
            fh = c.fmu[h]
            keep = fh["time"] <= c.window + 1e-9
            idx = _on(c.modelica.time, fh["time"][keep])
            row[2].semilogy(fh["time"][keep], np.abs(fh["plant.th_b"][keep] - c.modelica["plant.th_b"][idx]) + 1e-18,
                            lw=0.8, label=f"h = {h:g} s")
        if c.window < float(f["time"][-1]) - 1e-9:  # a run that fell: mark the compared window
            for ax in row:
                ax.axvline(c.window, color="0.5", lw=0.8, ls="--")
        row[0].set_title(f"{c.scenario.title}: th_b (deg)")
        row[1].set_title("dth_w (rad/s)")
        row[2].set_title("|th_b FMU - Modelica| (rad)")
        row[0].legend(fontsize=7)
        row[2].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _plot_convergence(path: Path, cls: dict[str, ClosedLoopComparison]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SIGNALS), figsize=(3.2 * len(SIGNALS), 3.2))
    for ax, s in zip(axes, SIGNALS):
        for i, (name, c) in enumerate(cls.items()):
            hs = np.array(c.steps)
            ax.loglog(hs, [c.max_diff[h][s] for h in c.steps], "o-", color=f"C{i}", ms=3, lw=0.8, label=name)
        hs = np.array(STEPS)
        ax.loglog(hs, CLOSED_LOOP_BOUND_PER_H[s] * hs, "k--", lw=1, label="bound K h")
        ax.set_title(f"max |d {s}| ({UNITS[s]})", fontsize=9)
        ax.set_xlabel("h (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------
def _cli(args: argparse.Namespace) -> int:
    numbers = compare_modelica(args.out, scenarios=args.scenario or None, stop=args.stop)
    print(Path(numbers["files"]["markdown"]).read_text())
    print("wrote " + ", ".join(numbers["files"].values()))
    failed = [n for n, ok in numbers["compiled"].items() if not ok]
    viol = [v for c in numbers["closed_loop"].values() for v in c["violations"]]
    return 1 if failed or viol else 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare-modelica`` to an argparse subparsers object."""
    p = subparsers.add_parser("compare-modelica",
                              help="compile modelica/MWIP with rumoca and compare it with the FMUs")
    p.add_argument("--out", default="build/modelica", help="output folder (default: build/modelica)")
    p.add_argument("--scenario", action="append", choices=list(SCENARIOS),
                   help="closed-loop scenario to compare (repeatable; default: all)")
    p.add_argument("--stop", type=float, default=STOP, help=f"closed-loop horizon in s (default: {STOP:g})")
    p.set_defaults(func=_cli)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mwip_fmi.modelica [--out DIR]``: the same as ``mwip-fmi compare-modelica``."""
    parser = argparse.ArgumentParser(prog="python -m mwip_fmi.modelica")
    sub = parser.add_subparsers(dest="command")
    register_cli(sub)
    args = parser.parse_args(["compare-modelica", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
