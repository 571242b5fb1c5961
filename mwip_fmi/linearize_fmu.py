"""The linearization of a Model Exchange FMU at an operating point: A, B, C, D from the FMU itself.

    mwip-fmi linearize build/fmus/standalone/MwipPlantME.fmu --at dth_w=7
    mwip-fmi linearize VanDerPol.fmu --at x0=1 --set mu=2

Any FMI 2.0 or 3.0 FMU with a Model Exchange interface: its continuous states x (ModelStructure
``Derivatives``), its Real (Float64) inputs u and outputs y, so that dx/dt ~ A dx + B du and
dy ~ C dx + D du.  The columns come from the FMU's directional derivatives
(``fmi2GetDirectionalDerivative`` / ``fmi3GetDirectionalDerivative``, one call per state and
input) where it declares them, else from central finite differences of its derivatives and
outputs (a foreign FMU without them; the result says which).  The operating point: the FMU's
start values, each ``--at`` state or input set as given; for the MWIP plant, ``--at dth_w=W``
is the equilibrium of eq. (4) at W with its holding torque (:func:`operating_point`)
for the FMU's parameters, with the random damping off (``damping_random = false`` unless
``--set`` says otherwise: the linearization of the plant's mean model, as ``mwip-fmi linearize``).
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence
from xml.etree import ElementTree

import numpy as np

from .core.equilibria import NoEquilibrium, holding_torque, x_star
from .core.linearization import INPUTS, STATES
from .core.params import ParameterError, PlantParams
from .fmu.interface import PLANT_MODEL

FD_STEP = 1e-6
"""Central differences' relative step (absolute below 1): their error ~ step^2 and rounding ~ eps/step."""
PLANT_DETERMINISTIC = {"damping_random": False}
"""What the MWIP plant FMU is given unless ``--set`` says otherwise (its mean model)."""


class LinearizeError(ParameterError):
    """An FMU, name or value that cannot be linearized (the message says why)."""


@dataclass
class FmuLinearization:
    """dx/dt ~ dx0 + A (x - x0) + B (u - u0), y ~ y0 + C (x - x0) + D (u - u0).

    Examples
    --------
    >>> from mwip_fmi.linearize_fmu import linearize_fmu
    >>> lin = linearize_fmu("build/fmus/standalone/MwipPlantME.fmu", at={"dth_w": 7.0})
    >>> float(lin.block(["th_b"], ["dth_b"])[0, 0])  # d(th_b)/dt = dth_b
    1.0
    >>> lin.units["dth_b"], lin.units["tau"]
    ('rad/s', 'N.m')
    """

    name: str  # the FMU's file name
    fmi_version: str
    states: list[str]
    derivatives: list[str]
    inputs: list[str]
    outputs: list[str]
    units: dict[str, str]
    x0: np.ndarray
    u0: np.ndarray
    dx0: np.ndarray
    y0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    method: str
    notes: list[str] = field(default_factory=list)

    def block(self, rows: Sequence[str], cols: Sequence[str]) -> np.ndarray:
        """The entries of [[A, B], [C, D]] at the named rows (states, via their derivatives, or
        outputs) and columns (states or inputs)."""
        full = np.block([[self.A, self.B], [self.C, self.D]])
        r = [*self.states, *self.outputs]
        c = [*self.states, *self.inputs]
        return full[np.ix_([r.index(n) for n in rows], [c.index(n) for n in cols])]


def _directional_flag(path: Path, fmi: str) -> bool:
    """providesDirectionalDerivative(s) of the ModelExchange element (fmpy does not read FMI 3.0's)."""
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    me = root.find("ModelExchange")
    attr = "providesDirectionalDerivative" + ("" if fmi.startswith("2") else "s")
    return me is not None and me.get(attr) in ("true", "1")


def _unit(v: Any) -> str:
    return v.unit or (v.declaredType.unit if v.declaredType is not None and v.declaredType.unit else "") or ""


