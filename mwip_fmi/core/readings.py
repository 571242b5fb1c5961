"""Readings of the paper: named parameter sets for the choices its Section V leaves open or
may have printed differently (issue 12).

A :class:`Reading` changes the actual plant, the controllers' nominal model, the Table III
disturbances of the "paper" runs, the SMC gains and/or the sign of alpha.  ``printed`` is
Table II/III as printed and our documented choices (the default everywhere).  Each reading
is also a pair of ``.ssv`` files (``reading_<name>_plant.ssv``, ``reading_<name>_controller.ssv``)
generated from here into every SSP archive, and ``mwip-fmi reproduce --reading NAME``.
"""
from __future__ import annotations

import difflib

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from .params import ACTUAL, NOMINAL, SPECS, ParameterError
from .scenarios import Scenario

_R = SPECS["r"].default


@dataclass(frozen=True)
class Reading:
    """One reading: overrides applied on top of a scenario (see :func:`apply`)."""

    name: str
    text: str  # what is read differently, for the report
    plant: dict[str, float] = field(default_factory=dict)  # actual plant (m_b, I_b, D_w)
    nominal: dict[str, float] = field(default_factory=dict)  # the controllers' model
    dist: dict[str, Any] = field(default_factory=dict)  # Table III, "paper" runs only
    gains: dict[str, float] = field(default_factory=dict)  # each controller takes those it has (phi: the SMCs)
    alpha_sign: float = 1.0  # -1: the paper's alpha > 0 is a descent in our convention
    slope_deg: float | None = None  # Figs. 4-5's +-5 deg read as +-slope_deg (None: as printed)


def _body(m_b: float) -> Reading:
    """Actual body m_b between the two rows of Table II, I_b interpolated linearly alongside."""
    a, b = NOMINAL.m_b, ACTUAL.m_b
    I_b = NOMINAL.I_b + (ACTUAL.I_b - NOMINAL.I_b) * (m_b - a) / (b - a)
    return Reading(f"body_{m_b:.0f}", f"actual body m_b = {m_b:g} kg, I_b = {I_b:.4g} kg m^2 "
                   "(I_b interpolated between the rows of Table II)", plant={"m_b": m_b, "I_b": I_b})


_STD = {n: SPECS[n].default ** 2 for n in ("D_w_var", "D_b_var", "noise_var_th_b", "noise_var_dth_w",
                                           "noise_var_dth_b", "tau1_var")}
_DW = ACTUAL.D_w * _R ** 2  # N s/m times r^2 -> N m s/rad

READINGS: dict[str, Reading] = {r.name: r for r in [
    Reading("printed", "Table II and III as printed: actual body 310.6 kg / 65 kg m^2, controller model "
            "137.6 / 35; 'covariance' = variance; noise redrawn every 1 ms; phi = 0.05"),
    Reading("swapped", "the two rows of Table II swapped: plant body 137.6 kg / 35 kg m^2, controller model "
            "310.6 / 65", plant={"m_b": NOMINAL.m_b, "I_b": NOMINAL.I_b},
            nominal={"m_b": ACTUAL.m_b, "I_b": ACTUAL.I_b}),
    *[_body(m) for m in (NOMINAL.m_b, 180.85, 224.1, 267.35)],
    Reading("std", "Table III 'covariance' read as the standard deviation (variance = value^2; noise "
            "sigma = 0.01 instead of 0.1)", dist=_STD),
    Reading("noise_10ms", "measurement noise redrawn every 10 ms (held in between)", dist={"noise_period": 0.01}),
    Reading("noise_once", "measurement noise drawn once per run (a constant bias)", dist={"noise_period": 1e9}),
    Reading("std_10ms", "'covariance' as the standard deviation and noise redrawn every 10 ms",
            dist={**_STD, "noise_period": 0.01}),
    Reading("swapped_std", "the rows of Table II swapped and 'covariance' read as the standard deviation "
            "(the two readings combined)", plant={"m_b": NOMINAL.m_b, "I_b": NOMINAL.I_b},
            nominal={"m_b": ACTUAL.m_b, "I_b": ACTUAL.I_b}, dist=_STD),
    Reading("phi_0.01", "boundary layer phi = 0.01", gains={"phi": 0.01}),
    Reading("phi_0.2", "boundary layer phi = 0.2", gains={"phi": 0.2}),
    Reading("alpha_flipped", "the opposite sign convention for alpha (the paper's +5 deg is a descent)",
            alpha_sign=-1.0),
    Reading("dw_per_metre", f"D_w read per metre of travel: D_w r^2 = {_DW:.4g} N m s/rad on plant and model "
            "(variance times r^4)", plant={"D_w": _DW}, nominal={"D_w": _DW},
            dist={"D_w_var": SPECS["D_w_var"].default * _R ** 4}),
]}
DEFAULT = "printed"


