"""Controllers: measured state (and time) -> motor torque tau, and their registry.

Every module here that defines ``RECORD`` (a [`ControllerRecord`][mwip_fmi.core.controllers.registry.ControllerRecord]) is a controller
kind: [`REGISTRY`][mwip_fmi.core.controllers.REGISTRY] collects them by scanning this package, so a new controller is a
new module, and its class is exported from here like the others.
"""
import importlib
import pkgutil

from .base import Controller, ControlOutput, Measured, SlidingMode, Surface, drift_and_gain, sat, smc_torque
from .lqr import linearize, lqr
from .registry import ControllerRecord, GainSet, MonitorHooks, Registry


def discover() -> Registry:
    """The records of every controller module of this package (also inside an FMU's bundled core)."""
    records = []
    for info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f".{info.name}", __name__)
        if isinstance(getattr(module, "RECORD", None), ControllerRecord):
            records.append(module.RECORD)
    return Registry(records)


REGISTRY = discover()
"""Every controller kind of the package: smc1, smc2, lqr, ..."""
globals().update({r.cls.__name__: r.cls for r in REGISTRY})  # SMC1, SMC2, LQR, ...

__all__ = ["ControlOutput", "Controller", "Measured", "SlidingMode", "Surface", "drift_and_gain", "sat",
           "smc_torque", "linearize", "lqr",
           "make_controller", "ControllerRecord", "GainSet", "MonitorHooks", "Registry", "REGISTRY",
           *(r.cls.__name__ for r in REGISTRY)]


def make_controller(kind: str, gains=None, nominal=None) -> Controller:
    """Controller by kind ("smc1", "smc2", "lqr", ...) with optional gains and nominal model.

    Parameters
    ----------
    kind
        A registered kind: ``REGISTRY.kinds()`` lists them.
    gains
        Its gain set (``SMC1Params``, ...); default: the kind's defaults.
    nominal
        The design model; default ``NOMINAL``.

    Returns
    -------
    Controller
        A fresh instance (call ``start`` before the first ``output``).

    Examples
    --------
    >>> from mwip_fmi.core.controllers import make_controller
    >>> from mwip_fmi.core.params import SMC1Params
    >>> type(make_controller("smc1", SMC1Params(lam1=15.0))).__name__
    'SMC1'
    """
    return REGISTRY[kind].make(gains, nominal)
