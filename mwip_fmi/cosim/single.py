"""One FMU run alone by the master (``mwip-fmi run MODEL.fmu``): a system of one component.

The FMU becomes a [`SystemDescription`][mwip_fmi.cosim.ssp.SystemDescription] with one component
(named by its model identifier) and no connections, so the run, its results, its refusals and
its exit codes are those of an SSP system.  Start, stop and step come from the FMU's
DefaultExperiment; inputs from a CSV in fmpy's format, interpolated as fmpy's ``simulate_fmu``
does (its ``Input.interpolate``) and set at every communication point.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .archive import model_description
from .component import _names, exchanged_types, kind_of, not_exchanged, refuse_not_exchanged, typed_value, unsupported
from .errors import CosimError, SSPError, UnknownVariable
from .names import did_you_mean
from .results import SimResult
from .ssp import Component, SystemDescription
from .units import ssp_type


def fmu_system(fmu: str | Path) -> tuple[SystemDescription, Any]:
    """The one-component system of ``fmu`` and the FMU's fmpy model description."""
    path = Path(fmu)
    if not path.exists():
        raise CosimError(f"{path}: no such FMU")
    if not path.is_file():
        raise CosimError(f"{path}: not a regular file")
    try:
        md = model_description(path, path.name)
    except SSPError as e:
        raise CosimError(f"{e} (is {path.name} an FMU, a zip archive with a modelDescription.xml?)") from None
    name = _component_name(md)
    de = md.defaultExperiment
    start = _float(getattr(de, "startTime", None))
    desc = SystemDescription(name=name, ssd_path=path.resolve(), components={name: Component(name, path.resolve())},
                             connections=[], start_time=0.0 if start is None else start,
                             stop_time=_float(getattr(de, "stopTime", None)),
                             step_size=_float(getattr(de, "stepSize", None)), label=path.name)
    return desc, md


def _component_name(md: Any) -> str:
    """The model identifier (a C name: no dot, so ``NAME.variable`` splits at the first dot)."""
    for kind in (md.coSimulation, md.modelExchange, getattr(md, "scheduledExecution", None)):
        if kind is not None and kind.modelIdentifier:
            return kind.modelIdentifier
    return "model"


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def default_step(start: float, stop: float) -> float:
    """fmpy's rule for an FMU whose DefaultExperiment has no stepSize: 10^(round(log10(stop - start)) - 3)."""
    return float(10 ** (np.round(np.log10(stop - start)) - 3))


def read_inputs(path: str | Path, md: Any) -> np.ndarray:
    """An input CSV in fmpy's format (a ``time`` column, then one column per input), checked
    against the FMU's inputs and tunable parameters (what fmpy's ``Input`` sets)."""
    from fmpy.util import read_csv

    p = Path(path)
    if not p.is_file():
        raise CosimError(f"--input {path}: no such file")
    try:
        signals = read_csv(str(p))
    except Exception as e:  # numpy's genfromtxt: a ragged row, text in a number column
        raise CosimError(f"--input {path}: not a CSV of numbers with a header row ({type(e).__name__}: {e})") from None
    names = signals.dtype.names or ()
    if len(names) < 2 or names[0].lower() != "time" or signals.ndim != 1 or len(signals) < 1:
        raise CosimError(f"--input {path}: expected a header 'time,<input>,...' and at least one row "
                         f"(fmpy's input format); the header is {','.join(names) or 'empty'}")
    t = signals[names[0]]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise CosimError(f"--input {path}: the time column must be finite and non-decreasing")
    settable = {v.name: v for v in md.modelVariables if v.causality == "input" or v.variability == "tunable"}
    skipped = not_exchanged(md)
    for n in names[1:]:
        if n in skipped:
            raise refuse_not_exchanged(md, n, f"--input {path}: column {n!r}")
        if n not in settable:
            inputs = [v for v, x in settable.items() if x.causality == "input"]
            raise UnknownVariable(f"--input {path}: column {n!r} is no input of the FMU"
                                  f"{did_you_mean(n, list(settable))}; its inputs: {', '.join(inputs) or 'none'}",
                                  component="", variable=n)
        if not np.all(np.isfinite(signals[n].astype(np.float64))):
            raise CosimError(f"--input {path}: column {n!r} has a value that is not a finite number")
    return signals


