"""``mwip-fmi sweep``: robustness studies at scale (seeds x parameter grid, in parallel).

Each grid point is one :class:`~mwip_fmi.scenarios.Scenario`; runs go to worker
processes and every finished run is appended to the CSV at once, so an interrupted
sweep keeps what it has.  The ``fmu`` engine runs the FMUs (each worker loads its own);
``reference`` runs the same core in process (equal to 1e-9, about 5x faster).
"""
from __future__ import annotations

import csv
import itertools
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Iterator

from .controllers import REGISTRY
from .params import SPECS, DisturbanceParams, ParameterError, PlantParams
from .scenarios import Scenario

FIELDS = ["controller", "disturbances", "seed", "params", "status", "stop_time", "final_dth_w",
          "steady_error", "peak_th_b", "settled"]


def grid(controller: str, seeds: list[int], params: dict[str, list[float]], disturbances: str = "paper",
         t_stop: float = 20.0) -> Iterator[tuple[int, dict[str, float], Scenario]]:
    """Every (seed, parameter combination) as a scenario; names are checked against the specs."""
    for name, values in params.items():
        if name not in PlantParams.names() and name not in DisturbanceParams.names():
            raise ParameterError(f"--vary {name}: not a plant or disturbance parameter "
                                 f"(known: {', '.join(PlantParams.names() + DisturbanceParams.names())})")
        for v in values:
            SPECS[name].check(v)
    names = list(params)
    for seed in seeds:
        for combo in itertools.product(*(params[n] for n in names)):
            values = dict(zip(names, combo))
            plant = {k: v for k, v in values.items() if k in PlantParams.names()}
            dist = {k: v for k, v in values.items() if k in DisturbanceParams.names()}
            yield seed, values, Scenario(f"sweep_{seed}", "sweep", "sweep", controller, {}, plant, disturbances,
                                         t_stop=t_stop, dist_overrides={"seed": seed, **dist})


def _one(args: tuple[Scenario, str]) -> dict[str, Any]:
    from .engine import run_scenario
    from .monitor import metrics

    sc, engine = args
    m = metrics(run_scenario(sc, engine))
    return {"status": m.status, "stop_time": m.stop_time, "final_dth_w": m.final_dth_w,
            "steady_error": m.steady_error, "peak_th_b": m.peak_th_b, "settled": m.settled}


def run_points(scenarios: list[Scenario], engine: str = "reference", jobs: int | None = None
               ) -> Iterator[tuple[int, dict[str, Any] | Exception]]:
    """Run scenarios in worker processes; yields (index, outcome or the exception) as they finish."""
    jobs = jobs or max(1, (os.cpu_count() or 1))
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_one, (sc, engine)): i for i, sc in enumerate(scenarios)}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except Exception as e:  # noqa: BLE001 - one failed run must not lose the others
                yield futures[fut], e


def sweep(controller: str, seeds: list[int], params: dict[str, list[float]], out: str | Path,
          disturbances: str = "paper", engine: str = "reference", jobs: int | None = None,
          t_stop: float = 20.0) -> Path:
    """Run the sweep and write ``out/sweep.csv`` (one row per run, in completion order)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    points = list(grid(controller, seeds, params, disturbances, t_stop))
    path = out / "sweep.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        for i, outcome in run_points([sc for _, _, sc in points], engine, jobs):
            seed, values, _ = points[i]
            row = {"controller": controller, "disturbances": disturbances, "seed": seed,
                   "params": ";".join(f"{k}={v:g}" for k, v in values.items())}
            row.update(outcome if isinstance(outcome, dict) else {"status": f"error: {outcome}",
                                                                  "stop_time": math.nan})
            w.writerow(row)
            f.flush()
    return path


def summarize(path: str | Path) -> str:
    """Share of runs that stayed up, per parameter combination."""
    rows = list(csv.DictReader(Path(path).open()))
    by: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by.setdefault(r["params"] or "(defaults)", []).append(r)
    lines = [f"{'parameters':<32} runs  up    mean |error| of those up (rad/s)"]
    for key, rs in sorted(by.items()):
        up = [r for r in rs if r["status"] == "completed"]
        err = sum(abs(float(r["steady_error"])) for r in up) / len(up) if up else math.nan
        lines.append(f"{key:<32} {len(rs):<5} {100 * len(up) / len(rs):4.0f} %  {err:.3f}")
    return "\n".join(lines)


def _values(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParameterError(f"{what}: {text!r} is not a comma-separated list of numbers") from None
    if not values:
        raise ParameterError(f"{what}: no values given")
    return values


def _cli(args) -> int:
    lo, _, hi = args.seeds.partition(":")
    try:
        seeds = list(range(int(lo), int(hi))) if hi else [int(lo)]
    except ValueError:
        raise ParameterError(f"--seeds {args.seeds!r}: expected A:B or one integer") from None
    params: dict[str, list[float]] = {}
    for item in args.vary or []:
        name, _, values = item.partition("=")
        params[name] = _values(values, f"--vary {item}")
    if args.alpha_deg:
        params["alpha"] = [math.radians(v) for v in _values(args.alpha_deg, "--alpha-deg")]
    path = sweep(args.controller, seeds, params, args.out, args.disturbances, args.engine, args.jobs, args.stop)
    print(summarize(path))
    print(f"\nruns: {path}")
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("sweep", help="robustness study: seeds x parameter grid, in parallel")
    p.add_argument("--controller", choices=REGISTRY.kinds(), default="smc2")
    p.add_argument("--seeds", default="0:20", help="A:B for range(A, B), or one seed (default 0:20)")
    p.add_argument("--vary", action="append", metavar="NAME=V1,V2,...",
                   help="a plant or disturbance parameter grid, e.g. m_b=137.6,200,310.6")
    p.add_argument("--alpha-deg", help="slopes in degrees, e.g. 0,5,-5")
    p.add_argument("--disturbances", choices=("paper", "bias", "off"), default="paper")
    p.add_argument("--engine", choices=("reference", "fmu"), default="reference")
    p.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    p.add_argument("--stop", type=float, default=20.0, help="horizon (s)")
    p.add_argument("--out", default="out/sweep")
    p.set_defaults(func=_cli)
