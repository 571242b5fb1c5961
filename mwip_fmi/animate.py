"""Animated GIFs of the vehicle on its slope (the paper's Figs. 6 and 7)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from .params import ACTUAL
from .results import SimResult
from .signals import plant as plant_column


def _frame_indices(t: np.ndarray, t_stop: float, fps: float) -> list[int]:
    times = np.arange(0.0, t_stop + 1e-9, 1.0 / fps)
    return [int(min(np.searchsorted(t, x), len(t) - 1)) for x in times]


def animate_runs(runs: Sequence[tuple[str, float, SimResult]], path: str | Path, t_stop: float = 20.0,
                 fps: float = 5.0, title: str = "") -> tuple[Path, int]:
    """One panel per (label, slope alpha in rad, result): ground line, wheel, body, time stamp.

    A run that fell stays drawn as it was at the fall.  Returns (path, number of frames).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    r, l = ACTUAL.r, ACTUAL.l
    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs), 3.0), squeeze=False)
    axes = axes[0]
    frames = [(_frame_indices(res["time"], t_stop, fps), res) for _, _, res in runs]
    n_frames = len(frames[0][0])
    artists = []
    for ax, (label, alpha, _) in zip(axes, runs):
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(label, fontsize=8)
        ground, = ax.plot([], [], color="saddlebrown", lw=2)
        wheel = Circle((0, 0), r, fill=False, lw=1.5, color="k")
        ax.add_patch(wheel)
        spoke, = ax.plot([], [], color="k", lw=1)
        body, = ax.plot([], [], color="tab:blue", lw=4, solid_capstyle="round")
        stamp = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=7, va="top")
        artists.append((ax, alpha, ground, wheel, spoke, body, stamp))

    def draw(k: int):
        out = []
        for (ax, alpha, ground, wheel, spoke, body, stamp), (idx, res) in zip(artists, frames):
            i = idx[k]
            d = r * res[plant_column("th_w")][i]
            cx = d * math.cos(alpha) - r * math.sin(alpha)
            cy = d * math.sin(alpha) + r * math.cos(alpha)
            th_w, th_b = res[plant_column("th_w")][i], res[plant_column("th_b")][i]
            s = np.linspace(d - 2.0, d + 2.0, 2)
            ground.set_data(s * math.cos(alpha), s * math.sin(alpha))
            wheel.center = (cx, cy)
            spoke.set_data([cx, cx + r * math.sin(th_w)], [cy, cy + r * math.cos(th_w)])
            body.set_data([cx, cx + 2 * l * math.sin(th_b)], [cy, cy + 2 * l * math.cos(th_b)])
            fell = " (fallen)" if res.status == "fallen" and i == len(res["time"]) - 1 else ""
            stamp.set_text(f"t = {res['time'][i]:5.2f} s  x = {d:6.2f} m{fell}")
            ax.set_xlim(cx - 1.2, cx + 1.2)
            ax.set_ylim(cy - 0.9, cy + 1.0)
            out += [ground, wheel, spoke, body, stamp]
        return out

    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    anim = FuncAnimation(fig, draw, frames=n_frames, blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path, n_frames
