"""Issue 24: environments that made Python abort a C host inside fmi2Instantiate ("Fatal Python
error") are refused with a message, and an interpreter that hangs costs a bounded time.

Each case runs the C host (chost/mwip_host.c) on the plant and SMC2 FMUs with one hostile
setting; the outcome must be exit status 4 (the FMU cannot run: a clean fmi2Instantiate
failure) with the runtime's explanation, never a crash or a hang.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_chost import EXIT_PYTHON, _bare_env, _run_host, built, folders, host  # noqa: F401 - fixtures


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return path


def _other_stdlib(tmp: Path) -> Path:
    """A folder that looks like another Python version's standard library: an `encodings`
    package that cannot be imported by this one."""
    d = tmp / "python3.99"
    (d / "encodings").mkdir(parents=True)
    (d / "os.py").write_text("")
    (d / "encodings" / "__init__.py").write_text("raise ImportError('encodings of Python 3.99')\n")
    return d


@pytest.mark.parametrize("name,value", [
    ("PYTHONIOENCODING", "bogus"),
    ("PYTHONMALLOC", "bogus"),
    ("PYTHONPLATLIBDIR", "junk"),
    ("PYTHONPATH", "OTHER_STDLIB"),
])
def test_a_python_variable_that_breaks_start_up_is_refused(host, folders, tmp_path, name, value):  # noqa: F811
    if value == "OTHER_STDLIB":
        value = str(_other_stdlib(tmp_path))
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(**{name: value}), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "does not start in this environment" in r.stderr and name in r.stderr, r.stderr
    assert "Fatal Python error" in r.stderr  # Python's own reason, from the probe, not from this process


def test_a_forged_self_description_is_refused(host, folders, tmp_path):  # noqa: F811
    """MWIP_FMI_PYTHON names a program that prints a description of a Python that does not fit
    the library it names (another home, a standard library of another version)."""
    lib = next(iter(sorted(Path("/usr/lib").glob("*/libpython3*.so*")) + sorted(Path("/usr/lib").glob("libpython3*.so*"))), None)
    if lib is None:
        pytest.skip("no system libpython to name in the forged answer")
    forged = _script(tmp_path / "forged.sh", f"echo version=3.99.0\necho executable={sys.executable}\n"
                                             f"echo libpython={lib}\necho home={tmp_path}\n"
                                             f"echo stdlib={_other_stdlib(tmp_path)}\n")
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(MWIP_FMI_PYTHON=str(forged)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "it says it is Python 3.99, but its library is Python 3." in r.stderr, r.stderr


def test_a_hanging_python_times_out(host, folders, tmp_path):  # noqa: F811
    hang = _script(tmp_path / "hang.sh", "sleep 60\n")
    t0 = time.monotonic()
    r = _run_host(host, folders["plant"], folders["smc2"],
                  _bare_env(MWIP_FMI_PYTHON=str(hang), MWIP_FMI_PYTHON_TIMEOUT="1"), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "did not answer within 1 s (MWIP_FMI_PYTHON_TIMEOUT sets the limit)" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 30


def test_a_child_holding_the_pipe_does_not_hang_the_query(host, folders, tmp_path):  # noqa: F811
    """The interpreter answers, but leaves a child of its own holding its stdout."""
    holder = _script(tmp_path / "hold.sh", f"(sleep 60 &)\nexec {sys.executable} \"$@\"\n")
    t0 = time.monotonic()
    r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(MWIP_FMI_PYTHON=str(holder)), "--stop", "0.01",
                  out=tmp_path / "x.csv")
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 < 30


def test_a_hanging_start_in_one_process_holds_up_no_other(host, folders, tmp_path):  # noqa: F811
    """The start lock is per process: a host stuck asking a hanging interpreter does not block a
    correctly configured host of the same user."""
    hang = _script(tmp_path / "hang.sh", "sleep 60\n")
    stuck = subprocess.Popen([str(host), str(folders["plant"]), str(folders["smc2"]), "--stop", "0.01", "--out",
                              str(tmp_path / "stuck.csv")], env=_bare_env(MWIP_FMI_PYTHON=str(hang),
                                                                             MWIP_FMI_PYTHON_TIMEOUT="40"),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        t0 = time.monotonic()
        r = _run_host(host, folders["plant"], folders["smc2"], _bare_env(), "--stop", "0.01", out=tmp_path / "x.csv")
        assert r.returncode == 0, r.stderr
        assert time.monotonic() - t0 < 30 and stuck.poll() is None  # done while the other still waits
    finally:
        stuck.kill()
        stuck.wait()


def test_a_deleted_build_python_is_not_replaced_silently(host, folders, tmp_path):  # noqa: F811
    """The Python recorded at build time is gone (its venv deleted): the FMU may run on python3 from
    PATH, but says so in a warning instead of silently using other packages."""
    import shutil

    plant = tmp_path / "plant"
    shutil.copytree(folders["plant"], plant)
    record = plant / "resources" / "mwip_python.txt"
    record.write_text("\n".join("executable=/nonexistent/venv/bin/python" if line.startswith("executable=") else line
                                for line in record.read_text().splitlines()) + "\n")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _script(bin_dir / "python3", f'exec {sys.executable} "$@"\n')  # a python3 on PATH that has numpy
    env = _bare_env()
    env["PATH"] = f"{bin_dir}:{env['PATH']}"
    r = _run_host(host, plant, folders["smc2"], env, "--stop", "0.01", "--verbose", out=tmp_path / "x.csv")
    assert r.returncode == 0, r.stderr
    assert "runs on another Python than the one recorded at build time" in r.stderr, r.stderr
    assert "/nonexistent/venv/bin/python does not exist" in r.stderr


def _without_record(folder: Path, tmp: Path) -> Path:
    """A copy of an extracted FMU whose record names no Python (a build without --record-python)."""
    import shutil

    d = tmp / f"{folder.name}_norecord"
    shutil.copytree(folder, d)
    rec = d / "resources" / "mwip_python.txt"
    keep = ("#", "fmu=", "requires=", "guid=")
    rec.write_text("".join(line for line in rec.read_text().splitlines(True) if line.startswith(keep)))
    return d


@pytest.mark.parametrize("how", ["MWIP_FMI_PYTHON", "no record, python3 on PATH"])
@pytest.mark.parametrize("name,value", [("PYTHONIOENCODING", "bogus"), ("PYTHONHOME", "/junk"),
                                        ("PYTHONMALLOC", "bogus")])
def test_a_breaking_variable_is_named_for_every_candidate(host, folders, tmp_path, how, name, value):  # noqa: F811
    """Issue 31: also when the Python is asked about itself (MWIP_FMI_PYTHON, or python3 on PATH for
    an FMU that recorded none), the reason is Python's own and the variable that breaks it is
    named; no "recorded at build time ()" candidate, no "(none recorded)", and the version hint
    is the runtime's floor."""
    from mwip_fmi.fmu.runtime import PYTHON_FLOOR

    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "python3").symlink_to(sys.executable)
    env = _bare_env(**{name: value})
    if how == "MWIP_FMI_PYTHON":
        env["MWIP_FMI_PYTHON"] = sys.executable
        plant, ctrl = folders["plant"], folders["smc2"]
    else:
        env["PATH"] = f"{bindir}:{env['PATH']}"
        plant, ctrl = _without_record(folders["plant"], tmp_path), _without_record(folders["smc2"], tmp_path)
    r = _run_host(host, plant, ctrl, env, "--stop", "0.01", out=tmp_path / "x.csv")
    assert r.returncode == EXIT_PYTHON, r.stderr
    assert "does not start in this environment" in r.stderr and name in r.stderr, r.stderr
    assert "recorded at build time ()" not in r.stderr and "(none recorded)" not in r.stderr, r.stderr
    assert "3.8 or newer" not in r.stderr and f">= {PYTHON_FLOOR[0]}.{PYTHON_FLOOR[1]}" in r.stderr, r.stderr