def input_values(signals: np.ndarray, md: Any, times: np.ndarray, after_event: bool = True) -> dict[str, np.ndarray]:
    """Each input column at ``times``, as fmpy's ``Input.apply`` computes it: linear interpolation for
    continuous Real inputs, the last value for discrete ones; at a time given twice (an event) the
    second value (``after_event``, what fmpy applies before each step) or the first (in Initialization
    Mode)."""
    from fmpy.simulation import Input

    names = signals.dtype.names
    t = signals[names[0]]
    variables = {v.name: v for v in md.modelVariables}
    out = {}
    for n in names[1:]:
        v = variables[n]
        discrete = not (v.type in ("Real", "Float64", "Float32") and v.variability not in ("discrete", "tunable"))
        table = np.asarray(signals[n], dtype=np.float64)[None, :]
        out[n] = np.array([Input.interpolate(float(x), t, table, discrete=discrete, after_event=after_event)[0][0]
                           for x in times])
    return out


def run_fmu(fmu: str | Path, *, start: float | None = None, stop: float | None = None, step: float | None = None,
            set: list[str] | dict[str, Any] | None = None, input: str | Path | None = None,
            progress: bool | None = None, record_every: int = 1, tolerance: float | None = None) -> SimResult:
    """Run one FMU alone: the Python side of ``mwip-fmi run MODEL.fmu``.

    A co-simulation FMU is stepped by the master; an FMU that offers only Model Exchange is
    integrated by fmpy's ``simulate_fmu`` with CVODE (``mwip_fmi.cosim.integrate``), with the same
    rows, columns and endings; ``settings["solver"]`` says which.

    Parameters
    ----------
    fmu
        An FMI 2.0 or 3.0 co-simulation or Model Exchange FMU (ours or anyone's).
    start, stop, step
        Start time, stop time and communication step (s); by default the FMU's DefaultExperiment
        (a missing stepSize: fmpy's rule, 10^(round(log10(stop - start)) - 3) s).
    set
        Start values of parameters or inputs by the FMU's own names, ``["th_b0=0.1"]`` or ``{"th_b0": 0.1}``.
    input
        A CSV in fmpy's format (``time`` then one column per input), applied at every
        communication point as fmpy's ``simulate_fmu`` applies it.
    progress, record_every
        As for [`run`][mwip_fmi.cosim.master.run].
    tolerance
        A Model Exchange FMU only: CVODE's relative tolerance (default: the DefaultExperiment's
        tolerance, else fmpy's 1e-5).

    Returns
    -------
    SimResult
        Columns ``time`` and ``<model identifier>.<variable>`` for every input and output.

    Examples
    --------
    >>> from mwip_fmi.cosim.single import run_fmu
    >>> res = run_fmu("build/fmus/standalone/MwipPlant.fmu", stop=0.1, set=["m_b=137.6"], progress=False)
    >>> res.status, len(res.data), res.names[:2]
    ('completed', 101, ('time', 'MwipPlant.th_w'))
    """
    from .master import parse_assignments, run

    desc, md = fmu_system(fmu)
    name = next(iter(desc.components))
    me = md.coSimulation is None
    problem = unsupported(md, desc.label, model_exchange=True)
    if problem:
        raise CosimError(f"component {name!r}: {problem}")
    if tolerance is not None and not me:
        raise CosimError(f"--tolerance applies to a Model Exchange FMU (CVODE's relative tolerance); {desc.label} "
                         "is a co-simulation FMU, which integrates itself over each communication step")
    skipped = not_exchanged(md)
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    if outputs and all(v.name in skipped for v in outputs):
        raise CosimError(f"component {name!r}: {desc.label} has no output the master can record "
                         f"({_names([f'{v.name}: {kind_of(v)}' for v in outputs])}): it exchanges "
                         f"{exchanged_types(md)}")
    t0 = desc.start_time if start is None else start
    t1 = desc.stop_time if stop is None else stop
    if t1 is None:
        raise CosimError(f"{desc.label}: its DefaultExperiment has no stopTime; give one with --stop")
    h = step
    if h is None:
        h = desc.step_size if desc.step_size is not None else (
            default_step(float(t0), float(t1)) if _finite(t0) and _finite(t1) and float(t1) > float(t0) else None)
    sets = {f"{name}.{k}": v for k, v in parse_assignments(set, "--set").items()}
    timed: list[tuple[float, str, Any]] = []
    signals = read_inputs(input, md) if input is not None else None
    if signals is not None and _finite(t0) and _finite(t1) and h is not None and _finite(h) and h > 0:
        n = int(round((float(t1) - float(t0)) / float(h)))
        times = float(t0) + np.arange(max(n, 0) + 1) * float(h)
        first = input_values(signals, md, times[:1], after_event=False)
        for var, values in input_values(signals, md, times[:-1]).items():
            key = f"{name}.{var}"
            if key in sets:
                raise CosimError(f"--set {var}=... and --input both give input {var!r}: keep one")
            sets[key] = first[var][0]  # in Initialization Mode, as fmpy: the value before an event at t0
            timed += [(float(t), key, float(x)) for t, x in zip(times, values)]  # before each step
    if me:
        result = _run_me(desc, md, name, t0, t1, h, sets, signals, tolerance, progress, record_every)
        result.settings.update(system=desc.label, fmu=str(Path(fmu)), input=None if input is None else str(input),
                               sets=parse_assignments(set, "--set"),
                               outputs=[f"{name}.{v.name}" for v in outputs if v.name not in skipped])
        if skipped:
            result.settings["not_exchanged"] = {name: [f"{n} ({kind_of(v)})" for n, v in skipped.items()]}
        return result
    try:
        result = run(desc, start=t0, stop=t1, step=h, set=sets, set_at=timed, progress=progress,
                     record_every=record_every)
    except CosimError as e:  # the user's names had no component prefix: the message neither
        text = str(e).replace(f"--set {name}.", "--set ", 1)
        if isinstance(e, UnknownVariable):
            raise UnknownVariable(text, e.component, e.variable) from None
        raise type(e)(text) from None
    result.settings.update(system=desc.label, fmu=str(Path(fmu)), set_at=[],
                           input=None if input is None else str(input),
                           outputs=[f"{name}.{v.name}" for v in outputs if v.name not in skipped])
    result.settings["sets"] = {k.partition(".")[2]: v for k, v in result.settings["sets"].items()
                               if signals is None or k.partition(".")[2] not in signals.dtype.names}
    return result


