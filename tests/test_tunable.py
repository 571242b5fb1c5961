"""Tunable controller gains: variability="tunable" in every family from the specs, a change in the
middle of a run equals a run that starts from the changed gain there, refused values are refused
alike, and the master's --set-at (C loop and Python loop the same bits)."""
import json

import numpy as np
import pytest
from helpers import QUIET, ensure_built, ssp_path

from mwip_fmi.core import care
from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.core.signals import MEASURED_NAMES, STATE_NAMES
from mwip_fmi.cosim import cloop, run
from mwip_fmi.cosim.component import FmuComponent
from mwip_fmi.cosim.errors import CosimError
from mwip_fmi.fmu.build import DEFAULT_OUT, FMI_VERSIONS, fmu_path
from mwip_fmi.fmu.interface import PLANT, kinds, model_name, variables
from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp
from mwip_fmi.fmu.standalone import standalone_dir

FAMILIES = [(f, v) for f in ("pythonfmu", "standalone") for v in FMI_VERSIONS]
NEW = {"smc1": ("lam1", 4.0), "smc2": ("mu1", 2.0), "lqr": ("q_th_b", 400.0), "pid": ("kp_b", 1100.0)}
"""The gain each test changes, and its new value (the loop stays upright with it)."""


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def _fmu(family: str, fmi: str, kind: str):
    if family == "pythonfmu":
        return fmu_path(kind, fmi=fmi)
    return standalone_dir(DEFAULT_OUT, fmi) / f"{model_name(kind)}.fmu"


def test_every_registered_controller_has_a_gain_changed_here():
    assert set(NEW) == set(REGISTRY.kinds())
    for kind, (gain, _) in NEW.items():
        assert REGISTRY[kind].params.spec(gain).tunable


@pytest.mark.parametrize("family, fmi", FAMILIES)
def test_variability_comes_from_the_specs(family, fmi):
    """A controller's gains and nominal model are tunable, the plant's parameters fixed; the
    modelDescription of every family says what the interface says."""
    from fmpy import read_model_description

    for kind in kinds():
        md = read_model_description(str(_fmu(family, fmi, kind)))
        got = {v.name: v.variability for v in md.modelVariables if v.causality == "parameter"}
        want = {v.name: v.variability for v in variables(kind) if v.causality == "parameter"}
        assert got == want, (kind, family, fmi)
        assert set(want.values()) == ({"fixed"} if kind == PLANT else {"tunable"}), kind


def _loop(plant, ctrl, n, change=None, feed_from=None, start=0):
    """Gauss-Seidel as the master: rows (q, tau) from point ``start`` to ``n``; ``change`` = (k, name,
    value) set on the controller at point k, before the exchange; the measured inputs fed returned."""
    y, q = plant.getter(list(MEASURED_NAMES)), plant.getter(list(STATE_NAMES))
    feed, tau, apply = ctrl.setter(list(STATE_NAMES)), ctrl.getter(["tau"]), plant.setter(["tau"])
    rows, fed = [], []
    h = 1e-3
    for k in range(start, n + 1):
        if change and k == change[0]:
            ctrl.set(change[1], change[2])
        m = y()
        fed.append(m)
        feed(m)
        u = tau()
        apply(u)
        rows.append((*q(), u[0]))
        if k == n:
            break
        assert plant.do_step(k * h, h)[0] and ctrl.do_step(k * h, h)[0]
    return np.array(rows), fed


