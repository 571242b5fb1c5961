"""Issue 31's attacks on the master's stepping loops, the C one (cloop.c) and the Python one
alike: a --record-every that wraps when handed to C, an FMU whose doStep returns no FMI status
(99, -1), a getter that fails mid-run, a doStep Error's last row, SIGTERM during `run`, wording."""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import QUIET, ensure_built
from test_chost import built, folders, host  # noqa: F401 - fixtures

from mwip_fmi.cosim import cloop, run
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.cosim.errors import CosimError
from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp

LIB, WHY = cloop.library()
LOOPS = ["C", "python"]


@pytest.fixture(scope="module", autouse=True)
def _standalone_ready():
    ensure_built()
    from test_standalone import standalone_built

    standalone_built()


def _system():
    return standalone_ssp("plant_lqr", DEFAULT_OUT)


def _loop(monkeypatch, which: str) -> None:
    if which == "C" and LIB is None:
        pytest.skip(f"the C loop is not available: {WHY}")
    if which == "python":
        monkeypatch.setenv(cloop.ENV, "python")
    else:
        monkeypatch.delenv(cloop.ENV, raising=False)


@pytest.mark.parametrize("which", LOOPS)
@pytest.mark.parametrize("every", [2**64 + 1, 2**64, 2**63, 2**63 - 1, 10**30])
def test_a_huge_record_every_keeps_the_first_and_the_last_row(monkeypatch, which, every):
    """2^64 + 1 wrapped to 1 in C (a heap overflow), 2^64 to 0 (SIGFPE): every K beyond the run
    keeps the rows K = n_steps + 1 keeps, in either loop."""
    _loop(monkeypatch, which)
    res = run(_system(), stop=0.5, set=QUIET, progress=False, record_every=every)
    ref = run(_system(), stop=0.5, set=QUIET, progress=False, record_every=501)
    assert res.status == "completed" and res.settings["loop"].startswith(which if which == "C" else "Python")
    assert len(res.data) == 2 and res.data.tobytes() == ref.data.tobytes()
    assert list(res.data["time"]) == [0.0, 0.5]


def test_the_c_loop_checks_what_it_is_given():
    """cloop.c refuses a loop whose sizes do not fit (record_every 0, no room for a row) instead
    of dividing by zero or writing past the rows."""
    if LIB is None:
        pytest.skip(f"the C loop is not available: {WHY}")
    row = (ctypes.c_double * 3)()
    native = cloop.NativeLoop(LIB, row, [], [], [], 10, 1, 0.1, [])
    times = np.arange(12, dtype=np.float64)
    rows = np.zeros((4, 3))
    native.loop.record_every = 0
    assert native.run(times, 0, 10, rows.ctypes.data, 0, 4, False) == cloop.BAD_LOOP
    native.loop.record_every = 1
    assert native.run(times, 0, 10, rows.ctypes.data, 0, 4, False) == cloop.NO_ROOM
    assert native.loop.n_records == 4  # exactly the room it had
    with pytest.raises(CosimError, match="record_every = 0"):
        cloop.NativeLoop(LIB, row, [], [], [], 10, 0, 0.1, [])
    with pytest.raises(CosimError, match="steps = 18446744073709551616"):
        cloop.NativeLoop(LIB, row, [], [], [], 2**64, 1, 0.1, [])
    count = ctypes.c_long(0)
    for n_held in (-1, 1):  # a negative count of held reads, or reads with no array: refused before any call
        bad = cloop.Stepper(log_count=ctypes.pointer(count), n_held=n_held)
        native = cloop.NativeLoop(LIB, row, [], [], [bad], 10, 1, 0.1, [])
        assert native.run(times, 0, 10, rows.ctypes.data, 0, 4, False) == cloop.BAD_LOOP


def _swap(fmi: str) -> dict[str, str]:
    """Both components as their FMI ``fmi`` standalone FMUs."""
    if fmi == "2.0":
        return {}
    from mwip_fmi.fmu.standalone import standalone_dir

    d = standalone_dir(DEFAULT_OUT, "3.0")
    return {"plant": str(d / "MwipPlant.fmu"), "controller": str(d / "MwipLQR.fmu")}


B = ctypes.POINTER(ctypes.c_bool)
STEP3 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, B, B, B,
                         ctypes.POINTER(ctypes.c_double))
GET3 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                        ctypes.POINTER(ctypes.c_double), ctypes.c_size_t)
STEP2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
GET2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                        ctypes.POINTER(ctypes.c_double))


