"""`mwip-fmi run MODEL.fmu` (issue 34): one FMU alone, ours of every family and FMI version and a
foreign one, with --set, --input (fmpy's format and interpolation), the DefaultExperiment, the
outputs, exit codes and plots of a system run; a Model Exchange FMU integrated by fmpy's CVODE;
variables the master does not exchange left at their start values; bad input named."""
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
    "Model Exchange FMU in a system": (lambda d: ["run", _ssp(), "--swap",
                                                  f"plant={fmu('standalone 2.0', 'MwipPlantME')}"],
                                       "MwipPlantME.fmu has no co-simulation interface (Model Exchange only): the "
                                       "master steps co-simulation FMUs and has no ODE solver of its own (run it "
                                       "alone: `mwip-fmi run MwipPlantME.fmu` integrates it with fmpy's CVODE)"),
    "--tolerance on a co-simulation FMU": (lambda d: ["run", fmu("standalone 2.0", "MwipLQR"), "--tolerance", "1e-6"],
                                           "--tolerance applies to a Model Exchange FMU (CVODE's relative tolerance)"),
    "--tolerance out of range": (lambda d: ["run", fmu("standalone 2.0", "MwipPlantME"), "--tolerance", "0"],
                                 "relative tolerance 0.0 (--tolerance) must be a number in (0, 1)"),
    "unknown --set name, Model Exchange": (lambda d: ["run", fmu("standalone 3.0", "MwipPlantME"), "--set", "th_b00=1"],
                                           "--set th_b00: component 'MwipPlantME' (MwipPlantME.fmu) has no variable "
                                           "'th_b00' (did you mean 'th_b0'"),
    "--set an output, Model Exchange": (lambda d: ["run", fmu("standalone 2.0", "MwipPlantME"), "--set", "th_b=1"],
                                        "--set th_b: 'th_b' is an output variable, not a parameter or input"),
    "invalid parameter, Model Exchange": (lambda d: ["run", fmu("standalone 2.0", "MwipPlantME"), "--set", "m_b=-1"],
                                          "fmi2ExitInitializationMode failed with status 3 (error).; FMU says: "
                                          "MwipPlantME: initialization failed: invalid parameter: parameter m_b = -1 "
                                          "kg is out of range"),
    "--tolerance on a system": (lambda d: ["run", _ssp(), "--tolerance", "1e-6"],
                                "--tolerance applies to one FMU run alone"),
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
    for key, words in (("3.0/Clocks", "(Scheduled Execution only)"),
                       ("3.0/StateSpace", "has no output the master can record (y: Float64 array)")):
        assert main(["run", str(reference_fmus[key]), "--out", str(tmp_path)]) == exits.BAD_INPUT
        assert words in capsys.readouterr().err


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_variables_the_master_does_not_exchange_stay_at_their_start_values(reference_fmus, tmp_path, capsys, fmi):
    """Feedthrough (String inputs and outputs; in FMI 3.0 also Float32, Int8 ... UInt64, Binary): it runs, those
    are named and left out of the results; setting one, or giving it in the input CSV, is refused."""
    ft = str(reference_fmus[f"{fmi}/Feedthrough"])
    assert main(["run", ft, "--stop", "0.1", "--set", "Float64_continuous_input=2.5", "--out", str(tmp_path),
                 "--no-progress"]) == exits.OK
    out = capsys.readouterr().out
    assert "note: variables of 'Feedthrough' the master does not exchange stay at their start values and are not " \
           "recorded:" in out and ("String_input (String)" if fmi == "2.0" else "and 18 more") in out
    csv = read_csv(str(tmp_path / "Feedthrough.csv"))
    assert np.all(csv["Feedthrough.Float64_continuous_output"] == 2.5)  # input passed on, no String column read
    assert not any("String" in n for n in csv.dtype.names)
    meta = json.loads((tmp_path / "Feedthrough.json").read_text())
    assert "String_output (String)" in meta["settings"]["not_exchanged"]["Feedthrough"]
    assert main(["run", ft, "--set", "String_input=x", "--out", str(tmp_path)]) == exits.BAD_INPUT
    assert "--set String_input: String_input is a String variable, which the master does not exchange" in \
        capsys.readouterr().err
    bad = _text(tmp_path / "in.csv", "time,String_input\n0,1\n")
    assert main(["run", ft, "--input", str(bad), "--out", str(tmp_path)]) == exits.BAD_INPUT
    assert "column 'String_input': String_input is a String variable" in capsys.readouterr().err


# --- a Model Exchange FMU alone: fmpy's CVODE -----------------------------------------------------------------
@pytest.fixture(scope="module")
def me_falls(tmp_path_factory):
    """The Model Exchange plant alone for 2 s (no torque: it falls), FMI 2.0 and 3.0, through the command."""
    import contextlib
    import io

    out = {}
    for fmi in ("2.0", "3.0"):
        d = tmp_path_factory.mktemp(f"me{fmi[0]}")
        text = io.StringIO()
        with contextlib.redirect_stdout(text):
            code = main(["run", fmu(f"standalone {fmi}", "MwipPlantME"), "--stop", "2", "--tolerance", "1e-10",
                         "--out", str(d), "--no-progress", "--plot"])
        out[fmi] = (code, text.getvalue(), read_csv(str(d / "MwipPlantME.csv")),
                    json.loads((d / "MwipPlantME.json").read_text()), d)
    return out


