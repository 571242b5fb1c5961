"""REPORT.md and the figures of ``mwip-fmi reproduce``: every number comes from the runs."""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import TYPE_CHECKING

from ..core import readings as rdg
from ..core.controllers import REGISTRY
from ..core.params import SPECS, SMC1Params
from ..core.scenarios import FIGURES, REF
from ..studies import study
from ..studies.monitor import PEAK_RULE, SETTLE_PTP, nominal_model, realized_plant

if TYPE_CHECKING:
    from .records import Outputs, Run


def _cell(text: str) -> str:
    """A table cell: |x| written abs(x) and any other pipe as '/', so the table keeps its columns."""
    return re.sub(r"\|([^|]+?)\|", r"abs(\1)", text).replace("|", "/")


def _mark(h: bool | None) -> str:
    return "n/a" if h is None else ("yes" if h else "**no**")


def _n(x: float, fmt: str = "+.4f") -> str:
    return "n/a" if not math.isfinite(x) else format(x, fmt)


def tables(reading: str) -> list[str]:
    """Tables I-III as used (the reading's plant and model in Table II, its Table III values)."""
    rd = rdg.get(reading)
    from ..core.params import ACTUAL, NOMINAL, DisturbanceParams

    plant, model = ACTUAL.replace(**rd.plant), NOMINAL.replace(**rd.nominal)
    d = DisturbanceParams().replace(**rd.dist)
    L = ["### Table I (exactly known)", "", "| m_w (kg) | I_w (kg m^2) | r (m) | l (m) | g (m/s^2, not printed) |",
         "|---|---|---|---|---|", f"| {plant.m_w:g} | {plant.I_w:g} | {plant.r:g} | {plant.l:g} | {plant.g:g} |", "",
         f"### Table II (uncertain body; reading '{reading}')", "", "| | m_b (kg) | I_b (kg m^2) | D_w (N m s/rad) |",
         "|---|---|---|---|", f"| actual system (the plant) | {plant.m_b:g} | {plant.I_b:.4g} | {plant.D_w:.4g} |",
         f"| nominal system (the controllers' model) | {model.m_b:g} | {model.I_b:.4g} | {model.D_w:.4g} |", "",
         "### Table III (Gaussian random variables, 'paper' runs)", "", "| variable | mean | variance |",
         "|---|---|---|", f"| D_w | {plant.D_w:.4g} | {d.D_w_var:.4g} |", f"| D_b | {plant.D_b:g} | {d.D_b_var:.4g} |",
         f"| noise on th_b, dth_w, dth_b (new draw every {d.noise_period:g} s) | 0 | {d.noise_var_th_b:g}, "
         f"{d.noise_var_dth_w:g}, {d.noise_var_dth_b:g} |",
         f"| tau1 on {d.tau1_t_on:g} s <= t < {d.tau1_t_off:g} s | {d.tau1_mean:g} | {d.tau1_var:g} |", ""]
    return L


def _claims(o: "Outputs") -> list[str]:
    L = ["## Claims", "", "| claim from the paper | what the paper shows | what we measured | holds? | settings |",
         "|---|---|---|---|---|"]
    for c in o.claims:
        L.append(f"| {_cell(c.claim)} | {_cell(c.paper)} | {_cell(c.measured)} | {_mark(c.holds)} | {_cell(c.settings)} |")
    L += ["", "How to read it: *phi-bound* is how far dth_w may sit from the ideal equilibrium (21) while s stays "
          "inside the boundary layer |s| <= phi: at a steady state G_b sin x1 = D_w x2 + Mt, so |s| <= phi allows "
          "|dx2| <= phi / (lam2 + lam1 D_w / (G_b cos x1)). *Transient peak* |th_b|: " + PEAK_RULE + ".", "",
          "### Where a claim does not hold", ""]
    for c in o.claims:
        if c.holds is False:
            L.append(f"- **{c.claim}**: {c.measured}." + (f" {c.why[0].upper()}{c.why[1:]}." if c.why else ""))
    return L


