"""What the commands say when a newcomer gets something wrong, and what doctor prints: a typo in
a command's option names the command and its close match, `run` on one FMU says what to do
instead, a run that replaces an earlier run's files says so, Integer ranges print as integers,
doctor's columns line up and it names each FMU once."""
from __future__ import annotations

import re

import pytest
from helpers import ensure_built

from mwip_fmi.cli import main
from mwip_fmi.cosim import exits


@pytest.mark.parametrize("argv, command, hint", [
    (["run", "build/ssp/plant_lqr.ssp", "--stpo", "5"], "run", "--stop"),
    (["sweep", "--controler", "smc2"], "sweep", "--controller"),
    (["map", "--controlers", "smc1"], "map", "--controllers"),
    (["doctor", "--sehll"], "doctor", "--shell"),
])
def test_a_mistyped_option_names_its_command_and_the_close_match(argv, command, hint, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == exits.USAGE
    err = capsys.readouterr().err
    assert f"usage: mwip-fmi {command} " in err, err  # the command's usage, not the top level's
    typo = next(a for a in argv if a.startswith("--"))
    assert re.search(rf"mwip-fmi {command}: error: unrecognized arguments: {typo}.*did you mean .*'{hint}'",
                     err), err


def test_an_unknown_option_with_no_close_match_is_still_named(capsys):
    with pytest.raises(SystemExit):
        main(["run", "x.ssp", "--zzzzzz"])
    err = capsys.readouterr().err
    assert "mwip-fmi run: error: unrecognized arguments: --zzzzzz" in err and "did you mean" not in err


def test_a_run_that_replaces_an_earlier_runs_files_says_so(tmp_path, capsys):
    ensure_built()
    from mwip_fmi.fmu.build import ssp_path

    argv = ["run", str(ssp_path("plant_lqr")), "--stop", "0.05", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == exits.OK
    assert "note: these replace" not in capsys.readouterr().out
    assert main(argv) == exits.OK
    assert "these replace the files of an earlier run of plant_lqr" in capsys.readouterr().out


def test_integer_ranges_print_as_integers():
    from mwip_fmi.core.params import SPECS, ParameterError

    assert SPECS["seed"].range_text() == f"[0, {2**31 - 1}]"
    with pytest.raises(ParameterError, match=rf"seed = 3000000000 is out of range; allowed \[0, {2**31 - 1}\]"):
        SPECS["seed"].check(3e9)
    assert SPECS["m_b"].range_text() == "(0, inf)"


def test_doctor_aligns_its_columns_and_names_each_fmu_once(monkeypatch):
    """The standalone FMUs' longer names pushed their binaries out of the column; the FMI 2.0 and
    3.0 FMUs of one name were both 'MwipPlant.fmu' in the problems; and a paragraph on pythonfmu's
    win64 binaries was printed for FMUs that carry none."""
    ensure_built()
    from mwip_fmi import doctor

    monkeypatch.setenv("MWIP_FMI_PYTHON", "/nonexistent/python3")  # a problem that names every native FMU
    report = doctor.diagnose()
    text = doctor.format_report(report)
    rows = text.split("and their binaries:\n", 1)[1].split("\n\n", 1)[0].splitlines()
    assert len(rows) == len(report.fmus) and any("standalone/" in r for r in rows)
    columns = {re.search(r"\S+\s{2,}(?=linux64|win64|x86_64)", r).end() for r in rows}
    assert len(columns) == 1, rows
    missing = text.split("Missing:\n", 1)[1]
    native = [line for line in missing.splitlines() if "native runtime of" in line]
    assert len(native) == 1
    names = native[0].split("native runtime of ", 1)[1].split(" finds", 1)[0].split(", ")
    assert len(names) == len(set(names)) == sum(f.native for f in report.fmus), names
    assert len(report.problems) == len(set(report.problems))
    if not any(not f.native and not f.standalone and "win64" in f.binaries for f in report.fmus):
        assert "pythonfmu's win64" not in text