@pytest.mark.parametrize("family, fmi", FAMILIES)
@pytest.mark.parametrize("kind", list(NEW))
def test_a_gain_changed_mid_run_equals_a_run_that_starts_with_it(kind, family, fmi):
    """A: the gain changes at t = 0.3 s.  B: a controller with the new gain from its start, fed A's
    measurements up to 0.3 s (so its memory, which no gain shapes, is A's), and the plant restored
    from A's FMU state at 0.3 s.  From 0.3 s on both give the same bits; before, A is the run
    without the change, and after it differs (the change was taken)."""
    gain, value = NEW[kind]
    K, n = 300, 600
    pa, ca = FmuComponent("plant", _fmu(family, fmi, PLANT)), FmuComponent("controller", _fmu(family, fmi, kind))
    p0, c0 = FmuComponent("plant", _fmu(family, fmi, PLANT)), FmuComponent("controller", _fmu(family, fmi, kind))
    pb, cb = FmuComponent("plant", _fmu(family, fmi, PLANT)), FmuComponent("controller", _fmu(family, fmi, kind))
    try:
        for c in (pa, ca, p0, c0, pb):
            c.initialize()
        cb.set(gain, value)
        cb.initialize()
        a1, fed = _loop(pa, ca, K - 1)  # up to the exchange of the point before the change
        assert pa.do_step((K - 1) * 1e-3, 1e-3)[0] and ca.do_step((K - 1) * 1e-3, 1e-3)[0]
        state = pa.serialize(pa.get_state())  # at point K: a state of one instance, for another one
        a2, _ = _loop(pa, ca, n, change=(K, gain, value), start=K)
        a = np.vstack([a1, a2])
        base, _ = _loop(p0, c0, n)
        # B: the controller's memory through A's measurements, the plant from A's state
        feed = cb.setter(list(STATE_NAMES))
        for k, m in enumerate(fed):
            feed(m)
            assert cb.do_step(k * 1e-3, 1e-3)[0]
        pb.set_state(pb.deserialize(state))
        b, _ = _loop(pb, cb, n, start=K)
        assert a[K:].tobytes() == b.tobytes()
        assert a[:K].tobytes() == base[:K].tobytes()
        assert not np.array_equal(a[K:, -1], base[K:, -1])
    finally:
        for c in (pa, ca, p0, c0, pb, cb):
            c.free()


def _refusal(family, fmi, name, value, before=None):
    """The log message and the value after setting ``name`` = ``value`` on an initialized LQR."""
    c = FmuComponent("controller", _fmu(family, fmi, "lqr"))
    try:
        for k, v in (before or {}).items():
            c.set(k, v)
        c.initialize()
        old = c.getter([name])()[0]
        with pytest.raises(Exception):
            c.set(name, value)
        msgs = [m for s, m in c.log if s != "OK"]
        assert c.getter([name])()[0] == old
        c.setter(list(STATE_NAMES))([0.0, 0.0, 7.0, 0.0])
        assert c.do_step(0.0, 1e-3)[0]  # the instance goes on with its old design
        return msgs[-1]
    finally:
        c.free()


def test_refused_values_are_refused_alike_in_every_family():
    """A weight that leaves no stabilising Riccati solution, and one out of range: an Error naming
    why, the value stays, the instance goes on.  The Riccati refusal is the same message byte for
    byte in the pythonfmu and standalone FMUs; the range refusal too up to the unit after the
    allowed range, which the standalone FMUs' range check (mw_params.h) does not print."""
    undamped = {"D_w": 0.0, "D_b": 0.0}
    msgs = {f: _refusal(*f, "q_dth_w", 0.0, undamped) for f in FAMILIES}
    assert set(msgs.values()) == {f"controller: parameter q_dth_w = 0 refused (CareError: {care.NO_SOLUTION}); "
                                  "it stays 1"}, msgs
    msgs = {f: _refusal(*f, "r_tau", 0.0) for f in FAMILIES}
    prefix = ("controller: parameter r_tau = 0 refused (invalid parameter: parameter r_tau = 0 1/(N.m)2 is out of "
              "range; allowed (0, inf)")
    assert all(m.startswith(prefix) and m.endswith("; it stays 0.01") for m in msgs.values()), msgs


def _both(monkeypatch, system, **kw):
    fast = run(system, progress=False, **kw)
    with monkeypatch.context() as m:
        m.setenv(cloop.ENV, "python")
        slow = run(system, progress=False, **kw)
    assert fast.settings["loop"] == "C" and slow.settings["loop"].startswith("Python")
    assert fast.data.tobytes() == slow.data.tobytes()
    assert (fast.status, fast.message, fast.stop_time) == (slow.status, slow.message, slow.stop_time)
    return fast


