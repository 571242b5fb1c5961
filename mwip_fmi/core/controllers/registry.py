"""The controller registry: one record per controller kind, declared by its own module.

Every controller module of this package defines ``RECORD = ControllerRecord(...)``;
[`mwip_fmi.core.controllers`][mwip_fmi.core.controllers] collects them into [`REGISTRY`][REGISTRY] by scanning the
package.  The FMU interface and step model, the build (FMU slave scripts), the SSP
systems, the engines, the sweep and the report iterate the registry, so adding a
controller is adding a module (and its parameter rows in [`mwip_fmi.core.params`][mwip_fmi.core.params]).
"""
from __future__ import annotations

import difflib

from dataclasses import dataclass
from typing import Any, Callable, Iterator

from ..params import ParamSet, PlantParams
from ..signals import STATE_NAMES, Signal
from .base import Controller


@dataclass(frozen=True)
class GainSet:
    """A named parameter set of a controller (an ``.ssv`` file ``<name>.ssv``)."""

    name: str
    description: str
    values: dict[str, Any]


@dataclass(frozen=True)
class MonitorHooks:
    """What the assumption monitor needs from a sliding-mode controller.

    ds/dt = v + w x2' + x3' with ``w`` the gain named ``weight``; |Delta| <= the gain named
    ``beta``; ``equations`` are the paper's numbers of the F bound and the Delta bound;
    ``surface(plant, gains, x_eq)`` gives the surface-stability conditions at an equilibrium.
    """

    weight: str
    beta: str
    equations: tuple[str, str]
    surface: Callable[..., list]


@dataclass(frozen=True)
class ControllerRecord:
    """Everything the rest of the project needs to know about one controller kind."""

    kind: str  # short name: smc1, smc2, lqr, ...; the SSP system is plant_<kind>
    cls: type[Controller]  # cls(gains, nominal)
    params: type[ParamSet]  # its gains
    model_name: str  # FMU model identifier and slave class, e.g. MwipSMC1
    title: str  # one line: what it is, with the paper's equations
    diagnostic: Signal  # second output beside tau (s, e, ...)
    uses: tuple[str, ...] = STATE_NAMES[1:]  # measured inputs the law reads (ModelStructure dependencies)
    gain_sets: tuple[GainSet, ...] = ()  # the first one is bound in the SSP system
    monitor: MonitorHooks | None = None  # for the assumption monitor (sliding-mode controllers)
    baseline: bool = False  # a reference design beside the paper's controllers (reproduce rows)
    modelica: str | None = None  # the Modelica block, e.g. MWIP.Controllers.SMC1
    modelica_parameters: Callable[[], dict[str, float]] | None = None  # its defaults, if not the gains'
    rank: int = 100  # position in listings (build tables, SSP systems, reports)

    def __post_init__(self) -> None:
        unknown = set(self.uses) - set(STATE_NAMES)
        if unknown:
            raise ValueError(f"controller {self.kind!r}: uses unknown input(s) {', '.join(sorted(unknown))}; "
                             f"the measured inputs are {', '.join(STATE_NAMES)}")
        if not self.kind.isidentifier() or not self.model_name.isidentifier():
            raise ValueError(f"controller {self.kind!r}: kind and model_name must be identifiers")
        if self.diagnostic.name in (*STATE_NAMES, "tau", "dth_w_ref"):
            raise ValueError(f"controller {self.kind!r}: diagnostic {self.diagnostic.name!r} clashes "
                             "with an input or tau")
        # the class learns its names from here, the one place they are written
        self.cls.name, self.cls.diagnostic = self.kind, self.diagnostic.name

    def modelica_defaults(self) -> dict[str, float]:
        """The parameter defaults of the Modelica block (the gains', or a design's such as the LQR's K)."""
        return self.modelica_parameters() if self.modelica_parameters else self.params().as_dict()

    @property
    def system(self) -> str:
        """Name of its SSP system (plant + this controller)."""
        return f"plant_{self.kind}"

    @property
    def fmu_file(self) -> str:
        return f"{self.model_name}.fmu"

    def make(self, gains: ParamSet | None = None, nominal: PlantParams | None = None) -> Controller:
        """A controller instance with ``gains`` (default: the parameter defaults) and the nominal model."""
        from ..params import NOMINAL

        return self.cls(gains if gains is not None else self.params(), nominal or NOMINAL)


class Registry:
    """Controller records by kind, in registration order."""

    def __init__(self, records: "Registry | list[ControllerRecord] | tuple" = ()) -> None:
        self._records: dict[str, ControllerRecord] = {}
        for r in sorted(records, key=lambda r: r.rank):
            self.register(r)

    def register(self, record: ControllerRecord) -> ControllerRecord:
        for other in self._records.values():
            if record.kind == other.kind or record.model_name == other.model_name:
                raise ValueError(f"controller {record.kind!r} ({record.model_name}) is already registered "
                                 f"as {other.kind!r} ({other.model_name})")
        if record.kind == "plant":
            raise ValueError("'plant' is the plant's name, not a controller kind")
        self._records[record.kind] = record
        self._records = dict(sorted(self._records.items(), key=lambda kv: kv[1].rank))
        return record

    def __getitem__(self, kind: str) -> ControllerRecord:
        try:
            return self._records[kind.lower()]
        except KeyError:
            close = difflib.get_close_matches(kind.lower(), list(self._records), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"unknown controller {kind!r}{hint}; choose one of {', '.join(self._records)}") from None

    def __contains__(self, kind: object) -> bool:
        return kind in self._records

    def __iter__(self) -> Iterator[ControllerRecord]:
        return iter(self._records.values())

    def __len__(self) -> int:
        return len(self._records)

    def kinds(self) -> tuple[str, ...]:
        return tuple(self._records)

    def of(self, controller: Controller) -> ControllerRecord:
        """The record of a controller instance."""
        for r in self._records.values():
            if type(controller) is r.cls:
                return r
        raise ValueError(f"{type(controller).__name__} is not a registered controller")
