"""The feasibility search's section of REPORT.md and its figures (issue 35).

:func:`section` writes the answer in one sentence, then the numbers (the space, the claims, the
joint set or the closest points, the FMU recheck), the figures and how to rerun it;
:func:`splice` puts it into an existing REPORT.md between two markers (replacing an older one),
so the rest of the report keeps its numbers.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..studies import feasibility as F
from ..studies import study

BEGIN, END = "<!-- feasibility: begin -->", "<!-- feasibility: end -->"
STRONG = 0.01
"""A pair of claims is named in the answer when independent claims would hold together so rarely
with at most this chance (:func:`mwip_fmi.studies.feasibility.tension`'s p)."""
TITLE = {"up": "stays up", "fig3": "Fig. 3 errors", "fig4": "Fig. 4 errors", "fig5": "SMC2 error < 1 %",
         "overshoot": "SMC2 overshoots more", "slope": "about 45 deg", "lqr": "LQR fails"}
"""Short names of the claims for tables and figure panels."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(name: str) -> str:
    d = F.DIMS[name]
    return f"{name} ({d.unit})" if d.unit else name


def _axis(ax: Any, name: str, which: str) -> None:
    """Ticks of a unit-coordinate axis in the quantity's own values."""
    d = F.DIMS[name]
    ticks = np.linspace(0.0, 1.0, 5) if d.scale in ("linear", "log") else \
        (np.arange(len(d.levels)) + 0.5) / len(d.levels)
    labels = [d.show(d.value(min(t, 0.999999))) for t in ticks]
    getattr(ax, f"set_{which}ticks")(ticks)
    getattr(ax, f"set_{which}ticklabels")(labels, fontsize=7)
    getattr(ax, f"set_{which}label")(_label(name), fontsize=8)


def plot_claims(rows: Sequence[dict[str, Any]], s: F.Summary, path: Path, bins: int = 10) -> Path:
    """One panel per claim: the share of points where it holds, binned over the two quantities
    that separate holding from failing points most (grey: no point in the bin)."""
    plt = _plt()
    U = F.unit_matrix(rows)
    fig, axes = plt.subplots(2, 4, figsize=(14, 7), layout="constrained")
    im = None
    for ax, key in zip(axes.flat, F.KEYS):
        a, b = F.influential(s, key)
        ia, ib = F.NAMES.index(a), F.NAMES.index(b)
        held = np.array([bool(r[key]) for r in rows], dtype=float)
        edges = np.linspace(0.0, 1.0, bins + 1)
        cnt, _, _ = np.histogram2d(U[:, ia], U[:, ib], [edges, edges])
        hit, _, _ = np.histogram2d(U[:, ia], U[:, ib], [edges, edges], weights=held)
        share = np.where(cnt > 0, hit / np.maximum(cnt, 1), np.nan)
        cmap = plt.get_cmap("RdYlGn").with_extremes(bad="0.85")
        im = ax.imshow(share.T, origin="lower", extent=(0, 1, 0, 1), vmin=0, vmax=1, cmap=cmap, aspect="auto")
        ax.set_title(f"{TITLE[key]}: holds at {100 * s.share[key]:.1f} %", fontsize=9)
        _axis(ax, a, "x")
        _axis(ax, b, "y")
    ax = axes.flat[-1]
    counts = [s.held[h] for h in range(len(F.KEYS) + 1)]
    ax.bar(range(len(counts)), counts, color="0.4")
    ax.set_xticks(range(len(counts)))
    ax.set_xlabel("claims that hold at a point", fontsize=8)
    ax.set_ylabel("points", fontsize=8)
    ax.set_title("claims held per point", fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes[:, :3], shrink=0.7).set_label("share of the bin's points where the claim holds")
    fig.suptitle(f"Claim-wise feasibility over the open quantities ({s.n} points; each panel: the two quantities "
                 "that separate holding from failing points most)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_tension(rows: Sequence[dict[str, Any]], a: str, b: str, names: Sequence[str], path: Path) -> Path:
    """Pair plot of two claims in tension and the quantities that trade them: the claims' margins
    (in their units; below 0 the claim is missed) against each other and against each quantity,
    over the points where both margins are finite, coloured by the claims held."""
    plt = _plt()
    sel = [r for r in rows if math.isfinite(r[f"{a}_margin"]) and math.isfinite(r[f"{b}_margin"])]
    cols = [(f"margin: {TITLE[a]}", np.array([r[f"{a}_margin"] for r in sel])),
            (f"margin: {TITLE[b]}", np.array([r[f"{b}_margin"] for r in sel]))]
    cols += [(n, np.array([r[f"u_{n}"] for r in sel])) for n in names]
    held = np.array([r["held"] for r in sel])
    k = len(cols)
    fig, axes = plt.subplots(k, k, figsize=(2.9 * k, 2.9 * k), layout="constrained", squeeze=False)
    sc = None
    for i, (yn, yv) in enumerate(cols):
        for j, (xn, xv) in enumerate(cols):
            ax = axes[i, j]
            if i == j:
                ax.hist(xv, bins=20, color="0.5")
            else:
                sc = ax.scatter(xv, yv, c=held, s=6, cmap="viridis", vmin=0, vmax=len(F.KEYS), linewidths=0)
                if i < 2:
                    ax.axhline(0.0, color="red", lw=0.8)
            if j < 2 and i != j:
                ax.axvline(0.0, color="red", lw=0.8)
            if j >= 2:
                _axis(ax, xn, "x")
            else:
                ax.set_xlabel(xn, fontsize=8)
            if i >= 2 and i != j:
                _axis(ax, yn, "y")
            elif i != j:
                ax.set_ylabel(yn, fontsize=8)
    if sc is not None:
        fig.colorbar(sc, ax=axes, shrink=0.6).set_label("claims held at the point")
    fig.suptitle(f"Claims in tension: '{TITLE[a]}' vs '{TITLE[b]}' ({len(sel)} points; red: the threshold)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _cell(text: str) -> str:
    """A table cell: |x| written abs(x), so that no bar splits the cell."""
    return re.sub(r"\|([^|]+)\|", r"abs(\1)", text).replace("|", "/")


def _miss_text(r: dict[str, Any], key: str) -> str:
    if r[key]:
        return "holds"
    m = r[f"{key}_margin"]
    unit = {"fig3": " rad/s", "fig4": " rad/s", "fig5": " rad/s", "overshoot": " rad/s", "slope": " deg"}.get(key, "")
    if key in ("up", "lqr"):
        return f"misses: {r[f'{key}_text']}"
    if math.isinf(m):
        return f"misses (a run falls): {r[f'{key}_text']}"
    if math.isnan(m):
        return f"misses (tracks beyond 50 deg): {r[f'{key}_text']}"
    return f"misses by {-m:.3g}{unit}: {r[f'{key}_text']}"


def answer(res: F.Result) -> str:
    """The answer in one sentence."""
    s = res.summary
    d, r = res.design, res.refine
    searched = (f"{s.n} points searched ({len(d.rows)} of a Sobol design over the {len(F.SPACE)} open quantities"
                + (f", {len(r.rows)} refined around the closest" if r else "") + ")")
    if s.joint:
        return f"Yes: {len(s.joint)} of the {searched} satisfy all seven claims of Section V at once."
    top = max(int(x["held"]) for x in res.rows) if res.rows else 0
    best = [x for x in res.rows if x["held"] == top]
    missed = set.intersection(*({k for k in F.KEYS if not x[k]} for x in best)) if best else set()
    why = ""
    if len(missed) == 1:
        (k,) = missed
        near = min(best, key=lambda x: F.miss(x, k))
        where = f", which holds at {round(s.share[k] * s.n)} point{'s' if round(s.share[k] * s.n) != 1 else ''} " \
                f"({100 * s.share[k]:.1f} %), none of them with the other six"
        why = f", and all of these miss '{TITLE[k]}' ({_miss_text(near, k)} at the closest){where}"
    ten = [t for t in F.tension(s) if t[4] < STRONG]
    pair = f"; the claims most at odds are '{TITLE[ten[0][0]]}' and '{TITLE[ten[0][1]]}'" if ten else ""
    return (f"No: none of the {searched} satisfies all seven claims of Section V; {len(best)} satisfy {top}"
            f"{why}{pair}.")


def _bold_verdict(text: str) -> str:
    """The answer with its verdict ("Yes:", "No:") in bold: the sentence itself is too long for an
    emphasis (the site's check), and the verdict is what a reader looks for."""
    verdict, sep, rest = text.partition(": ")
    return f"**{verdict}:** {rest}" if sep else text


def section(res: F.Result, report_dir: Path, cost: str = "", report: Path | None = None) -> list[str]:
    """The section's lines (figures written under ``report_dir``/feasibility)."""
    s, rows = res.summary, res.rows
    fig_dir = report_dir / "feasibility"
    figs = [plot_claims(rows, s, fig_dir / "claims.png")] if rows else []
    ten = [t for t in F.tension(s) if t[4] < STRONG]
    mten = F.margin_tension(rows)
    trade = F.margin_trade(rows, mten[0][0], mten[0][1]) if mten and mten[0][2] < 0 else []
    if trade:
        figs.append(plot_tension(rows, mten[0][0], mten[0][1], [n for n, _, _ in trade], fig_dir / "tension.png"))
    d, r = res.design, res.refine
    L = [BEGIN, "## Is there any reading under which all seven claims hold? (feasibility search)", "",
         _bold_verdict(answer(res)), ""]
    cover = (f"{len(d.rows)} of the {d.total} points of the design" + (" (the run was stopped there; rerun the "
             "command to continue it)" if d.partial else "")
             + (f", then {len(r.rows)} of {r.total} refinement points" if r else "")
             + f", each once without disturbances and on {len(res.seeds)} seeds ({', '.join(map(str, res.seeds))}) "
             f"with them: {sum(int(x['runs']) for x in rows)} runs of 20 s (the 45-deg probes 40 s).")
    if len(d.rows) < F.ISSUE_POINTS:
        L += [f"**Below the size asked for:** the search is meant as a space-filling design of at least "
              f"{F.ISSUE_POINTS:,} points (x seeds); this run covers {len(d.rows)} design points x "
              f"{len(res.seeds)} seeds ({100 * len(d.rows) / F.ISSUE_POINTS:.1f} % of that), so the answer above "
              "holds for the points searched, not yet for a design of that size (the cost of the rest is at the "
              "end).", ""]
    L += ["What was searched: a scrambled Sobol design over the box below (seed "
          f"{F.DESIGN_SEED}), then new points around the closest points and around the points nearest each "
          f"claim's threshold. Covered: {cover} The runs are those of the readings study (`study.case_runs`), on "
          "the batch engine with one controller per run; the claims are its predicates (`study.JUDGES`). "
          "Disturbed runs are made only where the run without disturbances leaves a claim undecided (a claim that "
          "needs every run up fails once one falls), and the 45-deg claim is decided by four probe runs "
          f"(tracks at {F.SLOPE_PROBES[0]:g} deg both ways, not at {F.SLOPE_PROBES[1]:g} deg one way; exact when "
          "the limit is monotone in the slope, which the full search below checks at the points reported).", ""]
    L += ["### The open quantities", "", "| quantity | range | scale | where the range comes from |", "|---|---|---|---|"]
    for dim in F.SPACE:
        rng = ", ".join(dim.labels) if dim.labels else (", ".join(f"{v:g}" for v in dim.levels) if dim.levels
                                                        else f"{dim.low:.4g} - {dim.high:.4g}")
        L.append(f"| `{dim.name}` ({dim.unit or '-'}) | {rng} | {dim.scale} | {_cell(dim.source)} |")
    L += ["", "Held fixed: " + "; ".join(f"{what} ({why})" for what, why in F.FIXED) + ".", ""]
    L += ["### The claims, one by one", "", "| claim | the paper's words | read as | holds at |", "|---|---|---|---|"]
    for k in F.KEYS:
        words, rule = study.CLAIM_WORDS[k]
        L.append(f"| {TITLE[k]} | {_cell(words)} | {_cell(rule)} | {100 * s.share[k]:.1f} % ({round(s.share[k] * s.n)}) |")
    L += ["", "Claims held per point: " + ", ".join(f"{h}: {s.held[h]}" for h in range(len(F.KEYS) + 1)) + ".", ""]
    if trade:
        a, b, rho, n = mten[0]
        L += [f"In tension: the margins of '{TITLE[a]}' and '{TITLE[b]}' move against each other (Spearman rho "
              f"{rho:.2f} over the {n} points where both are finite); what trades one against the other: "
              + "; ".join(f"`{q}` (rho {ra:+.2f} with the first, {rb:+.2f} with the second)" for q, ra, rb in trade)
              + ". Next most opposed: " + "; ".join(f"{TITLE[x]} / {TITLE[y]} {r_:.2f}" for x, y, r_, _ in mten[1:4])
              + ".", ""]
    if ten:
        a, b, both, lift, p = ten[0]
        together = "never hold together" if both == 0 else \
            f"hold together at {both} points, {lift:.2f} times what independent claims would give"
        together += f" (p = {p:.2g} for independent claims)"
        L += [f"Most at odds: '{TITLE[a]}' ({100 * s.share[a]:.1f} %) and '{TITLE[b]}' ({100 * s.share[b]:.1f} %) "
              f"{together}; the quantities that trade one against the other: "
              f"{', '.join(f'`{n}`' for n in F.trade(s, a, b))}."
              + (" Other such pairs (points together, lift, p): " + "; ".join(
                  f"{TITLE[x]} / {TITLE[y]} {both_:d} ({l_:.2f}, p = {p_:.2g})" for x, y, both_, l_, p_ in ten[1:6]) + "."
                 if len(ten) > 1 else ""), ""]
    title = "Points where all seven hold" if s.joint else "The closest points and what they miss"
    L += [f"### {title}", ""]
    for i, p in enumerate(s.joint[:3] or s.best[:5]):
        vals = ", ".join(f"{n} = {F.DIMS[n].show(p[n])}" for n in F.NAMES)
        missed = [k for k in F.KEYS if not p[k]]
        L.append(f"{i + 1}. {p['stage']} point {p['index']}, {p['held']}/7 (misses "
                 f"{', '.join(TITLE[k] for k in missed) or 'none'}): {vals}.")
        L += [f"   - {TITLE[k]}: {_miss_text(p, k)}" for k in missed]
    L.append("")
    if s.joint:
        L += [where_text(s.joint), ""]
    if res.checks:
        worst = max(c.max_difference for c in res.checks)
        mism = sum(c.status_mismatches for c in res.checks)
        L += ["### Checked through the FMUs", "",
              f"Each point above{' (the first ' + str(len(res.checks)) + ')' if len(res.checks) < len(s.best) else ''} "
              "rerun through the standalone FMUs in the co-simulation master (`run_scenario(..., 'fmu', "
              "fmus='standalone')`), every run the batch engine made for it: largest difference in what the claims "
              f"read (stop time, final and peak values, overshoot, last-5-s ptp) {worst:.3g}, {mism} status "
              "mismatches; the verdicts are " + ("the same" if all(c.verdicts_equal for c in res.checks) else
                                                "NOT the same") + ". The report's full slope search "
              "(`study.slope_limits`, bisection to 0.5 deg) at the same points:", ""]
        L += [f"- {c.stage} point {c.index} ({c.runs} runs): difference {c.max_difference:.3g}; SMC2 tracks up to "
              f"{c.slope_limits[0]:.1f} deg uphill, {c.slope_limits[1]:.1f} deg downhill: the 45-deg claim "
              f"{'holds' if c.slope_holds else 'does not hold'} ({'as' if c.slope_agrees else 'NOT as'} the probes "
              "decided)" for c in res.checks]
        L.append("")
    for p in figs:
        L.append(f"![{p.stem}](feasibility/{p.name})")
    this = (f"mwip-fmi feasibility --points {res.points} --refine {r.total if r else 0} --seeds {len(res.seeds)} "
            f"--out {res.out.as_posix()}" + (f" --report {report.as_posix()}" if report else ""))
    L += ["", "Rerun it: `mwip-fmi feasibility` (the default: "
          f"{F.DEFAULT_POINTS} points + {F.DEFAULT_REFINE} refinement points x {F.DEFAULT_SEEDS} seeds, a few "
          f"minutes on 2 cores); this section's run: `{this}`. Ctrl-C keeps every finished "
          "chunk and the same command continues; `--minutes M` stops the design after M minutes (the refinement "
          "and this section then use the points done)." + (f" {cost}" if cost else ""), END]
    return L


EDGE = 0.01
"""A quantity with a feasible point within this share of its range from a bound "reaches" it."""


def where_text(joint: Sequence[dict[str, Any]]) -> str:
    """Where the points that hold all seven claims lie: each quantity's span among them, and the
    bounds of the box they reach (where the region may go on beyond what was searched)."""
    spans, edges = [], []
    for dim in F.SPACE:
        vals = [float(p[dim.name]) for p in joint]
        if dim.scale in ("levels", "choice"):
            spans.append(f"`{dim.name}` {', '.join(dim.show(v) for v in sorted(set(vals)))}")
            continue
        u = [dim.unit_of(v) for v in vals]
        spans.append(f"`{dim.name}` {dim.show(min(vals))} - {dim.show(max(vals))} "
                     f"({100 * (max(u) - min(u)):.0f} % of its range)")
        unit = f" {dim.unit}" if dim.unit else ""
        if max(u) >= 1 - EDGE:
            edges.append(f"`{dim.name}` its upper bound ({dim.high:.4g}{unit})")
        if min(u) <= EDGE:
            edges.append(f"`{dim.name}` its lower bound ({dim.low:.4g}{unit})")
    stages = Counter(p["stage"] for p in joint)  # in the order first seen
    text = (f"Where the {len(joint)} points lie ({', '.join(f'{n} {st}' for st, n in stages.items())}): "
            + "; ".join(spans) + ".")
    if edges:
        text += (f" They reach, within {100 * EDGE:g} % of the range, " + ", ".join(edges) + ": the region may go "
                 "on beyond those bounds, which this search does not cover.")
    return text


def splice(report: Path, lines: list[str]) -> Path:
    """Put the section into ``report`` between the markers (replacing an older one, else at the end)."""
    text = report.read_text() if report.exists() else ""
    block = "\n".join(lines) + "\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        text = head + block + tail
    else:
        text = text.rstrip("\n") + ("\n\n" if text else "") + block
    report.write_text(text)
    return report


def last_session(res: F.Result) -> dict[str, Any]:
    """The latest session that computed points (design or refinement, as study.json records it),
    with the stage's name; {} if none is recorded."""
    sessions = [{**x, "stage": st} for st in ("design", "refine") for x in F.stored_cost(res.out / st, "sessions")]
    # the refinement runs after the design: on a tie (the same second) it is the later
    return max(reversed(sessions), key=lambda x: x.get("finished", ""), default={})


def cost_text(res: F.Result) -> str:
    """What the stages cost (as their study.json records it: every run that made them), the CPU per
    point of the latest session (the engine that ran last) with its load, and what that makes of the
    default and of the full design."""
    parts = []
    for stage in ("design", "refine"):
        c = F.stored_cost(res.out / stage)
        if c.get("points"):
            parts.append(f"{stage}: {c['points']} points computed (by the runs that recorded their cost) in "
                         f"{c['wall_s'] / 60:.1f} min wall, "
                         f"{c['cpu_s'] / 60:.1f} min CPU, {c['cpu_s'] / c['points']:.2f} s of CPU per point "
                         f"({c['cores']} cores, load {c['load']:.1f} at the end)")
    if not parts:
        return ""
    last = last_session(res)
    if last.get("points"):
        per = last["cpu_s"] / last["points"]
        measured = (f"the latest session ({last['stage']}, {last['points']} points, {last['stepper']} stepper, "
                    f"batch engine {last['engine']}, {last['jobs']} workers at nice {last['nice']}, finished "
                    f"{last['finished']}) took {per:.3f} s of CPU per point at load {last['load_start']:.1f} to "
                    f"{last['load_end']:.1f} (15-min average {last['load15_end']:.1f}) on {last['cores']} cores")
    else:  # a study from before sessions were recorded: the stages' sums
        costs = [F.stored_cost(res.out / st) for st in ("design", "refine")]
        per = sum(c.get("cpu_s", 0.0) for c in costs) / sum(c.get("points", 0) for c in costs)
        measured = f"the stages took {per:.2f} s of CPU per point"
    default = (F.DEFAULT_POINTS + F.DEFAULT_REFINE) * per
    rest = F.FULL_POINTS - len(res.design.rows)
    return ("Cost: " + "; ".join(parts) + f"; the FMU recheck and this section: part of the {res.seconds / 60:.1f} "
            f"min of the last command. Per point, {measured}. At that rate (the runs of a chunk of points are stepped "
            f"together, so a point costs about the same at any design size) the default's "
            f"{F.DEFAULT_POINTS + F.DEFAULT_REFINE} points take {default / 60:.1f} min of CPU ({default / 120:.1f} min "
            f"on 2 free cores), the full design of {F.FULL_POINTS} points {F.FULL_POINTS * per / 3600:.1f} h of CPU "
            f"({F.FULL_POINTS * per / 7200:.1f} h on 2 free cores), the {rest} points it still lacks "
            f"{rest * per / 3600:.1f} h of CPU ({rest * per / 7200:.1f} h on 2 free cores).")


def write(res: F.Result, report: Path) -> Path:
    """Write the section (and its figures beside ``report``) into ``report``."""
    return splice(report, section(res, report.parent, cost_text(res), report))


def prepare_fmus() -> None:
    """Build what is stale of the standalone FMUs the recheck runs, and validate them."""
    from .prebuild import check_build

    check_build("standalone", {"smc1", "smc2", "lqr"})


def _cli(args) -> int:
    import sys

    from ..cosim import exits

    res = F.run(args.out, points=args.points, seeds=args.seeds, refine=args.refine, jobs=args.jobs, chunk=args.chunk,
                fresh=args.fresh, progress=False if args.no_progress else None, fmu_check=args.fmu_check,
                minutes=args.minutes, prepare_fmus=prepare_fmus)
    if res.interrupted:
        print(f"interrupted: the finished points are kept in {args.out}; run the same command again to resume",
              file=sys.stderr)
        return exits.INTERRUPTED
    path = write(res, Path(args.report) if args.report else Path(args.out) / "REPORT.md")
    print(answer(res))
    print(f"report section: {path}")
    return exits.OK


def register_cli(sub) -> None:
    p = sub.add_parser("feasibility", help="search the paper's open quantities for a reading under which all seven "
                       "claims of Section V hold (REPORT.md section)")
    p.add_argument("--points", type=int, default=F.DEFAULT_POINTS,
                   help=f"Sobol points of the design (the committed run: {F.FULL_POINTS}, resumable)")
    p.add_argument("--seeds", type=int, default=F.DEFAULT_SEEDS, help="seeds per point with the disturbances")
    p.add_argument("--refine", type=int, default=F.DEFAULT_REFINE,
                   help="refinement points around the closest points and each claim's boundary (0: none)")
    p.add_argument("--out", default="out/feasibility", help="folder of the study (design/, refine/, figures); "
                   "the same command resumes there")
    p.add_argument("--report", help="REPORT.md to write the section into (default: OUT/REPORT.md); an older "
                   "feasibility section is replaced, the rest kept")
    p.add_argument("--jobs", type=int, help="worker processes (default: 2 or the core count)")
    p.add_argument("--chunk", type=int, default=64, help="points per task (larger batches cost less per run)")
    p.add_argument("--minutes", type=float, help="stop the design after this long (a rerun continues it)")
    p.add_argument("--fmu-check", type=int, default=3, help="points rerun through the standalone FMUs (0: none)")
    p.add_argument("--fresh", action="store_true", help="discard the stored points in OUT and start again")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or lines")
    p.set_defaults(func=_cli)
