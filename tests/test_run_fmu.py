"""`mwip-fmi run MODEL.fmu` (issue 34): one FMU alone, ours of every family and FMI version and a
foreign one, with --set, --input (fmpy's format and interpolation), the DefaultExperiment, the
outputs, exit codes and plots of a system run; bad input named."""
from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.util import read_csv

from helpers import ensure_built
from mwip_fmi.cli import main
from mwip_fmi.cosim import exits

FAMILIES = {"pythonfmu 2.0": "fmus", "pythonfmu 3.0": "fmus/fmi3", "standalone 2.0": "fmus/standalone",
            "standalone 3.0": "fmus/standalone/fmi3"}
"""Where each FMU family and FMI version is built (under build/)."""


def fmu(family: str, model: str) -> str:
    ensure_built()
    from mwip_fmi.fmu.build import DEFAULT_OUT

    return str(Path(DEFAULT_OUT) / FAMILIES[family] / f"{model}.fmu")


@pytest.fixture(scope="module")
def plant_runs(tmp_path_factory):
    """The plant alone, 0.3 s from th_b0 = 0.1 rad, in every family: exit code, CSV, JSON."""
    out = {}
    for family in FAMILIES:
        d = tmp_path_factory.mktemp(family.replace(" ", "_"))
        code = main(["run", fmu(family, "MwipPlant"), "--stop", "0.3", "--set", "th_b0=0.1", "--out", str(d),
                     "--no-progress"])
        out[family] = (code, read_csv(str(d / "MwipPlant.csv")), json.loads((d / "MwipPlant.json").read_text()))
    return out


@pytest.mark.parametrize("family", FAMILIES)
def test_our_plant_runs_alone_in_every_family(plant_runs, family):
    code, csv, summary = plant_runs[family]
    assert code == exits.OK and summary["status"] == "completed" and len(csv) == 301
    assert csv["MwipPlant.th_b"][0] == 0.1 and "MwipPlant.tau" in csv.dtype.names
    assert csv["MwipPlant.th_b"][-1] > 0.1  # it tips over with no torque
    assert summary["settings"]["step"] == 0.001 and summary["settings"]["sets"] == {"th_b0": "0.1"}
    ref = plant_runs["standalone 2.0"][1]
    assert np.array_equal(csv["MwipPlant.th_b"], ref["MwipPlant.th_b"])  # one model, bit for bit


