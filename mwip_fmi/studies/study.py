"""The compute-heavy parts of ``mwip-fmi reproduce`` (issue 12), on the in-process engine.

* :func:`run_many`: scenarios in a process pool, identical runs done once.
* :func:`slope_limits`: the maximum slope, "stays up" and "tracks" as two limits, found on a
  coarse grid (which also checks that the outcome is monotone in |alpha|) and refined by bisection.
* :func:`readings_study`: every Figs. 3-5 case and the LQR under each reading of
  :mod:`mwip_fmi.core.readings`, without disturbances and over seeds with them; :func:`verdicts` scores
  each reading claim by claim.
* :func:`causal_test`: the falling cases rerun with the robustness bounds raised to what the
  assumption monitor measured; :func:`surface_report`: (22)/(42) at x_bar* and x*.
* :func:`lqr_sweep`: the LQR over a grid of Q and R.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import os
from dataclasses import dataclass, field
from typing import Callable, Sequence

from ..core import readings as rdg
from ..core.equilibria import (
    Condition,
    NoEquilibrium,
    theorem2_conditions,
    theorem4_conditions,
    x_bar_star_smc1,
    x_star,
)
from ..core.params import SMC1Params, SMC2Params
from ..core.scenarios import REF, Scenario, paper_scenarios
from .engine import run_scenario
from .monitor import Metrics, Monitor, metrics, monitor, nominal_model, realized_plant

Log = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


def scenario_key(sc: Scenario) -> tuple:
    """What determines a run (not its name): identical keys give identical runs."""
    d = lambda x: tuple(sorted(x.items()))  # noqa: E731
    return (sc.controller, d(sc.gains), d(sc.plant), d(sc.nominal), sc.disturbances, d(sc.dist_overrides),
            sc.t_stop, sc.h)


def _metrics(sc: Scenario) -> Metrics:
    return metrics(run_scenario(sc, "reference"))


def run_many(scs: Sequence[Scenario], jobs: int | None = None) -> list[Metrics]:
    """Metrics of every scenario (reference engine), each distinct run done once, in ``jobs`` processes."""
    keys = [scenario_key(sc) for sc in scs]
    todo = {}
    for k, sc in zip(keys, scs):
        todo.setdefault(k, sc)
    jobs = jobs or min(2, os.cpu_count() or 1)
    items = list(todo.items())
    if jobs <= 1 or len(items) <= 1:
        done = {k: _metrics(sc) for k, sc in items}
    else:
        from .executors import pool_of

        with pool_of(jobs) as pool:  # Ctrl-C ends the workers; they end with this process
            chunk = max(1, len(items) // (8 * jobs))
            done = dict(zip((k for k, _ in items), pool.map(_metrics, [sc for _, sc in items], chunksize=chunk)))
    return [done[k] for k in keys]


def _batch_group(scs: list[Scenario]) -> list[Metrics]:
    """Runs of one controller kind (horizon, step, noise period) stepped together, each with its
    own controller (gains, nominal model) when the compiled step is at hand, else of one controller."""
    from ..core.params import ACTUAL
    from .batch import simulate_batch
    from .engine import controller, dist

    # fresh controllers: their memory (SMC2's th_w_ref) starts at 0
    ctrl = [controller(sc) for sc in scs] if len(scs) > 1 else controller(scs[0])
    rows = simulate_batch(ctrl, [ACTUAL.replace(**sc.plant) for sc in scs], [dist(sc) for sc in scs],
                          h=scs[0].h, t_stop=scs[0].t_stop, dth_w_ref=REF, overshoot=True)
    return [batch_metrics(row) for row in rows]


def batch_metrics(row: dict) -> Metrics:
    """:class:`Metrics` of a batch row (``overshoot=True``); the fields that need the whole
    trajectory (settling time, distance) are NaN."""
    up = row["status"] == "completed"
    final = row["final_dth_w"] if up else math.nan
    return Metrics(row["status"], row["stop_time"], final, final - REF, row["settled"], math.nan,
                   row["peak_th_b"], max(0.0, row["max_dth_w"] - final) if up else math.nan, math.nan,
                   row["ptp_dth_w_5s"])


def run_batch(scs: Sequence[Scenario], jobs: int | None = None) -> list[Metrics]:
    """What the claims read of each scenario's run (status, stop time, final and last-5-s ptp of
    dth_w, settled, transient peak, overshoot), on the batch engine: the runs of one controller
    kind stepped together (with the compiled step each with its own gains and nominal model, else
    one batch per gain set), the groups in ``jobs`` processes, each distinct run done once.

    The batch engine's runs equal the reference engine's (:mod:`mwip_fmi.studies.batch`), so these
    fields equal :func:`run_many`'s bit for bit (tests/test_reproduce.py); the fields that need the
    whole trajectory (settling time, distance) are NaN."""
    from .batch import stepper_choice
    from .engine import dist

    keys = [scenario_key(sc) for sc in scs]
    groups: dict[tuple, dict[tuple, Scenario]] = {}
    shared = stepper_choice(None) != "numba"  # the numpy stepper: one controller per batch
    for k, sc in zip(keys, scs):
        gk = (sc.controller, k[1] if shared else (), k[3] if shared else (), sc.t_stop, sc.h, dist(sc).noise_period)
        groups.setdefault(gk, {}).setdefault(k, sc)
    todo = [list(g.values()) for g in groups.values()]
    jobs = min(jobs or min(2, os.cpu_count() or 1), len(todo))
    if jobs <= 1:
        results = [_batch_group(g) for g in todo]
    else:
        from .executors import pool_of

        with pool_of(jobs) as pool:
            results = list(pool.map(_batch_group, todo))
    done = {k: m for g, ms in zip(groups.values(), results) for k, m in zip(g, ms)}
    return [done[k] for k in keys]


# --- maximum slope --------------------------------------------------------------------------

SLOPE_T_STOP = 40.0  # s; near its limit SMC2 needs ~30 s to settle (at 45 deg: 0.07 rad/s drift in 35-40 s)
SLOPE_SETTLE = 0.1  # rad/s: ptp of dth_w over the last 5 s
SLOPE_TRACK = 0.5  # |dth_w - dth_w*| < 50 % of dth_w*: it climbs, not rolls back
SLOPE_GRID = 5.0  # deg: coarse grid 0, 5, ..., 85 deg
SLOPE_TOL = 0.5  # deg: bisection resolution
SLOPE_RULE = (f"no disturbances, {SLOPE_T_STOP:g} s runs; 'stays up' = no fall; 'tracks' = stays up, "
              f"dth_w varies < {SLOPE_SETTLE:g} rad/s over the last 5 s and ends within {100 * SLOPE_TRACK:.0f} % "
              f"of dth_w*; a coarse grid every {SLOPE_GRID:g} deg (which checks that each outcome, once lost, "
              f"stays lost) and then bisection to {SLOPE_TOL:g} deg")


@dataclass
class SlopeResult:
    """Both limits of one search (deg) and whether the coarse grid was monotone."""

    name: str
    direction: int
    up_deg: float
    track_deg: float
    monotone: bool
    runs: int
    grid: list[tuple[float, bool, bool]] = field(default_factory=list)  # (deg, up, tracks)


def slope_holds(status: str, ptp_last5: float, final_dth_w: float) -> bool:
    """The slope rule: stays up, dth_w settles (ptp over the last 5 s < SLOPE_SETTLE), ends within SLOPE_TRACK of dth_w*."""
    return status == "completed" and ptp_last5 < SLOPE_SETTLE and abs(final_dth_w - REF) < SLOPE_TRACK * REF


def _tracks(m: Metrics) -> bool:
    return slope_holds(m.status, m.ptp_last5, m.final_dth_w)


def slope_limits(searches: dict[tuple[str, int], Callable[[float], Scenario]], jobs: int | None = None,
                 grid_step: float = SLOPE_GRID, tol: float = SLOPE_TOL, hi_deg: float = 89.5,
                 engine: str = "reference") -> list[SlopeResult]:
    """For each (name, direction) -> scenario factory of alpha (rad): the largest |alpha| that
    stays up and the largest that tracks, all searches advancing together (one pool per round).

    ``engine``: ``reference`` (the runs in ``jobs`` processes) or ``batch`` (each round's runs of
    one controller stepped together, the controllers in ``jobs`` processes: the same limits,
    with less CPU when numba is installed)."""
    if engine not in ("reference", "batch"):
        raise ValueError(f"engine must be 'reference' or 'batch', not {engine!r}")
    grid = [i * grid_step for i in range(int(hi_deg // grid_step) + 1)]
    cache: dict[tuple, Metrics] = {}

    def outcomes(points: list[tuple[tuple[str, int], float]]) -> list[Metrics]:
        scs = [searches[key](key[1] * math.radians(deg)) for key, deg in points]
        new = [sc for sc in scs if scenario_key(sc) not in cache]
        for sc, m in zip(new, run_batch(new, jobs) if engine == "batch" else run_many(new, jobs)):
            cache[scenario_key(sc)] = m
        return [cache[scenario_key(sc)] for sc in scs]

    ms = outcomes([(key, deg) for key in searches for deg in grid])
    out, brackets = {}, {}
    for n, key in enumerate(searches):
        row = [(deg, m.status == "completed", _tracks(m)) for deg, m in zip(grid, ms[n * len(grid):])]
        res = SlopeResult(key[0], key[1], 0.0, 0.0, True, len(grid), row)
        for crit in (1, 2):
            ok = [r[crit] for r in row]
            first_bad = ok.index(False) if False in ok else len(ok)
            res.monotone = res.monotone and not any(ok[first_bad:])
            lo = grid[first_bad - 1] if first_bad > 0 else None
            hi = grid[first_bad] if first_bad < len(grid) else hi_deg
            brackets[(key, crit)] = [lo, hi]
        out[key] = res
    while True:
        todo = [(bk, 0.5 * (lo + hi)) for bk, (lo, hi) in brackets.items() if lo is not None and hi - lo > tol]
        if not todo:
            break
        for (bk, mid), m in zip(todo, outcomes([(bk[0], mid) for bk, mid in todo])):
            out[bk[0]].runs += 1
            good = m.status == "completed" if bk[1] == 1 else _tracks(m)
            brackets[bk][0 if good else 1] = mid
    for (key, crit), (lo, _) in brackets.items():
        setattr(out[key], "up_deg" if crit == 1 else "track_deg", 0.0 if lo is None else lo)
    return list(out.values())


def slope_scenario(controller: str, plant: dict, gains: dict | None = None, nominal: dict | None = None
                   ) -> Callable[[float], Scenario]:
    def make(alpha: float) -> Scenario:
        return Scenario("slope", "slope", "slope", controller, dict(gains or {}), {**plant, "alpha": alpha},
                        "off", t_stop=SLOPE_T_STOP, nominal=dict(nominal or {}))
    return make


# --- readings study -------------------------------------------------------------------------

def study_cases() -> list[Scenario]:
    """The distinct Figs. 3-5 cases and the LQR on the actual plant, without disturbances."""
    seen, out = set(), []
    for sc in paper_scenarios():
        if sc.disturbances != "off" or sc.figure not in ("fig3", "fig4", "fig5", "lqr") or "nominal" in sc.label:
            continue
        if case_name(sc) not in seen:  # Fig. 4 at 0 deg is Fig. 3's lam1 = 5 run
            seen.add(case_name(sc))
            out.append(sc)
    return out


def case_name(sc: Scenario) -> str:
    if sc.controller == "lqr":
        return "LQR"
    if sc.controller == "smc1":
        return f"SMC1 lam1={sc.gains['lam1']:g} {sc.alpha_deg:+g}deg"
    return f"SMC2 {sc.alpha_deg:+g}deg"


@dataclass
class Cell:
    """One case under one reading: the run without disturbances and the seeds with them."""

    off: Metrics
    paper: list[Metrics]

    @property
    def up(self) -> int:
        return sum(m.status == "completed" for m in self.paper)

    def text(self) -> str:
        o = self.off
        first = f"up {o.final_dth_w:.2f}" if o.status == "completed" else f"falls {o.stop_time:.1f} s"
        falls = sorted(m.stop_time for m in self.paper if m.status != "completed")
        extra = f" (falls from {falls[0]:.1f} s)" if falls else ""
        return f"{first}; {self.up}/{len(self.paper)}{extra}"


@dataclass
class ReadingResult:
    reading: rdg.Reading
    cells: dict[str, Cell]  # case name -> cell
    slopes: list[SlopeResult]


def case_runs(rd: rdg.Reading, case: Scenario, seeds: Sequence[int] | None) -> list[Scenario]:
    """``case`` under ``rd``: without disturbances (``seeds`` None), or with the paper's over ``seeds``."""
    if seeds is None:
        return [rdg.apply(rd, case)]
    return [rdg.apply(rd, dataclasses.replace(case, disturbances="paper", dist_overrides={"seed": s})) for s in seeds]


