"""The claims report: computed from runs, deterministic facts hold, figures and GIFs exist."""
import math

import numpy as np
import pytest
from helpers import ensure_built
from PIL import Image

from mwip_fmi.core import scenarios as scenarios_module
from mwip_fmi.core.equilibria import x_bar_star_smc1, x_hat_star, x_star
from mwip_fmi.core.params import NOMINAL, ParameterError, SMC1Params
from mwip_fmi.core.scenarios import Scenario, paper_scenarios
from mwip_fmi.report.animations import animate_runs, vehicle_figure
from mwip_fmi.report.figures import REF_LABEL, T_AXIS, TAU1_WINDOW, figure_runs, plot_equilibria, plot_runs, stills
from mwip_fmi.report.markdown import fig2_cases
from mwip_fmi.report.reproduce import Claim, claims, phi_bound, reproduce, run_all, summary_table
from mwip_fmi.studies.engine import run_scenario
from mwip_fmi.studies.monitor import metrics, realized_plant


def _quiet(log):
    return None


@pytest.fixture(scope="module")
def runs():
    return run_all(paper_scenarios(), engine="reference", log=_quiet)


def _by_claim(cl):
    return {c.claim: c for c in cl}


def test_fmu_engine_equals_reference_engine():
    ensure_built()
    sc = next(s for s in paper_scenarios() if s.key == "fig4_smc1_alpha_m5_deg_paper")
    sc = Scenario(sc.key, sc.figure, sc.label, sc.controller, sc.gains, sc.plant, sc.disturbances, t_stop=3.0)
    a, b = run_scenario(sc, "fmu"), run_scenario(sc, "reference")
    assert set(b.names) <= set(a.names)  # one column naming for both engines
    for name in b.names:
        assert np.max(np.abs(a[name] - b[name])) <= 1e-9, name


def test_engines_agree_exactly_on_a_run_that_falls():
    """Issue 16.11: the fall row's time was t_k + h (2.4699999999999998) in the FMU engine and
    t0 + (k + 1) h (2.47) in the reference, which moved the last-second window of the steady error
    by one sample (-16.4295 vs -16.4352).  Both now put every row at t0 + k h."""
    ensure_built()
    sc = next(s for s in paper_scenarios() if s.key == "fig5_smc2_alpha_m5_deg_off")
    a, b = run_scenario(sc, "fmu"), run_scenario(sc, "reference")
    assert a.status == b.status == "fallen" and a.stop_time == b.stop_time == 2470 * sc.h
    assert np.array_equal(a["time"], b["time"]) and np.array_equal(a["time"], np.arange(len(a["time"])) * sc.h)
    for name in (n for n in b.names if n.startswith("plant.")):
        assert np.max(np.abs(a[name] - b[name])) <= 1e-9, name
    np.testing.assert_equal(vars(metrics(a)), vars(metrics(b)))  # NaN settling time equal to NaN


def test_claims_are_computed_and_react_to_gains(runs):
    base = _by_claim(claims(runs, []))
    changed_runs = run_all([s for s in paper_scenarios({"smc1": {"lam2": 0.2}})], engine="reference", log=_quiet)
    changed = _by_claim(claims(changed_runs, []))
    key = "SMC1 leaves a steady velocity error"
    assert base[key].measured != changed[key].measured
    # the numbers in the text are the runs' numbers
    e5 = runs["fig3_smc1_lam1_5_off"].metrics.steady_error
    assert f"{e5:+.3f}" in base[key].measured
    assert "SMC1 lam1 = 5" not in summary_table(list(base.values()))  # table shows claims, not labels


def test_deterministic_facts(runs):
    cl = _by_claim(claims(runs, []))
    assert cl["The steady state of SMC1 is the equilibrium (21)"].holds
    assert cl["Smaller lam1 gives a smaller steady error"].holds
    assert "+0 deg: error +0.05" in cl["SMC2 removes the steady error (without disturbances)"].measured
    s2 = runs["fig5_smc2_alpha_p0_deg_off"].metrics
    assert abs(s2.steady_error) < 0.01 * 7.0


