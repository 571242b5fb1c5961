"""A Model Exchange FMU run alone (``mwip-fmi run MODEL.fmu`` of an FMU with no co-simulation
interface): integrated by fmpy's ``simulate_fmu`` with CVODE, its results and its ending in the
master's terms.

The master steps co-simulation FMUs and has no ODE solver; an FMU that offers only Model Exchange
is handed to fmpy, whose loop (CVODE between events, time, state and input events, the event
iteration) is the one ``fmpy simulate`` runs.  What this module adds is what a run of the master
gives: one row per communication point (the values after any event there), the columns
``<model identifier>.<variable>`` of every input and output the master exchanges, an FMU that asks
to terminate (the MWIP plant's fall) as a stop with the FMU's message and a last row at the time it
stopped, a failed FMI call as an error with the rows before it, Ctrl-C between integrator steps,
and which solver and tolerance were used in ``settings``.
"""
from __future__ import annotations

import contextlib
import io
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CosimError
from .results import SimResult

SOLVER = "CVODE"
"""fmpy's variable-step BDF solver (SUNDIALS CVODE), the one ``fmpy simulate`` uses by default."""
DEFAULT_TOLERANCE = 1e-5
"""CVODE's relative tolerance when neither --tolerance nor the DefaultExperiment gives one (fmpy's default)."""


def tolerance_of(md: Any, tolerance: float | None) -> tuple[float, str]:
    """CVODE's relative tolerance and where it comes from: ``tolerance`` (--tolerance), else the
    DefaultExperiment's, else fmpy's default."""
    de = md.defaultExperiment
    if tolerance is not None:
        value, source = tolerance, "--tolerance"
    elif de is not None and de.tolerance is not None:
        value, source = de.tolerance, "the FMU's DefaultExperiment"
    else:
        value, source = DEFAULT_TOLERANCE, "fmpy's default"
    try:
        rtol = float(value)
    except (TypeError, ValueError):
        raise CosimError(f"relative tolerance {value!r} ({source}) is not a number") from None
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise CosimError(f"relative tolerance {value!r} ({source}) must be a number in (0, 1), e.g. 1e-8")
    return rtol, source