def _hostile(monkeypatch, function: str, make):
    """FmuComponent.fmi(function) of the plant replaced by a C-callable wrapper (so the C loop
    still runs it) from ``make(real)``."""
    keep = []
    real_fmi = FmuComponent.fmi

    def fmi(self, name):
        raw = real_fmi(self, name)
        if name != function or self.name != "plant":
            return raw
        wrapped = make(raw)
        keep.append(wrapped)
        return wrapped
    monkeypatch.setattr(FmuComponent, "fmi", fmi)
    return keep


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("which", LOOPS)
@pytest.mark.parametrize("status", [99, -1, 3])
def test_a_dostep_status_that_is_none_stops_as_an_error(monkeypatch, which, status, fmi):
    """doStep returning 99 or -1 from the 100th step on: the run stops there as for an Error
    (rows kept, the time named, status "error"); the last row holds the values of the time it is
    labelled with (t = 0.099 s, not 0.1 s)."""
    _loop(monkeypatch, which)
    ref = run(_system(), stop=0.5, set=QUIET, progress=False, swap=_swap(fmi))
    calls = [0]

    def make(real):
        def step(c, t, h, *flags):
            calls[0] += 1
            return status if calls[0] >= 100 else real(c, t, h, *flags)
        return (STEP2 if fmi == "2.0" else STEP3)(step)
    _hostile(monkeypatch, "fmi2DoStep" if fmi == "2.0" else "fmi3DoStep", make)
    res = run(_system(), stop=0.5, set=QUIET, progress=False, swap=_swap(fmi))
    assert res.status == "error" and res.settings["loop"].startswith("C" if which == "C" else "Python")
    name = {99: "99 (not an FMI status)", -1: "-1 (not an FMI status)", 3: "ERROR"}[status]
    assert f"doStep returned {name}" in res.message and "from t = 0.099 s to 0.1 s" in res.message
    assert len(res.data) == 100 and res.data["time"][-1] == pytest.approx(0.099)
    assert res.data.tobytes() == ref.data[:100].tobytes()


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("which", LOOPS)
def test_a_getter_failing_mid_run_keeps_the_rows_and_names_the_time(monkeypatch, which, fmi):
    """fmi2GetReal of the plant returns Error from its 300th call on: status "error", the rows
    before kept, the message names the call and the time (exit 3 in `run`)."""
    _loop(monkeypatch, which)
    calls = [0]

    def make(real):
        def get(c, vr, n, values, *nv):
            calls[0] += 1
            return 3 if calls[0] >= 300 else real(c, vr, n, values, *nv)
        return (GET2 if fmi == "2.0" else GET3)(get)
    getter = "fmi2GetReal" if fmi == "2.0" else "fmi3GetFloat64"
    _hostile(monkeypatch, getter, make)
    res = run(_system(), stop=0.5, set=QUIET, progress=False, swap=_swap(fmi))
    assert res.status == "error", res.message
    assert f"component 'plant': {getter} returned ERROR at t = " in res.message
    t = float(res.message.split(" at t = ")[1].split(" s")[0])
    assert 0.2 < t < 0.3 and len(res.data) > 200 and res.data["time"][-1] < t


