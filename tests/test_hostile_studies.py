"""Issue 24: study folders that cannot lie, and results that survive Ctrl-C while written.

Each case plants or tampers with something in ``--out`` as a hostile user (or a confused one)
would, and asserts the safe outcome: the study is refused with a reason naming the file (a
ParameterError subclass, i.e. exit 1 from the CLI), nothing is written outside ``--out``.
The folders are made with :class:`Store` directly (no runs), so each case takes milliseconds.
"""
from __future__ import annotations

import json
import os
import signal
import stat
import sys

import numpy as np
import pytest

from mwip_fmi.cosim.results import SimResult, write_csv
from mwip_fmi.core.params import ParameterError
from mwip_fmi.report import output
from mwip_fmi.studies.store import Store, StudyFolderError, read_table

SPEC = {"controller": "smc1", "t_stop": 1.0}
ROW = {"index": 0, "seed": 0, "controller": "smc1", "status": "ok", "message": "", "th_b": 0.1}


def _study(tmp_path, n=2, runs=4):
    s = Store(tmp_path, SPEC, "csv", runs=runs)
    for i in range(n):
        s.write([{**ROW, "index": i}])
    return s


def test_a_folder_without_study_json_is_refused_not_resumed(tmp_path):
    _study(tmp_path)
    (tmp_path / "study.json").unlink()
    with pytest.raises(StudyFolderError, match="no study.json"):
        Store(tmp_path, SPEC, "csv", runs=4)
    assert not (tmp_path / "study.json").exists()  # not rewritten with this plan


def test_a_resume_of_an_untouched_folder_works(tmp_path):
    _study(tmp_path)
    assert Store(tmp_path, SPEC, "csv", runs=4).done() == {0, 1}


@pytest.mark.parametrize("attack", ["invalid_json", "a_list", "a_folder", "a_symlink", "no_plan", "parts_not_a_table"])
def test_a_bad_study_json_is_refused(tmp_path, attack):
    _study(tmp_path)
    meta = tmp_path / "study.json"
    if attack == "invalid_json":
        meta.write_text("{not json")
    elif attack == "a_list":
        meta.write_text("[1, 2]")
    elif attack == "a_folder":
        meta.unlink()
        meta.mkdir()
    elif attack == "a_symlink":
        (tmp_path / "elsewhere.json").write_text(meta.read_text())
        meta.unlink()
        meta.symlink_to(tmp_path / "elsewhere.json")
    elif attack == "no_plan":
        meta.write_text("{}")
    else:
        meta.write_text(json.dumps({"plan": SPEC, "parts": [1]}))
    with pytest.raises(StudyFolderError):
        Store(tmp_path, SPEC, "csv", runs=4)


def _plant(tmp_path, attack):
    parts = tmp_path / "parts"
    if attack == "fifo":
        os.mkfifo(parts / "part-000009.csv")
    elif attack == "symlinked_part":
        (tmp_path.parent / "outside.csv").write_text("index\n0\n")
        (parts / "part-000009.csv").symlink_to(tmp_path.parent / "outside.csv")
    elif attack == "folder_part":
        (parts / "part-000009.csv").mkdir()
    elif attack == "unexpected_name":
        (parts / "notes.txt").write_text("hi")
    elif attack == "foreign_rows":  # a valid part of another study (or rows typed in)
        write_csv_rows = "index,seed,controller,status,message,th_b\n3,3,smc1,ok,,0.5\n"
        (parts / "part-000009.csv").write_text(write_csv_rows)
    elif attack == "edited_part":
        p = parts / "part-000001.csv"
        p.write_text(p.read_text().replace("0.1", "0.2"))
    elif attack == "parts_is_a_file":
        for p in parts.iterdir():
            p.unlink()
        parts.rmdir()
        parts.write_text("")
    elif attack == "parts_symlink":
        target = tmp_path.parent / "elsewhere"
        parts.rename(target)
        parts.symlink_to(target)


ATTACKS = ["fifo", "symlinked_part", "folder_part", "unexpected_name", "foreign_rows", "edited_part",
           "parts_is_a_file", "parts_symlink"]