def add_cells(cells: dict[str, Cell], case: str, off: Metrics | None, paper: Sequence[Metrics]) -> None:
    """Record a case's runs (the run without disturbances first, then those with them)."""
    if off is not None:
        cells[case] = Cell(off, [])
    cells[case].paper.extend(paper)


def slope_search(rd: rdg.Reading) -> Callable[[float], Scenario]:
    """SMC2 with the reading's controller model as the plant, no disturbances: a scenario of alpha (rad)
    (the paper's "physical parameters ... very close to those of the nominal system")."""
    body = {k: v for k, v in nominal_model(rdg.apply(rd, study_cases()[0])).as_dict().items() if k in ("m_b", "I_b")}
    base = slope_scenario("smc2", {**rd.plant, **body}, None, rd.nominal)
    return lambda a: rdg.apply(rd, base(a))


def readings_study(names: Sequence[str] | None = None, seeds: Sequence[int] = range(10), jobs: int | None = None,
                   slopes: bool = True, log: Log = print) -> list[ReadingResult]:
    """Every case of :func:`study_cases` under each reading, off and over ``seeds`` with the
    paper's disturbances; with ``slopes``, SMC2's maximum slope with the reading's controller
    model as the plant (the paper's "physical parameters very close to the nominal system")."""
    names = list(names or rdg.READINGS)
    cases = study_cases()
    scs, index = [], []
    for name in names:
        rd = rdg.get(name)
        for sc in cases:
            scs += case_runs(rd, sc, None) + case_runs(rd, sc, seeds)
            index += [(name, case_name(sc), seed) for seed in [None, *seeds]]
    log(f"  readings: {len(scs)} runs ({len({scenario_key(s) for s in scs})} distinct) of {cases[0].t_stop:g} s")
    ms = run_many(scs, jobs)
    cells: dict[str, dict[str, Cell]] = {n: {} for n in names}
    for (name, case, seed), m in zip(index, ms):
        add_cells(cells[name], case, m if seed is None else None, [] if seed is None else [m])
    slope_res: dict[str, list[SlopeResult]] = {n: [] for n in names}
    if slopes:
        searches = {(name, d): slope_search(rdg.get(name)) for name in names for d in (+1, -1)}
        for r in slope_limits(searches, jobs):
            slope_res[r.name].append(r)
        log(f"  readings: SMC2 maximum slope for {len(names)} readings")
    return [ReadingResult(rdg.get(n), cells[n], slope_res[n]) for n in names]


