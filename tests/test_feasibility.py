"""The feasibility search of issue 35: the space, the claim predicates, the resumable search,
the FMU recheck and the report section.

The search tests run the real pipeline on a tiny design with the horizons shortened (the cases
of the readings study and the slope probes at 1 s), so that they stay cheap; the predicates
are tested on hand-built run outcomes on both sides of each threshold.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mwip_fmi.core import readings as rdg
from mwip_fmi.core.params import ACTUAL, NOMINAL, SPECS, ParameterError
from mwip_fmi.core.scenarios import REF, Scenario
from mwip_fmi.studies import feasibility as F
from mwip_fmi.studies import study
from mwip_fmi.studies.monitor import Metrics

pytest.importorskip("numba", reason="the search steps runs with per-run constants: pip install 'mwip-fmi[batch]'")


# --- the space ----------------------------------------------------------------------------------

def test_every_dimension_has_bounds_a_scale_and_where_they_come_from():
    assert len(F.SPACE) >= 18 and len(set(F.NAMES)) == len(F.NAMES)
    for d in F.SPACE:
        assert d.source and d.low <= d.high, d.name
        lo, hi = d.value(0.0), d.value(np.nextafter(1.0, 0.0))
        if d.scale in ("linear", "log"):
            assert lo == pytest.approx(d.low) and hi == pytest.approx(d.high), d.name
            mid = d.value(0.5)
            assert mid == pytest.approx((d.low + d.high) / 2 if d.scale == "linear" else math.sqrt(d.low * d.high))
            assert d.unit_of(mid) == pytest.approx(0.5)
        else:
            assert (lo, hi) == (d.levels[0], d.levels[-1]), d.name
    need = {"m_b", "I_b", "m_b_hat", "I_b_hat", "F_gain", "beta", "phi", "noise_sd", "noise_basis", "noise_period",
            "D_w", "D_b", "tau1_t_on", "tau1_duration", "slope_deg"}
    assert need <= set(F.NAMES)


def test_the_bounds_are_the_papers_numbers():
    """Table II's two rows lie inside the body ranges, 25 % around them; the two readings of Table
    III's 'covariance' are the noise range's ends; D_w spans N m s/rad and the per-metre reading."""
    for name, rows in (("m_b", (NOMINAL.m_b, ACTUAL.m_b)), ("I_b", (NOMINAL.I_b, ACTUAL.I_b)),
                       ("m_b_hat", (NOMINAL.m_b, ACTUAL.m_b))):
        d = F.DIMS[name]
        assert (d.low, d.high) == pytest.approx((0.75 * min(rows), 1.25 * max(rows)))
        assert "Table II" in d.source or "Table II" in F.DIMS["m_b"].source
    sd = F.DIMS["noise_sd"]
    assert (sd.low, sd.high) == pytest.approx((SPECS["noise_var_th_b"].default,
                                               math.sqrt(SPECS["noise_var_th_b"].default)))
    dw = F.DIMS["D_w"]
    assert dw.low < ACTUAL.D_w * SPECS["r"].default ** 2 < ACTUAL.D_w < dw.high
    assert F.DIMS["beta"].high < 1.0 and F.DIMS["phi"].low > 0
    assert F.DIMS["tau1_t_on"].low < SPECS["tau1_t_on"].default < F.DIMS["tau1_t_on"].high
    assert F.DIMS["slope_deg"].low < 5.0 < F.DIMS["slope_deg"].high


def test_a_point_is_a_reading_that_runs_as_the_named_ones():
    u = [0.5] * len(F.SPACE)
    x = F.values(u)
    rd = F.reading(x)
    fig4 = Scenario("s", "fig4", "SMC1 alpha = +5 deg", "smc1", {"lam1": 5.0}, {"alpha": math.radians(5)})
    sc = rdg.apply(rd, fig4)
    assert sc.plant["alpha"] == pytest.approx(math.radians(x["slope_deg"]))
    assert sc.gains["beta1"] == x["beta"] and "beta2" not in sc.gains and sc.gains["lam1"] == 5.0
    assert sc.nominal["m_b"] == x["m_b_hat"] and sc.plant["m_b"] == x["m_b"]
    lqr = rdg.apply(rd, Scenario("l", "lqr", "LQR", "lqr"))
    assert lqr.gains == {k: x[k] for k in ("q_th_b", "q_dth_w", "r_tau")}
    paper = rdg.apply(rd, dataclasses.replace(fig4, dist_overrides={"seed": 1}))
    per_second = x["noise_basis"] == 1.0
    want = x["noise_sd"] ** 2 / (x["noise_period"] if per_second else 1.0)
    assert paper.dist_overrides["noise_var_th_b"] == pytest.approx(want)
    assert paper.dist_overrides["tau1_t_off"] == pytest.approx(x["tau1_t_on"] + x["tau1_duration"])
    with pytest.raises(ParameterError, match="coordinates"):
        F.values([0.5] * 3)


def test_the_design_is_a_resumable_prefix_of_one_sobol_sequence():
    whole = F.design(0, 16)
    assert np.array_equal(F.design(8, 8), whole[8:])
    assert whole.min() >= 0 and whole.max() < 1 and whole.shape == (16, len(F.SPACE))


# --- the claims on hand-built outcomes ----------------------------------------------------------

def _up(e: float = 0.5, overshoot: float = 0.0) -> Metrics:
    return Metrics("completed", 20.0, REF + e, e, True, math.nan, 0.2, overshoot, math.nan, 0.01)


def _fall(t: float = 3.0) -> Metrics:
    return Metrics("fallen", t, math.nan, math.nan, False, math.nan, 1.57, math.nan, math.nan, 0.0)


def _cells(**over) -> dict[str, study.Cell]:
    """Every case of the readings study up, with its own steady error; ``over``: case -> Cell."""
    c = {"SMC1 lam1=5 +0deg": study.Cell(_up(0.5), [_up(0.5)]), "SMC1 lam1=15 +0deg": study.Cell(_up(1.0), [_up(1.0)]),
         "SMC1 lam1=5 +5deg": study.Cell(_up(-0.3), [_up()]), "SMC1 lam1=5 -5deg": study.Cell(_up(0.8), [_up()]),
         "SMC2 +0deg": study.Cell(_up(0.01, 2.0), [_up(0.01)]), "SMC2 +5deg": study.Cell(_up(-0.02), [_up(0.02)]),
         "SMC2 -5deg": study.Cell(_up(0.03), [_up(0.03)]), "LQR": study.Cell(_fall(), [_fall()])}
    c.update(over)
    return c


def _verdict(key: str, cells: dict[str, study.Cell], slopes=()) -> study.Verdict:
    v = {v.key: v for v in study.verdicts(study.ReadingResult(rdg.get("printed"), cells, list(slopes)))}
    return v[key]


def _slopes(up: float, down: float) -> list[study.SlopeResult]:
    return [study.SlopeResult("smc2", 1, up, up, True, 1), study.SlopeResult("smc2", -1, down, down, True, 1)]


def test_all_seven_predicates_hold_on_the_reference_outcome_and_quote_the_paper():
    v = study.verdicts(study.ReadingResult(rdg.get("printed"), _cells(), _slopes(45.0, 47.0)))
    assert [x.key for x in v] == list(F.KEYS) and all(x.holds and x.margin >= 0 for x in v)
    for k in F.KEYS:
        words, rule = study.CLAIM_WORDS[k]
        assert words.count("'") >= 2 and rule, k  # the paper's words, quoted


@pytest.mark.parametrize("key, below, above", [
    # SMC2's error: "very small" = below 1 % of dth_w* (0.07 rad/s), on every run
    ("fig5", {"SMC2 -5deg": study.Cell(_up(0.0699), [_up(0.03)])}, {"SMC2 -5deg": study.Cell(_up(0.0701), [_up(0.03)])}),
    ("fig5", {"SMC2 +5deg": study.Cell(_up(0.01), [_up(-0.0699)])}, {"SMC2 +5deg": study.Cell(_up(0.01), [_up(-0.0701)])}),
    # Fig. 4: a steady error > 0.05 rad/s on every slope
    ("fig4", {"SMC1 lam1=5 +5deg": study.Cell(_up(-0.0501), [])}, {"SMC1 lam1=5 +5deg": study.Cell(_up(-0.0499), [])}),
    # Fig. 3: |e(5)| < |e(15)|, same sign, both > 0.05
    ("fig3", {"SMC1 lam1=15 +0deg": study.Cell(_up(0.5001), [])}, {"SMC1 lam1=15 +0deg": study.Cell(_up(0.4999), [])}),
    ("fig3", {"SMC1 lam1=15 +0deg": study.Cell(_up(1.0), [])}, {"SMC1 lam1=15 +0deg": study.Cell(_up(-1.0), [])}),
    # overshoot: SMC2's above SMC1's (0.0 here)
    ("overshoot", {"SMC1 lam1=5 +0deg": study.Cell(_up(0.5, 1.999), [])},
     {"SMC1 lam1=5 +0deg": study.Cell(_up(0.5, 2.001), [])}),
    # stays up: one fall on one seed fails it
    ("up", {}, {"SMC1 lam1=5 -5deg": study.Cell(_up(0.8), [_up(), _fall(19.9)])}),
    # the LQR: every run falls, one that stays up fails it
    ("lqr", {"LQR": study.Cell(_fall(), [_fall(), _fall()])}, {"LQR": study.Cell(_fall(), [_fall(), _up()])}),
])
def test_each_predicate_flips_at_its_threshold(key, below, above):
    hold, fail = _verdict(key, _cells(**below)), _verdict(key, _cells(**above))
    assert hold.holds and not fail.holds, (hold.measured, fail.measured)
    assert hold.margin >= 0 > fail.margin


def test_the_slope_claim_flips_at_40_and_50_deg_and_the_probes_agree():
    for up, down, holds in ((40.0, 60.0, True), (39.9, 60.0, False), (50.0, 50.0, True), (50.1, 55.0, False),
                            (48.0, 30.0, False)):
        assert _verdict("slope", _cells(), _slopes(up, down)).holds is holds, (up, down)
        lo, hi = F.SLOPE_PROBES  # the four probes see the limits as "tracks at 40", "tracks at 50"
        probe = F.slope_verdict({(1, lo): up >= lo, (-1, lo): down >= lo, (1, hi): up > hi, (-1, hi): down > hi})
        assert probe.holds is holds, (up, down)


def test_a_miss_is_counted_in_the_claims_unit():
    r = {k: True for k in F.KEYS} | {f"{k}_margin": 0.0 for k in F.KEYS} | {"held": 7}
    assert F.closeness(r) == (-7, 0.0)
    r |= {"fig5": False, "fig5_margin": -0.035, "lqr": False, "lqr_margin": -1.0, "held": 5}
    assert F.miss(r, "fig5") == pytest.approx(0.5) and F.miss(r, "lqr") == 1.0
    r |= {"up": False, "up_margin": -math.inf}
    assert F.miss(r, "up") == F.MISS_FELL


# --- the per-run batch the search stands on ----------------------------------------------------

def test_one_controller_per_run_gives_each_runs_own_numbers():
    from mwip_fmi.studies.batch import simulate_batch
    from mwip_fmi.studies.engine import controller, dist

    scs = [Scenario("x", "x", "x", "smc2", {"phi": phi, "beta2": b}, {"alpha": a}, "paper", t_stop=1.0,
                    dist_overrides={"seed": s}, nominal={"m_b": mb})
           for phi, b, a, s, mb in ((0.02, 0.1, 0.0, 0, 137.6), (0.3, 0.5, 0.08, 1, 250.0), (0.05, 0.0, -0.08, 2, 300.0))]
    plants, dists = [ACTUAL.replace(**sc.plant) for sc in scs], [dist(sc) for sc in scs]
    together = simulate_batch([controller(sc) for sc in scs], plants, dists, t_stop=1.0, overshoot=True)
    alone = [simulate_batch(controller(sc), [p], [d], t_stop=1.0, overshoot=True)[0]
             for sc, p, d in zip(scs, plants, dists)]
    assert together == alone and len({r["final_dth_w"] for r in together}) == 3
    with pytest.raises(ValueError, match="one class"):
        simulate_batch([controller(scs[0]), controller(Scenario("l", "l", "l", "lqr"))], plants[:2], dists[:2])


def test_the_compiled_loop_gives_the_rows_of_the_per_step_engine_bit_for_bit():
    """Six points of the committed design, as the per-step engine (batch engine 1) computed them
    (tests/data: the closest point of the design, the 45-deg claim held, the LQR failing on every
    seed, a limit beyond 50 deg, points whose runs fall), recomputed with the whole loop compiled
    at the full horizons: every field equal (verdicts, margins, texts, runs), no tolerance."""
    import json
    from pathlib import Path

    from mwip_fmi.studies.batch import ENGINE_VERSION

    assert ENGINE_VERSION == 2 and study.SLOPE_T_STOP == 40.0  # the real horizons, not the short ones below
    doc = json.loads((Path(__file__).parent / "data" / "feasibility_engine1_rows.json").read_text())
    want = {r["index"]: r for r in doc["rows"]}
    got = F._chunk(F.Stage("design", F.FULL_POINTS, (0, 1, 2)), sorted(want))
    assert {r["held"] for r in got} >= {0, 6} and any(math.isnan(r["slope_margin"]) for r in got)
    for r in got:
        old = want[r["index"]]
        assert set(r) == set(old)
        for k, v in r.items():
            same = v == old[k] or (isinstance(v, float) and math.isnan(v) and math.isnan(old[k]))
            assert same, (r["index"], k, v, old[k])


# --- the search: tiny, with short horizons -----------------------------------------------------

@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """The readings study's cases and the slope probes at 1 s (what the search runs, shortened)."""
    mp = pytest.MonkeyPatch()
    cases = study.study_cases()
    mp.setattr(study, "study_cases", lambda: [dataclasses.replace(c, t_stop=1.0) for c in cases])
    mp.setattr(study, "SLOPE_T_STOP", 1.0)
    yield tmp_path_factory.mktemp("feas")
    mp.undo()