def run_model_exchange(path: Path, md: Any, name: str, t0: float, t1: float, h: float, starts: dict[str, Any],
                       signals: np.ndarray | None, columns: list[str], tolerance: float | None,
                       progress: bool | None, record_every: int) -> SimResult:
    """Integrate the Model Exchange FMU ``path`` from ``t0`` to ``t1`` with CVODE, one row every ``h``.

    ``starts``: start values by the FMU's own names (typed, checked by the caller); ``signals``: an
    input table in fmpy's format or None; ``columns``: the FMU's variables to record (outputs, then
    inputs)."""
    import fmpy
    from fmpy import extract, simulate_fmu
    from fmpy.simulation import instantiate_fmu

    from .loop import InterruptFlag, _progress

    rtol, source = tolerance_of(md, tolerance)
    n_steps = int(round((t1 - t0) / h))
    settings: dict[str, Any] = dict(start=t0, stop=t1, step=h, interface="Model Exchange",
                                    solver=f"{SOLVER} (fmpy {fmpy.__version__} simulate_fmu)",
                                    tolerance=rtol, tolerance_from=source, algorithm=f"Model Exchange, {SOLVER}",
                                    record_every=record_every)
    log: list[tuple[str, str]] = []
    clock = {"t": t0, "log": 0}  # the time of the FMU's last fmiXSetTime and the log length then

    def logger(*args: Any) -> None:  # FMI 2.0: (env, instance, status, category, message); 3.0: no instance
        status, message = args[-3], args[-1]
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        log.append((_status(status), text))

    unzipdir = extract(str(path))
    stop_request = InterruptFlag()
    bar = _progress(n_steps, progress)
    rows: list[Any] = []  # fmpy's Recorder, kept from the first finished step (for a run that fails)
    fmu = None
    try:
        try:
            fmu = instantiate_fmu(unzipdir, md, "ModelExchange", debug_logging=True, logger=logger)
        except Exception as e:
            raise CosimError(f"component {name!r}: cannot instantiate {path.name}: {e}{_last(log)}") from None
        set_time = fmu.setTime

        def timed(time: float) -> None:  # every fmiXSetTime: the last one is the time the run reached
            clock["t"], clock["log"] = time, len(log)
            set_time(time)
        fmu.setTime = timed  # type: ignore[method-assign]

        def step_finished(time: float, recorder: Any) -> bool:
            if not rows:
                rows.append(recorder)
            if bar is not None:
                done = min(n_steps, int((time - t0) / h))
                if done - bar.n >= 200 or done == n_steps:
                    bar.update(done - bar.n)
            return not stop_request.hit

        status, message = "completed", ""
        said = io.StringIO()  # fmpy prints "missing input for variable" for an input the table lacks
        try:
            with contextlib.redirect_stdout(said):
                data = simulate_fmu(unzipdir, model_description=md, fmu_instance=fmu, fmi_type="ModelExchange",
                                    solver="CVode", start_time=t0, stop_time=t1, output_interval=h,
                                    relative_tolerance=rtol, record_events=False, start_values=dict(starts),
                                    input=signals, output=columns, step_finished=step_finished)
        except Exception as e:  # a failed FMI call: fmpy raises; the rows recorded up to there are kept
            data = rows[0].result() if rows else None
            what = f"{type(e).__name__}: {e}{_last(log)}"
            if data is None or len(data) == 0:  # before the first step (initialization): nothing to keep
                raise CosimError(f"component {name!r}: {what}") from None
            status = "error"
            message = (f"{name}: {what} (at t = {clock['t']:.9g} s; the run stopped there, the rows before it are "
                       "complete)")
        for line in said.getvalue().splitlines():
            if "missing input for variable" not in line:  # an input the table lacks stays at its start value
                print(f"fmpy: {line}", file=sys.stderr)
        table = _rows(data, columns, name)
        t_end = clock["t"]
        if stop_request.hit:  # also one in the step of a fall or an error: the command stops too
            settings["signal"] = stop_request.name
        if status == "completed" and stop_request.hit:
            status = "interrupted"
            message = (f"interrupted ({stop_request.name}) at t = {table['time'][-1]:.9g} s; "
                       "rows up to there are complete")
        elif status == "completed" and not _close(float(table["time"][-1]), t_end):
            # the FMU asked to terminate (the plant's fall) at t_end, which fmpy did not record: the
            # values it stopped with (fmiXTerminate allows reading them) are the last row
            last = _read(fmu, md, columns, t_end)
            table = np.concatenate([table, np.zeros(1, dtype=table.dtype)])
            for i, c in enumerate(table.dtype.names):
                table[c][-1] = last[i]
        if status == "completed" and not _close(t_end, t1):
            msgs = [m for st, m in log[clock["log"]:] if st != "OK"] or [
                f"{name}: the FMU asked to terminate the simulation at t = {t_end:.9g} s"]
            fallen = f"{name}.fallen" in table.dtype.names and table[f"{name}.fallen"][-1] == 1.0
            status = "fallen" if fallen else "error"
            message = f"{' | '.join(msgs)} (at an event at t = {t_end:.9g} s; the run stopped there)"
    finally:
        if bar is not None:
            bar.close()
        stop_request.restore()
        if fmu is not None:
            try:
                fmu.freeInstance()
            except Exception:
                pass  # an FMU that failed may refuse even that
        shutil.rmtree(unzipdir, ignore_errors=True)
    if record_every > 1 and len(table) > 1:
        keep = np.zeros(len(table), dtype=bool)
        keep[::record_every] = True
        keep[-1] = True
        table = table[keep]
    settings["log"] = [f"{s}: {m}" for s, m in log if s != "OK"][-20:]
    return SimResult(table, status, float(table["time"][-1]), message, settings)


def _rows(data: Any, columns: list[str], name: str) -> np.ndarray:
    """fmpy's result as the master's rows: float64 columns ``time``, ``<name>.<variable>``, on the
    communication points (fmpy samples there; a time given twice keeps the last row)."""
    out = np.empty(len(data), dtype=[("time", np.float64)] + [(f"{name}.{c}", np.float64) for c in columns])
    out["time"] = data["time"]
    for c in columns:
        out[f"{name}.{c}"] = np.asarray(data[c], dtype=np.float64)
    if len(out) > 1:  # a repeated time (an event on a communication point): the values after it
        last = np.append(np.diff(out["time"]) > 0, True)
        out = out[last]
    return out


def _read(fmu: Any, md: Any, columns: list[str], t: float) -> list[float]:
    """The recorded variables' values now (after fmiXTerminate), time first; NaN where a get fails."""
    variables = {v.name: v for v in md.modelVariables}
    values = [t]
    fmi3 = md.fmiVersion.startswith("3")
    for c in columns:
        v = variables[c]
        kind = {"Real": "Real", "Float64": "Float64", "Integer": "Integer", "Enumeration": "Integer",
                "Int32": "Int32", "Boolean": "Boolean"}[v.type]
        try:
            got = getattr(fmu, "get" + kind)([v.valueReference], 1) if fmi3 else getattr(fmu, "get" + kind)(
                [v.valueReference])
            values.append(float(got[0]))
        except Exception:
            values.append(math.nan)
    return values


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def _status(code: int) -> str:
    from .component import status_name

    return status_name(int(code))


def _last(log: list[tuple[str, str]], n: int = 2) -> str:
    msgs = [m for s, m in log[-n:] if s != "OK"]
    return ("; FMU says: " + " | ".join(msgs)) if msgs else ""
