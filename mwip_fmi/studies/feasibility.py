"""Is there any reading of the paper under which all seven claims of Section V hold? (issue 35)

The quantities the paper leaves open (or prints ambiguously) form a box, :data:`SPACE`, each
dimension with its bounds and where they come from.  A point of the box is a
:class:`~mwip_fmi.core.readings.Reading`, so it runs exactly as the named readings of the
readings study do (:func:`mwip_fmi.studies.study.case_runs`), and the seven claims are the
readings study's own predicates (:data:`mwip_fmi.studies.study.JUDGES`, their words and
thresholds in :data:`~mwip_fmi.studies.study.CLAIM_WORDS`).

The search (:func:`run`): a scrambled Sobol design over the box, every point on ``seeds`` seeds
with the Table III disturbances and once without, on the batch engine with one controller per
run (:func:`mwip_fmi.studies.study.run_batch`); then a refinement: new points around the best
points and around the points nearest each claim's threshold.  Rows are written as they finish
(:class:`~mwip_fmi.studies.store.Store`): Ctrl-C keeps them and the same command resumes.

Two shortcuts, both exact for the claims' verdicts:

* the disturbed runs of a case are only made where the run without disturbances leaves the
  claims that read them undecided (a claim that needs every run up fails once one falls);
* the 45-deg claim reads SMC2's tracking limit (the lower of the two directions) within 5 deg
  of 45; with the limit monotone in the slope (the report's coarse grid checks this) that is
  "tracks at 40 deg both ways and not at 50 deg one way": 4 runs of 40 s, not a bisection.
  The points reported are rerun with the report's full search (:func:`study.slope_limits`).
"""
from __future__ import annotations

import math
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ..core import readings as rdg
from ..core.params import ACTUAL, NOMINAL, SPECS, ParameterError
from . import study
from .monitor import Metrics

Log = Callable[[str], None]
VERSION = 1
"""Of the space, the design and the row layout: a stored study of another version is not resumed."""
ISSUE_POINTS = 10 ** 5
"""The design size issue 35 asks for (">= 10^5 points x seeds"): a smaller run says it is below it."""
DESIGN_SEED = 35
"""Seed of the scrambled Sobol sequence (the issue's number)."""

_R = SPECS["r"].default
_AROUND = 0.25  # "around" the two rows of Table II: 25 % beyond each


