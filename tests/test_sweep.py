"""Robustness sweeps: the whole grid, the same table whatever runs it, resume, Ctrl-C, bad input named."""
import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from helpers import ensure_built

from mwip_fmi.cli import main
from mwip_fmi.core.params import ParameterError
from mwip_fmi.studies.engine import run_scenario
from mwip_fmi.studies.executors import _bounded, deferred_signals, make
from mwip_fmi.studies.monitor import metrics
from mwip_fmi.studies.plan import Axis, Plan
from mwip_fmi.studies.store import Store, StudyMismatch, default_format, read_table
from mwip_fmi.studies.sweep import run_study, summarize, sweep

MWIP = [sys.executable, "-c", "from mwip_fmi.cli import entry; entry()"]


def _without(rows, *keys):
    return [{k: v for k, v in r.items() if k not in keys} for r in rows]


def _same(a, b):
    """Rows equal, NaN equal to NaN."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k] == y[k] or (isinstance(x[k], float) and math.isnan(x[k]) and math.isnan(y[k])), (k, x, y)


def test_sweep_runs_the_whole_grid_in_parallel(tmp_path):
    params = {"m_b": [200.0, 310.6], "alpha": [0.0, math.radians(-5)]}
    path = sweep("smc1", [0, 1, 2], params, tmp_path, t_stop=3.0, jobs=2)
    rows = read_table(path)
    assert [r["index"] for r in rows] == list(range(12))
    assert {(r["seed"], r["params"]) for r in rows} == {
        (s, f"m_b={m:g};alpha={a:g}") for s in (0, 1, 2) for m in params["m_b"] for a in params["alpha"]}
    # a worker's result is the single run's result
    plan = Plan("smc1", (Axis("m_b", (200.0, 310.6)), Axis("alpha", (0.0, math.radians(-5)))), range(3), t_stop=3.0)
    single = metrics(run_scenario(plan.scenario(8), "reference"))
    assert rows[8]["final_dth_w"] == single.final_dth_w and rows[8]["status"] == single.status
    assert rows[8]["seed"] == 2 and rows[8]["m_b"] == 200.0
    assert "m_b=200;alpha=0" in summarize(path)


def test_seeds_change_the_disturbances(tmp_path):
    rows = read_table(sweep("smc1", [0, 1], {}, tmp_path, t_stop=2.0, jobs=1))
    assert rows[0]["final_dth_w"] != rows[1]["final_dth_w"]


def test_alpha_deg_is_shown_in_degrees(tmp_path, capsys):
    assert main(["sweep", "--controller", "lqr", "--seeds", "0", "--alpha-deg", "0,-5", "--stop", "0.5", "--jobs", "1",
                 "--out", str(tmp_path), "--disturbances", "off", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "alpha_deg=-5 " in out and "alpha_deg=0 " in out and "0.0872" not in out
    assert [r["alpha_deg"] for r in read_table(tmp_path / "sweep.parquet")] == [0.0, -5.0]


@pytest.mark.parametrize("args,match", [
    (["--vary", "mass=1,2"], "mass: not a plant or disturbance parameter"),
    (["--vary", "m_b=-1"], "parameter m_b = -1 kg is out of range"),
    (["--vary", "m_b=a,b"], "not a comma-separated list"),
    (["--vary", "m_b=nan"], "--vary m_b=nan: nan is not finite"),
    (["--vary", "m_b=1,1"], "m_b: a value is repeated"),
    (["--vary", "m_b=100", "--vary", "m_b=200"], "--vary m_b: given more than once"),
    (["--vary", "alpha=0", "--alpha-deg", "5"], "--alpha-deg sets alpha too"),
    (["--alpha-deg", "inf"], "--alpha-deg: inf is not finite"),
    (["--alpha-deg", "95"], "parameter alpha = 1.65806 rad is out of range"),
    (["--seeds", "x:y"], "--seeds 'x:y'"),
    (["--seeds", "5:5"], "--seeds 5:5: the range is empty"),
    (["--seeds", "0:3000000000"], "seeds 0..2999999999: every run's seed must lie in [0, 2147483647]"),
    (["--stop", "0"], "--stop 0.0: the horizon must be"),
    (["--stop", "-1"], "--stop -1.0: the horizon must be"),
    (["--stop", "nan"], "--stop nan: the horizon must be"),
    (["--jobs", "-1"], "--jobs -1: must be >= 1"),
    (["--jobs", "0"], "--jobs 0: must be >= 1"),
    (["--workers", "0"], "--workers 0: must be >= 1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    (["--scheduler", "127.0.0.1"], "expected an address such as tcp://HOST:PORT"),
    (["--chunk", "0"], "--chunk 0: must be >= 1"),
])
def test_bad_sweep_arguments_are_named(tmp_path, capsys, args, match):
    assert main(["sweep", "--out", str(tmp_path), *args]) == 1
    assert match in capsys.readouterr().err


def test_huge_seed_ranges_are_lazy_and_bounded():
    plan = Plan("smc2", (Axis("m_b", (137.6, 310.6)),), range(0, 100_000_000))
    assert len(plan) == 200_000_000 and plan.seed(199_999_999) == 99_999_999
    assert plan.scenario(199_999_999).plant == {"m_b": 310.6}
    pulled = []

    def chunks():
        for i in range(10**9):  # far more chunks than could ever be held
            pulled.append(i)
            yield [i]

    class Done:
        def __init__(self, c):
            self.c = c

        def result(self):
            return [{"index": self.c[0]}]

        def cancel(self):
            pass
    it = _bounded(Done, chunks(), 4, lambda fs: {min(fs, key=lambda f: f.c[0])})
    got = [next(it)[0]["index"] for _ in range(50)]
    it.close()
    assert got == list(range(50)) and len(pulled) <= 50 + 4


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_compacted_parts_are_the_tables_bytes_and_resume(tmp_path, fmt):
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    spec = {"study": "compact"}
    store = Store(tmp_path, spec, fmt, name="t", runs=10)
    for k in (3, 0, 6):  # out of order, as chunks finish
        store.write([{"index": i, "x": i * 0.1} for i in range(k, k + 3)])
    store.table()  # no compaction by itself (sweep, map)
    assert len(list((tmp_path / "parts").iterdir())) == 3
    table = store.table()
    store.compact(table)
    (part,) = (tmp_path / "parts").iterdir()
    assert part.read_bytes() == table.read_bytes()
    listed = json.loads((tmp_path / "study.json").read_text())["parts"]
    assert list(listed) == [part.name]
    again = Store(tmp_path, spec, fmt, name="t", runs=10)  # resumes from the one part
    assert again.done() == set(range(9))
    again.write([{"index": 9, "x": 0.9}])
    again.compact(again.table())
    assert [r["index"] for r in read_table(again.table())] == list(range(10))
    assert len(list((tmp_path / "parts").iterdir())) == 1
    kept = part.parent / sorted(p.name for p in part.parent.iterdir())[0]
    again.compact(again.table())  # nothing to do: the same one part
    assert list((tmp_path / "parts").iterdir()) == [kept]


def test_rerun_resumes_instead_of_truncating(tmp_path):
    plan = Plan("smc1", (), range(0, 4), t_stop=0.5)
    first = run_study(plan, tmp_path, jobs=1, progress=False, log=lambda s: None)
    logs = []
    again = run_study(plan, tmp_path, jobs=1, progress=False, log=logs.append)
    assert (first.ran, again.ran, again.done) == (4, 0, 4) and "4 of 4 runs already done" in logs[0]
    assert len(read_table(again.path)) == 4
    # a gap in the part numbers (a write interrupted before its rename) never overwrites a later part
    (tmp_path / "parts" / "part-000001.parquet").rename(tmp_path / "parts" / "part-000007.parquet")
    store = Store(tmp_path, plan.spec())
    store.write([{**read_table(again.path)[0], "index": 99}])
    assert sorted(p.name for p in (tmp_path / "parts").iterdir()) == ["part-000007.parquet", "part-000008.parquet"]
    with pytest.raises(StudyMismatch, match="holds another study .different t_stop"):
        run_study(Plan("smc1", (), range(0, 4), t_stop=1.0), tmp_path, jobs=1, progress=False)
    assert run_study(Plan("smc1", (), range(0, 2), t_stop=1.0), tmp_path, jobs=1, progress=False, fresh=True,
                     log=lambda s: None).ran == 2
    # a study written under the earlier row definitions (no "outcome" in its plan) is another study
    meta = tmp_path / "study.json"
    old = json.loads(meta.read_text())
    del old["plan"]["outcome"]
    meta.write_text(json.dumps(old))
    with pytest.raises(StudyMismatch, match="holds another study .different outcome"):
        run_study(Plan("smc1", (), range(0, 2), t_stop=1.0), tmp_path, jobs=1, progress=False)


@pytest.mark.parametrize("engine", ["reference", "batch"])
def test_invalid_parameters_are_a_failed_row_naming_them(tmp_path, engine):
    # tau1_t_on = 30 s with the default tau1_t_off = 16 s is invalid only as a combination
    plan = Plan("smc2", (Axis("tau1_t_on", (0.2, 30.0)),), range(2), engine=engine, t_stop=0.5)
    res = run_study(plan, tmp_path, jobs=1, progress=False, verify=0, fmt="csv", log=lambda s: None)
    rows = read_table(res.path)
    assert res.path.suffix == ".csv" and [r["status"] for r in rows] == ["completed", "error"] * 2
    assert all("tau1_t_off" in r["message"] for r in rows[1::2])
    assert "error: parameter tau1_t_off = 16 s must be >= tau1_t_on = 30 s" in summarize(res.path)


def test_batch_study_equals_reference_and_verifies_a_sample_through_the_fmus(tmp_path):
    ensure_built()
    axes = (Axis("alpha", (0.0, 30.0, -5.0), degrees=True),)
    ref = run_study(Plan("smc1", axes, range(2), t_stop=1.5), tmp_path / "ref", jobs=1, progress=False, log=print)
    batch = run_study(Plan("smc1", axes, range(2), engine="batch", t_stop=1.5), tmp_path / "batch", jobs=1,
                      progress=False, verify=2, log=print)
    _same(_without(read_table(ref.path), "engine"), _without(read_table(batch.path), "engine"))
    v = batch.verification
    assert len(v["runs"]) == 2 and v["ok"] and v["max_difference"] <= 1e-9, v
    assert json.loads((tmp_path / "batch" / "study.json").read_text())["verification"]["runs"] == v["runs"]


def test_without_dask_or_pyarrow_the_options_say_how_to_install_them(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ParameterError, match=r"pip install \"mwip-fmi\[dask\]\""):
        make(workers=2)
    assert make(jobs=1).workers == 1  # no option: no Dask needed
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert default_format() == "csv"
    with pytest.raises(ParameterError, match=r"pip install \"mwip-fmi\[parquet\]\""):
        Store(tmp_path, {}, "parquet")


def _interruptible(cmd):
    """A child that gets Ctrl-C like a terminal's foreground job (the test runner may ignore SIGINT)."""
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _dask():
    if importlib.util.find_spec("distributed") is None:
        return pytest.param("--workers", marks=pytest.mark.skip(reason="Dask distributed not installed (the dask extra)"))
    return "--workers"


