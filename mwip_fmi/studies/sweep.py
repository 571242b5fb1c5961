"""``mwip-fmi sweep``: robustness studies at scale (seeds x parameter grid).

A :class:`~mwip_fmi.studies.plan.Plan` numbers the runs; an executor (in process, a local
process pool, or Dask) runs them in chunks; a :class:`~mwip_fmi.studies.store.Store`
writes each finished chunk at once (Parquet, or CSV without pyarrow), so an interrupted study
keeps its runs and the same command resumes it.  Engines: ``reference`` (in process, one run
at a time), ``fmu`` (the FMUs through the co-simulation master), ``batch`` (many runs stepped
together, :mod:`mwip_fmi.studies.batch`; a few runs are then checked through the FMUs).
"""
from __future__ import annotations

import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..core.params import READINGS, ParameterError
from ..cosim import exits
from ..core.scenarios import Scenario
from . import executors
from .kernel import ENV, INSTALL, KERNELS, choice, numba_available, requested
from .plan import ENGINES, Axis, Plan, controllers, run_chunk
from ..cosim.files import OutputError
from .store import FORMATS, Store, read_table

VERIFY_TOL = 1e-9
"""Largest difference accepted between a batch run and its FMU rerun (both equal the reference)."""


@dataclass
class StudyResult:
    path: Path  # the table
    total: int  # runs in the plan
    done: int  # runs in the table
    ran: int  # runs done by this call
    interrupted: bool = False
    verification: dict[str, Any] = field(default_factory=dict)


def chunks(todo: Iterator[int], size: int) -> Iterator[list[int]]:
    """Consecutive groups of at most ``size`` indices (lazily)."""
    buf: list[int] = []
    for i in todo:
        buf.append(i)
        if len(buf) == size:
            yield buf
            buf = []
    if buf:
        yield buf


def default_chunk(plan: Plan, todo: int, workers: int) -> int:
    """Runs per task: for the batch engine one large chunk per worker (a step costs a fixed
    ~40 us (compiled) to ~250 us (numpy) of Python plus 0.1-0.4 us per run, so few large batches are best)."""
    if plan.engine == "batch":
        return max(1, min(1024, math.ceil(todo / workers)))
    return max(1, min(8, math.ceil(todo / (2 * workers))))


def run_study(plan: Plan, out: str | Path, *, jobs: int | None = None, scheduler: str | None = None,
              workers: int | None = None, cluster: dict[str, Any] | None = None, chunk: int | None = None,
              fmt: str | None = None, name: str = "sweep", fresh: bool = False, progress: bool | None = None,
              flush_every: float = 2.0, verify: int | None = None, log: Callable[[str], None] = print,
              executor: Any = None, kernel: str | None = None) -> StudyResult:
    """Run (or resume) ``plan`` into ``out``; Ctrl-C stops it with everything finished kept.

    ``executor`` (from :func:`mwip_fmi.studies.executors.make`) is reused and left open;
    otherwise one is made from ``jobs``/``scheduler``/``workers`` and closed at the end.
    ``kernel`` is the batch engine's stepper (:func:`batch_kernel`); it does not change the rows.
    """
    if chunk is not None and chunk < 1:
        raise ParameterError(f"--chunk {chunk}: must be >= 1")
    if verify is not None and verify < 0:
        raise ParameterError(f"--verify {verify}: must be >= 0 (0: no FMU rerun)")
    try:
        return _run_study(plan, out, jobs=jobs, scheduler=scheduler, workers=workers, cluster=cluster, chunk=chunk,
                          fmt=fmt, name=name, fresh=fresh, progress=progress, flush_every=flush_every,
                          verify=verify, log=log, executor=executor, kernel=kernel)
    except OSError as e:  # a read-only or full --out, a name too long, an unreachable scheduler
        if e.filename:
            raise OutputError(f"--out {out}: {e.strerror or e} ({e.filename}); the parts written so far are "
                              "kept") from None
        raise OutputError(f"{type(e).__name__}: {e}") from None