@pytest.fixture(scope="module")
def whole(short):
    """An uninterrupted tiny run: 4 design points, 2 refinement points, 1 seed, one FMU recheck."""
    from mwip_fmi.report.feasibility import prepare_fmus

    return F.run(short / "whole", points=4, seeds=1, refine=2, jobs=1, chunk=2, progress=False, fmu_check=1,
                 log=lambda s: None, prepare_fmus=prepare_fmus)


def _key(rows):
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def test_an_interrupted_search_resumes_to_the_same_rows(short, whole, monkeypatch):
    real = F._chunk
    calls = {"n": 0}

    def flaky(stage, indices):
        calls["n"] += 1
        if calls["n"] == 2:  # Ctrl-C in the second chunk of the design
            raise KeyboardInterrupt
        return real(stage, indices)

    monkeypatch.setattr(F, "_chunk", flaky)
    first = F.run(short / "resumed", points=4, seeds=1, refine=2, jobs=1, chunk=2, progress=False, fmu_check=0,
                  log=lambda s: None)
    assert first.interrupted and len(first.design.rows) == 2 and first.refine is None
    monkeypatch.setattr(F, "_chunk", real)
    again = F.run(short / "resumed", points=4, seeds=1, refine=2, jobs=1, chunk=2, progress=False, fmu_check=0,
                  log=lambda s: None)
    assert not again.interrupted and again.design.ran == 2
    assert _key(again.design.rows) == _key(whole.design.rows)
    assert _key(again.refine.rows) == _key(whole.refine.rows)