@pytest.mark.parametrize("executor", ["--jobs", _dask()])  # the local pool, a Dask LocalCluster
def test_ctrl_c_stops_keeps_finished_runs_and_the_same_command_resumes(tmp_path, executor):
    out = tmp_path / "study"
    n = 200 if executor == "--jobs" else 1000  # Dask: runs enough to outlast the first flush of results
    cmd = MWIP + ["sweep", "--controller", "smc1", "--seeds", f"0:{n}", "--stop", "1", executor, "2", "--chunk", "2",
                  "--out", str(out), "--no-progress"]
    p = _interruptible(cmd)
    deadline = time.monotonic() + 120
    while not (out / "study.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    if executor == "--jobs":
        time.sleep(1.0)  # some runs finish
    else:  # the cluster's start-up is not bounded: wait for the first written results
        while not any((out / "parts").glob("part-*")) and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and time.monotonic() - t0 < 10, err
    assert "Traceback" not in err and "run the same command again to resume" in err
    kept = read_table(out / "sweep.parquet")
    assert 0 < len(kept) < n
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(kept)} of {n} runs already done, {n - len(kept)} to go" in r.stdout
    parts = [row["index"] for p_ in sorted((out / "parts").iterdir()) for row in read_table(p_)]
    assert sorted(parts) == list(range(n))  # no finished run redone
    # the same table as an uninterrupted study (the batch engine equals the reference run by run)
    whole = run_study(Plan("smc1", (), range(n), engine="batch", t_stop=1.0), tmp_path / "whole", jobs=1,
                      progress=False, verify=0, log=lambda s: None)
    _same(_without(read_table(out / "sweep.parquet"), "engine"), _without(read_table(whole.path), "engine"))