def _run_study(plan: Plan, out: str | Path, *, jobs, scheduler, workers, cluster, chunk, fmt, name, fresh, progress,
               flush_every, verify, log, executor, kernel) -> StudyResult:
    task = {**plan.spec(), "kernel": batch_kernel(kernel, log) if plan.engine == "batch" else None}
    store = Store(out, plan.spec(), fmt, name=name, fresh=fresh, runs=len(plan))
    if task["kernel"]:
        store.note(kernel=task["kernel"], kernel_here=choice(task["kernel"]))
    done = store.done()
    total = len(plan)
    todo_n = total - len(done)
    if done:
        log(f"resuming {out}: {len(done)} of {total} runs already done, {todo_n} to go")
    ex = executor or executors.make(jobs, scheduler, workers, **(cluster or {}))
    size = chunk or default_chunk(plan, todo_n, ex.workers)
    todo = (i for i in range(total) if i not in done)
    ran, interrupted, buf, last = 0, False, [], time.monotonic()
    bar = _bar(todo_n, progress, f"{name} {plan.controller}")
    results = ex.map(task, chunks(todo, size))
    # SIGTERM (a batch system ending the job, `kill`) stops like Ctrl-C: finished rows are written
    old_term = _term_as_interrupt()
    try:
        for rows in results:
            buf.extend(rows)
            ran += len(rows)
            bar.update(len(rows))
            if time.monotonic() - last >= flush_every:
                store.write(buf)
                buf, last = [], time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not lose the finished rows
        if old_term is not None:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            results.close()
            if executor is None or interrupted:
                ex.close(cancel=interrupted)
            store.write(buf)
            bar.close()
            path = store.table()
        finally:
            signal.signal(signal.SIGINT, old)
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term[0] if old_term[0] is not None else signal.SIG_DFL)
    res = StudyResult(path, total, len(done) + ran, ran, interrupted)
    n_verify = (5 if plan.engine == "batch" else 0) if verify is None else verify
    if not interrupted and n_verify > 0:
        res.verification = verify_sample(plan, path, n_verify)
        store.note(verification=res.verification)
    return res


def _term_as_interrupt() -> Any:
    """Make SIGTERM raise KeyboardInterrupt in the main thread; (the old handler,), or None elsewhere."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return (signal.signal(signal.SIGTERM, handler),)


_numpy_noted = False


def batch_kernel(kernel: str | None, log: Callable[[str], None] = print) -> str:
    """The batch engine's stepper asked for (auto, numba or numpy), checked before any run.

    Without numba here, "auto" says once how to get the compiled step and "numba" is an error.
    Workers resolve "auto" themselves (one without numba steps with numpy: the same rows)."""
    try:
        asked = requested(kernel)
        which = choice(asked)
    except ValueError as e:
        raise ParameterError(str(e)) from None
    if which == "numba" and not numba_available():
        raise ParameterError(f"--kernel numba: numba is not installed ({INSTALL})")
    global _numpy_noted
    if which == "numpy" and asked == "auto" and not _numpy_noted:
        _numpy_noted = True  # once per process, not once per map of `reproduce`
        log(f"note: numba is not installed, so the batch engine steps the runs with numpy (the same rows, "
            f"slower: see the README's benchmarks); for the compiled step: {INSTALL}")
    return asked


def _bar(total: int, progress: bool | None, desc: str = ""):
    from .progress import Progress

    return Progress(total, "run", desc, enabled=progress)


def verify_sample(plan: Plan, table: Path, k: int) -> dict[str, Any]:
    """Rerun ``k`` runs chosen at random (seeded by the study seed) through the FMUs; largest difference."""
    import numpy as np

    from .outcome import FIELDS

    rows = {int(r["index"]): r for r in read_table(table) if r["status"] != "error"}
    if not rows:
        return {"runs": [], "max_difference": math.nan, "status_mismatches": 0, "ok": True}
    rng = np.random.default_rng(plan.study_seed)
    picked = sorted(int(i) for i in rng.choice(sorted(rows), size=min(k, len(rows)), replace=False))
    spec = {**plan.spec(), "engine": "fmu"}
    worst, mismatched, errors = 0.0, 0, []
    for fmu in run_chunk(spec, picked):
        row = rows[fmu["index"]]
        mismatched += row["status"] != fmu["status"]
        if fmu["status"] == "error":
            errors.append(f"run {fmu['index']}: {fmu['message']}")
        for f in FIELDS:
            a, b = row[f], fmu[f]
            if isinstance(a, float) and not (math.isnan(a) and math.isnan(b)):
                worst = max(worst, abs(a - b))
    return {"runs": picked, "max_difference": worst, "status_mismatches": mismatched, "errors": errors,
            "ok": mismatched == 0 and worst <= VERIFY_TOL}


def sweep(controller: str, seeds: range | Sequence[int], params: dict[str, list[float]], out: str | Path,
          disturbances: str = "paper", engine: str = "reference", jobs: int | None = None,
          t_stop: float = 20.0, **options: Any) -> Path:
    """Python API of ``mwip-fmi sweep``: returns the table's path (see :func:`run_study`)."""
    seeds = seeds if isinstance(seeds, range) else _as_range(list(seeds))
    axes = tuple(Axis(n, tuple(v)) for n, v in params.items())
    plan = Plan(controller, axes, seeds, disturbances=disturbances, engine=engine, t_stop=t_stop)
    options.setdefault("progress", False)
    options.setdefault("log", lambda s: None)
    return run_study(plan, out, jobs=jobs, **options).path


