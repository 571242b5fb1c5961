"""Run a :class:`~mwip_fmi.scenarios.Scenario` through the FMU co-simulation or in process.

Both give identical numbers (tests check 1e-9; measured 0.0): ``"fmu"`` is what the
report uses, ``"reference"`` is the fast in-process path for searches and tests.
Both name their columns the same way (``plant.th_b``, ``controller.tau``, see
:mod:`mwip_fmi.signals`); the FMU result also has the master's other columns.
"""
from __future__ import annotations

from typing import Any

from .controllers import REGISTRY
from .params import ACTUAL, NOMINAL, READINGS, DisturbanceParams
from .reference import simulate
from .results import SimResult
from .scenarios import REF, Scenario
from .signals import plant as plant_column

ENGINES = ("fmu", "reference")


def dist(sc: Scenario) -> DisturbanceParams:
    """The disturbance parameters of a scenario: its named set, then its overrides."""
    return READINGS[sc.disturbances].replace(**sc.dist_overrides)


def quiet() -> dict[str, str]:
    """``set=`` overrides of the master that switch Table III off (the switches of DisturbanceParams.OFF)."""
    on = DisturbanceParams()
    return {plant_column(k): _literal(v) for k, v in DisturbanceParams.OFF.as_dict().items() if v != getattr(on, k)}


def _literal(value: Any) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else repr(value)


def controller(sc: Scenario):
    """The controller of a scenario: its gains and its nominal model (:data:`NOMINAL` + the scenario's
    ``nominal`` overrides, e.g. a reading's)."""
    rec = REGISTRY[sc.controller]
    return rec.make(rec.params(**sc.gains), NOMINAL.replace(**sc.nominal))


def run_scenario(sc: Scenario, engine: str = "fmu", out: Any = None) -> SimResult:
    """Run ``sc``; the result has (at least) the columns of :func:`mwip_fmi.reference.columns`."""
    if engine == "reference":
        res = simulate(controller(sc), plant=ACTUAL.replace(**sc.plant),
                       dist=dist(sc), h=sc.h, t_stop=sc.t_stop, dth_w_ref=REF)
    elif engine == "fmu":
        res = _fmu(sc)
    else:
        raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
    res.settings.update(scenario=sc.key, engine=engine)
    return res


def _fmu(sc: Scenario) -> SimResult:
    from .build import ssp_path
    from .cosim import run

    sets = [f"plant.{k}={v!r}" for k, v in {**sc.plant, **sc.dist_overrides}.items()] + \
        [f"controller.{k}={v!r}" for k, v in {**sc.nominal, **sc.gains}.items()]
    ssv = [] if sc.disturbances == "paper" else [f"plant=resources/disturbances_{sc.disturbances}.ssv"]
    res = run(ssp_path(REGISTRY[sc.controller].system), stop=sc.t_stop, step=sc.h, set=sets, ssv=ssv, progress=False)
    if res.status == "interrupted":  # Ctrl-C stopped the run between steps: stop the caller too
        raise KeyboardInterrupt
    return res
