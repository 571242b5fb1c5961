"""The master's fast path: the minimal FMI call sequence per step, the result storage."""
import ctypes

import numpy as np
import pytest
from helpers import QUIET, ensure_built, ssp_path

from mwip_fmi.cosim import CosimError, cloop, run
from mwip_fmi.cosim.component import FmuComponent


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def _counted(monkeypatch, loop: str = "Python") -> list[tuple[str, str]]:
    """Wrap every bare FMI function the master takes from a component; record (component, call).

    ``loop="C"``: the wrapper is a C function pointer (a ctypes callback with the FMI signature),
    which the master's loop in C calls as it calls the FMU's own; ``"Python"``: a Python
    function, so the master runs its loop in Python."""
    calls: list[tuple[str, str]] = []
    original = FmuComponent.fmi
    thunks = []

    def fmi(self, function):
        raw = original(self, function)

        def counted(*args):
            calls.append((self.name, function))
            return raw(*args)
        if loop == "Python":
            return counted
        thunks.append(ctypes.CFUNCTYPE(raw.restype, *raw.argtypes)(counted))
        return thunks[-1]
    monkeypatch.setattr(FmuComponent, "fmi", fmi)
    return calls


def _steps(calls: list[tuple[str, str]], do_step: str = "fmi2DoStep") -> list[list[tuple[str, str]]]:
    """The calls between consecutive doSteps of the last component (one communication step each)."""
    ends = [i for i, c in enumerate(calls) if c == ("controller", do_step)]
    return [calls[a + 1:b + 1] for a, b in zip(ends, ends[1:])]


# What the coupling needs per step (plant outputs do not depend on tau; the controller's
# do, directly): Gauss-Seidel reads the plant, feeds and reads the controller, feeds the
# plant; Jacobi reads both, then feeds both.  Then both step.  The plant's Boolean output
# `fallen` feeds nothing, and its model description says it changes only in a refused step:
# it is read once before the loop and after a refused step, never per step.
GS = [("plant", "fmi2GetReal"), ("controller", "fmi2SetReal"), ("controller", "fmi2GetReal"),
      ("plant", "fmi2SetReal")]
JACOBI = [("plant", "fmi2GetReal"), ("controller", "fmi2GetReal"), ("plant", "fmi2SetReal"),
          ("controller", "fmi2SetReal")]
RECORD = [("plant", "fmi2GetBoolean")]
STEP = [("plant", "fmi2DoStep"), ("controller", "fmi2DoStep")]