@dataclass
class Verdict:
    claim: str
    holds: bool
    measured: str
    key: str = ""  # the claim's short name (CLAIM_WORDS)
    margin: float = math.nan  # signed distance to the threshold in the claim's unit (< 0: missed; -inf: a run fell)


ERR_SMALL = 0.01 * REF  # "very small" steady error: 1 % of dth_w*
ERR_LARGE = 0.05  # rad/s: a steady error that is there
SLOPE_ABOUT = (45.0, 5.0)  # deg: "about 45" = the tracking limit within 5 deg of 45

CLAIM_WORDS = {
    "up": ("Section V-A/B: 'The system is asymptotically stable, even when there are parameter uncertainties and "
           "external disturbances'; 'In all cases, the system was stabilized'; 'In all the three cases, the MWIP "
           "system is asymptotical stable'", "no fall within 20 s, every SMC case of Figs. 3-5, without "
           "disturbances and on every seed with them"),
    "fig3": ("Section V-A: 'steady tracking errors are inevitable in both cases. Note that the steady tracking "
             "error can be remarkably reduced by selecting smaller coefficient lam1'",
             f"|e| > {ERR_LARGE:g} rad/s for lam1 = 5 and 15, same sign, |e(5)| < |e(15)| (no disturbances)"),
    "fig4": ("Section V-A: 'there are unavoidable steady tracking errors in all the three cases'",
             f"SMC1 (lam1 = 5) up with |e| > {ERR_LARGE:g} rad/s on 0, +5 and -5 deg (no disturbances)"),
    "fig5": ("Section V-B: 'asymptotical stable with very small steady tracking error'",
             f"SMC2 up with |e| < {ERR_SMALL:g} rad/s (1 % of dth_w*) on 0, +5 and -5 deg, without disturbances "
             "and on every seed"),
    "overshoot": ("Section V-B: 'overshoot occurred in all the three cases shown by Fig. 5' (SMC1's Fig. 3-4 "
                  "curves approach from below)", "max dth_w - final, SMC2 > SMC1 (lam1 = 5), flat, no disturbances"),
    "slope": ("Section V-B: 'If the physical parameters of an MWIP system are very close to those of the nominal "
              "system, then the maximum slope that we achieved in the simulation is about 45 deg'",
              f"SMC2's tracking limit (both directions, the lower) within {SLOPE_ABOUT[1]:g} deg of "
              f"{SLOPE_ABOUT[0]:g} deg, the controllers' model as the plant, no disturbances, "
              f"{SLOPE_T_STOP:g} s runs"),
    "lqr": ("Section V: 'A linear-quadratic regulator controller designed by linearizing nominal system was found "
            "that cannot stabilize the actual system'", "the LQR on the actual plant falls within 20 s, without "
            "disturbances and on every seed"),
}
"""Each claim of Section V: the paper's words, and the threshold the predicate reads them as."""


