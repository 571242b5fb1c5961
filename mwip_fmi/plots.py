"""Figures in the paper's layout: th_b, dth_w, dth_b and tau against time (matplotlib, Agg)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .results import SimResult

PANELS = (("th_b", "th_b (rad)"), ("dth_w", "dth_w (rad/s)"), ("dth_b", "dth_b (rad/s)"), ("tau", "tau (N m)"))


def column(result: SimResult, signal: str) -> np.ndarray:
    """A signal by its short name in a reference result ("th_b") or a co-simulation one ("plant.th_b")."""
    names = result.names
    for candidate in (signal, f"plant.{signal}", f"controller.{signal}"):
        if candidate in names:
            return result[candidate]
    matches = [n for n in names if n.endswith("." + signal)]
    if not matches:
        raise KeyError(f"no column {signal!r} in the result (columns: {', '.join(names)})")
    return result[matches[0]]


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


def plot_runs(runs: Sequence[tuple[str, SimResult]], path: str | Path, title: str = "",
              reference: float | None = None) -> tuple[Path, int]:
    """Overlay ``runs`` (label, result) in four stacked panels; ``reference`` dashed on dth_w.

    Returns the PNG's path and the number of panels drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(PANELS), 1, figsize=(7.5, 9.0), sharex=True)
    for label, res in runs:
        t = res["time"]
        for ax, (sig, _) in zip(axes, PANELS):
            ax.plot(t, column(res, sig), lw=1.0, label=label)
    if reference is not None:
        axes[1].axhline(reference, color="k", ls="--", lw=0.8, label="dth_w*")
    for ax, (_, ylabel) in zip(axes, PANELS):
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, loc="best")
    top = _fit_title(fig, title) if title else 1.0
    fig.tight_layout(rect=(0.0, 0.0, 1.0, top))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    n = len(fig.axes)
    plt.close(fig)
    return path, n