@pytest.mark.skipif(cloop.library()[0] is None, reason="the C loop is not available")
@pytest.mark.parametrize("standalone", [False, True])
def test_master_set_at_splits_the_c_loop_and_equals_the_python_loop(monkeypatch, standalone):
    """--set-at at two points (one right after the other, one inside a chunk): the C loop, split
    there, gives the Python loop's bits; the rows before the first point are the unchanged run's;
    the settings record it; and the run equals the hand-made loop of the test above."""
    system = standalone_ssp("plant_smc2", DEFAULT_OUT) if standalone else ssp_path("plant_smc2")
    monkeypatch.setattr("mwip_fmi.cosim.loop.CHUNK_SECONDS", 0.0)  # many chunks: 64 steps each
    changes = ["0.1:controller.mu1=2", "0.101:controller.mu1=2.5", "0.2:controller.eta=2"]
    res = _both(monkeypatch, system, stop=0.3, set=QUIET, set_at=changes)
    base = run(system, progress=False, stop=0.3, set=QUIET)
    assert res.data[:100].tobytes() == base.data[:100].tobytes()
    assert not np.array_equal(res["controller.tau"][100:], base["controller.tau"][100:])
    assert res.settings["set_at"] == [
        {"time": 0.1, "variable": "controller.mu1", "value": "2", "step": 100},
        {"time": 0.101, "variable": "controller.mu1", "value": "2.5", "step": 101},
        {"time": 0.2, "variable": "controller.eta", "value": "2", "step": 200}]
    fmi, family = "2.0", "standalone" if standalone else "pythonfmu"
    p, c = FmuComponent("plant", _fmu(family, fmi, PLANT)), FmuComponent("controller", _fmu(family, fmi, "smc2"))
    try:
        for k, v in QUIET.items():
            p.set(k.removeprefix("plant."), v)
        p.initialize()
        c.initialize()
        rows, _ = _loop(p, c, 100)
    finally:
        p.free()
        c.free()
    assert rows[:, 1].tobytes() == res["plant.th_b"][:101].tobytes()


def test_set_at_is_checked_before_the_run(tmp_path):
    system = ssp_path("plant_smc2")
    with pytest.raises(CosimError, match=r"no variable 'mu11' \(did you mean 'mu1'"):
        run(system, stop=0.1, progress=False, set_at=["0.05:controller.mu11=2"])
    with pytest.raises(CosimError, match="m_b is a fixed parameter of MwipPlant.fmu: it cannot change during a run"):
        run(system, stop=0.1, progress=False, set_at=["0.05:plant.m_b=100"])
    with pytest.raises(CosimError, match="is not a communication point"):
        run(system, stop=0.1, progress=False, set_at=["0.0505:controller.mu1=2"])
    with pytest.raises(CosimError, match="input th_b is fed by a connection"):
        run(system, stop=0.1, progress=False, set_at=["0.05:controller.th_b=2"])
    with pytest.raises(CosimError, match="expected TIME:COMPONENT.NAME=VALUE"):
        run(system, stop=0.1, progress=False, set_at=["controller.mu1=2"])


def test_cli_set_at_writes_it_into_the_json(tmp_path, capsys):
    from mwip_fmi.cli import main

    system = str(standalone_ssp("plant_lqr", DEFAULT_OUT))
    assert main(["run", system, "--stop", "0.2", "--no-progress", "--out", str(tmp_path),
                 "--set-at", "0.1:controller.q_th_b=400", "--set-at", "0.15:controller.dth_w_ref=6"]) == 0
    settings = json.loads(next(tmp_path.glob("*.json")).read_text())["settings"]
    assert [s["variable"] for s in settings["set_at"]] == ["controller.q_th_b", "controller.dth_w_ref"]
    assert main(["run", system, "--stop", "0.2", "--no-progress", "--out", str(tmp_path),
                 "--set-at", "0.1:plant.m_b=100"]) != 0
    assert "m_b is a fixed parameter" in capsys.readouterr().err