def test_a_plant_alone_falls_and_exits_3(tmp_path, capsys):
    code = main(["run", fmu("standalone 3.0", "MwipPlant"), "--stop", "2", "--out", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert code == exits.STOPPED and "fallen at t = 0.887 s" in out, out
    assert len(read_csv(str(tmp_path / "MwipPlant.csv"))) == 888


def _input_csv(path: Path) -> Path:
    """th_b and dth_w over time, with an event at t = 0.1 s (the time given twice)."""
    path.write_text("time,th_b,dth_w\n0,0,0\n0.05,0.02,1\n0.1,0.02,1\n0.1,-0.03,2\n0.2,0,2\n")
    return path


@pytest.mark.parametrize("family", ["pythonfmu 2.0", "standalone 3.0"])
def test_input_csv_is_applied_as_fmpy_applies_it(tmp_path, family):
    """A controller alone fed from a CSV: its torque is fmpy's simulate_fmu's of the same input and steps,
    one point earlier: our master reads the outputs after setting the inputs of a point (its exchange),
    fmpy records them before, so a direct-feedthrough output shows its input's time here."""
    path, csv = fmu(family, "MwipLQR"), _input_csv(tmp_path / "in.csv")
    assert main(["run", path, "--stop", "0.2", "--input", str(csv), "--out", str(tmp_path), "--no-progress"]) == 0
    ours = read_csv(str(tmp_path / "MwipLQR.csv"))
    theirs = simulate_fmu(path, stop_time=0.2, output_interval=0.001, input=read_csv(str(csv)), output=["tau"],
                          fmi_type="CoSimulation")
    assert np.array_equal(ours["time"], theirs["time"])
    tau, tau_fmpy = ours["MwipLQR.tau"], theirs["tau"]
    assert np.max(np.abs(tau[:-1] - tau_fmpy[1:])) <= 1e-12 * np.max(np.abs(tau_fmpy))
    assert np.max(np.abs(tau[1:-1] - tau_fmpy[1:-1])) > 0.1  # not the same points: the shift is real
    t, th_b = ours["time"], ours["MwipLQR.th_b"]  # the inputs as applied, recorded
    assert th_b[np.searchsorted(t, 0.025)] == pytest.approx(0.01) and th_b[np.searchsorted(t, 0.1)] == -0.03


@pytest.fixture(scope="module")
def reference_fmus():
    import third_party

    try:
        return {f"{v}/{f.stem}": f for v, fs in third_party.reference_fmus().items() for f in fs}
    except FileNotFoundError as e:
        pytest.skip(f"the Reference-FMUs cannot be built: {e}")


def test_a_foreign_fmu_takes_its_default_experiment_and_plots_its_outputs(tmp_path, reference_fmus, capsys):
    ball = str(reference_fmus["3.0/BouncingBall"])
    assert main(["run", ball, "--out", str(tmp_path), "--plot", "--no-progress", "--set", "g=-1"]) == exits.OK
    assert "completed at t = 3 s (301 points)" in capsys.readouterr().out  # stop 3 s, step 10 ms
    csv = read_csv(str(tmp_path / "BouncingBall.csv"))
    assert csv["BouncingBall.h"][100] == pytest.approx(0.5, abs=1e-3)  # h = 1 - t^2 / 2 in g = -1 (its Euler steps)
    assert (tmp_path / "BouncingBall.png").stat().st_size > 10_000
    assert main(["run", ball, "--out", str(tmp_path), "--set", "h=2"]) == exits.BAD_INPUT
    assert "--set h: 'h' is an output variable, not a parameter or input" in capsys.readouterr().err
    from mwip_fmi.cosim.single import run_fmu
    from mwip_fmi.report.figures import figure_signals

    res = run_fmu(reference_fmus["2.0/Resource"], progress=False)  # no stepSize: fmpy's rule, 1 ms for 1 s
    assert len(res.data) == 1001 and res.settings["step"] == 0.001
    assert len(figure_signals(res).axes) == 1  # its one output, y


def _edited(tmp_path: Path, name: str, edit) -> Path:
    """The standalone LQR FMU with its modelDescription.xml changed by ``edit`` (bytes -> bytes)."""
    bad = tmp_path / name
    with zipfile.ZipFile(fmu("standalone 2.0", "MwipLQR")) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, edit(data) if item.filename == "modelDescription.xml" else data)
    return bad


def _model_exchange_only(tmp_path: Path) -> Path:
    return _edited(tmp_path, "MeOnly.fmu", lambda md: md.replace(b"<CoSimulation", b"<ModelExchange").replace(
        b"</CoSimulation>", b"</ModelExchange>"))


def _no_stop_time(tmp_path: Path) -> Path:
    return _edited(tmp_path, "NoStop.fmu", lambda md: re.sub(rb'stopTime="[^"]*"', b"", md))


BAD = {
    "missing file": (lambda d: ["run", str(d / "nope.fmu")], "nope.fmu: no such FMU"),
    "not an FMU": (lambda d: ["run", str(_text(d / "x.fmu"))], "x.fmu: not a readable zip archive"),
    "unknown --set name": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--set", "th_bb=1"],
                           "--set th_bb: component 'MwipLQR' (MwipLQR.fmu) has no variable 'th_bb' (did you mean 'th_b'"),
    "unknown input column": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--input",
                                        str(_text(d / "in.csv", "time,th_bb\n0,1\n"))],
                             "column 'th_bb' is no input of the FMU (did you mean 'th_b'"),
    "input CSV without time": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--input",
                                          str(_text(d / "in.csv", "th_b\n0\n"))], "expected a header 'time,<input>,...'"),
    "missing input CSV": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--input", str(d / "no.csv")],
                          "no.csv: no such file"),
    "Model Exchange only": (lambda d: ["run", str(_model_exchange_only(d))],
                            "MeOnly.fmu has no co-simulation interface (Model Exchange only)"),
    "no stop time": (lambda d: ["run", str(_no_stop_time(d))], "NoStop.fmu: its DefaultExperiment has no stopTime; "
                                                                 "give one with --stop"),
    "--swap on an FMU": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--swap", "controller=x.fmu"],
                         "--swap applies to an SSP system"),
    "--input on a system": (lambda d: ["run", _ssp(), "--input", "in.csv"], "--input applies to one FMU run alone"),
}


def _text(path: Path, text: str = "no zip\n") -> Path:
    path.write_text(text)
    return path


def _ssp() -> str:
    ensure_built()
    from mwip_fmi.fmu.build import ssp_path

    return str(ssp_path("plant_lqr"))


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_named_and_exits_1(tmp_path, capsys, case):
    argv, words = BAD[case]
    assert main([*argv(tmp_path), "--out", str(tmp_path / "out"), "--no-progress"]) == exits.BAD_INPUT
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_foreign_refusal_names_the_feature(reference_fmus, tmp_path, capsys):
    for key, words in (("3.0/Clocks", "(Scheduled Execution only)"), ("3.0/StateSpace", "has array variables"),
                       ("2.0/Feedthrough", "String_input (String)")):
        assert main(["run", str(reference_fmus[key]), "--out", str(tmp_path)]) == exits.BAD_INPUT
        assert words in capsys.readouterr().err


def test_an_input_changed_by_set_at_is_recorded(tmp_path):
    """A system's unconnected input changed during the run: its column shows the new value from then on."""
    from mwip_fmi.cosim import run

    res = run(_ssp(), stop=0.1, set_at=["0.05:controller.dth_w_ref=3"], progress=False)
    col, t = res["controller.dth_w_ref"], res["time"]
    assert np.all(col[t < 0.05 - 1e-12] == 7) and np.all(col[t >= 0.05 - 1e-12] == 3)