def test_the_model_exchange_plant_falls_as_the_co_simulation_plant_and_exits_3(me_falls):
    """Its fall is a state event: fmpy's CVODE stops there (the FMU asks to terminate), the run ends as a fall
    of the co-simulation plant does (exit 3, its message), with a last row at the event and fallen = 1; at
    rtol 1e-10 the event lies inside the step in which the co-simulation plant (RK4, h = 1 ms) reports it
    (0.886 s, 0.887 s], and the states on the communication points before it agree to 1e-6 rad (measured
    5.5e-7: RK4's error on the falling body)."""
    from mwip_fmi.cosim.single import run_fmu

    cs = run_fmu(fmu("standalone 2.0", "MwipPlant"), stop=2.0, progress=False)
    assert cs.status == "fallen" and cs.stop_time == pytest.approx(0.887)
    for fmi, (code, text, csv, meta, d) in me_falls.items():
        assert code == exits.STOPPED and meta["status"] == "fallen", text
        assert "the body fell (|th_b| >= 90 deg)" in meta["message"] and "the run stopped there" in meta["message"]
        s = meta["settings"]
        assert s["interface"] == "Model Exchange" and s["solver"].startswith("CVODE (fmpy ")
        assert s["tolerance"] == 1e-10 and s["tolerance_from"] == "--tolerance"
        assert "Model Exchange: integrated by CVODE (fmpy" in text and "relative tolerance 1e-10" in text
        t = csv["time"]
        fallen = csv["MwipPlantME.fallen"]
        assert 0.886 < t[-1] <= 0.887 and fallen[-1] == 1 and np.all(fallen[:-1] == 0)
        assert np.array_equal(t[:-1], np.arange(len(t) - 1) * 0.001)  # a row every communication point
        assert abs(csv["MwipPlantME.th_b"][-1]) == pytest.approx(np.pi / 2, abs=1e-9)  # the event: |th_b| = 90 deg
        n = len(t) - 1
        assert np.max(np.abs(csv["MwipPlantME.th_b"][:n] - cs["MwipPlant.th_b"][:n])) < 1e-6
        assert (d / "MwipPlantME.png").stat().st_size > 10_000
    assert np.array_equal(me_falls["2.0"][2]["MwipPlantME.th_b"], me_falls["3.0"][2]["MwipPlantME.th_b"])
    from mwip_fmi.cosim.info import describe_fmu

    assert ("(FMI 3.0, Model Exchange only, model identifier MwipPlantME: `run` integrates it with fmpy's CVODE)"
            in describe_fmu(fmu("standalone 3.0", "MwipPlantME")))


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_a_model_exchange_run_is_fmpys_simulate_fmu_with_input_and_start_values(tmp_path, fmi):
    """--input (an event at 0.1 s), --set and --tolerance go to fmpy's simulate_fmu as given: its numbers on
    every communication point, bit for bit (fmpy's own call, recording no event rows)."""
    path = fmu(f"standalone {fmi}", "MwipPlantME")
    csv = _text(tmp_path / "in.csv", "time,tau\n0,0\n0.1,5\n0.1,-20\n0.3,-20\n")
    assert main(["run", path, "--stop", "0.3", "--input", str(csv), "--set", "th_b0=0.05", "--tolerance", "1e-8",
                 "--record-every", "2", "--out", str(tmp_path), "--no-progress"]) == exits.OK
    ours = read_csv(str(tmp_path / "MwipPlantME.csv"))
    theirs = simulate_fmu(path, stop_time=0.3, output_interval=0.001, input=read_csv(str(csv)),
                          start_values={"th_b0": 0.05}, relative_tolerance=1e-8, record_events=False,
                          output=["th_b", "dth_w", "tau", "fallen"])
    assert len(ours) == 151 and np.array_equal(ours["time"], theirs["time"][::2])
    for name in ("th_b", "dth_w", "tau"):
        assert np.array_equal(ours[f"MwipPlantME.{name}"], theirs[name][::2]), name
    tau = ours["MwipPlantME.tau"]
    assert tau[50] == -20 and tau[49] == pytest.approx(4.9)  # t = 0.1 s: the value after the event
    meta = json.loads((tmp_path / "MwipPlantME.json").read_text())
    assert meta["settings"]["sets"] == {"th_b0": "0.05"} and meta["settings"]["input"] == str(csv)


def test_an_input_changed_by_set_at_is_recorded(tmp_path):
    """A system's unconnected input changed during the run: its column shows the new value from then on."""
    from mwip_fmi.cosim import run

    res = run(_ssp(), stop=0.1, set_at=["0.05:controller.dth_w_ref=3"], progress=False)
    col, t = res["controller.dth_w_ref"], res["time"]
    assert np.all(col[t < 0.05 - 1e-12] == 7) and np.all(col[t >= 0.05 - 1e-12] == 3)