def verdicts(rr: ReadingResult) -> list[Verdict]:
    """Section V's qualitative claims judged on one reading's runs (rules in the claim text and
    :data:`CLAIM_WORDS`); a claim whose cases were not run is left out."""
    c = rr.cells
    out: list[Verdict] = []
    for key, judge in JUDGES.items():
        try:
            v = judge(c, rr.slopes)
        except KeyError:
            continue
        if v is not None:
            v.key = key
            out.append(v)
    return out


def _fell(ms: Sequence[Metrics]) -> bool:
    return any(m.status != "completed" for m in ms)


def _v_up(c: dict[str, Cell], _s) -> Verdict:
    smc = [k for k in c if k != "LQR"]
    n_all = sum(1 + len(c[k].paper) for k in smc)
    n_up = sum((c[k].off.status == "completed") + c[k].up for k in smc)
    return Verdict("stays up (every SMC case of Figs. 3-5, off and every seed)", n_up == n_all, f"{n_up}/{n_all} up",
                   margin=n_up / n_all - 1.0)


def _v_fig3(c: dict[str, Cell], _s) -> Verdict:
    e5, e15 = c["SMC1 lam1=5 +0deg"].off, c["SMC1 lam1=15 +0deg"].off
    ok = all(m.status == "completed" and abs(m.steady_error) > ERR_LARGE for m in (e5, e15))
    a, b = abs(e5.steady_error), abs(e15.steady_error)
    margin = -math.inf if _fell((e5, e15)) else min(a - ERR_LARGE, b - ERR_LARGE, b - a,
                                                    math.inf if e5.steady_error * e15.steady_error > 0 else -min(a, b))
    return Verdict("SMC1 steady error, same sign for lam1 = 5 and 15 and smaller for lam1 = 5 (Fig. 3, off)",
                   ok and e5.steady_error * e15.steady_error > 0 and abs(e5.steady_error) < abs(e15.steady_error),
                   f"{_e(e5)} / {_e(e15)}", margin=margin)


