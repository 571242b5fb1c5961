"""A controller FMU exported elsewhere, swapped in with --map (issue 34.3): other names, degrees
and rpm, built here by vanilla pythonfmu (FMI 2.0, no units declared: the mapping gives them) and
pythonfmu3 (FMI 3.0, its UnitDefinitions declare deg, rpm, deg/s); the law is the LQR's with
MwipLQR's design.  The swapped run must give MwipLQR's trajectory; the archive --write-ssp writes
must give the same bits in the master and the same numbers in OMSimulator.

Why the tolerance: both controllers compute tau = tau_eq - (K1 (th - x1) + ...) from the same
doubles, except that each angle makes a round trip rad -> deg -> rad (two roundings, <= 2.2e-16
relative).  With |K| <= 510 and |tau| <= 160 N.m that moves tau by ~1e-13 N.m (measured 1.1e-13 over
5 s), and the LQR loop is stable, so it does not grow.  1e-10 of each signal's range is three
orders of magnitude above that and still far below any difference a wrong conversion makes (a
factor 57.3, or a one-step delay: 1e-3 of the range)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import ensure_built, ssp_path

from mwip_fmi.cli import main
from mwip_fmi.cosim import exits, run
from mwip_fmi.cosim.errors import CosimError, SSPError
from mwip_fmi.cosim.ssp import read_system

HERE = Path(__file__).parent / "foreign"
STOP = 5.0
MAP2 = ["th_b=theta_deg[deg]", "dth_w=omega_w[deg/s]", "dth_b=omega_b[deg/s]", "tau=u[N.m]"]
"""The FMI 2.0 controller declares no units: the mapping says what they are."""
MAP3 = {"controller": {"th_b": "theta_deg", "dth_w": "omega_w", "dth_b": "omega_b", "tau": "u"}}
"""The FMI 3.0 one declares them: names only (as a TOML or JSON --map-file)."""
SIGNALS = ("plant.th_w", "plant.th_b", "plant.dth_w", "plant.dth_b", "plant.tau")
TRAJECTORY_REL_TOL = 1e-10
"""Swapped run vs MwipLQR's, and OMSimulator vs the master: of each signal's range (see the docstring)."""


def build_foreign(fmi: str, out: Path) -> Path:
    """tests/foreign/lqr_deg{2,3}.py with MwipLQR's design numbers, built by the PyPI exporter."""
    from mwip_fmi.core.controllers.lqr import design_parameters

    cls, module = ("ForeignLQR", "pythonfmu") if fmi == "2.0" else ("ForeignLQR3", "pythonfmu3")
    src = out / "src" / fmi / f"{cls}.py"
    src.parent.mkdir(parents=True, exist_ok=True)
    src.write_text((HERE / f"lqr_deg{fmi[0]}.py").read_text().replace("@GAINS@", repr(design_parameters())))
    r = subprocess.run([sys.executable, "-m", module, "build", "-f", str(src), "-d", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return out / f"{cls}.fmu"


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    ensure_built()
    out = tmp_path_factory.mktemp("foreign")
    return {fmi: build_foreign(fmi, out) for fmi in ("2.0", "3.0")}


@pytest.fixture(scope="module")
def ours():
    ensure_built()
    return run(ssp_path("plant_lqr"), stop=STOP, progress=False)


@pytest.fixture(scope="module")
def map_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("maps")
    (d / "map.json").write_text(json.dumps(MAP3))
    (d / "map.toml").write_text("[controller]\n" + "".join(f'{k} = "{v}"\n' for k, v in MAP3["controller"].items()))
    return d


def swapped(fmu: Path, **kw):
    return run(ssp_path("plant_lqr"), stop=STOP, progress=False, swap=[f"controller={fmu}"], **kw)


def assert_same_trajectory(theirs, ours, rel: float = TRAJECTORY_REL_TOL) -> None:
    assert theirs.status == ours.status == "completed"
    np.testing.assert_array_equal(theirs["time"], ours["time"])
    for name in SIGNALS:
        scale = np.abs(ours[name]).max()
        np.testing.assert_allclose(theirs[name], ours[name], rtol=0, atol=rel * scale, err_msg=name)
    np.testing.assert_allclose(theirs["controller.u"], ours["controller.tau"], rtol=0,
                               atol=rel * np.abs(ours["controller.tau"]).max())


def test_fmi2_controller_in_degrees_with_units_in_the_mapping_gives_our_lqr_trajectory(foreign, ours):
    res = swapped(foreign["2.0"], map=MAP2)
    assert_same_trajectory(res, ours)
    deg = 180 / math.pi  # what the master feeds theirs: our radians times the deg factor, each step
    assert np.array_equal(res["controller.theta_deg"], res["plant.th_b_meas"] * (1 / (math.pi / 180)))
    np.testing.assert_allclose(res["controller.omega_w"], res["plant.dth_w_meas"] * deg, rtol=1e-15)
    conv = {c["connection"]: c for c in res.settings["conversions"]}
    assert conv["plant.th_b_meas -> controller.theta_deg"]["unit_from_mapping"] is True
    assert res.settings["dropped_connections"] == ["plant.th_w_meas -> controller.th_w"]  # theirs has no th_w


@pytest.mark.parametrize("suffix", ["toml", "json"])
def test_fmi3_controller_declaring_deg_and_rpm_mapped_by_a_file_gives_our_lqr_trajectory(foreign, ours, map_files,
                                                                                          suffix):
    res = swapped(foreign["3.0"], map_file=[map_files / f"map.{suffix}"])
    assert_same_trajectory(res, ours)
    rpm = {c["connection"]: c["factor"] for c in res.settings["conversions"]}["plant.dth_w_meas -> controller.omega_w"]
    assert rpm == 1 / (2 * math.pi / 60)  # from the FMU's <Unit name="rpm"><BaseUnit factor=...>


def test_without_the_mapping_the_foreign_fmu_is_refused_naming_the_connector(foreign):
    with pytest.raises(CosimError, match=r"connector 'th_w' does not exist in ForeignLQR3\.fmu; if it has another "
                                         r"name there, map it: --map controller\.th_w=THEIR_NAME"):
        swapped(foreign["3.0"])


@pytest.mark.parametrize("maps, message", [
    (["tua=u"], r"--map controller\.tua=u: component 'controller' of plant_lqr\.ssp has no connector 'tua' "
                r"\(did you mean 'tau'\?\); its connectors: th_w, th_b, dth_w, dth_b, tau, e"),
    (["th_b=theta_dg"], r"ForeignLQR3\.fmu has no variable 'theta_dg' \(did you mean 'theta_deg'\?\); its inputs "
                        r"and outputs: theta_deg, omega_w, omega_b, u"),
    (["th_b=u"], r"our th_b is an input of 'controller' but u is an output of ForeignLQR3\.fmu"),
    (["th_b=omega_w", "dth_w=theta_deg", "dth_b=omega_b", "tau=u"],
     r"plant\.th_b_meas -> controller\.th_b \(their omega_w\) joins 'rad' and 'rpm', units of different dimensions"),
    (["th_b=theta_deg", "dth_w=omega_w", "dth_b=omega_b"],
     r"plant\.tau is fed by controller\.tau, which has no counterpart in ForeignLQR3\.fmu: map it with "
     r"--map tau=NAME, NAME one of its outputs \(u\)"),
    (["dth_w=omega_w", "dth_b=omega_b", "tau=u"],
     r"input theta_deg of ForeignLQR3\.fmu is fed by no connection of plant_lqr\.ssp .*--set controller\.theta_deg"),
    (["th_b=theta_deg[rad]"], r"--map th_b=theta_deg\[rad\] gives unit 'rad', but the FMU declares theta_deg in "
                              r"'deg'"),
    (["th_b=theta_deg", "th_b=omega_w"], r"controller\.th_b is mapped twice \(theta_deg and omega_w\)"),
    (["th_b"], r"--map 'th_b': expected \[COMPONENT\.\]OURS=THEIRS"),
    (["plant.th_b=theta_deg"], r"component 'plant' is not swapped; .*add --swap plant=THEIR\.fmu"),
    (["th_w=theta_deg", "th_b=theta_deg", "dth_w=omega_w", "dth_b=omega_b", "tau=u"],
     r"input theta_deg of ForeignLQR3\.fmu would be fed twice, by plant\.th_w_meas and plant\.th_b_meas"),
])
def test_a_bad_mapping_is_refused_naming_both_sides(foreign, maps, message):
    with pytest.raises(CosimError, match=message):
        swapped(foreign["3.0"], map=maps)


def test_fmi2_controller_without_units_is_refused_until_the_mapping_gives_them(foreign):
    with pytest.raises(CosimError, match=r"plant\.th_b_meas -> controller\.th_b \(their theta_deg\) joins unit 'rad' "
                                         r"and no unit \(theta_deg declares none\): give its unit in the mapping, e\.g\. "
                                         r"--map th_b=theta_deg\[rad\] if it is in rad"):
        swapped(foreign["2.0"], map=["th_b=theta_deg", "dth_w=omega_w", "dth_b=omega_b", "tau=u"])


def test_bad_map_files_are_refused_naming_the_file(tmp_path, foreign):
    bad = tmp_path / "bad.toml"
    bad.write_text("th_b = \n")
    with pytest.raises(CosimError, match=r"--map-file .*bad\.toml: not valid TOML"):
        swapped(foreign["3.0"], map_file=[bad])
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"th_b": 3}))
    with pytest.raises(CosimError, match=r"wrong\.json: controller\.th_b: expected their variable's name"):
        swapped(foreign["3.0"], map_file=[wrong])
    with pytest.raises(CosimError, match=r"--map-file .*missing\.json: cannot read it"):
        swapped(foreign["3.0"], map_file=[tmp_path / "missing.json"])


