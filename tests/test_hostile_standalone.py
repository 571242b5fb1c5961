"""Issue 31's attacks on the standalone C FMUs, as a hostile host makes them: each FMU rebuilt
from its own ``sources/`` with AddressSanitizer + UBSan and driven by ``standalone_hostile.c``
(FMI 2.0 and 3.0).  A sanitizer report, a crash or a hang fails the test; so does a refusal
without the message that names it."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from test_standalone import standalone

from mwip_fmi.fmu.interface import PLANT
from test_binaries import wine  # noqa: F401 - fixture

HERE = Path(__file__).parent
OK, DISCARD, ERROR = 0, 2, 3


def sanitized_harness(fmu: Path, tmp: Path, fmi: str, harness: str = "standalone_hostile.c") -> Path:
    """``harness`` linked with ``fmu``'s sources, built with ASan + UBSan (skips without a compiler)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    with zipfile.ZipFile(fmu) as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                z.extract(n, tmp)
    src = tmp / "sources"
    exe = tmp / "harness"
    # a harness that includes the FMI layer (to reach its statics) is linked without it
    layer = {"fmi2.c"} if '#include "fmi2.c"' in (HERE / harness).read_text() else set()
    files = sorted(str(p) for p in src.glob("*.c") if p.name not in layer)
    r = subprocess.run([cc, "-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                        "-fno-sanitize-recover=all", "-ffp-contract=off", *(["-DMW_FMI3"] if fmi == "3.0" else []),
                        f"-I{src}", str(HERE / harness), *files, "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    return exe


SANITIZER_ENV = {"PATH": "/nonexistent", "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                 "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}


def _run(exe: Path, *args: str) -> dict[str, list[tuple[int, str]]]:
    r = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120, env=SANITIZER_ENV)
    assert r.returncode == 0 and r.stderr == "", r.stderr[-4000:]
    lines = r.stdout.splitlines()
    assert lines[-1] == "done", lines[-5:]
    out: dict[str, list[tuple[int, str]]] = {}
    for line in lines[:-1]:
        case, status, message = (line.strip().split(" ", 2) + [""])[:3]
        out.setdefault(case, []).append((int(status), message))
    return out


def _token(fmu: Path) -> str:
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    return md.guid if md.fmiVersion == "2.0" else md.instantiationToken


def _expect(out, case: str, status: int, *words: str) -> None:
    assert case in out, f"no case {case}"
    for got, message in out[case]:
        assert got == status, (case, got, message)
        for w in words:
            assert w in message, (case, message)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", [PLANT, "smc2"])
def test_instance_layer_under_hostile_calls(kind, fmi, tmp_path):
    """Freed, doubly freed and foreign handles, huge counts, undeclared value references, a NULL
    or empty instance name, unknown logging categories: an Error (or NULL) with a message, never
    a read through a dead handle (ASan would report it)."""
    fmu = standalone(kind, fmi)
    out = _run(sanitized_harness(fmu, tmp_path, fmi), _token(fmu))
    _expect(out, "free-twice", OK)
    _expect(out, "get-after-free", ERROR)
    _expect(out, "step-after-free", ERROR)
    _expect(out, "foreign-handle", ERROR)
    _expect(out, "null-name", 1, "no instance name given (instanceName is NULL)")
    _expect(out, "empty-name", 1, "no instance name given")
    _expect(out, "wrong-token", 1, "does not match")
    _expect(out, "huge-count", ERROR, "1099511627776 value references is more than this FMU has")
    _expect(out, "undeclared-vr", ERROR, "unknown value reference")
    assert len(out["undeclared-vr"]) == 3
    _expect(out, "known-category", OK)
    _expect(out, "unknown-category", ERROR, "unknown logging category 'logBogus'")
    _expect(out, "null-category", ERROR, "unknown logging category NULL")


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", [PLANT, "smc2"])
def test_crafted_states_are_refused(kind, fmi, tmp_path):
    """A serialized state with its plain checksum recomputed after an edit, and states no run can
    reach (time NaN, flags that are no flags; the plant: substeps 1e9, 0, -5, noise_period 0, a
    noise index -2^62 or 2^62, a NaN angle, derived parameters or damping of no run): refused
    with the reason, the instance keeps its state and steps on."""
    fmu = standalone(kind, fmi)
    out = _run(sanitized_harness(fmu, tmp_path, fmi), _token(fmu))
    _expect(out, "serialized-roundtrip", OK)
    _expect(out, "recomputed-checksum", ERROR, "checksum mismatch")
    crafted = ["state-time-nan", "state-flags"]
    if kind == PLANT:
        crafted += ["state-substeps-1e9", "state-substeps-0", "state-substeps--5", "state-noise-period-0",
                    "state-noise-index-low", "state-noise-index-high", "state-q-nan", "state-derived",
                    "state-damping"]
    for case in crafted:
        _expect(out, case, ERROR, "ignored a state it cannot use", "the instance keeps its current state")
    _expect(out, "still-usable", OK)
    assert len(out["still-usable"]) == len(crafted)
    _expect(out, "state-time-nan", ERROR, "its time nan is not finite")
    if kind == PLANT:
        _expect(out, "state-substeps-0", ERROR, "parameter substeps = 0")
        _expect(out, "state-noise-period-0", ERROR, "parameter noise_period = 0")
        _expect(out, "state-noise-index-low", ERROR, "noise_index (before the first sample)")


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_plant_noise_and_steps_are_bounded(fmi, tmp_path):
    """noise_period 1e-30 / 1e-12 / 1e-300, t = 1e15 or 1e300, h = 1e7 or 1e300: refused at once
    with the pythonfmu plant's message (no undefined float->int cast: UBSan halts on one), h <= 0
    or NaN refused; r = 1e200 fails initialization as Python's arithmetic does."""
    fmu = standalone(PLANT, fmi)
    out = _run(sanitized_harness(fmu, tmp_path, fmi), _token(fmu))
    too_many = "samples at once (noise_period = "
    _expect(out, "noise-period-1e-30", ERROR,
            "initialization failed: invalid parameter: the measurement noise would need 1e+21 " + too_many)
    _expect(out, "noise-period-1e-300", ERROR, "would need 1e+291 " + too_many)
    _expect(out, "noise-period-1e-12", DISCARD, "would need 1e+09 " + too_many, "at most 5e+06")
    _expect(out, "noise-period-0", ERROR, "parameter noise_period = 0 s is out of range")
    _expect(out, "t-1e15", DISCARD, "would need 1e+18 " + too_many)
    _expect(out, "t-1e300", DISCARD, "would need 1e+303 " + too_many)
    _expect(out, "h-1e7", DISCARD, "would need 1e+10 " + too_many)
    _expect(out, "h-1e300", DISCARD, too_many)
    for case in ("h-0", "h--1", "h-nan"):
        _expect(out, case, DISCARD, "must be finite and > 0")
    _expect(out, "r-1e200", ERROR, "initialization failed: OverflowError")


@pytest.mark.parametrize("kind", [PLANT, "smc2"])
def test_state_deserializer_and_setters_fuzz(kind, tmp_path):
    """A short random-sequence fuzz (4,000 cases; seed corpus tests/corpus/standalone_states.txt)
    of the state deserializer with validly keyed, mutated states and of the parameter setters,
    under ASan + UBSan: no report, every refusal logged, and states and parameter sets both
    accepted and refused (the measured split for the plant: 522 accepted of 3,000)."""
    fmu = standalone(kind)
    exe = sanitized_harness(fmu, tmp_path, "2.0", "standalone_state_fuzz.c")
    r = subprocess.run([str(exe), _token(fmu), str(HERE / "corpus" / "standalone_states.txt"), "31", "4000"],
                       capture_output=True, text=True, timeout=300, env=SANITIZER_ENV)
    assert r.returncode == 0 and r.stderr == "", r.stderr[-4000:]
    counts = dict(zip(r.stdout.split()[::2], map(int, r.stdout.split()[1::2])))
    assert counts["cases"] == 4000 and counts["silent"] == 0, counts
    assert counts["accepted"] > 100 and counts["refused"] > 1000, counts


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_the_win64_build_answers_alike_under_wine(fmi, tmp_path, wine):  # noqa: F811
    """The same attacks against the FMU's sources built for win64 (mingw-w64, as the shipped DLL)
    and run under wine: every case gives the Linux build's status and message (the win64 DLL used
    to survive a double free silently and answer OK after FreeInstance)."""
    from mwip_fmi.fmu.runtime import compiler

    cc = compiler("win64")
    if cc is None:
        pytest.skip("no mingw-w64 (x86_64-w64-mingw32-gcc)")
    fmu = standalone(PLANT, fmi)
    linux = _run(sanitized_harness(fmu, tmp_path / "linux", fmi), _token(fmu))
    with zipfile.ZipFile(fmu) as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                z.extract(n, tmp_path / "win")
    src = tmp_path / "win" / "sources"
    exe = tmp_path / "hostile.exe"
    r = subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-D__USE_MINGW_ANSI_STDIO=1",
                        *(["-DMW_FMI3"] if fmi == "3.0" else []), f"-I{src}", str(HERE / "standalone_hostile.c"),
                        *sorted(str(p) for p in src.glob("*.c")), "-o", str(exe), "-static-libgcc"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run(["wine", str(exe), _token(fmu)], capture_output=True, text=True, timeout=300, env=wine)
    lines = r.stdout.replace("\r\n", "\n").splitlines()
    assert r.returncode == 0 and lines and lines[-1] == "done", (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    win: dict[str, list[tuple[int, str]]] = {}
    for line in lines[:-1]:
        case, status, message = (line.strip().split(" ", 2) + [""])[:3]
        win.setdefault(case, []).append((int(status), message))
    assert win == linux
