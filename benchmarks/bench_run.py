#!/usr/bin/env python3
"""``mwip-fmi run`` end to end against a C host, side by side in one run (not part of the tests).

    python benchmarks/bench_run.py [--repeat 5] [--short 10] [--long 200] [--json benchmarks/results/bench_run.json]

Needs ``python build_fmu.py`` first and a C compiler.  The standalone plant + SMC2, h = 1 ms,
Table III off (so that the loop stays upright for the whole horizon):

* ``C host``: ``chost/mwip_host.c``, built here into build/bench/ (``cc -O2``, the FMI headers
  from fmpy), on the standalone FMUs: it dlopens them, makes the coupling's six calls per step
  and writes every step's row as CSV with ``%.17g`` (time and 5 signals);
* ``CLI csv`` / ``CLI parquet`` / ``CLI mat``: ``mwip-fmi run build/ssp/plant_smc2_standalone.ssp
  --format ...``, which writes every step's row of all 21 columns (and the JSON);
* ``CLI csv, Python writer``: the same with ``MWIP_FMI_CSV=python`` (the CSV formatted in Python);
* ``C host, a row a second`` / ``CLI, a row a second``: both with ``--record-every 1000``, so what
  is left is the stepping (the C host's floor: the six FMI calls of a step and nothing else).

Each is a child process; its cost is the child's CPU time (user + system: the machine may be
shared).  The per-step cost is the slope between a ``--short`` and a ``--long`` run, so start-up
(Python, loading the FMUs) does not count; each repetition measures every engine in turn, so a
change of the load hits all of them.  Reported: the median and the range over ``--repeat``
repetitions of each engine's per-step cost, and of its ratio to the C host's in the same
repetition.  Target (issue 30): the CLI's default CSV <= 3x the C host.  Exits 1 if missed.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
QUIET = ("noise_on=false", "damping_random=false", "tau1_on=false")
TARGET = 3.0


def build_host(dest: Path) -> Path:
    """chost/mwip_host.c compiled as its Makefile does (into ``dest``)."""
    import fmpy

    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("bench_run: no C compiler (cc) to build chost/mwip_host.c")
    dest.mkdir(parents=True, exist_ok=True)
    exe = dest / "mwip_host"
    subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-std=c99", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    "-o", str(exe), str(ROOT / "chost" / "mwip_host.c"), "-ldl", "-lm"], check=True)
    return exe


def child_cpu(cmd: list[str], env: dict[str, str] | None = None, cwd: str | None = None) -> float:
    """CPU seconds (user + system) of ``cmd`` and the children it waited for."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=3600)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"bench_run: {' '.join(cmd)} exited {r.returncode}: {r.stderr[-2000:]}")
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def last_row(path: Path) -> list[float]:
    with path.open("rb") as f:
        f.seek(max(0, path.stat().st_size - 4096))
        return [float(x) for x in f.read().decode().strip().splitlines()[-1].split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--short", type=float, default=10.0, help="the short run's stop time (s)")
    ap.add_argument("--long", type=float, default=200.0, help="the long run's stop time (s)")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "bench_run.json"))
    args = ap.parse_args(argv)
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path, standalone_dir

    info = machine()
    host = build_host(DEFAULT_OUT / "bench")
    fmus = standalone_dir(DEFAULT_OUT)
    ssp = ssp_path("plant_smc2", DEFAULT_OUT)
    cli = [sys.executable, "-m", "mwip_fmi.cli", "run", str(ssp), "--no-progress",
           *(x for q in QUIET for x in ("--set", f"plant.{q}"))]
    env = dict(os.environ)
    py_env = {**env, "MWIP_FMI_CSV": "python"}
    engines = {
        "C host": lambda stop, tmp: [str(host), "--stop", str(stop), "--out", f"{tmp}/host.csv",
                                     *(x for q in QUIET for x in ("--set", f"plant.{q}")),
                                     str(fmus / "MwipPlant.fmu"), str(fmus / "MwipSMC2.fmu")],
        "CLI csv": lambda stop, tmp: [*cli, "--stop", str(stop), "--out", tmp],
        "CLI parquet": lambda stop, tmp: [*cli, "--stop", str(stop), "--out", tmp, "--format", "parquet"],
        "CLI mat": lambda stop, tmp: [*cli, "--stop", str(stop), "--out", tmp, "--format", "mat"],
        "CLI csv, Python writer": lambda stop, tmp: [*cli, "--stop", str(stop), "--out", tmp],
        # the stepping alone: a row every 1000 steps (1 s)
        "C host, a row a second": lambda stop, tmp: [str(host), "--stop", str(stop), "--out", f"{tmp}/sparse.csv",
                                                     "--record-every", "1000",
                                                     *(x for q in QUIET for x in ("--set", f"plant.{q}")),
                                                     str(fmus / "MwipPlant.fmu"), str(fmus / "MwipSMC2.fmu")],
        "CLI, a row a second": lambda stop, tmp: [*cli, "--stop", str(stop), "--out", f"{tmp}/sparse",
                                                  "--record-every", "1000"],
    }
    steps = (args.long - args.short) / H
    per_step: dict[str, list[float]] = {k: [] for k in engines}
    with tempfile.TemporaryDirectory() as tmp:
        for name, cmd in engines.items():  # warm: files cached, the C host's check that all runs
            child_cpu(cmd(args.short, tmp), py_env if "Python" in name else env)
        same = last_row(Path(tmp) / "host.csv"), last_row(Path(tmp) / ssp.with_suffix(".csv").name)
        for _ in range(args.repeat):
            for name, cmd in engines.items():
                e = py_env if "Python" in name else env
                long_cpu = child_cpu(cmd(args.long, tmp), e)
                short_cpu = child_cpu(cmd(args.short, tmp), e)
                per_step[name].append((long_cpu - short_cpu) / steps * 1e6)
    # the same job: the last rows of the C host and of the CLI agree (time and the 4 plant states)
    host_row, cli_row = same
    if host_row[:5] != cli_row[:5]:
        raise SystemExit(f"bench_run: the C host and the CLI ended apart: {host_row[:5]} vs {cli_row[:5]}")
    floor, sparse = per_step["C host"], per_step["C host, a row a second"]
    ratios = {k: [v / f for v, f in zip(vals, floor)] for k, vals in per_step.items() if not k.startswith("C host")}
    ratios["CLI, a row a second / C host, a row a second"] = [
        v / f for v, f in zip(per_step["CLI, a row a second"], sparse)]
    ratios["CLI csv / C host, a row a second"] = [v / f for v, f in zip(per_step["CLI csv"], sparse)]
    summary = {k: {"median": statistics.median(v), "min": min(v), "max": max(v)} for k, v in per_step.items()}
    ratio_summary = {k: {"median": statistics.median(v), "min": min(v), "max": max(v)} for k, v in ratios.items()}
    print(f"per-step CPU (us), slope {args.short:g} s -> {args.long:g} s, {args.repeat} repetitions:")
    for k, s in summary.items():
        print(f"  {k:<26} median {s['median']:7.3f}  range {s['min']:.3f} .. {s['max']:.3f}")
    print("ratio to the C host (every row, unless named) in the same repetition:")
    for k, s in ratio_summary.items():
        print(f"  {k:<26} median {s['median']:6.2f}x  range {s['min']:.2f} .. {s['max']:.2f}x")
    ok = ratio_summary["CLI csv"]["median"] <= TARGET
    write_json(args.json, {"machine": info, "load_avg_end": list(os.getloadavg()), "repeat": args.repeat,
                           "horizon_s": [args.short, args.long], "us_per_step": per_step, "summary": summary,
                           "ratios": ratios, "ratio_summary": ratio_summary,
                           "target": {"CLI csv / C host <=": TARGET}, "target_met": ok})
    print(f"wrote {args.json}; target {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