@dataclass(frozen=True)
class Dim:
    """One open quantity: its range and where the range comes from.

    ``scale``: ``linear`` or ``log`` (uniform in the value or in its logarithm), ``levels`` (one
    of ``levels``, equally likely) or ``choice`` (one of ``levels``, named by ``labels``)."""

    name: str
    unit: str
    low: float
    high: float
    scale: str
    source: str
    levels: tuple[float, ...] = ()
    labels: tuple[str, ...] = ()

    def value(self, u: float) -> float:
        """The quantity at the unit coordinate ``u`` in [0, 1)."""
        if self.scale == "linear":
            return self.low + u * (self.high - self.low)
        if self.scale == "log":
            return float(math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low))))
        return self.levels[min(len(self.levels) - 1, int(u * len(self.levels)))]

    def unit_of(self, v: float) -> float:
        """The inverse of :meth:`value` (the middle of a level's interval)."""
        if self.scale == "linear":
            return (v - self.low) / (self.high - self.low)
        if self.scale == "log":
            return (math.log(v) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (self.levels.index(v) + 0.5) / len(self.levels)

    def show(self, v: float) -> str:
        if self.labels:
            return self.labels[self.levels.index(v)]
        return f"{v:.4g}"


def _around(a: float, b: float) -> tuple[float, float]:
    return (1 - _AROUND) * min(a, b), (1 + _AROUND) * max(a, b)


_MB, _IB = _around(NOMINAL.m_b, ACTUAL.m_b), _around(NOMINAL.I_b, ACTUAL.I_b)
_T2 = (f"Table II: actual {ACTUAL.m_b:g} kg / {ACTUAL.I_b:g} kg m^2, nominal {NOMINAL.m_b:g} / {NOMINAL.I_b:g}; "
       f"'between and around' = from {100 * _AROUND:.0f} % below the lower row to {100 * _AROUND:.0f} % above the upper")
NOISE_BASES = (0.0, 1.0)
NOISE_PERIODS = (1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)

SPACE: tuple[Dim, ...] = (
    Dim("m_b", "kg", *_MB, "linear", _T2 + " (the plant's body)"),
    Dim("I_b", "kg m^2", *_IB, "linear", _T2 + "; independent of m_b"),
    Dim("m_b_hat", "kg", *_MB, "linear", "the controllers' model: Table II's 'nominal' row, or the other row (the "
        "rows swapped), or between: the same range as the plant's"),
    Dim("I_b_hat", "kg m^2", *_IB, "linear", "the controllers' model, as m_b_hat"),
    Dim("F_gain", "1", 0.01, 1e4, "log", "text: F = 0.1 |f^| (Sections V-A, V-B); from a tenth of that up to above "
        "the largest |f - f^| / |f^| the report's assumption monitor measured (3.6e3, the causal test)"),
    Dim("beta", "1", 0.0, 0.95, "linear", "text: beta1 = beta2 = 0.1; physics: beta < 1 (k divides by 1 - beta); "
        "the monitor measured |Delta| up to 0.54"),
    Dim("phi", "rad/s", 1e-3, 1.0, "log", "text: 'continuous saturation function of small boundary layers', no "
        "width; three decades around the readings' 0.01-0.2"),
    Dim("noise_sd", "rad, rad/s", 0.01, 0.1, "log", "Table III 'covariance' 0.01 on th_b, dth_w, dth_b: read as the "
        "standard deviation (0.01) or as the variance (sd 0.1), and between"),
    Dim("noise_basis", "", 0.0, 1.0, "choice", "Table III gives no time base: the sd of each draw ('per sample'), or "
        "a white-noise intensity per second ('per second': a draw held T s has sd x sqrt(1 s / T))",
        NOISE_BASES, ("per sample", "per second")),
    Dim("noise_period", "s", NOISE_PERIODS[0], NOISE_PERIODS[-1], "levels", "not stated: from the 1 ms control "
        "sample to 1 s; levels, because the batch engine steps runs of one noise period together", NOISE_PERIODS),
    Dim("D_w", "N m s/rad", *_around(ACTUAL.D_w * _R ** 2, ACTUAL.D_w), "log", "Table III mean 3.3 'N s/m' on a "
        "wheel rate: read as N m s/rad (3.3) or per metre of travel (3.3 r^2 = 0.213), 25 % around both; plant mean "
        "and the controllers' model; its sd stays 1/3.3 of it (variance 1 at 3.3, scaled with the reading)"),
    Dim("D_b", "N m s/rad", *_around(ACTUAL.D_b, ACTUAL.D_b), "linear", "Table III mean 0.1, 25 % around it; plant "
        "mean and the controllers' model"),
    Dim("D_b_sd", "N m s/rad", SPECS["D_b_var"].default, math.sqrt(SPECS["D_b_var"].default), "log",
        "Table III 'covariance' 0.03 of D_b: read as the standard deviation (0.03) or the variance (sd 0.173)"),
    Dim("tau1_t_on", "s", 14.5, 15.5, "linear", "text: 'from time 15 to 16 s'; +-0.5 s on the onset (our margin: "
        "how much the claims lean on the window)"),
    Dim("tau1_duration", "s", 0.5, 1.5, "linear", "text: 'from time 15 to 16 s' (1 s); +-0.5 s, as the onset"),
    Dim("slope_deg", "deg", math.degrees(math.atan(0.05)), 5.0 * (1 + _AROUND), "linear", "text: 'alpha = 0, 5 "
        "and -5 deg' of Figs. 4-5; from '5' read as a 5 % grade (2.86 deg) to 25 % above 5 deg (the sign "
        "convention does not matter: every claim reads both signs)"),
    Dim("q_th_b", "1/rad^2", 1.0, 1000.0, "log", "not given ('A linear-quadratic regulator controller designed by "
        "linearizing nominal system'): the report's LQR sweep range; q_dth_b = 1 fixes the scale (K is the same "
        "for Q and R scaled together)"),
    Dim("q_dth_w", "s^2/rad^2", 0.1, 100.0, "log", "not given: the report's LQR sweep range"),
    Dim("r_tau", "1/(N m)^2", 1e-3, 1.0, "log", "not given: the report's LQR sweep range"),
)
"""The open quantities: the box the search covers (one source for the bounds and their provenance)."""
NAMES = tuple(d.name for d in SPACE)
DIMS = {d.name: d for d in SPACE}

FIXED = (
    ("Table I, g = 9.81 m/s^2, x(0), dth_w* = 7 rad/s, the 0-20 s horizon", "printed (g: not printed, standard)"),
    ("the SMC gains lam1 = 5 / 15, lam2 = 0.1, mu1 = 1.5, mu2 = 0.01, mu3 = 0.05, eta = 1", "printed"),
    ("tau1's mean 20 N m and variance 1 (sd 1 either way); D_w drawn once per run", "printed / our reading"),
    ("h = 1 ms, RK4, controllers sampled every h (Gauss-Seidel, zero-order hold)", "our choice (the report's)"),
)
"""What the space holds fixed, and why."""


def _check_space() -> None:
    for d in SPACE:
        if d.scale not in ("linear", "log", "levels", "choice"):
            raise ValueError(f"{d.name}: unknown scale {d.scale!r}")
        if not d.low <= d.high or (d.scale == "log" and d.low <= 0):
            raise ValueError(f"{d.name}: bounds [{d.low}, {d.high}] are not a range for scale {d.scale}")
        if d.scale in ("levels", "choice") and (not d.levels or min(d.levels) != d.low or max(d.levels) != d.high):
            raise ValueError(f"{d.name}: levels {d.levels} do not span [{d.low}, {d.high}]")
        if not d.source:
            raise ValueError(f"{d.name}: no source for its bounds")


_check_space()


# --- points -------------------------------------------------------------------------------------

def design(start: int, n: int, seed: int = DESIGN_SEED) -> np.ndarray:
    """Points ``start .. start + n - 1`` of the scrambled Sobol sequence over the unit box (rows)."""
    from scipy.stats import qmc

    import warnings

    s = qmc.Sobol(len(SPACE), scramble=True, seed=seed)
    if start:
        s.fast_forward(start)
    with warnings.catch_warnings():  # any prefix of the sequence: balanced where it is a power of 2
        warnings.simplefilter("ignore", UserWarning)
        return s.random(n)


def values(u: Sequence[float]) -> dict[str, float]:
    """The quantities at a point of the unit box."""
    if len(u) != len(SPACE):
        raise ParameterError(f"a point has {len(SPACE)} coordinates, not {len(u)}")
    return {d.name: d.value(float(min(max(x, 0.0), np.nextafter(1.0, 0.0)))) for d, x in zip(SPACE, u)}


def reading(x: dict[str, float], name: str = "point") -> rdg.Reading:
    """A point as a reading of the paper: plant, controllers' model, Table III, gains, slope."""
    sd = x["noise_sd"] * (math.sqrt(1.0 / x["noise_period"]) if x["noise_basis"] else 1.0)
    damping = {"D_w": x["D_w"], "D_b": x["D_b"]}
    dist = {"D_w_var": SPECS["D_w_var"].default * (x["D_w"] / ACTUAL.D_w) ** 2, "D_b_var": x["D_b_sd"] ** 2,
            "noise_var_th_b": sd ** 2, "noise_var_dth_w": sd ** 2, "noise_var_dth_b": sd ** 2,
            "noise_period": x["noise_period"], "tau1_t_on": x["tau1_t_on"],
            "tau1_t_off": x["tau1_t_on"] + x["tau1_duration"]}
    gains = {"F_gain": x["F_gain"], "beta1": x["beta"], "beta2": x["beta"], "phi": x["phi"],
             "q_th_b": x["q_th_b"], "q_dth_w": x["q_dth_w"], "r_tau": x["r_tau"]}
    text = ", ".join(f"{d.name} = {d.show(x[d.name])}" for d in SPACE)
    rd = rdg.Reading(name, text, plant={"m_b": x["m_b"], "I_b": x["I_b"], **damping},
                     nominal={"m_b": x["m_b_hat"], "I_b": x["I_b_hat"], **damping}, dist=dist, gains=gains,
                     slope_deg=x["slope_deg"])
    rdg.check(rd)
    return rd


# --- the claims at many points -------------------------------------------------------------------

KEYS = tuple(study.JUDGES)
SLOPE_PROBES = (study.SLOPE_ABOUT[0] - study.SLOPE_ABOUT[1], study.SLOPE_ABOUT[0] + study.SLOPE_ABOUT[1])
"""The two slopes (deg) that decide the 45-deg claim: tracks at 40 both ways, not at 50 one way."""


def _tracks(m: Metrics) -> bool:
    return study.slope_holds(m.status, m.ptp_last5, m.final_dth_w)


def slope_verdict(tracks: dict[tuple[int, float], bool]) -> study.Verdict:
    """The 45-deg claim from the four probe runs ((direction, deg) -> tracks)."""
    lo, hi = SLOPE_PROBES
    holds = tracks[(1, lo)] and tracks[(-1, lo)] and not (tracks[(1, hi)] and tracks[(-1, hi)])
    text = "; ".join(f"{'up' if d > 0 else 'down'}: tracks at {lo:g} {'yes' if tracks[(d, lo)] else 'no'}, at "
                     f"{hi:g} {'yes' if tracks[(d, hi)] else 'no'}" for d in (1, -1))
    # the margin in degrees is not known from four runs: +0 inside, -inf below 40, nan above 50
    margin = 0.0 if holds else -math.inf if not (tracks[(1, lo)] and tracks[(-1, lo)]) else math.nan
    return study.Verdict("SMC2 reaches about 45 deg (within 5 deg) near the nominal body", holds, text, "slope", margin)


def _needs_seeds(cells: dict[str, study.Cell]) -> set[str]:
    """The cases whose disturbed runs can still change a verdict, given the runs without them."""
    smc = [k for k in cells if k != "LQR"]
    need = set()
    if all(cells[k].off.status == "completed" for k in smc):  # "stays up" undecided
        need.update(smc)
    s2 = [k for k in smc if k.startswith("SMC2")]
    if all(cells[k].off.status == "completed" and abs(cells[k].off.steady_error) < study.ERR_SMALL for k in s2):
        need.update(s2)
    if cells["LQR"].off.status != "completed":  # the LQR claim needs every seed to fall too
        need.add("LQR")
    return need


Runner = Callable[[list], list[Metrics]]


def evaluate(rds: Sequence[rdg.Reading], seeds: Sequence[int], jobs: int | None = 1, runner: Runner | None = None,
             runs_out: list | None = None) -> list[tuple[list[study.Verdict], int]]:
    """The seven verdicts at each reading, and how many runs it took (see the module's shortcuts).

    ``runner``: scenarios -> metrics (default: the batch engine, :func:`study.run_batch`);
    ``runs_out`` collects (scenario, metrics) of every run made."""
    runner = runner or (lambda scs: study.run_batch(scs, jobs))
    cases = study.study_cases()
    names = [study.case_name(c) for c in cases]
    scs, where = [], []
    for i, rd in enumerate(rds):
        for name, c in zip(names, cases):
            scs += study.case_runs(rd, c, None)
            where.append((i, name, None))
        search = study.slope_search(rd)
        for d in (1, -1):
            for deg in SLOPE_PROBES:
                scs.append(search(d * math.radians(deg)))
                where.append((i, "slope", (d, deg)))
    ms = runner(scs)
    if runs_out is not None:
        runs_out += list(zip(scs, ms))
    cells: list[dict[str, study.Cell]] = [{} for _ in rds]
    tracks: list[dict[tuple[int, float], bool]] = [{} for _ in rds]
    for (i, name, extra), m in zip(where, ms):
        if name == "slope":
            tracks[i][extra] = _tracks(m)
        else:
            study.add_cells(cells[i], name, m, [])
    runs = [len(names) + 2 * len(SLOPE_PROBES)] * len(rds)
    scs2, where2 = [], []
    for i, rd in enumerate(rds):
        need = _needs_seeds(cells[i])
        for name, c in zip(names, cases):
            if name in need:
                scs2 += study.case_runs(rd, c, seeds)
                where2.append((i, name, len(seeds)))
                runs[i] += len(seeds)
    ms2_list = runner(scs2) if scs2 else []
    if runs_out is not None:
        runs_out += list(zip(scs2, ms2_list))
    ms2 = iter(ms2_list)
    for i, name, k in where2:
        study.add_cells(cells[i], name, None, [next(ms2) for _ in range(k)])
    out = []
    for i in range(len(rds)):
        vs = study.verdicts(study.ReadingResult(rds[i], cells[i], []))
        out.append((vs + [slope_verdict(tracks[i])], runs[i]))
    return out


def row(index: int, stage: str, u: Sequence[float], verdicts: list[study.Verdict], runs: int) -> dict[str, Any]:
    """One point's row of the study table."""
    x = values(u)
    r: dict[str, Any] = {"index": index, "stage": stage, "runs": runs, **{f"u_{n}": float(v) for n, v in zip(NAMES, u)},
                         **x}
    by = {v.key: v for v in verdicts}
    for k in KEYS:
        r[k], r[f"{k}_margin"], r[f"{k}_text"] = bool(by[k].holds), float(by[k].margin), by[k].measured
    r["held"] = sum(bool(by[k].holds) for k in KEYS)
    return r


# --- the search: stages, chunks, resume ----------------------------------------------------------

@dataclass(frozen=True)
class Stage:
    """One set of points: the first ``n`` of the design, or explicit points (the refinement)."""

    name: str
    n: int
    seeds: tuple[int, ...]
    points: tuple[tuple[float, ...], ...] = ()

    def spec(self) -> dict[str, Any]:
        return {"version": VERSION, "stage": self.name, "design_seed": DESIGN_SEED, "seeds": list(self.seeds),
                "space": [[d.name, d.low, d.high, d.scale, list(d.levels)] for d in SPACE],
                "points": [list(p) for p in self.points] if self.points else self.n}

    def unit(self, indices: Sequence[int]) -> np.ndarray:
        if self.points:
            return np.array([self.points[i] for i in indices])
        lo, hi = min(indices), max(indices)
        block = design(lo, hi - lo + 1)
        return block[[i - lo for i in indices]]


def _chunk(stage: Stage, indices: list[int]) -> list[dict[str, Any]]:
    """Rows of the points ``indices`` of ``stage`` (in a worker)."""
    u = stage.unit(indices)
    rds = [reading(values(p), f"point_{i}") for i, p in zip(indices, u)]
    return [row(i, stage.name, p, vs, n) for i, p, (vs, n) in zip(indices, u, evaluate(rds, stage.seeds, 1))]


@dataclass
class StageResult:
    rows: list[dict[str, Any]]
    total: int
    ran: int
    seconds: float
    cpu: float
    interrupted: bool = False  # by Ctrl-C or SIGTERM

    @property
    def partial(self) -> bool:
        return len(self.rows) < self.total


def run_stage(stage: Stage, out: Path, jobs: int | None = None, chunk: int = 64, fresh: bool = False,
              progress: bool | None = None, log: Log = print, minutes: float | None = None,
              note: dict[str, Any] | None = None) -> StageResult:
    """Run (or resume) one stage into ``out``; Ctrl-C (or SIGTERM) keeps every finished chunk.

    ``minutes``: submit no new chunk after that long (those running finish; a rerun continues).
    ``note``: facts to keep in the stage's study.json (the refinement: the design it was made from).

    study.json keeps the cost: ``cost``, summed over every session that computed points, and
    ``sessions``, one entry per such session (points, wall and CPU seconds, the stepper, chunk,
    workers, niceness, the load average at its start and end), so that the CPU per point of the
    engine that ran last is known apart from that of earlier ones."""
    from .progress import Progress
    from .store import Store

    store = Store(out, stage.spec(), name=stage.name, fresh=fresh, runs=stage.n)
    if note:
        store.note(**note)
    done = store.done()
    todo = [i for i in range(stage.n) if i not in done]
    if done:
        log(f"  resuming {out}: {len(done)} of {stage.n} points done, {len(todo)} to go")
    jobs = jobs or min(2, os.cpu_count() or 1)
    chunks = [todo[k:k + chunk] for k in range(0, len(todo), chunk)]
    bar = Progress(len(todo), "point", f"feasibility {stage.name}", enabled=progress)
    t0, c0, load0 = time.perf_counter(), _cpu(), os.getloadavg()
    ran, interrupted = 0, False
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    from .executors import stop_pool, worker_pool

    pool = worker_pool(jobs) if jobs > 1 else None  # Ctrl-C is ours; SIGTERM ends a worker at once
    try:
        stop = None if minutes is None else time.monotonic() + 60.0 * minutes
        for rows in _map(pool, stage, chunks, stop):
            store.write(rows)
            ran += len(rows)
            bar.update(len(rows))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            if pool is not None:
                if interrupted:
                    stop_pool(pool)
                else:
                    pool.shutdown(wait=True, cancel_futures=True)
            bar.close()
            path = store.table()
            store.compact(path)  # the committed study keeps its rows once
        finally:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, old_term)
    from .store import read_table

    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if ran:  # what the stage has cost so far, over all the runs that made it, and this session apart
        import json

        from .batch import ENGINE_VERSION, stepper_choice

        meta = json.loads(store.meta.read_text())
        old, load1 = meta.get("cost", {}), os.getloadavg()
        store.note(cost={"points": old.get("points", 0) + ran, "wall_s": old.get("wall_s", 0.0) + wall,
                         "cpu_s": old.get("cpu_s", 0.0) + cpu, "load": load1[0], "cores": os.cpu_count()},
                   sessions=list(meta.get("sessions", [])) + [{
                       "points": ran, "wall_s": wall, "cpu_s": cpu, "stepper": stepper_choice(None),
                       "engine": ENGINE_VERSION,
                       "chunk": chunk, "jobs": jobs, "nice": os.nice(0), "load_start": load0[0], "load_end": load1[0],
                       "load15_end": load1[2], "cores": os.cpu_count(),
                       "finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}])
    rows = read_table(path)
    return StageResult(rows, stage.n, ran, wall, cpu, interrupted)


def stored_cost(folder: Path, key: str = "cost") -> Any:
    """The cost a stage's study.json records: ``cost`` (points, wall_s, cpu_s, load, cores; {} if
    none) or ``sessions`` (the list of :func:`run_stage`'s sessions; [] if none)."""
    import json

    empty: Any = [] if key == "sessions" else {}
    try:
        got = json.loads((folder / "study.json").read_text()).get(key, empty)
    except (OSError, ValueError):
        return empty
    return got if isinstance(got, type(empty)) else empty


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _map(pool: ProcessPoolExecutor | None, stage: Stage, chunks: list[list[int]], stop: float | None = None
         ) -> Iterator[list[dict[str, Any]]]:
    def more() -> bool:
        return stop is None or time.monotonic() < stop

    if pool is None:
        for c in chunks:
            if not more():
                return
            yield _chunk(stage, c)
        return
    it, pending = iter(chunks), set()
    while True:
        while len(pending) < 2 * pool._max_workers and more():  # a bounded number in flight
            c = next(it, None)
            if c is None:
                break
            pending.add(pool.submit(_chunk, stage, c))
        if not pending:
            return
        # a timeout, so that the main thread wakes to run a signal handler (SIGTERM may reach another thread)
        finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
        for f in finished:
            yield f.result()


# --- what the rows say ---------------------------------------------------------------------------

MISS_SCALE = {"up": 1.0, "fig3": study.ERR_LARGE, "fig4": study.ERR_LARGE, "fig5": study.ERR_SMALL,
              "overshoot": 1.0, "slope": study.SLOPE_ABOUT[1], "lqr": 1.0}
"""The unit a claim's miss is counted in: its threshold (rad/s, deg) or a share of runs (1)."""
MISS_FELL = 10.0
"""The miss of a claim that needed a run up which fell (or a slope limit below 40 deg)."""


def miss(r: dict[str, Any], key: str) -> float:
    """How far a row misses a claim, in units of :data:`MISS_SCALE` (0: it holds)."""
    if r[key]:
        return 0.0
    m = r[f"{key}_margin"]
    if math.isnan(m):  # the slope limit above 50 deg: by an unknown amount
        return 1.0
    return MISS_FELL if math.isinf(m) else min(MISS_FELL, -m / MISS_SCALE[key])


def closeness(r: dict[str, Any]) -> tuple[int, float]:
    """Rank of a row: more claims held first, then a smaller total miss."""
    return (-int(r["held"]), sum(miss(r, k) for k in KEYS))


def unit_matrix(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([[r[f"u_{n}"] for n in NAMES] for r in rows], dtype=float).reshape(len(rows), len(NAMES))


def refine_points(rows: Sequence[dict[str, Any]], n: int, best: int = 8, per_claim: int = 3, radius: float = 0.04,
                  seed: int = DESIGN_SEED) -> tuple[tuple[float, ...], ...]:
    """``n`` new points: half around the ``best`` closest rows (Gaussian steps of ``radius`` / 2 and
    ``radius`` in the unit box, alternately), half around, for each claim, the ``per_claim`` rows
    on each side nearest its threshold (finite margins; steps of ``radius``)."""
    if not rows or n <= 0:
        return ()
    order = sorted(range(len(rows)), key=lambda i: closeness(rows[i]))
    top = order[:best]
    edge = []
    for k in KEYS:
        fin = [i for i, r in enumerate(rows) if math.isfinite(r[f"{k}_margin"])]
        for side in (True, False):
            near = sorted((i for i in fin if bool(rows[i][k]) == side), key=lambda i: abs(rows[i][f"{k}_margin"]))
            edge += near[:per_claim]
    edge = [i for i in dict.fromkeys(edge) if i not in top] or top
    rng = np.random.default_rng(seed)
    n_top = (n + 1) // 2
    centres = [top[j % len(top)] for j in range(n_top)] + [edge[j % len(edge)] for j in range(n - n_top)]
    scale = np.array([radius / 2 if j < n_top and j // len(top) % 2 == 0 else radius for j in range(n)])
    U = unit_matrix([rows[i] for i in centres])
    new = np.clip(U + rng.normal(0.0, 1.0, (n, len(NAMES))) * scale[:, None], 0.0, np.nextafter(1.0, 0.0))
    return tuple(tuple(float(v) for v in p) for p in new)


@dataclass
class Summary:
    """The claim-wise and joint feasibility of a set of rows."""

    n: int
    share: dict[str, float]  # claim -> share of points where it holds
    joint: list[dict[str, Any]]  # rows where all seven hold
    best: list[dict[str, Any]]  # the closest rows (joint first)
    held: dict[int, int]  # claims held -> points
    pairs: dict[tuple[str, str], tuple[int, float]]  # (a, b) -> (points where both hold, lift)
    effect: dict[str, np.ndarray]  # claim -> mean unit coordinate where it holds minus where it fails


def summarize(rows: Sequence[dict[str, Any]], best: int = 5) -> Summary:
    n = len(rows)
    H = np.array([[bool(r[k]) for k in KEYS] for r in rows], dtype=bool).reshape(n, len(KEYS))
    U = unit_matrix(rows)
    share = {k: float(H[:, j].mean()) if n else math.nan for j, k in enumerate(KEYS)}
    pairs = {}
    for a in range(len(KEYS)):
        for b in range(a + 1, len(KEYS)):
            both = int((H[:, a] & H[:, b]).sum())
            expect = H[:, a].mean() * H[:, b].mean() * n if n else 0.0
            pairs[(KEYS[a], KEYS[b])] = (both, both / expect if expect > 0 else math.nan)
    effect = {}
    for j, k in enumerate(KEYS):
        yes, no = H[:, j], ~H[:, j]
        effect[k] = (U[yes].mean(axis=0) - U[no].mean(axis=0)) if yes.any() and no.any() else np.zeros(len(NAMES))
    ranked = sorted(rows, key=closeness)
    held = {h: int((H.sum(axis=1) == h).sum()) for h in range(len(KEYS) + 1)}
    return Summary(n, share, [r for r in rows if r["held"] == len(KEYS)], ranked[:best], held, pairs, effect)


def tension(s: Summary) -> list[tuple[str, str, int, float, float]]:
    """Pairs of claims that each hold somewhere but together less often than chance, most opposed
    first: (a, b, points where both hold, lift = P(a and b) / (P(a) P(b)), p), where p is the chance
    of so few points holding both if the two claims were independent (hypergeometric)."""
    from scipy.stats import hypergeom

    out = []
    for (a, b), (both, lift) in s.pairs.items():
        na, nb = round(s.share[a] * s.n), round(s.share[b] * s.n)
        if na and nb and math.isfinite(lift) and lift < 1.0:
            out.append((a, b, both, lift, float(hypergeom.cdf(both, s.n, na, nb))))
    return sorted(out, key=lambda t: (t[4], t[3]))


def trade(s: Summary, a: str, b: str, top: int = 3) -> list[str]:
    """The quantities that move claims ``a`` and ``b`` in opposite directions, strongest first."""
    ea, eb = s.effect[a], s.effect[b]
    score = -(ea * eb)
    order = np.argsort(-score)
    return [NAMES[i] for i in order[:top] if score[i] > 0] or [NAMES[i] for i in np.argsort(-np.abs(ea - eb))[:top]]


def influential(s: Summary, key: str, top: int = 2) -> list[str]:
    """The quantities whose unit coordinate differs most between points that hold ``key`` and that do not."""
    return [NAMES[i] for i in np.argsort(-np.abs(s.effect[key]))[:top]]


# --- the FMU recheck -----------------------------------------------------------------------------

CHECK_FIELDS = ("stop_time", "final_dth_w", "peak_th_b", "overshoot", "ptp_last5")
"""What the claims read of a run, compared between the batch engine and the FMUs."""


def fmu_runner(fmus: str = "standalone") -> Runner:
    """Scenarios -> metrics through the FMUs in the co-simulation master (``fmus``: the FMU family)."""
    from .engine import run_scenario
    from .monitor import metrics

    return lambda scs: [metrics(run_scenario(sc, "fmu", fmus=fmus)) for sc in scs]


@dataclass
class Check:
    """One point rerun through the FMUs: the same runs, the same verdicts?"""

    index: int
    stage: str
    runs: int
    max_difference: float  # over CHECK_FIELDS of every run
    status_mismatches: int
    verdicts_equal: bool
    slope_limits: tuple[float, float]  # SMC2's tracking limit up / down (deg), the report's full search
    slope_holds: bool  # the 45-deg claim on that full search
    slope_agrees: bool  # ... as the four probe runs decided it


def recheck(rows: Sequence[dict[str, Any]], seeds: Sequence[int], fmus: str = "standalone",
            log: Log = print) -> list[Check]:
    """Rerun the points of ``rows`` through the standalone FMUs (every run the batch engine made for
    them), compare run by run and verdict by verdict; and run the report's full slope search."""
    out = []
    for r in rows:
        u = [r[f"u_{n}"] for n in NAMES]
        rd = reading(values(u), f"point_{r['index']}")
        a: list = []
        b: list = []
        va = evaluate([rd], seeds, 1, runs_out=a)[0][0]
        vb = evaluate([rd], seeds, 1, runner=fmu_runner(fmus), runs_out=b)[0][0]
        worst, mism = 0.0, 0
        for (sa, ma), (sb, mb) in zip(a, b):
            assert study.scenario_key(sa) == study.scenario_key(sb)
            mism += ma.status != mb.status
            for f in CHECK_FIELDS:
                x, y = getattr(ma, f), getattr(mb, f)
                if not (math.isnan(x) and math.isnan(y)):
                    worst = max(worst, abs(x - y))
        same = [(v.holds, v.measured) for v in va] == [(v.holds, v.measured) for v in vb]
        search = study.slope_search(rd)
        lim = study.slope_limits({("point", d): search for d in (1, -1)}, 1, engine="batch")
        holds, _ = study.slope_claim(min(s.track_deg for s in lim))
        probe = next(v for v in va if v.key == "slope").holds
        out.append(Check(int(r["index"]), str(r["stage"]), len(a), worst, mism, same,
                         (lim[0].track_deg, lim[1].track_deg), holds, holds == probe))
        log(f"  FMU recheck of {r['stage']} point {r['index']}: {len(a)} runs, largest difference {worst:.3g}, "
            f"{mism} status mismatches, verdicts {'equal' if same else 'DIFFER'}; slope limits "
            f"{lim[0].track_deg:.1f} / {lim[1].track_deg:.1f} deg")
    return out


# --- the whole study -----------------------------------------------------------------------------

DEFAULT_POINTS = 256
DEFAULT_REFINE = 64
DEFAULT_SEEDS = 3
FULL_POINTS = 2 ** 17


@dataclass
class Result:
    out: Path
    design: StageResult
    refine: StageResult | None
    summary: Summary
    checks: list[Check]
    seeds: tuple[int, ...]
    points: int  # the design's size asked for
    seconds: float
    cpu: float

    @property
    def rows(self) -> list[dict[str, Any]]:
        return self.design.rows + (self.refine.rows if self.refine else [])

    @property
    def interrupted(self) -> bool:
        return self.design.interrupted or (self.refine is not None and self.refine.interrupted)


def _stored_points(folder: Path, design_rows: int) -> tuple[tuple[float, ...], ...] | None:
    """The refinement's points as a stored study lists them (so a resume runs the same points), if
    they were made from a design of ``design_rows`` points (a design continued since gets new ones)."""
    import json

    meta = folder / "study.json"
    if not meta.is_file():
        return None
    try:
        data = json.loads(meta.read_text())
        pts = data["plan"]["points"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if data.get("design_rows") != design_rows:
        return None
    return tuple(tuple(float(v) for v in p) for p in pts) if isinstance(pts, list) else None


def run(out: str | Path = "out/feasibility", points: int = DEFAULT_POINTS, seeds: int = DEFAULT_SEEDS,
        refine: int = DEFAULT_REFINE, jobs: int | None = None, chunk: int = 64, fresh: bool = False,
        progress: bool | None = None, fmu_check: int = 3, minutes: float | None = None, log: Log = print,
        prepare_fmus: Callable[[], None] | None = None) -> Result:
    """The design, the refinement around it, the summary and the FMU recheck, into ``out``.

    ``minutes``: stop submitting design chunks after that long (the design is then partial: the
    refinement and the summary use the points done, and a rerun continues the design).
    ``prepare_fmus``: called before the FMU recheck (the command builds and validates the
    standalone FMUs there; this layer does not build)."""
    if minutes is not None and not minutes >= 0:
        raise ParameterError(f"--minutes {minutes}: must be a number of minutes >= 0")
    if points < 1 or seeds < 1 or refine < 0 or chunk < 1 or fmu_check < 0:
        raise ParameterError(f"--points {points}, --seeds {seeds}, --refine {refine}, --chunk {chunk}, "
                             f"--fmu-check {fmu_check}: points, seeds and chunk must be >= 1, the others >= 0")
    out = Path(out)
    t0, c0 = time.perf_counter(), _cpu()
    sd = tuple(range(seeds))
    log(f"feasibility: design of {points} Sobol points over {len(SPACE)} quantities, {seeds} seeds")
    design = run_stage(Stage("design", points, sd), out / "design", jobs, chunk, fresh, progress, log, minutes)
    ref = None
    if design.interrupted:
        return Result(out, design, None, summarize(design.rows), [], sd, points, time.perf_counter() - t0, _cpu() - c0)
    if design.rows and refine:
        stored = None if fresh else _stored_points(out / "refine", len(design.rows))
        again = stored is not None and len(stored) == refine
        pts = stored if again else refine_points(design.rows, refine)
        log(f"feasibility: refinement, {len(pts)} points around the closest and the boundary points of "
            f"{len(design.rows)} design points")
        ref = run_stage(Stage("refine", len(pts), sd, pts), out / "refine", jobs, chunk, fresh or not again, progress,
                        log, note={"design_rows": len(design.rows)})
        if ref.interrupted:
            return Result(out, design, ref, summarize(design.rows + ref.rows), [], sd, points,
                          time.perf_counter() - t0, _cpu() - c0)
    res = Result(out, design, ref, summarize(design.rows + (ref.rows if ref else [])), [], sd, points,
                 0.0, 0.0)
    if fmu_check and res.rows:
        if prepare_fmus is not None:
            prepare_fmus()
        check_rows = res.summary.joint[:fmu_check] or res.summary.best[:fmu_check]
        log(f"feasibility: {len(check_rows)} points rerun through the standalone FMUs")
        res.checks = recheck(check_rows, sd, log=log)
    res.seconds, res.cpu = time.perf_counter() - t0, _cpu() - c0
    return res


def score(r: dict[str, Any], key: str) -> float:
    """A row's standing on a claim, in its unit: the margin where it is finite, else minus the miss."""
    m = r[f"{key}_margin"]
    return float(m) if math.isfinite(m) else -miss(r, key) * MISS_SCALE[key]


def margin_tension(rows: Sequence[dict[str, Any]], least: int = 20) -> list[tuple[str, str, float, int]]:
    """Pairs of claims whose margins move against each other over the points where both are finite
    (a claim that never holds still has a margin): (a, b, Spearman rho, points), most negative first."""
    from scipy.stats import spearmanr

    out = []
    for i, a in enumerate(KEYS):
        for b in KEYS[i + 1:]:
            both = [(r[f"{a}_margin"], r[f"{b}_margin"]) for r in rows
                    if math.isfinite(r[f"{a}_margin"]) and math.isfinite(r[f"{b}_margin"])]
            if len(both) >= least:
                x, y = zip(*both)
                if len(set(x)) < 2 or len(set(y)) < 2:  # a constant margin has no rank correlation
                    continue
                rho = float(spearmanr(x, y).statistic)
                if math.isfinite(rho):
                    out.append((a, b, rho, len(both)))
    return sorted(out, key=lambda t: t[2])


def margin_trade(rows: Sequence[dict[str, Any]], a: str, b: str, top: int = 2) -> list[tuple[str, float, float]]:
    """The quantities that raise one claim's margin and lower the other's: (name, rho with a's margin,
    rho with b's), over the points where both margins are finite, strongest trade first."""
    from scipy.stats import spearmanr

    sel = [r for r in rows if math.isfinite(r[f"{a}_margin"]) and math.isfinite(r[f"{b}_margin"])]
    if len(sel) < 3:
        return []
    ma, mb = [r[f"{a}_margin"] for r in sel], [r[f"{b}_margin"] for r in sel]
    res = []
    for n in NAMES:
        q = [r[f"u_{n}"] for r in sel]
        if len(set(q)) < 2 or len(set(ma)) < 2 or len(set(mb)) < 2:
            continue
        ra, rb = float(spearmanr(q, ma).statistic), float(spearmanr(q, mb).statistic)
        if math.isfinite(ra) and math.isfinite(rb) and ra * rb < 0:
            res.append((n, ra, rb))
    return sorted(res, key=lambda t: t[1] * t[2])[:top]
