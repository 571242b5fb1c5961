"""``mwip-fmi map``: stability maps over two parameters, every controller side by side.

Each controller's map is a resumable study (:func:`mwip_fmi.studies.sweep.run_study`) with one run per
grid point, run ``i`` seeded ``seed + i`` (the same disturbance draws for every controller).
A cell falls (shaded by its fall time), stays up, or tracks (stays up and ends within 5 % of
dth_w*).  When one axis is the slope, the largest slope that each controller takes at each
value of the other axis is drawn as a curve, by ``reproduce``'s rule (stays up; or tracks:
settles and ends within 50 % of dth_w*), reading the grid outwards from the flattest slope.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core.params import SPECS, ParameterError
from ..cosim import exits
from . import executors
from .outcome import TRACK, tracks
from .plan import Axis, Plan, controllers
from .store import StudyMismatch, read_table
from .sweep import add_executor_options, executor_options, run_study

DEFAULT_X = "alpha_deg=-45:45:19"
DEFAULT_Y = "m_b=100:400:13"
COLORS = {"tracks": (0.30, 0.69, 0.31), "up": (0.98, 0.80, 0.25), "error": (0.55, 0.55, 0.55)}


MAX_AXIS_POINTS = 10_000


def parse_axis(text: str, what: str) -> Axis:
    """``NAME=A:B:N`` (N points from A to B) or ``NAME=V1,V2,...``; ``NAME_deg`` for degrees of a radian
    parameter.  Values are sorted (a map's axes run one way)."""
    name, eq, spec = text.partition("=")
    if not eq:
        raise ParameterError(f"{what} {text!r}: expected NAME=A:B:N or NAME=V1,V2,...")
    degrees = name.endswith("_deg") and name[:-4] in SPECS and SPECS[name[:-4]].unit == "rad"
    base = name[:-4] if degrees else name
    parts = spec.split(":")
    try:
        if len(parts) == 3:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 2 or not (math.isfinite(a) and math.isfinite(b)) or a == b:
                raise ValueError
            if n > MAX_AXIS_POINTS:  # refused before the values are made
                raise OverflowError
            values = tuple(float(v) for v in np.linspace(a, b, n))
        else:
            values = tuple(float(v) for v in spec.split(",") if v.strip())
    except OverflowError:
        raise ParameterError(f"{what} {text!r}: more than {MAX_AXIS_POINTS} points; use fewer points") from None
    except ValueError:
        raise ParameterError(f"{what} {text!r}: expected NAME=A:B:N (finite A != B, N >= 2 points) "
                             "or NAME=V1,V2,...") from None
    return Axis(base, tuple(sorted(values)), degrees=degrees)


def _is_slope(a: Axis) -> bool:
    return a.name == "alpha"


@dataclass
class MapResult:
    x: Axis
    y: Axis
    controllers: tuple[str, ...]
    tables: dict[str, Path] = field(default_factory=dict)
    grids: dict[str, list[list[dict[str, Any]]]] = field(default_factory=dict)  # [iy][ix] rows
    pngs: list[Path] = field(default_factory=list)
    slopes: dict[str, Any] = field(default_factory=dict)
    verified: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False


def run_map(x: Axis, y: Axis, kinds: tuple[str, ...] | None = None, out: str | Path = "out/map",
            disturbances: str = "paper", engine: str = "batch", t_stop: float = 20.0, seed: int = 0,
            log: Callable[[str], None] = print, jobs: int | None = None, scheduler: str | None = None,
            workers: int | None = None, cluster: dict[str, Any] | None = None, **study: Any) -> MapResult:
    """Run the map of every controller in ``kinds`` (default: all), then draw it."""
    kinds = tuple(kinds or controllers())
    if x.name == y.name:
        raise ParameterError(f"the map's two axes are both {x.name}")
    out = Path(out)
    res = MapResult(x, y, kinds)
    ex = executors.make(jobs, scheduler, workers, **(cluster or {}))
    try:
        for kind in kinds:
            plan = Plan(kind, (y, x), seeds=None, study_seed=seed, disturbances=disturbances, engine=engine,
                        t_stop=t_stop)
            log(f"{kind}: {len(plan)} runs")
            r = run_study(plan, out / kind, name="map", executor=ex, log=log, **study)
            res.tables[kind] = r.path
            v = r.verification
            if v:
                log(f"  verified {len(v['runs'])} runs through the FMUs: largest difference {v['max_difference']:.3g}"
                    + ("" if v["ok"] else " FAILED"))
                res.verified[kind] = v
            if r.interrupted:
                res.interrupted = True
                return res
    finally:
        if not res.interrupted:
            ex.close()
    for kind, path in res.tables.items():
        rows = {int(r["index"]): r for r in read_table(path)}
        res.grids[kind] = [[rows[iy * len(x.values) + ix] for ix in range(len(x.values))] for iy in range(len(y.values))]
    res.pngs.append(plot_map(res, out / f"map_{x.label}_{y.label}.png", disturbances, t_stop))
    slope, other = (x, y) if _is_slope(x) else (y, x) if _is_slope(y) else (None, None)
    if slope is not None:
        res.slopes = max_slopes(res, slope, other)
        res.pngs.append(plot_slopes(res, slope, other, out / f"max_slope_{other.label}.png"))
        (out / f"max_slope_{other.label}.json").write_text(json.dumps(_none_for_nan(res.slopes), indent=1))
    return res


def slope_rule() -> tuple[float, float, float]:
    """``reproduce``'s slope-search settings (SLOPE_T_STOP, SLOPE_SETTLE, SLOPE_TRACK) from mwip_fmi.studies.study."""
    from .study import SLOPE_SETTLE, SLOPE_T_STOP, SLOPE_TRACK

    return SLOPE_T_STOP, SLOPE_SETTLE, SLOPE_TRACK


def holds(row: dict[str, Any]) -> bool:
    """``reproduce``'s slope rule (:func:`mwip_fmi.studies.study.slope_holds`) on a study row."""
    from .study import slope_holds

    return slope_holds(row["status"], row["ptp_dth_w_5s"], row["final_dth_w"])


def max_slopes(res: MapResult, slope: Axis, other: Axis) -> dict[str, Any]:
    """Per controller and value of the other axis: the largest slope (deg) up and down that
    stays up, that tracks (the map's green cells: :func:`tracks`) and that holds by :func:`holds`,
    reading the grid outwards from the flattest slope (NaN, shown as "none", where not even the
    flattest slope does)."""
    deg = [v if slope.degrees else math.degrees(v) for v in slope.values]
    out: dict[str, Any] = {"axis": other.label, "values": list(other.values), "slope_axis": slope.label,
                           "spacing_deg": float(np.max(np.diff(sorted(deg)))) if len(deg) > 1 else math.nan}
    for kind, grid in res.grids.items():
        per: dict[str, list[float]] = {}
        for j, _ in enumerate(other.values):
            cells = [(deg[i], grid[j][i] if slope is res.x else grid[i][j]) for i in range(len(deg))]
            for direction, name in ((1, "up"), (-1, "down")):
                side = sorted((c for c in cells if c[0] * direction >= 0), key=lambda c: abs(c[0]))
                for crit, test in (("stays_up", lambda r: r["status"] == "completed"), ("tracks", tracks),
                                   ("holds", holds)):
                    best = math.nan  # "none": not even the flattest slope passes (0 would mean flat passes)
                    for d, row in side:
                        if not test(row):
                            break
                        best = abs(d)
                    per.setdefault(f"{name}_{crit}", []).append(best)
        out[kind] = per
    return out


def _falls():
    """Fall-time colours: dark red (falls at once) to pink (falls late), never white."""
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    return ListedColormap(colormaps["Reds_r"](np.linspace(0.1, 0.75, 256)))


def _cells(grid: list[list[dict[str, Any]]], t_stop: float) -> np.ndarray:
    falls = _falls()
    img = np.empty((len(grid), len(grid[0]), 3))
    for iy, row in enumerate(grid):
        for ix, r in enumerate(row):
            if r["status"] == "fallen":
                img[iy, ix] = falls(min(1.0, r["stop_time"] / t_stop))[:3]
            else:
                img[iy, ix] = COLORS["error" if r["status"] == "error" else "tracks" if tracks(r) else "up"]
    return img


def _position(axis: Axis, v: float) -> float | None:
    """Where value ``v`` (the axis' units) sits in cell coordinates, or None outside the axis."""
    vals = axis.values
    if not vals[0] <= v <= vals[-1]:
        return None
    return float(np.interp(v, vals, np.arange(len(vals))))


def _marks(a: Axis) -> tuple[float, float]:
    """The printed (Table II, actual) value and the nominal value of an axis, in its units."""
    s = SPECS[a.name]
    actual, nominal = s.default, s.nominal if s.nominal is not None else s.default
    return (math.degrees(actual), math.degrees(nominal)) if a.degrees else (actual, nominal)


SHORT = {"m_b": "body mass", "I_b": "body inertia", "m_w": "wheel mass", "I_w": "wheel inertia", "r": "wheel radius",
         "l": "axle to CoG", "alpha": "slope", "D_w": "ground damping", "D_b": "drive damping", "g": "gravity"}
"""Short names of the parameters a map is usually drawn over (else the spec's description)."""
GREEK = {"alpha", "beta", "eta", "mu", "lam", "tau", "phi", "theta"}


def symbol(name: str) -> str:
    r"""Mathtext of a parameter name: m_b -> $m_\mathrm{b}$, alpha -> $\alpha$; other names as they are."""
    head, _, sub = name.partition("_")
    if not head.isalpha() or (sub and not sub.isalnum()):
        return name
    head = rf"\{head}" if head in GREEK else head
    return f"${head}_\\mathrm{{{sub}}}$" if sub else f"${head}$"


def axis_label(a: Axis) -> str:
    r"""Name, symbol and unit from the specs: 'body mass $m_\mathrm{b}$ (kg)', 'slope $\alpha$ (deg)'."""
    spec = SPECS[a.name]
    unit = "deg" if a.degrees else spec.unit
    words = SHORT.get(a.name) or spec.description.split(",")[0].split(" (")[0].removeprefix("actual ")
    return f"{words} {symbol(a.name)}" + ("" if unit in ("", "1") else f" ({unit})")


def shares(grid: list[list[dict[str, Any]]]) -> dict[str, float]:
    """Fractions of a map's cells that track, stay up without tracking, fall, or fail (error)."""
    rows = [r for line in grid for r in line]
    n = len(rows) or 1
    count = {"tracks": 0, "up": 0, "falls": 0, "error": 0}
    for r in rows:
        count["falls" if r["status"] == "fallen" else "error" if r["status"] == "error" else
              "tracks" if tracks(r) else "up"] += 1
    return {k: v / n for k, v in count.items()}


def plot_map(res: MapResult, path: Path, disturbances: str, t_stop: float) -> Path:
    """One panel per controller (two per row); falls shaded by fall time; Table II and nominal
    points marked; the legend lists only what is drawn."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    x, y = res.x, res.y
    n = len(res.grids)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols + 1.4, 3.4 * rows + 1.3), sharex=True, sharey=True,
                             squeeze=False, layout="constrained")
    (ax_actual, ax_nominal) = _marks(x), _marks(y)
    seen = {"tracks": False, "up": False, "error": False, "falls": False}
    markers: dict[str, Any] = {}
    for ax, (kind, grid) in zip(axes.flat, res.grids.items()):
        for k, v in shares(grid).items():
            seen[k] = seen[k] or v > 0
        ax.imshow(_cells(grid, t_stop), origin="lower", aspect="auto", interpolation="nearest")
        ax.set_title(kind.upper())
        for axis, setter, lim in ((x, ax.set_xticks, ax.set_xticklabels), (y, ax.set_yticks, ax.set_yticklabels)):
            step = max(1, math.ceil(len(axis.values) / 5))
            idx = list(range(0, len(axis.values), step))
            setter(idx)
            lim([f"{axis.values[i]:g}" for i in idx])
        for (vx, vy), marker, label in (((ax_actual[0], ax_nominal[0]), "*", "Table II body (printed)"),
                                        ((ax_actual[1], ax_nominal[1]), "o", "nominal model")):
            px, py = _position(x, vx), _position(y, vy)
            if px is not None and py is not None:
                markers[label] = ax.plot(px, py, marker, color="white", markeredgecolor="black",
                                         markersize=12 if marker == "*" else 8, label=label, linestyle="none")[0]
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(axis_label(x))
    for ax in axes[:, 0]:
        ax.set_ylabel(axis_label(y))
    handles = [Patch(color=COLORS[k], label=text) for k, text in
               (("tracks", f"tracks (ends within {100 * TRACK:.0f} % of " + r"$\dot\theta_\mathrm{w}^*$)"),
                ("up", "stays up"), ("error", "invalid / error")) if seen[k]]
    handles += list(markers.values())
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3), frameon=False)
    if seen["falls"]:
        sm = ScalarMappable(Normalize(0, t_stop), _falls())
        sm.set_array([])
        fig.colorbar(sm, ax=axes, shrink=0.8, pad=0.02).set_label("falls: fall time (s)")
    fig.suptitle(f"Stability map, disturbances '{disturbances}', {t_stop:g} s runs")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_slopes(res: MapResult, slope: Axis, other: Axis, path: Path) -> Path:
    """:func:`figure_slopes` saved as a PNG."""
    import matplotlib.pyplot as plt

    fig = figure_slopes(res, slope, other)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def any_holds(res: MapResult) -> bool:
    """Whether some cell of some map holds by reproduce's rule (with the map's disturbances, often none)."""
    return any(not math.isnan(v) for k in res.grids for key in ("up_holds", "down_holds") for v in res.slopes[k][key])


def figure_slopes(res: MapResult, slope: Axis, other: Axis):
    """The largest slope per controller against the other axis, up and down (not saved): tracks
    (solid, the map's green), holds (dashed, drawn only where some cell holds) and stays up
    (dotted); a grey dashed line marks where the grid ends (a curve on it may go further).  The
    title defines exactly the criteria drawn."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = [abs(v if slope.degrees else math.degrees(v)) for v in slope.values]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), sharey=True, layout="constrained")
    for ax, side in zip(axes, ("up", "down")):
        edge = max((d for d, v in zip(deg, slope.values) if (v >= 0) == (side == "up")), default=max(deg))
        for n, kind in enumerate(res.grids):
            c = f"C{n}"
            for crit, style, what in (("tracks", "-o", "tracks"), ("holds", "--s", "holds"),
                                      ("stays_up", ":", "stays up")):
                vals = np.asarray(res.slopes[kind][f"{side}_{crit}"], dtype=float)
                if np.isfinite(vals).any():  # a curve that is 'none' everywhere draws nothing: no legend entry
                    ax.plot(other.values, vals, style, color=c, markersize=3, label=f"{kind.upper()} {what}")
        ax.axhline(edge, color="0.4", linestyle="--", linewidth=1, label=f"grid ends ({edge:g} deg)")
        ax.set_title("uphill" + r" ($\alpha > 0$)" if side == "up" else "downhill" + r" ($\alpha < 0$)")
        ax.set_xlabel(axis_label(other))
        ax.grid(alpha=0.3)
        ax.set_ylim(0, edge * 1.12)
    axes[0].set_ylabel(r"largest slope $|\alpha|$ (deg)")
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=4, frameon=False)
    ref = r"$\dot\theta_\mathrm{w}^*$"
    rules = [f"tracks = stays up and ends within 5 % of {ref}"]
    if any_holds(res):
        rules.append(f"holds = also settles and ends within 50 % of {ref}")
    fig.suptitle(f"Largest slope from the map (grid spacing {res.slopes['spacing_deg']:g} deg)\n" + "; ".join(rules),
                 fontsize=10)
    return fig


