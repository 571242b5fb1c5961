"""``mwip-fmi reproduce``: the paper's Section V through the FMUs, with a claims report.

Runs every scenario of :mod:`mwip_fmi.core.scenarios` under one reading of the paper
(:mod:`mwip_fmi.core.readings`, default ``printed``), the assumption monitor, the causal test,
the maximum-slope search and the LQR weight sweep (:mod:`mwip_fmi.studies.study`); with
``--readings`` also the readings study.  It writes figures (PNG), animations (GIF) and
``REPORT.md`` (:mod:`mwip_fmi.report.markdown`) whose every number is computed from the runs.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..core import readings as rdg
from ..core.controllers import SMC1
from ..core.equilibria import NoEquilibrium, closed_loop_equilibrium, x_bar_star_smc1
from ..core.params import SPECS, ParameterError, SMC1Params
from ..core.scenarios import FIGURES, REF, Scenario, paper_scenarios
from ..studies import study
from ..studies.engine import FMU_FAMILIES, run_scenario
from ..studies.monitor import metrics, monitor, nominal_model, realized_plant
from ..studies.progress import Progress
from .prebuild import check_build
from .records import Claim, Outputs, Run


def run_all(scenarios: list[Scenario], engine: str = "fmu", log: Callable[[str], None] = print,
            done: Callable[[], None] = lambda: None, fmus: str = "standalone") -> dict[str, Run]:
    """Run every scenario (``fmus``: the FMU family of the ``"fmu"`` engine), with its metrics and monitor."""
    runs = {}
    for sc in scenarios:
        t0 = time.perf_counter()
        res = run_scenario(sc, engine, fmus=fmus)
        m = metrics(res)
        runs[sc.key] = Run(sc, res, m, monitor(sc, res, m))
        log(f"  {sc.key:<44} {res.status:<9} t = {res.stop_time:5.2f} s  ({time.perf_counter() - t0:.1f} s)")
        done()
    return runs


STAGE_SECONDS = {"scenario": 0.1, "scenario_fast": 0.005, "causal": 15.0, "slopes": 20.0, "lqr": 25.0,
                 "readings": 420.0, "maps": 40.0, "figures": 10.0, "gifs": 12.0, "feasibility": 300.0}
"""What each part of `reproduce` takes on 2 cores (s; "scenario": per simulated second of a run through
the pythonfmu FMUs or in process, "scenario_fast": through the standalone FMUs),
the weights of its overall progress: the time left is an estimate from them and the time so far."""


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


def phi_bound(p, gains: SMC1Params, x1_bar: float) -> float:
    """How far dth_w may sit from (21) inside the boundary layer |s| <= phi: at a steady state
    G_b sin x1 = D_w x2 + Mt ties dx1 = D_w dx2 / (G_b cos x1), so |s| <= phi bounds
    |dx2| <= phi / (lam2 + lam1 D_w / (G_b cos x1))."""
    return gains.phi / (gains.lam2 + gains.lam1 * p.D_w / (p.G_b * math.cos(x1_bar)))


DISTANCE_SPREAD = 0.05  # Figs. 6-7: "differs" = spread of the 20 s distances > 5 % of their mean


def _spread(rs: list[Run]) -> tuple[float, str]:
    d = [r.metrics.final_distance for r in rs]
    text = ", ".join(f"{r.scenario.alpha_deg:+g} deg {x:.1f} m" + ("" if r.metrics.status == "completed" else
                                                                   " (fell)") for r, x in zip(rs, d))
    return (max(d) - min(d)) / max(1e-9, float(np.mean(d))), text


def claims(runs: dict[str, Run], slopes: list[study.SlopeResult],
           lqr_points: list[study.LQRPoint] | None = None) -> list[Claim]:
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
    la, lb = (next(r for r in runs.values() if r.scenario.figure == "steady" and r.scenario.gains.get("lam1") == x)
              for x in (5.0, 15.0))
    long_errs = [r.metrics.steady_error for r in (la, lb)]
    out.append(Claim("SMC1 leaves a steady velocity error", "Fig. 3: dth_w settles away from 7 rad/s",
                     f"error at 20 s: {_err(a0)} (lam1 = 5), {_err(b0)} rad/s (lam1 = 15); "
                     f"at {la.scenario.t_stop:g} s: {_err(la)}, {_err(lb)} rad/s (no disturbances)",
                     all(r.metrics.settled for r in (la, lb)) and min(abs(e) for e in long_errs) > 0.05,
                     _settings(a0, b0)))
    rows = []
    holds = True
    for r in (la, lb):
        gains = SMC1Params(**r.scenario.gains)
        p, nom = realized_plant(r.scenario), nominal_model(r.scenario)
        try:
            xb = x_bar_star_smc1(p, nom, gains, REF)
        except NoEquilibrium:
            rows.append(f"lam1 = {gains.lam1:g}: (21) has no solution")
            holds = False
            continue
        try:
            xe = closed_loop_equilibrium(p, SMC1(gains, nom), REF, guess=xb)
        except NoEquilibrium:
            xe = (math.nan, math.nan, 0.0)  # reported as nan; the claim rests on (21) itself
        bound = phi_bound(p, gains, xb[0])
        ok = r.metrics.settled and abs(r.metrics.final_dth_w - xb[1]) <= bound
        holds = holds and ok
        rows.append(f"lam1 = {gains.lam1:g}: run {r.metrics.final_dth_w:.4f}, (21) {xb[1]:.4f}, "
                    f"with boundary layer {xe[1]:.4f} rad/s (|run - (21)| <= phi-bound {bound:.3f})")
    out.append(Claim("The steady state of SMC1 is the equilibrium (21)", "Eq. (21), Section III-B",
                     "; ".join(rows), holds, _settings(la, lb) + f"; {la.scenario.t_stop:g} s runs"))
    fine = all(r.metrics.status == "completed" for r in (a0, b0))
    out.append(Claim("Smaller lam1 gives a smaller steady error", "Fig. 3",
                     f"|error| {abs(errs[0]):.3f} (lam1 = 5) vs {abs(errs[1]):.3f} rad/s (lam1 = 15)",
                     fine and abs(errs[0]) < abs(errs[1]), _settings(a0, b0)))
    ts = [r.metrics.settling_time for r in (a0, b0)]
    out.append(Claim("Smaller lam1 gives faster convergence", "Fig. 3",
                     f"2 % settling time {ts[0]:.2f} s (lam1 = 5) vs {ts[1]:.2f} s (lam1 = 15)",
                     fine and ts[0] < ts[1], _settings(a0, b0)))
    pk = [r.metrics.peak_th_b for r in (a0, b0)]
    out.append(Claim("Smaller lam1 gives a higher peak body inclination", "Fig. 3",
                     f"transient peak |th_b| {pk[0]:.3f} rad (lam1 = 5) vs {pk[1]:.3f} rad (lam1 = 15)",
                     fine and pk[0] > pk[1], _settings(a0, b0) + "; peak after th_b first crosses zero"))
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
    c0 = g("fig4", "SMC1 alpha = +0 deg", "off")
    for dist, text in (("off", "without disturbances"), ("paper", "with the paper's disturbances")):
        rs = [g("fig5", f"SMC2 alpha = {d:+g} deg", dist) for d in (0.0, 5.0, -5.0)]
        ok = all(r.metrics.status == "completed" and abs(r.metrics.steady_error) < 0.01 * REF for r in rs)
        bad = [r for r in rs if r.metrics.status != "completed"]
        out.append(Claim(f"SMC2 removes the steady error ({text})", "Fig. 5, Section IV",
                         "; ".join(f"{r.scenario.alpha_deg:+g} deg: " + (f"error {r.metrics.steady_error:+.4f} rad/s"
                                   if r.metrics.status == "completed" else _outcome(r)) for r in rs),
                         ok, _settings(*rs) + "; 'very small' = below 1 % of dth_w* at 20 s",
                         explain(bad[0]) if bad else ""))
    s0 = g("fig5", "SMC2 alpha = +0 deg", "off")
    out.append(Claim("SMC2 has more overshoot than SMC1", "Figs. 4-5",
                     f"dth_w overshoot {s0.metrics.overshoot:.3f} (SMC2) vs {c0.metrics.overshoot:.3f} rad/s "
                     f"(SMC1); transient peak |th_b| {s0.metrics.peak_th_b:.3f} vs {c0.metrics.peak_th_b:.3f} rad",
                     s0.metrics.overshoot > c0.metrics.overshoot, "flat ground, no disturbances"))
    r1 = [g("fig4", f"SMC1 alpha = {d:+g} deg", "paper") for d in (0.0, 5.0, -5.0)]
    r2 = [g("fig5", f"SMC2 alpha = {d:+g} deg", "paper") for d in (0.0, 5.0, -5.0)]
    (sp1, t1), (sp2, t2) = _spread(r1), _spread(r2)
    all_up = all(r.metrics.status == "completed" for r in r1 + r2)
    out.append(Claim("SMC1's distance at 20 s differs by slope, SMC2's is similar", "Figs. 6-7",
                     f"SMC1: {t1} (spread {100 * sp1:.0f} %); SMC2: {t2} (spread {100 * sp2:.0f} %)",
                     all_up and sp1 > DISTANCE_SPREAD > sp2,
                     f"paper disturbances; 'differs' = spread (max - min) / mean > {100 * DISTANCE_SPREAD:g} %, "
                     "'similar' = below; a run that fell fails the claim"))
    nom = [s for s in slopes if s.name == "smc2 nominal"]
    if nom:
        worst = min(s.track_deg for s in nom)
        act = [s for s in slopes if s.name == "smc2 actual"]
        lim = lambda ss: "; ".join(f"{'up' if s.direction > 0 else 'down'} {s.up_deg:.1f} / {s.track_deg:.1f} deg"  # noqa: E731
                                   for s in ss)
        out.append(Claim("About 45 deg is reachable with SMC2 near the nominal parameters", "Section V-B",
                         f"stays up / tracks: nominal body {lim(nom)}; actual body {lim(act)}",
                         abs(worst - 45.0) <= 5.0, "SMC2 paper gains, the controllers' model as the plant; "
                         "'about 45' = the tracking limit within 5 deg of 45; " + study.SLOPE_RULE))
    lq = [g("lqr", "LQR, actual plant", d) for d in ("paper", "off")]
    lqn = g("lqr", "LQR, nominal plant", "off")
    q = {k: SPECS[k].default for k in ("q_th_b", "q_dth_w", "q_dth_b", "r_tau")}
    falls = all(r.metrics.status != "completed" for r in lq)
    measured = (f"actual plant: paper disturbances {_outcome(lq[0])}, none {_outcome(lq[1])}; "
                f"nominal plant: {_outcome(lqn)}")
    holds: bool | None = falls
    if lqr_points:
        f_off, f_paper, n = study.lqr_fail_share(lqr_points)
        measured += (f"; weight sweep: falls for {f_off}/{n} weights without disturbances, "
                     f"{f_paper}/{n} with them (seed 0)")
        holds = f_off == n and f_paper == n
    out.append(Claim("An LQR designed on the nominal linearisation cannot stabilise the actual system",
                     "Section V (no Q, R given)", measured, holds,
                     "LQR Q = diag({q_th_b:g}, {q_dth_w:g}, {q_dth_b:g}), R = {r_tau:g} (our choice)".format(**q)
                     + ("; holds = falls for every weight of the sweep" if lqr_points else ""),
                     "note: the paper gives no weights; the sweep's share of failing weights is the verdict "
                     "(the assumption monitor concerns the SMCs only)"))
    return out


def _err(r: Run) -> str:
    return f"{r.metrics.steady_error:+.3f}" if r.metrics.status == "completed" else "n/a (fell)"


def summary_table(cl: list[Claim], width: int = 64) -> str:
    """The claims as printed on the console: the measured text wrapped, not cut."""
    import textwrap

    cw = max(len(c.claim) for c in cl)
    lines = [f"{'claim'.ljust(cw)}  holds  measured (full text and reasons: REPORT.md)"]
    for c in cl:
        mark = "yes" if c.holds else "NO" if c.holds is False else "n/a"
        wrapped = textwrap.wrap(c.measured, width) or [""]
        lines.append(f"{c.claim.ljust(cw)}  {mark:<5}  {wrapped[0]}")
        lines += [f"{'':{cw}}         {w}" for w in wrapped[1:]]
    return "\n".join(lines)


def slope_searches(reading: str) -> dict[tuple[str, int], Callable[[float], Scenario]]:
    """SMC2 and SMC1 with the reading's controller model and its actual plant as the body, both ways."""
    rd = rdg.get(reading)
    model = nominal_model(rdg.apply(rd, Scenario("x", "x", "x", "smc2")))
    bodies = {"nominal": {"m_b": model.m_b, "I_b": model.I_b}, "actual": {}}
    out = {}
    for ctrl in ("smc2", "smc1"):
        gains = {"lam1": 5.0} if ctrl == "smc1" else {}
        for body, plant in bodies.items():
            for d in (+1, -1):
                base = study.slope_scenario(ctrl, plant, gains)
                out[(f"{ctrl} {body}", d)] = (lambda a, b=base: rdg.apply(rd, b(a)))
    return out


