"""Run our SSP archives in two independent masters, to compare with ``mwip_fmi.cosim.run``.

* ``fmpy.ssp.simulate_ssp``: ignores ``ParameterBinding``s, so the parameter set is built
  here from the SSD's bindings and passed explicitly.  Its loop sets every connector to
  0.0 before the first step, then per step: set inputs, doStep, read outputs, propagate;
  it labels each row with the time at the *start* of the step although the values are
  those after it.  ``run_fmpy_ssp`` relabels rows with the time the values belong to.
* libcosim (``libcosimpy``): applies the ``.ssv`` bindings itself; a fixed-step Jacobi
  loop (step all, then transfer outputs to inputs).  Times are integers in nanoseconds.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .ssp import read_system


def fmpy_parameter_set(ssp: str | Path, overrides: dict[str, object] | None = None):
    """The SSD's bindings (then ``overrides``, "comp.name" -> value) as the
    ``fmpy.ssp.ssd.ParameterSet`` that ``simulate_ssp`` expects."""
    from fmpy.ssp.ssd import Parameter, ParameterSet

    desc = read_system(ssp)
    pset = ParameterSet()
    pset.parameters = []
    for comp in desc.components:
        for name, p in desc.parameters(comp).items():
            value = (overrides or {}).get(f"{comp}.{name}", p.value)
            pset.parameters.append(Parameter(name=f"{comp}.{name}", type=p.type, value=value, unit=p.unit))
    desc.workdir.cleanup()
    return pset


def run_fmpy_ssp(ssp: str | Path, stop: float, step: float,
                 overrides: dict[str, object] | None = None) -> np.ndarray:
    """``fmpy.ssp.simulate_ssp`` with the bound parameters; rows at the time their values hold."""
    from fmpy.ssp.simulation import simulate_ssp

    data = simulate_ssp(str(ssp), stop_time=stop, step_size=step,
                        parameter_set=fmpy_parameter_set(ssp, overrides))
    data["time"] = data["time"] + step
    # its `while time < stop` loop on an accumulated time may take one step too many
    return data[data["time"] <= stop + step / 2]


def run_libcosim(ssp: str | Path, stop: float, step: float, signals: dict[str, list[str]],
                 overrides: dict[str, object] | None = None) -> np.ndarray:
    """libcosim run of ``ssp``; ``signals`` = {component: [real variables]} recorded every step;
    ``overrides`` ("comp.name" -> value) are set as initial values over the SSP's bindings."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    ns = int(round(step * 1e9))
    n = int(round(stop / step))
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=ns)
    ts = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(ts)
    for key, value in (overrides or {}).items():
        comp, _, name = key.partition(".")
        idx = ex.slave_index_from_instance_name(comp)
        var = {v.name.decode(): v for v in ex.slave_variables(idx)}[name]
        setter = {CosimVariableType.REAL: ex.real_initial_value, CosimVariableType.INTEGER: ex.integer_initial_value,
                  CosimVariableType.BOOLEAN: ex.boolean_initial_value}[CosimVariableType(var.type)]
        setter(idx, var.reference, value)
    refs = {}
    for comp, names in signals.items():
        idx = ex.slave_index_from_instance_name(comp)
        vrs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        for name in names:
            refs[f"{comp}.{name}"] = (idx, vrs[name])
            ts.start_time_series(idx, vrs[name], CosimVariableType.REAL)
    if not ex.simulate_until(n * ns):
        raise RuntimeError(f"libcosim could not run {Path(ssp).name}")
    columns = {}
    times = None
    for key, (idx, vr) in refs.items():
        t, _steps, values = ts.time_series_real_samples(idx, vr, from_step=0, sample_count=n + 1)
        columns[key] = np.asarray(values, dtype=float)
        times = np.asarray(t, dtype=float) * 1e-9
    out = np.empty(len(times), dtype=[("time", float)] + [(k, float) for k in columns])
    out["time"] = times
    for k, v in columns.items():
        out[k] = v
    return out