def test_cli_prints_the_conversions_and_writes_them_to_the_json(foreign, tmp_path, capsys):
    args = ["run", str(ssp_path("plant_lqr")), "--stop", "0.5", "--no-progress", "--out", str(tmp_path),
            "--swap", f"controller={foreign['2.0']}", *[a for m in MAP2 for a in ("--map", m)]]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "converted: plant.th_b_meas -> controller.theta_deg: rad -> deg (x 57.29577951)" in out
    assert "not connected (the swapped FMU has no input for it): plant.th_w_meas -> controller.th_w" in out
    meta = json.loads((tmp_path / "plant_lqr.json").read_text())
    assert meta["settings"]["maps"]["controller"]["th_b"] == "theta_deg[deg]"
    bad = ["run", str(ssp_path("plant_lqr")), "--swap", f"controller={foreign['2.0']}", "--map", "th_b=nope",
           "--out", str(tmp_path)]
    assert main(bad) == exits.BAD_INPUT
    assert "ForeignLQR.fmu has no variable 'nope'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def written(foreign, map_files, tmp_path_factory):
    """The archives --write-ssp writes for both swaps (1 s), with the runs that wrote them."""
    d = tmp_path_factory.mktemp("written")
    out = {}
    for fmi, kw in (("2.0", dict(map=MAP2)), ("3.0", dict(map_file=[map_files / "map.toml"]))):
        res = run(ssp_path("plant_lqr"), stop=1.0, progress=False, swap=[f"controller={foreign[fmi]}"],
                  write_ssp=d / f"theirs_{fmi}.ssp", set=["plant.alpha=0.05"], **kw)
        out[fmi] = (d / f"theirs_{fmi}.ssp", res)
    return out


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_written_ssp_runs_in_the_master_with_the_same_bits(written, fmi):
    path, res = written[fmi]
    again = run(path, progress=False)
    assert again.names == res.names and len(again.data) == 1001
    for name in res.names:
        assert np.array_equal(again[name], res[name]), name


