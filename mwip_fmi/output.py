"""Write a run to disk: CSV (readable by ``fmpy.util.read_csv``), a JSON summary, a PNG."""
from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from .results import SimResult, write_csv


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class OutputError(OSError):
    """An output folder that cannot be written (message names it)."""


def check_out_dir(out: str | Path, create: bool = True) -> Path:
    """Make sure files can be created in ``out`` (created if ``create``).  Called before a run
    with ``create=False``, so no result is lost to an unwritable folder and a failing input
    leaves nothing behind."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    if not create:
        folder = out
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(f"--out {out}: cannot write there ({folder} is not a writable folder)")
        return out
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return out


@contextmanager
def atomic_file(dest: Path) -> Iterator[Path]:
    """A fresh temporary file beside ``dest`` (created exclusively, so a planted symlink or
    another process's file is never followed), renamed onto ``dest`` when the block succeeds."""
    # the suffix keeps dest's, for writers that pick the format from it (matplotlib)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".part" + dest.suffix)
    os.close(fd)
    umask = os.umask(0o022)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make the result private
    try:
        yield Path(tmp)
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_run(result: SimResult, out: str | Path, name: str = "results", plot: bool = False,
              reference: float | None = None) -> dict[str, Path]:
    """``out/name.csv``, ``out/name.json`` (status, stop time, message, settings), optional PNG.

    Each file is written to a temporary name and renamed, so a file is either complete or absent;
    a failing write (a full disk) is an :class:`OutputError` naming the folder.
    """
    try:
        return _write_run(result, out, name, plot, reference)
    except OutputError:
        raise
    except OSError as e:
        raise OutputError(f"--out {out}: writing the results failed ({e.strerror or e})") from None


def _write_run(result: SimResult, out: str | Path, name: str, plot: bool,
               reference: float | None) -> dict[str, Path]:
    out = check_out_dir(out)
    paths = {}
    with atomic_file(out / f"{name}.csv") as tmp:
        write_csv(result.data, tmp)
    paths["csv"] = out / f"{name}.csv"
    summary = {"status": result.status, "stop_time": result.stop_time, "message": result.message,
               "points": len(result.data), "columns": list(result.names), "settings": result.settings}
    with atomic_file(out / f"{name}.json") as tmp:
        tmp.write_text(json.dumps(_clean(summary), indent=2) + "\n")
    paths["json"] = out / f"{name}.json"
    if plot:
        from .plots import plot_runs

        with atomic_file(out / f"{name}.png") as tmp:
            plot_runs([(name, result)], tmp, title=f"{result.settings.get('system', name)}: {result.summary()}",
                      reference=reference)
        paths["png"] = out / f"{name}.png"
    return paths
