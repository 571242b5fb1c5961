"""Write a run to disk: CSV (readable by ``fmpy.util.read_csv``), a JSON summary, a PNG."""
from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
from pathlib import Path
from typing import Any

from ..cosim.files import OutputError, atomic_file, check_out_dir  # noqa: F401 (check_out_dir for the CLI)
from ..cosim.results import SimResult, format_problem, write_csv, write_results


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def write_run(result: SimResult, out: str | Path, name: str = "results", plot: bool = False,
              reference: float | None = None, fmt: str = "csv") -> dict[str, Path]:
    """``out/name.csv``, ``out/name.json`` (status, stop time, message, settings), optional PNG.
    ``fmt`` (one of :data:`~mwip_fmi.cosim.results.FORMATS`: csv, parquet, mat) writes ``name.parquet`` or
    ``name.mat`` instead of the CSV.

    Each file is written to a temporary name and renamed, so a file is either complete or absent;
    a failing write (a full disk) is an :class:`OutputError` naming the folder.
    """
    try:
        return _write_run(result, out, name, plot, reference, fmt)
    except OutputError:
        raise
    except OSError as e:
        raise OutputError(f"--out {out}: writing the results failed ({e.strerror or e})") from None


@contextlib.contextmanager
def _sigint_deferred():
    """Ctrl-C (or SIGTERM) while the results are written waits until they are (then
    KeyboardInterrupt: exit 130, or exit 143, with every row on disk); only the main thread can
    hold a signal back."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hit: list[int] = []
    held = [signal.SIGINT] + ([signal.SIGTERM] if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL else [])
    old = {sig: signal.signal(sig, lambda signum, frame: hit.append(signum)) for sig in held}  # a caller's own: kept
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if signal.SIGTERM in hit:  # SIGTERM waits too (no half-written file), then ends as it would have
        raise SystemExit(128 + signal.SIGTERM)
    if hit:
        raise KeyboardInterrupt


def _write_run(result: SimResult, out: str | Path, name: str, plot: bool,
               reference: float | None, fmt: str = "csv") -> dict[str, Path]:
    problem = format_problem(fmt)
    if problem:
        raise OutputError(problem)
    out = check_out_dir(out)
    paths = {}
    with _sigint_deferred():
        with atomic_file(out / f"{name}.{fmt}") as tmp:
            if fmt == "csv":
                write_csv(result.data, tmp)
            else:
                write_results(result.data, tmp, fmt)
        paths[fmt] = out / f"{name}.{fmt}"
        summary = {"status": result.status, "stop_time": result.stop_time, "message": result.message,
                   "points": len(result.data), "columns": list(result.names), "format": fmt,
                   "settings": result.settings}
        with atomic_file(out / f"{name}.json") as tmp:
            tmp.write_text(json.dumps(_clean(summary), indent=2) + "\n")
        paths["json"] = out / f"{name}.json"
    if plot:
        from .figures import PANELS, plot_runs, plot_signals

        title = f"{result.settings.get('system', name)}: {result.summary()}"
        loop = all(any(n == s or n.endswith("." + s) for n in result.names) for s, _ in PANELS)
        with atomic_file(out / f"{name}.png") as tmp:
            if loop:  # an MWIP loop: the paper's four panels
                plot_runs([(name, result)], tmp, title=title, reference=reference)
            else:  # an FMU alone, another system: its outputs
                plot_signals(result, tmp, title=title)
        paths["png"] = out / f"{name}.png"
    return paths