def slope_engine() -> str:
    """The engine of the slope searches: the batch engine with its compiled step (numba, the batch
    extra), whose runs equal the reference engine's bit for bit; else the reference engine (the
    batch engine's numpy stepper costs more than it for rounds of a few runs)."""
    from ..studies.kernel import numba_available

    return "batch" if numba_available() else "reference"


def reproduce(out: str | Path = "out/reproduce", engine: str = "fmu", slopes: bool = True, gifs: bool = True,
              gain_overrides: dict | None = None, reading: str = rdg.DEFAULT, readings: bool = False,
              lqr_sweep: bool = True, seeds: int = 10, jobs: int | None = None,
              log: Callable[[str], None] = print, maps: bool = False,
              progress: bool | None = False, fmus: str = "standalone", feasibility: bool = False
              ) -> tuple[list[Claim], Path]:
    """Run the study, write figures, GIFs and REPORT.md into ``out``; return the claims.

    ``fmus``: the FMU family of the ``"fmu"`` engine: ``standalone`` (the C FMUs, stepped by the
    master's C loop; the default) or ``pythonfmu`` (the same numbers bit for bit, slower).
    ``feasibility``: also the default feasibility search (:mod:`mwip_fmi.studies.feasibility`), its
    section at the end of REPORT.md.
    ``progress``: None = an overall bar with the time left on a terminal, else a line every few
    seconds (the CLI's choice); False = none."""
    t0 = time.perf_counter()
    rdg.get(reading)
    if fmus not in FMU_FAMILIES:
        raise ParameterError(f"--fmus {fmus!r}: choose one of {', '.join(FMU_FAMILIES)}")
    if seeds < 1:
        raise ParameterError(f"--seeds {seeds}: at least one seed is needed")
    if jobs is not None and jobs < 1:
        raise ParameterError(f"--jobs {jobs}: at least one worker process is needed")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = [rdg.apply(reading, sc) for sc in paper_scenarios(gain_overrides)]
    w = STAGE_SECONDS
    per_second = w["scenario_fast"] if engine == "fmu" and fmus == "standalone" else w["scenario"]
    expected = (sum(sc.t_stop for sc in scenarios) * per_second + w["causal"] + slopes * w["slopes"]
                + lqr_sweep * w["lqr"] * (1 + readings) + readings * w["readings"] + maps * w["maps"]
                + w["figures"] + gifs * w["gifs"] + feasibility * w["feasibility"])
    bar = Progress(100, "%", "reproduce", enabled=progress)
    try:
        return _reproduce(out, engine, gifs, reading, readings, slopes, lqr_sweep, seeds, jobs,
                          bar.write if log is print else log, maps, scenarios, t0,
                          lambda seconds: bar.update(100.0 * seconds / expected), fmus, per_second, feasibility)
    finally:
        bar.close()