def test_smc1_error_matches_eq21_in_every_settled_slope_case():
    """Each slope case of Fig. 4 that settles (100 s, no disturbances) sits on (21)."""
    checked = 0
    for deg in (0.0, -5.0):  # +5 deg falls under our reading; it is reported, not asserted
        sc = Scenario("s", "s", "s", "smc1", {"lam1": 5.0}, {"alpha": math.radians(deg)}, "off", t_stop=100.0)
        res = run_scenario(sc, "reference")
        m = metrics(res)
        if not m.settled:
            continue
        p = realized_plant(sc)
        g = SMC1Params(lam1=5.0)
        xb = x_bar_star_smc1(p, NOMINAL, g, 7.0)
        bound = g.phi / (g.lam2 + g.lam1 * p.D_w / (p.G_b * math.cos(xb[0])))  # the boundary layer
        assert abs(m.final_dth_w - xb[1]) <= bound
        checked += 1
    assert checked == 2


def test_report_figures_and_gifs(tmp_path, runs):
    fig = [(r.scenario.label, r.result) for r in runs.values() if r.scenario.figure == "fig5"][:3]
    path, panels = plot_runs(fig, tmp_path / "f.png", reference=7.0)
    assert panels == 4 and path.stat().st_size > 20_000
    sel = [(r.scenario.label, r.scenario.plant.get("alpha", 0.0), r.result) for r in runs.values()
           if r.scenario.figure == "fig4" and r.scenario.disturbances == "paper"]
    gif, n = animate_runs(sel, tmp_path / "a.gif", t_stop=20.0, fps=2.0)
    assert n == 41
    with Image.open(gif) as im:
        assert im.n_frames == n
    png, k = stills(sel, tmp_path / "s.png")
    assert k == 9 and png.stat().st_size > 10_000


def _gif_frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
        return out


def test_gif_frames_are_the_full_redraws(tmp_path, runs):
    """Issue 30: the GIF draws only the vehicles, stamps and spines per frame over the static figure
    rendered once; every pixel equals a full redraw of the figure (FuncAnimation + PillowWriter, as
    the GIFs were made before), at frames before, across and after a fall."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    sel = [(r.scenario.label, r.scenario.plant.get("alpha", 0.0), r.result) for r in runs.values()
           if r.scenario.figure == "fig5" and r.scenario.disturbances == "off"]
    assert any(res.status == "fallen" for _, _, res in sel)  # a frame shows a run that fell
    anim = vehicle_figure(sel, t_stop=20.0, fps=1.0, title="t")
    try:
        fast = list(anim.frames())
        assert len(fast) == anim.n_frames == 21
        assert not np.array_equal(np.asarray(fast[0]), np.asarray(fast[1]))  # the vehicles move
        for k in (0, 2, 3, 10, 20):
            assert np.array_equal(np.asarray(fast[k]), np.asarray(anim.full_frame(k))), k
        path, n = anim.save(tmp_path / "fast.gif")
        FuncAnimation(anim.fig, anim.update, frames=n, blit=False).save(tmp_path / "full.gif",
                                                                         writer=PillowWriter(fps=1.0))
    finally:
        anim.close()
    a, b = _gif_frames(path), _gif_frames(tmp_path / "full.gif")
    assert len(a) == len(b) == n and all(np.array_equal(x, y) for x, y in zip(a, b))
    with Image.open(path) as im, Image.open(tmp_path / "full.gif") as ref:
        assert im.info["duration"] == ref.info["duration"] and im.info["loop"] == ref.info["loop"]


def _numbers(report: str) -> list[str]:
    """REPORT.md without its first paragraph's family and wall time (what differs between two runs)."""
    lines = report.splitlines()
    head = next(i for i, x in enumerate(lines) if x.startswith("Generated by"))
    return lines[:head] + lines[head + 1:]


