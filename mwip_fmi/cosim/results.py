"""Simulation results: a numpy structured array plus how and when the run ended."""
from __future__ import annotations

import csv
import ctypes
import importlib.util
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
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

    @property
    def interrupted(self) -> bool:
        """Ctrl-C or SIGTERM stopped the run, or came in the step where it fell or failed (its
        status stays "fallen" or "error"): either way the command stops, not only this run."""
        return self.status == "interrupted" or "signal" in self.settings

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


CSV_CHUNK = 8192
"""Rows formatted per call of the C writer (a buffer of about 25 bytes per value)."""


def write_csv(data: np.ndarray, path: str | Path) -> Path:
    """CSV with a header of column names, full double precision ("%.17g": read back, every value
    is the same double).  The rows are formatted in C (``cosim/csvout.c``) when it was compiled
    at install, else in Python; the bytes are the same."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = data.dtype.names or ()
    lib = _csv_lib()
    with path.open("w", newline="") as f:
        csv.writer(f).writerow([_safe_header(n) for n in names])
        if lib is None or not names:
            w = csv.writer(f)
            for row in data:
                w.writerow([_fmt(v) for v in row])
            return path
        f.flush()
        table = as_matrix(data)
        buf = np.empty(CSV_CHUNK * len(names) * lib.mwcsv_max_chars(), dtype=np.uint8)
        for start in range(0, len(table), CSV_CHUNK):
            chunk = np.ascontiguousarray(table[start:start + CSV_CHUNK])
            n = lib.mwcsv_rows(chunk.ctypes.data, len(chunk), len(names), buf.ctypes.data, len(buf))
            if n < 0:
                raise ValueError(f"the C CSV writer refused a chunk of {len(chunk)} rows x {len(names)} columns")
            f.buffer.write(buf[:n].data)
    return path


FORMATS = ("csv", "parquet", "mat")
"""Result formats of ``mwip-fmi run --format``: CSV (fmpy's ``read_csv``, pandas, a spreadsheet),
Parquet (pandas, polars, pyarrow, DuckDB, MATLAB's ``parquetread``; needs pyarrow) and MAT 5
(MATLAB and Octave ``load``, ``scipy.io.loadmat``)."""


def write_results(data: np.ndarray, path: str | Path, fmt: str = "csv") -> Path:
    """``data`` in format ``fmt`` (one of :data:`FORMATS`); every format keeps the doubles exactly."""
    if fmt == "csv":
        return write_csv(data, path)
    if fmt == "parquet":
        return write_parquet(data, path)
    if fmt == "mat":
        return write_mat(data, path)
    raise ValueError(f"result format {fmt!r} is not one of {', '.join(FORMATS)}")


def format_problem(fmt: str) -> str | None:
    """Why results cannot be written in ``fmt`` here (checked before a run), or None."""
    if fmt not in FORMATS:
        return f"result format {fmt!r} is not one of {', '.join(FORMATS)}"
    if fmt == "parquet":
        try:
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            return 'Parquet results need pyarrow: pip install "mwip-fmi[parquet]" (or --format csv)'
    return None


def write_parquet(data: np.ndarray, path: str | Path) -> Path:
    """A Parquet table, one float64 column per signal under its name (``plant.th_b``)."""
    problem = format_problem("parquet")
    if problem:
        from .files import OutputError

        raise OutputError(problem)
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = data.dtype.names or ()
    table = pa.table({n: np.ascontiguousarray(data[n]) for n in names})
    pq.write_table(table, str(path), use_dictionary=False)  # measured doubles repeat rarely: 7x less CPU
    return Path(path)


def write_mat(data: np.ndarray, path: str | Path) -> Path:
    """A MAT 5 file: ``data`` (points x signals, double) and ``names`` (a cell array of the column
    names, the signal names are not MATLAB identifiers): in MATLAB
    ``S = load(f); th_b = S.data(:, strcmp(S.names, 'plant.th_b'))``."""
    from scipy.io import savemat

    names = data.dtype.names or ()
    cells = np.empty((1, len(names)), dtype=object)
    cells[0, :] = list(names)
    savemat(str(path), {"data": as_matrix(data), "names": cells}, do_compression=False, oned_as="column")
    return Path(path)


def as_matrix(data: np.ndarray) -> np.ndarray:
    """The columns of a structured array as one float64 matrix (a view when they already are)."""
    names = data.dtype.names or ()
    if all(data.dtype[n] == np.float64 for n in names) and data.dtype.itemsize == 8 * len(names) \
            and data.flags.c_contiguous:
        offsets = [data.dtype.fields[n][1] for n in names]
        if offsets == [8 * i for i in range(len(names))]:
            return data.view(np.float64).reshape(len(data), len(names))
    out = np.empty((len(data), len(names)), dtype=np.float64)
    for i, n in enumerate(names):
        out[:, i] = data[n]
    return out


def _csv_lib() -> Any:
    """The compiled CSV writer, or None (not compiled at install; ``MWIP_FMI_CSV=python`` forces it)."""
    return None if os.environ.get("MWIP_FMI_CSV", "").lower() == "python" else _load_csv_lib()


@lru_cache(maxsize=None)
def _load_csv_lib() -> Any:
    spec = importlib.util.find_spec("mwip_fmi.cosim._csvout")
    if spec is None or not spec.origin:
        return None
    try:
        lib = ctypes.CDLL(spec.origin)
    except OSError:
        return None
    lib.mwcsv_rows.restype = ctypes.c_int64
    lib.mwcsv_rows.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int32, ctypes.c_void_p, ctypes.c_int64]
    lib.mwcsv_max_chars.restype = ctypes.c_int
    return lib


def _safe_header(name: str) -> str:
    """A column name a spreadsheet would take for a formula (=, +, -, @, tab, CR first; the names
    come from the SSD's component names) is written with a leading apostrophe (OWASP's advice)."""
    return "'" + name if name[:1] in ("=", "+", "-", "@", "\t", "\r") else name


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    return f"{float(v):.17g}"
