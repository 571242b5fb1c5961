"""The standalone FMUs on the platforms cross-compiled here: aarch64 Linux (run under qemu-user)
and macOS x86_64 / arm64 (zig cc; built and checked structurally, not run: no Mac here).

* aarch64-linux: every standalone FMU carries ``binaries/aarch64-linux/<id>.so``, an aarch64 ELF
  that needs no glibc newer than 2.17 and exports only the FMI functions; stepped under
  ``qemu-aarch64`` by a host built for aarch64 (tests/win_host.c, the wine test's host, and the
  user's chost/mwip_host.c), it gives the x86_64 numbers; so does the Model Exchange plant,
  integrated with its events and differentiated by tests/me_platform_host.c built for aarch64;
* darwin64 / aarch64-darwin: Mach-O dylibs of the right CPU, exporting only fmi2*/fmi3*, linking
  only libSystem; and zig cc's Linux x86_64 output of the same sources gives gcc's numbers.
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mwip_fmi.core.controllers import REGISTRY
from mwip_fmi.fmu import runtime
from mwip_fmi.fmu.build import DEFAULT_OUT
from mwip_fmi.fmu.interface import PLANT, model_name
from mwip_fmi.fmu.runtime import elf_versions, macho_info
from mwip_fmi.fmu.standalone import CFLAGS, TARGET_FLAGS, c_files, standalone_dir

from test_binaries import (ME_CASES, WINE_CASES, _binaries, _host_args, _rows, build_host, me_difference,  # noqa: F401
                           me_run_is_a_real_one, native_host, native_me_host, run_me_case, standalone_cases)
from test_standalone import standalone, standalone_built

ROOT = Path(__file__).resolve().parents[1]
SYSROOT = Path("/usr/aarch64-linux-gnu")
"""Debian's libc6-dev-arm64-cross / libc6-arm64-cross: the aarch64 loader and libraries qemu runs with."""
MEASURED: dict[str, float] = {}


def _fmus() -> list[Path]:
    """Every standalone FMU: the plant, each controller and the Model Exchange plant."""
    from mwip_fmi.fmu.standalone.me import ME_MODEL

    standalone_built()
    return [standalone_dir(DEFAULT_OUT, fmi) / f"{name}.fmu" for fmi in ("2.0", "3.0")
            for name in (*(model_name(k) for k in (PLANT, *REGISTRY.kinds())), ME_MODEL)]