OMS_SET_DRIVER = r"""
import sys
from OMSimulator import SSP, CRef
ssp, out, name, value = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
model = SSP(ssp)
root = model.activeVariant.system.name if hasattr(model.activeVariant, "system") else "root"
im = model.instantiate()
im.setResultFile(out)
im.setStopTime(0.6)
im.setFixedStepSize(1e-3)
im.setLoggingInterval(1e-3)
im.initialize()
im.stepUntil(0.3)
im.setValue(CRef(root, "controller", name), value)
print("SET", im.getValue(CRef(root, "controller", name)))
im.stepUntil(0.6)
im.terminate()
im.delete()
print("OMS-DONE")
"""


@pytest.mark.parametrize("standalone", [False, True])
def test_omsimulator_python_api_changes_a_gain_as_set_at_does(tmp_path, standalone):
    """OMSimulator's Python API: setValue between two stepUntil calls (the LQR's q_th_b at 0.3 s)
    gives our master's --set-at 0.3:controller.q_th_b=400 run, to its CSV's 12 digits; only the
    tau of the 0.3 s row differs, which OMSimulator wrote before the set.  (Its FMI 3.0 import
    does not initialize these FMUs: see tests/test_judges.py.)"""
    import subprocess

    from test_judges import OMS_RTOL, _oms, _oms_rows

    exe = _oms("omspython")
    system = standalone_ssp("plant_lqr", DEFAULT_OUT) if standalone else ssp_path("plant_lqr")
    script, csv = tmp_path / "drv.py", tmp_path / "out.csv"
    script.write_text(OMS_SET_DRIVER)
    r = subprocess.run([str(exe), str(script), str(system), str(csv), "q_th_b", "400"], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "OMS-DONE" in r.stdout and "SET 400.0" in r.stdout and "error:" not in log, log[-3000:]
    theirs = _oms_rows(csv)
    ours = run(system, stop=0.6, progress=False, set_at=["0.3:controller.q_th_b=400"])
    base = run(system, stop=0.6, progress=False)
    assert len(theirs["time"]) == len(ours["time"]) == 601
    for name in ("plant.th_w", "plant.th_b", "plant.dth_w", "plant.dth_b", "controller.tau"):
        keep = np.arange(601) != 300 if name == "controller.tau" else slice(None)
        np.testing.assert_allclose(theirs[name][keep], ours[name][keep], rtol=OMS_RTOL, atol=1e-300, err_msg=name)
    assert abs(theirs["controller.tau"][300] - base["controller.tau"][300]) <= 1e-9 * abs(base["controller.tau"][300])
    assert not np.allclose(ours["controller.tau"][301:], base["controller.tau"][301:], rtol=1e-6)


LQR_CASES = {
    "weights, nominal mass, dth_w_ref = 8": dict(set=["controller.q_th_b=37", "controller.r_tau=0.1",
                                                     "controller.m_b=200", "controller.dth_w_ref=8"]),
    "reference and weights changed mid-run": dict(set=["controller.q_dth_w=5"],
                                                  set_at=["0.2:controller.dth_w_ref=6", "0.3:controller.r_tau=0.03",
                                                          "0.4:controller.I_b=50"]),
}


@pytest.mark.parametrize("fmi", FMI_VERSIONS)
@pytest.mark.parametrize("case", list(LQR_CASES))
def test_standalone_lqr_equals_the_pythonfmu_lqr_with_any_parameters(case, fmi):
    """The README's "same numbers, bit for bit" for the LQR with parameters other than the
    defaults and changed during the run (Table III on): every column of the master's run of the
    standalone system equals the pythonfmu system's to the last bit (FMI 3.0: both FMUs swapped in)."""
    kw = LQR_CASES[case]
    runs = []
    for family in ("pythonfmu", "standalone"):
        swap = ([f"plant={_fmu(family, fmi, PLANT)}", f"controller={_fmu(family, fmi, 'lqr')}"]
                if fmi == "3.0" else None)
        system = standalone_ssp("plant_lqr", DEFAULT_OUT) if family == "standalone" else ssp_path("plant_lqr")
        runs.append(run(system, stop=0.6, progress=False, swap=swap, **kw))
    a, b = runs
    assert a.status == b.status == "completed", (a.message, b.message)
    assert a.data.tobytes() == b.data.tobytes()
