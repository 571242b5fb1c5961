"""Write a run to disk: CSV (readable by ``fmpy.util.read_csv``), a JSON summary, a PNG."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from .results import SimResult, write_csv


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def write_run(result: SimResult, out: str | Path, name: str = "results", plot: bool = False,
              reference: float | None = None) -> dict[str, Path]:
    """``out/name.csv``, ``out/name.json`` (status, stop time, message, settings), optional PNG.

    Each file is written to a temporary name and renamed, so a file is either complete or absent.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    tmp = out / f".{name}.csv.part"
    write_csv(result.data, tmp)
    os.replace(tmp, out / f"{name}.csv")
    paths["csv"] = out / f"{name}.csv"
    summary = {"status": result.status, "stop_time": result.stop_time, "message": result.message,
               "points": len(result.data), "columns": list(result.names), "settings": result.settings}
    tmp = out / f".{name}.json.part"
    tmp.write_text(json.dumps(_clean(summary), indent=2) + "\n")
    os.replace(tmp, out / f"{name}.json")
    paths["json"] = out / f"{name}.json"
    if plot:
        from .plots import plot_runs

        paths["png"], _ = plot_runs([(name, result)], out / f"{name}.png",
                                 title=f"{result.settings.get('system', name)}: {result.summary()}"[:120],
                                 reference=reference)
    return paths
