"""Issue 10 (items 2, 6, 7, 8, 11, 13) and issue 16 (items 3, 4): bad input to ``run`` gets a
clear error before anything runs, Ctrl-C stops a run between steps, ``--ssv`` binds every
file given, in order, and the JSON says which."""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import QUIET, ensure_built, fmu_path, ssp_path

from mwip_fmi.cli import main
from mwip_fmi.cosim import CosimError, run


@pytest.fixture(scope="module", autouse=True)
def built():
    ensure_built()


def test_seed_in_range_still_runs():
    res = run(ssp_path("plant_smc2"), stop=0.002, set={"plant.seed": "2147483647"}, progress=False)
    assert res.ok


@pytest.mark.parametrize("argv,match", [
    (["--stop", "inf"], r"stop time inf must be finite"),
    (["--stop", "1e5", "--step", "1e-6"], r"more than the limit"),
    (["--set", "plant.m_b=abc"], r"m_b = 'abc' is not a number"),
])
def test_cli_bad_input_exits_1_without_traceback(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert main(["run", str(ssp_path("plant_smc2")), "--out", str(out), "--no-progress", *argv]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert __import__("re").search(match, err), err
    assert not out.exists()


def test_out_that_is_a_file_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    (tmp_path / "file").write_text("x")
    import mwip_fmi.cosim as cosim

    monkeypatch.setattr(cosim, "run", lambda *a, **k: pytest.fail("the run started"))
    for out in (tmp_path / "file", tmp_path / "file" / "sub"):
        assert main(["run", str(ssp_path("plant_smc2")), "--out", str(out), "--no-progress"]) == 1
        assert "--out" in capsys.readouterr().err
    assert (tmp_path / "file").read_text() == "x"


def test_ssv_repeated_applies_every_file_in_order_and_is_recorded(tmp_path):
    # bare in-archive names (issue 16.3); a later file overrides an earlier one (16.4, 10.13)
    res = run(ssp_path("plant_smc2"), stop=0.05, ssv=["plant=disturbances_off.ssv", "plant=slope_p5.ssv",
                                                      "plant=resources/slope_m5.ssv"], progress=False)
    ref = run(ssp_path("plant_smc2"), stop=0.05, set={**QUIET, "plant.alpha": repr(-math.radians(5))},
              progress=False)
    assert np.array_equal(res["plant.th_b"], ref["plant.th_b"])
    assert res.settings["ssv"] == {"plant": [f"resources/{n}.ssv (in plant_smc2.ssp)"
                                             for n in ("disturbances_off", "slope_p5", "slope_m5")]}
    out = tmp_path / "out"
    assert main(["run", str(ssp_path("plant_smc2")), "--stop", "0.01", "--out", str(out), "--no-progress",
                 "--ssv", "plant=disturbances_off.ssv", "--ssv", "plant=slope_p5.ssv"]) == 0
    assert json.loads((out / "plant_smc2.json").read_text())["settings"]["ssv"]["plant"] == [
        "resources/disturbances_off.ssv (in plant_smc2.ssp)", "resources/slope_p5.ssv (in plant_smc2.ssp)"]


def test_ssv_bare_name_ambiguous_with_a_file_on_disk(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slope_p5.ssv").write_text("<x/>")
    with pytest.raises(CosimError, match=r"--ssv plant=slope_p5\.ssv: ambiguous, both resources/slope_p5\.ssv"):
        run(ssp_path("plant_smc2"), stop=0.01, ssv=["plant=slope_p5.ssv"], progress=False)


def _loop_system(tmp_path: Path) -> Path:
    """Two controllers feeding each other's th_b: an algebraic loop (both are direct feedthrough)."""
    folder = tmp_path / "loop"
    (folder / "resources").mkdir(parents=True)
    shutil.copy(fmu_path("smc2"), folder / "resources" / "MwipSMC2.fmu")
    comp = ('<ssd:Component name="{n}" type="application/x-fmu-sharedlibrary" source="resources/MwipSMC2.fmu">'
            '<ssd:Connectors><ssd:Connector name="th_b" kind="input"><ssc:Real/></ssd:Connector>'
            '<ssd:Connector name="s" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors></ssd:Component>')
    conn = '<ssd:Connection startElement="{a}" startConnector="s" endElement="{b}" endConnector="th_b"/>'
    (folder / "SystemStructure.ssd").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="loop">'
        f'<ssd:System name="loop"><ssd:Elements>{comp.format(n="a")}{comp.format(n="b")}</ssd:Elements>'
        f'<ssd:Connections>{conn.format(a="a", b="b")}{conn.format(a="b", b="a")}</ssd:Connections></ssd:System>'
        '<ssd:DefaultExperiment startTime="0" stopTime="0.005"/></ssd:SystemStructureDescription>')
    return folder / "SystemStructure.ssd"


def test_jacobi_accepts_an_algebraic_loop(tmp_path):
    ssd = _loop_system(tmp_path)
    with pytest.raises(CosimError, match=r"algebraic loop between components a, b.*use algorithm='jacobi'"):
        run(ssd, step=1e-3, progress=False)
    res = run(ssd, step=1e-3, algorithm="jacobi", progress=False)
    assert len(res.data) == 6 and res.ok, res.message
    # Jacobi: every input gets the other's output read at the same point, which that one
    # computed from its inputs of the previous point
    assert np.array_equal(res["a.th_b"], res["b.s"]) and np.array_equal(res["b.th_b"], res["a.s"])


_SIGINT_CHILD = textwrap.dedent("""
    import sys
    from mwip_fmi.cosim import master
    loop = master.step_loop
    def announced(*a, **k):
        print("loop", flush=True)  # the parent sends SIGINT once the stepping has begun
        return loop(*a, **k)
    master.step_loop = announced
    from mwip_fmi.cli import entry
    sys.argv = ["mwip-fmi"] + sys.argv[1:]
    entry()
""")


def test_ctrl_c_stops_the_run_between_steps(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _SIGINT_CHILD, "run", str(ssp_path("plant_lqr")),
                             "--stop", "1000", "--out", str(out), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert proc.stdout.readline().strip() == "loop"
    time.sleep(0.3)  # some steps (not needed: a stop right at the first row is as valid)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "fatal" not in (stdout + stderr).lower(), stderr
    summary = json.loads((out / "plant_lqr.json").read_text())
    assert summary["status"] == "interrupted" and "interrupted (SIGINT)" in summary["message"]
    rows = (out / "plant_lqr.csv").read_text().splitlines()
    assert 1 <= len(rows) - 1 == summary["points"] < 1_000_001
    last = rows[-1].split(",")
    assert all(math.isfinite(float(v)) for v in last)  # a complete row, not a half-stepped one
    assert float(last[0]) == pytest.approx(summary["stop_time"])


_SIGINT_AFTER_LOOP = textwrap.dedent("""
    import os, signal, sys
    from mwip_fmi.cosim import master
    loop = master.step_loop
    def then_ctrl_c(*a, **k):
        result = loop(*a, **k)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C after the last step, before the FMUs are freed
        return result
    master.step_loop = then_ctrl_c
    from mwip_fmi.cli import entry
    sys.argv = ["mwip-fmi"] + sys.argv[1:]
    entry()
""")


def test_ctrl_c_after_the_last_step_is_not_lost(tmp_path):
    """A Ctrl-C that arrives once the loop has ended, while the FMUs are freed, stops the command
    (exit 130, the rows complete) instead of being swallowed (before: exit 0, so `reproduce` went
    on with its next run)."""
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", _SIGINT_AFTER_LOOP, "run", str(ssp_path("plant_lqr")), "--stop", "1",
                        "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=120,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert r.returncode == 130, r.stdout + r.stderr
    assert "after the last step" in r.stdout + r.stderr and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert len((out / "plant_lqr.csv").read_text().splitlines()) == 1 + 1001  # every row kept


def test_ctrl_c_in_the_step_of_a_fall_stops_the_command(tmp_path, monkeypatch):
    """The run keeps its status "fallen" (its rows and fall time are what happened), but the
    command stops: `run` exits 130 saying so, and `reproduce` makes no further run (before: exit 3,
    and `reproduce` went on)."""
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", _SIGINT_AFTER_LOOP, "run", str(ssp_path("plant_smc2")), "--stop", "5",
                        "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=120,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert r.returncode == 130, r.stdout + r.stderr
    assert "fallen at t = 3.894" in r.stdout and "note: SIGINT came as the run stopped (fallen)" in r.stdout, r.stdout
    assert "Traceback" not in r.stderr, r.stderr
    assert json.loads((out / "plant_smc2.json").read_text())["status"] == "fallen"
    from mwip_fmi.cosim.results import SimResult
    from mwip_fmi.studies import engine
    from mwip_fmi.core.scenarios import paper_scenarios

    class Session:
        def run(self, *a, **k):
            return SimResult(np.zeros(0, dtype=[("time", float)]), "fallen", 3.9, "fell", {"signal": "SIGINT"})
    monkeypatch.setattr(engine, "fmu_session", lambda: Session())
    with pytest.raises(KeyboardInterrupt):  # reproduce's runs: the next one is not started
        engine._fmu(paper_scenarios()[0], "standalone")


def test_ctrl_c_stops_reproduce_without_a_traceback(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", _SIGINT_CHILD, "reproduce", "--out", str(tmp_path / "r"),
                             # no studies first (a Ctrl-C in a study: test_hostile_studies.py)
                             "--no-slopes", "--no-gifs", "--no-maps", "--no-lqr-sweep"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    while (line := proc.stdout.readline()) and line.strip() != "loop":
        pass  # the report's own output before its first FMU run
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "mwip-fmi reproduce: interrupted" in stderr


def test_no_fmu_call_after_fmi2fatal(monkeypatch):
    """A component whose step returns fmi2Fatal is never called again, not even to free it."""
    from fmpy.fmi2 import FMU2Slave

    from mwip_fmi.cosim.component import FmuComponent

    calls: list[tuple[str, str]] = []
    for fn in ("terminate", "freeInstance", "getReal", "getBoolean", "getInteger"):
        orig = getattr(FMU2Slave, fn)
        monkeypatch.setattr(FMU2Slave, fn, lambda self, *a, _f=orig, _n=fn: (calls.append((self.instanceName, _n)),
                                                                            _f(self, *a))[1])
    fmi = FmuComponent.fmi

    def recorded(self, function):  # the loop's bare C calls
        raw = fmi(self, function)
        return lambda *a: (calls.append((self.name, function)), raw(*a))[1]
    monkeypatch.setattr(FmuComponent, "fmi", recorded)
    stepper = FmuComponent.stepper

    def fatal_controller(self):
        real = stepper(self)
        if self.name != "controller":
            return real
        steps = [0]

        def step(t, h):  # two good steps, then "fatal" (the real FMU is fine, so not freeing it is safe)
            steps[0] += 1
            if steps[0] > 2:
                calls.append(("controller", "FATAL"))
                return 4
            return real(t, h)
        return step
    monkeypatch.setattr(FmuComponent, "stepper", fatal_controller)
    res = run(ssp_path("plant_smc2"), stop=0.01, progress=False)
    assert res.status == "error" and len(res.data) == 4
    after = calls[calls.index(("controller", "FATAL")) + 1:]
    assert ("plant", "freeInstance") in after
    assert [c for c in calls[:calls.index(("controller", "FATAL"))] if c[0] == "controller"]  # it was recorded
    assert not [c for c in after if c[0] == "controller"], after
    assert all(math.isnan(v) for v in res.data[-1][["controller.tau", "controller.s"]].tolist())


def test_results_larger_than_memory_are_refused_before_stepping(monkeypatch):
    from mwip_fmi.cosim import loop

    monkeypatch.setattr(loop, "result_memory_limit", lambda: 1e6)  # a machine with 2 MB of memory
    with pytest.raises(CosimError, match=r"the results would hold 1e\+04 rows of \d+ columns.*--record-every"):
        run(ssp_path("plant_smc2"), stop=10.0, progress=False)
    res = run(ssp_path("plant_smc2"), stop=10.0, record_every=1000, set=QUIET, progress=False)
    assert res.status != "error" and len(res.data) <= 12  # fewer rows fit