def test_standalone_and_pythonfmu_give_the_same_report(tmp_path, monkeypatch):
    """Issue 30: `reproduce` runs the figures through the standalone FMUs by default; on a sample
    (every scenario, 3 s; no searches) the pythonfmu FMUs give the same claims table and every
    line of REPORT.md but the one naming the family and the wall time."""
    ensure_built()
    monkeypatch.setattr(scenarios_module, "T_STOP", 3.0)
    monkeypatch.setattr(scenarios_module, "STEADY_T_STOP", 3.0)
    out = {}
    for fmus in ("standalone", "pythonfmu"):
        cl, path = reproduce(tmp_path / fmus, engine="fmu", fmus=fmus, slopes=False, gifs=False, lqr_sweep=False,
                             log=_quiet)
        out[fmus] = cl, path.read_text()
    (a, ta), (b, tb) = out["standalone"], out["pythonfmu"]
    assert a == b and summary_table(a) == summary_table(b)
    assert _numbers(ta) == _numbers(tb) and len(_numbers(ta)) > 100
    assert "standalone C FMUs" in ta and "pythonfmu FMUs" in tb
    with pytest.raises(ParameterError, match="--fmus 'fmi'"):
        reproduce(tmp_path / "bad", fmus="fmi", log=_quiet)


def test_reproduce_without_the_standalone_ssp_says_what_to_do(tmp_path, monkeypatch):
    """A missing standalone system is an error naming it and the way out (--fmus pythonfmu)."""
    from mwip_fmi.report import prebuild
    from mwip_fmi.report.output import OutputError

    ensure_built()
    gone = tmp_path / "plant_smc1_standalone.ssp"
    monkeypatch.setattr(prebuild, "system_path", lambda controller, fmus: gone)
    with pytest.raises(OutputError, match=f"missing {gone}.*--fmus pythonfmu"):
        prebuild.check_build("standalone", {"smc1"})
    prebuild.check_build("pythonfmu", {"smc1"})  # the pythonfmu path does not need it


def test_slope_searches_on_the_batch_engine_equal_the_reference_engine():
    """Issue 30: `reproduce` runs the slope searches on the batch engine (slope_engine()); what the
    slope rule reads equals the reference engine's bit for bit on both sides of the limits the
    report prints (tracks, stays up), and a coarse search gives the same limits and grid."""
    from mwip_fmi.report.reproduce import slope_engine, slope_searches
    from mwip_fmi.studies import study
    from mwip_fmi.studies.kernel import numba_available

    assert slope_engine() == ("batch" if numba_available() else "reference")
    se = slope_searches("printed")
    pts = [(("smc2 nominal", 1), 48.125), (("smc2 nominal", 1), 48.4375), (("smc1 actual", -1), 2.8125),
           (("smc1 actual", -1), 3.125), (("smc1 actual", -1), 5.0), (("smc1 actual", -1), 5.3125)]
    scs = [se[k](k[1] * math.radians(d)) for k, d in pts]
    a, b = study.run_batch(scs, jobs=1), study.run_many(scs, jobs=1)
    for x, y in zip(a, b):
        for f in ("status", "stop_time", "final_dth_w", "steady_error", "settled", "peak_th_b", "overshoot", "ptp_last5"):
            u, v = getattr(x, f), getattr(y, f)
            assert u == v or (math.isnan(u) and math.isnan(v)), (f, u, v)
    held = [study.slope_holds(m.status, m.ptp_last5, m.final_dth_w) for m in b]
    assert held == [True, False, True, False, False, False] and [m.status for m in b][4:] == ["completed", "fallen"]
    sub = {k: se[k] for k in (("smc1 actual", -1), ("smc2 actual", 1))}
    batch = study.slope_limits(sub, 2, grid_step=5.0, tol=1.0, hi_deg=20.0, engine="batch")
    assert batch == study.slope_limits(sub, 2, grid_step=5.0, tol=1.0, hi_deg=20.0, engine="reference")
    assert [(r.up_deg, r.track_deg) for r in batch] == [(5.0, 2.5), (0.0, 0.0)]  # the bisection to 1 deg


