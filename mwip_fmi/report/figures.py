"""Figures in the paper's layout (matplotlib, Agg): th_b, dth_w, dth_b and tau against time
on 0-20 s axes (Figs. 3-5), and the equilibria of (4), (6), (21) in the x1-x2 plane (Fig. 2).

A run that falls ends with a marker and says "falls at t s" in the legend; dth_w is clipped to
the range of the surviving runs (an arrow marks where a diverging run leaves it); tau is drawn
as a moving average over a light band of the raw (chattering) signal; the tau1 window is shaded.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..cosim.results import SimResult
from .columns import column

PANELS = (("th_b", r"body angle $\theta_\mathrm{b}$ (rad)"), ("dth_w", r"wheel rate $\dot\theta_\mathrm{w}$ (rad/s)"),
          ("dth_b", r"body rate $\dot\theta_\mathrm{b}$ (rad/s)"), ("tau", r"torque $\tau$ (N m)"))
REF_LABEL = r"$\dot\theta_\mathrm{w}^*$ (desired)"
POINT_LABELS = {"x*": r"$x^*$", "x^*": r"$\hat{x}^*$", "x_bar*": r"$\bar{x}^*$"}
"""Fig. 2's point names (the keys of :func:`equilibria_points`) as the paper writes them."""
T_AXIS = (0.0, 20.0)  # s: the paper's plots cover 0-20 s
TAU1_WINDOW = (15.0, 16.0)  # s: where the disturbance torque acts (Table III)
TAU_AVERAGE = 0.05  # s: moving-average window drawn over the raw torque
FALL_MARKER = "X"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def moving_average(t: np.ndarray, y: np.ndarray, window: float = TAU_AVERAGE) -> np.ndarray:
    """Centred moving average over ``window`` seconds (shorter at the ends); NaN rows ignored."""
    if len(t) < 2:
        return y.copy()
    n = min(len(y), max(1, int(round(window / float(np.median(np.diff(t)))))))
    ok = np.isfinite(y)
    num = np.convolve(np.where(ok, y, 0.0), np.ones(n), "same")
    den = np.convolve(ok.astype(float), np.ones(n), "same")
    return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def tau1_span(runs: Sequence[tuple[str, SimResult]]) -> tuple[float, float] | None:
    """First and last time a run's disturbance torque tau1 acted (None if it never did)."""
    spans = []
    for _, res in runs:
        try:
            t, tau1 = column(res, "time"), column(res, "tau1")
        except KeyError:  # a result without the plant's tau1 output
            continue
        on = np.nonzero(np.nan_to_num(tau1) != 0.0)[0]
        if len(on):
            spans.append((float(t[on[0]]), float(t[on[-1]])))
    return (min(a for a, _ in spans), max(b for _, b in spans)) if spans else None


def _fit_title(fig, title: str, fontsize: float = 10.0) -> float:
    """Put ``title`` on top, wrapped to the figure's width (a long run message was cut off on both
    sides); returns the height fraction left for the axes."""
    import textwrap

    renderer = fig.canvas.get_renderer()
    width = fig.get_window_extent(renderer).width
    for chars in range(110, 20, -5):
        text = fig.suptitle("\n".join(textwrap.wrap(title, chars)), fontsize=fontsize, y=0.995, va="top")
        box = text.get_window_extent(renderer)
        if box.width <= 0.98 * width:
            break
    return 1.0 - (box.height + 6.0) / fig.get_window_extent(renderer).height


def _fell(res: SimResult) -> bool:
    return res.status != "completed"


def desired_rate(runs: Sequence[tuple[str, SimResult]]) -> float | None:
    """The desired wheel rate the runs share (their input ``controller.dth_w_ref``), if constant."""
    values = set()
    for _, res in runs:
        if "controller.dth_w_ref" not in res.names:
            return None
        values |= set(np.unique(res["controller.dth_w_ref"]).tolist())
    return float(values.pop()) if len(values) == 1 else None