class _Instance:
    """One Model Exchange instance of the FMU (FMI 2.0 or 3.0, fmpy's low-level API), initialized
    and in Continuous-Time Mode."""

    def __init__(self, path: Path, md: Any, params: dict[str, Any], log: list[str]) -> None:
        from fmpy import extract

        self.md, self.fmi3 = md, md.fmiVersion.startswith("3")
        self.vars = {v.name: v for v in md.modelVariables}
        self.dir = extract(str(path))
        args = dict(guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.modelExchange.modelIdentifier,
                    instanceName="linearize")
        t0 = md.defaultExperiment.startTime if md.defaultExperiment and md.defaultExperiment.startTime else 0.0
        if self.fmi3:
            from fmpy.fmi3 import FMU3Model

            self.fmu = FMU3Model(**args)
            self.fmu.instantiate(loggingOn=False, logMessage=lambda env, status, cat, msg: log.append(msg.decode()))
        else:
            from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: log.append(msg.decode()))
            self.fmu = FMU2Model(**args)
            self.fmu.instantiate(callbacks=self._cb)
            self.fmu.setupExperiment(startTime=float(t0))
        for name, value in params.items():
            self.set(name, value)
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=float(t0))
        else:
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        for _ in range(100):  # the event iteration at the start (bounded: an FMU that never settles is refused)
            more = self.fmu.updateDiscreteStates()[0] if self.fmi3 else self.fmu.newDiscreteStates()[0]
            if not more:
                break
        else:
            raise LinearizeError(f"{path.name}: the event iteration at the start did not settle in 100 rounds")
        self.fmu.enterContinuousTimeMode()
        self.nx = len(md.derivatives)

    def set(self, name: str, value: Any) -> None:
        v = self.vars[name]
        vr = [v.valueReference]
        if v.type in ("Real", "Float64"):
            (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(vr, [float(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            (self.fmu.setInt32 if self.fmi3 else self.fmu.setInteger)(vr, [int(value)])

    def get(self, names: Sequence[str]) -> np.ndarray:
        vr = [self.vars[n].valueReference for n in names]
        if not vr:
            return np.zeros(0)
        return np.array(self.fmu.getFloat64(vr) if self.fmi3 else self.fmu.getReal(vr))

    def states(self) -> np.ndarray:
        import ctypes

        x = (ctypes.c_double * self.nx)()
        self.fmu.getContinuousStates(x, self.nx)
        return np.array(x[:])

    def set_states(self, x: np.ndarray) -> None:
        import ctypes

        self.fmu.setContinuousStates((ctypes.c_double * self.nx)(*map(float, x)), self.nx)

    def derivatives(self) -> np.ndarray:
        import ctypes

        dx = (ctypes.c_double * self.nx)()
        (self.fmu.getContinuousStateDerivatives if self.fmi3 else self.fmu.getDerivatives)(dx, self.nx)
        return np.array(dx[:])

    def directional(self, unknowns: Sequence[str], known: str) -> np.ndarray:
        vr_u = [self.vars[n].valueReference for n in unknowns]
        return np.array(self.fmu.getDirectionalDerivative(vr_u, [self.vars[known].valueReference], [1.0]))

    def close(self) -> None:
        import shutil

        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


def operating_point(p: PlantParams, at: dict[str, float]) -> tuple[tuple[float, ...], float, float]:
    """(q, tau, tau1) from ``at``: the equilibrium of eq. (4) at ``dth_w`` (0 if not given) with its
    holding torque, and any other given name (th_w, th_b, dth_b, tau, tau1) set as given."""
    unknown = sorted(set(at) - {*STATES, *INPUTS})
    if unknown:
        raise ParameterError(f"--at {unknown[0]}: not a state or input (one of {', '.join((*STATES, *INPUTS))})")
    try:
        x1, x2, x3 = x_star(p, at.get("dth_w", 0.0))
    except NoEquilibrium as e:
        raise ParameterError(f"--at dth_w={at.get('dth_w', 0.0):g}: {e}") from None
    q = (at.get("th_w", 0.0), at.get("th_b", x1), x2, at.get("dth_b", x3))
    return q, at.get("tau", holding_torque(p, x2)), at.get("tau1", 0.0)


def _plant_point(md: Any, params: dict[str, Any], at: dict[str, float]) -> tuple[dict[str, float], list[str]]:
    """The MWIP plant FMU's operating point: :func:`operating_point` for its parameters (start
    values, then ``params``), as {state or input: value}, and a note."""
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    raw = {n: float(params.get(n, starts[n])) for n in PlantParams.names()}
    core = {"tau_ext": "tau1"}
    q, tau, tau1 = operating_point(PlantParams(**raw), {core.get(k, k): v for k, v in at.items()})
    point = dict(zip(STATES, q), tau=tau, tau_ext=tau1)
    given = ", ".join(sorted(at)) or "nothing"
    return point, [f"operating point: the equilibrium of eq. (4) at dth_w = {q[2]:g} rad/s with its holding torque "
                   f"(mwip_fmi.core.equilibria; {given} as given)"]


def linearize_fmu(path: str | Path, at: dict[str, float] | None = None, params: dict[str, Any] | None = None,
                  method: str = "auto") -> FmuLinearization:
    """A, B, C, D of the Model Exchange FMU ``path`` at an operating point.

    Parameters
    ----------
    path : str or Path
        A Model Exchange FMU (FMI 2.0 or 3.0), ours or another tool's.
    at : dict, optional
        States and Real inputs by name; the others at their start values (the MWIP plant: its
        equilibrium at the given ``dth_w``, see the module doc).
    params : dict, optional
        Parameters by name, set before initialization.
    method : str, optional
        "auto" (directional derivatives where the FMU provides them, else central finite
        differences), "directional" or "fd".

    Returns
    -------
    FmuLinearization
        The matrices with the names and units of their rows and columns, the point, and the method
        used (``method``, ``notes``).

    Examples
    --------
    >>> from mwip_fmi.linearize_fmu import linearize_fmu
    >>> lin = linearize_fmu("build/fmus/standalone/MwipPlantME.fmu", at={"dth_w": 7.0})
    >>> lin.method
    "exact: the FMU's directional derivatives (fmi2GetDirectionalDerivative, 6 calls)"
    >>> lin.states, lin.inputs, lin.A.shape, lin.C.shape
    (['th_w', 'th_b', 'dth_w', 'dth_b'], ['tau', 'tau_ext'], (4, 4), (10, 4))
    """
    from fmpy import read_model_description

    path = Path(path)
    if not path.is_file():
        raise LinearizeError(f"{path}: no such FMU")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as e:  # noqa: BLE001 - fmpy raises several kinds for a bad archive
        raise LinearizeError(f"{path.name}: not an FMU that can be read ({type(e).__name__}: {e})") from None
    if md.modelExchange is None:
        raise LinearizeError(f"{path.name} (FMI {md.fmiVersion}) has no Model Exchange interface: a linearization "
                             "needs its continuous states and their derivatives")
    at, params = dict(at or {}), dict(params or {})
    vars_ = {v.name: v for v in md.modelVariables}
    real = ("Real", "Float64")
    derivatives = [d.variable.name for d in md.derivatives]
    states = [vars_[d].derivative.name for d in derivatives]
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type in real]
    outputs = [o.variable.name for o in md.outputs if o.variable.type in real]
    for name in at:
        if name not in (*states, *inputs):
            raise LinearizeError(f"--at {name}: not a state or Real input of {path.name} (its states: "
                                 f"{', '.join(states) or 'none'}; inputs: {', '.join(inputs) or 'none'})")
    for name in params:
        if name not in vars_ or vars_[name].causality != "parameter":
            raise LinearizeError(f"--set {name}: not a parameter of {path.name}")
    notes = []
    point = dict(at)
    if md.modelName == PLANT_MODEL:
        for k, v in PLANT_DETERMINISTIC.items():
            if k in vars_ and k not in params:
                params[k] = v
                notes.append(f"{k} = {str(v).lower()} (the plant's mean model; --set {k}=true for the drawn one)")
        point, note = _plant_point(md, params, at)
        notes += note
    provided = _directional_flag(path, md.fmiVersion)
    if method == "directional" and not provided:
        raise LinearizeError(f"{path.name} does not provide directional derivatives")
    exact = provided and method != "fd"
    log: list[str] = []
    try:
        inst = _Instance(path, md, params, log)
    except Exception as e:  # noqa: BLE001 - the FMU's own message is in the log
        raise LinearizeError(f"{path.name}: initialization failed ({e}){': ' + log[-1] if log else ''}") from None
    try:
        x0 = inst.states()
        for i, s in enumerate(states):
            if s in point:
                x0[i] = point[s]
        inst.set_states(x0)
        for u in inputs:
            if u in point:
                inst.set(u, point[u])
        u0 = inst.get(inputs)
        dx0, y0 = inst.derivatives(), inst.get(outputs)
        if exact:
            cols = [inst.directional([*derivatives, *outputs], k) for k in (*states, *inputs)]
            J = np.array(cols).T.reshape(len(states) + len(outputs), len(states) + len(inputs))
            what = "fmi3GetDirectionalDerivative" if inst.fmi3 else "fmi2GetDirectionalDerivative"
            how = f"exact: the FMU's directional derivatives ({what}, {len(cols)} calls)"
            notes += _check(J, _central(inst, x0, u0, inputs, outputs), len(states))
        else:
            J = _central(inst, x0, u0, inputs, outputs)
            why = "the FMU does not provide directional derivatives" if not provided else "asked for"
            how = (f"central finite differences ({why}; relative step {FD_STEP:g}: about 1e-8 relative "
                   "error, not exact)")
    except Exception as e:  # noqa: BLE001
        raise LinearizeError(f"{path.name}: {e}{': ' + log[-1] if log else ''}") from None
    finally:
        inst.close()
    nx = len(states)
    units = {n: _unit(v) for n, v in vars_.items()}
    return FmuLinearization(path.name, md.fmiVersion, states, derivatives, inputs, outputs, units, x0, u0, dx0, y0,
                            J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:], how, notes)


def _central(inst: _Instance, x0: np.ndarray, u0: np.ndarray, inputs: Sequence[str], outputs: Sequence[str]
             ) -> np.ndarray:
    """[[A, B], [C, D]] by central differences of the derivatives and outputs."""
    cols = []
    for j in range(len(x0) + len(inputs)):
        base = x0[j] if j < len(x0) else u0[j - len(x0)]
        h = FD_STEP * max(1.0, abs(base))
        res = []
        for sign in (1.0, -1.0):
            if j < len(x0):
                x = x0.copy()
                x[j] = base + sign * h
                inst.set_states(x)
            else:
                inst.set(inputs[j - len(x0)], base + sign * h)
            res.append(np.concatenate([inst.derivatives(), inst.get(outputs)]))
        inst.set_states(x0)
        if j >= len(x0):
            inst.set(inputs[j - len(x0)], base)
        cols.append((res[0] - res[1]) / (2.0 * h))
    return np.array(cols).T


CHECK_TOL = 1e-5
"""Where the directional derivatives and central differences disagree by more (relative to the
block's largest entry), the result says so: central differences agree to about 1e-8."""


def _check(J: np.ndarray, fd: np.ndarray, nx: int) -> list[str]:
    """The directional derivatives against central differences, block by block: a note each."""
    out = []
    for name, rows, cols in (("A", slice(None, nx), slice(None, nx)), ("B", slice(None, nx), slice(nx, None)),
                             ("C", slice(nx, None), slice(None, nx)), ("D", slice(nx, None), slice(nx, None))):
        a, b = J[rows, cols], fd[rows, cols]
        if not a.size:
            continue
        scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
        err = float(np.abs(a - b).max() / scale)
        if err > CHECK_TOL:
            out.append(f"warning: {name} from the FMU's directional derivatives differs from central finite "
                       f"differences by {err:.2g} (relative to its largest entry): its directional derivatives "
                       "look wrong there; --method fd gives the differences")
    return out


def matrix_lines(name: str, M: np.ndarray, rows: Sequence[str], cols: Sequence[str], unit: Any) -> list[str]:
    width = max(len(f"{v:.6g}") for v in M.ravel()) + 2
    head = f"{name:<14}" + "".join(f"{c:>{max(width, len(c) + 2)}}" for c in cols)
    lines = [head]
    for i, r in enumerate(rows):
        cells = "".join(f"{M[i, j]:>{max(width, len(c) + 2)}.6g}" for j, c in enumerate(cols))
        units = ", ".join(f"{unit(r, c)}" for c in cols)
        lines.append(f"{r:<14}{cells}   [{units}]")
    return lines


SIMPLE = {("rad/s", "rad"): "1/s", ("rad/s2", "rad"): "1/s2", ("rad/s2", "rad/s"): "1/s", ("rad", "rad/s"): "s",
          ("rad/s", "N.m"): "rad/(s.N.m)", ("rad/s2", "N.m"): "rad/(s2.N.m)", ("rad", "N.m"): "rad/(N.m)"}


def unit_per(a: str, b: str) -> str:
    """The unit of d a / d b ("" is 1)."""
    if a == b:
        return "1"
    if not b:
        return a
    return SIMPLE.get((a, b), f"{a or '1'}/({b})" if "." in b or "/" in b else f"{a or '1'}/{b}")


def report(lin: FmuLinearization) -> str:
    """What ``mwip-fmi linearize FMU`` prints: the point, the method, A, B, C, D with units."""
    u = lin.units
    point = ", ".join(f"{n} = {v:.6g}{' ' + u[n] if u.get(n) else ''}"
                      for n, v in zip((*lin.states, *lin.inputs), (*lin.x0, *lin.u0)))
    def count(n: int, what: str) -> str:
        return f"{n} {what}{'' if n == 1 else 's'}"
    lines = [f"{lin.name} (FMI {lin.fmi_version}, Model Exchange): {count(len(lin.states), 'state')}, "
             f"{count(len(lin.inputs), 'input')}, {count(len(lin.outputs), 'Real output')}",
             *(n for n in lin.notes if not n.startswith("warning")), f"point: {point}",
             f"dx/dt there: {', '.join(f'{v:.6g}' for v in lin.dx0)}", f"method: {lin.method}",
             *(n for n in lin.notes if n.startswith("warning")), ""]
    per = lambda r, c: unit_per(u.get(r, ""), u.get(c, ""))  # noqa: E731
    for name, M, rows, cols in (("A", lin.A, lin.derivatives, lin.states), ("B", lin.B, lin.derivatives, lin.inputs),
                                ("C", lin.C, lin.outputs, lin.states), ("D", lin.D, lin.outputs, lin.inputs)):
        if M.size:
            lines += matrix_lines(name, M, rows, cols, per) + [""]
        else:
            lines += [f"{name}: empty ({len(rows)} x {len(cols)})", ""]
    return "\n".join(lines).rstrip() + "\n"