def test_the_rows_carry_every_claim_and_the_refinement_stays_in_the_box(whole):
    assert len(whole.rows) == 6 and {r["stage"] for r in whole.rows} == {"design", "refine"}
    for r in whole.rows:
        assert r["held"] == sum(bool(r[k]) for k in F.KEYS) and r["runs"] >= 8 + 4
        assert all(0.0 <= r[f"u_{n}"] < 1.0 for n in F.NAMES)
    s = whole.summary
    assert s.n == 6 and sum(s.held.values()) == 6 and s.best[0] is min(whole.rows, key=F.closeness)


def test_the_fmu_recheck_reruns_the_same_runs_with_the_same_numbers(whole):
    """Every run the batch engine made for the checked point, through the standalone FMUs."""
    (c,) = whole.checks
    assert c.runs >= 12 and c.status_mismatches == 0 and c.verdicts_equal
    assert c.max_difference <= 1e-9
    assert c.slope_agrees


def test_the_section_answers_first_and_replaces_an_older_one(whole, tmp_path):
    from mwip_fmi.report import feasibility as R

    report = tmp_path / "REPORT.md"
    report.write_text("# Report\n\nkept text\n")
    R.write(whole, report)
    text = report.read_text()
    assert text.startswith("# Report\n\nkept text\n") and text.count(R.BEGIN) == 1
    body = text.split(R.BEGIN, 1)[1]
    first = body.split("\n\n", 2)[1]  # the first paragraph after the heading: the answer, verdict in bold
    assert first.startswith(("**Yes:**", "**No:**")) and "6 points" in first and first.count("**") == 2
    assert "**Below the size asked for:**" in body and "4 design points x 1 seeds (0.0 % of that)" in body
    assert "the latest session (refine, 2 points," in body and "batch engine 2" in body  # its own CPU per point
    assert (tmp_path / "feasibility" / "claims.png").is_file()
    for d in F.SPACE:
        assert f"`{d.name}`" in body
    R.write(whole, report)  # again: replaced, not appended
    assert report.read_text().count(R.BEGIN) == 1 and report.read_text().startswith("# Report")


