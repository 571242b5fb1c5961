"""``mwip-fmi reproduce``: the paper's Section V through the FMUs, with a claims report.

Runs every scenario of :mod:`mwip_fmi.scenarios`, the maximum-slope search and the
assumption monitor, then writes figures (PNG), animations (GIF) and ``REPORT.md``
whose every number is computed here from the runs.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .controllers import REGISTRY, SMC1
from .engine import run_scenario
from .equilibria import NoEquilibrium, closed_loop_equilibrium, x_bar_star_smc1
from .monitor import Metrics, Monitor, metrics, monitor, realized_plant
from .params import NOMINAL, SMC1Params, SPECS
from .results import SimResult
from .scenarios import FIGURES, REF, Scenario, paper_scenarios
from .signals import plant as plant_column


@dataclass
class Run:
    scenario: Scenario
    result: SimResult
    metrics: Metrics
    monitor: Monitor | None


@dataclass
class Claim:
    claim: str
    paper: str
    measured: str
    holds: bool | None
    settings: str
    why: str = ""


@dataclass
class SlopeResult:
    controller: str
    body: str
    direction: int
    max_deg: float
    runs: int


def run_all(scenarios: list[Scenario], engine: str = "fmu", log: Callable[[str], None] = print) -> dict[str, Run]:
    runs = {}
    for sc in scenarios:
        t0 = time.perf_counter()
        res = run_scenario(sc, engine)
        m = metrics(res)
        runs[sc.key] = Run(sc, res, m, monitor(sc, res, m))
        log(f"  {sc.key:<44} {res.status:<9} t = {res.stop_time:5.2f} s  ({time.perf_counter() - t0:.1f} s)")
    return runs


SLOPE_T_STOP = 40.0  # s; near its limit SMC2 needs ~30 s to settle (at 45 deg: 0.07 rad/s drift in 35-40 s)
SLOPE_SETTLE = 0.1  # rad/s: ptp of dth_w over the last 5 s
SLOPE_TRACK = 0.5  # |dth_w - dth_w*| < 50 % of dth_w*: it climbs, not rolls back
SLOPE_RULE = (f"no disturbances, {SLOPE_T_STOP:g} s; 'holds' = stays up, dth_w varies < {SLOPE_SETTLE:g} rad/s "
              f"over the last 5 s and ends within {100 * SLOPE_TRACK:.0f} % of dth_w*; bisection to 0.5 deg")


def _stays_up(controller: str, body: str, alpha: float, engine: str) -> bool:
    plant = {"alpha": alpha}
    if body == "nominal":
        plant.update(m_b=NOMINAL.m_b, I_b=NOMINAL.I_b)
    sc = Scenario("slope", "slope", "slope", controller, {}, plant, "off", t_stop=SLOPE_T_STOP)
    res = run_scenario(sc, engine)
    if res.status != "completed":
        return False
    t, w = res["time"], res[plant_column("dth_w")]
    return float(np.ptp(w[t >= t[-1] - 5.0])) < SLOPE_SETTLE and abs(w[-1] - REF) < SLOPE_TRACK * REF


def max_slope(controller: str, body: str, direction: int, engine: str = "fmu", tol_deg: float = 0.5,
              hi_deg: float = 89.5) -> SlopeResult:
    """Largest |alpha| (deg) on one side at which the run stays up and settles, by bisection.

    Assumes the outcome is monotone in |alpha| over the bracket (reported, not proven).
    """
    runs = 1
    if not _stays_up(controller, body, 0.0, engine):
        return SlopeResult(controller, body, direction, 0.0, runs)
    lo, hi = 0.0, hi_deg
    while hi - lo > tol_deg:
        mid = 0.5 * (lo + hi)
        runs += 1
        if _stays_up(controller, body, direction * math.radians(mid), engine):
            lo = mid
        else:
            hi = mid
    return SlopeResult(controller, body, direction, lo, runs)


def slope_study(engine: str = "fmu", log: Callable[[str], None] = print) -> list[SlopeResult]:
    out = []
    for controller in ("smc2", "smc1"):
        for body in ("nominal", "actual"):
            for direction in (+1, -1):
                r = max_slope(controller, body, direction, engine)
                log(f"  max slope {controller} {body:<7} {'up' if direction > 0 else 'down':<4} "
                    f"{r.max_deg:5.1f} deg ({r.runs} runs)")
                out.append(r)
    return out


READINGS = ("paper", "bias", "off")
READING_TEXT = {"paper": "noise redrawn every 1 ms", "bias": "noise drawn once per run (a bias)",
                "off": "no disturbances"}


def readings_study(seeds: range = range(10), engine: str = "reference", jobs: int | None = None
                   ) -> dict[tuple[str, float, str], tuple[int, int]]:
    """Share of seeds that stay up for 20 s, per controller x slope x reading of Table III."""
    from .sweep import run_points

    cases = [("SMC1 lam1 = 5", "smc1", {"lam1": 5.0}), ("SMC2", "smc2", {})]
    keys, scs = [], []
    for label, ctrl, gains in cases:
        for deg in (0.0, 5.0, -5.0):
            for reading in READINGS:
                for seed in (seeds if reading != "off" else range(1)):  # 'off' is deterministic
                    keys.append((label, deg, reading))
                    scs.append(Scenario("reading", "reading", label, ctrl, gains, {"alpha": math.radians(deg)},
                                        reading, dist_overrides={"seed": seed}))
    out: dict[tuple[str, float, str], tuple[int, int]] = {}
    for i, outcome in run_points(scs, engine, jobs):
        up, n = out.get(keys[i], (0, 0))
        ok = isinstance(outcome, dict) and outcome["status"] == "completed"
        out[keys[i]] = (up + ok, n + 1)
    return out


# --- claims ---------------------------------------------------------------------------------

def _get(runs: dict[str, Run], figure: str, label: str, dist: str) -> Run:
    for r in runs.values():
        if r.scenario.figure == figure and r.scenario.label == label and r.scenario.disturbances == dist:
            return r
    raise KeyError((figure, label, dist))


def _outcome(r: Run) -> str:
    m = r.metrics
    if m.status != "completed":
        return f"falls at {m.stop_time:.2f} s"
    return f"up, dth_w -> {m.final_dth_w:.3f} rad/s"


def explain(r: Run) -> str:
    """Which assumption the monitor saw broken along this run, with numbers."""
    mon = r.monitor
    if mon is None:
        return ""
    eqs = "(12)" if r.scenario.controller == "smc1" else "(35)"
    eqd = "(13)" if r.scenario.controller == "smc1" else "(36)"
    parts = [f"|f - f^| > F on {100 * mon.f_violated:.0f} % of samples, median |f - f^| = "
             f"{mon.f_ratio_median:.3g} F (assumption {eqs})" if not mon.f_ok else f"|f - f^| <= F held {eqs}",
             f"max |Delta| = {mon.delta_max:.3g} {'>' if not mon.delta_ok else '<='} beta = {mon.beta:g} {eqd}",
             f"reaching condition (7) failed on {100 * mon.reach_violated:.0f} % of samples with |s| > phi"]
    if mon.surface:
        bad = [str(c) for c in mon.surface if not c.holds]
        parts.append("surface conditions at the reached equilibrium: " + ("; ".join(bad) if bad else "all hold"))
    return f"assumption monitor along '{r.scenario.label}' ({r.scenario.disturbances}): " + "; ".join(parts)


def _settings(*runs: Run) -> str:
    sc = runs[0].scenario
    gains = ", ".join(f"{k} = {v:g}" for k, v in sc.gains.items()) or "paper/default gains"
    return f"{sc.controller.upper()} ({gains}); disturbances {'/'.join(sorted({r.scenario.disturbances for r in runs}))}"


def claims(runs: dict[str, Run], slopes: list[SlopeResult]) -> list[Claim]:
    out: list[Claim] = []
    g = lambda fig, label, dist: _get(runs, fig, label, dist)  # noqa: E731
    l5, l15 = "SMC1 lam1 = 5", "SMC1 lam1 = 15"
    # Fig. 3 -------------------------------------------------------------------------------
    a, b = g("fig3", l5, "paper"), g("fig3", l15, "paper")
    up = [r.metrics.status == "completed" for r in (a, b)]
    out.append(Claim("SMC1 keeps the body up despite uncertainty and disturbance", "Fig. 3: stable for lam1 = 5 and 15",
                     f"lam1 = 5: {_outcome(a)}; lam1 = 15: {_outcome(b)}", all(up), _settings(a, b),
                     "" if all(up) else explain(a if not up[0] else b)))
    a0, b0 = g("fig3", l5, "off"), g("fig3", l15, "off")
    errs = [r.metrics.steady_error for r in (a0, b0)]
    la, lb = (g("steady", f"{x}, 100 s", "off") for x in (l5, l15))
    long_errs = [r.metrics.steady_error for r in (la, lb)]
    out.append(Claim("SMC1 leaves a steady velocity error", "Fig. 3: dth_w settles away from 7 rad/s",
                     f"error at 20 s: {errs[0]:+.3f} (lam1 = 5), {errs[1]:+.3f} rad/s (lam1 = 15); "
                     f"at 100 s: {long_errs[0]:+.3f}, {long_errs[1]:+.3f} rad/s (no disturbances)",
                     all(r.metrics.settled for r in (la, lb)) and min(abs(e) for e in long_errs) > 0.05,
                     _settings(a0, b0)))
    rows = []
    holds = True
    for r in (la, lb):
        gains = SMC1Params(**r.scenario.gains)
        p = realized_plant(r.scenario)
        xb = x_bar_star_smc1(p, NOMINAL, gains, REF)
        try:
            xe = closed_loop_equilibrium(p, SMC1(gains), REF, guess=xb)
        except NoEquilibrium:
            xe = (math.nan, math.nan, 0.0)  # reported as nan; the claim rests on (21) itself
        bound = gains.phi / (gains.lam2 + gains.lam1 * p.D_w / (p.G_b * math.cos(xb[0])))
        ok = r.metrics.settled and abs(r.metrics.final_dth_w - xb[1]) <= bound
        holds = holds and ok
        rows.append(f"lam1 = {gains.lam1:g}: run {r.metrics.final_dth_w:.4f}, (21) {xb[1]:.4f}, "
                    f"with boundary layer {xe[1]:.4f} rad/s (|run - (21)| <= phi-bound {bound:.3f})")
    out.append(Claim("The steady state of SMC1 is the equilibrium (21)", "Eq. (21), Section III-B",
                     "; ".join(rows), holds, _settings(la, lb) + "; 100 s runs"))
    out.append(Claim("Smaller lam1 gives a smaller steady error", "Fig. 3",
                     f"|error| {abs(errs[0]):.3f} (lam1 = 5) vs {abs(errs[1]):.3f} rad/s (lam1 = 15)",
                     abs(errs[0]) < abs(errs[1]), _settings(a0, b0)))
    ts = [r.metrics.settling_time for r in (a0, b0)]
    out.append(Claim("Smaller lam1 gives faster convergence", "Fig. 3",
                     f"2 % settling time {ts[0]:.2f} s (lam1 = 5) vs {ts[1]:.2f} s (lam1 = 15)",
                     ts[0] < ts[1], _settings(a0, b0)))
    pk = [r.metrics.peak_th_b for r in (a0, b0)]
    out.append(Claim("Smaller lam1 gives a higher peak body inclination", "Fig. 3",
                     f"peak |th_b| {pk[0]:.3f} rad (lam1 = 5) vs {pk[1]:.3f} rad (lam1 = 15)", pk[0] > pk[1],
                     _settings(a0, b0)))
    # Fig. 4 / Fig. 5 -------------------------------------------------------------------------
    for fig, name, claim, want_error in (("fig4", "SMC1", "SMC1 is stable on slopes 0, +5, -5 deg with a steady error", True),
                                         ("fig5", "SMC2", "SMC2 is stable on slopes 0, +5, -5 deg", False)):
        for dist in ("paper", "off"):
            rs = [g(fig, f"{name} alpha = {d:+g} deg", dist) for d in (0.0, 5.0, -5.0)]
            ok = all(r.metrics.status == "completed" for r in rs)
            if want_error:
                ok = ok and all(abs(r.metrics.steady_error) > 0.05 for r in rs)
            bad = [r for r in rs if r.metrics.status != "completed"]
            out.append(Claim(claim + f" ({dist} disturbances)", FIGURES[fig],
                             "; ".join(f"{r.scenario.alpha_deg:+g} deg: {_outcome(r)}" for r in rs), ok,
                             _settings(*rs), explain(bad[0]) if bad else ""))
    s0, s0p, c0 = g("fig5", "SMC2 alpha = +0 deg", "off"), g("fig5", "SMC2 alpha = +0 deg", "paper"), \
        g("fig4", "SMC1 alpha = +0 deg", "off")
    out.append(Claim("SMC2 removes the steady error (very small error)", "Fig. 5, Section IV",
                     f"error {s0.metrics.steady_error:+.4f} rad/s at 20 s without disturbances "
                     f"({100 * abs(s0.metrics.steady_error) / REF:.2f} % of 7 rad/s); with them: {_outcome(s0p)}",
                     s0.metrics.settled and abs(s0.metrics.steady_error) < 0.01 * REF, _settings(s0, s0p)))
    out.append(Claim("SMC2 has more overshoot than SMC1", "Figs. 4-5",
                     f"dth_w overshoot {s0.metrics.overshoot:.3f} (SMC2) vs {c0.metrics.overshoot:.3f} rad/s "
                     f"(SMC1); peak |th_b| {s0.metrics.peak_th_b:.3f} vs {c0.metrics.peak_th_b:.3f} rad",
                     s0.metrics.overshoot > c0.metrics.overshoot, "flat ground, no disturbances"))
    nom = [s for s in slopes if s.controller == "smc2" and s.body == "nominal"]
    if nom:
        worst = min(s.max_deg for s in nom)
        out.append(Claim("About 45 deg is reachable with SMC2 near the nominal parameters", "Section V-B",
                         "; ".join(f"{'up' if s.direction > 0 else 'down'} {s.max_deg:.1f} deg" for s in nom)
                         + "; actual body: " + "; ".join(f"{'up' if s.direction > 0 else 'down'} {s.max_deg:.1f} deg"
                                                         for s in slopes if s.controller == "smc2" and s.body == "actual"),
                         abs(worst - 45.0) <= 5.0, "SMC2 paper gains, nominal body as the plant; " + SLOPE_RULE))
    lq = [g("lqr", "LQR, actual plant", d) for d in ("paper", "off")]
    lqn = g("lqr", "LQR, nominal plant", "off")
    q = {k: SPECS[k].default for k in ("q_th_b", "q_dth_w", "q_dth_b", "r_tau")}
    out.append(Claim("An LQR designed on the nominal linearisation cannot stabilise the actual system",
                     "Section V (no Q, R given)",
                     f"actual plant: paper disturbances {_outcome(lq[0])}, none {_outcome(lq[1])}; "
                     f"nominal plant: {_outcome(lqn)}",
                     all(r.metrics.status != "completed" for r in lq),
                     "LQR Q = diag({q_th_b:g}, {q_dth_w:g}, {q_dth_b:g}), R = {r_tau:g} (our choice)".format(**q),
                     "note: the paper gives no weights; with ours the LQR keeps the actual body up, with a "
                     "velocity error since it holds the nominal equilibrium torque (the assumption monitor "
                     "concerns the SMCs only)"))
    return out


# --- report ----------------------------------------------------------------------------------

def _mark(h: bool | None) -> str:
    return "n/a" if h is None else ("yes" if h else "**no**")


def report_markdown(runs: dict[str, Run], slopes: list[SlopeResult], cl: list[Claim], engine: str,
                    figures: dict[str, str], gifs: dict[str, str], slope_engine: str = "reference",
                    readings: dict | None = None) -> str:
    L = ["# Reproducing Huang et al. (2010), Section V, through the mwip-fmi FMUs", "",
         "Generated by `mwip-fmi reproduce` (every number below is computed from the runs; "
         f"engine: `{engine}` = {'plant and controller FMUs in the fmpy co-simulation master' if engine == 'fmu' else 'in-process reference simulator (equal to the FMU loop to 1e-9)'}).", "",
         "## Settings (the paper's open choices, as we chose them)", "",
         f"- g = {SPECS['g'].default} m/s^2; boundary layer phi = {SPECS['phi'].default} (sgn(s) -> sat(s/phi)).",
         "- Plant: RK4 with 1 substep per communication step h = 1 ms; controllers sampled every h, torque held "
         "over the step (zero-order hold), Gauss-Seidel coupling (no delay).",
         "- Table III 'covariance' read as the variance. D_w, D_b and the tau1 amplitude drawn once per run "
         "(D clipped at 0); tau1 applied on 15 s <= t < 16 s; measurement noise on th_b, dth_w, dth_b redrawn "
         "every 1 ms ('paper' runs); seed 0. 'off' runs: mean damping, no noise, no tau1.",
         "- LQR weights (the paper gives none): Q = diag({q_th_b:g}, {q_dth_w:g}, {q_dth_b:g}), R = {r_tau:g}."
         .format(**{k: SPECS[k].default for k in ("q_th_b", "q_dth_w", "q_dth_b", "r_tau")}),
         "- Horizon 0-20 s, x(0) = [-0.175, 0, 0], th_w(0) = 0, dth_w* = 7 rad/s.", "",
         "## Claims", "", "| claim from the paper | what the paper shows | what we measured | holds? | settings |",
         "|---|---|---|---|---|"]
    for c in cl:
        L.append(f"| {c.claim} | {c.paper} | {c.measured} | {_mark(c.holds)} | {c.settings} |")
    L += ["", "### Where a claim does not hold", ""]
    for c in cl:
        if c.holds is False:
            L.append(f"- **{c.claim}**: {c.measured}." + (f" {c.why[0].upper()}{c.why[1:]}." if c.why else ""))
    L += ["", "## Runs", "", "| scenario | outcome | steady error (rad/s) | settled | 2 % settling (s) | peak abs(th_b) (rad) |",
          "|---|---|---|---|---|---|"]
    for r in runs.values():
        m = r.metrics
        L.append(f"| {r.scenario.key} | {_outcome(r)} | {m.steady_error:+.4f} | {m.settled} | "
                 f"{m.settling_time:.2f} | {m.peak_th_b:.3f} |")
    L += ["", "## Baselines", "", "Every baseline of the controller registry, default gains "
          "(see `mwip_fmi/controllers/`), flat ground.", "",
          "| controller | plant body | disturbances | outcome | steady error (rad/s) | peak abs(th_b) (rad) |",
          "|---|---|---|---|---|---|"]
    for r in runs.values():
        if REGISTRY[r.scenario.controller].baseline and r.scenario.figure == r.scenario.controller:
            m = r.metrics
            L.append(f"| {r.scenario.controller.upper()} | {r.scenario.label.split(', ')[-1]} | "
                     f"{r.scenario.disturbances} | {_outcome(r)} | {m.steady_error:+.4f} | {m.peak_th_b:.3f} |")
    L += ["", "## Assumption monitor (worst value along each SMC run)", "",
          "Evaluated at the true state, actual plant (slope, realised damping) against the nominal model.", "",
          "| scenario | max abs(Delta) vs beta (13)/(36) | median abs(f - f^)/F (12)/(35) | share with abs(f - f^) > F | "
          "reaching (7) failed (share, abs(s) > phi) | surface (22)/(42) at the reached equilibrium |",
          "|---|---|---|---|---|---|"]
    for r in runs.values():
        mon = r.monitor
        if mon is None:
            continue
        surf = "n/a (not settled)" if not mon.surface else ("all hold" if mon.surface_ok else
                                                            "; ".join(str(c) for c in mon.surface if not c.holds))
        L.append(f"| {r.scenario.key} | {mon.delta_max:.3g} vs {mon.beta:g} | {mon.f_ratio_median:.3g} | "
                 f"{100 * mon.f_violated:.0f} % | {100 * mon.reach_violated:.0f} % | {surf} |")
    if slopes:
        L += ["", "## Maximum slope", "", SLOPE_RULE + ".", "",
              "| controller | plant body | direction | max abs(alpha) (deg) | runs |", "|---|---|---|---|---|"]
        for s in slopes:
            L.append(f"| {s.controller.upper()} | {s.body} | {'uphill' if s.direction > 0 else 'downhill'} | "
                     f"{s.max_deg:.1f} | {s.runs} |")
        L += ["", "The search assumes that the outcome is monotone in abs(alpha) between 0 and 89.5 deg; "
              f"it ran on the `{slope_engine}` engine (the FMU loop gives the same numbers to 1e-9, "
              "see tests/test_cosim.py; `--slope-engine fmu` runs it through the FMUs)."]
    if readings:
        L += ["", "## How the reading of Table III changes the outcome", "",
              "Share of seeds whose run stays up for 20 s (actual body; 'off' is one deterministic run).", "",
              "| controller | slope (deg) | " + " | ".join(READING_TEXT[r] for r in READINGS) + " |",
              "|---|---|" + "---|" * len(READINGS)]
        for label in sorted({k[0] for k in readings}):
            for deg in (0.0, 5.0, -5.0):
                cells = []
                for r in READINGS:
                    up, n = readings[(label, deg, r)]
                    cells.append(f"{up}/{n}")
                L.append(f"| {label} | {deg:+g} | " + " | ".join(cells) + " |")
    L += ["", "## Figures", ""]
    for name, path in figures.items():
        L.append(f"![{name}]({path})")
    for name, path in gifs.items():
        L.append(f"![{name}]({path})")
    return "\n".join(L) + "\n"


def summary_table(cl: list[Claim]) -> str:
    width = max(len(c.claim) for c in cl)
    lines = [f"{'claim'.ljust(width)}  holds  measured"]
    for c in cl:
        lines.append(f"{c.claim.ljust(width)}  {('yes' if c.holds else 'NO' if c.holds is False else 'n/a'):<5}  "
                     f"{c.measured[:110]}")
    return "\n".join(lines)


def reproduce(out: str | Path = "out/reproduce", engine: str = "fmu", slopes: bool = True, gifs: bool = True,
              slope_engine: str = "reference", gain_overrides: dict | None = None,
              log: Callable[[str], None] = print) -> tuple[list[Claim], Path]:
    """Run the study, write figures, GIFs and REPORT.md into ``out``; return the claims."""
    from .animate import animate_runs
    from .plots import plot_runs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if engine == "fmu":
        from .build import build_fmus, build_ssps

        if not (all(i.ok for i in build_fmus()) and all(i.ok for i in build_ssps())):
            raise RuntimeError("the FMUs or SSP archives do not validate; run `python build_fmu.py`")
    log("scenarios:")
    runs = run_all(paper_scenarios(gain_overrides), engine, log)
    log("maximum slope:" if slopes else "maximum slope: skipped")
    sl = slope_study(slope_engine, log) if slopes else []
    rd = readings_study(engine=slope_engine) if slopes else {}
    if rd:
        log(f"readings of Table III: {sum(n for _, n in rd.values())} runs")
    figures: dict[str, str] = {}
    for fig, title in FIGURES.items():
        for dist in ("paper", "off"):
            sel = [(r.scenario.label, r.result) for r in runs.values()
                   if r.scenario.figure == fig and r.scenario.disturbances == dist]
            name = f"{fig}_{dist}.png"
            plot_runs(sel, out / name, title=f"{title} ({dist} disturbances)", reference=REF)
            figures[f"{fig} ({dist})"] = name
    anims: dict[str, str] = {}
    if gifs:
        for fig, gif, ctrl in (("fig4", "fig6_smc1.gif", "SMC1"), ("fig5", "fig7_smc2.gif", "SMC2")):
            sel = [(r.scenario.label, r.scenario.plant.get("alpha", 0.0), r.result) for r in runs.values()
                   if r.scenario.figure == fig and r.scenario.disturbances == "paper"]
            animate_runs(sel, out / gif, title=f"{ctrl} on three slopes, paper disturbances")
            anims[gif] = gif
    cl = claims(runs, sl)
    (out / "REPORT.md").write_text(report_markdown(runs, sl, cl, engine, figures, anims, slope_engine, rd))
    return cl, out / "REPORT.md"


def _cli(args) -> int:
    cl, path = reproduce(args.out, engine=args.engine, slopes=not args.no_slopes, gifs=not args.no_gifs,
                         slope_engine=args.slope_engine)
    print()
    print(summary_table(cl))
    print(f"\nreport: {path}")
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="run the paper's study through the FMUs and write REPORT.md")
    p.add_argument("--out", default="out/reproduce", help="folder for REPORT.md, figures, GIFs")
    p.add_argument("--engine", choices=("fmu", "reference"), default="fmu",
                   help="fmu: FMU co-simulation (default); reference: in-process core (same numbers, faster)")
    p.add_argument("--no-slopes", action="store_true", help="skip the maximum-slope search")
    p.add_argument("--slope-engine", choices=("fmu", "reference"), default="reference",
                   help="engine of the maximum-slope search (72 runs of 40 s; default: reference)")
    p.add_argument("--no-gifs", action="store_true", help="skip the animations")
    p.set_defaults(func=_cli)

