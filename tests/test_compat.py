"""The compatibility tree (issue 34.4): our FMUs with _ref.csv, _in.csv, _ref.opt and a ReadMe in
the FMI Cross-Check layout (linux64 / x86_64-linux and win64 / x86_64-windows folders), checked by
fmpy's own validation (validate_vendor_repo, which looks at FMI 1.0/2.0 only, so FMI 3.0 folders go
through its validate_test_fmu directly).  Written once per module for one plant, one controller and
one loop FMU of every family and FMI version (10 FMUs).  The importers (mwip_fmi/report/importers.py)
run one plant and one controller each in the quick tier; every FMU in every importer is the slow test
at the end."""
from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import ensure_built

from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.report import compat, importers

SUBSET = ("MwipPlant", "MwipLQR", "MwipLoop_lqr")


def subset() -> list[compat.Fmu]:
    return [f for f in compat.shipped(DEFAULT_OUT) if f.model in SUBSET]


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    ensure_built()
    out = tmp_path_factory.mktemp("compat")
    return out, compat.write_tree(out, DEFAULT_OUT, subset(), with_hosts=False)


def test_every_family_and_fmi_version_is_in_the_subset():
    got = {(f.family, f.fmi) for f in subset()}
    assert got == {(fam, fmi) for fam in ("pythonfmu", "standalone", "loop") for fmi in ("2.0", "3.0")}
    assert len(compat.shipped(DEFAULT_OUT)) == 28  # 5 models x 2 families x 2 FMI versions + 4 loops x 2
    me = sorted(DEFAULT_OUT.rglob('MwipPlantME.fmu'))  # Model Exchange only: not in the cs tree
    assert len(me) == 2 and not any(compat.co_simulation(p) for p in me)