def _reproduce(out: Path, engine: str, gifs: bool, reading: str, readings: bool, slopes: bool, lqr_sweep: bool,
               seeds: int, jobs: int | None, log: Callable[[str], None], maps: bool, scenarios: list[Scenario],
               t0: float, advance: Callable[[float], None], fmus: str = "standalone",
               per_second: float = STAGE_SECONDS["scenario_fast"], feasibility: bool = False
               ) -> tuple[list[Claim], Path]:
    from .markdown import report_markdown, write_figures

    w = STAGE_SECONDS
    if engine == "fmu":
        check_build(fmus, {sc.controller for sc in scenarios})
    log(f"scenarios (reading '{reading}'" + (f", {fmus} FMUs):" if engine == "fmu" else "):"))
    pending = iter(scenarios)
    runs = run_all(scenarios, engine, log, done=lambda: advance(per_second * next(pending).t_stop), fmus=fmus)
    log("causal test of the theorems' assumptions:")
    causal = study.causal_test([(r.scenario, r.metrics, r.monitor) for r in runs.values()], log)
    advance(w["causal"])
    log("maximum slope:" if slopes else "maximum slope: skipped (--no-slopes)")
    sl = study.slope_limits(slope_searches(reading), jobs, engine=slope_engine()) if slopes else []
    advance(slopes * w["slopes"])
    for r in sl:
        log(f"  {r.name:<13} {'up' if r.direction > 0 else 'down':<4} stays up {r.up_deg:5.1f} deg, "
            f"tracks {r.track_deg:5.1f} deg ({r.runs} runs{'' if r.monotone else '; not monotone'})")
    lq = study.lqr_sweep(reading, jobs) if lqr_sweep else []
    advance(lqr_sweep * w["lqr"])
    if lq:
        log(f"LQR weight sweep: {len(lq)} weights, falls without/with disturbances: "
            f"{study.lqr_fail_share(lq)[0]}/{study.lqr_fail_share(lq)[1]}")
    rr: list[study.ReadingResult] = []
    lq_best: list[study.LQRPoint] = []
    if readings:
        log(f"readings study ({len(rdg.READINGS)} readings, {seeds} seeds):")
        rr = study.readings_study(seeds=range(seeds), jobs=jobs, slopes=slopes, log=log)
        advance(w["readings"])
        best = study.best_reading(rr)
        if lqr_sweep and best.reading.name != reading:
            lq_best = study.lqr_sweep(best.reading.name, jobs)
        advance(lqr_sweep * w["lqr"])
    figures, anims = write_figures(runs, out, gifs)
    advance(w["figures"] + gifs * w["gifs"])
    cl = claims(runs, sl, lq)
    o = Outputs(reading, engine, runs, cl, sl, causal, lq, lq_best, rr, figures, anims,
                time.perf_counter() - t0, fmus if engine == "fmu" else "")
    text = report_markdown(o)
    if maps:  # issue 15: one stability map per controller (batch engine, a sample checked through the FMUs)
        from ..studies.stability import report_section

        log("stability maps (batch engine):")
        text = text.rstrip("\n") + "\n" + "\n".join(report_section(out / "maps", out, log=log, jobs=jobs)) + "\n"
        advance(w["maps"])
    (out / "REPORT.md").write_text(text)
    if feasibility:  # issue 35: the default search over the open quantities, its own section
        from ..studies import feasibility as feas
        from . import feasibility as feas_report

        log("feasibility search (batch engine, a sample checked through the FMUs):")
        res = feas.run(out / "feasibility", jobs=jobs, progress=False, log=log, prepare_fmus=feas_report.prepare_fmus)
        if res.interrupted:
            raise KeyboardInterrupt
        feas_report.write(res, out / "REPORT.md")
        advance(w["feasibility"])
    return cl, out / "REPORT.md"


