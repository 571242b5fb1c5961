#!/usr/bin/env python3
"""Standalone C FMUs against the pythonfmu ones, side by side in one run (not part of the tests).

    python benchmarks/bench_standalone.py [--repeat 5] [--short 10] [--long 100] [--json benchmarks/results/bench_standalone.json]

Needs ``python build_fmu.py`` first.  Plant + SMC2, h = 1 ms, Table III switched off:

* ``master standalone`` / ``master pythonfmu``: ``mwip_fmi.cosim.run`` of
  ``plant_smc2_standalone.ssp`` / ``plant_smc2.ssp`` with the master's loop in C (how it runs
  after ``pip install`` with a C compiler), and the same with its loop in Python
  (``MWIP_FMI_LOOP=python``: no compiler at install);
* ``reference``: the in-process reference simulator;
* ``batch``: the batch engine (``mwip_fmi.studies.batch``, its compiled step when numba is
  installed) on 1024 runs of 2 s stepped together, CPU per run-step;
* ``C host``: ``chost/mwip_host.c`` (built here into build/bench/) on the standalone FMUs with
  ``--record-every 1000``: the coupling's six FMI calls a step in C and nothing else, the floor;
  ``master standalone, a row a second`` is the master with ``record_every=1000`` beside it;
* ``fmusim standalone`` / ``fmusim pythonfmu``: the Reference-FMUs' fmusim on the plant alone,
  20 s at 1 ms with a row every step (at rest upright: th_b0 = 0, noise and tau1 off, so that it
  does not fall), CPU time of the child process (user + system).

Per-step cost is CPU time, as the slope between a ``--short`` and a ``--long`` run (loading does not
count; the long horizon makes the difference large against the noise: for the standalone pair
90,000 steps, tens of milliseconds of CPU).  Each of ``--repeat`` rounds measures every engine in
turn; reported are the median and the range over the rounds, and the ratios of engines within a
round (the machine may be shared: compare ratios, not absolute times).  Targets (issue 22):
standalone through the master <= 5 us/step; fmusim on the standalone plant >= 5x less CPU than on
the pythonfmu plant.  Exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
SHORT, LONG = 10.0, 100.0  # the defaults of --short and --long
QUIET = {"plant.noise_on": "false", "plant.damping_random": "false", "plant.tau1_on": "false"}
FMUSIM = Path.home() / ".cache" / "fmi-hosts" / "bin" / "fmusim"
TARGET_US, TARGET_FMUSIM_RATIO = 5.0, 5.0


def _cpu(f) -> float:
    t = time.process_time()
    f()
    return time.process_time() - t


def per_step_master(ssp: Path, loop: str = "C", record_every: int = 1) -> float:
    """One round: the master's marginal CPU per step (us), slope from SHORT to LONG."""
    from mwip_fmi.cosim import cloop, run

    def go(stop: float) -> float:
        res = []
        cpu = _cpu(lambda: res.append(run(ssp, stop=stop, set=QUIET, progress=False, record_every=record_every)))
        assert res[0].ok and res[0].settings["loop"].split()[0] == loop, res[0].settings["loop"]
        return cpu
    old = os.environ.pop(cloop.ENV, None)
    if loop == "Python":
        os.environ[cloop.ENV] = "python"
    try:
        go(1.0)  # warm: FMUs extracted, code loaded
        return (go(LONG) - go(SHORT)) / ((LONG - SHORT) / H) * 1e6
    finally:
        os.environ.pop(cloop.ENV, None)
        if old is not None:
            os.environ[cloop.ENV] = old


def per_step_host(host: Path, fmus: Path, tmp: str) -> float:
    """One round: the C host's marginal CPU per step (us), a row a second, slope from SHORT to LONG."""
    def go(stop: float) -> float:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([str(host), "--stop", str(stop), "--record-every", "1000", "--out", f"{tmp}/host.csv",
                        *(x for k, v in QUIET.items() for x in ("--set", f"{k}={v}")),
                        str(fmus / "MwipPlant.fmu"), str(fmus / "MwipSMC2.fmu")], check=True, capture_output=True,
                       timeout=3600)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return (go(LONG) - go(SHORT)) / ((LONG - SHORT) / H) * 1e6


def per_run_step_batch(runs: int = 1024, t_stop: float = 2.0) -> float:
    """The batch engine's CPU per run-step, ``runs`` SMC2 runs stepped together (compiled first)."""
    from mwip_fmi.core.controllers import make_controller
    from mwip_fmi.core.params import ACTUAL, DisturbanceParams
    from mwip_fmi.studies.batch import simulate_batch

    def go(n: int) -> float:
        return _cpu(lambda: simulate_batch(make_controller("smc2"), [ACTUAL] * n, [DisturbanceParams.OFF] * n,
                                           t_stop=t_stop))
    go(1)  # compile (or load) the step
    return go(runs) / (runs * t_stop / H) * 1e6


def per_step_reference() -> float:
    from mwip_fmi.core.params import DisturbanceParams
    from mwip_fmi.studies.reference import simulate

    def go(stop: float) -> float:
        return _cpu(lambda: simulate("smc2", dist=DisturbanceParams.OFF, t_stop=stop))
    go(1.0)
    return (go(LONG) - go(SHORT)) / ((LONG - SHORT) / H) * 1e6


