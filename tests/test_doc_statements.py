"""Statements of the docs that were once wrong, each held to the artefact it describes."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest
from helpers import ensure_built

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _text(name: str) -> str:
    return (DOCS / name).read_text()


def test_glibc_named_is_the_newest_symbol_version_of_the_native_runtime():
    from mwip_fmi.fmu.build import fmu_path
    from mwip_fmi.fmu.inspect import symbol_versions, version_key

    ensure_built()
    with zipfile.ZipFile(fmu_path("plant")) as z:
        so = [n for n in z.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")]
        versions = symbol_versions(z.read(so[0])).get("GLIBC", [])
    if not versions:
        pytest.skip("this build carries no linux64 binary that names glibc symbol versions")
    newest = max(versions, key=version_key)
    m = re.search(r"the native runtime needs glibc ([\d.]+) or newer \(the newest symbol version it uses",
                  _text("IMPORT_GUIDE.md"))
    assert m and m.group(1) == newest, (m and m.group(1), newest)


def test_modelica_page_counts_and_lists_every_model():
    from mwip_fmi.modelica import compiler
    from mwip_fmi.modelica.compare import SCENARIOS

    text = _text("modelica.md")
    m = re.search(r"All (\d+) models and blocks compile", text)
    assert m and int(m.group(1)) == len(compiler.models())
    listing = text[text.index("modelica/MWIP/\n"):].split("```", 1)[0]
    for mo in (ROOT / "modelica" / "MWIP").rglob("*.mo"):
        if mo.name != "package.mo":
            assert mo.name in listing, f"{mo.name} missing from the package listing of docs/modelica.md"
    assert {"lqr_flat", "pid_flat"} <= set(SCENARIOS) and "`pid_flat`" in text


def test_reading_parameter_sets_are_as_the_page_says():
    from mwip_fmi.core import readings

    res = ROOT / "ssp" / "resources"
    plant = {p.name[len("reading_"):-len("_plant.ssv")] for p in res.glob("reading_*_plant.ssv")}
    ctrl = {p.name[len("reading_"):-len("_controller.ssv")] for p in res.glob("reading_*_controller.ssv")}
    text = " ".join(_text("reproduction.md").split())
    both = set(re.findall(r"[\w.]+", re.search(r"\(both for ([^;]+);", text).group(1))) - {"and"}
    only_ctrl = set(re.findall(r"[\w.]+", re.search(r"only the controller's for ([^;]+);", text).group(1))) - {"and"}
    assert both == plant & ctrl and only_ctrl == ctrl - plant
    named = set(readings.READINGS) - {"printed", "alpha_flipped"}
    assert plant | ctrl == named, "every reading but printed and alpha_flipped has at least one set"


def test_model_page_names_the_lqr_solver_and_every_controller():
    from mwip_fmi.core.controllers import REGISTRY

    text = _text("MODEL.md")
    lqr_src = (ROOT / "mwip_fmi" / "core" / "controllers" / "lqr.py").read_text()
    assert not re.search(r"^\s*(from|import) scipy", lqr_src, re.M), "the LQR design imports scipy"
    assert "`solve_care`" in text and "solve_continuous_are`" not in text
    for rec in REGISTRY:
        assert re.search(rf"^## {rec.kind.upper()}\b", text, re.M), f"MODEL.md has no section on {rec.kind}"
        for gain in rec.params.names():
            assert f"`{gain}`" in text, f"MODEL.md's controller table lacks {rec.kind}'s {gain}"
    # eta and F_gain are the paper's values (the open-choices table says so): not called the project's
    assert "`eta` and `F_gain` included" in text and "| eta = 1, F = 0.1 \\|f^\\| | the paper's values |" in text


def test_no_page_claims_which_pythons_a_machine_has():
    """'only 3.11 is installed' was wrong (3.10-3.13 were there) and is no fact a user can use."""
    for page in [*DOCS.glob("*.md"), ROOT / "README.md"]:
        text = page.read_text()
        assert not re.search(r"only (Python )?3\.\d+ is installed|tested with 3\.\d+ and 3\.\d+", text), page.name


def test_no_internal_history_in_user_facing_pages():
    """Issue numbers, base commits and upstream bug numbers are the project's history, not a user's help."""
    for page in [*DOCS.glob("*.md"), ROOT / "README.md"]:
        text = page.read_text()
        hits = re.findall(r"\bissue \d+|\bbase commit|pythonfmu (?:issues? )?#\d+|upstream issues? #\d+", text)
        assert not hits, f"{page.name}: {hits}"


def test_the_readme_says_what_a_runs_csv_holds(tmp_path):
    """'every variable at every step' was wrong: the CSV holds time and each FMU's inputs and outputs."""
    from mwip_fmi.cli import main
    from mwip_fmi.fmu.build import ssp_path
    from mwip_fmi.fmu.interface import variables

    ensure_built()
    assert main(["run", str(ssp_path("plant_lqr")), "--stop", "0.01", "--out", str(tmp_path), "--no-progress"]) == 0
    header = (tmp_path / "plant_lqr.csv").read_text().splitlines()[0].split(",")
    io = {f"{comp}.{v.name}" for comp, kind in (("plant", "plant"), ("controller", "lqr"))
          for v in variables(kind) if v.causality in ("input", "output")}
    assert header[0] == "time" and set(header[1:]) == io
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "every variable at every step" not in readme
    assert "(time and every input and output of each FMU at every communication point)" in readme