def _deg(v: float) -> str:
    return "none" if math.isnan(v) else f"{v:g}"


def _none_for_nan(v: Any) -> Any:
    """JSON has no NaN: a slope limit that does not exist is null."""
    if isinstance(v, dict):
        return {k: _none_for_nan(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_none_for_nan(x) for x in v]
    return None if isinstance(v, float) and math.isnan(v) else v


def _no_hold_note(res: MapResult) -> list[str]:
    """Why 'holds' is none everywhere, when it is: the settling part of the rule, with the measured spread."""
    if any_holds(res):
        return []
    up = [r["ptp_dth_w_5s"] for g in res.grids.values() for line in g for r in line if r["status"] == "completed"]
    if not up:
        return []
    _, settle, _ = slope_rule()
    return [f"No run of the map settles by that rule: over the last 5 s the peak-to-peak dth_w of the runs that "
            f"stay up is at least {min(up):.3g} rad/s (rule: < {settle:g}); with the map's disturbances the last 5 s "
            "contain the tau1 window, and the measurement noise acts throughout. So 'holds' is none everywhere "
            "(the table and the plot leave it out); 'tracks', the green cells (ending within 5 % of dth_w*), is "
            "the tracking measure under these disturbances.", ""]


def slope_table(res: MapResult) -> str:
    s = res.slopes
    lines = [f"largest slope (deg) that holds, up / down, per {s['axis']} (grid spacing {s['spacing_deg']:g} deg)",
             f"{s['axis']:<10}" + "".join(f"{k:>14}" for k in res.grids)]
    for j, v in enumerate(s["values"]):
        lines.append(f"{v:<10g}" + "".join(f"{_deg(s[k]['up_holds'][j]):>7}/{_deg(s[k]['down_holds'][j]):<6}"
                                           for k in res.grids))
    return "\n".join(lines)


def report_section(out: str | Path, report_dir: str | Path, log: Callable[[str], None] = print,
                   x: str = DEFAULT_X, y: str = DEFAULT_Y, disturbances: str = "paper", t_stop: float = 20.0,
                   **opts: Any) -> list[str]:
    """Markdown lines for ``reproduce``'s REPORT.md: the map of every controller (batch engine,
    sampled FMU check) and its maximum-slope curve; images written under ``out``, linked
    relative to ``report_dir``."""
    opts.setdefault("progress", False)
    opts.setdefault("verify", 2)  # 2 FMU reruns of 20 s per controller keep the main job short
    args = (parse_axis(x, "x"), parse_axis(y, "y"), None, out, disturbances, "batch", t_stop)
    try:
        res = run_map(*args, log=log, **opts)
    except StudyMismatch:  # the folder is reproduce's own: maps of another definition are redone
        log(f"  {out} holds maps of other settings or an earlier definition: computing them afresh")
        res = run_map(*args, log=log, **{**opts, "fresh": True})
    if res.interrupted:
        raise KeyboardInterrupt
    rel = [Path(p).resolve().relative_to(Path(report_dir).resolve()).as_posix() for p in res.pngs]
    n = len(res.x.values) * len(res.y.values)
    L = ["", "## Stability maps", "",
         f"Every controller over {res.y.label} x {res.x.label} ({n} runs each, {t_stop:g} s, disturbances "
         f"'{disturbances}', run i seeded i, the same draws for every controller), computed with the batch "
         "engine (`mwip-fmi map`). Green: stays up and ends within 5 % of dth_w*; yellow: stays up; red: falls "
         "(darker = earlier). The star is the printed Table II body, the circle the nominal model's mass.", ""]
    L += [f"![stability map]({rel[0]})", ""]
    bx, by = _marks(res.x)[0], _marks(res.y)[0]
    L += ["What each map shows, as shares of its cells (tracks / stays up without tracking / falls"
          " / error), and what happens at the printed Table II body "
          f"({res.x.label} = {bx:g}, {res.y.label} = {by:g}; the nearest cell):", ""]
    for kind, grid in res.grids.items():
        sh = shares(grid)
        ix = int(np.argmin([abs(v - bx) for v in res.x.values]))
        iy = int(np.argmin([abs(v - by) for v in res.y.values]))
        cell = grid[iy][ix]
        at = ("falls at " + f"{cell['stop_time']:.1f} s" if cell["status"] == "fallen" else
              "tracks" if tracks(cell) else "stays up" if cell["status"] == "completed" else "error")
        L.append(f"- {kind.upper()}: {100 * sh['tracks']:.0f} % track, {100 * sh['up']:.0f} % stay up, "
                 f"{100 * sh['falls']:.0f} % fall" + (f", {100 * sh['error']:.0f} % error" if sh["error"] else "")
                 + f"; at the Table II body it {at}.")
    L.append("")
    for kind, v in res.verified.items():
        k = len(v["runs"])
        L.append(f"- {kind.upper()}: {k} run{'s' if k != 1 else ''} picked at random rerun through the FMUs, largest "
                 f"difference {v['max_difference']:.3g} ({'match' if v['ok'] else 'MISMATCH'}).")
    if res.slopes:
        s = res.slopes
        crits = [("stays_up", "stays up"), ("tracks", "tracks")] + ([("holds", "holds")] if any_holds(res) else [])
        L += ["", f"Largest slope from the map (deg, grid spacing {s['spacing_deg']:g} deg) at each {s['axis']}: "
              "'stays up' = no fall, 'tracks' = also ends within 5 % of dth_w* (the map's green cells), "
              "'holds' = also settles and ends within 50 % of dth_w* (reproduce's rule, "
              "here with the map's disturbances; 'none' = not even the flattest slope of the grid passes).", "", f"![maximum slope]({rel[1]})", "",
              *_no_hold_note(res),
              f"| {s['axis']} | " + " | ".join(f"{k.upper()} {what} (up / down)" for k in res.grids for _, what in crits)
              + " |", "|---|" + "---|" * (len(crits) * len(res.grids))]
        for j, v in enumerate(s["values"]):
            L.append(f"| {v:g} | " + " | ".join(f"{_deg(s[k][f'up_{c}'][j])} / {_deg(s[k][f'down_{c}'][j])}"
                                               for k in res.grids for c, _ in crits) + " |")
    return L


def _cli(args) -> int:
    if args.controllers is not None and not args.controllers.strip(", "):
        raise ParameterError("--controllers is empty: name at least one controller, or leave the option out for all")
    kinds = tuple(k.strip() for k in args.controllers.split(",") if k.strip()) if args.controllers else None
    for k in kinds or ():
        if k not in controllers():
            raise ParameterError(f"--controllers {k}: choose among {', '.join(controllers())}")
    opts = executor_options(args)
    res = run_map(parse_axis(args.x, "--x"), parse_axis(args.y, "--y"), kinds, args.out, args.disturbances,
                  args.engine, args.stop, args.seed, **opts)
    if res.interrupted:
        import sys
        print("interrupted: the finished runs are kept; run the same command again to resume", file=sys.stderr)
        return exits.INTERRUPTED
    if res.slopes:
        print(slope_table(res))
    for p in res.pngs:
        print(f"wrote {p}")
    return exits.OK if all(v["ok"] for v in res.verified.values()) else exits.BAD_INPUT


def register_cli(sub) -> None:
    from ..core.params import READINGS

    p = sub.add_parser("map", help="stability maps over two parameters, controllers side by side (PNG)")
    p.add_argument("--x", default=DEFAULT_X, help=f"NAME=A:B:N or NAME=V1,V2,... (default {DEFAULT_X})")
    p.add_argument("--y", default=DEFAULT_Y, help=f"second axis (default {DEFAULT_Y}); e.g. noise_var_th_b=0:0.04:9")
    p.add_argument("--controllers", help=f"comma-separated (default: all: {','.join(controllers())})")
    p.add_argument("--disturbances", choices=tuple(READINGS), default="paper",
                   help="Table III's disturbances: paper = as printed, bias = the noise drawn once per run, off = none")
    p.add_argument("--stop", type=float, default=20.0, help="horizon of every run (s)")
    p.add_argument("--seed", type=int, default=0, help="study seed: run i uses seed + i")
    p.add_argument("--out", default="out/map",
                   help="folder of the maps (one subfolder per controller); the same study resumes there, "
                        "another one needs another folder or --fresh")
    add_executor_options(p)
    p.set_defaults(func=_cli, engine="batch")
