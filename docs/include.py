#!/usr/bin/env python3
"""Numbers the docs quote, taken from the files that measured them (issue 16).

In a Markdown file a quoted number is written as ``<!-- value NAME -->3.63 s<!-- /value -->``;
NAME is one of ``VALUES`` below, computed from a generated file:

* ``benchmarks/results/bench_cosim.json``: ``python benchmarks/bench_cosim.py --json ...``;
* ``benchmarks/results/commands.json``: ``python benchmarks/time_commands.py`` (wall and CPU
  time of the long commands, each record with its machine and load);
* ``report/REPORT.md``: ``mwip-fmi reproduce --out report``;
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
DOCS = ("README.md", "docs/IMPORT_GUIDE.md", "docs/modelica.md", "docs/MODEL.md", "modelica/README.md")
MARK = re.compile(r"<!-- value (?P<name>[\w.-]+) -->(?P<text>.*?)<!-- /value -->", re.S)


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


def _bench(name: str, key: str) -> float:
    return _json("benchmarks/results/bench_cosim.json")["results"][name][key]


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


def _cmd_time(name: str) -> str:
    recs = _cmd(name)
    loads = [r["machine"]["load_avg"][0] for r in recs]
    return (f"{_minutes_or_seconds([r['wall_s'] for r in recs])} wall, "
            f"{_minutes_or_seconds([r['cpu_s'] for r in recs])} CPU "
            f"({len(recs)} run{'s' if len(recs) > 1 else ''}, {recs[-1]['machine']['cores']} cores, "
            f"load average {span(loads, '.1f')} at the start)")


def _monitor(column: str, fmt: str, k: int = 0) -> str:
    return span([number(cell((key,), column), k) for key in runs_that_fall()], fmt)


def _readings(controller: str, slope: str, column: str) -> str:
    return cell((controller, slope), column)


VALUES: dict[str, Callable[[], str]] = {
    # benchmarks/bench_cosim.py --json
    "bench.machine": lambda: conditions(_json("benchmarks/results/bench_cosim.json")["machine"]),
    "bench.repeat": lambda: str(_json("benchmarks/results/bench_cosim.json")["repeat"]),
    "bench.fmu_best": lambda: f"{_bench('fmu_cosim_20s', 'best_s'):.2f} s",
    "bench.fmu_median": lambda: f"{_bench('fmu_cosim_20s', 'median_s'):.2f} s",
    "bench.fmu_target": lambda: f"{_bench('fmu_cosim_20s', 'target_s'):g} s",
    "bench.fmu_verdict": lambda: "met" if _bench("fmu_cosim_20s", "ok") else "MISSED",
    "bench.fmu_steps": lambda: f"{20000 / _bench('fmu_cosim_20s', 'best_s'):,.0f}",
    "bench.ref_best": lambda: f"{_bench('reference_20s', 'best_s'):.2f} s",
    "bench.ref_target": lambda: f"{_bench('reference_20s', 'target_s'):g} s",
    "bench.ref_verdict": lambda: "met" if _bench("reference_20s", "ok") else "MISSED",
    "bench.rss": lambda: f"{_json('benchmarks/results/bench_cosim.json')['rss_growth_mb']:.1f} MB",
    "bench.rss_target": lambda: f"{_json('benchmarks/results/bench_cosim.json')['rss_target_mb']:g} MB",
    "bench.base": lambda: str(_json("benchmarks/results/bench_cosim.json")["base"]),
    "bench.bytes_target": lambda: f"{_json('benchmarks/results/bench_cosim.json')['bytes_target']:g}",
    # benchmarks/time_commands.py
    "time.reproduce": lambda: _cmd_time("reproduce"),
    "time.build": lambda: _cmd_time("build"),
    "time.tests": lambda: _cmd_time("tests"),
    "time.test_modelica": lambda: _cmd_time("test_modelica"),
    "time.test_docs": lambda: _cmd_time("test_docs"),
    "time.compare_modelica": lambda: _cmd_time("compare_modelica"),
    # report/REPORT.md (mwip-fmi reproduce)
    "report.smc1_err_5": lambda: f"{number(cell(('steady_smc1_lam1_5_100_s_off',), 'steady error')):+.3f}",
    "report.smc1_err_15": lambda: f"{number(cell(('steady_smc1_lam1_15_100_s_off',), 'steady error')):+.3f}",
    "report.settle_5": lambda: f"{number(cell(('fig3_smc1_lam1_5_off',), '2 % settling')):.1f}",
    "report.settle_15": lambda: f"{number(cell(('fig3_smc1_lam1_15_off',), '2 % settling')):.1f}",
    "report.peak_5": lambda: f"{number(cell(('fig3_smc1_lam1_5_off',), 'peak')):.3f}",
    "report.peak_15": lambda: f"{number(cell(('fig3_smc1_lam1_15_off',), 'peak')):.3f}",
    "report.eq_run_5": lambda: f"{after(cell(('The steady state of SMC1',), 'what we measured'), 'run'):.3f}",
    "report.eq21_5": lambda: f"{after(cell(('The steady state of SMC1',), 'what we measured'), '(21)'):.3f}",
    "report.smc2_err_pct": lambda: f"{100 * abs(number(cell(('fig5_smc2_alpha_p0_deg_off',), 'steady error'))) / 7:.2f}",
    "report.slope_up": lambda: f"{number(cell(('SMC2', 'nominal', 'uphill'), 'max')):.1f}",
    "report.slope_down": lambda: f"{number(cell(('SMC2', 'nominal', 'downhill'), 'max')):.1f}",
    "report.smc1_up5_fall": lambda: f"{number(cell(('fig4_smc1_alpha_p5_deg_off',), 'outcome')):.1f}",
    "report.smc2_5_falls": lambda: span([number(cell((k,), "outcome")) for k in
                                         ("fig5_smc2_alpha_p5_deg_off", "fig5_smc2_alpha_m5_deg_off")], ".1f"),
    "report.smc2_flat_fall": lambda: f"{number(cell(('fig5_smc2_alpha_p0_deg_paper',), 'outcome')):.1f}",
    "report.f_exceeded": lambda: _monitor("share with", ".0f"),
    "report.delta_max": lambda: _monitor("max abs(Delta)", ".2f"),
    "report.reaching": lambda: _monitor("reaching", ".0f"),
    "report.smc2_flat_redrawn": lambda: _readings("SMC2", "+0", "noise redrawn"),
    "report.smc2_flat_bias": lambda: _readings("SMC2", "+0", "noise drawn once"),
    "report.smc1_up5_redrawn": lambda: _readings("SMC1 lam1 = 5", "+5", "noise redrawn"),
    "report.smc1_up5_bias": lambda: _readings("SMC1 lam1 = 5", "+5", "noise drawn once"),
    # benchmarks/bench_sweep.py and benchmarks/numba_vs_numpy.py (issue 15)
    "sweep.machine": lambda: conditions(_json("benchmarks/results/bench_sweep.json")["machine"]),
    **{f"sweep.rate.{e}.{w}": (lambda e=e, w=w: f"{_sweep_rate(e, w):,.0f}")
       for e in ("reference", "fmu", "batch") for w in (1, 2)},
    "sweep.runs20_per_s": lambda: f"{_sweep_rate('reference', 2) / 20000:.1f}",
    "sweep.batch_over_ref": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_over_reference']:.0f}x",
    "sweep.fmu_over_ref": lambda: f"{_json('benchmarks/results/bench_sweep.json')['fmu_over_reference']:.2f}x",
    **{f"sweep.scaling.{e}": (lambda e=e: f"{100 * _json('benchmarks/results/bench_sweep.json')['scaling'][e]:.0f} %")
       for e in ("reference", "fmu", "batch")},
    "sweep.batch_cost": lambda: ", ".join(f"{b['us_per_run_step']:.2f} us ({b['runs']} runs)" for b in
                                          _json("benchmarks/results/bench_sweep.json")["batch_sizes"]),
    "sweep.batch_cpu": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_cpu_per_core']:,.0f}",
    "sweep.ref_cpu": lambda: f"{1e6 / _json('benchmarks/results/bench_sweep.json')['reference_cpu_us_per_run_step']:,.0f}",
    "sweep.ratio_cpu": lambda: f"{_json('benchmarks/results/bench_sweep.json')['batch_over_reference_cpu']:.0f}x",
    "sweep.map_s": lambda: f"{_json('benchmarks/results/bench_sweep.json')['map']['wall_s']:.0f} s",
    "sweep.verdicts": lambda: ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in
                                        _json("benchmarks/results/bench_sweep.json")["checks"].items()),
    "numba.single": lambda: f"{_json('benchmarks/results/numba_vs_numpy.json')['numba_single_run_us_per_run_step']:.2f} us",
    "numba.batch": lambda: ", ".join(f"{b['us_per_run_step']:.2f} us ({b['runs']} runs)" for b in
                                     _json("benchmarks/results/numba_vs_numpy.json")["numpy_batch"]),
    # bounds the tests assert
    "bound.libcosim": lambda: sci(asserted_constant("test_cosim.py", "LIBCOSIM_TOL")),
    "bound.fmpy_ssp": lambda: " to ".join(map(sci, asserted_constant("test_cosim.py", "FMPY_SSP_BAND"))),
    "bound.energy": lambda: sci(asserted_constant("test_core.py", "ENERGY_REL_TOL")),
}


def _cosim(section: str, key: str, fmt: str) -> Callable[[], str]:
    return lambda: format(_json("benchmarks/results/bench_cosim.json")[section][key], fmt)


# bench_cosim.py's side-by-side table (issue 14): per-step CPU, ratios, memory, FMU-engine runs/s
for _label in ("master", "bare", "trivial", "fmpy_ssp", "libcosim", "reference", "base master", "base reference"):
    VALUES[f"bench.step.{_label.replace(' ', '_')}"] = _cosim("per_step_us", _label, ".1f")
for _key, _name in (("master / bare", "master_bare"), ("base master / master", "base_master"),
                    ("base reference / reference", "base_reference"),
                    ("engine runs/s / base engine runs/s", "engine")):
    VALUES[f"bench.ratio.{_name}"] = _cosim("ratios", _key, ".2f")
for _label in ("master", "base master"):
    VALUES[f"bench.bytes.{_label.replace(' ', '_')}"] = _cosim("marginal_bytes_per_point", _label, ".0f")
    for _stop in ("5.0", "20.0", "80.0"):
        VALUES[f"bench.rss.{_label.replace(' ', '_')}.{_stop[:-2]}"] = (
            lambda lb=_label, st=_stop: f"{_json('benchmarks/results/bench_cosim.json')['memory'][lb][st]['rss_peak_mb']:.1f}")
for _label in ("engine", "base engine"):
    VALUES[f"bench.runs.{_label.replace(' ', '_')}"] = _cosim("runs_per_cpu_s", _label, ".1f")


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
            changed.append(f"{label}: {name}: {m.group('text')!r} -> {new!r}")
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