def _as_range(seeds: list[int]) -> range:
    r = range(seeds[0], seeds[-1] + 1) if seeds else range(0)
    if list(r) != seeds:
        raise ParameterError(f"seeds {seeds}: must be consecutive (A:B)")
    return r


def run_points(scenarios: list[Scenario], engine: str = "reference", jobs: int | None = None
               ) -> Iterator[tuple[int, dict[str, Any] | Exception]]:
    """Run arbitrary scenarios in worker processes; yields (index, outcome) as they finish."""
    import os
    from concurrent.futures import as_completed

    jobs = jobs or max(1, os.cpu_count() or 1)
    from .executors import pool_of

    with pool_of(jobs) as pool:
        futures = {pool.submit(_point, sc, engine): i for i, sc in enumerate(scenarios)}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except Exception as e:  # noqa: BLE001 - one failed run must not lose the others
                yield futures[fut], e


def _point(sc: Scenario, engine: str) -> dict[str, Any]:
    from .engine import run_scenario
    from .outcome import of_result

    return of_result(run_scenario(sc, engine))


def summarize(path: str | Path) -> str:
    """Share of runs that stayed up, per parameter combination (values as the user gave them)."""
    by: dict[str, list[dict[str, Any]]] = {}
    for r in read_table(path):
        by.setdefault(r["params"] or "(defaults)", []).append(r)
    width = max([32] + [len(k) + 2 for k in by])
    lines = [f"{'parameters':<{width}} runs  up    failed  mean |error| of those up (rad/s)"]
    for key, rs in sorted(by.items()):
        up = [r for r in rs if r["status"] == "completed"]
        err = sum(abs(float(r["steady_error"])) for r in up) / len(up) if up else math.nan
        bad = sum(r["status"] == "error" for r in rs)
        lines.append(f"{key:<{width}} {len(rs):<5} {100 * len(up) / len(rs):4.0f} %  {bad:<7} {err:.3f}")
    errors = sorted({r["message"] for rs in by.values() for r in rs if r["status"] == "error"})
    lines += [f"error: {m}" for m in errors[:5]] + ([f"... and {len(errors) - 5} more errors"] if len(errors) > 5 else [])
    return "\n".join(lines)