def test_written_ssp_carries_the_mapping_as_its_own_connections(written):
    from lxml import etree

    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    docs = {fmi: etree.fromstring(zipfile.ZipFile(p).read("SystemStructure.ssd")) for fmi, (p, _) in written.items()}
    c2 = docs["2.0"].find("ssd:System/ssd:Connections/ssd:Connection[@endConnector='theta_deg']", ns)
    lt = c2.find("ssc:LinearTransformation", ns)  # no unit on their side: an explicit factor
    assert c2.get("suppressUnitConversion") == "true" and float(lt.get("factor")) == 1 / (math.pi / 180)
    c3 = docs["3.0"].find("ssd:System/ssd:Connections/ssd:Connection[@endConnector='omega_w']", ns)
    assert c3.find("ssc:LinearTransformation", ns) is None  # units on both ends: SSP's own conversion
    rpm = docs["3.0"].find("ssd:Units/ssc:Unit[@name='rpm']/ssc:BaseUnit", ns)
    assert (rpm.get("rad"), rpm.get("s"), float(rpm.get("factor"))) == ("1", "-1", 2 * math.pi / 60)
    ssv = etree.fromstring(zipfile.ZipFile(written["3.0"][0]).read("resources/plant_parameters.ssv"))
    alpha = ssv.find(".//{*}Parameter[@name='alpha']/{*}Real")
    assert float(alpha.get("value")) == 0.05  # --set travels in the archive