def fmusim_cpu(fmu: Path, env: dict[str, str]) -> float:
    """CPU seconds of fmusim on the plant alone, LONG s at 1 ms, a row every step."""
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", str(LONG), "--output-interval",
                        str(H), "--start-value", "th_b0", "0", "--start-value", "noise_on", "0",
                        "--start-value", "tau1_on", "0", "--output-file", str(Path(tmp) / "out.csv"), str(fmu)],
                       check=True, capture_output=True, env=env, cwd=tmp, timeout=3600)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        rows = len((Path(tmp) / "out.csv").read_text().splitlines())
        assert rows == int(round(LONG / H)) + 2, rows  # header + every step: it did not fall
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def main(argv: list[str] | None = None) -> int:
    global SHORT, LONG
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--short", type=float, default=SHORT, help="the short run's stop time (s)")
    ap.add_argument("--long", type=float, default=LONG, help="the long run's stop time (s)")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "bench_standalone.json"))
    args = ap.parse_args(argv)
    SHORT, LONG = args.short, args.long
    from bench_run import build_host

    from mwip_fmi.fmu.build import DEFAULT_OUT, fmu_path, ssp_path
    from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp
    from mwip_fmi.fmu.standalone import standalone_dir

    info = machine()
    alone, pyfmu = standalone_ssp("plant_smc2", DEFAULT_OUT), ssp_path("plant_smc2")
    host = build_host(DEFAULT_OUT / "bench")
    bare = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    engines = {
        "C host (a row a second)": lambda tmp: per_step_host(host, standalone_dir(DEFAULT_OUT), tmp),
        "master standalone": lambda tmp: per_step_master(alone),
        "master standalone, a row a second": lambda tmp: per_step_master(alone, record_every=1000),
        "master pythonfmu": lambda tmp: per_step_master(pyfmu),
        "master standalone, Python loop": lambda tmp: per_step_master(alone, "Python"),
        "master pythonfmu, Python loop": lambda tmp: per_step_master(pyfmu, "Python"),
        "reference": lambda tmp: per_step_reference(),
        "batch (per run-step)": lambda tmp: per_run_step_batch(),
    }
    fmusim = {}
    if FMUSIM.exists():
        fmusim = {"fmusim standalone": lambda: fmusim_cpu(standalone_dir(DEFAULT_OUT) / "MwipPlant.fmu",
                                                          {"PATH": "/nonexistent"}),
                  "fmusim pythonfmu": lambda: fmusim_cpu(fmu_path("plant"), bare)}
    rounds: dict[str, list[float]] = {k: [] for k in [*engines, *fmusim]}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for k, f in engines.items():
                rounds[k].append(f(tmp))
            for k, f in fmusim.items():
                rounds[k].append(f())

    def ratio(a: str, b: str) -> list[float]:
        return [x / y for x, y in zip(rounds[a], rounds[b])]
    ratios = {"master standalone / C host": ratio("master standalone", "C host (a row a second)"),
              "master standalone, a row a second / C host": ratio("master standalone, a row a second",
                                                                  "C host (a row a second)"),
              "pythonfmu / standalone (master)": ratio("master pythonfmu", "master standalone"),
              "reference / standalone (master)": ratio("reference", "master standalone"),
              "standalone (master) / batch run-step": ratio("master standalone", "batch (per run-step)"),
              "Python loop / C loop (standalone)": ratio("master standalone, Python loop", "master standalone"),
              "Python loop / C loop (pythonfmu)": ratio("master pythonfmu, Python loop", "master pythonfmu")}
    if fmusim:
        ratios["fmusim pythonfmu / standalone (CPU)"] = ratio("fmusim pythonfmu", "fmusim standalone")
    res = {k: spread(v) for k, v in rounds.items() if k in engines}
    cpu = {k: spread(v) for k, v in rounds.items() if k in fmusim}
    rs = {k: spread(v) for k, v in ratios.items()}
    print(f"{args.repeat} rounds, slope {SHORT:g} s -> {LONG:g} s; median [min .. max]")
    for k, v in res.items():
        print(f"{k:<36} {v['median']:8.3f} [{v['min']:.3f} .. {v['max']:.3f}] us/step (marginal CPU)")
    for k, v in cpu.items():
        print(f"{k:<36} {v['median']:8.3f} [{v['min']:.3f} .. {v['max']:.3f}] s CPU ({LONG:g} s at 1 ms)")
    for k, v in rs.items():
        print(f"{k:<44} {v['median']:8.2f}x [{v['min']:.2f} .. {v['max']:.2f}]")
    ok = res["master standalone"]["median"] <= TARGET_US and (
        not cpu or rs["fmusim pythonfmu / standalone (CPU)"]["median"] >= TARGET_FMUSIM_RATIO)
    write_json(args.json, {"machine": info, "load_avg_end": list(os.getloadavg()), "repeat": args.repeat,
                           "horizon_s": [SHORT, LONG], "rounds": rounds, "us_per_step": res, "fmusim_cpu_s": cpu,
                           "ratios": rs,
                           "targets": {"master standalone us/step <=": TARGET_US,
                                       "fmusim pythonfmu / standalone >=": TARGET_FMUSIM_RATIO},
                           "targets_met": ok})
    print(f"wrote {args.json}; targets {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