def _limits(values: list[np.ndarray], reference: float | None) -> tuple[float, float]:
    lo = min(float(np.nanmin(v)) for v in values)
    hi = max(float(np.nanmax(v)) for v in values)
    if reference is not None:
        lo, hi = min(lo, reference), max(hi, reference)
    pad = 0.1 * (hi - lo) or 1.0
    return lo - pad, hi + pad


def figure_runs(runs: Sequence[tuple[str, SimResult]], title: str = "", reference: float | None = None,
                t_axis: tuple[float, float] | None = None, tau1_window: Any = "auto"):
    """The figure (not saved) with ``runs`` (label, result) in four stacked panels.

    ``t_axis`` defaults to 0-20 s (:data:`T_AXIS`), longer if a run is, and when every run fell to
    just past the last fall (not a mostly empty axis); ``tau1_window`` (start, end) is shaded;
    "auto" shades where a run's recorded tau1 is non-zero, None nothing.  ``reference`` (the
    desired wheel rate, a dotted line) defaults to the runs' constant ``controller.dth_w_ref``."""
    plt = _plt()
    if isinstance(tau1_window, str):
        tau1_window = tau1_span(runs)
    if reference is None:
        reference = desired_rate(runs)
    if t_axis is None:
        ends = [float(column(r, "time")[-1]) for _, r in runs]
        if all(_fell(r) for _, r in runs):
            start = min(float(column(r, "time")[0]) for _, r in runs)
            t_axis = (start, start + 1.1 * (max(ends) - start))
        else:
            t_axis = (T_AXIS[0], max([T_AXIS[1], *ends]))
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(7.5, 9.5), sharex=True)
    survivors = [res for _, res in runs if not _fell(res)] or [res for _, res in runs]
    for i, (label, res) in enumerate(runs):
        t = res["time"]
        color = f"C{i}"
        legend = f"{label} (falls at {res.stop_time:.2f} s)" if _fell(res) else label
        for ax, (sig, _) in zip(axes, PANELS):
            y = column(res, sig)
            if sig == "tau":
                ax.plot(t, y, lw=0.5, color=color, alpha=0.2)  # raw, chattering
                y = moving_average(t, y)
            ax.plot(t, y, lw=1.0, color=color, label=legend if ax is axes[0] else None)
            if _fell(res):
                k = int(np.nonzero(np.isfinite(y))[0][-1]) if np.isfinite(y).any() else len(t) - 1
                ax.plot([t[k]], [y[k]], FALL_MARKER, color=color, ms=8, mec="k", mew=0.6)
    # dth_w: keep the surviving curves readable; a diverging run is clipped with an arrow
    ax_w = axes[1]
    lo, hi = _limits([column(r, "dth_w") for r in survivors], reference)
    ax_w.set_ylim(lo, hi)
    for i, (label, res) in enumerate(runs):
        t, w = res["time"], column(res, "dth_w")
        out = np.nonzero((w > hi) | (w < lo))[0]
        if len(out):
            k = int(out[0])
            edge = hi if w[k] > hi else lo
            inside = edge - 0.12 * (hi - lo) * (1 if edge == hi else -1)
            ax_w.annotate("", xy=(t[k], edge), xytext=(t[k], inside),
                          arrowprops=dict(arrowstyle="->", color=f"C{i}", lw=1.2))
            ax_w.text(t[k], inside, " off scale", fontsize=7, color=f"C{i}", va="center")
    if reference is not None:
        ax_w.axhline(reference, color="k", ls=":", lw=0.9, label=REF_LABEL)
        ax_w.legend(fontsize=8, loc="lower right")
    from matplotlib.ticker import MaxNLocator

    for ax, (_, ylabel) in zip(axes, PANELS):
        ax.yaxis.set_major_locator(MaxNLocator(5, prune="both"))  # stacked panels: no tick label meets the next's
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3)
        ax.set_xlim(*t_axis)
        if tau1_window is not None:
            ax.axvspan(*tau1_window, color="0.85", zorder=0, label=r"$\tau_1$ on" if ax is axes[0] else None)
    if any(_fell(res) for _, res in runs):  # the marker drawn at each fall, in the legend too
        axes[0].plot([], [], FALL_MARKER, color="0.5", mec="k", mew=0.6, ms=8, linestyle="none", label="fall")
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].text(0.01, 0.03, f"moving average over {1000 * TAU_AVERAGE:g} ms, raw signal light", fontsize=7,
                  transform=axes[-1].transAxes)
    top = _fit_title(fig, title) if title else 1.0
    fig.tight_layout(rect=(0.0, 0.0, 1.0, top))
    return fig


