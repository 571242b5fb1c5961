#!/usr/bin/env python3
"""Standalone C FMUs against the pythonfmu ones, side by side in one run (not part of the tests).

    python benchmarks/bench_standalone.py [--repeat 3] [--json benchmarks/results/bench_standalone.json]

Needs ``python build_fmu.py`` first.  Plant + SMC2, h = 1 ms, Table III switched off:

* ``master standalone`` / ``master pythonfmu``: ``mwip_fmi.cosim.run`` of
  ``plant_smc2_standalone.ssp`` / ``plant_smc2.ssp`` with the master's loop in C (how it runs
  after ``pip install`` with a C compiler), and the same with its loop in Python
  (``MWIP_FMI_LOOP=python``: no compiler at install);
* ``reference``: the in-process reference simulator;
* ``batch``: the batch engine (``mwip_fmi.studies.batch``, its compiled step when numba is
  installed) on 1024 runs of 2 s stepped together, CPU per run-step;
* ``fmusim standalone`` / ``fmusim pythonfmu``: the Reference-FMUs' fmusim on the plant alone,
  20 s at 1 ms with a row every step (at rest upright: th_b0 = 0, noise and tau1 off, so that it
  does not fall), CPU time of the child process (user + system).

Per-step cost is CPU time, the minimum over ``--repeat`` rounds, as the slope between the 5 s
and the 20 s run (loading does not count).  Targets (issue 22): standalone through the master
<= 5 us/step; fmusim on the standalone plant >= 5x less CPU than on the pythonfmu plant.  Exits
1 if a target is missed.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
H, SHORT, LONG = 1e-3, 5.0, 20.0
QUIET = {"plant.noise_on": "false", "plant.damping_random": "false", "plant.tau1_on": "false"}
FMUSIM = Path.home() / ".cache" / "fmi-hosts" / "bin" / "fmusim"
TARGET_US, TARGET_FMUSIM_RATIO = 5.0, 5.0


def _cpu(f) -> float:
    t = time.process_time()
    f()
    return time.process_time() - t


def per_step_master(ssp: Path, repeat: int, loop: str = "C") -> float:
    from mwip_fmi.cosim import cloop, run

    def go(stop: float) -> float:
        res = []
        cpu = _cpu(lambda: res.append(run(ssp, stop=stop, set=QUIET, progress=False)))
        assert res[0].ok and res[0].settings["loop"].split()[0] == loop, res[0].settings["loop"]
        return cpu
    old = os.environ.pop(cloop.ENV, None)
    if loop == "Python":
        os.environ[cloop.ENV] = "python"
    try:
        go(SHORT)  # warm: FMUs extracted, code loaded
        slopes = [(go(LONG) - go(SHORT)) / ((LONG - SHORT) / H) for _ in range(repeat)]
    finally:
        os.environ.pop(cloop.ENV, None)
        if old is not None:
            os.environ[cloop.ENV] = old
    return min(slopes) * 1e6


def per_run_step_batch(repeat: int, runs: int = 1024, t_stop: float = 2.0) -> float:
    """The batch engine's CPU per run-step, ``runs`` SMC2 runs stepped together (compiled first)."""
    from mwip_fmi.core.controllers import make_controller
    from mwip_fmi.core.params import ACTUAL, DisturbanceParams
    from mwip_fmi.studies.batch import simulate_batch

    def go(n: int) -> float:
        return _cpu(lambda: simulate_batch(make_controller("smc2"), [ACTUAL] * n, [DisturbanceParams.OFF] * n,
                                           t_stop=t_stop))
    go(1)  # compile (or load) the step
    return min(go(runs) for _ in range(repeat)) / (runs * t_stop / H) * 1e6


def per_step_reference(repeat: int) -> float:
    from mwip_fmi.core.params import DisturbanceParams
    from mwip_fmi.studies.reference import simulate

    def go(stop: float) -> float:
        return _cpu(lambda: simulate("smc2", dist=DisturbanceParams.OFF, t_stop=stop))
    go(SHORT)
    return min((go(LONG) - go(SHORT)) / ((LONG - SHORT) / H) for _ in range(repeat)) * 1e6


def fmusim_cpu(fmu: Path, env: dict[str, str], repeat: int) -> float:
    """CPU seconds of fmusim on the plant alone, 20 s at 1 ms, a row every step (minimum of ``repeat``)."""
    best = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", str(LONG), "--output-interval",
                            str(H), "--start-value", "th_b0", "0", "--start-value", "noise_on", "0",
                            "--start-value", "tau1_on", "0", "--output-file", str(Path(tmp) / "out.csv"), str(fmu)],
                           check=True, capture_output=True, env=env, cwd=tmp, timeout=600)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            rows = len((Path(tmp) / "out.csv").read_text().splitlines())
            assert rows == int(LONG / H) + 2, rows  # header + every step: it did not fall
            best = min(best, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "bench_standalone.json"))
    args = ap.parse_args(argv)
    from mwip_fmi.fmu.build import DEFAULT_OUT, fmu_path, ssp_path
    from mwip_fmi.fmu.standalone import ssp_path as standalone_ssp
    from mwip_fmi.fmu.standalone import standalone_dir

    info = machine()
    alone, pyfmu = standalone_ssp("plant_smc2", DEFAULT_OUT), ssp_path("plant_smc2")
    res = {"master standalone": per_step_master(alone, args.repeat),
           "master pythonfmu": per_step_master(pyfmu, args.repeat),
           "master standalone, Python loop": per_step_master(alone, args.repeat, "Python"),
           "master pythonfmu, Python loop": per_step_master(pyfmu, args.repeat, "Python"),
           "reference": per_step_reference(args.repeat),
           "batch (per run-step)": per_run_step_batch(args.repeat)}
    ratios = {"pythonfmu / standalone (master)": res["master pythonfmu"] / res["master standalone"],
              "reference / standalone (master)": res["reference"] / res["master standalone"],
              "standalone (master) / batch run-step": res["master standalone"] / res["batch (per run-step)"],
              "Python loop / C loop (standalone)": res["master standalone, Python loop"] / res["master standalone"],
              "Python loop / C loop (pythonfmu)": res["master pythonfmu, Python loop"] / res["master pythonfmu"]}
    cpu = {}
    if FMUSIM.exists():
        bare = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        cpu = {"fmusim standalone": fmusim_cpu(standalone_dir(DEFAULT_OUT) / "MwipPlant.fmu",
                                               {"PATH": "/nonexistent"}, args.repeat),
               "fmusim pythonfmu": fmusim_cpu(fmu_path("plant"), bare, args.repeat)}
        ratios["fmusim pythonfmu / standalone (CPU)"] = cpu["fmusim pythonfmu"] / cpu["fmusim standalone"]
    for k, v in res.items():
        print(f"{k:<32} {v:8.2f} us/step (marginal CPU)")
    for k, v in cpu.items():
        print(f"{k:<32} {v:8.3f} s CPU (20 s at 1 ms, a row every step)")
    for k, v in ratios.items():
        print(f"{k:<40} {v:8.1f}x")
    ok = res["master standalone"] <= TARGET_US and (not cpu or ratios["fmusim pythonfmu / standalone (CPU)"]
                                                     >= TARGET_FMUSIM_RATIO)
    write_json(args.json, {"machine": info, "us_per_step": res, "fmusim_cpu_s": cpu, "ratios": ratios,
                           "targets": {"master standalone us/step <=": TARGET_US,
                                       "fmusim pythonfmu / standalone >=": TARGET_FMUSIM_RATIO},
                           "targets_met": ok})
    print(f"wrote {args.json}; targets {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