def _run_me(desc: SystemDescription, md: Any, name: str, t0: Any, t1: Any, h: Any, sets: dict[str, Any],
            signals: np.ndarray | None, tolerance: float | None, progress: bool | None,
            record_every: int) -> SimResult:
    """A Model Exchange FMU: the times and start values checked as the master checks them, then
    fmpy's CVODE (``mwip_fmi.cosim.integrate``)."""
    from .integrate import run_model_exchange
    from .master import check_times

    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise CosimError(f"record_every (--record-every) = {record_every!r} must be an integer >= 1")
    t0, t1, h, _ = check_times(desc, t0, t1, h)
    variables = {v.name: v for v in md.modelVariables}
    skipped = not_exchanged(md)
    starts = {}
    for key, value in sets.items():
        var = key.partition(".")[2]
        if var not in variables:
            settable = {n: v.description for n, v in variables.items() if v.causality in ("parameter", "input")}
            raise UnknownVariable(f"--set {var}: component {name!r} ({desc.label}) has no variable {var!r}"
                                  f"{did_you_mean(var, settable, settable)}", component=name, variable=var)
        v = variables[var]
        if v.causality not in ("parameter", "input"):
            raise CosimError(f"--set {var}: {var!r} is {_a(v.causality)} variable, not a parameter or input")
        if var in skipped:
            raise refuse_not_exchanged(md, var, f"--set {var}")
        starts[var] = typed_value(v, value, f"--set {var}", var)
    for var in (signals.dtype.names[1:] if signals is not None else ()):
        starts.pop(var, None)  # fmpy applies the input table itself (the value before an event at t0 first)
    columns = ([v.name for v in md.modelVariables if v.causality == "output" and v.name not in skipped
                and ssp_type(v) == "Real"]
               + [v.name for v in md.modelVariables if v.causality == "output" and v.name not in skipped
                  and ssp_type(v) != "Real"]
               + [v.name for v in md.modelVariables if v.causality == "input" and v.name not in skipped])
    return run_model_exchange(desc.components[name].source, md, name, t0, t1, h, starts, signals, columns,
                              tolerance, progress, record_every)


def _a(word: str) -> str:
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False