def _fmi3(seq: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The same calls in the FMI 3.0 API."""
    names = {"fmi2GetReal": "fmi3GetFloat64", "fmi2SetReal": "fmi3SetFloat64", "fmi2GetBoolean": "fmi3GetBoolean",
             "fmi2DoStep": "fmi3DoStep"}
    return [(c, names[f]) for c, f in seq]


def _loop_used(res, loop: str) -> None:
    if loop == "C" and cloop.library()[0] is None:
        pytest.skip(f"the C loop is not available: {cloop.library()[1]}")
    assert res.settings["loop"].split()[0] == loop


@pytest.mark.parametrize("loop", ["C", "Python"])
@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("algorithm,exchange", [("gauss-seidel", GS), ("jacobi", JACOBI)])
def test_minimal_call_sequence_per_step(monkeypatch, algorithm, exchange, fmi, loop):
    """FMI 3.0 too: its plant declares `fallen` held in <Annotations> (FMI 2.0: VendorAnnotations)."""
    calls = _counted(monkeypatch, loop)
    res = run(ssp_path("plant_smc2", fmi=fmi), stop=0.05, algorithm=algorithm, set=QUIET, progress=False)
    _loop_used(res, loop)
    exchange, step = (exchange, STEP) if fmi == "2.0" else (_fmi3(exchange), _fmi3(STEP))
    steps = _steps(calls, step[-1][1])
    assert res.ok and len(steps) == 49  # 50 steps; the first has the initial exchange before it
    for seq in steps:
        assert seq == exchange + step
    assert calls[-2:] == exchange[-2:]  # the last point: its exchange, no step


@pytest.mark.parametrize("loop", ["C", "Python"])
@pytest.mark.parametrize("algorithm,exchange", [("gauss-seidel", GS), ("jacobi", JACOBI)])
def test_other_outputs_without_the_annotation_are_read_for_kept_rows(monkeypatch, algorithm, exchange, loop):
    """An FMU that does not declare `fallen` held (here: the annotation hidden) gets it read
    for every kept row, and only then."""
    monkeypatch.setattr(FmuComponent, "_held_outputs", lambda self: frozenset())
    calls = _counted(monkeypatch, loop)
    res = run(ssp_path("plant_smc2"), stop=0.05, algorithm=algorithm, set=QUIET, progress=False, record_every=10)
    _loop_used(res, loop)
    steps = _steps(calls)
    assert len(res.data) == 6 and len(steps) == 49
    for k, seq in enumerate(steps, start=1):
        assert seq == exchange + (RECORD if k % 10 == 0 else []) + STEP, k


def test_a_held_output_is_read_after_the_refused_step():
    """SMC2 falls at 3.894 s with the paper's noise: `fallen` is read after that step, so the
    last row says so; every row before says not fallen (as a run that reads it every row)."""
    res = run(ssp_path("plant_smc2"), stop=5.0, progress=False)
    assert res.status == "fallen" and res["plant.fallen"][-1] == 1.0 and not res["plant.fallen"][:-1].any()


def test_record_every_keeps_every_kth_point_and_the_last():
    full = run(ssp_path("plant_smc1"), stop=0.5, set=QUIET, progress=False)
    every = run(ssp_path("plant_smc1"), stop=0.5, set=QUIET, progress=False, record_every=7)
    idx = list(range(0, 501, 7)) + [500]
    assert every.data.dtype == full.data.dtype and every.settings["record_every"] == 7
    assert np.array_equal(every.data, full.data[idx])  # the same loop, fewer rows kept
    for bad in (0, -1, 1.5, True):
        with pytest.raises(CosimError, match="record_every"):
            run(ssp_path("plant_smc1"), stop=0.1, progress=False, record_every=bad)


def test_results_are_one_structured_array_sized_to_the_rows():
    """One float64 column per signal, no second copy: 8 bytes per column per row, and an early
    stop (SMC2 falls at 3.894 s with the paper's noise) holds only its rows."""
    res = run(ssp_path("plant_smc2"), stop=20.0, progress=False)
    assert res.status == "fallen" and len(res.data) == 3895
    assert res.data.base is None and res.data.flags.owndata
    assert res.data.nbytes == len(res.data) * 8 * len(res.names)
    assert np.isnan(res["controller.tau"][-1]) and res["time"][-1] == pytest.approx(3.894)


def test_float_kernels_are_bit_identical_to_the_generic_core():
    """The scalar plant's RK4 and the controllers' (8)-(10) with the constants bound once do the
    same float operations as rk4_step/compact: equal to the last bit, at random states."""
    from mwip_fmi.core.dynamics import compact, float_compact, float_rk4, rk4_step
    from mwip_fmi.core.params import ACTUAL

    rng = np.random.default_rng(14)
    for _ in range(300):
        p = ACTUAL.replace(m_b=float(rng.uniform(50, 400)), alpha=float(rng.uniform(-0.5, 0.5)),
                           D_w=float(rng.uniform(0, 5)), D_b=float(rng.uniform(0, 1)))
        q = tuple(float(v) for v in rng.normal(0, 1, 4))
        tau, tau1 = (float(v) for v in rng.normal(0, 50, 2))
        dt = float(rng.uniform(1e-4, 1e-2))
        assert float_rk4(p)(q, dt, tau, tau1) == rk4_step(p, q, dt, tau, tau1)
        assert float_compact(p)(*q[1:]) == compact(p, *q[1:])


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and len(a) == len(b) and all(
        np.array_equal(a[n], b[n], equal_nan=True) for n in a.dtype.names)


def test_a_reset_instance_equals_a_fresh_one():
    """The FMU engine instantiates once per process and resets (fmi2Reset) between runs: after
    runs with other parameters, a fall and a refused parameter, a run equals a fresh one exactly."""
    from mwip_fmi.cosim.component import ComponentPool

    pool = ComponentPool()
    path = ssp_path("plant_smc2")
    try:
        before = run(path, stop=2.0, set={"plant.m_b": "200", "plant.seed": "3", "controller.mu1": "2"}, pool=pool,
                     progress=False)
        kept = dict(pool._idle)
        assert before.ok and len(kept) == 2
        fell = run(path, stop=5.0, pool=pool, progress=False)  # the paper's noise: falls at 3.894 s
        assert fell.status == "fallen"
        assert all(pool._idle[k] is c for k, c in kept.items())  # the same instances, reset
        with pytest.raises(CosimError, match="m_b"):
            run(path, stop=1.0, set={"plant.m_b": "-1"}, pool=pool, progress=False)
        for settings in ({"plant.seed": "1"}, {**QUIET, "plant.alpha": "0.05"}):
            reused = run(path, stop=3.0, set=settings, pool=pool, progress=False)
            fresh = run(path, stop=3.0, set=settings, progress=False)
            assert _same(reused.data, fresh.data) and reused.status == fresh.status
            assert reused.message == fresh.message
        assert all(pool._idle[k] is c for k, c in kept.items())
    finally:
        pool.close()
    assert not pool._idle


def test_fmu_engine_reuses_its_instances():
    from mwip_fmi.core.scenarios import Scenario
    from mwip_fmi.studies import engine

    sc = Scenario("reuse", "test", "test", "smc1", plant={"alpha": 0.02}, disturbances="off", t_stop=1.0)
    engine.close_fmu_session()
    try:
        first = engine.run_scenario(sc, "fmu")
        instances = dict(engine.fmu_session().pool._idle)
        second = engine.run_scenario(sc, "fmu")
        assert dict(engine.fmu_session().pool._idle) == instances
        assert _same(first.data, second.data)
        ref = engine.run_scenario(sc, "reference")
        assert np.array_equal(first["plant.th_b"], ref["plant.th_b"])
    finally:
        engine.close_fmu_session()


def _session_files(sc) -> list[str]:
    from mwip_fmi.studies import engine

    engine.run_scenario(sc, "fmu")
    session = engine.fmu_session()
    return ([d.workdir.name for d in session.systems.values()] +
            [str(c.unzipdir) for c in session.pool._idle.values()])


def test_a_pool_worker_frees_its_fmus_when_it_ends():
    """Worker processes end with os._exit (no atexit): the session is closed anyway, so the
    extracted archive and FMU folders are gone once the pool has shut down."""
    from concurrent.futures import ProcessPoolExecutor
    from pathlib import Path

    from mwip_fmi.core.scenarios import Scenario

    sc = Scenario("worker", "test", "test", "smc1", disturbances="off", t_stop=0.5)
    with ProcessPoolExecutor(1) as pool:
        files = pool.submit(_session_files, sc).result()
    assert len(files) == 3 and all(Path(f).is_absolute() for f in files)
    assert not any(Path(f).exists() for f in files)
