#!/usr/bin/env python3
"""Speed and memory of the co-simulation, against stated targets (not part of the tests).

    python benchmarks/bench_cosim.py [--repeat 3]

Targets (2-core machine): a 20 s closed loop at h = 1 ms (20 000 exchanges) through the
FMUs in <= 3 s wall time and <= 150 MB peak RSS growth; the in-process reference in
<= 1 s. Exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import resource
import sys
import time

TARGETS = {"fmu_cosim_20s": 3.0, "reference_20s": 1.0}
RSS_TARGET_MB = 150.0


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from mwip_fmi.build import build_fmus, build_ssps, ssp_path
    from mwip_fmi.controllers import SMC1
    from mwip_fmi.cosim import run
    from mwip_fmi.params import DisturbanceParams
    from mwip_fmi.reference import simulate

    build_fmus()
    build_ssps()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    quiet = {"plant.noise_on": "false", "plant.damping_random": "false", "plant.tau1_on": "false"}
    results = {
        "fmu_cosim_20s": _best(lambda: run(ssp_path("plant_smc1"), stop=20.0, set=quiet, progress=False),
                               args.repeat),
        "reference_20s": _best(lambda: simulate(SMC1(), dist=DisturbanceParams.OFF, t_stop=20.0), args.repeat),
    }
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
    sys.stdout.flush()
    from mwip_fmi.cli import hard_exit

    hard_exit(0 if ok else 1)
    return 0


if __name__ == "__main__":
    main()
