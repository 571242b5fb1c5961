#!/usr/bin/env python3
"""Numbers the docs quote, taken from the files that measured them (issue 16).

In a Markdown file a quoted number is written as ``<!-- value NAME -->3.63 s<!-- /value -->``;
NAME is one of ``VALUES`` below, computed from a generated file:

* ``benchmarks/results/bench_cosim.json``: ``python benchmarks/bench_cosim.py --json ...``;
* ``benchmarks/results/commands.json``: ``python benchmarks/time_commands.py`` (wall and CPU
  time of the long commands, each record with its machine and load);
* ``report/REPORT.md``: ``mwip-fmi reproduce --readings --out report``;
* ``docs/results/modelica_differences.csv``: ``mwip-fmi compare-modelica --out DIR``, then copy
  the CSV here;
* ``docs/results/compatibility.md``: ``mwip-fmi compat OUT``, then copy OUT/compatibility.md here;
* a bound a test asserts: a top-level constant of a test module (read, not imported).

``python docs/include.py`` rewrites every marked value in the docs; ``--check`` (run by
tests/test_docs.py) lists the values that differ and exits 1. To quote a new number, add a NAME
here, mark the number in the doc, and run the script.
"""
from __future__ import annotations

import ast
import json
import re
import sys
from functools import cache
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
DOCS = tuple(sorted({"README.md", "modelica/README.md", *(p.relative_to(ROOT).as_posix() for p in ROOT.glob("docs/*.md"))}))
"""Every page that may quote a value: the README, every docs page (a new page is seen at once)."""
MARK = re.compile(r"<!-- value (?P<name>[a-z0-9_]+\.[\w.-]+) -->(?P<text>.*?)<!-- /value -->", re.S)
"""A marked value; NAME is ``group.name`` in lower case, so that `<!-- value NAME -->` in prose is no mark."""


class IncludeError(Exception):
    """A value cannot be computed from its file (the message names the value and the file)."""


# --------------------------------------------------------------------------------------
# sources
# --------------------------------------------------------------------------------------
@cache
def _json(rel: str) -> dict:
    path = ROOT / rel
    if not path.exists():
        raise IncludeError(f"{rel} does not exist (it is written by the benchmark that measures it)")
    return json.loads(path.read_text())


@cache
def report_tables(rel: str = "report/REPORT.md") -> list[list[dict[str, str]]]:
    """Every Markdown table of the report as a list of {header: cell} rows."""
    tables, rows, header = [], None, None
    for line in (ROOT / rel).read_text().splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if header is None:
                header, rows = cells, []
            elif not set("".join(cells)) <= set("-: "):
                rows.append(dict(zip(header, cells)))
        elif header is not None:
            tables.append(rows)
            header = None
    return tables


def cell(first: tuple[str, ...], column: str, rel: str = "report/REPORT.md") -> str:
    """The report cell in the row whose leading cells are (or start with the words) ``first`` and
    in the column whose header starts with ``column``."""
    for rows in report_tables(rel):
        for row in rows:
            values = list(row.values())
            if len(values) >= len(first) and all(v == f or v.startswith(f + " ") for v, f in zip(values, first)):
                for head, value in row.items():
                    if head.startswith(column):
                        return value
    raise IncludeError(f"{rel} has no cell in row {first!r}, column {column!r}...")


def number(text: str, k: int = 0) -> float:
    """The k-th number in a cell such as 'falls at 2.47 s' or '0.541 vs 0.1'."""
    found = re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)
    if len(found) <= k:
        raise IncludeError(f"no number #{k} in {text!r}")
    return float(found[k])


def after(text: str, label: str) -> float:
    """The number that follows ``label`` in a cell ('run 8.5570, (21) 8.4855': after '(21)')."""
    m = re.search(re.escape(label) + r"\s*([-+]?\d+(?:\.\d+)?)", text)
    if m is None:
        raise IncludeError(f"no number after {label!r} in {text!r}")
    return float(m.group(1))


def runs_that_fall(controllers: tuple[str, ...] = ("smc1", "smc2")) -> list[str]:
    """Scenario keys of the report's runs that fell (SMC runs only)."""
    rows = next(t for t in report_tables() if t and "outcome" in t[0])
    return [r["scenario"] for r in rows if r["outcome"].startswith("falls")
            and any(f"_{c}_" in r["scenario"] for c in controllers)]


