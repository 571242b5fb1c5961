"""A wheel that works: built from the repository, installed into a fresh venv outside it, it
builds every FMU and SSP archive in an empty folder (writing nothing into site-packages) and
runs one; the wheel carries LICENSE and the FMU sources."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from mwip_fmi import __version__
from mwip_fmi.cosim import exits

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # pip's own build isolation fetches setuptools from the configured index (PyPI or its mirror)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(ROOT), "-w", str(out)],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0 and "No matching distribution" in r.stderr:
        pytest.skip(f"no package index reachable to build the wheel's build environment: {r.stderr[-300:]}")
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("mwip_fmi-*.whl")
    return whl


def test_wheel_holds_license_and_fmu_sources(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert f"mwip_fmi-{__version__}.dist-info/licenses/LICENSE" in names
    assert "MIT License" in zipfile.ZipFile(wheel).read(f"mwip_fmi-{__version__}.dist-info/licenses/LICENSE").decode()
    for member in ("mwip_fmi/fmu_src/mwip_fmu_common.py", "mwip_fmi/fmu_src/mwip_fmu_base.py",
                   "mwip_fmi/fmu/runtime/fmi2.c", "mwip_fmi/fmu/templates/slave2.py.tmpl"):
        assert member in names, member
    assert not any(n.startswith(("ssp/", "tests/", "build/")) for n in names)
    loop = [n for n in names if n.startswith("mwip_fmi/cosim/_cloop")]
    assert loop or not _compiler(), "a C compiler is here, yet the wheel has no compiled loop"
    csv = [n for n in names if n.startswith("mwip_fmi/cosim/_csvout")]
    assert csv or not _compiler(), "a C compiler is here, yet the wheel has no compiled CSV writer"


def _compiler() -> str | None:
    """The C compiler setuptools builds the loop with (CC of this Python's build)."""
    return shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0])


@pytest.mark.slow
def test_installed_wheel_builds_and_runs_in_an_empty_folder(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        text=True).strip())
    # the dependencies: this interpreter's (a .pth adds its site-packages without its editable install)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, timeout=300)
    work = tmp_path / "empty"
    work.mkdir()
    cli = [str(py), "-c", "from mwip_fmi.cli import entry; entry()"]
    where = subprocess.check_output([str(py), "-c", "import mwip_fmi; print(mwip_fmi.__file__)"], cwd=work, text=True)
    assert Path(where.strip()).is_relative_to(site), where  # the wheel, not the repository
    before = sorted(p.relative_to(site) for p in site.rglob("*") if "__pycache__" not in p.parts)
    r = subprocess.run(cli + ["build"], cwd=work, capture_output=True, text=True, timeout=900)
    assert r.returncode == exits.OK, r.stdout[-3000:] + r.stderr[-3000:]
    assert (work / "build" / "fmus" / "MwipPlant.fmu").is_file() and (work / "build" / "ssp" / "plant_lqr.ssp").is_file()
    after = sorted(p.relative_to(site) for p in site.rglob("*") if "__pycache__" not in p.parts)
    assert after == before, "the build wrote into site-packages"
    r = subprocess.run(cli + ["run", "build/ssp/plant_lqr.ssp", "--stop", "1", "--no-progress"], cwd=work,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == exits.OK and "completed at t = 1 s (1001 points)" in r.stdout, r.stdout + r.stderr
    loop = json.loads((work / "out" / "plant_lqr.json").read_text())["settings"]["loop"]
    assert loop == "C" or not _compiler(), loop  # the wheel's compiled loop, found where it was installed
    r = subprocess.run(cli + ["--version"], cwd=work, capture_output=True, text=True)
    assert r.stdout.strip() == f"mwip-fmi {__version__}"