def _cli(args) -> int:
    cl, path = reproduce(args.out, engine=args.engine, fmus=args.fmus, slopes=not args.no_slopes, gifs=not args.no_gifs,
                         reading=args.reading, readings=args.readings, lqr_sweep=not args.no_lqr_sweep,
                         seeds=args.seeds, jobs=args.jobs, maps=not args.no_maps,
                         progress=False if args.no_progress else None, feasibility=args.feasibility)
    print()
    print(summary_table(cl))
    print(f"\nreport: {path}")
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="run the paper's study through the FMUs and write REPORT.md")
    p.add_argument("--out", default="out/reproduce", help="folder for REPORT.md, figures, GIFs (default: out/reproduce)")
    p.add_argument("--engine", choices=("fmu", "reference"), default="fmu",
                   help="engine of the Figs. 3-5 and LQR runs: fmu = FMU co-simulation (default); "
                        "reference = in-process core (same numbers, faster). The studies always run in process")
    p.add_argument("--fmus", choices=FMU_FAMILIES, default="standalone",
                   help="FMU family of the fmu engine: standalone = the C FMUs, stepped by the master's C loop "
                        "(default); pythonfmu = the Python FMUs (the same numbers bit for bit, slower)")
    p.add_argument("--reading", default=rdg.DEFAULT, choices=list(rdg.READINGS),
                   help="the reading of the paper to run the figures under (default: printed = Table II/III "
                        "as printed); see REPORT.md's readings section")
    p.add_argument("--readings", action="store_true",
                   help=f"also run the readings study: every case under all {len(rdg.READINGS)} readings, "
                        "off and over --seeds seeds (about 1300 runs of 20 s in process; minutes)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per case in the readings study (default 10)")
    p.add_argument("--jobs", type=int, help="worker processes of the studies (default: 2 or the core count)")
    p.add_argument("--no-slopes", action="store_true",
                   help="skip the maximum-slope searches (about 200 in-process runs of 40 s; also SMC2's "
                        "maximum slope in the readings study)")
    p.add_argument("--no-lqr-sweep", action="store_true", help="skip the LQR weight sweep (64 weights x 2 runs)")
    p.add_argument("--no-gifs", action="store_true", help="skip the animations (Figs. 6-7 GIFs)")
    p.add_argument("--no-progress", action="store_true",
                   help="no overall progress (default: a bar with the time left on a terminal, else a line every 5 s)")
    p.add_argument("--no-maps", action="store_true",
                   help="skip the stability maps (alpha x m_b per controller, ~250 runs of 20 s each, batch engine)")
    p.add_argument("--feasibility", action="store_true",
                   help="also the default feasibility search over the paper's open quantities (`mwip-fmi "
                        "feasibility`, a few minutes), its section at the end of REPORT.md")
    p.set_defaults(func=_cli)