def _need_aarch64() -> tuple[str, str]:
    cc = runtime.compiler("aarch64-linux")
    if cc is None:
        pytest.skip(f"{runtime.NO_COMPILER['aarch64-linux']}: the FMUs are built without aarch64 binaries")
    qemu = shutil.which("qemu-aarch64")
    if qemu is None or not (SYSROOT / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.skip("no qemu-aarch64 or no aarch64 sysroot in /usr/aarch64-linux-gnu "
                    "(apt-get install qemu-user libc6-dev-arm64-cross)")
    return cc, qemu


@pytest.fixture(scope="module")
def aarch64_host(tmp_path_factory) -> Path:
    """tests/win_host.c built for aarch64 (dlopen)."""
    _need_aarch64()
    return build_host("aarch64-linux", "win_host.c", tmp_path_factory.mktemp("aarch64_host"))


@pytest.fixture(scope="module")
def aarch64_me_host(tmp_path_factory) -> Path:
    """tests/me_platform_host.c built for aarch64."""
    _need_aarch64()
    return build_host("aarch64-linux", "me_platform_host.c", tmp_path_factory.mktemp("aarch64_me_host"))


def test_every_standalone_fmu_has_an_aarch64_library_for_glibc_2_17_exporting_only_fmi():
    _need_aarch64()
    for fmu in _fmus():
        with zipfile.ZipFile(fmu) as z:
            (name,) = _binaries(z, "aarch64-linux")
            assert name == f"binaries/aarch64-linux/{fmu.stem}.so", name
            lib = Path(z.extract(name, fmu.parent / ".aarch64-check"))
            (x86,) = _binaries(z, "linux64")  # the other .so of the FMU: still the x86_64 one
            x86 = Path(z.extract(x86, fmu.parent / ".aarch64-check"))
        try:
            assert elf_versions.machine(lib) == "aarch64" and elf_versions.machine(x86) == "x86_64"
            assert elf_versions.glibc_needs(lib) <= (2, 17) and not elf_versions.too_new(lib, (2, 17)), fmu
            prefix = "fmi2" if "fmi3" not in fmu.parts else "fmi3"
            exports = elf_versions.exports(lib)
            assert exports and all(e.startswith(prefix) for e in exports), (fmu, exports)
            assert set(elf_versions.read_versions(lib).needs) <= {"libc.so.6", "libm.so.6"}
        finally:
            shutil.rmtree(fmu.parent / ".aarch64-check")


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_under_qemu_each_aarch64_library_steps_to_the_x86_64_numbers(aarch64_host, native_host, tmp_path, fmi):
    """The wine test's cases (the plant with a constant torque and the push, each controller with
    constant inputs, each plant + controller loop with every disturbance on; 1 s at 1 ms, twice
    in one process) stepped by tests/win_host.c built for aarch64 under qemu-aarch64 and natively
    on the x86_64 libraries: the same rows and the same fall, bit for bit (measured: 0.0; both
    are glibc's libm, whose exp, sin, cos are correctly rounded on both CPUs in these runs)."""
    _, qemu = _need_aarch64()
    standalone_built()
    cases = standalone_cases(standalone_dir(DEFAULT_OUT, fmi))
    for label, fmus in cases:
        tables = {}
        for platform, cmd in (("aarch64-linux", [qemu, "-L", str(SYSROOT), str(aarch64_host)]),
                              ("linux64", [str(native_host)])):
            libs = []
            for f, _ in fmus:
                with zipfile.ZipFile(f) as z:
                    (name,) = _binaries(z, platform)
                    libs.append(z.extract(name, tmp_path / platform / f.stem))
            first, rest = _host_args(fmus, libs)
            r = subprocess.run([*cmd, fmi[0], *first, "2", *rest], capture_output=True, text=True, timeout=600)
            tables[platform] = _rows(r, 2)
        (arm, arm_stop), (x86, x86_stop) = tables["aarch64-linux"], tables["linux64"]
        assert arm_stop == x86_stop and arm.shape == x86.shape and len(x86) > 500, (label, arm_stop, arm.shape)
        if not label.startswith("controller"):
            assert np.ptp(x86[:, 1:], axis=0).max() > 0, label
        MEASURED[f"{fmi} {label}"] = float(np.abs(arm - x86).max())
        assert np.array_equal(arm, x86), (label, MEASURED[f"{fmi} {label}"])
    print(f"FMI {fmi}: {len(cases)} runs under qemu-aarch64, largest difference to x86_64:",
          max(v for k, v in MEASURED.items() if k.startswith(fmi)))


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_chost_built_for_aarch64_runs_the_standalone_loop_under_qemu(tmp_path, fmi):
    """chost/mwip_host.c (FMI 2.0) and mwip_host3.c (FMI 3.0) cross-compiled for aarch64 find
    binaries/aarch64-linux/ in the extracted standalone plant and SMC2 and, under qemu, write the
    x86_64 host's CSV, the same rows bit for bit: mwip_host 5 s (with Table III on SMC2 falls at
    3.894 s: exit 3 on both), mwip_host3 3.5 s (it writes no rows for a run that fell)."""
    import fmpy

    cc, qemu = _need_aarch64()
    native = runtime.compiler()
    if native is None:
        pytest.skip("no native C compiler for the x86_64 host")
    include = Path(fmpy.__file__).parent / "c-code"
    source = ROOT / "chost" / ("mwip_host.c" if fmi == "2.0" else "mwip_host3.c")
    hosts = {}
    for label, compiler in (("aarch64", cc), ("x86_64", native)):
        hosts[label] = tmp_path / f"host_{label}"
        subprocess.run([compiler, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{include}", "-o",
                        str(hosts[label]), str(source), "-ldl", "-lm"], check=True)
    folders = {}
    for kind in (PLANT, "smc2"):
        folders[kind] = tmp_path / kind
        with zipfile.ZipFile(standalone(kind, fmi)) as z:
            z.extractall(folders[kind])
    out = {}
    for label, cmd in (("aarch64", [qemu, "-L", str(SYSROOT), str(hosts["aarch64"])]),
                       ("x86_64", [str(hosts["x86_64"])])):
        out[label] = tmp_path / f"{label}.csv"
        stop, rc = ("5", 3) if fmi == "2.0" else ("3.5", 0)
        r = subprocess.run([*cmd, "--stop", stop, "--out", str(out[label]), str(folders[PLANT]), str(folders["smc2"])],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == rc, (label, r.returncode, r.stderr[-2000:])
    arm, x86 = (np.loadtxt(out[k], delimiter=",", skiprows=1, ndmin=2) for k in ("aarch64", "x86_64"))
    assert out["aarch64"].read_text().splitlines()[0] == out["x86_64"].read_text().splitlines()[0]
    assert arm.shape == x86.shape and len(x86) > 3500 and np.ptp(x86[:, 1]) > 0.1
    assert np.array_equal(arm, x86)


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_under_qemu_the_me_plant_integrates_and_differentiates_to_the_x86_64_numbers(
        aarch64_me_host, native_me_host, tmp_path, fmi):
    """MwipPlantME.fmu's aarch64 library in tests/me_platform_host.c built for aarch64 under
    qemu-aarch64 and its x86_64 library in the same source compiled natively (the wine test's ME
    cases: RK4 at 2.5 ms with the noise samples and tau1's edges as time events and the fall as a
    state event, ending the run or, with fall_action = hold, the body lying still; the Jacobian by
    fmiXGetDirectionalDerivative every 0.1 s; 1 s twice in one process): the same events, rows and
    Jacobians bit for bit (measured: 0.0, as for the co-simulation FMUs: both glibc's libm, the
    host and the FMU compiled without FMA contraction)."""
    from mwip_fmi.fmu.standalone.me import ME_MODEL

    _, qemu = _need_aarch64()
    standalone_built()
    fmu = standalone_dir(DEFAULT_OUT, fmi) / f"{ME_MODEL}.fmu"
    for case, sets in ME_CASES.items():
        runs = {}
        for platform, cmd in (("aarch64-linux", [qemu, "-L", str(SYSROOT), str(aarch64_me_host)]),
                              ("linux64", [str(native_me_host)])):
            with zipfile.ZipFile(fmu) as z:
                (name,) = _binaries(z, platform)
                lib = z.extract(name, tmp_path / platform)
            runs[platform] = run_me_case(cmd, fmu, lib, sets, fmi)
        arm, x86 = runs["aarch64-linux"], runs["linux64"]
        me_run_is_a_real_one(x86, case)
        MEASURED[f"{fmi} ME {case}"] = me_difference(arm, x86)
        assert arm["events"] == x86["events"] and arm["stop"] == x86["stop"], case
        assert np.array_equal(arm["rows"], x86["rows"]) and np.array_equal(arm["jac"], x86["jac"]), \
            (case, MEASURED[f"{fmi} ME {case}"])


# -- macOS: built with zig cc, checked structurally ----------------------------------------------

def _need_zig() -> str:
    zig = runtime.compiler("darwin64")
    if zig is None:
        pytest.skip(f"{runtime.NO_COMPILER['darwin64']}: the FMUs are built without macOS binaries")
    return zig


@pytest.mark.parametrize("platform,cpu", [("darwin64", "x86_64"), ("aarch64-darwin", "arm64")])
def test_every_standalone_fmu_has_a_macos_dylib_exporting_only_fmi_and_linking_only_libsystem(platform, cpu, tmp_path):
    _need_zig()
    for fmu in _fmus():
        fmi = "3.0" if "fmi3" in fmu.parts else "2.0"
        with zipfile.ZipFile(fmu) as z:
            (name,) = _binaries(z, platform)
            assert name == f"{runtime.PLATFORM_DIRS[(fmi, platform)]}{fmu.stem}.dylib", name
            lib = Path(z.extract(name, tmp_path / fmu.stem))
        m = macho_info.read(lib)
        prefix = "fmi2" if fmi == "2.0" else "fmi3"
        assert m.cpu == cpu and m.filetype == macho_info.MH_DYLIB, (fmu, m.cpu, m.filetype)
        assert m.dylibs == [macho_info.LIBSYSTEM], (fmu, m.dylibs)
        fmi_exports = [e for e in m.exports if e not in macho_info.LINKER_SYMBOLS]
        assert fmi_exports and all(e.startswith(prefix) for e in fmi_exports), (fmu, m.exports)
        assert f"{prefix}Instantiate" in " ".join(fmi_exports)  # fmi2Instantiate / fmi3InstantiateCoSimulation
        assert macho_info.problem(lib, cpu, prefix) is None
        assert b"mwip-fmi standalone C (needs libSystem only)" in lib.read_bytes()


def test_the_macos_binaries_are_labelled_built_not_run_in_the_table_and_info(capsys):
    from mwip_fmi.cosim.binaries import describe_binaries
    from mwip_fmi.fmu.standalone import table

    _need_zig()
    infos = standalone_built()
    text = table(infos)
    assert "darwin64 binary" in text.splitlines()[0] and "aarch64-darwin binary" in text.splitlines()[0]
    assert text.count("(built, not run)") == 2 * len(infos), text
    line = describe_binaries(standalone(PLANT))
    assert "darwin64 mwip-fmi standalone C (needs libSystem only) (built, not run)" in line, line
    assert "aarch64-linux mwip-fmi standalone C (needs libc and libm only)" in line, line
    assert "aarch64-linux mwip-fmi standalone C (needs libc and libm only) (built" not in line
    from mwip_fmi.cli import main

    for fmi, mac in (("2.0", "darwin64"), ("3.0", "x86_64-darwin")):
        assert main(["info", str(standalone(PLANT, fmi))]) == 0
        out = capsys.readouterr().out
        platforms = next(ln for ln in out.splitlines() if ln.startswith("platforms: "))
        assert f"{mac} (built, not run)" in platforms and "aarch64-darwin (built, not run)" in platforms, platforms
        assert "aarch64-linux," in platforms and "aarch64-linux (built" not in platforms, platforms


def _zig_linux_library(zig: str, fmu: Path, dest: Path) -> tuple[str, str]:
    """``fmu``'s sources compiled by zig cc for Linux x86_64 (the macOS build's flags), and the
    FMU's own gcc-built linux64 library: (zig's, gcc's)."""
    src = dest / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(src, [n for n in z.namelist() if n.startswith("sources/")])
        (gcc_lib,) = _binaries(z, "linux64")
        gcc = z.extract(gcc_lib, dest / "gcc" / fmu.stem)
    src = src / "sources"
    out = dest / f"{fmu.stem}_zig.so"
    cflags, _ = TARGET_FLAGS["darwin64"]
    r = subprocess.run([zig, "cc", "-target", "x86_64-linux-gnu.2.17", "-shared", *CFLAGS, *cflags, f"-I{src}",
                        *(str(src / f) for f in c_files({p.name: b"" for p in src.iterdir()})), "-o", str(out),
                        "-lm"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return str(out), gcc


def test_zig_cc_linux_output_gives_gccs_numbers(native_host, tmp_path):
    """The toolchain that builds the macOS binaries compiles this code correctly: zig cc's Linux
    x86_64 library of the plant and the SMC2 sources (the same flags as for macOS), stepped in
    the loop with every disturbance on, gives the gcc library's rows bit for bit."""
    zig = _need_zig()
    libs = {"zig": [], "gcc": []}
    fmus = [standalone(kind) for kind in (PLANT, "smc2")]
    for fmu in fmus:
        for label, lib in zip(("zig", "gcc"), _zig_linux_library(zig, fmu, tmp_path)):
            libs[label].append(lib)
    parts = [(fmus[0], dict(WINE_CASES["closed loop"][0][1])), (fmus[1], {})]
    tables = {}
    for label in ("zig", "gcc"):
        first, rest = _host_args(parts, libs[label])
        r = subprocess.run([str(native_host), "2", *first, "2", *rest], capture_output=True, text=True, timeout=300)
        tables[label] = _rows(r, 2)
    (z_rows, z_stop), (g_rows, g_stop) = tables["zig"], tables["gcc"]
    assert z_stop == g_stop and len(g_rows) > 500 and np.ptp(g_rows[:, 1:], axis=0).max() > 0
    assert np.array_equal(z_rows, g_rows), float(np.abs(z_rows - g_rows).max())


def test_zig_cc_linux_output_of_the_me_plant_gives_gccs_numbers(native_me_host, tmp_path):
    """The same for the Model Exchange plant (its macOS binaries are built, not run): zig cc's
    Linux x86_64 library of its sources, in tests/me_platform_host.c (the ME cases: events, the
    fall, the Jacobians), gives the gcc library's events, rows and Jacobians bit for bit."""
    from mwip_fmi.fmu.standalone.me import ME_MODEL

    zig = _need_zig()
    standalone_built()
    fmu = standalone_dir(DEFAULT_OUT, "2.0") / f"{ME_MODEL}.fmu"
    zig_lib, gcc_lib = _zig_linux_library(zig, fmu, tmp_path)
    for case, sets in ME_CASES.items():
        z, g = (run_me_case([str(native_me_host)], fmu, lib, sets, "2.0") for lib in (zig_lib, gcc_lib))
        me_run_is_a_real_one(g, case)
        assert z["events"] == g["events"] and z["stop"] == g["stop"], case
        assert np.array_equal(z["rows"], g["rows"]) and np.array_equal(z["jac"], g["jac"]), (case, me_difference(z, g))