@pytest.mark.parametrize("attack", ATTACKS)
def test_planted_or_tampered_parts_are_refused(tmp_path, attack):
    out = tmp_path / "out"
    _study(out)
    _plant(out, attack)
    with pytest.raises(StudyFolderError) as e:
        Store(out, SPEC, "csv", runs=4)
    assert str(out) in str(e.value)


def test_fresh_never_deletes_through_a_symlink(tmp_path):
    out = tmp_path / "out"
    _study(out)
    _plant(out, "parts_symlink")
    with pytest.raises(StudyFolderError, match="symbolic link"):
        Store(out, SPEC, "csv", runs=4, fresh=True)
    assert len(list((tmp_path / "elsewhere").iterdir())) == 2  # the folder it pointed to is intact


def test_fresh_removes_a_planted_link_not_its_target(tmp_path):
    out = tmp_path / "out"
    _study(out)
    _plant(out, "symlinked_part")
    Store(out, SPEC, "csv", runs=4, fresh=True)
    assert (tmp_path / "outside.csv").read_text() == "index\n0\n"


def test_an_index_outside_the_plan_is_refused(tmp_path):
    s = Store(tmp_path, SPEC, "csv", runs=4)
    s.write([{**ROW, "index": 7}])  # listed (this program wrote it) but the plan has 4 runs
    with pytest.raises(StudyFolderError, match="run index 7 is not one of this plan's 4 runs"):
        Store(tmp_path, SPEC, "csv", runs=4).done()


def test_a_corrupt_part_is_an_error_not_a_traceback(tmp_path):
    s = Store(tmp_path, SPEC, "csv", runs=4)
    s.write([{**ROW, "index": "x"}])  # written by us, but its index is no number
    with pytest.raises(StudyFolderError, match="cannot be read"):
        Store(tmp_path, SPEC, "csv", runs=4).done()


def test_leftovers_of_a_killed_write_are_removed(tmp_path):
    _study(tmp_path)
    (tmp_path / "parts" / ".part-abc.tmp").write_text("half a part")
    assert Store(tmp_path, SPEC, "csv", runs=4).done() == {0, 1}
    assert not (tmp_path / "parts" / ".part-abc.tmp").exists()


def test_study_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        s = _study(tmp_path)
        s.table()
    finally:
        os.umask(old)
    for p in [tmp_path / "study.json", tmp_path / "sweep.csv", *(tmp_path / "parts").iterdir()]:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_an_empty_out_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ParameterError, match="--out is empty"):
        Store("", SPEC, "csv")
    assert not any(tmp_path.iterdir())


def _result(n=50):
    data = np.zeros(n, dtype=[("time", float), ("plant.th_b", float)])
    data["time"] = np.arange(n) * 1e-3
    return SimResult(data, settings={"system": "x"})


