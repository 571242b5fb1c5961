"""The master's loop in C (mwip_fmi/cosim/cloop.c) gives the bits of its loop in Python.

Both run the same plan of FMI calls (tests/test_fast_path.py checks the calls of each), so
every result must be equal to the last bit: rows, status, message, stop time, also when a
run falls, stops at an FMI 3.0 terminate request, keeps every k-th row, or is run in many
small chunks."""
import numpy as np
import pytest
from helpers import QUIET, ensure_built, ssp_path

from mwip_fmi.cosim import cloop, loop, run
from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp
from mwip_fmi.fmu.standalone import standalone_dir

LIB, WHY = cloop.library()
pytestmark = pytest.mark.skipif(LIB is None, reason=f"the C loop is not available: {WHY}")


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def _same(a, b) -> None:
    assert a.data.dtype == b.data.dtype and len(a.data) == len(b.data)
    for n in a.data.dtype.names:
        assert a.data[n].tobytes() == b.data[n].tobytes(), n  # NaN rows (a failed component) too
    assert (a.status, a.message, a.stop_time) == (b.status, b.message, b.stop_time)


def _both(monkeypatch, system, **kw):
    fast = run(system, progress=False, **kw)
    with monkeypatch.context() as m:
        m.setenv(cloop.ENV, "python")
        slow = run(system, progress=False, **kw)
    assert fast.settings["loop"] == "C" and slow.settings["loop"] == f"Python ({cloop.ENV}=python)"
    _same(fast, slow)
    return fast


def _fmi3_standalone(kind: str) -> dict[str, str]:
    d = standalone_dir(DEFAULT_OUT) / "fmi3"
    return {"plant": str(d / "MwipPlant.fmu"), "controller": str(d / f"Mwip{kind}.fmu")}


CASES = {
    "pythonfmu FMI 2.0, noise on, falls at 3.894 s": (lambda: ssp_path("plant_smc2"), dict(stop=5.0)),
    "pythonfmu FMI 3.0, Jacobi, every 7th row": (lambda: ssp_path("plant_lqr", fmi="3.0"),
                                                 dict(stop=2.0, algorithm="jacobi", record_every=7)),
    "standalone FMI 2.0, noise on, falls": (lambda: standalone_ssp("plant_smc2", DEFAULT_OUT), dict(stop=5.0)),
    "standalone FMI 3.0 (swapped in), falls: terminate": (
        lambda: standalone_ssp("plant_smc2", DEFAULT_OUT), dict(stop=5.0, swap=_fmi3_standalone("SMC2"))),
    "standalone on a slope, quiet, every 10th row": (
        lambda: standalone_ssp("plant_smc1", DEFAULT_OUT),
        dict(stop=3.0, record_every=10, set={**QUIET, "plant.alpha": "0.0873"})),
}


@pytest.mark.parametrize("case", list(CASES))
def test_c_loop_equals_python_loop(monkeypatch, case):
    system, kw = CASES[case]
    res = _both(monkeypatch, system(), **kw)
    assert len(res.data) > 10
    if "falls" in case:
        assert res.status == "fallen" and "fell" in res.message


def test_many_small_chunks_equal_one_loop(monkeypatch):
    """CHUNK_SECONDS = 0: every call of the C loop runs 64 steps and resumes where it paused."""
    monkeypatch.setattr(loop, "CHUNK_SECONDS", 0.0)
    calls = []
    run_chunk = cloop.NativeLoop.run
    monkeypatch.setattr(cloop.NativeLoop, "run", lambda self, *a: (calls.append(a[1:3]), run_chunk(self, *a))[1])
    res = _both(monkeypatch, ssp_path("plant_smc1"), stop=1.0, record_every=3, set=QUIET)
    assert calls[:3] == [(0, 64), (64, 128), (128, 192)] and len(calls) == 16
    assert len(res.data) == 1000 // 3 + 2


class _StopAfter:
    """An InterruptFlag whose Ctrl-C arrives at the n-th look."""

    def __init__(self, n: int) -> None:
        self.n = n

    @property
    def hit(self) -> bool:
        self.n -= 1
        return self.n < 0

    def check(self) -> None:
        pass

    def restore(self) -> None:
        pass


@pytest.mark.parametrize("record_every", [1, 5])
def test_an_interrupted_c_loop_keeps_complete_rows(monkeypatch, record_every):
    """Ctrl-C seen between two chunks: status interrupted, the rows a prefix of the full run's
    and the last one the point where it stopped (kept even when it is not a k-th one)."""
    from mwip_fmi.cosim import master

    monkeypatch.setattr(loop, "CHUNK_SECONDS", 0.0)
    full = run(ssp_path("plant_smc2"), stop=1.0, set=QUIET, progress=False, record_every=record_every)
    monkeypatch.setattr(master, "InterruptFlag", lambda: _StopAfter(2))
    cut = run(ssp_path("plant_smc2"), stop=1.0, set=QUIET, progress=False, record_every=record_every)
    assert cut.status == "interrupted" and cut.settings["loop"] == "C"
    assert cut.stop_time == pytest.approx(0.192) and "t = 0.192 s" in cut.message  # 3 chunks of 64 steps
    n = len(cut.data) - 1
    assert cut.data[:n].tobytes() == full.data[:n].tobytes()
    last = full.data[full.data["time"] <= 0.192 + 1e-12][-1]
    if record_every == 1:
        assert cut.data[-1].tobytes() == last.tobytes()
    assert cut.data["time"][-1] == pytest.approx(0.192)
    assert np.isfinite(cut.data[-1].tolist()).all()


def test_a_plan_with_a_python_call_runs_in_python(monkeypatch):
    """Wrapping an FMI function in Python (as a test recording calls does) cannot be run from C:
    the master says which loop it used and why."""
    from mwip_fmi.cosim.component import FmuComponent

    fmi = FmuComponent.fmi
    monkeypatch.setattr(FmuComponent, "fmi", lambda self, f: (lambda *a, _r=fmi(self, f): _r(*a)))
    res = run(ssp_path("plant_smc2"), stop=0.01, set=QUIET, progress=False)
    assert res.ok and res.settings["loop"].startswith("Python (component 'plant': fmi2GetReal is not a bare C call")


def test_an_unknown_loop_choice_is_refused_by_name(monkeypatch):
    from mwip_fmi.cosim import CosimError

    monkeypatch.setenv(cloop.ENV, "pyhton")
    with pytest.raises(CosimError, match=r"MWIP_FMI_LOOP='pyhton': expected 'c' \(the default\) or 'python'"):
        run(ssp_path("plant_lqr"), stop=0.01, progress=False)
    monkeypatch.setenv(cloop.ENV, "C")
    assert run(ssp_path("plant_lqr"), stop=0.01, progress=False).settings["loop"] == "C"