def _v_fig4(c: dict[str, Cell], _s) -> Verdict:
    s1 = [c[f"SMC1 lam1=5 {d:+g}deg"].off for d in (0.0, 5.0, -5.0)]
    return Verdict(f"SMC1 steady error > {ERR_LARGE:g} rad/s on 0, +5, -5 deg (Fig. 4, off)",
                   all(m.status == "completed" and abs(m.steady_error) > ERR_LARGE for m in s1),
                   " / ".join(_e(m) for m in s1),
                   margin=-math.inf if _fell(s1) else min(abs(m.steady_error) for m in s1) - ERR_LARGE)


def _v_fig5(c: dict[str, Cell], _s) -> Verdict:
    runs2 = [m for d in (0.0, 5.0, -5.0) for m in [c[f"SMC2 {d:+g}deg"].off, *c[f"SMC2 {d:+g}deg"].paper]]
    worst = max((abs(m.steady_error) for m in runs2 if m.status == "completed"), default=math.nan)
    return Verdict(f"SMC2 error < {ERR_SMALL:g} rad/s on all slopes (Fig. 5, off and every seed)",
                   all(m.status == "completed" and abs(m.steady_error) < ERR_SMALL for m in runs2),
                   f"{sum(m.status == 'completed' for m in runs2)}/{len(runs2)} up, worst |e| {worst:.3f}",
                   margin=-math.inf if _fell(runs2) else ERR_SMALL - worst)


