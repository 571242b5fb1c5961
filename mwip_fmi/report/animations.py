"""Animated GIFs of the vehicle on its slope in a fixed ground frame (the paper's Figs. 6 and 7)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ..core.params import ACTUAL
from ..cosim.results import SimResult
from .columns import column


def _frame_indices(t: np.ndarray, t_stop: float, fps: float) -> list[int]:
    times = np.arange(0.0, t_stop + 1e-9, 1.0 / fps)
    return [int(min(np.searchsorted(t, x), len(t) - 1)) for x in times]


def vehicle_lines(res: SimResult, i: int, alpha: float, r: float, l: float
                  ) -> list[tuple[np.ndarray, np.ndarray, dict[str, Any]]]:
    """Wheel, spoke and body of sample ``i`` in the ground frame (x along the level, y up):
    the wheel touches the slope at distance r th_w from the start; the body leans th_b from vertical."""
    d = ACTUAL.r * float(column(res, "th_w")[i])  # travelled distance uses the true wheel radius
    cx = d * math.cos(alpha) - r * math.sin(alpha)
    cy = d * math.sin(alpha) + r * math.cos(alpha)
    th_w, th_b = float(column(res, "th_w")[i]), float(column(res, "th_b")[i])
    a = np.linspace(0.0, 2 * math.pi, 25)
    return [(cx + r * np.cos(a), cy + r * np.sin(a), dict(color="k", lw=1.2)),
            (np.array([cx, cx + r * math.sin(th_w)]), np.array([cy, cy + r * math.cos(th_w)]), dict(color="k", lw=0.8)),
            (np.array([cx, cx + 2 * l * math.sin(th_b)]), np.array([cy, cy + 2 * l * math.cos(th_b)]),
             dict(color="tab:blue", lw=3, solid_capstyle="round"))]


class Animation:
    """The figure of :func:`animate_runs` and how to move it: ``update(k)`` puts the vehicles and
    time stamps at frame ``k``; ``animated`` are the artists it changes (everything else is static)."""

    def __init__(self, fig: Any, update: Callable[[int], list[Any]], n_frames: int, fps: float) -> None:
        self.fig, self.update, self.n_frames, self.fps = fig, update, n_frames, fps
        self.animated = update(0)

    def frames(self) -> Iterator[Any]:
        """Every frame as a PIL image (RGB), drawn the way blitting does: the static figure rendered
        once without them, then per frame its pixels restored and only the moving artists (and the
        spines, which a full draw puts over them) drawn, in a full draw's order, instead of
        rendering the whole figure again per frame."""
        from PIL import Image

        canvas = self.fig.canvas
        over = {a.axes: _drawn_after(a.axes, self.animated) for a in self.animated}
        drawn = [a for order in over.values() for a in order]
        for a in drawn:
            a.set_animated(True)  # left out of canvas.draw(): the background has no vehicle, no spines
        try:
            canvas.draw()
            background = canvas.copy_from_bbox(self.fig.bbox)
            size = canvas.get_width_height()
            for k in range(self.n_frames):
                self.update(k)
                canvas.restore_region(background)
                for ax, order in over.items():
                    for a in order:
                        ax.draw_artist(a)
                yield Image.frombuffer("RGBA", size, bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1).convert("RGB")
        finally:
            for a in drawn:
                a.set_animated(False)  # a full draw (savefig, full_frame) draws them again

    def full_frame(self, k: int) -> Any:
        """Frame ``k`` rendered as a whole figure (what matplotlib's FuncAnimation + PillowWriter
        did for every frame): the reference :meth:`frames` is checked against."""
        from io import BytesIO

        from PIL import Image

        self.update(k)
        buf = BytesIO()
        self.fig.savefig(buf, format="rgba", dpi=self.fig.dpi)
        w, h = self.fig.canvas.get_width_height()
        return Image.frombuffer("RGBA", (w, h), buf.getbuffer(), "raw", "RGBA", 0, 1).convert("RGB")

    def save(self, path: str | Path) -> tuple[Path, int]:
        """Write the GIF (as PillowWriter does: every frame, 1000 / fps ms each, looping)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        frames = list(self.frames())
        frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / self.fps), loop=0)
        return path, len(frames)

    def close(self) -> None:
        import matplotlib.pyplot as plt

        plt.close(self.fig)


