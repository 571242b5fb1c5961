"""Shared test helpers: build once, a minimal FMU2Slave loop, the quiet settings."""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from mwip_fmi.fmu.build import fmu_path, ssp_path
from mwip_fmi.studies.engine import quiet

QUIET = quiet()
"""Table III switched off (deterministic, noise-free)."""

_BUILT = False
RUN_ENV = "MWIP_TEST_RUN"
"""The test run's id: set by the process that starts the run (pytest, or xdist's controller), so
that its workers and the session build (:func:`start_session_build`) know one another."""
STATUS = ".session-build"
"""build/.session-build: ``<run id> pending|running|<exit status>`` of the run's session build."""
BUILD_LOG = ".session-build.log"


def start_session_build() -> "subprocess.Popen | None":
    """Start ``mwip-fmi build`` (what ``python build_fmu.py`` does) in a process of its own, so that
    the tests that need no build/ run meanwhile on every core; :func:`ensure_built` waits for it.
    Its output goes to build/.session-build.log.  A thread of the calling process records how
    it ended (also when it died before it could say so itself)."""
    import threading

    import mwip_fmi
    from mwip_fmi.fmu.build import DEFAULT_OUT

    run_id = os.environ[RUN_ENV]
    DEFAULT_OUT.mkdir(parents=True, exist_ok=True)
    status = DEFAULT_OUT / STATUS
    status.write_text(f"{run_id} pending")
    # the same package as here (a script's sys.path starts with tests/, not with the checkout)
    path = os.pathsep.join([str(Path(mwip_fmi.__file__).resolve().parents[1]), *filter(None, [os.environ.get("PYTHONPATH")])])
    with open(DEFAULT_OUT / BUILD_LOG, "w") as log:
        proc = subprocess.Popen([sys.executable, __file__, "--session-build", run_id], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=DEFAULT_OUT.parent,
                                env={**os.environ, "PYTHONPATH": path})

    def settle() -> None:
        code = proc.wait()
        if status.read_text().split()[1:] in (["pending"], ["running"]):  # it died before it said how it ended
            status.write_text(f"{run_id} {code or 'died'}")

    threading.Thread(target=settle, daemon=True).start()
    return proc


def _session_build(run_id: str) -> int:
    """The session build's process: build under build/'s lock and say how it ended."""
    from mwip_fmi.cli import main
    from mwip_fmi.cosim.files import folder_lock
    from mwip_fmi.fmu.build import DEFAULT_OUT

    with folder_lock(DEFAULT_OUT):
        status = DEFAULT_OUT / STATUS
        status.write_text(f"{run_id} running")
        code = main(["build"])
        if code == 0:
            (DEFAULT_OUT / ".built-by").write_text(run_id)
        status.write_text(f"{run_id} {code}")
    return code


def ensure_built() -> None:
    """Build what ``python build_fmu.py`` builds, once per test run (skipped when up to date): the
    FMUs, the standalone FMUs, the SSP archives and the loop FMUs, so that every test (and every
    path the docs name) sees the user's build/.

    The run's session build (started in the background by tests/conftest.py when a collected test
    may need build/, :func:`start_session_build`) is waited for; without one, the first worker
    builds (``mwip-fmi build`` locks build/) and leaves the run's id in build/.built-by, so the
    others only wait for it."""
    global _BUILT
    if _BUILT:
        return
    from mwip_fmi.cli import main
    from mwip_fmi.cosim.files import folder_lock
    from mwip_fmi.fmu.build import DEFAULT_OUT

    run_id = os.environ.get(RUN_ENV) or os.environ.get("PYTEST_XDIST_TESTRUNUID")
    mark, status = DEFAULT_OUT / ".built-by", DEFAULT_OUT / STATUS
    while True:
        with folder_lock(DEFAULT_OUT):  # held by the session build while it runs
            said = (status.read_text().split() if status.exists() else [])
            if not (run_id and said[:1] == [run_id]):  # no session build in this run: build here, once
                if not (run_id and mark.exists() and mark.read_text() == run_id):
                    mark.unlink(missing_ok=True)
                    assert main(["build"]) == 0, "python build_fmu.py failed (its tables above say which part)"
                    if run_id:
                        mark.write_text(run_id)
                break
            if said[1] not in ("pending", "running"):
                log = DEFAULT_OUT / BUILD_LOG
                assert said[1] == "0", (f"the session build (python build_fmu.py) failed, exit {said[1]}:\n"
                                        + (log.read_text()[-4000:] if log.exists() else ""))
                break
        time.sleep(0.2)  # not started yet, or it ended and its starter is saying how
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


if __name__ == "__main__" and sys.argv[1:2] == ["--session-build"]:  # start_session_build's process
    sys.exit(_session_build(sys.argv[2]))
