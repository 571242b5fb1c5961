"""Shared test helpers: build once, a minimal FMU2Slave loop, the quiet settings."""
from __future__ import annotations

import math

import numpy as np

from mwip_fmi.build import build_fmus, build_ssps, fmu_path, ssp_path
from mwip_fmi.engine import quiet

QUIET = quiet()
"""Table III switched off (deterministic, noise-free)."""

_BUILT = False


def ensure_built() -> None:
    """Build the FMUs and SSP archives once per session (skipped when up to date)."""
    global _BUILT
    if not _BUILT:
        infos = build_fmus()
        assert all(i.ok for i in infos), [i.problems for i in infos]
        assert all(i.ok for i in build_ssps())
        _BUILT = True


def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))
    return float(np.max(np.abs(np.asarray(a[:n]) - np.asarray(b[:n]))))


__all__ = ["QUIET", "ensure_built", "fmu_path", "ssp_path", "max_abs_diff", "math"]
