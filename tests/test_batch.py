"""The batch engine equals the reference simulator run by run (1e-12), falls included."""
import importlib.util
import math

import pytest

from mwip_fmi.core.controllers import REGISTRY, make_controller
from mwip_fmi.core.params import ACTUAL, DisturbanceParams, InitialState
from mwip_fmi.studies.batch import simulate_batch
from mwip_fmi.studies.monitor import PEAK_SKIP
from mwip_fmi.studies.outcome import FIELDS, of_result
from mwip_fmi.studies.reference import simulate

# tau1 moved into the short horizon so that the disturbance torque is exercised too
PAPER = DisturbanceParams(tau1_t_on=1.0, tau1_t_off=2.0)
CASES = [(ACTUAL.replace(alpha=math.radians(a), m_b=m), d.replace(seed=s))
         for s, (a, m, d) in enumerate([(0, 310.6, PAPER), (5, 310.6, PAPER), (-5, 200.0, PAPER), (25, 310.6, PAPER),
                                        (0, 310.6, DisturbanceParams.OFF), (-5, 310.6, DisturbanceParams.OFF),
                                        (40, 150.0, DisturbanceParams.OFF), (60, 310.6, DisturbanceParams.OFF)])]


def assert_rows_equal(a: dict, b: dict, tol: float = 1e-12) -> None:
    for k in FIELDS:
        x, y = a[k], b[k]
        if isinstance(x, float) and not (math.isnan(x) and math.isnan(y)):
            assert abs(x - y) <= tol * max(1.0, abs(y)), (k, x, y)
        elif not isinstance(x, float):
            assert x == y, (k, x, y)


def kernel_param(k: str):
    """The compiled step needs numba (the batch extra); the numpy stepper needs nothing."""
    if k == "numba" and importlib.util.find_spec("numba") is None:
        return pytest.param(k, marks=pytest.mark.skip(reason="numba not installed (pip install 'mwip-fmi[batch]')"))
    return k


KERNELS = [kernel_param(k) for k in ("numba", "numpy")]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("name", REGISTRY.kinds())  # every registered controller
def test_batch_equals_reference_with_and_without_disturbances_on_slopes(name, kernel):
    plants, dists = zip(*CASES)
    rows = simulate_batch(make_controller(name), plants, dists, t_stop=4.0, kernel=kernel)
    refs = [of_result(simulate(make_controller(name), plant=p, dist=d, t_stop=4.0)) for p, d in CASES]
    assert {r["status"] for r in refs} == {"completed", "fallen"}  # both kinds of ending are compared
    for row, ref in zip(rows, refs):
        assert_rows_equal(row, ref)  # includes the fall time (stop_time) and the fall message


@pytest.mark.parametrize("kernel", KERNELS)
def test_batch_bias_reading_and_substeps_equal_reference(kernel):
    """Noise drawn once per run (another noise period) and 3 RK4 substeps per step; falls in a substep."""
    dists = [DisturbanceParams(noise_period=1e9, seed=s) for s in range(4)]
    plants = [ACTUAL.replace(alpha=math.radians(a)) for a in (0.0, 5.0, 30.0, 60.0)]
    rows = simulate_batch(make_controller("smc2"), plants, dists, t_stop=3.0, substeps=3, kernel=kernel)
    assert rows[-1]["status"] == "fallen"
    for row, p, d in zip(rows, plants, dists):
        assert_rows_equal(row, of_result(simulate(make_controller("smc2"), plant=p, dist=d, t_stop=3.0, substeps=3)))


def test_batch_refuses_mixed_noise_periods():
    with pytest.raises(ValueError, match="share noise_period"):
        simulate_batch(make_controller("smc1"), [ACTUAL] * 2,
                       [DisturbanceParams(), DisturbanceParams(noise_period=0.002)], t_stop=1.0)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("th_b0", [0.0, -1.55])  # upright at t0 (sign 0); falling back at 1 rad/s (before 0.1 s)
def test_transient_peak_edge_cases_equal_reference(kernel, th_b0):
    """peak_th_b is monitor.transient_peak in every engine: also when th_b(0) = 0, and for a run
    that ends before PEAK_SKIP without crossing zero."""
    init = InitialState(th_b0=th_b0, dth_b0=-1.0 if th_b0 else 0.0)
    rows = simulate_batch(make_controller("smc1"), [ACTUAL], [DisturbanceParams.OFF], t_stop=1.0, init=init,
                          kernel=kernel)
    ref = simulate(make_controller("smc1"), plant=ACTUAL, dist=DisturbanceParams.OFF, t_stop=1.0, init=init)
    if th_b0:
        assert ref.status == "fallen" and ref.stop_time < PEAK_SKIP
    assert_rows_equal(rows[0], of_result(ref))


@pytest.mark.parametrize("kernel", KERNELS[:1])  # numba (the numpy stepper steps from Python, no blocks)
def test_the_compiled_loop_carries_its_clocks_across_blocks(kernel, monkeypatch):
    """The compiled loop gets the clocks, noise indices and SMC2's memory 333 steps at a time
    (CLOCK_BLOCK): runs of 4000 steps, falls inside a block included, give the rows of one block
    for the whole run bit for bit, and equal the reference."""
    import mwip_fmi.studies.batch as B

    plants, dists = zip(*CASES)
    whole = simulate_batch(make_controller("smc2"), plants, dists, t_stop=4.0, kernel=kernel)
    monkeypatch.setattr(B, "CLOCK_BLOCK", 333)
    blocks = simulate_batch(make_controller("smc2"), plants, dists, t_stop=4.0, kernel=kernel)
    assert {r["status"] for r in blocks} == {"completed", "fallen"}
    for a, b, (p, d) in zip(blocks, whole, CASES):
        assert_rows_equal(a, b, tol=0.0)
        assert_rows_equal(a, of_result(simulate(make_controller("smc2"), plant=p, dist=d, t_stop=4.0)))
