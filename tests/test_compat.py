"""The compatibility tree (issue 34.4): our FMUs with _ref.csv, _in.csv, _ref.opt and a ReadMe in
the FMI Cross-Check layout, checked by fmpy's own validation (validate_vendor_repo, which looks at
FMI 1.0/2.0 only, so FMI 3.0 folders go through its validate_test_fmu directly).  Written once per
module for one plant, one controller and one loop FMU of every family and FMI version (10 FMUs);
the C hosts' runs are the slow test below."""
from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import ensure_built

from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.report import compat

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


def test_fmpy_validates_the_tree(tree):
    from fmpy.cross_check.validate_vendor_repo import validate_repo, validate_test_fmu

    out, entries = tree
    n_fmus, n_results, problems = validate_repo(str(out))
    assert problems == [] and n_fmus == len(entries) == 10
    for e in entries:  # FMI 3.0 too: validate_repo counts but skips those folders
        assert validate_test_fmu(str(e.folder)) == [], e.folder
    r = subprocess.run([sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "0 problems found" in r.stdout, r.stdout[-2000:]


def test_layout_and_files_follow_the_rules(tree):
    out, entries = tree
    for e in entries:
        rel = e.folder.relative_to(out).parts
        assert rel[:3] == ("fmus", e.fmu.fmi, "cs") and rel[4:] == ("mwip-fmi", e.fmu.version, e.fmu.model)
        assert rel[3] == ("linux64" if e.fmu.fmi == "2.0" else "x86_64-linux")
        names = sorted(p.name for p in e.folder.iterdir())
        m = e.fmu.model
        assert names == sorted([f"{m}.fmu", f"{m}_in.csv", f"{m}_ref.csv", f"{m}_ref.opt", "ReadMe.md"])
        assert all(p.stat().st_size < 1e6 for p in e.folder.iterdir() if p.suffix != ".fmu")  # rules: 1 MB
        head = (e.folder / f"{m}_ref.csv").read_text().splitlines()[0]
        assert head.startswith('"time",') and len(head.split(",")) <= 11  # at most 10 signals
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


def test_a_result_off_the_reference_fails_the_band(tree, tmp_path):
    """The judge is fmpy's epsilon band: the body angle with its sign flipped is 'failed'."""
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


def test_compat_command_refuses_an_unknown_model(tmp_path, capsys):
    from mwip_fmi.cli import main

    ensure_built()
    assert main(["compat", str(tmp_path), "--only", "MwipPlnat"]) == 1
    assert "--only MwipPlnat: no such FMU" in capsys.readouterr().err


def test_fmusim_and_fmucheck_pass_every_fmu_of_the_subset(tmp_path):
    """The C hosts of ../shared/tools/fmi-hosts on the subset: every run passes fmpy's band, the
    results folders validate, and each version is the one the host prints."""
    from fmpy.cross_check.validate_vendor_repo import validate_repo

    ensure_built()
    found = compat.hosts()
    if set(found) != {"fmusim", "fmuCheck"}:
        pytest.skip("fmusim and fmuCheck are not built (.ci/run builds them with ../shared/tools/fmi-hosts/build.sh "
                    "into ~/.cache/fmi-hosts)")
    entries = compat.write_tree(tmp_path, DEFAULT_OUT, subset())
    for e in entries:
        got = {o.importer: o for o in e.outcomes}
        assert set(got) == ({"fmpy", "fmusim", "fmuCheck"} if e.fmu.fmi == "2.0" else {"fmpy", "fmusim"})
        assert all(o.passed for o in e.outcomes), [(o.importer, o.detail) for o in e.outcomes]
        assert got["fmusim"].version == subprocess.run([str(found["fmusim"]), "--version"], capture_output=True,
                                                      text=True).stdout.split()[1]
    n_fmus, n_results, problems = validate_repo(str(tmp_path))
    assert problems == [] and n_results == 10 + 5  # fmusim: every FMU of the subset, fmuCheck: the FMI 2.0 ones
    assert "| fmusim 0.0" in (tmp_path / "compatibility.md").read_text()
    shutil.rmtree(tmp_path / "fmus")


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
