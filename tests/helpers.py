"""Shared test helpers: build once, a minimal FMU2Slave loop, the quiet settings."""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np

from mwip_fmi.fmu.build import fmu_path, ssp_path
from mwip_fmi.studies.engine import quiet

QUIET = quiet()
"""Table III switched off (deterministic, noise-free)."""

_BUILT = False


def ensure_built() -> None:
    """Build what ``python build_fmu.py`` builds, once per test run (skipped when up to date): the
    FMUs, the standalone FMUs, the SSP archives and the loop FMUs, so that every test (and every
    path the docs name) sees the user's build/.

    Under pytest-xdist (``-n 2``) the workers take turns (``mwip-fmi build`` locks build/) and the
    first one builds: it leaves the run's id in build/.built-by, so the others only wait for it."""
    global _BUILT
    if _BUILT:
        return
    from mwip_fmi.cli import main
    from mwip_fmi.cosim.files import folder_lock
    from mwip_fmi.fmu.build import DEFAULT_OUT

    run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")  # the same in every worker of one run
    mark = DEFAULT_OUT / ".built-by"
    with folder_lock(DEFAULT_OUT):
        if not (run_id and mark.exists() and mark.read_text() == run_id):
            mark.unlink(missing_ok=True)
            assert main(["build"]) == 0, "python build_fmu.py failed (its tables above say which part)"
            if run_id:
                mark.write_text(run_id)
    _BUILT = True


def venv_with(path: Path, modules: list[str]) -> Path:
    """A virtual environment of this Python that has only ``modules`` (linked from this one's)."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True, capture_output=True)
    site = next(path.glob("lib/python*/site-packages"))
    for name in modules:
        mod = Path(__import__(name).__file__).parent
        for src in [mod, *mod.parent.glob(f"{name}.libs")]:  # wheels keep their shared libraries beside
            (site / src.name).symlink_to(src)
    return path / "bin" / "python"


def with_pythonfmu_binary(fmu: Path, dest: Path) -> Path:
    """``fmu`` with pythonfmu's own linux64 binary, as a build without a C compiler makes it."""
    import pythonfmu

    from mwip_fmi.fmu import runtime

    lib = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / fmu.name
    shutil.copy(fmu, out)
    with zipfile.ZipFile(fmu) as z:
        model = next(n for n in z.namelist() if n.startswith("binaries/linux64/")).split("/")[-1][:-3]
    runtime.install(out, lib, model, zipfile.ZipFile(fmu).read(f"resources/{runtime.RECORD}").decode())
    return out


def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))
    return float(np.max(np.abs(np.asarray(a[:n]) - np.asarray(b[:n]))))


__all__ = ["QUIET", "ensure_built", "venv_with", "with_pythonfmu_binary", "fmu_path", "ssp_path", "max_abs_diff", "math"]


def initialized_plant(fmu: Path, **sets):
    """A plant FMU component, noise off unless set, initialized with ``sets``."""
    from mwip_fmi.cosim.component import FmuComponent

    c = FmuComponent("p", fmu)
    for k, v in {"noise_on": False, **sets}.items():
        c.set(k, v)
    c.initialize()
    return c
