"""Other people's FMUs in our master (issue 34): the Reference-FMUs built here (as co-simulation and, as
copies offering Model Exchange only, integrated by fmpy's CVODE) and MapleSim's exported FMUs, each
against fmpy's simulate_fmu, fmusim (slow tier) and the vendor's CSV; refusals named.

The cases, limits and known deviations are in tests/third_party.py; docs/third-party.md's table is
written from the same runs (`python tests/third_party.py table`) and checked here."""
from __future__ import annotations

import re

import pytest

import third_party as tp

REFUSED = {
    "Reference-FMUs-0.0.39-3.0-CS-Clocks": r"no co-simulation interface \(Scheduled Execution only\)",
    **{f"Reference-FMUs-0.0.39-3.0-{k}-StateSpace": r"has no output the master can record \(y: Float64 array\)"
       for k in ("CS", "ME")},
    "MapleSim-2024-3.0-CS-CoupledClutches": r"has no output the master can record \(outputs: Float64 array\)",
    "MapleSim-2024-3.0-CS-SlidingCrank": r"has no output the master can record \(CrankRotation: Float64 array, "
                                         r"Displacement: Float64 array\)",
}
"""Every case the master refuses, with the words of its message (a refusal not listed fails)."""
LONG = {"Rectifier"}
"""MapleSim's Rectifier steps 1e6 times (h = 0.1 us for 0.1 s): its run is in the slow tier."""


@pytest.fixture(scope="module")
def cases():
    try:
        return tp.all_cases()
    except FileNotFoundError as e:
        pytest.skip(f"the Reference-FMUs cannot be built: {e}")


@pytest.fixture(scope="module")
def outcomes(cases):
    """Every case but the long ones, run once in our master and in fmpy."""
    return {c.id: tp.run_case(c) for c in cases if c.name not in LONG or c.kind == "ME"}


def test_every_reference_fmu_of_both_fmi_versions_is_in_the_set(cases):
    names = {(c.fmi, c.kind, c.name) for c in cases if c.source.startswith("Reference-FMUs")}
    for fmi in ("2.0", "3.0"):
        for kind in ("CS", "ME"):  # ME: a copy offering Model Exchange only
            assert {(fmi, kind, m) for m in ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair",
                                             "VanDerPol")} <= names
    assert {("3.0", "CS", "Clocks"), ("3.0", "CS", "StateSpace"), ("3.0", "ME", "StateSpace")} <= names
    assert ("3.0", "ME", "Clocks") not in names  # it offers no Model Exchange


def test_model_exchange_copies_offer_model_exchange_only(cases):
    from fmpy import read_model_description

    me = [c for c in cases if c.source.startswith("Reference-FMUs") and c.kind == "ME"]
    assert len(me) == 13
    for c in me:
        md = read_model_description(str(c.fmu))
        assert md.coSimulation is None and md.modelExchange is not None, c.id


def test_reference_fmus_give_fmpys_numbers(outcomes):
    ran = [o for o in outcomes.values() if o.case.source.startswith("Reference-FMUs") and not o.refused]
    assert len(ran) == 24  # 12 as co-simulation (Feedthrough's String and Float32 ... left out), 12 as ME
    for o in ran:
        assert o.errors["fmpy"] <= tp.FMPY_TOL, (o.case.id, o.errors)
    me = [o for o in ran if o.case.kind == "ME"]
    assert len(me) == 12 and all(o.errors["fmpy"] == 0 for o in me)  # fmpy's own CVODE run: the same bits
    stair = [o for o in ran if o.case.name == "Stair"]
    assert [o.stop_time for o in stair] == [9.0] * 4  # it asks to stop there; fmpy stops there too


def test_refusals_are_the_masters_messages(outcomes):
    refused = {k: o.refused for k, o in outcomes.items() if o.refused}
    present = {k: v for k, v in REFUSED.items() if k in outcomes}
    assert set(refused) == set(present), (sorted(refused), sorted(present))
    for k, pattern in present.items():
        assert re.search(pattern, refused[k]), (k, refused[k])