def test_fmpy_validates_the_tree(tree):
    from fmpy.cross_check.validate_vendor_repo import validate_repo, validate_test_fmu

    out, entries = tree
    n_fmus, n_results, problems = validate_repo(str(out))
    assert problems == [] and len(entries) == 10 and n_fmus == 2 * 10  # each FMU for linux and for win64
    for e in entries:  # FMI 3.0 too: validate_repo counts but skips those folders
        assert set(e.folders) == {"linux", "windows"}
        for folder in e.folders.values():
            assert validate_test_fmu(str(folder)) == [], folder
    r = subprocess.run([sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "0 problems found" in r.stdout, r.stdout[-2000:]


def test_layout_and_files_follow_the_rules(tree):
    out, entries = tree
    for e in entries:
        for system, folder in e.folders.items():
            rel = folder.relative_to(out).parts
            assert rel[:3] == ("fmus", e.fmu.fmi, "cs") and rel[4:] == ("mwip-fmi", e.fmu.version, e.fmu.model)
            assert rel[3] == {("linux", "2.0"): "linux64", ("linux", "3.0"): "x86_64-linux",
                              ("windows", "2.0"): "win64", ("windows", "3.0"): "x86_64-windows"}[system, e.fmu.fmi]
            names = sorted(p.name for p in folder.iterdir())
            m = e.fmu.model
            assert names == sorted([f"{m}.fmu", f"{m}_in.csv", f"{m}_ref.csv", f"{m}_ref.opt", "ReadMe.md"])
            assert all(p.stat().st_size < 1e6 for p in folder.iterdir() if p.suffix != ".fmu")  # rules: 1 MB
            head = (folder / f"{m}_ref.csv").read_text().splitlines()[0]
            assert head.startswith('"time",') and len(head.split(",")) <= 11  # at most 10 signals
        assert (e.folders["windows"] / f"{m}_ref.csv").read_bytes() == (e.folder / f"{m}_ref.csv").read_bytes()
    versions = {e.fmu.family: e.fmu.version for e in entries}
    assert versions["standalone"] == versions["loop"] != versions["pythonfmu"]  # MwipPlant twice, apart


def test_the_plant_fed_the_loops_torque_replays_the_loop(tree):
    """The plant's _in.csv is the LQR loop's torque: alone, the (unstable) plant then follows the
    loop's own trajectory; this would break with a one-step shift or another input."""
    from fmpy.cross_check.validate_vendor_repo import read_csv

    out, entries = tree
    loop = compat.closed_loop(DEFAULT_OUT)
    for e in entries:
        if e.fmu.model != "MwipPlant":
            continue
        ref = read_csv(str(e.folder / "MwipPlant_ref.csv"))
        np.testing.assert_allclose(ref["th_b"], loop["plant.th_b"], rtol=0, atol=1e-12, err_msg=str(e.folder))
        inp = read_csv(str(e.folder / "MwipPlant_in.csv"))
        assert inp.dtype.names == ("time", "tau", "tau_ext") and np.array_equal(inp["tau"], loop["plant.tau"])


def test_readme_lists_the_importers_with_versions_from_their_runs(tree):
    import fmpy

    _, entries = tree
    text = next(e for e in entries if e.fmu.model == "MwipPlant").folder.joinpath("ReadMe.md").read_text()
    assert f"| fmpy | {fmpy.__version__} | passed |" in text
    assert "Inputs (`" in text and "the loop's `plant.tau`" in text
    assert f"within {compat.DIFF_TOL:g} of the reference" in text  # the tolerance is stated


def test_a_result_off_the_reference_fails_the_band_or_the_tolerance(tree, tmp_path):
    """The judge is fmpy's epsilon band: the body angle with its sign flipped is 'failed'; and the
    stated tolerance: a body angle off by 1e-6 rad stays in the band (10 % of the samples may
    leave it) but fails DIFF_TOL, one off by a tenth of it passes."""
    from fmpy.cross_check.validate_vendor_repo import read_csv

    _, entries = tree
    e = next(e for e in entries if e.fmu.model == "MwipPlant")
    ref = read_csv(str(e.folder / "MwipPlant_ref.csv"))
    ok, _ = compat.judge(e.folder / "MwipPlant_ref.csv", ref)
    bad = ref.copy()
    bad["th_b"] *= -1
    compat.write_csv(tmp_path / "bad.csv", bad)
    off, why = compat.judge(tmp_path / "bad.csv", ref)
    assert ok and not off and "th_b" in why
    from fmpy.cross_check import validate_result

    for shift, passes in ((1e-6, False), (compat.DIFF_TOL / 10, True)):
        near = ref.copy()
        near["th_b"] += shift
        compat.write_csv(tmp_path / "near.csv", near)
        assert validate_result(result=near, reference=ref, t_start=compat.START, t_stop=compat.STOP) is None
        got, why = compat.judge(tmp_path / "near.csv", ref)
        assert got is passes and "th_b" in why, why


def test_compat_command_refuses_an_unknown_model(tmp_path, capsys):
    from mwip_fmi.cli import main

    ensure_built()
    assert main(["compat", str(tmp_path), "--only", "MwipPlnat"]) == 1
    assert "--only MwipPlnat: no such FMU" in capsys.readouterr().err


QUICK = {("MwipPlant", "standalone", "2.0"), ("MwipLQR", "standalone", "3.0")}
"""The quick tier's FMUs in every importer: the unstable plant fed the loop's torque (a step's shift
of its inputs is 1e-3 off) and a controller whose torque depends on its inputs at once (which row
an importer records shows), FMI 2.0 and 3.0."""


@pytest.fixture(scope="module")
def importer_tree(tmp_path_factory):
    ensure_built()
    avail = compat.find_importers()
    if not avail.found:
        pytest.skip("no importer but fmpy here: " + "; ".join(f"{i.name}: {why}" for i, why in avail.missing))
    out = tmp_path_factory.mktemp("importers")
    fmus = [f for f in compat.shipped(DEFAULT_OUT) if (f.model, f.family, f.fmi) in QUICK]
    return out, compat.write_tree(out, DEFAULT_OUT, fmus), avail


def _check_runs(out, entries, avail) -> int:
    """Every importer found ran every FMU it does not refuse and passed (band and DIFF_TOL), each
    refusal is filed as 'rejected' with its reason, the results validate; the number of runs."""
    from fmpy.cross_check.validate_vendor_repo import validate_repo

    runs = 0
    for e in entries:
        got = {o.importer: o for o in e.outcomes}
        for imp, version in avail.found:
            o = got[importers.label(imp)]
            why = compat.refusal(imp, e.fmu)
            res = (out / "results" / e.fmu.fmi / "cs" / imp.platform(e.fmu.fmi) / imp.name / version / "mwip-fmi"
                   / e.fmu.version / e.fmu.model)
            if why is not None:
                assert o.status == "rejected" and o.detail == why and (res / "rejected").is_file()
                assert why in (res / "ReadMe.md").read_text()
            else:
                assert o.status == "passed", (e.fmu.path, o.importer, o.detail)
                assert (res / "passed").is_file() and (res / f"{e.fmu.model}_out.csv").is_file()
                runs += 1
    n_fmus, n_results, problems = validate_repo(str(out))
    assert problems == [], problems[:5]
    worst: dict[str, float] = {}
    for o in (o for e in entries for o in e.outcomes if o.difference is not None):
        worst[o.importer] = max(worst.get(o.importer, 0.0), o.difference)
    print("largest relative difference per importer:", {k: f"{v:.2g}" for k, v in sorted(worst.items())})
    table = (out / "compatibility.md").read_text()
    for imp, why in avail.missing:  # never a silent skip: what is not here is listed with why
        assert f"- {importers.label(imp)}: {why}" in table
    return runs


def test_each_importer_found_runs_a_plant_and_a_controller_within_the_tolerance(importer_tree):
    out, entries, avail = importer_tree
    assert _check_runs(out, entries, avail) >= len(avail.found)  # each ran one FMU at least
    print("importers:", [(i.name, i.system, v) for i, v in avail.found], "missing:",
          [(i.name, why) for i, why in avail.missing])


def test_each_importers_version_is_the_tools_own(importer_tree):
    """The version in the results folder is what the tool prints: OMSimulator's and Ecos' CLIs
    against their Python APIs' (read by compat), fmusim's --version."""
    _, _, avail = importer_tree
    found = {(i.name, i.system): v for i, v in avail.found}
    cli = {"OMSimulator": importers.cache() / "omsimulator" / "bin" / "OMSimulator",
           "Ecos": importers.cache() / "ecos" / "bin" / "ecos", "fmusim": importers.hosts_dir() / "fmusim"}
    for name, exe in cli.items():
        if (name, "linux") in found:
            said = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60).stdout
            # "OMSimulator v3.0.0-114-gacb56d9-linux", "v0.7.2", "fmusim 0.0.39 (x86_64-linux)"
            word = said.split()[1] if name == "fmusim" else said.split()[-1]
            assert found[name, "linux"] in word, (name, said)
    if ("libcosim", "linux") in found:
        assert re.fullmatch(r"\d+\.\d+\.\d+", found["libcosim", "linux"])


def test_an_importer_not_here_is_listed_with_why(tmp_path, monkeypatch):
    """No cache folders, no libcosimpy, no wine: each importer is 'not available' with its reason,
    in compatibility.md and in every ReadMe, and no results folder is written."""
    ensure_built()
    for var in ("XDG_CACHE_HOME", "FMI_HOSTS_DIR", "FMI_HOSTS_WIN64_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "nothing"))
    real = importers.importlib.util.find_spec
    monkeypatch.setattr(importers.importlib.util, "find_spec", lambda n, *a: None if n == "libcosimpy" else real(n, *a))
    monkeypatch.setattr(importers.shutil, "which", lambda n, *a: None)
    avail = compat.find_importers()
    assert avail.found == [] and {i.name for i, _ in avail.missing} == {"fmusim", "fmuCheck", "OMSimulator", "Ecos",
                                                                          "libcosim"}
    reasons = dict((importers.label(i), why) for i, why in avail.missing)
    assert "libcosimpy is not installed" in reasons["libcosim"] and "wine is not installed" in reasons[
        "fmuCheck (win64, wine)"] and "omspython" in reasons["OMSimulator"]
    out = tmp_path / "tree"
    fmu = next(f for f in compat.shipped(DEFAULT_OUT) if (f.model, f.family, f.fmi) == ("MwipLQR", "standalone", "3.0"))
    compat.write_tree(out, DEFAULT_OUT, [fmu])
    for text in ((out / "compatibility.md").read_text(), *(p.read_text() for p in out.rglob("ReadMe.md"))):
        for label, why in reasons.items():
            assert f"- {label}: {why}" in text
    assert not (out / "results").exists()


@pytest.mark.slow
def test_every_fmu_of_the_build_in_every_importer_found(tmp_path):
    """The whole tree: all 28 FMUs (and their win64 folders) in every importer found here; no run
    fails, fmpy's validate_vendor_repo finds 0 problems (also as the command)."""
    ensure_built()
    avail = compat.find_importers()
    entries = compat.write_tree(tmp_path, DEFAULT_OUT)
    assert len(entries) == 28
    runs = _check_runs(tmp_path, entries, avail)
    r = subprocess.run([sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "0 problems found" in r.stdout, r.stdout[-2000:]
    print(f"{runs} runs passed;", (tmp_path / "compatibility.md").read_text())


def test_every_fmu_carries_the_fmi_ls_ref_manifest_and_stays_valid():
    """All 28 FMUs: the manifest parses, names the layered standard as the Reference-FMUs do, and
    each Related source is a file of the FMU; fmpy still validates the model description."""
    import zipfile
    from posixpath import normpath

    from fmpy import read_model_description
    from lxml import etree

    from mwip_fmi.fmu import ls_ref

    ensure_built()
    ns = "{http://fmi-standard.org/fmi-ls-manifest}"
    for f in compat.shipped(DEFAULT_OUT):
        with zipfile.ZipFile(f.path) as z:
            root = etree.fromstring(z.read(ls_ref.MANIFEST))
            names = set(z.namelist())
        assert root.tag == "fmiReferences" and root.get(ns + "fmi-ls-name") == "org.fmi-standard.fmi-ls-ref"
        sources = [normpath("extra/org.fmi-standard.fmi-ls-ref/" + r.get("source")) for r in root.iter("Related")]
        assert len(sources) == 1 and set(sources) <= names, (f.path, sources)
        assert sources[0] == ("sources/model.c" if f.family != "pythonfmu" else sources[0])
        read_model_description(str(f.path), validate=True)