def test_every_help_ends_with_examples_and_the_readmes_exit_codes():
    """The top-level --help had no examples, and 141 (a closed pipe) was missing from the table."""
    from mwip_fmi.cli import parser, subcommands
    from mwip_fmi.cosim.exits import CODES

    p = parser()
    for name, text in [("mwip-fmi", p.format_help()), *((n, sp.format_help()) for n, (sp, _) in subcommands(p).items())]:
        assert "\nexamples:\n" in text and text.index("examples:") < text.index("exit codes:"), name
    readme = (ROOT / "README.md").read_text()
    assert "Every command's `--help` ends with examples and these exit codes, the same for every command" in readme
    table = readme.split("| code | meaning |", 1)[1].split("\n\n", 1)[0]
    assert [int(c) for c in re.findall(r"^\| (\d+) \|", table, re.M)] == list(CODES)


def _uses_th_w(kind: str) -> bool:
    from mwip_fmi.core.controllers import make_controller
    from mwip_fmi.core.controllers.base import Measured

    outputs = []  # tau and the diagnostic (tau alone may be saturated)
    for th_w in (0.0, 1.0):
        c = make_controller(kind)
        c.start(7.0)
        c.advance(1e-3, 7.0)
        outputs.append(tuple(c.output(1e-3, Measured(th_w=th_w, th_b=-0.1, dth_w=0.5, dth_b=0.1), 7.0)))
    return outputs[0] != outputs[1]


def test_the_pages_name_the_controllers_that_use_th_w():
    """'only SMC2 uses th_w' was wrong: the PID integrates the wheel-angle error too."""
    from mwip_fmi.core.controllers import REGISTRY

    users = {r.kind for r in REGISTRY if _uses_th_w(r.kind)}
    assert users == {"smc2", "pid"}, users  # the sentences below name these two
    assert "`th_w` (every controller has the input; SMC2 and the PID use it)" in _text("IMPORT_GUIDE.md")
    assert "only SMC2 and\n    the PID use `th_w`" in _text("fmus.md")


def test_the_variables_page_gives_the_units_the_xml_gives():
    """Integer and Boolean variables were listed with unit '1'; the modelDescription.xml gives them none."""
    import importlib.util
    import xml.etree.ElementTree as ET

    from mwip_fmi.fmu.build import fmu_path
    from mwip_fmi.fmu.interface import kinds

    ensure_built()
    spec = importlib.util.spec_from_file_location("mwip_docs_hooks", DOCS / "hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    page = {}
    for section in hooks.variable_tables().split("\n## ")[0:]:
        model = section.lstrip("# ").split("\n", 1)[0]
        page[model] = {m.group(1): m.group(2) for m in re.finditer(r"^\| `(\w+)` \| \w+ \| \w+ \| ([^|]*) \|",
                                                                      section, re.M)}
    for kind in kinds():
        with zipfile.ZipFile(fmu_path(kind)) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
        xml = {sv.get("name"): (sv[0].get("unit") or "") for sv in root.iter("ScalarVariable")}
        rows = page[root.get("modelName")]
        assert rows and {n: u.strip() for n, u in rows.items()} == xml, kind


def test_pointers_to_the_readme_name_what_it_says():
    """IMPORT_GUIDE sent simulate_ssp's first two torques to the README, whose text is in ssp.md."""
    readme = " ".join((ROOT / "README.md").read_text().split())
    for page in DOCS.glob("*.md"):
        for what in re.findall(r"see the README \(([^)]*)\)", page.read_text()):
            assert " ".join(what.replace("its ", "").split()) in readme, (page.name, what)
    row = next(line for line in _text("IMPORT_GUIDE.md").splitlines() if line.startswith("| `fmpy.ssp.simulate_ssp`"))
    assert "[SSP systems](ssp.md) (its first two torques)" in row and "its first two torques" in _text("ssp.md")


def test_speeds_are_quoted_from_the_records_with_their_conditions():
    """'8.4 runs of 20 s per second' and the FMI 3.0 per-step times stood without the machine and
    load they were measured at, next to another run's number for the same pair."""
    for page in [*DOCS.glob("*.md"), ROOT / "README.md"]:
        text = page.read_text()
        for m in re.finditer(r"\d[\d.,]*(<!-- /value -->)?\s*(?:µs|us) per step|\d[\d.]*(<!-- /value -->)? runs of 20 s",
                             text):
            target = re.search(r"target|at most|<=|≤", text[max(0, m.start() - 30):m.start()])
            assert target or m.group(1) or m.group(2), f"{page.name}: a measured speed not injected: {m.group(0)!r}"
    studies = " ".join(_text("studies.md").split())
    assert re.search(r"bench_sweep\.py`, on <!-- value sweep\.machine -->.*?<!-- value sweep\.runs20_per_s\.1 -->"
                     r".*?<!-- value sweep\.runs20_per_s -->", studies)
    fmus = " ".join(_text("fmus.md").split())
    assert re.search(r"one run of `python benchmarks/bench_cosim\.py` \(<!-- value bench\.last_machine -->.*?"
                     r"<!-- value bench\.step\.master_fmi3 -->.*?<!-- value bench\.step\.master -->.*?"
                     r"<!-- value bench\.ratio\.fmi3_fmi2 -->", fmus)
