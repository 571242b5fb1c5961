"""``mwip-fmi compare-modelica``: compile, compare, and write the plots and tables."""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .compare import (
    CLOSED_LOOP_BOUND_PER_H,
    FALL_MARGIN,
    OPEN_LOOP_H,
    OPEN_LOOP_SIGNALS,
    OPEN_LOOP_SUBSTEPS,
    SCENARIOS,
    SIGNALS,
    STEPS,
    STOP,
    UNITS,
    ClosedLoopComparison,
    OpenLoopComparison,
    _on,
    check_closed_loop,
    closed_loop,
    open_loop,
)
from .compiler import RTOL_CLOSED, SOLVER, Compiler, CompileReport, compile_all, compiler_version


# --------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------
def compare_modelica(out_dir: str | Path, scenarios: Iterable[str] | None = None,
                     steps: Sequence[float] = STEPS, stop: float = STOP, build: bool = True,
                     build_dir: Path | None = None) -> dict[str, Any]:
    """Compile, compare open and closed loop, write plots and tables; return the numbers.

    Writes ``modelica_overlay.png``, ``modelica_convergence.png``, ``modelica_differences.md``
    and ``modelica_differences.csv`` into ``out_dir``.
    """
    from ..fmu.build import DEFAULT_OUT, build_fmus, build_ssps

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bdir = Path(build_dir or DEFAULT_OUT)
    if build:
        infos = build_fmus(bdir)
        problems = [p for i in infos for p in i.problems] + [p for i in build_ssps(bdir) for p in i.problems]
        if problems:
            raise RuntimeError("FMU/SSP build failed: " + "; ".join(problems))
    comp = Compiler()
    compiled = compile_all(compiler=comp)
    ol = open_loop(comp, build_dir=bdir)
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    cls = {n: closed_loop(n, steps, stop, comp, bdir) for n in names}
    numbers = _numbers(compiled, ol, cls)
    rows = _rows(ol, cls)
    files = {
        "csv": _write_csv(out / "modelica_differences.csv", rows),
        "markdown": _write_markdown(out / "modelica_differences.md", numbers, rows, ol, cls),
        "overlay": _plot_overlay(out / "modelica_overlay.png", ol, cls),
        "convergence": _plot_convergence(out / "modelica_convergence.png", cls),
    }
    numbers["files"] = {k: str(v) for k, v in files.items()}
    return numbers


def _numbers(compiled: dict[str, CompileReport], ol: OpenLoopComparison,
             cls: dict[str, ClosedLoopComparison]) -> dict[str, Any]:
    return {
        "compiler": compiler_version(),
        "solver": SOLVER,
        "compiled": {n: r.ok for n, r in compiled.items()},
        "open_loop": {"h": OPEN_LOOP_H, "substeps": OPEN_LOOP_SUBSTEPS,
                      "max_diff": {rtol: d for rtol, d in ol.max_diff.items()}, "scale": ol.scale},
        "closed_loop": {n: {"window": c.window, "max_diff": c.max_diff, "richardson": c.richardson,
                            "ratio": {h: {s: c.ratio(h, s) for s in SIGNALS} for h in c.pairs()},
                            "fall_time": c.fall_time, "violations": check_closed_loop(c)}
                        for n, c in cls.items()},
    }


_CSV_FIELDS = ("comparison", "h_s", "rtol", "signal", "unit", "max_abs_diff", "ratio_to_h_over_2",
               "richardson_residual", "bound", "window_s")