def _v_overshoot(c: dict[str, Cell], _s) -> Verdict:
    o1, o2 = c["SMC1 lam1=5 +0deg"].off, c["SMC2 +0deg"].off
    return Verdict("SMC2 overshoots more than SMC1 (flat, off)",
                   o1.status == o2.status == "completed" and o2.overshoot > o1.overshoot,
                   f"{o2.overshoot:.2f} vs {o1.overshoot:.2f} rad/s",
                   margin=-math.inf if _fell((o1, o2)) else o2.overshoot - o1.overshoot)


def slope_claim(limit_deg: float) -> tuple[bool, float]:
    """The 45-deg claim on SMC2's tracking limit (the lower of the two directions): (holds, margin in deg)."""
    centre, about = SLOPE_ABOUT
    return abs(limit_deg - centre) <= about, about - abs(limit_deg - centre)


def _v_slope(_c, slopes: list[SlopeResult]) -> Verdict | None:
    if not slopes:
        return None
    holds, margin = slope_claim(min(s.track_deg for s in slopes))
    return Verdict("SMC2 reaches about 45 deg (within 5 deg) near the nominal body", holds,
                   " / ".join(f"{'up' if s.direction > 0 else 'down'} {s.track_deg:.1f}" for s in slopes),
                   margin=margin)


def _v_lqr(c: dict[str, Cell], _s) -> Verdict:
    lq = c["LQR"]
    n_fall = (lq.off.status != "completed") + len(lq.paper) - lq.up
    return Verdict("the LQR fails on the actual system (off and every seed fall)", n_fall == 1 + len(lq.paper),
                   f"{n_fall}/{1 + len(lq.paper)} fall", margin=n_fall / (1 + len(lq.paper)) - 1.0)


JUDGES = {"up": _v_up, "fig3": _v_fig3, "fig4": _v_fig4, "fig5": _v_fig5, "overshoot": _v_overshoot,
          "slope": _v_slope, "lqr": _v_lqr}
"""The seven claims, in the report's order (keys of :data:`CLAIM_WORDS`)."""


def _e(m: Metrics) -> str:
    return f"{m.steady_error:+.2f}" if m.status == "completed" else f"falls {m.stop_time:.1f} s"


# --- causal test of the theorems' assumptions -----------------------------------------------

MARGIN = 1.1  # raised bounds: 10 % above the measured maxima
BETA_MAX = 0.99  # beta < 1 is required by k = -(...)/(1 - beta)


def honest_bounds(mon: Monitor) -> dict[str, float]:
    """beta above max |Delta| and F_gain such that F = F_gain |f^| >= max |f - f^|/|f^| |f^|,
    both from the monitor's measured values (10 % margin; beta capped below 1)."""
    return {"beta": min(BETA_MAX, MARGIN * mon.delta_max), "F_gain": MARGIN * mon.ferr_rel_max}


@dataclass
class CausalRow:
    scenario: Scenario
    original: Metrics
    bounds: dict[str, float]
    beta_only: Metrics
    both: Metrics
    rerun_monitor: Monitor | None  # along the run with both bounds raised


def _with_bounds(sc: Scenario, beta: float | None, F_gain: float | None) -> Scenario:
    bname = "beta1" if sc.controller == "smc1" else "beta2"
    gains = dict(sc.gains)
    if beta is not None:
        gains[bname] = beta
    if F_gain is not None:
        gains["F_gain"] = F_gain
    return dataclasses.replace(sc, gains=gains)