def edited(src: Path, dest: Path, old: bytes, new: bytes) -> Path:
    """``src`` with ``old`` replaced by ``new`` in its SystemStructure.ssd."""
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dest, "w") as w:
        for item in z.infolist():
            data = z.read(item)
            if item.filename == "SystemStructure.ssd":
                assert old in data
                data = data.replace(old, new)
            w.writestr(item, data)
    return dest


def test_reader_refuses_a_connection_between_units_of_different_dimensions(written, tmp_path):
    bad = edited(written["3.0"][0], tmp_path / "bad.ssp", b'<ssc:BaseUnit s="-1" rad="1" factor="0.10471975511965977"/>',
                 b'<ssc:BaseUnit m="1" factor="0.10471975511965977"/>')
    with pytest.raises(SSPError, match=r"connection plant\.dth_w_meas -> controller\.omega_w \(line \d+\) joins "
                                       r"units rad/s and rpm of different dimensions"):
        read_system(bad)


def test_written_ssp_in_omsimulator_gives_the_same_numbers(written, tmp_path):
    """OMSimulator converts units by the factors of the FMUs' UnitDefinitions (and ignores
    ssc:LinearTransformation), so the archive of the FMI 3.0 controller, whose FMU declares its
    units, is the one it runs right; the FMI 2.0 one needs a tool that applies the transformation."""
    from test_judges import _oms, _oms_rows

    exe = _oms("OMSimulator")
    path, res = written["3.0"]
    csv = tmp_path / "out.csv"
    libpython = Path(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
    env = dict(os.environ, LD_PRELOAD=str(libpython))  # vanilla pythonfmu3 needs libpython in a C host
    r = subprocess.run([str(exe), str(path), "--stopTime=1", "--stepSize=0.001", "--intervals=1000",
                        f"--resultFile={csv}", "--directionalDerivatives=false"], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path, env=env)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and "error:" not in log, log[-3000:]
    theirs = _oms_rows(csv)
    np.testing.assert_allclose(theirs["time"], res["time"], rtol=0, atol=1e-12)
    for name in (*SIGNALS, "controller.u", "controller.theta_deg", "controller.omega_w"):
        # OMSimulator's CSV keeps 12 significant digits
        np.testing.assert_allclose(theirs[name], res[name], rtol=0, atol=TRAJECTORY_REL_TOL * np.abs(res[name]).max(),
                                   err_msg=name)

    # the FMI 2.0 archive: OMSimulator ignores ssc:LinearTransformation (docs/swap.md says so)
    path2, _ = written["2.0"]
    r = subprocess.run([str(exe), str(path2), "--stopTime=0.01", "--stepSize=0.001", "--intervals=10",
                        f"--resultFile={tmp_path / 'out2.csv'}", "--directionalDerivatives=false"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    theirs2 = _oms_rows(tmp_path / "out2.csv")
    np.testing.assert_array_equal(theirs2["controller.theta_deg"], theirs2["plant.th_b_meas"])  # radians, as they are


def test_a_linear_transformation_with_an_offset_is_applied_by_the_reader_and_the_loop(written, tmp_path):
    shifted = edited(written["2.0"][0], tmp_path / "shifted.ssp", b'factor="57.29577951308232" offset="0.0"',
                     b'factor="2.0" offset="1.5"')
    res = run(shifted, stop=0.01, progress=False)
    assert np.array_equal(res["controller.theta_deg"], 2.0 * res["plant.th_b_meas"] + 1.5)


def test_unit_conversion_goes_through_si_with_factor_and_offset():
    from mwip_fmi.cosim.units import conversion

    kelvin, celsius = ((0, 0, 0, 0, 1, 0, 0, 0), 1.0, 0.0), ((0, 0, 0, 0, 1, 0, 0, 0), 1.0, 273.15)
    fahrenheit = ((0, 0, 0, 0, 1, 0, 0, 0), 5 / 9, 273.15 - 32 * 5 / 9)
    f, o = conversion(celsius, kelvin)
    assert f * 20 + o == 293.15
    f, o = conversion(fahrenheit, celsius)
    assert math.isclose(f * 212 + o, 100.0, rel_tol=1e-14)
    with pytest.raises(ValueError, match="different dimensions"):
        conversion(kelvin, ((0, 1, 0, 0, 0, 0, 0, 0), 1.0, 0.0))


# --- a Reference-FMU wired into the loop as a gain (issue 34.3) ----------------------------------------------
GAIN_IN, GAIN_OUT = "Float64_continuous_input", "Float64_continuous_output"
"""Feedthrough's real continuous input and the output it passes it to (plus its two Real parameters, 0 here)."""


def with_gain(base: Path, gain: Path, dest: Path, into: tuple[str, str] = (GAIN_IN, "Real")) -> Path:
    """``base`` with the FMU ``gain`` between the controller's torque and the plant's, written as ``dest``
    (an SSP any tool runs): controller.tau -> gain.Float64_continuous_input (``into``: its name and SSP type),
    gain.Float64_continuous_output -> plant.tau, the rest of ``base`` unchanged."""
    from mwip_fmi.cosim.export import write_system
    from mwip_fmi.cosim.ssp import Component, Connection, Connector

    desc = read_system(base)
    try:
        desc.components["gain"] = Component("gain", gain, {into[0]: Connector(into[0], "input", into[1]),
                                                          GAIN_OUT: Connector(GAIN_OUT, "output", "Real")})
        desc.connections = [c for c in desc.connections if (c.end_element, c.end_connector) != ("plant", "tau")] + [
            Connection("controller", "tau", "gain", into[0]), Connection("gain", GAIN_OUT, "plant", "tau")]
        return write_system(desc, dest, {}, desc.start_time, desc.stop_time, desc.step_size)
    finally:
        desc.workdir.cleanup()


@pytest.fixture(scope="module")
def feedthrough():
    import third_party

    try:
        fmus = third_party.reference_fmus()
    except FileNotFoundError as e:
        pytest.skip(f"the Reference-FMUs cannot be built: {e}")
    return {v: next(f for f in fs if f.stem == "Feedthrough") for v, fs in fmus.items()}


@pytest.fixture(scope="module")
def gains(feedthrough, tmp_path_factory):
    """plant_lqr_standalone.ssp with the Reference-FMUs' Feedthrough (FMI 2.0, 3.0) as the gain."""
    ensure_built()
    d = tmp_path_factory.mktemp("gain")
    return {v: with_gain(ssp_path("plant_lqr_standalone"), f, d / f"gain_{v}.ssp") for v, f in feedthrough.items()}


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_a_reference_fmu_wired_as_a_gain_leaves_the_loop_bit_for_bit(gains, fmi):
    """Feedthrough passes the torque on at the same communication point (its output depends directly on its
    input, so Gauss-Seidel reads it after setting it): no step of delay, and x + 0 + 0 is x."""
    theirs = run(gains[fmi], stop=2.0, progress=False)
    ours = run(ssp_path("plant_lqr_standalone"), stop=2.0, progress=False)
    assert theirs.status == ours.status == "completed" and theirs.settings["loop"] == "C"
    for name in ours.names:
        assert np.array_equal(theirs[name], ours[name]), name
    assert np.array_equal(theirs[f"gain.{GAIN_IN}"], theirs["controller.tau"])
    assert np.array_equal(theirs[f"gain.{GAIN_OUT}"], theirs["plant.tau"])
    assert np.ptp(theirs["plant.tau"]) > 1  # a torque that moves, not a constant passed on
    skipped = theirs.settings["not_exchanged"]["gain"]
    assert "String_input (String)" in skipped and not any(n.startswith("String") for n in theirs.names)


def test_the_foreign_controller_swaps_into_the_loop_with_the_gain(gains, foreign, tmp_path):
    """The swap of issue 34.3 with a Reference-FMU in the loop: their controller (FMI 3.0, degrees and rpm),
    mapped by names only, drives the plant through Feedthrough; the same bits as without it, and the archive
    --write-ssp writes reruns them."""
    names = [f"{k}={v}" for k, v in MAP3["controller"].items()]
    swap = [f"controller={foreign['3.0']}"]
    theirs = run(gains["3.0"], stop=1.0, progress=False, swap=swap, map=names, write_ssp=tmp_path / "t.ssp")
    direct = run(ssp_path("plant_lqr_standalone"), stop=1.0, progress=False, swap=swap, map=names)
    assert theirs.status == direct.status == "completed"
    for name in direct.names:
        assert np.array_equal(theirs[name], direct[name]), name
    assert np.array_equal(theirs[f"gain.{GAIN_IN}"], theirs["controller.u"])
    again = run(tmp_path / "t.ssp", progress=False)
    assert all(np.array_equal(again[n], theirs[n]) for n in theirs.names)


def test_a_gain_variable_the_master_does_not_exchange_is_refused_only_when_used(gains, feedthrough, tmp_path):
    from mwip_fmi.cosim.info import describe

    with pytest.raises(CosimError, match=r"--set gain\.String_input: String_input is a String variable, which the "
                                         r"master does not exchange \(it exchanges scalar Real, Integer"):
        run(gains["2.0"], stop=0.01, progress=False, set=["gain.String_input=hello"])
    with pytest.raises(CosimError, match=r"--set-at 0\.005:gain\.Float32_continuous_input: Float32_continuous_input "
                                         r"is a Float32 variable, which the master does not exchange"):
        run(gains["3.0"], stop=0.01, progress=False, set_at=["0.005:gain.Float32_continuous_input=1"])
    bad = with_gain(ssp_path("plant_lqr_standalone"), feedthrough["3.0"], tmp_path / "bad.ssp",
                    ("Float32_continuous_input", "Real"))
    with pytest.raises(SSPError, match=r"component 'gain': connector 'Float32_continuous_input' of Feedthrough\.fmu is "
                                       r"connected: Float32_continuous_input is a Float32 variable, which the master does "
                                       r"not exchange \(it exchanges scalar Float64, Int32, Boolean \(FMI 3\.0\)\)"):
        run(bad, stop=0.01, progress=False)
    text = describe(gains["3.0"])
    assert "not exchanged by the master (they stay at their start values, not recorded" in text
    assert "Float32_continuous_input (Float32)" in text and "and 18 more" in text  # 24 of Feedthrough's 35


def test_a_vanilla_pythonfmu_binary_is_labelled_by_its_exporter(foreign):
    """``info`` and the build table name the exporter from the binary: pythonfmu's for FMI 2.0,
    pythonfmu3's for FMI 3.0 (another tool's binary is 'unknown': tests/test_third_party.py)."""
    from mwip_fmi.cosim.binaries import binary_kind

    assert binary_kind(foreign["2.0"]) == "pythonfmu (libpythonfmu-export)"
    assert binary_kind(foreign["3.0"]) == "pythonfmu3 (libpythonfmu-export)"