_DASK_WINDOW = """
import os, signal, threading, time
from mwip_fmi.studies import executors

def slow_chunk(spec, idx):
    time.sleep(30)

executors.run_chunk = slow_chunk
ex = executors.DaskExecutor(workers=1, processes=False)
# Ctrl-C while Dask's event loop has not yet started the wait: the window where distributed's own
# cancel fails with a NameError and prints a traceback
ex.client.loop.add_callback(time.sleep, 1.5)
threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
t0 = time.monotonic()
try:
    next(ex.map({}, [[0]]))
except KeyboardInterrupt:
    print(f"interrupted after {time.monotonic() - t0:.2f} s", flush=True)
time.sleep(1.5)  # the event loop runs what the interrupt scheduled
ex.close(cancel=True)
"""


def test_a_signal_in_a_deferred_block_runs_its_handler_when_the_block_ends():
    got = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)  # the test runner may ignore it
    try:
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert got == []  # held
        assert got == [signal.SIGTERM]
        with pytest.raises(KeyboardInterrupt), deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGTERM, old)
        signal.signal(signal.SIGINT, old_int)


def test_ctrl_c_inside_a_dask_wait_is_an_ordinary_interrupt():
    pytest.importorskip("distributed", reason="Dask distributed not installed (the dask extra)")
    r = subprocess.run([sys.executable, "-c", _DASK_WINDOW], capture_output=True, text=True, timeout=120,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert r.returncode == 0 and "interrupted after" in r.stdout, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "NameError" not in r.stderr, r.stderr
    # acted on as soon as the loop is free (1.5 s) and the poll returns, not when the chunk ends (30 s)
    assert float(r.stdout.split()[2]) < 5, r.stdout


@pytest.fixture(scope="module")
def dask_processes():
    """A Dask scheduler and one worker as separate processes on 127.0.0.1 (ended afterwards)."""
    pytest.importorskip("distributed", reason="Dask distributed not installed (the dask extra)")
    tmp = Path(tempfile.mkdtemp())
    sched_file = tmp / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
            time.sleep(0.1)
        addr = json.loads(sched_file.read_text())["address"]
        assert addr.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nworkers", "1",
                                       "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard", "--no-nanny"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
        yield addr
        Client(addr, timeout="30s").shutdown()  # scheduler and worker end at once (SIGTERM drains slowly)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(3)
            except subprocess.TimeoutExpired:  # a worker that ran tasks can linger after the shutdown
                p.kill()
                p.wait(10)


def test_same_table_in_process_on_a_local_cluster_and_on_a_separate_scheduler(tmp_path, dask_processes):
    plan = Plan("smc2", (Axis("m_b", (200.0, 310.6)), Axis("alpha", (0.0, 20.0), degrees=True)), range(2), t_stop=1.0)
    quiet = dict(progress=False, log=lambda s: None)
    alone = read_table(run_study(plan, tmp_path / "alone", jobs=1, **quiet).path)
    local = read_table(run_study(plan, tmp_path / "local", workers=2, chunk=3,
                                 cluster={"processes": False}, **quiet).path)
    remote = read_table(run_study(plan, tmp_path / "remote", scheduler=dask_processes, chunk=2, **quiet).path)
    assert len(alone) == 8
    _same(alone, local)
    _same(alone, remote)