def test_ctrl_c_while_run_writes_keeps_every_row(tmp_path, monkeypatch):
    """SIGINT arrives in the middle of the CSV write: both files are still written complete,
    then KeyboardInterrupt (the CLI's exit 130)."""
    def write_then_interrupt(data, path):
        os.kill(os.getpid(), signal.SIGINT)  # delivered to this (main) thread at once
        return write_csv(data, path)

    monkeypatch.setattr(output, "write_csv", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        output.write_run(_result(), tmp_path, name="r")
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 51
    assert json.loads((tmp_path / "r.json").read_text())["points"] == 50


def test_a_csv_header_is_never_a_spreadsheet_formula(tmp_path):
    data = np.zeros(1, dtype=[("time", float), ("=HYPERLINK(1).x", float), ("@cmd", float)])
    write_csv(data, tmp_path / "x.csv")
    header = (tmp_path / "x.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", "'=HYPERLINK(1).x", "'@cmd"]


def test_rows_read_back_are_this_studys(tmp_path):
    s = _study(tmp_path, n=3)
    assert [r["index"] for r in read_table(s.table())] == [0, 1, 2]


def test_unbounded_noise_draws_are_refused_before_allocating():
    """noise_period = 1e-11 s asked 1e8 samples for one 1 ms step (4.7 GB); a step of 1e300 s or a
    crafted state with a huge negative noise_index likewise: refused with the option to change."""
    import time

    from mwip_fmi.core.disturbances import Disturbances
    from mwip_fmi.core.params import DisturbanceParams, PlantParams

    t0 = time.monotonic()
    d = Disturbances(DisturbanceParams(noise_period=1e-11), PlantParams())
    with pytest.raises(ParameterError, match="choose a larger noise_period or a shorter step"):
        d.measurement_noise(1e-3)
    d = Disturbances(DisturbanceParams(), PlantParams())
    with pytest.raises(ParameterError, match="would need"):
        d.measurement_noise(1e300)
    state = d.get_state()
    with pytest.raises(ParameterError, match="not a disturbance state"):
        d.set_state({**state, "noise_index": -10**12})
    assert d.noise_index == -1  # the refused state changed nothing
    assert time.monotonic() - t0 < 5
    d.measurement_noise(2e-3)  # a normal draw still works
    assert d.noise_index == 2


@pytest.mark.parametrize("kwargs,match", [
    ({"jobs": 5000}, "--jobs 5000: at most"),
    ({"workers": 500}, "--workers 500: at most"),
])
def test_process_counts_are_capped(kwargs, match):
    from mwip_fmi.studies import executors

    with pytest.raises(ParameterError, match=match):
        executors.make(**kwargs)


def test_a_huge_grid_is_refused_before_allocating():
    import time

    from mwip_fmi.studies.stability import parse_axis

    t0 = time.monotonic()  # (the runs themselves are lazy: a study of 1e8 runs is fine, tests/test_sweep.py)
    with pytest.raises(ParameterError, match="more than 10000 points; use fewer points"):
        parse_axis("m_b=1:2:100000000", "--x")
    assert time.monotonic() - t0 < 5


def test_a_horizon_beyond_the_step_limit_is_refused():
    from mwip_fmi.studies.plan import Plan

    with pytest.raises(ParameterError, match="--stop 1e\\+09: .* more than the limit"):
        Plan("smc1", (), seeds=None, t_stop=1e9)
    with pytest.raises(ParameterError, match="--stop 1e\\+07"):
        Plan("smc1", (), engine="batch", t_stop=1e7)  # the batch engine's own FMU check refused it later


def _cli(*argv):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "mwip_fmi.cli", *argv], capture_output=True, text=True, timeout=300)


def test_study_options_that_make_no_sense_are_exit_1(tmp_path):
    r = _cli("sweep", "--out", str(tmp_path / "s"), "--verify", "-1", "--stop", "0.1", "--seeds", "0:1")
    assert r.returncode == 1 and "--verify -1: must be >= 0" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = _cli("map", "--out", str(tmp_path / "m"), "--controllers", "", "--stop", "0.1")
    assert r.returncode == 1 and "--controllers is empty" in r.stderr, r.stderr
    r = _cli("sweep", "--out", "", "--stop", "0.1", "--seeds", "0:1")
    assert r.returncode == 1 and "--out is empty" in r.stderr, r.stderr


def test_an_unwritable_out_is_exit_1_not_a_traceback(tmp_path):
    if os.geteuid() == 0:
        long = tmp_path / ("x" * 300)  # root writes anywhere: a name too long is the OS error then
        r = _cli("sweep", "--out", str(long), "--stop", "0.1", "--seeds", "0:1", "--jobs", "1", "--verify", "0")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        r = _cli("sweep", "--out", str(ro / "s"), "--stop", "0.1", "--seeds", "0:1", "--jobs", "1", "--verify", "0")
    assert r.returncode == 1 and "error:" in r.stderr and "Traceback" not in r.stderr, r.stderr


def _ssv(tmp_path, edit):
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "ssp" / "resources" / "controller_nominal.ssv"
    p = tmp_path / "x.ssv"
    p.write_text(edit(src.read_text()))
    return p