def causal_test(runs: Sequence[tuple[Scenario, Metrics, Monitor | None]], log: Log = print) -> list[CausalRow]:
    """Rerun each SMC case that fell with beta, then beta and F, raised to the monitor's values."""
    out = []
    for sc, m, mon in runs:
        if mon is None or m.status == "completed":
            continue
        b = honest_bounds(mon)
        a_sc = _with_bounds(sc, b["beta"], None)
        c_sc = _with_bounds(sc, b["beta"], b["F_gain"])
        a, res_c = metrics(run_scenario(a_sc, "reference")), run_scenario(c_sc, "reference")
        c = metrics(res_c)
        out.append(CausalRow(sc, m, b, a, c, monitor(c_sc, res_c, c)))
        log(f"  causal test {sc.key}: beta {b['beta']:.3g} -> {a.status}; + F_gain {b['F_gain']:.3g} -> {c.status}")
    return out


def surface_report(sc: Scenario) -> list[tuple[str, list[Condition] | str]]:
    """(22) at x_bar* (21) and at x* (4) for SMC1; (42) at x* for SMC2 (its equilibrium is x*).

    Evaluated with the run's realised plant; a missing equilibrium is reported as text."""
    p = realized_plant(sc)
    out: list[tuple[str, list[Condition] | str]] = []
    try:
        xs = x_star(p, REF)
    except NoEquilibrium as e:
        xs = str(e)
    if sc.controller == "smc1":
        g = SMC1Params(**sc.gains)
        try:
            out.append(("x_bar*", theorem2_conditions(p, g, x_bar_star_smc1(p, nominal_model(sc), g, REF))))
        except NoEquilibrium as e:
            out.append(("x_bar*", str(e)))
        out.append(("x*", xs if isinstance(xs, str) else theorem2_conditions(p, g, xs)))
    elif sc.controller == "smc2":
        out.append(("x*", xs if isinstance(xs, str) else theorem4_conditions(p, SMC2Params(**sc.gains), xs)))
    return out


def surface_text(rows: list[tuple[str, list[Condition] | str]]) -> str:
    parts = []
    for where, conds in rows:
        if isinstance(conds, str):
            parts.append(f"at {where}: no equilibrium")
        else:
            bad = [c.name for c in conds if not c.holds]
            parts.append(f"at {where}: " + ("hold" if not bad else "FAIL " + ", ".join(bad)))
    return "; ".join(parts)


# --- LQR weights ------------------------------------------------------------------------------

LQR_GRID = {"q_th_b": (1.0, 10.0, 100.0, 1000.0), "q_dth_w": (0.1, 1.0, 10.0, 100.0),
            "r_tau": (1e-3, 1e-2, 1e-1, 1.0)}


@dataclass
class LQRPoint:
    weights: dict[str, float]
    off: Metrics
    paper: Metrics  # seed 0


def lqr_sweep(reading: str = rdg.DEFAULT, jobs: int | None = None, grid: dict | None = None) -> list[LQRPoint]:
    """The LQR on the actual plant (under ``reading``) for every weight combination of ``grid``."""
    grid = grid or LQR_GRID
    names = list(grid)
    combos = [dict(zip(names, v)) for v in itertools.product(*(grid[n] for n in names))]
    scs = []
    for w in combos:
        for d in ("off", "paper"):
            scs.append(rdg.apply(reading, Scenario("lqr", "lqr", "LQR", "lqr", w, {}, d, dist_overrides={})))
    ms = run_many(scs, jobs)
    return [LQRPoint(w, ms[2 * i], ms[2 * i + 1]) for i, w in enumerate(combos)]


def lqr_fail_share(points: list[LQRPoint]) -> tuple[int, int, int]:
    """(weights that fall without disturbances, that fall with them (seed 0), all weights)."""
    return (sum(p.off.status != "completed" for p in points), sum(p.paper.status != "completed" for p in points),
            len(points))


def score(rr: ReadingResult) -> tuple[int, int]:
    """(claims that hold, claims judged) of one reading."""
    v = verdicts(rr)
    return sum(x.holds for x in v), len(v)


def best_reading(results: Sequence[ReadingResult]) -> ReadingResult:
    """The reading whose runs reproduce the most claims (the first listed on a tie)."""
    return max(results, key=lambda r: score(r)[0])