def _rows(ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> list[dict[str, Any]]:
    rows = []
    for rtol, d in ol.max_diff.items():
        for s, e in d.items():
            rows.append(dict(comparison="open_loop", h_s=OPEN_LOOP_H, rtol=rtol, signal=s, unit=UNITS[s],
                             max_abs_diff=e, ratio_to_h_over_2="", richardson_residual="", bound="",
                             window_s=ol.profile["stop"]))
    for n, c in cls.items():
        for h in c.steps:
            for s in SIGNALS:
                ratio = c.ratio(h, s) if h in c.pairs() else ""
                rich = c.richardson.get(h, {}).get(s, "")
                rows.append(dict(comparison=n, h_s=h, rtol=RTOL_CLOSED, signal=s, unit=UNITS[s],
                                 max_abs_diff=c.max_diff[h][s], ratio_to_h_over_2=ratio,
                                 richardson_residual=rich, bound=CLOSED_LOOP_BOUND_PER_H[s] * h,
                                 window_s=c.window))
    return rows


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def _g(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _write_markdown(path: Path, numbers: dict[str, Any], rows: list[dict[str, Any]],
                    ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> Path:
    ok = sum(numbers["compiled"].values())
    lines = [f"# Modelica reference vs FMUs ({numbers['compiler']}, solver {SOLVER})", "",
             f"Compiled {ok}/{len(numbers['compiled'])} models and blocks of modelica/MWIP.", "",
             "## Open loop: plant FMU vs MWIP.Examples.OpenLoop", "",
             f"FMU step {OPEN_LOOP_H:g} s (exact zero-order hold of the piecewise-constant torque), "
             f"RK4 with {OPEN_LOOP_SUBSTEPS} substeps; horizon {ol.profile['stop']:g} s.", "",
             "| rtol = atol | " + " | ".join(f"{s} ({UNITS[s]})" for s in OPEN_LOOP_SIGNALS) + " |",
             "|---|" + "---|" * len(OPEN_LOOP_SIGNALS)]
    for rtol, d in ol.max_diff.items():
        lines.append(f"| {rtol:g} | " + " | ".join(f"{d[s]:.2e}" for s in OPEN_LOOP_SIGNALS) + " |")
    lines += ["", "## Closed loop: continuous Modelica controller vs FMU co-simulation (sample and hold every h)",
              "", "Each cell: e(h) = max |FMU(h) - Modelica| over the window; (xR) = e(h)/e(h/2), 2 for a "
              "first-order difference; [R r] in the row of h: r = max |2 FMU(h) - FMU(2h) - Modelica|, "
              "the Richardson residual (O(h^2)). Runs that fall are compared up to "
              f"{FALL_MARGIN:g} s before the fall.", "",
              "| scenario | window (s) | h (s) | " + " | ".join(SIGNALS) + " |",
              "|---|---|---|" + "---|" * len(SIGNALS)]
    for n, c in cls.items():
        for h in c.steps:
            cells = []
            for s in SIGNALS:
                cell = f"{c.max_diff[h][s]:.3g}"
                if h in c.pairs():
                    cell += f" (x{c.ratio(h, s):.2f})"
                if h in c.richardson:
                    cell += f" [R {c.richardson[h][s]:.1e}]"
                cells.append(cell)
            lines.append(f"| {n} | {c.window:g} | {h:g} | " + " | ".join(cells) + " |")
    lines += ["", "Stated bound: max |FMU(h) - Modelica| <= K h with K = "
              + ", ".join(f"{K:g} for {s}" for s, K in CLOSED_LOOP_BOUND_PER_H.items()) + "."]
    falls = [(n, c.fall_time) for n, c in cls.items() if c.fall_time]
    if falls:
        lines += ["", "Falls (|th_b| >= 90 deg): " + "; ".join(
            f"{n}: " + ", ".join(f"{k} {v:.4f} s" for k, v in f.items()) for n, f in falls)]
    viol = [v for c in cls.values() for v in check_closed_loop(c)]
    lines += ["", "Violations: " + ("none" if not viol else "; ".join(viol)), ""]
    path.write_text("\n".join(lines))
    return path


def _plot_overlay(path: Path, ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]) -> Path:
    import matplotlib.pyplot as plt

    fig = figure_overlay(ol, cls)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_overlay(ol: OpenLoopComparison, cls: dict[str, ClosedLoopComparison]):
    """The FMUs over the Modelica models (not saved): th_b in rad, as every other figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 1 + len(cls)
    fig, axes = plt.subplots(n, 3, figsize=(14, 2.3 * n), squeeze=False)
    rtol = min(ol.max_diff)
    mo = ol.modelica[rtol]
    ax = axes[0]
    ax[0].plot(ol.time, ol.fmu["plant.th_b"], "C0", label="plant FMU")
    ax[0].plot(mo.time, mo["plant.th_b"], "k:", label="Modelica")
    ax[1].plot(ol.time, ol.fmu["plant.dth_w"], "C0", mo.time, mo["plant.dth_w"], "k:")
    for r, m in ol.modelica.items():
        ax[2].semilogy(ol.time, np.abs(m["plant.th_b"] - ol.fmu["plant.th_b"]) + 1e-18, label=f"rtol {r:g}")
    ax[0].set_title("open loop: th_b (rad)")
    ax[1].set_title("open loop: dth_w (rad/s)")
    ax[2].set_title("|th_b FMU - Modelica| (rad)")
    ax[0].legend(fontsize=7)
    ax[2].legend(fontsize=7)
    for row, (name, c) in zip(axes[1:], cls.items()):
        h_mid = sorted(c.steps)[len(c.steps) // 2]
        f = c.fmu[h_mid]
        row[0].plot(f["time"], f["plant.th_b"], "C0", label=f"FMU co-sim h = {h_mid:g} s")
        row[0].plot(c.modelica.time, c.modelica["plant.th_b"], "k:", label="Modelica (continuous)")
        row[1].plot(f["time"], f["plant.dth_w"], "C0", c.modelica.time, c.modelica["plant.dth_w"], "k:")
        for h in c.steps:
            fh = c.fmu[h]
            keep = fh["time"] <= c.window + 1e-9
            idx = _on(c.modelica.time, fh["time"][keep])
            row[2].semilogy(fh["time"][keep], np.abs(fh["plant.th_b"][keep] - c.modelica["plant.th_b"][idx]) + 1e-18,
                            lw=0.8, label=f"h = {h:g} s")
        if c.window < float(f["time"][-1]) - 1e-9:  # a run that fell: mark the compared window
            for ax in row:
                ax.axvline(c.window, color="0.5", lw=0.8, ls="--")
        row[0].set_title(f"{c.scenario.title}: th_b (rad)")
        row[1].set_title("dth_w (rad/s)")
        row[2].set_title("|th_b FMU - Modelica| (rad)")
        row[0].legend(fontsize=7)
        row[2].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def _plot_convergence(path: Path, cls: dict[str, ClosedLoopComparison]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(SIGNALS), figsize=(3.2 * len(SIGNALS), 3.2))
    for ax, s in zip(axes, SIGNALS):
        for i, (name, c) in enumerate(cls.items()):
            hs = np.array(c.steps)
            ax.loglog(hs, [c.max_diff[h][s] for h in c.steps], "o-", color=f"C{i}", ms=3, lw=0.8, label=name)
        hs = np.array(STEPS)
        ax.loglog(hs, CLOSED_LOOP_BOUND_PER_H[s] * hs, "k--", lw=1, label="bound K h")
        ax.set_title(f"max |d {s}| ({UNITS[s]})", fontsize=9)
        ax.set_xlabel("h (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------
def _cli(args: argparse.Namespace) -> int:
    numbers = compare_modelica(args.out, scenarios=args.scenario or None, stop=args.stop)
    print(Path(numbers["files"]["markdown"]).read_text())
    print("wrote " + ", ".join(numbers["files"].values()))
    failed = [n for n, ok in numbers["compiled"].items() if not ok]
    viol = [v for c in numbers["closed_loop"].values() for v in c["violations"]]
    return 1 if failed or viol else 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare-modelica`` to an argparse subparsers object."""
    p = subparsers.add_parser("compare-modelica",
                              help="compile modelica/MWIP with rumoca and compare it with the FMUs")
    p.add_argument("--out", default="build/modelica", help="output folder (default: build/modelica)")
    p.add_argument("--scenario", action="append", choices=list(SCENARIOS),
                   help="closed-loop scenario to compare (repeatable; default: all)")
    p.add_argument("--stop", type=float, default=STOP, help=f"closed-loop horizon in s (default: {STOP:g})")
    p.set_defaults(func=_cli)
    g = subparsers.add_parser("generate-modelica",
                              help="rewrite the Modelica package's parameter defaults from the specs")
    g.set_defaults(func=_generate)
    return p


def _generate(args: argparse.Namespace) -> int:
    from .defaults import write

    for path in write():
        print(f"updated {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mwip_fmi.modelica [--out DIR]``: the same as ``mwip-fmi compare-modelica``."""
    parser = argparse.ArgumentParser(prog="python -m mwip_fmi.modelica")
    sub = parser.add_subparsers(dest="command")
    register_cli(sub)
    args = parser.parse_args(["compare-modelica", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)
