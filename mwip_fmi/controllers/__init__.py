"""Controllers: measured state (and time) -> motor torque tau."""
from .base import ControlOutput, Controller, Measured, SlidingMode, Surface, drift_and_gain, sat, smc_torque
from .lqr import LQR, linearize, lqr
from .smc1 import SMC1
from .smc2 import SMC2

__all__ = ["ControlOutput", "Controller", "Measured", "SlidingMode", "Surface", "drift_and_gain", "sat",
           "smc_torque", "LQR", "SMC1", "SMC2", "linearize", "lqr", "make_controller"]


def make_controller(kind: str, gains=None, nominal=None) -> Controller:
    """Controller by name ("smc1", "smc2", "lqr") with optional gains and nominal model."""
    from ..params import NOMINAL

    classes = {"smc1": SMC1, "smc2": SMC2, "lqr": LQR}
    try:
        cls = classes[kind.lower()]
    except KeyError:
        raise ValueError(f"unknown controller {kind!r}; choose one of {', '.join(classes)}") from None
    args = [] if gains is None else [gains]
    return cls(*args, nominal=nominal or NOMINAL)