def test_a_continued_design_gets_a_new_refinement(short, monkeypatch):
    """The refinement is made around the design's closest points: once the design has grown (a run
    stopped by --minutes, then continued), the stored refinement is not reused; a rerun of the same
    design resumes it."""
    import json

    kw = dict(points=4, seeds=1, refine=1, jobs=1, chunk=2, progress=False, fmu_check=0, log=lambda s: None)
    real, calls = F._chunk, {"n": 0}

    def stop_second(stage, indices):
        calls["n"] += 1
        if calls["n"] == 2:  # Ctrl-C in the design's second chunk: 2 of 4 points done
            raise KeyboardInterrupt
        return real(stage, indices)

    monkeypatch.setattr(F, "_chunk", stop_second)
    assert F.run(short / "grow", **kw).interrupted
    monkeypatch.setattr(F, "_chunk", real)
    part = F.run(short / "grow", **kw, minutes=0)  # the design as it stands: 2 points, refined
    meta = short / "grow" / "refine" / "study.json"
    assert len(part.design.rows) == 2 and part.refine.ran == 1 and json.loads(meta.read_text())["design_rows"] == 2
    grown = F.run(short / "grow", **kw)
    assert len(grown.design.rows) == 4 and grown.refine.ran == 1 and json.loads(meta.read_text())["design_rows"] == 4
    assert [list(p) for p in F.refine_points(grown.design.rows, 1)] == json.loads(meta.read_text())["plan"]["points"]
    again = F.run(short / "grow", **kw)
    assert again.refine.ran == 0 and _key(again.refine.rows) == _key(grown.refine.rows)
    sessions = F.stored_cost(short / "grow" / "design", "sessions")
    assert [x["points"] for x in sessions] == [2, 2] and all(x["cpu_s"] > 0 and x["engine"] == 2 for x in sessions)


def test_where_the_feasible_points_lie_names_the_bounds_they_reach():
    from mwip_fmi.report.feasibility import where_text
    from mwip_fmi.studies import feasibility as F

    def point(u, stage):  # every quantity at unit coordinate u, m_b at its upper bound
        p = {d.name: d.value(u) for d in F.SPACE}
        p["m_b"] = F.DIMS["m_b"].high
        return {**p, "stage": stage}

    text = where_text([point(0.40, "design"), point(0.50, "refine")])
    assert text.startswith("Where the 2 points lie (1 design, 1 refine): `m_b` 388.2 - 388.2 (0 % of its range)")
    assert "`I_b` " in text and "(10 % of its range)" in text
    assert "`m_b` its upper bound (388.2 kg)" in text and "its lower bound" not in text
    inside = [{**point(0.5, "design"), "m_b": F.DIMS["m_b"].value(0.5)}]
    assert "reach" not in where_text(inside)  # nowhere near a bound: nothing said