def _save(fig, path: str | Path) -> Path:
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_runs(runs: Sequence[tuple[str, SimResult]], path: str | Path, title: str = "",
              reference: float | None = None, **kw: Any) -> tuple[Path, int]:
    """:func:`figure_runs` saved as a PNG; returns its path and the number of panels."""
    fig = figure_runs(runs, title, reference, **kw)
    n = len(fig.axes)
    return _save(fig, path), n


MAX_SIGNAL_PANELS = 8
"""Panels of :func:`figure_signals` at most (an FMU with more outputs: the first ones, said in the title)."""


def figure_signals(result: SimResult, title: str = ""):
    """Every output of a run that is not an MWIP loop (an FMU alone, another system) against time,
    one panel each (at most :data:`MAX_SIGNAL_PANELS`; the title says how many were left out)."""
    plt = _plt()
    names = list(result.settings.get("outputs") or [n for n in result.names if n != "time"])
    shown = names[:MAX_SIGNAL_PANELS]
    if len(names) > len(shown):
        title += f" (first {len(shown)} of {len(names)} signals)"
    fig, axes = plt.subplots(max(len(shown), 1), 1, figsize=(7.5, 1.6 + 1.4 * max(len(shown), 1)), sharex=True,
                             squeeze=False)
    t = result["time"]
    for ax, name in zip(axes[:, 0], shown):
        ax.plot(t, result[name], lw=1.0)
        ax.set_ylabel(name.partition(".")[2] or name, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_signals(result: SimResult, path: str | Path, title: str = "") -> Path:
    """:func:`figure_signals` saved as a PNG."""
    return _save(figure_signals(result, title), path)


def equilibria_points(cases: Sequence[tuple[str, Any, Any, Any, float]], ref: float) -> dict[str, tuple[float, float]]:
    """Named points of Fig. 2 from :mod:`mwip_fmi.core.equilibria`: x* (4) per plant, x^* (6), x_bar* (21).

    ``cases``: (label, actual plant, nominal model, SMC1 gains or None, alpha in deg)."""
    from ..core.equilibria import NoEquilibrium, x_bar_star_smc1, x_hat_star, x_star

    pts: dict[str, tuple[float, float]] = {}
    for label, p, nom, gains, deg in cases:
        try:
            pts.setdefault(f"x* (4), {deg:+g} deg", x_star(p, ref)[:2])
        except NoEquilibrium:
            pass
        pts.setdefault("x^* (6)", x_hat_star(nom, ref)[:2])
        if gains is not None:
            try:
                pts[f"x_bar* (21), {label}"] = x_bar_star_smc1(p, nom, gains, ref)[:2]
            except NoEquilibrium:
                pass
    return pts


def plot_equilibria(cases: Sequence[tuple[str, Any, Any, Any, float]], ends: Sequence[tuple[str, float, float]],
                    path: str | Path, ref: float) -> tuple[Path, dict[str, tuple[float, float]]]:
    """:func:`figure_equilibria` saved as a PNG; returns its path and the points drawn."""
    fig, pts = figure_equilibria(cases, ends, ref)
    return _save(fig, path), pts


POINT_LABEL = "fig2 point label"
"""The gid of Fig. 2's point labels (placed so that none covers another or another's point)."""
LABEL_OFFSETS = ((6, 5, "left", "bottom"), (6, -5, "left", "top"), (-6, 5, "right", "bottom"),
                 (-6, -5, "right", "top"), (6, 16, "left", "bottom"), (-6, -16, "right", "top"))
"""Offsets (points) tried in turn for a label of Fig. 2: the first that is clear is kept."""


def _place_labels(fig, ax, pts: dict[str, tuple[float, float]]) -> None:
    """Annotate each point of ``pts`` where its label covers no other label, no other point and stays
    inside the axes (white box, so a curve behind it does not cross the text)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    marks = {name: ax.transData.transform(xy) for name, xy in pts.items()}
    placed = []
    for name, (a, b) in pts.items():
        if not frame.contains(*marks[name]):
            continue  # a point outside the drawn window (a slope's x* beyond the x1 range) gets no label
        head, _, rest = name.partition(" ")
        text = f"{POINT_LABELS.get(head, head)} {rest}"
        for dx, dy, ha, va in LABEL_OFFSETS:
            ann = ax.annotate(text, (a, b), fontsize=8, xytext=(dx, dy), textcoords="offset points", ha=ha, va=va,
                              gid=POINT_LABEL, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
            box = ann.get_window_extent(renderer)
            clear = (frame.contains(box.x0, box.y0) and frame.contains(box.x1, box.y1)
                     and not any(box.overlaps(o) for o in placed)
                     and not any(box.expanded(1.0, 1.0).contains(*xy) for other, xy in marks.items() if other != name))
            if clear or (dx, dy) == LABEL_OFFSETS[-1][:2]:
                placed.append(box)
                break
            ann.remove()


def figure_equilibria(cases: Sequence[tuple[str, Any, Any, Any, float]], ends: Sequence[tuple[str, float, float]],
                      ref: float):
    """Fig. 2 (not saved): the curves (4) and (6), the lines (21) and their points in the x1-x2
    plane, with the simulated end points ``ends`` (label, x1, x2) of the settled runs. Returns the
    figure and the points drawn."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 6.8))
    x2 = np.linspace(0.0, 1.6 * ref + 2.0, 300)
    drawn: set[str] = set()
    for label, p, nom, gains, deg in cases:
        key = f"(4) {deg:+g}"
        if key not in drawn:
            v = (p.D_w * x2 + p.Mt) / p.G_b
            ok = np.abs(v) < 1
            ax.plot(np.arcsin(v[ok]), x2[ok], lw=1.0,
                    label=r"(4): $G_b \sin x_1 = D_w x_2 + M_t$, " + f"{deg:+g} deg")
            drawn.add(key)
        if "(6)" not in drawn:
            v = nom.D_w * x2 / nom.G_b
            ax.plot(np.arcsin(v), x2, "k--", lw=0.9, label="(6): nominal, flat")
            drawn.add("(6)")
        if gains is not None and f"(21) {gains.lam1}" not in drawn:
            from ..core.equilibria import x_hat_star

            xh1, xh2, _ = x_hat_star(nom, ref)
            x1 = np.linspace(-0.05, 0.15, 50)
            ax.plot(x1, xh2 - gains.lam1 / gains.lam2 * (x1 - xh1), ":", lw=1.0,
                    label=r"(21): $\lambda_1 (x_1 - \hat{x}_1^*) + \lambda_2 (x_2 - \hat{x}_2^*) = 0$, "
                          + rf"$\lambda_1$ = {gains.lam1:g}")
            drawn.add(f"(21) {gains.lam1}")
    pts = equilibria_points(cases, ref)
    for name, (a, b) in pts.items():
        ax.plot([a], [b], "o", ms=5, mfc="none", mec="k")
    for label, a, b in ends:
        ax.plot([a], [b], "+", ms=9, mew=1.5, color="tab:red")
    if ends:
        ax.plot([], [], "+", color="tab:red", label="simulated end points (settled runs, no disturbances)")
    ax.set_xlim(-0.05, 0.15)
    ax.set_ylim(0.0, x2[-1])
    ax.set_xlabel(r"$x_1 = \theta_\mathrm{b}$ (rad)")
    ax.set_ylabel(r"$x_2 = \dot\theta_\mathrm{w}$ (rad/s)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)  # below: over no point
    ax.set_title("Fig. 2: equilibria of (4), (6) and (21) with the simulated end points", fontsize=9)
    fig.tight_layout()
    _place_labels(fig, ax, pts)
    return fig, pts


def stills(runs: Sequence[tuple[str, float, SimResult]], path: str | Path, times: Sequence[float] | None = None,
           title: str = "", scale: float = 4.0) -> tuple[Path, int]:
    """:func:`figure_stills` saved as a PNG; returns its path and the number of snapshots per run."""
    fig, n = figure_stills(runs, times, title, scale)
    return _save(fig, path), n


FALL_POSE = "fall pose"
"""The gid of the lines that draw a fallen run's last recorded pose in :func:`figure_stills`."""


def figure_stills(runs: Sequence[tuple[str, float, SimResult]], times: Sequence[float] | None = None,
                  title: str = "", scale: float = 4.0):
    """Figs. 6-7 as stills: per run (label, alpha rad, result), the vehicle along its slope in a fixed
    ground frame at equal time intervals, ground ticks every 5 m; the vehicle is drawn ``scale`` x
    its size so it is visible over 40 m.  A run that fell also shows its last recorded pose (the
    fall), in red.  Returns the figure and the number of snapshots per run."""
    from ..core.params import ACTUAL
    from .animations import vehicle_lines

    plt = _plt()
    times = list(times if times is not None else np.arange(0.0, 20.0 + 1e-9, 2.5))
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.2 * len(runs)), squeeze=False)
    dmax = max(float(np.nanmax(np.abs(column(r, "distance")))) for _, _, r in runs) + 3.0
    for ax, (label, alpha, res) in zip(axes[:, 0], runs):
        s = np.array([-2.0, dmax])
        ca, sa = math.cos(alpha), math.sin(alpha)
        ax.plot(s * ca, s * sa, color="saddlebrown", lw=1.5)
        for tick in np.arange(0.0, dmax, 5.0):
            ax.plot([tick * ca, tick * ca + 0.6 * sa], [tick * sa, tick * sa - 0.6 * ca], color="saddlebrown", lw=0.8)
            ax.text(tick * ca + 0.8 * sa, tick * sa - 0.8 * ca, f"{tick:g} m", fontsize=8, ha="left", va="top")
        t = res["time"]
        for j, tt in enumerate(times):
            i = int(min(np.searchsorted(t, tt), len(t) - 1))
            if tt > t[-1] + 1e-9:
                break
            fade = 0.3 + 0.7 * (j + 1) / len(times)
            for xs, ys, kw in vehicle_lines(res, i, alpha, ACTUAL.r * scale, ACTUAL.l * scale):
                ax.plot(xs, ys, alpha=fade, **kw)
        if res.status != "completed":  # the pose at the fall, which no snapshot time may hit
            for xs, ys, kw in vehicle_lines(res, len(t) - 1, alpha, ACTUAL.r * scale, ACTUAL.l * scale):
                ax.plot(xs, ys, **{**kw, "color": "C3"}, gid=FALL_POSE)
        fell = f" - falls at {res.stop_time:.2f} s (red: the pose then)" if res.status != "completed" else ""
        ax.set_title(f"{label}{fell}; snapshots every {times[1] - times[0]:g} s, distance at the end "
                     f"{column(res, 'distance')[-1]:.1f} m", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")  # the panel keeps the figure's width; the view widens
        ax.set_xticks([])
        ax.set_yticks([])
    # the figure's height from the scenes' own proportions, so an equal-aspect panel fills the width
    ratios = [ax.dataLim.height / max(ax.dataLim.width, 1e-9) for ax in axes[:, 0]]
    fig.set_size_inches(10, sum(min(0.5, max(0.12, r)) * 9.0 + 0.7 for r in ratios) + 0.8)
    fig.supxlabel("fixed ground frame; ground ticks every 5 m along the slope", fontsize=8)
    if title:
        fig.suptitle(f"{title} (vehicle drawn {scale:g}x its size)", fontsize=10)
    fig.tight_layout()
    return fig, len(times)
