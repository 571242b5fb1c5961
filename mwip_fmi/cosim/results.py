"""Simulation results: a numpy structured array plus how and when the run ended."""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np


@dataclass
class SimResult:
    """Result of one run: ``data`` has a ``time`` column and one per signal.

    Columns are named ``component.signal`` (``plant.th_b``, ``controller.tau``; see
    `mwip_fmi.core.signals`) by the reference simulator and the co-simulation master alike;
    ``result["plant.th_b"]`` is a column, in the unit of the FMU variable (rad, rad/s, N.m).

    Attributes
    ----------
    data : numpy.ndarray
        Structured array, one row per recorded communication point, ``time`` (s) first.
    status : str
        ``"completed"``, ``"fallen"``, ``"error"`` or ``"interrupted"`` (Ctrl-C).
    stop_time : float
        The last recorded time (s).
    message : str
        Why a run stopped early (empty when it completed).
    settings : dict
        How it was run: algorithm, step, the parameters set, dropped or unconnected.

    Examples
    --------
    >>> from mwip_fmi.studies.reference import simulate
    >>> res = simulate("lqr", t_stop=0.01)
    >>> res.ok, res.status, float(res["time"][-1])
    (True, 'completed', 0.01)
    """

    data: np.ndarray
    status: str = "completed"
    stop_time: float = math.nan
    message: str = ""
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "completed"

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    @property
    def names(self) -> tuple[str, ...]:
        return self.data.dtype.names or ()

    def summary(self) -> str:
        s = f"{self.status} at t = {self.stop_time:.6g} s ({len(self.data)} points)"
        return s + (f": {self.message}" if self.message else "")

    def write_csv(self, path: str | Path) -> Path:
        """Write ``data`` as CSV that ``fmpy.util.read_csv`` reads back."""
        return write_csv(self.data, path)


def to_structured(names: Sequence[str], rows: Sequence[Sequence[float]]) -> np.ndarray:
    """Rows of floats -> structured array with float64 columns ``names``."""
    dtype = np.dtype([(n, np.float64) for n in names])
    arr = np.empty(len(rows), dtype=dtype)
    if rows:
        flat = np.asarray(rows, dtype=np.float64)
        for i, n in enumerate(names):
            arr[n] = flat[:, i]
    return arr


def write_csv(data: np.ndarray, path: str | Path) -> Path:
    """CSV with a header of column names, full double precision ("%.17g")."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = data.dtype.names or ()
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([_safe_header(n) for n in names])
        for row in data:
            w.writerow([_fmt(v) for v in row])
    return path


def _safe_header(name: str) -> str:
    """A column name a spreadsheet would take for a formula (=, +, -, @, tab, CR first; the names
    come from the SSD's component names) is written with a leading apostrophe (OWASP's advice)."""
    return "'" + name if name[:1] in ("=", "+", "-", "@", "\t", "\r") else name


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    return f"{float(v):.17g}"