def asserted_constant(module: str, name: str):
    """A top-level constant of a test module: a bound a test asserts."""
    tree = ast.parse((ROOT / "tests" / module).read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise IncludeError(f"tests/{module} has no constant {name}")


# --------------------------------------------------------------------------------------
# formatting helpers
# --------------------------------------------------------------------------------------
def span(values: list[float], fmt: str) -> str:
    """'a-b' over values (one value if they are all equal after formatting)."""
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    return lo if lo == hi else f"{lo}-{hi}"


def sci(x: float) -> str:
    """1e-09 -> '1e-9'."""
    return re.sub(r"e([-+])0*(\d)", r"e\1\2", f"{x:g}").replace("e+", "e")


def conditions(m: dict) -> str:
    load = m.get("load_avg") or [float("nan")]
    return f"{m['cores']} cores ({m['cpu']}), load average {load[0]:.1f} at the start, {m['date'][:10]}"


def _bench_records() -> list[dict]:
    records = _json("benchmarks/results/bench_cosim.json").get("records", [])
    if not records:
        raise IncludeError("benchmarks/results/bench_cosim.json has no records")
    return records


def _bench(name: str, key: str, fmt: str, unit: str = " s") -> str:
    """The range of ``key`` of result ``name`` over the recorded benchmark runs."""
    return span([r["results"][name][key] for r in _bench_records()], fmt) + unit


def _bench_verdict(name: str) -> str:
    hits = [r["results"][name]["ok"] for r in _bench_records()]
    return "met" if all(hits) else "MISSED" if not any(hits) else f"met in {sum(hits)} of {len(hits)} runs"


def _bench_conditions() -> str:
    recs = _bench_records()
    m = recs[-1]["machine"]
    return (f"{len(recs)} run{'s' if len(recs) > 1 else ''} on {m['cores']} cores ({m['cpu']}), load average "
            f"{span([r['machine']['load_avg'][0] for r in recs], '.1f')} at the start")


def _costs(sizes: list[dict]) -> str:
    """A batch engine's cost per run-step at each number of runs stepped together."""
    return ", ".join(f"{b['us_per_run_step']:.2f} us ({b['runs']} runs)" for b in sizes)


def _sweep_rate(engine: str, workers: int) -> float:
    rows = _json("benchmarks/results/bench_sweep.json")["studies"]
    return next(r["run_steps_per_s"] for r in rows if r["engine"] == engine and r["workers"] == workers)


def _cmd(name: str) -> list[dict]:
    recs = [r for r in _json("benchmarks/results/commands.json").get(name, []) if r["exit"] == 0]
    if not recs:
        raise IncludeError(f"benchmarks/results/commands.json has no successful record of {name!r}")
    return recs


def _minutes_or_seconds(seconds: list[float]) -> str:
    if max(seconds) >= 120:
        return span([s / 60 for s in seconds], ".1f") + " min"
    return span(seconds, ".0f") + " s"


def _conditions_of(name: str) -> str:
    recs = _cmd(name)
    return (f"{len(recs)} run{'s' if len(recs) > 1 else ''}, {recs[-1]['machine']['cores']} cores, load average "
            f"{span([r['machine']['load_avg'][0] for r in recs], '.1f')} at the start")


def _cmd_time_last(name: str) -> str:
    """The newest successful record only (the suite grows: older records timed fewer tests)."""
    r = _cmd(name)[-1]
    return (f"{_minutes_or_seconds([r['wall_s']])} wall, {_minutes_or_seconds([r['cpu_s']])} CPU "
            f"({r['machine']['cores']} cores, load average {r['machine']['load_avg'][0]:.1f} at the start, "
            f"{r['machine']['date'][:10]})")


def _ci_pytest() -> str:
    """pytest's own wall time inside the fresh-clone `.ci/run` records (its last line)."""
    recs = [r for r in _cmd("ci") if "pytest" in r]
    if not recs:
        raise IncludeError("benchmarks/results/commands.json: no 'ci' record with pytest's summary line")
    return (f"{_minutes_or_seconds([r['pytest']['wall_s'] for r in recs])} "
            f"({recs[-1]['pytest']['summary']} in the last)")


def _cmd_time(name: str) -> str:
    if not any(r["exit"] == 0 for r in _json("benchmarks/results/commands.json").get(name, [])):
        return f"not measured yet (`python benchmarks/time_commands.py --only {name}`)"
    recs = _cmd(name)
    return (f"{_minutes_or_seconds([r['wall_s'] for r in recs])} wall, "
            f"{_minutes_or_seconds([r['cpu_s'] for r in recs])} CPU ({_conditions_of(name)})")


def _spec_table(names: list[str], with_nominal: bool = False) -> str:
    """A Markdown table of parameter specs (mwip_fmi.core.params.SPECS, the one source)."""
    from mwip_fmi.core.params import ACTUAL, NOMINAL, SPECS

    def show(v) -> str:
        return f"{v:g}" if isinstance(v, float) else str(v)

    def esc(text: str) -> str:
        return text.replace("|", "\\|")

    head = ["name", "unit", *(["actual", "nominal (controllers)"] if with_nominal else ["default"]), "allowed", "meaning"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in names:
        s = SPECS[n]
        values = [show(getattr(ACTUAL, n)), show(getattr(NOMINAL, n))] if with_nominal else [show(s.default)]
        lines.append("| " + " | ".join([f"`{n}`", s.unit, *values, s.range_text(), esc(s.description)]) + " |")
    return "\n" + "\n".join(lines) + "\n"


def _fields(cls_name: str, exclude: tuple[str, ...] = ()) -> list[str]:
    import mwip_fmi.core.params as P

    return [n for n in getattr(P, cls_name).names() if n not in exclude]


@cache
def _modelica_rows() -> list[dict[str, str]]:
    import csv

    path = ROOT / "docs" / "results" / "modelica_differences.csv"
    if not path.exists():
        raise IncludeError("docs/results/modelica_differences.csv does not exist (mwip-fmi compare-modelica writes it)")
    with path.open() as f:
        return list(csv.DictReader(f))


def _compat(pattern: str) -> str:
    """A match in docs/results/compatibility.md: ``mwip-fmi compat OUT`` (every FMU, every importer
    found), then copy OUT/compatibility.md here."""
    path = ROOT / "docs" / "results" / "compatibility.md"
    if not path.exists():
        raise IncludeError("docs/results/compatibility.md does not exist (mwip-fmi compat OUT writes it)")
    m = re.search(pattern, path.read_text())
    if m is None:
        raise IncludeError(f"docs/results/compatibility.md has no {pattern!r}")
    return m.group(1)


STATES = ("plant.th_w", "plant.th_b", "plant.dth_w", "plant.dth_b")


def _modelica(comparison: str, signal: str | None = None, h: float | None = None,
              rtol: float | None = None, key: str = "max_abs_diff") -> list[float]:
    rows = [r for r in _modelica_rows() if r["comparison"] == comparison and (signal is None or r["signal"] == signal)
            and (h is None or float(r["h_s"]) == h) and (rtol is None or float(r["rtol"]) == rtol) and r[key]]
    if not rows:
        raise IncludeError(f"modelica_differences.csv has no {key} for {comparison} {signal} h={h} rtol={rtol}")
    return [float(r[key]) for r in rows]


def _e(x: float) -> str:
    """3 significant digits: 1.17e-3, 0.0252, 12.7."""
    if 0.01 <= abs(x) < 1000:
        return f"{x:.3g}"
    mantissa, exponent = f"{x:.2e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _open_loop_table() -> str:
    signals = ["plant.th_w", "plant.th_b", "plant.dth_w", "plant.dth_b", "plant.distance"]
    units = {r["signal"]: r["unit"] for r in _modelica_rows()}
    lines = ["| rtol = atol | " + " | ".join(f"{s.split('.')[1]} ({units[s]})" for s in signals) + " |",
             "|---|" + "---|" * len(signals)]
    for rtol in sorted({float(r["rtol"]) for r in _modelica_rows() if r["comparison"] == "open_loop"}, reverse=True):
        lines.append(f"| {sci(rtol)} | " + " | ".join(_e(_modelica("open_loop", s, rtol=rtol)[0]) for s in signals) + " |")
    return "\n" + "\n".join(lines) + "\n"


def _closed_loop_table() -> str:
    from mwip_fmi.modelica import SCENARIOS

    signals = ["plant.th_b", "plant.dth_w", "plant.dth_b", "plant.th_w", "controller.tau"]
    units = {r["signal"]: r["unit"] for r in _modelica_rows()}
    lines = ["| scenario | window (s) | h (ms) | " + " | ".join(f"{s.split('.')[1]} ({units[s]})" for s in signals) + " |",
             "|---|---|---|" + "---|" * len(signals)]
    for key, sc in SCENARIOS.items():
        rows = [r for r in _modelica_rows() if r["comparison"] == key]
        if not rows:
            continue
        for i, h in enumerate(sorted({float(r["h_s"]) for r in rows}, reverse=True)):
            first = f"| {sc.title} | {float(rows[0]['window_s']):g} |" if i == 0 else "| | |"
            lines.append(f"{first} {h * 1e3:g} | " + " | ".join(_e(_modelica(key, s, h=h)[0]) for s in signals) + " |")
    return "\n" + "\n".join(lines) + "\n"


def _ratios(signals: tuple[str, ...]) -> str:
    closed = {r["comparison"] for r in _modelica_rows()} - {"open_loop"}
    return span([x for c in closed for s in signals for x in _modelica(c, s, key="ratio_to_h_over_2")], ".2f")


def _slave_lines() -> str:
    """Lines of the slave scripts the build generates (mwip_fmi.fmu.build.slave_script)."""
    from mwip_fmi.fmu.build import slave_script, slaves

    return span([len(slave_script(kind).splitlines()) for kind in slaves()], "d")


def _monitor(column: str, fmt: str, k: int = 0) -> str:
    return span([number(cell((key,), column), k) for key in runs_that_fall()], fmt)


def report_match(pattern: str, group: int = 1, rel: str = "report/REPORT.md") -> str:
    """A group of the first match of ``pattern`` in the report's text (for sentences, not tables)."""
    m = re.search(pattern, (ROOT / rel).read_text())
    if m is None:
        raise IncludeError(f"{rel} has no text matching {pattern!r}")
    return m.group(group)


def _feasibility_size() -> str:
    """The committed feasibility design against the size the search is meant to have (the section's own words)."""
    m = re.search(r"\*\*Below the size asked for:\*\* [^;]*; this run covers ([^(]*\([^)]*\))",
                  (ROOT / "report/REPORT.md").read_text())
    from mwip_fmi.studies.feasibility import ISSUE_POINTS

    return f"below the size the search is meant to have (at least {ISSUE_POINTS:,} design points): {m.group(1)}" if m \
        else "of the size the search is meant to have"


def _score(reading: str) -> str:
    return cell((f"`{reading}`",), "score")


def _standalone(key: str, name: str, fmt: str, part: str = "median",
                file: str = "benchmarks/results/bench_standalone.json") -> str:
    """A figure of a benchmark that reports each as its median and range over rounds."""
    v = _json(file)[key][name]
    if part == "range":
        return f"{format(v['min'], fmt)}-{format(v['max'], fmt)}"
    return format(v[part] if isinstance(v, dict) else v, fmt)


def _run(key: str, name: str, fmt: str, part: str = "median") -> str:
    return _standalone(key, name, fmt, part, "benchmarks/results/bench_run.json")


VALUES: dict[str, Callable[[], str]] = {
    # benchmarks/bench_standalone.py
    "standalone.master_us": lambda: _standalone("us_per_step", "master standalone", ".2f") + " us",
    "standalone.pythonfmu_us": lambda: _standalone("us_per_step", "master pythonfmu", ".1f") + " us",
    "standalone.python_loop_us": lambda: _standalone("us_per_step", "master standalone, Python loop", ".1f") + " us",
    "standalone.pythonfmu_python_loop_us": lambda: _standalone("us_per_step", "master pythonfmu, Python loop",
                                                               ".1f") + " us",
    "standalone.reference_us": lambda: _standalone("us_per_step", "reference", ".1f") + " us",
    "standalone.batch_us": lambda: _standalone("us_per_step", "batch (per run-step)", ".2f") + " us",
    "standalone.master_ratio": lambda: _standalone("ratios", "pythonfmu / standalone (master)", ".1f") + "x",
    "standalone.reference_ratio": lambda: _standalone("ratios", "reference / standalone (master)", ".1f") + "x",
    "standalone.batch_ratio": lambda: _standalone("ratios", "standalone (master) / batch run-step", ".1f") + "x",
    "standalone.loop_ratio": lambda: _standalone("ratios", "Python loop / C loop (standalone)", ".1f") + "x",
    "standalone.fmusim_ratio": lambda: _standalone("ratios", "fmusim pythonfmu / standalone (CPU)", ".1f") + "x",
    "standalone.load": lambda: conditions(_json("benchmarks/results/bench_standalone.json")["machine"]),
    "standalone.rounds": lambda: f"{_json('benchmarks/results/bench_standalone.json')['repeat']} rounds",
    "standalone.host_us": lambda: _standalone("us_per_step", "C host (a row a second)", ".2f") + " us",
    "standalone.sparse_us": lambda: _standalone("us_per_step", "master standalone, a row a second", ".2f") + " us",
    "standalone.master_range": lambda: _standalone("us_per_step", "master standalone", ".2f", "range") + " us",
    "standalone.host_ratio": lambda: _standalone("ratios", "master standalone / C host", ".1f") + "x",
    "standalone.host_ratio_range": lambda: _standalone("ratios", "master standalone / C host", ".1f", "range") + "x",
    "standalone.sparse_ratio": lambda: _standalone("ratios", "master standalone, a row a second / C host", ".2f")
    + "x",
    "standalone.sparse_ratio_range": lambda: _standalone("ratios", "master standalone, a row a second / C host",
                                                         ".2f", "range") + "x",
    # benchmarks/bench_run.py
    "run.load": lambda: conditions(_json("benchmarks/results/bench_run.json")["machine"]),
    "run.rounds": lambda: f"{_json('benchmarks/results/bench_run.json')['repeat']} rounds",
    "run.host_us": lambda: _run("summary", "C host", ".2f") + " us",
    "run.host_sparse_us": lambda: _run("summary", "C host, a row a second", ".2f") + " us",
    "run.csv_us": lambda: _run("summary", "CLI csv", ".2f") + " us",
    "run.csv_ratio": lambda: _run("ratio_summary", "CLI csv", ".2f") + "x",
    "run.csv_ratio_range": lambda: _run("ratio_summary", "CLI csv", ".2f", "range") + "x",
    "run.parquet_ratio": lambda: _run("ratio_summary", "CLI parquet", ".2f") + "x",
    "run.mat_ratio": lambda: _run("ratio_summary", "CLI mat", ".2f") + "x",
    "run.python_ratio": lambda: _run("ratio_summary", "CLI csv, Python writer", ".1f") + "x",
    "run.sparse_ratio": lambda: _run("ratio_summary", "CLI, a row a second / C host, a row a second", ".2f") + "x",
    "run.csv_over_stepping": lambda: _run("ratio_summary", "CLI csv / C host, a row a second", ".1f") + "x",
    # benchmarks/bench_cosim.py --json
    "bench.machine": _bench_conditions,
    "bench.repeat": lambda: span([r["repeat"] for r in _bench_records()], "d"),
    "bench.fmu_best": lambda: _bench("fmu_cosim_20s", "best_s", ".2f"),
    "bench.fmu_median": lambda: _bench("fmu_cosim_20s", "median_s", ".2f"),
    "bench.fmu_target": lambda: f"{_bench_records()[-1]['results']['fmu_cosim_20s']['target_s']:g} s",
    "bench.fmu_verdict": lambda: _bench_verdict("fmu_cosim_20s"),
    "bench.fmu_steps": lambda: span([20000 / r["results"]["fmu_cosim_20s"]["best_s"] for r in _bench_records()], ",.0f"),
    "bench.ref_best": lambda: _bench("reference_20s", "best_s", ".2f"),
    "bench.ref_target": lambda: f"{_bench_records()[-1]['results']['reference_20s']['target_s']:g} s",
    "bench.ref_verdict": lambda: _bench_verdict("reference_20s"),
    "bench.rss": lambda: span([r["rss_growth_mb"] for r in _bench_records()], ".1f") + " MB",
    "bench.rss_target": lambda: f"{_bench_records()[-1]['rss_target_mb']:g} MB",
    "bench.base": lambda: str(_bench_records()[-1]["base"]),
    "bench.bytes_target": lambda: f"{_bench_records()[-1]['bytes_target']:g}",
    # benchmarks/time_commands.py
    "time.reproduce": lambda: _cmd_time("reproduce"),
    "time.reproduce_last": lambda: _cmd_time_last("reproduce"),
    "time.build_force": lambda: _cmd_time("build_force"),
    "time.tests": lambda: _cmd_time("tests"),
    "time.tests_fast": lambda: _cmd_time("tests_fast"),
    "time.tests_last": lambda: _cmd_time_last("tests"),
    "time.ci": lambda: _cmd_time("ci"),
    "time.ci_pytest": lambda: _ci_pytest(),
    "time.readme_main": lambda: _cmd_time("readme_main"),
    "time.test_modelica": lambda: _cmd_time("test_modelica"),
    "time.test_docs": lambda: _cmd_time("test_docs"),
    "time.compare_modelica": lambda: _cmd_time("compare_modelica"),
    # report/REPORT.md (mwip-fmi reproduce)
    "report.smc1_err_5": lambda: f"{number(cell(('steady_smc1_lam1_5_100_s_off',), 'steady error')):+.3f}",
    "report.smc1_err_15": lambda: f"{number(cell(('steady_smc1_lam1_15_100_s_off',), 'steady error')):+.3f}",
    "report.settle_5": lambda: f"{number(cell(('fig3_smc1_lam1_5_off',), '2 % settling')):.1f}",
    "report.settle_15": lambda: f"{number(cell(('fig3_smc1_lam1_15_off',), '2 % settling')):.1f}",
    "report.peak_5": lambda: f"{number(cell(('fig3_smc1_lam1_5_off',), 'transient peak')):.3f}",
    "report.peak_15": lambda: f"{number(cell(('fig3_smc1_lam1_15_off',), 'transient peak')):.3f}",
    "report.eq_run_5": lambda: f"{after(cell(('The steady state of SMC1',), 'what we measured'), 'run'):.3f}",
    "report.eq21_5": lambda: f"{after(cell(('The steady state of SMC1',), 'what we measured'), '(21)'):.3f}",
    "report.smc2_err_pct": lambda: f"{100 * abs(number(cell(('fig5_smc2_alpha_p0_deg_off',), 'steady error'))) / 7:.2f}",
    "report.slope_up": lambda: f"{number(cell(('smc2 nominal', 'uphill'), 'tracks')):.1f}",
    "report.slope_down": lambda: f"{number(cell(('smc2 nominal', 'downhill'), 'tracks')):.1f}",
    "report.slope_up_stays": lambda: f"{number(cell(('smc2 nominal', 'uphill'), 'stays up')):.1f}",
    "report.slope_down_stays": lambda: f"{number(cell(('smc2 nominal', 'downhill'), 'stays up')):.1f}",
    "report.smc1_up5_fall": lambda: f"{number(cell(('fig4_smc1_alpha_p5_deg_off',), 'outcome')):.1f}",
    "report.smc2_5_falls": lambda: span([number(cell((k,), "outcome")) for k in
                                         ("fig5_smc2_alpha_p5_deg_off", "fig5_smc2_alpha_m5_deg_off")], ".1f"),
    "report.smc2_flat_fall": lambda: f"{number(cell(('fig5_smc2_alpha_p0_deg_paper',), 'outcome')):.1f}",
    "report.f_exceeded": lambda: _monitor("share with", ".0f"),
    "report.delta_max": lambda: _monitor("max abs(Delta)", ".2f"),
    "report.reaching": lambda: _monitor("reaching", ".0f"),
    "report.causal_kept": lambda: report_match(r"With both bounds raised, (\d+ of \d+) falling cases stay up"),
    "report.causal_beta": lambda: span([number(cell((k,), "beta")) for k in runs_that_fall()], ".2f"),
    "report.causal_beta_only": lambda: str(sum(cell((k,), "beta raised").startswith("up") for k in runs_that_fall()))
    + f" of {len(runs_that_fall())}",
    "report.best_reading": lambda: report_match(r"reproduces the most claims: `([\w.]+)`"),
    "report.best_score": lambda: report_match(r"reproduces the most claims: `[\w.]+` \((\d+/\d+)\)"),
    "report.score_printed": lambda: _score("printed"),
    "report.score_swapped": lambda: _score("swapped"),
    "report.score_std": lambda: _score("std"),
    "report.best_missing": lambda: report_match(r"Claims it still does not reproduce: ([^\n]*)\.\n"),
    "report.lqr_fail_printed": lambda: report_match(r"reading `printed`: falls for \*\*(\d+/\d+)\*\*"),
    "report.lqr_fail_best": lambda: report_match(r"reading `(?!printed`)[\w.]+`: falls for \*\*(\d+/\d+)\*\*"),
    "report.up_printed": lambda: cell(("`printed`",), "stays up").split(": ", 1)[-1],
    "report.up_best": lambda: cell(("`" + VALUES["report.best_reading"]() + "`",), "stays up").split(": ", 1)[-1],
    "report.wall": lambda: report_match(r"Wall time ([\d.]+ min)"),
    "report.feasibility": lambda: "{}: {}".format(report_match(r"\(feasibility search\)\n\n\*\*(Yes|No):\*\* ([^\n]*)"),
                                                  report_match(r"\(feasibility search\)\n\n\*\*(?:Yes|No):\*\* ([^\n]*)")),
    "report.feasibility_size": _feasibility_size,
    "report.feasibility_points": lambda: report_match(r"Covered: (\d+ of the \d+ points of the design)"),
    # parameter tables of docs/MODEL.md, from mwip_fmi.core.params.SPECS
    "table.plant": lambda: _spec_table(_fields("PlantParams"), with_nominal=True),
    "table.disturbances": lambda: _spec_table(_fields("DisturbanceParams")),
    "table.initial": lambda: _spec_table(_fields("InitialState") + ["substeps"]),
    "table.controllers": lambda: _spec_table(_fields("SMC1Params") + [n for n in _fields("SMC2Params")
                                             if n not in _fields("SMC1Params")] + _fields("LQRParams")
                                             + _fields("PIDParams")),
    # docs/results/modelica_differences.csv (mwip-fmi compare-modelica)
    "modelica.open_1e-8": lambda: _e(max(_modelica("open_loop", rtol=1e-8))),
    "modelica.open_1e-12": lambda: _e(max(_modelica("open_loop", rtol=1e-12))),
    "modelica.smc1_th_b": lambda: _e(_modelica("smc1_lam1_5_flat", "plant.th_b", h=1e-3)[0]),
    "modelica.smc2_th_b": lambda: _e(_modelica("smc2_flat", "plant.th_b", h=1e-3)[0]),
    "modelica.ratio_states": lambda: _ratios(STATES),
    "modelica.ratio_tau": lambda: _ratios(("controller.tau",)),
    "modelica.open_table": _open_loop_table,
    "modelica.closed_table": _closed_loop_table,
    # the sources themselves
    "src.slave_lines": lambda: _slave_lines(),
    # benchmarks/bench_sweep.py and benchmarks/numba_vs_numpy.py (issue 15)
    "sweep.machine": lambda: conditions(_json("benchmarks/results/bench_sweep.json")["machine"]),
    **{f"sweep.rate.{e}.{w}": (lambda e=e, w=w: f"{_sweep_rate(e, w):,.0f}")
       for e in ("reference", "fmu", "batch") for w in (1, 2)},
    "sweep.runs20_per_s": lambda: f"{_sweep_rate('reference', 2) / 20000:.1f}",
    "sweep.batch_over_ref": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_over_reference']:.0f}x",
    "sweep.fmu_over_ref": lambda: f"{_json('benchmarks/results/bench_sweep.json')['fmu_over_reference']:.2f}x",
    **{f"sweep.scaling.{e}": (lambda e=e: f"{100 * _json('benchmarks/results/bench_sweep.json')['scaling'][e]:.0f} %")
       for e in ("reference", "fmu", "batch")},
    "sweep.batch_cost": lambda: _costs(_json("benchmarks/results/bench_sweep.json")["batch_sizes"]),
    "sweep.batch_cost_numpy": lambda: _costs(_json("benchmarks/results/bench_sweep.json")["batch_sizes_numpy"]),
    "sweep.compile_s": lambda: f"{_json('benchmarks/results/bench_sweep.json')['kernel']['compile_s']:.1f} s",
    "sweep.cached_s": lambda: f"{_json('benchmarks/results/bench_sweep.json')['kernel']['cached_load_s']:.2f} s",
    "sweep.batch_cpu": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_cpu_per_core']:,.0f}",
    "sweep.ref_cpu": lambda: f"{1e6 / _json('benchmarks/results/bench_sweep.json')['reference_cpu_us_per_run_step']:,.0f}",
    "sweep.ratio_cpu": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_over_reference_cpu']:.0f}x",
    "sweep.map_s": lambda: f"{_json('benchmarks/results/bench_sweep.json')['map']['wall_s']:.0f} s",
    "sweep.verdicts": lambda: ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in
                                        _json("benchmarks/results/bench_sweep.json")["checks"].items()),
    "numba.machine": lambda: conditions(_json("benchmarks/results/numba_vs_numpy.json")["machine"]),
    "numba.single": lambda: f"{_json('benchmarks/results/numba_vs_numpy.json')['numba_single_run_us_per_run_step']:.2f} us",
    "numba.batch": lambda: _costs(_json("benchmarks/results/numba_vs_numpy.json")["numpy_batch"]),
    "numba.compiled": lambda: _costs(_json("benchmarks/results/numba_vs_numpy.json")["compiled_batch"]),
    "numba.compiled_over_hand": lambda: "{:.1f}x".format(
        next(b["us_per_run_step"] for b in _json("benchmarks/results/numba_vs_numpy.json")["compiled_batch"]
             if b["runs"] == 1024) / _json("benchmarks/results/numba_vs_numpy.json")["numba_single_run_us_per_run_step"]),
    # bounds the tests assert
    # docs/results/compatibility.md (mwip-fmi compat)
    "compat.runs": lambda: _compat(r"(\d+ of \d+ runs passed)"),
    "compat.largest": lambda: _compat(r"per importer: ([^\n]+)\.\n"),
    "bound.libcosim": lambda: sci(asserted_constant("test_cosim.py", "LIBCOSIM_TOL")),
    "bound.fmpy_ssp": lambda: " to ".join(map(sci, asserted_constant("test_cosim.py", "FMPY_SSP_BAND"))),
    "bound.energy": lambda: sci(asserted_constant("test_core.py", "ENERGY_REL_TOL")),
    "bound.care_scipy": lambda: sci(asserted_constant("test_care.py", "SCIPY_REL_TOL")),
    "bound.swap_foreign": lambda: sci(asserted_constant("test_swap_foreign.py", "TRAJECTORY_REL_TOL")),
    "bound.me_wine": lambda: sci(asserted_constant("test_binaries.py", "ME_WINE_REL_TOL")),
    "bound.me_tol": lambda: sci(asserted_constant("third_party.py", "ME_TOL")),
    "bound.me_fmusim": lambda: sci(asserted_constant("third_party.py", "ME_FMUSIM_TOL")),
}


def _cosim(section: str, key: str, fmt: str) -> Callable[[], str]:
    """``key`` of ``section`` of the latest bench_cosim record (one run: its engines side by side)."""
    return lambda: format(_bench_records()[-1][section][key], fmt)


# bench_cosim.py's side-by-side table (issue 14): per-step CPU, ratios, memory, FMU-engine runs/s
for _label in ("master", "master_fmi3", "bare", "trivial", "fmpy_ssp", "libcosim", "reference", "base master",
               "base reference"):
    VALUES[f"bench.step.{_label.replace(' ', '_')}"] = _cosim("per_step_us", _label, ".1f")
for _key, _name in (("master / bare", "master_bare"), ("base master / master", "base_master"),
                    ("base reference / reference", "base_reference"),
                    ("engine runs/s / base engine runs/s", "engine")):
    VALUES[f"bench.ratio.{_name}"] = _cosim("ratios", _key, ".2f")
for _label in ("master", "base master"):
    VALUES[f"bench.bytes.{_label.replace(' ', '_')}"] = _cosim("marginal_bytes_per_point", _label, ".0f")
    for _stop in ("5.0", "20.0", "80.0"):
        VALUES[f"bench.rss.{_label.replace(' ', '_')}.{_stop[:-2]}"] = (
            lambda lb=_label, st=_stop: f"{_bench_records()[-1]['memory'][lb][st]['rss_peak_mb']:.1f}")
for _label in ("engine", "base engine"):
    VALUES[f"bench.runs.{_label.replace(' ', '_')}"] = _cosim("runs_per_cpu_s", _label, ".1f")
def _fmu_list() -> str:
    """Every FMU the build makes, with what it is (mwip_fmi.fmu.interface: the FMUs' own titles)."""
    from mwip_fmi.fmu.interface import kinds, model_name, title

    return "; ".join(f"`{model_name(k)}`: {title(k)}" for k in kinds())


VALUES["fmus.list"] = _fmu_list
# the conditions of the latest bench_cosim record (its side-by-side numbers are from that one run)
VALUES["bench.last_machine"] = lambda: conditions(_bench_records()[-1]["machine"])
VALUES["bench.ratio.fmi3_fmi2"] = lambda: "{:.2f}x".format(
    _bench_records()[-1]["per_step_us"]["master_fmi3"] / _bench_records()[-1]["per_step_us"]["master"])
VALUES["sweep.runs20_per_s.1"] = lambda: f"{_sweep_rate('reference', 1) / 20000:.1f}"


# --------------------------------------------------------------------------------------
# the include step
# --------------------------------------------------------------------------------------
def include(text: str, label: str = "") -> tuple[str, list[str]]:
    """``text`` with every marked value recomputed, and the list of values that changed."""
    changed: list[str] = []

    def repl(m: re.Match) -> str:
        name = m.group("name")
        if name not in VALUES:
            raise IncludeError(f"{label}: unknown value {name!r} (define it in docs/include.py)")
        try:
            new = VALUES[name]()
        except (IncludeError, KeyError, StopIteration) as e:
            raise IncludeError(f"{label}: value {name}: {e}") from e
        if new != m.group("text"):
            old = m.group("text")
            changed.append(f"{label}: {name}: " + (f"{old!r} -> {new!r}" if len(old) + len(new) < 160
                                                    else "differs from its source"))
        return f"<!-- value {name} -->{new}<!-- /value -->"

    return MARK.sub(repl, text), changed


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    check = "--check" in args
    stale: list[str] = []
    for rel in DOCS:
        path = ROOT / rel
        if not path.exists():
            continue
        text = path.read_text()
        new, changed = include(text, rel)
        stale += changed
        if changed and not check:
            path.write_text(new)
    for line in stale:
        print(line)
    if check and stale:
        print("stale values: run `python docs/include.py`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
