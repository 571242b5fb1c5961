"""The FMUs' native runtime (mwip_fmi/runtime) in FMI hosts nobody here wrote.

fmuCheck (the FMU Compliance Checker) and fmusim (Reference-FMUs) are built from
../shared/tools/fmi-hosts (``.ci/run`` does it); the tests skip, saying so, when they
are not there.  Both run with no Python variable in their environment: the runtime
finds the Python recorded at build time by itself.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from mwip_fmi import runtime
from mwip_fmi.build import slaves
from test_chost import _bare_env, built  # noqa: F401 - the session's build fixture

HOSTS_DIR = Path(os.environ.get("FMI_HOSTS_DIR", Path.home() / ".cache" / "fmi-hosts")) / "bin"


def _host_tool(name: str) -> Path:
    for cand in (HOSTS_DIR / name, shutil.which(name)):
        if cand and Path(cand).is_file() and os.access(cand, os.X_OK):
            return Path(cand)
    pytest.skip(f"{name} is not built: run ../shared/tools/fmi-hosts/build.sh \"$HOME/.cache/fmi-hosts\" "
                f"(or set FMI_HOSTS_DIR to its PREFIX); looked in {HOSTS_DIR} and on PATH")


def test_every_fmu_carries_the_native_runtime(built):  # noqa: F811
    fmus, _ = built
    if runtime.compiler() is None:
        pytest.skip("no C compiler: the build keeps pythonfmu's binary (and says so)")
    kinds = {k: runtime.binary_kind(p) for k, p in fmus.items()}
    assert all(runtime.is_native(v) and v.endswith(runtime.runtime_id()) for v in kinds.values()), kinds


@pytest.mark.parametrize("kind", list(slaves()))
def test_compliance_checker_cosimulation_5_s(built, kind, tmp_path):  # noqa: F811
    """fmuCheck -k cs, 5 s at h = 1 ms: exit 0 and 0 errors (the plant alone falls over at
    0.89 s, which the FMU reports as fmi2Discard: that is the FMU's answer, not an error)."""
    tool = _host_tool("fmuCheck")
    fmus, _ = built
    log = tmp_path / "log.txt"
    r = subprocess.run([str(tool), "-k", "cs", "-l", "3", "-h", "0.001", "-s", "5", "-o", str(tmp_path / "out.csv"),
                        "-e", str(log), str(fmus[kind])], capture_output=True, text=True, env=_bare_env(),
                       timeout=300, cwd=tmp_path)
    text = log.read_text()
    assert r.returncode == 0, text[-3000:] + r.stderr
    errors = re.search(r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", text)
    assert errors and errors.group(2) == "0", text[-3000:]
    assert "fatal" not in text.lower(), text[-3000:]
