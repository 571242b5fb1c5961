"""Run a :class:`~mwip_fmi.scenarios.Scenario` through the FMU co-simulation or in process.

Both give identical numbers (tests check 1e-9; measured 0.0): ``"fmu"`` is what the
report uses, ``"reference"`` is the fast in-process path for searches and tests.
Results come back with short column names (``th_b``, ``tau``, ``s``, ...).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .controllers import LQR, SMC1, SMC2
from .params import ACTUAL, NOMINAL, DisturbanceParams, LQRParams, SMC1Params, SMC2Params
from .reference import simulate
from .results import SimResult
from .scenarios import REF, Scenario

ENGINES = ("fmu", "reference")
_GAINS = {"smc1": (SMC1, SMC1Params), "smc2": (SMC2, SMC2Params), "lqr": (LQR, LQRParams)}


def dist(sc: Scenario) -> DisturbanceParams:
    """The disturbance parameters of a scenario: its named set, then its overrides."""
    base = {"paper": DisturbanceParams(), "off": DisturbanceParams.OFF,
            "bias": DisturbanceParams(noise_period=1e9)}[sc.disturbances]
    return base.replace(**sc.dist_overrides)


def controller(sc: Scenario):
    """The controller of a scenario: its gains and its nominal model (:data:`NOMINAL` + overrides)."""
    ctrl_cls, gains_cls = _GAINS[sc.controller]
    return ctrl_cls(gains_cls(**sc.gains), NOMINAL.replace(**sc.nominal))


def run_scenario(sc: Scenario, engine: str = "fmu", out: Any = None) -> SimResult:
    """Run ``sc``; the result has columns time, th_w, th_b, dth_w, dth_b, *_meas, distance, tau1, tau, s."""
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
    ssv = {"paper": [], "off": ["plant=resources/disturbances_off.ssv"],
           "bias": ["plant=resources/disturbances_bias.ssv"]}[sc.disturbances]
    raw = run(ssp_path(f"plant_{sc.controller}"), stop=sc.t_stop, step=sc.h, set=sets, ssv=ssv, progress=False)
    diag = "controller.e" if sc.controller == "lqr" else "controller.s"
    names = [n for n in raw.names if n.startswith("plant.")]
    cols = ["time"] + [n[len("plant."):] for n in names if n != "plant.tau"] + ["tau", "s", "dth_w_ref"]
    data = np.empty(len(raw.data), dtype=[(c, np.float64) for c in cols])
    data["time"] = raw["time"]
    for n in names:
        if n != "plant.tau":
            data[n[len("plant."):]] = raw[n]
    data["tau"], data["s"], data["dth_w_ref"] = raw["controller.tau"], raw[diag], raw["controller.dth_w_ref"]
    return SimResult(data, raw.status, raw.stop_time, raw.message, raw.settings)