def _readings(o: "Outputs") -> list[str]:
    if not o.readings:
        return []
    rr = o.readings
    cases = list(rr[0].cells)
    n = len(rr[0].cells[cases[0]].paper)
    L = ["", "## Which reading of the paper reproduces Section V?", "",
         f"Every Figs. 3-5 case and the LQR on the actual plant, under each reading, once without disturbances and "
         f"over {n} seeds with them (20 s, in-process engine). A cell reads: outcome without disturbances (up with "
         f"the final dth_w in rad/s, or the fall time); seeds that stay up with the disturbances (and the earliest "
         f"fall).", "", "| reading | what it reads differently |", "|---|---|"]
    for r in rr:
        L.append(f"| `{r.reading.name}` | {r.reading.text} |")
    L += ["", "| reading | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    for r in rr:
        L.append(f"| `{r.reading.name}` | " + " | ".join(r.cells[c].text() for c in cases) + " |")
    verdicts = {r.reading.name: study.verdicts(r) for r in rr}
    names = [v.claim for v in verdicts[rr[0].reading.name]]
    L += ["", "### Claim by claim", "", "Each claim judged on the runs above (rules in the claim's wording; the maximum "
          "slope uses SMC2 with the reading's controller model as the plant, " + study.SLOPE_RULE + ").", "",
          "| reading | " + " | ".join(_cell(n) for n in names) + " | score |", "|---|" + "---|" * (len(names) + 1)]
    for r in rr:
        v = verdicts[r.reading.name]
        s, k = study.score(r)
        L.append(f"| `{r.reading.name}` | " + " | ".join(f"{'yes' if x.holds else '**no**'}: {_cell(x.measured)}" for x in v)
                 + f" | {s}/{k} |")
    best = study.best_reading(rr)
    s, k = study.score(best)
    tied = [r.reading.name for r in rr if study.score(r)[0] == s]
    printed = next((r for r in rr if r.reading.name == rdg.DEFAULT), None)
    L += ["", f"**The reading that reproduces the most claims: `{best.reading.name}` ({s}/{k})**"
          + (f"; tied: {', '.join(f'`{t}`' for t in tied if t != best.reading.name)}" if len(tied) > 1 else "")
          + (f". Table II/III as printed: {study.score(printed)[0]}/{k}." if printed else "."),
          f"Claims it still does not reproduce: "
          + ("; ".join(x.claim + f" ({x.measured})" for x in verdicts[best.reading.name] if not x.holds) or "none") + ".",
          f"Run the figures under it: `mwip-fmi reproduce --reading {best.reading.name}`; its parameter sets are "
          f"`resources/reading_{best.reading.name}_plant.ssv` / `_controller.ssv` in every SSP archive."]
    return L


def _causal(o: "Outputs") -> list[str]:
    L = ["", "## Causal test: the design rule with honest bounds", "",
         "Each SMC case that fell is rerun with the robustness bounds raised to what the assumption monitor measured "
         f"along it: beta = {study.MARGIN:g} x max |Delta| (capped at {study.BETA_MAX:g}, since k has 1/(1 - beta)), "
         f"and then also F_gain = {study.MARGIN:g} x max |f - f^| / |f^|, so that F = F_gain |f^| bounds |f - f^| on "
         "every sample of the original run (the paper's form of F). The last column is the monitor along the rerun "
         "with both raised (are the raised bounds honest there too?).", ""]
    if not o.causal:
        return L + ["No SMC case fell under this reading."]
    L += ["| scenario | original | beta | F_gain | beta raised | beta and F raised | along that rerun: max abs(Delta), "
          "share abs(f - f^) > F, reaching (7) failed |", "|---|---|---|---|---|---|---|"]
    for c in o.causal:
        mon = c.rerun_monitor
        along = (f"{mon.delta_max:.3g} vs {mon.beta:.3g}, {100 * mon.f_violated:.0f} %, {100 * mon.reach_violated:.0f} %"
                 if mon else "")
        L.append(f"| {c.scenario.key} | {_o(c.original)} | {c.bounds['beta']:.3g} | {c.bounds['F_gain']:.4g} | "
                 f"{_o(c.beta_only)} | {_o(c.both)} | {along} |")
    kept = sum(c.both.status == "completed" for c in o.causal)
    L += ["", f"With both bounds raised, {kept} of {len(o.causal)} falling cases stay up."]
    return L


def _o(m) -> str:
    return f"up, {m.final_dth_w:.3f} rad/s" if m.status == "completed" else f"falls at {m.stop_time:.2f} s"


def _surface(o: "Outputs") -> list[str]:
    L = ["", "## Surface stability (22)/(42) at x_bar* and x*, every SMC case", "",
         "(22) of Theorem 2 for SMC1 at its real equilibrium x_bar* (21) and at the desired x* (4); (42) of Theorem 4 "
         "for SMC2 at x* (its equilibrium), with the run's realised plant. Where they hold and the run still falls, "
         "the fall is a reaching / region-of-attraction problem, not an unstable sliding surface.", "",
         "| scenario | outcome | conditions | diagnosis |", "|---|---|---|---|"]
    for r in o.runs.values():
        if r.scenario.controller not in ("smc1", "smc2"):
            continue
        rows = study.surface_report(r.scenario)
        hold = all(not isinstance(c, str) and all(x.holds for x in c) for _, c in rows)
        fell = r.metrics.status != "completed"
        diag = ("" if not fell else "reaching / region of attraction" if hold else "surface stability (or no equilibrium)")
        L.append(f"| {r.scenario.key} | {_o(r.metrics)} | {study.surface_text(rows)} | {diag} |")
    return L


def _runs(o: "Outputs") -> list[str]:
    L = ["", "## Runs", "", f"*steady error* = mean dth_w over the last second minus dth_w*, n/a for a run that fell; "
         f"*settled* = dth_w varies by less than {SETTLE_PTP:g} rad/s over the last 2 s (False for a run still "
         "converging at 20 s, for one that fell, and for noisy runs whose dth_w wanders more than that); " + PEAK_RULE
         + ".", "", "| scenario | outcome | steady error (rad/s) | settled | 2 % settling (s) | transient peak abs(th_b) "
         "(rad) |", "|---|---|---|---|---|---|"]
    for r in o.runs.values():
        m = r.metrics
        L.append(f"| {r.scenario.key} | {_o(m)} | {_n(m.steady_error)} | {m.settled} | {_n(m.settling_time, '.2f')} | "
                 f"{m.peak_th_b:.3f} |")
    L += ["", "## Assumption monitor (worst value along each SMC run)", "",
          "Evaluated at the true state with the actual plant (slope, realised damping) against the controllers' model, "
          "using the controllers' own sliding variables and law.", "",
          "| scenario | max abs(Delta) vs beta (13)/(36) | median abs(f - f^)/F (12)/(35) | share with abs(f - f^) > F | "
          "max abs(f - f^)/abs(f^) | reaching (7) failed (share, abs(s) > phi) | surface (22)/(42) at the reached "
          "equilibrium |", "|---|---|---|---|---|---|---|"]
    for r in o.runs.values():
        mon = r.monitor
        if mon is None:
            continue
        surf = "n/a (not settled)" if not mon.surface else ("all hold" if mon.surface_ok else
                                                            "; ".join(str(c) for c in mon.surface if not c.holds))
        L.append(f"| {r.scenario.key} | {mon.delta_max:.3g} vs {mon.beta:g} | {mon.f_ratio_median:.3g} | "
                 f"{100 * mon.f_violated:.0f} % | {mon.ferr_rel_max:.3g} | {100 * mon.reach_violated:.0f} % | {surf} |")
    return L


def _baselines(o: "Outputs") -> list[str]:
    L = ["", "## Baselines", "", "Every baseline of the controller registry, default gains "
         "(see `mwip_fmi/core/controllers/`), flat ground.", "",
         "| controller | plant body | disturbances | outcome | steady error (rad/s) | transient peak abs(th_b) (rad) |",
         "|---|---|---|---|---|---|"]
    rows = [r for r in o.runs.values()
            if REGISTRY[r.scenario.controller].baseline and r.scenario.figure == r.scenario.controller]
    for r in rows:
        m = r.metrics
        L.append(f"| {r.scenario.controller.upper()} | {r.scenario.label.split(', ')[-1]} | "
                 f"{r.scenario.disturbances} | {_o(m)} | {_n(m.steady_error)} | {m.peak_th_b:.3f} |")
    return L if rows else []


def _slopes(o: "Outputs") -> list[str]:
    if not o.slopes:
        return []
    L = ["", "## Maximum slope", "", study.SLOPE_RULE + ". 'nominal' body = the controllers' model as the plant.", "",
         "| search | direction | stays up (deg) | tracks (deg) | coarse grid monotone | runs |", "|---|---|---|---|---|---|"]
    for s in o.slopes:
        L.append(f"| {s.name} | {'uphill' if s.direction > 0 else 'downhill'} | {s.up_deg:.1f} | {s.track_deg:.1f} | "
                 f"{'yes' if s.monotone else '**no**: ' + _grid(s)} | {s.runs} |")
    return L


def _grid(s: study.SlopeResult) -> str:
    return ", ".join(f"{d:g}:{'T' if tr else 'U' if up else 'F'}" for d, up, tr in s.grid) + " (T tracks, U up only, F falls)"


def _lqr(o: "Outputs") -> list[str]:
    if not o.lqr:
        return []
    L = ["", "## LQR weight sweep", "", "The LQR on the actual plant for Q = diag(q_th_b, q_dth_w, 1), R = r_tau over "
         + ", ".join(f"{k} in {{{', '.join(f'{v:g}' for v in vs)}}}" for k, vs in study.LQR_GRID.items())
         + "; without disturbances and with them (seed 0).", ""]
    for name, pts in ((o.reading, o.lqr), (o.readings and study.best_reading(o.readings).reading.name, o.lqr_best)):
        if not pts:
            continue
        f_off, f_p, n = study.lqr_fail_share(pts)
        L.append(f"- reading `{name}`: falls for **{f_off}/{n}** weights without disturbances and {f_p}/{n} with them.")
        bad = [p for p in pts if p.off.status == "completed"]
        if bad:
            e = sorted(abs(p.off.steady_error) for p in bad)
            L.append(f"  Those that stay up end with |dth_w - dth_w*| from {e[0]:.3f} to {e[-1]:.3f} rad/s.")
    return L


def report_markdown(o: "Outputs") -> str:
    rd = rdg.get(o.reading)
    family = {"standalone": "the standalone C FMUs, stepped by the master's C loop",
              "pythonfmu": "the pythonfmu FMUs"}.get(o.fmus, "the FMUs")
    eng = (f"plant and controller FMUs in the fmpy co-simulation master ({family})" if o.engine == "fmu" else
           "in-process reference simulator (equal to the FMU loop to 1e-9)")
    L = ["# Reproducing Huang et al. (2010), Section V, through the mwip-fmi FMUs", "",
         f"Generated by `mwip-fmi reproduce` (every number below is computed from the runs; figures engine: "
         f"`{o.engine}` = {eng}; the studies run in process). Reading: `{o.reading}` - {rd.text}. "
         f"Wall time {o.seconds / 60:.1f} min.", "",
         "## Settings (the paper's open choices, as we chose them)", "",
         f"- g = {SPECS['g'].default} m/s^2; boundary layer phi = {SMC1Params(**rd.gains).phi:g} (sgn(s) -> sat(s/phi)).",
         "- Plant: RK4 with 1 substep per communication step h = 1 ms; controllers sampled every h, torque held "
         "over the step (zero-order hold), Gauss-Seidel coupling (no delay).",
         "- D_w, D_b and the tau1 amplitude drawn once per run (D clipped at 0); tau1 applied on 15 s <= t < 16 s; "
         "measurement noise on th_b, dth_w, dth_b redrawn every noise period; seed 0 for the figures. "
         "'off' runs: mean damping, no noise, no tau1.",
         "- LQR weights (the paper gives none): Q = diag({q_th_b:g}, {q_dth_w:g}, {q_dth_b:g}), R = {r_tau:g}."
         .format(**{k: SPECS[k].default for k in ("q_th_b", "q_dth_w", "q_dth_b", "r_tau")}),
         "- Horizon 0-20 s, x(0) = [-0.175, 0, 0], th_w(0) = 0, dth_w* = 7 rad/s.", ""]
    L += tables(o.reading)
    L += _claims(o) + _readings(o) + _causal(o) + _surface(o) + _slopes(o) + _lqr(o) + _runs(o) + _baselines(o)
    L += ["", "## Figures", ""]
    for name, path in {**o.figures, **o.gifs}.items():
        L.append(f"![{name}]({path})")
    return "\n".join(L) + "\n"


def fig2_cases(runs: dict[str, "Run"]) -> tuple[list, list]:
    """Fig. 2's inputs from the settled 'off' SMC runs: (label, plant, model, SMC1 gains or None, deg)
    and their end points (label, x1, x2)."""
    cases, ends = [], []
    for r in runs.values():
        sc = r.scenario
        if sc.disturbances != "off" or sc.controller not in ("smc1", "smc2"):
            continue  # the 100 s "steady" runs give the settled end points of lam1 = 15
        gains = SMC1Params(**sc.gains) if sc.controller == "smc1" else None
        label = f"lam1 = {gains.lam1:g}, {sc.alpha_deg:+g} deg" if gains else f"SMC2 {sc.alpha_deg:+g} deg"
        cases.append((label, realized_plant(sc), nominal_model(sc), gains, sc.alpha_deg))
        if r.metrics.settled and r.monitor and r.monitor.equilibrium:
            ends.append((sc.label, r.monitor.equilibrium[0], r.monitor.equilibrium[1]))
    return cases, ends


def write_figures(runs: dict[str, "Run"], out: Path, gifs: bool = True) -> tuple[dict[str, str], dict[str, str]]:
    """Figs. 2-5 and the LQR (PNG), Figs. 6-7 as stills (PNG) and, with ``gifs``, as GIFs."""
    from .animations import animate_runs
    from .figures import plot_equilibria, plot_runs, stills

    figures: dict[str, str] = {}
    cases, ends = fig2_cases(runs)
    plot_equilibria(cases, ends, out / "fig2_equilibria.png", REF)
    figures["fig2"] = "fig2_equilibria.png"
    for fig, title in FIGURES.items():
        for dist in ("paper", "off"):
            sel = [(r.scenario.label, r.result) for r in runs.values()
                   if r.scenario.figure == fig and r.scenario.disturbances == dist]
            name = f"{fig}_{dist}.png"
            plot_runs(sel, out / name, title=f"{title} ({dist} disturbances)", reference=REF)
            figures[f"{fig} ({dist})"] = name
    anims: dict[str, str] = {}
    for fig, stem, ctrl in (("fig4", "fig6_smc1", "SMC1"), ("fig5", "fig7_smc2", "SMC2")):
        sel = [(r.scenario.label, r.scenario.plant.get("alpha", 0.0), r.result) for r in runs.values()
               if r.scenario.figure == fig and r.scenario.disturbances == "paper"]
        stills(sel, out / f"{stem}.png", title=f"{ctrl} on three slopes, paper disturbances")
        figures[f"{stem} stills"] = f"{stem}.png"
        if gifs:
            animate_runs(sel, out / f"{stem}.gif", title=f"{ctrl} on three slopes, paper disturbances")
            anims[f"{stem}.gif"] = f"{stem}.gif"
    return figures, anims
