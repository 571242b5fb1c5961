"""The figures checked on their matplotlib objects: the tour plot draws the desired wheel rate and
ends its time axis near a fall, the Figs. 6/7 stills show the pose at the fall, the Modelica overlay
plots th_b in radians, and the max-slope plot draws (and defines) only the criteria some cell meets."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def fallen():
    from mwip_fmi.studies.reference import simulate

    res = simulate("smc2", t_stop=20.0)  # the paper's SMC2 loop with the printed body: falls near 3.9 s
    assert res.status == "fallen" and res.stop_time < 5.0
    return res


def _reference_lines(ax, value: float):
    return [ln for ln in ax.get_lines() if len(set(np.asarray(ln.get_ydata(), float))) == 1
            and float(ln.get_ydata()[0]) == value and ln.get_linestyle() == ":"]


def test_the_run_plot_draws_the_desired_rate_and_no_empty_axis_after_a_fall(fallen):
    import matplotlib.pyplot as plt

    from mwip_fmi.report.figures import figure_runs
    from mwip_fmi.studies.reference import simulate

    fig = figure_runs([("plant_smc2", fallen)], title="plant_smc2")  # as `run --plot` calls it: no reference
    ax_w = fig.axes[1]
    assert _reference_lines(ax_w, 7.0), "no line for the desired wheel rate"
    lo, hi = ax_w.get_xlim()
    assert lo == 0.0 and fallen.stop_time <= hi <= 1.15 * fallen.stop_time, (hi, fallen.stop_time)
    plt.close(fig)
    done = simulate("lqr", t_stop=2.0)
    fig = figure_runs([("lqr", done), ("smc2", fallen)])  # a run that completes keeps the paper's 0-20 s
    assert fig.axes[0].get_xlim() == (0.0, 20.0)
    plt.close(fig)


def test_the_stills_show_the_pose_at_the_fall(fallen):
    import matplotlib.pyplot as plt

    from mwip_fmi.report.figures import FALL_POSE, figure_stills
    from mwip_fmi.studies.reference import simulate

    up = simulate("lqr", t_stop=20.0)
    fig, n = figure_stills([("SMC2", 0.0, fallen), ("LQR", 0.0, up)])
    fall_lines = [[ln for ln in ax.get_lines() if ln.get_gid() == FALL_POSE] for ax in fig.axes]
    assert fall_lines[0] and not fall_lines[1], "the fallen run's last pose is not drawn (or a run that did not fall has one)"
    # the snapshots every 2.5 s reach only t = 0 and 2.5 before the fall; the fall pose is the third
    body = next(ln for ln in fall_lines[0] if ln.get_linewidth() == 3)  # the body's stroke (the wheel's are thin)
    assert np.ptp(np.asarray(body.get_ydata(), float)) < np.ptp(np.asarray(body.get_xdata(), float)), \
        "the drawn body is not lying down"
    plt.close(fig)


def test_the_modelica_overlay_plots_th_b_in_radians():
    import matplotlib.pyplot as plt

    from mwip_fmi.modelica.report import figure_overlay

    t = np.linspace(0.0, 1.0, 11)
    th = 0.3 * t  # rad
    fmu = np.zeros(len(t), dtype=[("time", float), ("plant.th_b", float), ("plant.dth_w", float)])
    fmu["time"], fmu["plant.th_b"] = t, th
    mo = SimpleNamespace(time=t, **{})
    mo_data = {"plant.th_b": th, "plant.dth_w": 0 * t}
    mo = type("R", (), {"time": t, "__getitem__": lambda self, k: mo_data[k]})()
    ol = SimpleNamespace(time=t, fmu=fmu, modelica={1e-8: mo}, max_diff={1e-8: 0.0})
    closed = SimpleNamespace(steps=[1e-3], fmu={1e-3: fmu}, modelica=mo, window=1.0,
                             scenario=SimpleNamespace(title="SMC1"))
    fig = figure_overlay(ol, {"smc1": closed})
    for ax in (fig.axes[0], fig.axes[3]):
        assert "(rad)" in ax.get_title() and "deg" not in ax.get_title()
        assert max(float(np.max(ln.get_ydata())) for ln in ax.get_lines()) == pytest.approx(0.3)
    plt.close(fig)


def _row(status: str, ptp: float = 10.0, final: float = 7.0) -> dict:
    return {"status": status, "ptp_dth_w_5s": ptp, "final_dth_w": final, "stop_time": 1.0}


def test_the_max_slope_plot_draws_tracks_and_only_the_criteria_some_cell_meets():
    """'holds' was defined in the title but never drawn (no cell settles under the map's
    disturbances), and the table printed none/none beside green cells: tracks is drawn instead."""
    import matplotlib.pyplot as plt

    from mwip_fmi.studies.plan import Axis
    from mwip_fmi.studies.stability import MapResult, any_holds, figure_slopes, max_slopes

    slope = Axis("alpha", (-5.0, 0.0, 5.0), label="alpha_deg", degrees=True)
    other = Axis("m_b", (137.6, 310.6), label="m_b")
    green, drifting = _row("completed"), _row("completed", final=2.0)  # never settles (ptp 10 rad/s)
    res = MapResult(slope, other, ("smc2",), grids={"smc2": [[green, green, green], [drifting, green, _row("fallen")]]})
    res.slopes = max_slopes(res, slope, other)
    s = res.slopes["smc2"]
    assert s["up_tracks"] == [5.0, 0.0] and s["down_tracks"] == [5.0, 0.0] and not any_holds(res)
    assert all(math.isnan(v) for v in s["up_holds"] + s["down_holds"])
    fig = figure_slopes(res, slope, other)
    labels = {ln.get_label() for ax in fig.axes for ln in ax.get_lines()}
    assert "SMC2 tracks" in labels and "SMC2 stays up" in labels and "SMC2 holds" not in labels
    assert "tracks = " in fig._suptitle.get_text() and "holds" not in fig._suptitle.get_text()
    plt.close(fig)
    res.grids["smc2"][0][1] = _row("completed", ptp=0.0)  # flat ground settles for the light body
    res.slopes = max_slopes(res, slope, other)
    fig = figure_slopes(res, slope, other)
    assert any_holds(res) and "holds = " in fig._suptitle.get_text()
    assert "SMC2 holds" in {ln.get_label() for ax in fig.axes for ln in ax.get_lines()}
    plt.close(fig)


def test_fig2_labels_cover_no_other_label_and_no_other_point():
    """Fig. 2's point labels crowded: fixed offsets put one label over the next and over points."""
    import matplotlib.pyplot as plt

    from mwip_fmi.core.params import ACTUAL, NOMINAL, SMC1Params
    from mwip_fmi.report.figures import POINT_LABEL, figure_equilibria

    cases = [(f"lam1 = {lam1:g}, {deg:+g} deg", ACTUAL.replace(alpha=math.radians(deg)), NOMINAL,
              SMC1Params(lam1=lam1), deg) for lam1 in (5.0, 15.0) for deg in (0.0, 5.0, -5.0)]
    fig, pts = figure_equilibria(cases, [], 7.0)
    ax = fig.axes[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    labels = [t for t in ax.texts if t.get_gid() == POINT_LABEL]
    inside = [xy for xy in pts.values() if ax.get_window_extent(renderer).contains(*ax.transData.transform(xy))]
    assert len(labels) == len(inside) >= 5
    boxes = [t.get_window_extent(renderer) for t in labels]
    for i, a in enumerate(boxes):
        assert not any(a.overlaps(b) for b in boxes[i + 1:]), labels[i].get_text()
        assert ax.get_window_extent(renderer).contains(a.x0, a.y0)
    marks = [ax.transData.transform(xy) for xy in pts.values()]
    legend = ax.get_legend().get_window_extent(renderer)
    assert not any(legend.contains(*m) for m in marks) and not any(legend.overlaps(b) for b in boxes)
    for text, box in zip(labels, boxes):
        own = ax.transData.transform(text.xy)
        assert not any(box.contains(*m) for m in marks if tuple(m) != tuple(own)), text.get_text()
    plt.close(fig)