def test_maplesim_fmus_give_the_vendors_and_fmpys_numbers(outcomes):
    ran = [o for o in outcomes.values() if o.case.source.startswith("MapleSim") and not o.refused]
    if not ran:
        pytest.skip(tp.MAPLESIM_HOW)
    assert {o.case.id for o in ran} >= {"MapleSim-2023-2.0-CS-ControlledTemperature",
                                        "MapleSim-2024-3.0-CS-ControlledTemperature"}
    for o in ran:
        assert o.beyond() == _known(o.case), (o.case.id, o.errors)
        assert "fmpy" in o.errors and ("vendor" in o.errors or o.case.ref is None)
    with_csv = [o for o in ran if "vendor" in o.errors and o.case.id not in tp.DEVIATIONS and o.case.kind == "CS"]
    assert len(with_csv) >= 3 and max(o.errors["vendor"] for o in with_csv) <= tp.VENDOR_TOL
    me = [o for o in ran if o.case.kind == "ME" and o.case.id not in tp.DEVIATIONS]  # CSVs at rtol 1e-5
    assert len(me) >= 5 and all(o.case.ref_tol == 1e-5 and o.errors["vendor"] <= 1e-3 and o.outside_band == 0
                                for o in me), [(o.case.id, o.errors) for o in me]


@pytest.mark.slow
def test_maplesim_long_runs_match(cases):
    long = [c for c in cases if c.name in LONG and c.kind == "CS"]
    if not long:
        pytest.skip(tp.MAPLESIM_HOW)
    for c in long:
        o = tp.run_case(c)
        assert o.beyond() == _known(c) and "vendor" in o.errors, (c.id, o.errors)
        assert o.outside_band == 0 and o.errors["fmpy"] <= tp.FMPY_TOL


def _known(case: tp.Case) -> list[str]:
    """The reference a case is known to miss (tests/third_party.py's DEVIATIONS), or none."""
    return [tp.DEVIATIONS[case.id][0]] if case.id in tp.DEVIATIONS else []


def test_reference_fmus_give_fmusims_numbers(cases):
    fmusim = tp.fmusim_path()
    if fmusim is None:
        pytest.skip("fmusim not built: ../shared/tools/fmi-hosts/build.sh $FMI_HOSTS_DIR (as .ci/run does)")
    for c in cases:
        if c.source.startswith("Reference-FMUs") and c.id not in REFUSED:
            o = tp.run_case(c, fmusim)
            limit = tp.ME_FMUSIM_TOL if c.kind == "ME" else tp.FMPY_TOL  # ME: fmusim's own CVODE driver
            assert o.errors["fmusim"] <= limit and "fmusim" not in o.beyond(), (c.id, o.errors)


def test_the_docs_table_is_this_runs(outcomes):
    """docs/third-party.md's table has a row per case with the verdict this run gives (the numbers are
    the run's that wrote it, `python tests/third_party.py table`)."""
    m = tp.TABLE.search(tp.DOC.read_text())
    assert m, "docs/third-party.md has no table markers"
    rows = {}
    for line in m.group(2).splitlines()[2:]:
        cells = [x.strip() for x in line.strip("|").split("|")]
        rows[(cells[0], cells[1], cells[2], cells[3])] = cells[-1]
    for o in outcomes.values():
        c = o.case
        key = (c.source, c.name, c.fmi, c.kind)
        assert key in rows, f"no row for {c.id} in docs/third-party.md: run `python tests/third_party.py table`"
        assert rows[key] == tp.row_result(o), (c.id, rows[key], tp.row_result(o))


def test_info_names_another_tools_binary_unknown_not_pythonfmu(cases):
    """The binary label (``info``, the build table) reads the binary: the Reference-FMUs' FMI 3.0
    binaries export fmi3InstantiateCoSimulation as pythonfmu3's do, but carry no pythonfmu code."""
    from mwip_fmi.cosim.binaries import binary_kind

    reference = [c for c in cases if c.source.startswith("Reference-FMUs") and c.kind == "CS"]
    assert {binary_kind(c.fmu) for c in reference} == {"unknown"}, {c.id: binary_kind(c.fmu) for c in reference}