def test_comments_and_processing_instructions_in_ssv_and_ssd_are_not_values(tmp_path):
    """Schema-valid XML: a comment or PI as the first child of ssv:Parameter, or inside
    ssd:Connector, used to be a traceback."""
    from pathlib import Path

    from mwip_fmi.cosim import ssp

    plain = {p.name: p.value for p in ssp.read_ssv(_ssv(tmp_path, lambda t: t))}
    p = _ssv(tmp_path, lambda t: t.replace('<ssv:Parameter name="m_w">', '<ssv:Parameter name="m_w"><!-- c --><?pi x?>'))
    assert {q.name: q.value for q in ssp.read_ssv(p)} == plain
    import shutil

    from helpers import ensure_built

    from mwip_fmi.cosim import read_system
    from mwip_fmi.fmu.build import fmu_dir

    ensure_built()
    repo = Path(__file__).resolve().parents[1] / "ssp"
    shutil.copytree(repo / "resources", tmp_path / "resources")
    text = (repo / "plant_smc2.ssd").read_text()
    assert '<ssd:Connector name="tau" kind="input">' in text
    (tmp_path / "s.ssd").write_text(text.replace('<ssd:Connector name="tau" kind="input">',
                                                 '<ssd:Connector name="tau" kind="input"><!-- torque --><?pi y?>'))
    system = read_system(tmp_path / "s.ssd", fmu_dir=fmu_dir())
    assert system.components["plant"].connectors["tau"].unit == "N.m"


def test_a_unit_factor_of_zero_is_refused(tmp_path):
    from mwip_fmi.cosim import ssp
    from mwip_fmi.cosim.errors import SSPError

    p = _ssv(tmp_path, lambda t: t.replace('<ssc:BaseUnit kg="1"/>', '<ssc:BaseUnit kg="1" factor="0"/>', 1))
    with pytest.raises(SSPError, match="factor 0 .* must be finite, the factor non-zero"):
        ssp.read_ssv(p)


def _sweep_proc(out, seeds="0:400", chunk="4"):
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-m", "mwip_fmi.cli", "sweep", "--out", str(out), "--seeds", seeds,
                             "--stop", "2", "--jobs", "2", "--format", "csv", "--no-progress", "--verify", "0",
                             "--chunk", chunk],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _children(pid):
    from pathlib import Path

    kids = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids |= {int(k) for k in (task / "children").read_text().split()}
    return kids


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    from pathlib import Path

    st = Path(f"/proc/{pid}/stat")
    return st.exists() and st.read_text().split(")")[-1].split()[0] != "Z"


def _wait_for_parts(out, proc, timeout=120):
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        if (out / "parts").exists() and any((out / "parts").glob("part-*")):
            return
        time.sleep(0.2)
    pytest.fail("no part was written: " + (proc.stderr.read() if proc.poll() is not None else "still running"))


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="needs Linux /proc to list the worker processes")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_the_sweep_ends_its_workers(tmp_path, sig):
    """SIGTERM: the finished runs are written (the table too) and the workers end; SIGKILL: the
    workers still end with their parent (PR_SET_PDEATHSIG), none keeps running."""
    import time

    out = tmp_path / "s"
    if sig == signal.SIGTERM:
        proc = _sweep_proc(out)
        _wait_for_parts(out, proc)
    else:  # chunks of 200 runs: a worker busy for a minute would outlive its parent by that much
        proc = _sweep_proc(out, chunk="200")
        t0 = time.monotonic()
        while len(_children(proc.pid)) < 2 and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        time.sleep(2)
    workers = _children(proc.pid)
    assert workers, "the local pool has no worker processes"
    proc.send_signal(sig)
    proc.wait(timeout=60)
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 20:
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers), "workers outlived the sweep"
    if sig == signal.SIGTERM:
        assert proc.returncode == 130, proc.stderr.read()
        rows = read_table(out / "sweep.csv")
        assert rows and len(rows) == len(Store(out, json.loads((out / "study.json").read_text())["plan"], "csv").done())


def test_info_output_has_no_terminal_controls():
    from mwip_fmi.cosim.info import printable

    shown = printable("plant\x1b[2J\x07\u202egnp.exe\tx\nnext é")
    assert shown == "plant\\x1b[2J\\x07\\u202egnp.exe\\x09x\nnext é"