def _drawn_after(ax: Any, animated: Sequence[Any]) -> list[Any]:
    """The artists of ``ax`` each frame draws, in the order a full draw does (children sorted by
    zorder, stably, as ``Axes.draw``): the animated ones and the spines.  The moving lines are
    clipped to the axes, so of the static artists only the spines (on its edge) are drawn over
    them; the spines leave the background and are drawn every frame, over the lines, as in a
    full draw (drawing them again over their own pixels would darken their antialiased edges)."""
    mine = [a for a in animated if a.axes is ax]
    spines = list(ax.spines.values())
    children = sorted((c for c in ax.get_children() if c is not ax.patch), key=lambda c: c.get_zorder())
    return [c for c in children if c in mine or c in spines]


def vehicle_figure(runs: Sequence[tuple[str, float, SimResult]], t_stop: float = 20.0, fps: float = 5.0,
                   title: str = "", scale: float = 4.0) -> Animation:
    """The figure of :func:`animate_runs` (one panel per run) and its update per frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r, l = ACTUAL.r * scale, ACTUAL.l * scale
    fig, axes = plt.subplots(len(runs), 1, figsize=(9.0, 1.9 * len(runs)), squeeze=False)
    axes = axes[:, 0]
    frames = [(_frame_indices(res["time"], t_stop, fps), res) for _, _, res in runs]
    n_frames = len(frames[0][0])
    dmax = max(float(np.nanmax(np.abs(column(res, "distance")))) for _, _, res in runs) + 3.0
    artists = []
    for ax, (label, alpha, res) in zip(axes, runs):
        ca, sa = math.cos(alpha), math.sin(alpha)
        ax.plot(np.array([-2.0, dmax]) * ca, np.array([-2.0, dmax]) * sa, color="saddlebrown", lw=1.5)
        for tick in np.arange(0.0, dmax, 5.0):
            ax.plot([tick * ca, tick * ca + 0.6 * sa], [tick * sa, tick * sa - 0.6 * ca], color="saddlebrown", lw=0.8)
        ax.set_aspect("equal")
        ax.set_yticks([])
        ax.set_title(label, fontsize=8)
        lines = [ax.plot([], [], **kw)[0] for _, _, kw in vehicle_lines(res, 0, alpha, r, l)]
        stamp = ax.text(0.01, 0.9, "", transform=ax.transAxes, fontsize=7, va="top")
        artists.append((alpha, lines, stamp))

    def update(k: int) -> list[Any]:
        out = []
        for (alpha, lines, stamp), (idx, res) in zip(artists, frames):
            i = idx[k]
            for line, (xs, ys, _) in zip(lines, vehicle_lines(res, i, alpha, r, l)):
                line.set_data(xs, ys)
            fell = " (fallen)" if res.status != "completed" and i == len(res["time"]) - 1 else ""
            stamp.set_text(f"t = {res['time'][i]:5.2f} s  distance = {column(res, 'distance')[i]:6.2f} m{fell}")
            out += [*lines, stamp]
        return out

    fig.suptitle((title + "; " if title else "") + f"fixed ground frame, ticks every 5 m, vehicle {scale:g}x",
                 fontsize=8)
    fig.tight_layout()
    return Animation(fig, update, n_frames, fps)


def animate_runs(runs: Sequence[tuple[str, float, SimResult]], path: str | Path, t_stop: float = 20.0,
                 fps: float = 5.0, title: str = "", scale: float = 4.0) -> tuple[Path, int]:
    """One panel per (label, slope alpha in rad, result), stacked, in a fixed ground frame covering
    the whole path (ground ticks every 5 m; the vehicle drawn ``scale`` x its size).

    A run that fell stays drawn as it was at the fall.  Returns (path, number of frames).
    The static figure is rendered once and only the vehicles and stamps per frame (:class:`Animation`).
    """
    anim = vehicle_figure(runs, t_stop, fps, title, scale)
    try:
        return anim.save(path)
    finally:
        anim.close()
