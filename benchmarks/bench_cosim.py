#!/usr/bin/env python3
"""Speed and memory of the co-simulation, against stated targets (not part of the tests).

    python benchmarks/bench_cosim.py [--repeat 3] [--json benchmarks/results/bench_cosim.json]

Targets (2-core machine): a 20 s closed loop at h = 1 ms (20 000 exchanges) through the
FMUs in <= 3 s wall time and <= 150 MB peak RSS growth; the in-process reference in
<= 1 s. Exits 1 if a target is missed. ``--json`` also appends a record (every repeat's time, the best
and the median, the targets, the machine with its load: benchmarks/machine.py) to a JSON file
that keeps the last 10; the docs quote the range over them (docs/include.py).
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

TARGETS = {"fmu_cosim_20s": 3.0, "reference_20s": 1.0}
KEEP = 10
"""records kept in the --json file: the docs quote the range over them"""
RSS_TARGET_MB = 150.0


def _times(fn, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", metavar="PATH", help="also write the results, with the machine and its load, as JSON")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, not {args.repeat}")
    where = machine()
    from mwip_fmi.build import build_fmus, build_ssps, ssp_path
    from mwip_fmi.controllers import SMC1
    from mwip_fmi.cosim import run
    from mwip_fmi.params import DisturbanceParams
    from mwip_fmi.reference import simulate

    build_fmus()
    build_ssps()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    quiet = {"plant.noise_on": "false", "plant.damping_random": "false", "plant.tau1_on": "false"}
    runs = {
        "fmu_cosim_20s": _times(lambda: run(ssp_path("plant_smc1"), stop=20.0, set=quiet, progress=False),
                                args.repeat),
        "reference_20s": _times(lambda: simulate(SMC1(), dist=DisturbanceParams.OFF, t_stop=20.0), args.repeat),
    }
    results = {name: min(times) for name, times in runs.items()}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - rss0
    ok = True
    for name, seconds in results.items():
        hit = seconds <= TARGETS[name]
        ok &= hit
        print(f"{name:<16} {seconds:7.3f} s   target <= {TARGETS[name]:.1f} s   {'ok' if hit else 'MISSED'}")
        if name == "fmu_cosim_20s":
            print(f"{'':<16} {20000 / seconds:7.0f} communication steps per second")
    print(f"{'peak RSS growth':<16} {rss:7.1f} MB  target <= {RSS_TARGET_MB:.0f} MB   "
          f"{'ok' if rss <= RSS_TARGET_MB else 'MISSED'}")
    ok &= rss <= RSS_TARGET_MB
    if args.json:
        record = {
            "machine": where, "repeat": args.repeat, "ok": bool(ok),
            "rss_growth_mb": rss, "rss_target_mb": RSS_TARGET_MB,
            "results": {name: {"runs_s": times, "best_s": min(times), "median_s": statistics.median(times),
                               "target_s": TARGETS[name], "ok": min(times) <= TARGETS[name]}
                        for name, times in runs.items()}}
        path = Path(args.json)
        records = json.loads(path.read_text()).get("records", []) if path.exists() else []
        write_json(path, {"records": (records + [record])[-KEEP:]})
        print(f"wrote {args.json} ({min(len(records) + 1, KEEP)} records)")
    sys.stdout.flush()
    from mwip_fmi.cli import hard_exit

    hard_exit(0 if ok else 1)
    return 0


if __name__ == "__main__":
    main()