def _wait_until_catches(pid: int, sig: int, timeout: float = 300.0) -> None:
    """Wait until process ``pid`` catches ``sig`` (Linux: the SigCgt mask of /proc/PID/status).

    A fixed sleep raced with the child's start-up on a loaded machine: SIGTERM came before the
    loop installed its handler and killed the process by default (returncode -15)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = Path(f"/proc/{pid}/status")
        if not status.exists():
            pytest.fail("the run ended before it began stepping")
        caught = next(int(line.split()[1], 16) for line in status.read_text().splitlines() if line.startswith("SigCgt:"))
        if caught >> (int(sig) - 1) & 1:
            return
        time.sleep(0.05)
    pytest.fail(f"the run did not install a {signal.Signals(sig).name} handler within {timeout:.0f} s")


def test_sigterm_during_run_stops_like_ctrl_c(tmp_path):
    """SIGTERM while `run` steps: the rows so far written (CSV and JSON), no .part file, exit 143."""
    out = tmp_path / "out"
    out.mkdir()
    code = ("import sys; from mwip_fmi.cli import main; sys.exit(main(sys.argv[1:]))")
    p = subprocess.Popen([sys.executable, "-c", code, "run", str(_system()), "--stop", "20000", "--record-every", "100",
                          "--no-progress",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_until_catches(p.pid, signal.SIGTERM)  # the loop has begun stepping: its handler is in
    time.sleep(float(os.environ.get("MWIP_TEST_SIGTERM_AFTER", "1")))
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 143, stderr[-2000:]
    names = sorted(f.name for f in out.iterdir())
    assert not [n for n in names if "part" in n], names
    csv = [n for n in names if n.endswith(".csv")]
    assert csv and any(n.endswith(".json") for n in names), names
    assert "interrupted (SIGTERM)" in (out / [n for n in names if n.endswith(".json")][0]).read_text()


def test_wording(monkeypatch):
    with pytest.raises(CosimError, match=r"communication step 7\.0 s is longer than the run"):
        run(_system(), stop=1.0, step=7.0, progress=False)
    with pytest.raises(CosimError, match=r"'tau' is an output variable, not a parameter or input"):
        run(_system(), stop=0.1, set=["controller.tau=1"], progress=False)
    with pytest.raises(CosimError, match=r"'tau' is an output variable, not a parameter or input"):
        run(_system(), stop=0.1, set_at=["0.05:controller.tau=1"], progress=False)


@pytest.mark.parametrize("what", ["garbage", "another library", "missing"])
def test_an_unusable_c_loop_is_said_and_refused_when_asked_for(monkeypatch, tmp_path, what):
    """A garbage or foreign _cloop library (or none): the Python loop runs with the reason in the
    settings; with MWIP_FMI_LOOP=c the run is refused with the reason, never a traceback."""
    import ctypes.util
    import importlib.machinery
    import importlib.util

    if what == "garbage":
        lib = tmp_path / "_cloop.so"
        lib.write_bytes(b"\x7fELF" + os.urandom(4000))
    elif what == "another library":
        found = ctypes.util.find_library("m")
        if found is None:
            pytest.skip("no libm to stand in for a foreign library")
        lib = found
    real = importlib.util.find_spec

    def find_spec(name, *a, **k):
        if name != "mwip_fmi.cosim._cloop":
            return real(name, *a, **k)
        return None if what == "missing" else importlib.machinery.ModuleSpec(name, None, origin=str(lib))
    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    cloop._load.cache_clear()
    try:
        monkeypatch.delenv(cloop.ENV, raising=False)
        res = run(_system(), stop=0.1, set=QUIET, progress=False)
        assert res.status == "completed" and res.settings["loop"].startswith("Python (")
        why = {"garbage": "cannot load", "another library": "no mwc_abi", "missing": "was not compiled"}[what]
        assert why in res.settings["loop"]
        monkeypatch.setenv(cloop.ENV, "c")
        with pytest.raises(CosimError, match=f"MWIP_FMI_LOOP=c but the C loop cannot be used: .*{why}"):
            run(_system(), stop=0.1, set=QUIET, progress=False)
    finally:
        monkeypatch.undo()
        cloop._load.cache_clear()


def test_the_c_host_has_the_masters_step_limit(host, folders, tmp_path):  # noqa: F811
    """chost/mwip_host --stop 1e9 --step 1e-9 (1e18 steps) is refused at once, with the master's text."""
    from test_chost import _bare_env, _run_host

    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "1e9", "--step", "1e-9",
                  out=tmp_path / "x.csv")
    assert r.returncode == 1, r.stderr
    with pytest.raises(CosimError) as master:
        run(_system(), stop=1e9, step=1e-9, progress=False)
    text = str(master.value)
    assert "more than the limit of 1e+08" in text and text in r.stderr, (text, r.stderr)


@pytest.mark.parametrize("which", LOOPS)
def test_out_of_memory_keeps_the_rows(monkeypatch, which):
    """The recorder cannot grow (MemoryError, as under `ulimit -v`): the run stops as an error
    with every row recorded so far, and says why."""
    from mwip_fmi.cosim import loop

    _loop(monkeypatch, which)
    real = loop._Recorder._resize

    def resize(self, rows):
        if rows > 3000 and rows > self.cap:
            raise MemoryError
        real(self, rows)
    monkeypatch.setattr(loop._Recorder, "_resize", resize)
    res = run(_system(), stop=5.0, set=QUIET, progress=False)
    assert res.status == "error" and res.message.startswith("out of memory after "), res.message
    n = int(res.message.split("after ")[1].split(" rows")[0])
    assert 0 < n <= 3000 and len(res.data) == n
    assert np.all(np.diff(res.data["time"]) > 0)


GETB2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                         ctypes.POINTER(ctypes.c_int))


@pytest.mark.parametrize("which", LOOPS)
def test_a_held_output_read_that_fails_after_a_step_that_logged_stops_as_an_error(monkeypatch, which):
    """With fall_action = hold the fall's step is OK and logs a Warning, after which the loop reads
    the held `fallen` again (fmi2GetBoolean); that read failing stops the run there in either loop,
    naming the call and the time it was for, the rows up to the fall's step kept."""
    from test_fall_hosts import FALLING_SETS

    _loop(monkeypatch, which)
    ref = run(standalone_ssp("plant_smc1", DEFAULT_OUT), stop=2.0, set=FALLING_SETS, progress=False)
    fall = int(np.argmax(ref.data["plant.fallen"] == 1.0))
    assert ref.status == "completed" and fall > 10
    calls = [0]

    def make(real):
        def get(c, vr, n, values):
            calls[0] += 1  # the first read is before the loop; the second after the fall's step
            return 3 if calls[0] >= 2 else real(c, vr, n, values)
        return GETB2(get)
    _hostile(monkeypatch, "fmi2GetBoolean", make)
    res = run(standalone_ssp("plant_smc1", DEFAULT_OUT), stop=2.0, set=FALLING_SETS, progress=False)
    assert res.status == "error" and res.settings["loop"].startswith("C" if which == "C" else "Python")
    t = ref.data["time"][fall]
    assert f"component 'plant': fmi2GetBoolean returned ERROR at t = {t:.9g} s" in res.message, res.message
    assert len(res.data) == fall and res.data.tobytes() == ref.data[:fall].tobytes()
