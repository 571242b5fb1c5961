"""Run a :class:`~mwip_fmi.core.scenarios.Scenario` through the FMU co-simulation or in process.

Both give identical numbers (tests check 1e-9; measured 0.0): ``"fmu"`` is what the
report uses, ``"reference"`` is the fast in-process path for searches and tests.  The ``"fmu"``
engine runs either FMU family (:data:`FMU_FAMILIES`): the pythonfmu FMUs (``plant_<kind>.ssp``) or
the standalone C FMUs (``plant_<kind>_standalone.ssp``, stepped by the master's C loop), which
give the pythonfmu FMUs' numbers bit for bit (tests/test_conformance.py, tests/test_standalone.py).
Both name their columns the same way (``plant.th_b``, ``controller.tau``, see
:mod:`mwip_fmi.core.signals`); the FMU result also has the master's other columns.  The ``"fmu"`` engine keeps one
:class:`FmuSession` per process: the FMUs are instantiated once and reset between runs.
"""
from __future__ import annotations

import atexit
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.controllers import REGISTRY
from ..core.params import ACTUAL, NOMINAL, READINGS, DisturbanceParams
from ..core.scenarios import REF, Scenario
from ..core.signals import plant as plant_column
from ..cosim.results import SimResult
from .reference import simulate

if TYPE_CHECKING:
    from ..cosim.ssp import SystemDescription

ENGINES = ("fmu", "reference")
FMU_FAMILIES = ("standalone", "pythonfmu")
"""The FMU families the ``"fmu"`` engine runs: the standalone C FMUs or the pythonfmu FMUs."""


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


def run_scenario(sc: Scenario, engine: str = "fmu", out: Any = None, fmus: str = "pythonfmu") -> SimResult:
    """Run ``sc``; the result has (at least) the columns of :func:`mwip_fmi.studies.reference.columns`.

    ``fmus``: the FMU family of the ``"fmu"`` engine (one of :data:`FMU_FAMILIES`)."""
    if fmus not in FMU_FAMILIES:
        raise ValueError(f"fmus must be one of {FMU_FAMILIES}, not {fmus!r}")
    if engine == "reference":
        res = simulate(controller(sc), plant=ACTUAL.replace(**sc.plant),
                       dist=dist(sc), h=sc.h, t_stop=sc.t_stop, dth_w_ref=REF)
    elif engine == "fmu":
        res = _fmu(sc, fmus)
    else:
        raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
    res.settings.update(scenario=sc.key, engine=engine)
    if engine == "fmu":
        res.settings.update(fmus=fmus)
    return res


class FmuSession:
    """The FMU engine's state in one process: each system read once, its FMUs instantiated once
    and reset (fmi2Reset) between runs, so a worker pays for loading only at its first run.

    A reset instance gives exactly the numbers of a fresh one; [`close`][mwip_fmi.studies.engine.FmuSession.close]
    frees the instances and removes the extracted archives.

    Examples
    --------
    >>> from mwip_fmi.studies.engine import FmuSession
    >>> session = FmuSession()
    >>> a = session.run("build/ssp/plant_lqr_standalone.ssp", stop=0.2, progress=False)
    >>> b = session.run("build/ssp/plant_lqr_standalone.ssp", stop=0.2, progress=False)  # no reload
    >>> bool((a["plant.th_b"] == b["plant.th_b"]).all()), len(session.systems)
    (True, 1)
    >>> session.close()
    """

    def __init__(self) -> None:
        from ..cosim.component import ComponentPool

        self.pool = ComponentPool()
        self.systems: dict[Path, SystemDescription] = {}

    def run(self, ssp: Path, **kwargs: Any) -> SimResult:
        """One run of the system ``ssp`` with this session's instances.

        Parameters
        ----------
        ssp
            An ``.ssp`` archive or ``.ssd`` file, read at its first run only.
        **kwargs
            What [`run`][mwip_fmi.cosim.master.run] takes (``stop``, ``set``, ``set_at``, ...).

        Returns
        -------
        SimResult
            As [`run`][mwip_fmi.cosim.master.run] returns it.
        """
        from ..cosim import read_system, run

        key = Path(ssp).resolve()
        if key not in self.systems:
            self.systems[key] = read_system(key)
        return run(self.systems[key], pool=self.pool, **kwargs)

    def close(self) -> None:
        """Free the FMU instances and remove the extracted archives."""
        self.pool.close()
        for desc in self.systems.values():
            if desc.workdir is not None:
                desc.workdir.cleanup()
        self.systems.clear()


_SESSION: FmuSession | None = None


def fmu_session() -> FmuSession:
    """This process's FMU session (created at the first FMU run, closed at exit)."""
    global _SESSION
    if _SESSION is None:
        from multiprocessing import util

        _SESSION = FmuSession()
        atexit.register(close_fmu_session)
        # a pool's worker process ends with os._exit: atexit does not run there, these do
        util.Finalize(None, close_fmu_session, exitpriority=10)
    return _SESSION


def close_fmu_session() -> None:
    """Free this process's FMU instances (the next FMU run loads them again)."""
    global _SESSION
    if _SESSION is not None:
        _SESSION.close()
        _SESSION = None


def system_path(controller: str, fmus: str = "pythonfmu") -> Path:
    """The built SSP archive (FMI 2.0) of ``controller``'s system with the FMUs of family ``fmus``."""
    from ..fmu import build, standalone

    system = REGISTRY[controller].system
    return standalone.ssp_path(system, build.DEFAULT_OUT) if fmus == "standalone" else build.ssp_path(system)


def _fmu(sc: Scenario, fmus: str) -> SimResult:

    sets = [f"plant.{k}={v!r}" for k, v in {**sc.plant, **sc.dist_overrides}.items()] + \
        [f"controller.{k}={v!r}" for k, v in {**sc.nominal, **sc.gains}.items()]
    ssv = [] if sc.disturbances == "paper" else [f"plant=resources/disturbances_{sc.disturbances}.ssv"]
    res = fmu_session().run(system_path(sc.controller, fmus), stop=sc.t_stop, step=sc.h, set=sets,
                            ssv=ssv, progress=False)
    if res.interrupted:  # Ctrl-C stopped the run (or came as it fell): stop the caller too
        raise KeyboardInterrupt
    return res
