"""The claims report: computed from runs, deterministic facts hold, figures and GIFs exist."""
import math

import numpy as np
import pytest
from PIL import Image

from helpers import ensure_built
from mwip_fmi.animate import animate_runs
from mwip_fmi.engine import run_scenario
from mwip_fmi.equilibria import x_bar_star_smc1
from mwip_fmi.monitor import metrics, realized_plant
from mwip_fmi.params import NOMINAL, SMC1Params
from mwip_fmi.plots import plot_runs
from mwip_fmi.reproduce import claims, max_slope, reproduce, run_all, summary_table
from mwip_fmi.scenarios import Scenario, paper_scenarios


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
    assert cl["SMC2 removes the steady error (very small error)"].holds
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


def test_max_slope_bisection_brackets_the_boundary():
    r = max_slope("smc2", "nominal", +1, engine="reference", tol_deg=2.0)
    assert 30.0 < r.max_deg < 60.0  # measured 47.9 deg at 0.5 deg resolution
    assert r.runs == 1 + math.ceil(math.log2(89.5 / 2.0))


def test_report_figures_and_gifs(tmp_path, runs):
    fig = [(r.scenario.label, r.result) for r in runs.values() if r.scenario.figure == "fig5"][:3]
    path, panels = plot_runs(fig, tmp_path / "f.png", reference=7.0)
    assert panels == 4 and path.stat().st_size > 20_000
    sel = [(r.scenario.label, r.scenario.plant.get("alpha", 0.0), r.result) for r in runs.values()
           if r.scenario.figure == "fig4" and r.scenario.disturbances == "paper"]
    gif, n = animate_runs(sel, tmp_path / "a.gif", t_stop=20.0, fps=2.0)
    assert n == 41
    with Image.open(gif) as im:
        assert im.n_frames == n and im.size[0] > 3 * im.size[1] / 2  # three panels side by side


def test_reproduce_writes_report(tmp_path):
    cl, path = reproduce(tmp_path, engine="reference", slopes=False, gifs=False, log=_quiet)
    text = path.read_text()
    assert "| claim from the paper |" in text and "## Assumption monitor" in text
    for c in cl:
        assert c.claim in text
    failing = [c for c in cl if c.holds is False]
    assert all(c.why for c in failing)  # every failing claim says why
    assert all((tmp_path / f"{f}_{d}.png").exists() for f in ("fig3", "fig4", "fig5", "lqr") for d in ("paper", "off"))


def test_readings_study_counts_runs_per_reading():
    from mwip_fmi.reproduce import readings_study

    r = readings_study(seeds=range(2), jobs=2)
    assert len(r) == 2 * 3 * 3
    for (label, deg, reading), (up, n) in r.items():
        assert n == (1 if reading == "off" else 2) and 0 <= up <= n
    # the deterministic 'off' cells agree with the scenario runs (SMC2 flat stays up, +5 deg falls)
    assert r[("SMC2", 0.0, "off")] == (1, 1) and r[("SMC2", 5.0, "off")] == (0, 1)