def _values(text: str, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ParameterError(f"{what}: {text!r} is not a comma-separated list of numbers") from None
    if not values:
        raise ParameterError(f"{what}: no values given")
    for v in values:
        if not math.isfinite(v):
            raise ParameterError(f"{what}: {v!r} is not finite")
    return values


def parse_seeds(text: str) -> range:
    lo, sep, hi = text.partition(":")
    try:
        seeds = range(int(lo), int(hi)) if sep else range(int(lo), int(lo) + 1)
    except ValueError:
        raise ParameterError(f"--seeds {text!r}: expected A:B or one integer") from None
    if len(seeds) == 0:
        raise ParameterError(f"--seeds {text}: the range is empty (A:B means A, A+1, ..., B-1)")
    return seeds


def parse_axes(vary: list[str] | None, alpha_deg: str | None) -> tuple[Axis, ...]:
    axes: list[Axis] = []
    for item in vary or []:
        name, eq, values = item.partition("=")
        if not eq:
            raise ParameterError(f"--vary {item!r}: expected NAME=V1,V2,...")
        if name == "seed":
            raise ParameterError("--vary seed: give the seeds with --seeds A:B")
        axes.append(Axis(name, _values(values, f"--vary {item}")))
    if alpha_deg:
        axes.append(Axis("alpha", _values(alpha_deg, "--alpha-deg"), degrees=True))
    names = [a.name for a in axes]
    for n in names:
        if names.count(n) > 1:
            both = " (--alpha-deg sets alpha too)" if n == "alpha" and alpha_deg else ""
            raise ParameterError(f"--vary {n}: given more than once{both}; list all its values in one option")
    return tuple(axes)


def report(res: StudyResult, log: Callable[[str], None] = print) -> int:
    """Print the summary and the outcome; the exit code (130 interrupted, 1 failed verification)."""
    log(summarize(res.path))
    v = res.verification
    if v:
        log(f"\nverified {len(v['runs'])} runs through the FMUs: largest difference {v['max_difference']:.3g}, "
            f"status mismatches {v['status_mismatches']}" + ("" if v["ok"] else f"  FAILED (> {VERIFY_TOL:g})"))
        for e in v.get("errors", []):
            log(f"  FMU rerun failed: {e}")
    log(f"\nruns: {res.path} ({res.done} of {res.total})")
    if res.interrupted:
        print(f"interrupted: {res.done} of {res.total} runs kept in {res.path.parent}; "
              "run the same command again to resume", file=sys.stderr)
        return exits.INTERRUPTED
    return exits.OK if not v or v["ok"] else exits.BAD_INPUT


def add_executor_options(p) -> None:
    p.add_argument("--engine", choices=ENGINES, default="reference",
                   help="reference (in process), fmu (the FMUs) or batch (many runs together, fastest)")
    p.add_argument("--jobs", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--workers", type=int,
                   help="start a Dask LocalCluster with N workers (needs the dask extra; default: no Dask)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on an existing Dask cluster (default: none)")
    p.add_argument("--chunk", type=int, help="runs per task (default: up to 1024 for batch, 8 otherwise)")
    p.add_argument("--format", choices=FORMATS, help="table format (default: parquet if pyarrow is installed, else csv)")
    p.add_argument("--fresh", action="store_true", help="discard the runs already in --out instead of resuming")
    p.add_argument("--verify", type=int, metavar="K",
                   help="rerun K random runs through the FMUs and compare (default: 5 for batch, 0 otherwise)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--kernel", choices=KERNELS,
                   help="batch engine's stepper: numba (compiled from the core, fastest), numpy, or auto "
                        f"(default: ${ENV}, else numba when installed); the rows are the same")


def executor_options(args) -> dict[str, Any]:
    return dict(jobs=args.jobs, scheduler=args.scheduler, workers=args.workers, chunk=args.chunk, fmt=args.format,
                fresh=args.fresh, verify=args.verify, progress=False if args.no_progress else None,
                kernel=args.kernel)


def _cli(args) -> int:
    plan = Plan(args.controller, parse_axes(args.vary, args.alpha_deg), parse_seeds(args.seeds),
                disturbances=args.disturbances, engine=args.engine, t_stop=args.stop)
    return report(run_study(plan, args.out, **executor_options(args)))


def register_cli(sub) -> None:
    p = sub.add_parser("sweep", help="robustness study: seeds x parameter grid, in parallel")
    p.add_argument("--controller", choices=controllers(), default="smc2", help="the controller of every run")
    p.add_argument("--seeds", default="0:20", help="A:B for range(A, B), or one seed (default 0:20)")
    p.add_argument("--vary", action="append", metavar="NAME=V1,V2,...",
                   help="a plant or disturbance parameter grid, e.g. m_b=137.6,200,310.6")
    p.add_argument("--alpha-deg", help="slopes in degrees, e.g. 0,5,-5 (default: flat ground only)")
    p.add_argument("--disturbances", choices=tuple(READINGS), default="paper",
                   help="Table III's disturbances: paper = as printed, bias = the noise drawn once per run, off = none")
    p.add_argument("--stop", type=float, default=20.0, help="horizon of every run (s)")
    p.add_argument("--out", default="out/sweep",
                   help="folder of the study's table and plan; a second run of the same study resumes it")
    add_executor_options(p)
    p.set_defaults(func=_cli)