def test_reproduce_writes_report(tmp_path, monkeypatch):
    # short horizons keep it fast; the claims logic and the report are what is under test
    monkeypatch.setattr(scenarios_module, "T_STOP", 4.0)
    monkeypatch.setattr(scenarios_module, "STEADY_T_STOP", 4.0)
    cl, path = reproduce(tmp_path, engine="reference", slopes=False, gifs=False, lqr_sweep=False, log=_quiet)
    text = path.read_text()
    assert "| claim from the paper |" in text and "## Assumption monitor" in text
    for c in cl:
        assert c.claim in text
    failing = [c for c in cl if c.holds is False]
    assert all(c.why for c in failing if "stable on slopes" in c.claim)  # a failing stability claim says why
    assert all((tmp_path / f"{f}_{d}.png").exists() for f in ("fig3", "fig4", "fig5", "lqr") for d in ("paper", "off"))
    assert (tmp_path / "fig2_equilibria.png").exists() and (tmp_path / "fig6_smc1.png").exists()
    for table in ("### Table I", "### Table II", "### Table III", "phi-bound", "*settled*", "## Causal test",
                  "## Surface stability (22)/(42)"):
        assert table in text
    # a run that fell reports its steady error as n/a, and the causal test reran it
    assert "| fig5_smc2_alpha_p5_deg_off | falls at 2.42 s | n/a |" in text
    assert "| fig5_smc2_alpha_p5_deg_off | falls at 2.42 s | 0.585 |" in text


def test_summary_table_wraps_instead_of_cutting():
    long = "word " * 60
    table = summary_table([Claim("a claim", "p", long.strip(), True, "s"), Claim("b", "p", "short", None, "s")])
    lines = table.splitlines()
    assert max(len(x) for x in lines) <= len("a claim") + 2 + 7 + 64
    assert " ".join(x.split("yes")[-1] for x in lines[1:-1]).split() == long.split()  # every word is there
    assert "REPORT.md" in lines[0] and lines[-1].split()[1] == "n/a"


def test_figures_have_0_20_axes_and_fall_markers():
    up = run_scenario(Scenario("u", "u", "u", "smc1", {"lam1": 5.0}, {}, "off", t_stop=3.0), "reference")
    fell = run_scenario(Scenario("f", "f", "f", "smc2", {}, {"alpha": math.radians(5.0)}, "off", t_stop=4.0),
                        "reference")
    assert fell.status == "fallen"
    fig = figure_runs([("stays up", up), ("falls", fell)], reference=7.0, tau1_window=TAU1_WINDOW)
    try:
        legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert f"falls (falls at {fell.stop_time:.2f} s)" in legend and "stays up" in legend and "fall" in legend
        assert REF_LABEL in [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
        from test_figures_read import overlapping_texts

        assert overlapping_texts(fig) == []
        for ax in fig.axes:
            assert ax.get_xlim() == T_AXIS
            marks = [ln for ln in ax.get_lines() if ln.get_marker() == "X" and len(ln.get_xdata())]
            assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(fell.stop_time, abs=2e-3)
            assert any(p.get_x() == 15.0 for p in ax.patches)  # the tau1 window
        lo, hi = fig.axes[1].get_ylim()
        assert hi < float(np.max(fell["plant.dth_w"])) and hi > float(np.max(up["plant.dth_w"]))  # clipped to the survivor
        assert any(a.arrow_patch is not None for a in fig.axes[1].texts if hasattr(a, "arrow_patch"))
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_fig2_equilibria_agree_with_equilibria_py_and_the_settled_runs(tmp_path, runs):
    cases, ends = fig2_cases(runs)
    path, pts = plot_equilibria(cases, ends, tmp_path / "f2.png", 7.0)
    assert path.stat().st_size > 10_000
    flat = next(c for c in cases if c[0] == "lam1 = 5, +0 deg")
    assert pts["x* (4), +0 deg"] == pytest.approx(x_star(flat[1], 7.0)[:2])
    assert pts["x^* (6)"] == pytest.approx(x_hat_star(NOMINAL, 7.0)[:2])
    checked = 0
    for label, p, nom, gains, deg in cases:
        end = [e for e in ends if gains is not None and e[0] in (f"SMC1 lam1 = {gains.lam1:g}, 100 s",)]
        xb = x_bar_star_smc1(p, nom, gains, 7.0) if gains is not None else None
        if xb is not None:
            assert pts[f"x_bar* (21), {label}"] == pytest.approx(xb[:2])
        if end and deg == 0.0:
            assert abs(end[0][2] - xb[1]) <= phi_bound(p, gains, xb[0])
            checked += 1
    assert checked >= 2  # lam1 = 5 and 15 settle in the 100 s runs
