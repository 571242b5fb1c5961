"""What a report is made of: a run with its measures, a claim of the paper judged on runs,
and everything ``mwip-fmi reproduce`` hands to REPORT.md."""
from __future__ import annotations

from dataclasses import dataclass

from ..core.scenarios import Scenario
from ..cosim.results import SimResult
from ..studies import study
from ..studies.monitor import Metrics, Monitor


@dataclass
class Run:
    scenario: Scenario
    result: SimResult
    metrics: Metrics
    monitor: Monitor | None


@dataclass
class Claim:
    claim: str
    paper: str
    measured: str
    holds: bool | None
    settings: str
    why: str = ""


@dataclass
class Outputs:
    """Everything a report is made of."""

    reading: str
    engine: str
    runs: dict[str, Run]
    claims: list[Claim]
    slopes: list[study.SlopeResult]
    causal: list[study.CausalRow]
    lqr: list[study.LQRPoint]
    lqr_best: list[study.LQRPoint]
    readings: list[study.ReadingResult]
    figures: dict[str, str]
    gifs: dict[str, str]
    seconds: float = 0.0
    fmus: str = ""  # the FMU family of the "fmu" engine (standalone, pythonfmu); "" for the reference engine