def get(name: str) -> Reading:
    """The reading called ``name`` (a clear error lists the known ones)."""
    try:
        return READINGS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(READINGS), n=1)  # the core imports no other layer's helper
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ParameterError(f"unknown reading {name!r}{hint}; known: {', '.join(READINGS)}") from None


def apply(reading: Reading | str, sc: Scenario) -> Scenario:
    """``sc`` under ``reading``: its overrides first, the scenario's own on top (a scenario that
    sets the body, like the LQR on the nominal plant, keeps it); the slope of Figs. 4-5 and
    alpha's sign last.  Each controller takes the reading's gains it has (phi: SMC1 and SMC2)."""
    from .controllers import REGISTRY

    rd = get(reading) if isinstance(reading, str) else reading
    plant = {**rd.plant, **sc.plant}
    if rd.slope_deg is not None and sc.figure in ("fig4", "fig5") and plant.get("alpha", 0.0) != 0.0:
        plant["alpha"] = math.copysign(math.radians(rd.slope_deg), plant["alpha"])
    if "alpha" in plant:
        plant["alpha"] = rd.alpha_sign * plant["alpha"]
    own = set(REGISTRY[sc.controller].params.names())
    gains = {**{k: v for k, v in rd.gains.items() if k in own}, **sc.gains}
    dist = {**(rd.dist if sc.disturbances != "off" else {}), **sc.dist_overrides}
    return dataclasses.replace(sc, plant=plant, nominal={**rd.nominal, **sc.nominal}, gains=gains,
                               dist_overrides=dist)


def parameter_sets() -> dict[str, tuple[str, dict[str, Any]]]:
    """name -> (description, values) of the readings' .ssv files (plant and controller halves).

    A reading that changes nothing on one side gets no file for it; alpha_flipped has none:
    bind ``slope_m5.ssv`` for the paper's +5 deg and ``slope_p5.ssv`` for its -5 deg.
    """
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for rd in READINGS.values():
        if rd.name == DEFAULT:
            continue
        plant = {**rd.plant, **rd.dist}
        if plant:
            out[f"reading_{rd.name}_plant"] = (f"reading '{rd.name}', plant side: {rd.text}", plant)
        ctrl = {**rd.nominal, **rd.gains}
        if ctrl:
            side = "SMC controllers" if rd.gains else "controller model"
            out[f"reading_{rd.name}_controller"] = (f"reading '{rd.name}', {side}: {rd.text}", ctrl)
    return out


def check(reading: Reading) -> None:
    """Every value of ``reading`` is valid for its parameter (raises ParameterError naming it)."""
    for name, value in {**reading.plant, **reading.nominal, **reading.dist, **reading.gains}.items():
        SPECS[name].check(value)
    if not math.isfinite(reading.alpha_sign) or abs(reading.alpha_sign) != 1.0:
        raise ParameterError(f"reading {reading.name}: alpha_sign must be +1 or -1")
    if reading.slope_deg is not None and not 0.0 < reading.slope_deg < 90.0:
        raise ParameterError(f"reading {reading.name}: slope_deg = {reading.slope_deg!r} must lie in (0, 90) deg")


for _rd in READINGS.values():
    check(_rd)