def test_staging_folders_of_killed_builds_are_removed(tmp_path):
    import subprocess

    from mwip_fmi.fmu.build import remove_stale_stages

    dead = subprocess.Popen(["true"])
    dead.wait()  # a process id that is no longer in use (reaped)
    stale = tmp_path / f"mwip_stage_{dead.pid}_abc"
    (stale / "core").mkdir(parents=True)
    live = tmp_path / f"mwip_stage_{os.getpid()}_xyz"
    live.mkdir()
    other = tmp_path / "mwip_stage_notapid_q"
    other.mkdir()
    assert remove_stale_stages(str(tmp_path)) == [stale]
    assert not stale.exists() and live.exists() and other.exists()


@pytest.mark.parametrize("edit", ["nan_angle", "absurd_tau1", "nan_time"])
def test_a_crafted_plant_state_is_refused_unchanged(edit):
    from mwip_fmi.core.params import DisturbanceParams, PlantParams
    from mwip_fmi.core.plant import Plant

    plant = Plant(PlantParams(), DisturbanceParams())
    good = plant.get_state()
    bad = json.loads(json.dumps(good))
    if edit == "nan_angle":
        bad["q"][1] = float("nan")
    elif edit == "absurd_tau1":
        bad["realized"]["tau1_amplitude"] = 1e300
    else:
        bad["t"] = float("nan")
    with pytest.raises(ParameterError, match="not a state of a run"):
        plant.set_state(bad)
    assert plant.get_state() == good
    plant.set_state(good)  # a real state is still accepted


def test_an_unreachable_scheduler_is_exit_1_with_a_message(tmp_path):
    """--scheduler naming an address nobody listens on (loopback, a closed port): exit 1 naming it,
    no traceback (Dask's connect timeout shortened to 2 s for the test)."""
    pytest.importorskip("distributed", reason="Dask (the test extra) is not installed")
    import subprocess
    import sys

    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    r = subprocess.run([sys.executable, "-m", "mwip_fmi.cli", "sweep", "--controller", "smc1", "--seeds", "0:4",
                        "--stop", "1", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "s"),
                        "--no-progress"], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1, r.stderr
    assert "tcp://127.0.0.1:9" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "after 2 s" in r.stderr, r.stderr  # Dask's setting is the user's to change, not overridden


_POOL_CHILD = """
import sys, time
from mwip_fmi.studies.executors import pool_of
with pool_of(2) as pool:
    futures = [pool.submit(time.sleep, 120) for _ in range(2)]
    while len(pool._processes) < 2:
        time.sleep(0.05)
    print(" ".join(map(str, pool._processes)), flush=True)
    futures[0].result()
"""


def _gone(pids: list[int], seconds: float = 20.0) -> bool:
    import time

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        alive = []
        for pid in pids:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    if f.read().split(") ", 1)[1].split()[0] != "Z":
                        alive.append(pid)
            except FileNotFoundError:
                pass
        if not alive:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux's")
@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_a_studys_workers_end_with_ctrl_c_and_with_its_process(how):
    """The studies' process pools (reproduce's LQR sweep, the readings study, the slope searches):
    Ctrl-C ends busy workers at once instead of waiting for their tasks, and a killed parent
    leaves none behind (before: Ctrl-C of `reproduce` under load left two workers holding its
    stdout, forever)."""
    import subprocess
    import time

    p = subprocess.Popen([sys.executable, "-c", _POOL_CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    pids = [int(x) for x in p.stdout.readline().split()]
    assert len(pids) == 2, p.stderr.read()
    t0 = time.monotonic()
    p.send_signal(getattr(signal, how))
    p.wait(timeout=60)
    assert time.monotonic() - t0 < 30  # not the tasks' 120 s
    assert _gone(pids), f"workers {pids} outlived their parent ({how})"
    if how == "SIGINT":
        assert p.returncode != 0 and "KeyboardInterrupt" in p.stderr.read()
