"""Issue 24: the native runtime under a hostile C host, built with AddressSanitizer and
UndefinedBehaviorSanitizer (tests/hostile_runtime.c, FMI 2.0 and FMI 3.0).

Huge value counts, NULL arrays, foreign pointers, calls after fmiXFreeInstance, a double free,
re-initialisation after Terminate and a wrong resource location must each answer Error with a
message; any invalid memory access or undefined behaviour aborts the sanitized process and
fails the test.  A host that forks while other threads are inside the FMU (one stepping an
instance, one calling with a foreign handle) must get children whose first FMI call completes:
before the GIL was held across the fork about one fork in five deadlocked; before the instance
registry's lock was, a child of one run in 20 (sanitized, FMI 2.0) hung in the handle check, and
with the foreign-handle thread more than a quarter of the children of every run did.
"""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from helpers import ensure_built, fmu_path

from mwip_fmi.fmu import runtime

HARNESS = Path(__file__).with_name("hostile_runtime.c")
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer"]
# Python is never finalised (by design, pyrt.c), so its allocations are not leaks to report
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=0:halt_on_error=1:abort_on_error=0",
           "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"}


def _sanitizer_works(cc: str, tmp: Path) -> bool:
    src = tmp / "probe.c"
    src.write_text("int main(void) { return 0; }\n")
    r = subprocess.run([cc, *SANITIZE, str(src), "-o", str(tmp / "probe")], capture_output=True, text=True)
    return r.returncode == 0 and subprocess.run([str(tmp / "probe")], env={**os.environ, **SAN_ENV}).returncode == 0


@pytest.fixture(scope="module")
def harness(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """{fmi version: (sanitized harness, the plant FMU's extracted resources folder)}."""
    if not sys.platform.startswith("linux"):
        pytest.skip("the native runtime is built for linux only")
    cc = runtime.compiler()
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang; or set CC): the sanitized runtime cannot be built")
    tmp = tmp_path_factory.mktemp("sanitized")
    if not _sanitizer_works(cc, tmp):
        pytest.skip(f"{cc} cannot build and run with -fsanitize=address,undefined (no libasan/libubsan)")
    ensure_built()
    (tmp / "pyrt_sources.h").write_text(
        runtime._c_bytes("MWIP_BOOT_PY", (runtime.HERE / "boot.py").read_bytes())
        + runtime._c_bytes("MWIP_PYINFO_PY", (runtime.HERE / "pyinfo.py").read_bytes())
        + '#define MWIP_RUNTIME_ID "sanitized"\n'
        + "#define MWIP_PYTHON_MAJOR %d\n#define MWIP_PYTHON_MINOR %d\n" % runtime.PYTHON_FLOOR)
    (tmp / "fmi3_stubs.c").write_text(runtime.fmi3_stubs())
    out = {}
    for fmi, extra in (("2.0", []), ("3.0", ["-DFMI3"])):
        sources = (*runtime.COMMON, *runtime.OS_SOURCE["linux64"], runtime.LAYER[fmi])
        exe = tmp / f"hostile{fmi[0]}"
        srcs = [str(runtime.HERE / s) for s in sources] + ([str(tmp / "fmi3_stubs.c")] if fmi == "3.0" else [])
        # -Wno-format-truncation: the runtime's snprintf into fixed buffers truncates on purpose
        cmd = [cc, "-g", "-O1", *SANITIZE, *extra, "-std=gnu99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
               "-Wno-format-truncation",
               f"-I{tmp}", f"-I{runtime.HERE}", f"-I{runtime.fmi_include()}", str(HARNESS), *srcs,
               "-o", str(exe), "-ldl", "-lpthread"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        folder = tmp / f"plant{fmi[0]}"
        with zipfile.ZipFile(fmu_path("plant", fmi=fmi)) as z:
            z.extractall(folder)
        out[fmi] = exe, folder / "resources"
    return out


def _run(exe: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **SAN_ENV})


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_hostile_calls_under_asan_and_ubsan_answer_error(harness, fmi):
    exe, resources = harness[fmi]
    r = _run(exe, str(resources))
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr[-4000:]
    assert "ERROR: AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr, r.stderr[-4000:]
    cases = {line.split()[1] for line in r.stdout.splitlines() if line.startswith("ok ")}
    assert {"huge_get_real" if fmi == "2.0" else "huge_get_float64", "use_after_free", "double_free",
            "foreign_pointer", "null_vr", "reinitialize_after_terminate", "wrong_resource_location",
            "nan_start_time"} <= cases


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_fork_while_another_thread_is_inside_the_fmu(harness, fmi):
    exe, resources = harness[fmi]
    r = _run(exe, str(resources), "fork", "25")
    assert r.returncode == 0 and "ok fork_while_in_fmu" in r.stdout, r.stdout + r.stderr[-3000:]
