"""The importers ``mwip-fmi compat`` runs each FMU in, each in a process of its own (issue 34.4).

One FMU alone, ``START``..``STOP`` at a fixed communication step, its inputs from the tree's
``_in.csv`` at every communication point, its Real outputs into ``_out.csv`` (the Cross-Check
CSV: quoted names, one row per communication point from the start time to the stop time).

- **fmusim** (Reference-FMUs) and **fmuCheck** (FMU Compliance Checker, FMI Library 2.0.3): the
  C hosts of ``../shared/tools/fmi-hosts`` (``FMI_HOSTS_DIR``), with their own input files;
- **OMSimulator** (``~/.cache/omsimulator``): the FMU and the input file as a CSV table
  component of an SSP made with its Python API, one connection per input;
- **Ecos** (ecospy, ``~/.cache/ecos``): the FMU in an ``EcosSimulationStructure``, each input
  set with ``set_real`` before each step, each output read with ``get_real`` after it;
- **libcosim** (libcosimpy in this Python): the FMU as a local slave, each input through an
  override manipulator before each step, a time-series observer for the outputs;
- **fmuCheck under wine**: the compliance checker cross-compiled for Windows with mingw-w64
  (``.ci/build_fmucheck_win64.sh``, ``FMI_HOSTS_WIN64_DIR``) runs the FMUs' win64 binaries.

An importer that is not on this machine says why (:meth:`Importer.missing`); one that cannot run
an FMU says why too (:meth:`Importer.refuses`): the tree files that FMU as ``rejected`` with the
reason.  Each version is read from the tool itself.  The cache folders follow
``XDG_CACHE_HOME`` (default ``~/.cache``), as ``.ci/run`` installs them.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

START, STOP, STEP = 0.0, 1.0, 1e-3
TIMEOUT = 600
LINUX = {"2.0": "linux64", "3.0": "x86_64-linux"}
WINDOWS = {"2.0": "win64", "3.0": "x86_64-windows"}
"""The platform folder names of the Cross-Check layout (FMI 2.0's and FMI 3.0's own)."""


class ImporterError(RuntimeError):
    """An importer's run that did not give a result file; the message is the end of its log."""


def cache() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")


def _nice() -> None:  # the machine is shared: the importers' runs go at a lower priority
    os.nice(10)


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, cwd=cwd, env=env,
                              preexec_fn=_nice if os.name == "posix" else None)
    except subprocess.TimeoutExpired as e:
        raise ImporterError(f"no result within {TIMEOUT} s: {' '.join(cmd[:2])}") from e


def _tail(text: str, lines: int = 2) -> str:
    return " | ".join(ln.strip() for ln in text.strip().splitlines()[-lines:])


@dataclass
class Importer:
    """One importer: its name (the results folder's), the platform it runs binaries of and its
    FMI versions."""

    name: str
    system: str = "linux"  # linux | windows
    fmi: tuple[str, ...] = ("2.0", "3.0")

    def platform(self, fmi: str) -> str:
        return (LINUX if self.system == "linux" else WINDOWS)[fmi]

    def missing(self) -> str | None:
        """Why this importer is not available here (None: it is)."""
        raise NotImplementedError

    def version(self) -> str:
        raise NotImplementedError

    def refuses(self, fmu: Any) -> str | None:
        """Why this importer does not run ``fmu`` (a ``compat.Fmu``; None: it does)."""
        if fmu.fmi not in self.fmi:
            return f"{self.name} reads FMI {' and '.join(self.fmi)} only, this is an FMI {fmu.fmi} FMU"
        return None

    def simulate(self, fmu: Path, in_csv: Path | None, outputs: list[str], out_csv: Path, work: Path) -> str:
        """Run ``fmu`` and write ``out_csv``; the log's last lines (ImporterError: no result)."""
        raise NotImplementedError


# -- the C hosts of ../shared/tools/fmi-hosts ------------------------------------------------

def hosts_dir() -> Path:
    return Path(os.environ.get("FMI_HOSTS_DIR") or cache() / "fmi-hosts") / "bin"


@dataclass
class Fmusim(Importer):
    name: str = "fmusim"

    @property
    def exe(self) -> Path:
        return hosts_dir() / "fmusim"

    def missing(self) -> str | None:
        return None if self.exe.is_file() else (f"fmusim is not built ({self.exe}; .ci/run builds it with "
                                                "../shared/tools/fmi-hosts/build.sh)")

    def version(self) -> str:
        """``fmusim --version``: "fmusim 0.0.39 (x86_64-linux)"."""
        words = _run([str(self.exe), "--version"], Path.cwd()).stdout.split()
        if len(words) < 2:
            raise ImporterError(f"{self.exe} --version printed no version")
        return words[1]

    def simulate(self, fmu, in_csv, outputs, out_csv, work):
        cmd = [str(self.exe), "--interface-type", "cs", "--start-time", repr(START), "--stop-time", repr(STOP),
               "--output-interval", repr(STEP), "--output-file", str(out_csv)]
        r = _run(cmd + (["--input-file", str(in_csv)] if in_csv else []) + [str(fmu)], work)
        if r.returncode != 0 or not out_csv.is_file():
            raise ImporterError(f"exit {r.returncode}: {_tail(r.stdout + r.stderr)}")
        return _tail(r.stdout + r.stderr)


@dataclass
class FmuCheck(Importer):
    """The FMU Compliance Checker; under wine (``system="windows"``) its mingw-w64 build."""

    name: str = "fmuCheck"
    fmi: tuple[str, ...] = ("2.0",)  # FMI Library 2.0.3: FMI 1.0 and 2.0

    @property
    def exe(self) -> Path:
        if self.system == "windows":
            return Path(os.environ.get("FMI_HOSTS_WIN64_DIR") or cache() / "fmi-hosts-win64") / "bin" / \
                "fmuCheck.win64.exe"
        return hosts_dir() / "fmuCheck"

    def _cmd(self) -> list[str]:
        return [*wine_command(), str(self.exe)] if self.system == "windows" else [str(self.exe)]

    def missing(self) -> str | None:
        if self.system == "windows":
            if not shutil.which("wine"):
                return "wine is not installed (apt-get install wine wine64): the win64 binaries cannot run"
            if not self.exe.is_file():
                return (f"fmuCheck for Windows is not built ({self.exe}; .ci/run builds it with "
                        ".ci/build_fmucheck_win64.sh from ../shared/tools/fmi-hosts)")
            return None
        return None if self.exe.is_file() else (f"fmuCheck is not built ({self.exe}; .ci/run builds it with "
                                                "../shared/tools/fmi-hosts/build.sh)")

    def version(self) -> str:
        """``fmuCheck -v``: "FMI compliance checker Test [FMILibrary: Test] ..." for a build from
        source (no release stamp): the word after "checker"; under wine, wine's version after it."""
        r = _run([*self._cmd(), "-v"], Path.cwd(), env=wine_env() if self.system == "windows" else None)
        words = (r.stdout + r.stderr).split()
        if "checker" not in words or words.index("checker") + 1 >= len(words):
            raise ImporterError(f"{self.exe} -v: no version in {_tail(r.stdout + r.stderr)!r}")
        return words[words.index("checker") + 1]

    def simulate(self, fmu, in_csv, outputs, out_csv, work):
        path = windows_path if self.system == "windows" else str
        log = work / "fmucheck.log"
        cmd = [*self._cmd(), "-k", "cs", "-h", repr(STEP), "-s", repr(STOP), "-n", "0", "-l", "3",
               "-o", path(out_csv), "-e", path(log)] + (["-i", path(in_csv)] if in_csv else []) + [path(fmu)]
        r = _run(cmd, work, env=wine_env() if self.system == "windows" else None)
        text = r.stdout + r.stderr + (log.read_text(errors="replace") if log.exists() else "")
        if r.returncode != 0 or not out_csv.is_file():
            raise ImporterError(f"exit {r.returncode}: {_tail(text)}")
        return _tail(text)


def wine_command() -> list[str]:
    return [shutil.which("wine") or "wine"]


def wine_env() -> dict[str, str]:
    """wine in the project's prefix (MWIP_FMI_WINEPREFIX, as tests/test_binaries.py), quiet."""
    prefix = os.environ.get("MWIP_FMI_WINEPREFIX") or str(cache() / "mwip-fmi" / "wine-prefix")
    env = {k: v for k, v in os.environ.items() if k not in ("MWIP_FMI_PYTHON", "PYTHONHOME", "PYTHONPATH")}
    env.update(WINEPREFIX=prefix, WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    return env


def windows_path(p: Path) -> str:
    return "Z:" + str(Path(p).resolve()).replace("/", "\\")


def wine_version() -> str:
    """``wine --version``: "wine-8.0 (Debian 8.0~repack-4)"."""
    return _tail(_run([*wine_command(), "--version"], Path.cwd()).stdout, 1)


# -- the hosts with a Python API: a driver script run in the host's own Python -----------------

DRIVER_HEAD = r"""
import csv, sys
fmu, inp, out, start, stop, h = sys.argv[1], sys.argv[2], sys.argv[3], *map(float, sys.argv[4:7])
outs = sys.argv[7].split(",")
names, table = ["time"], []  # the input file: its names (unquoted) and rows
if inp != "-":
    with open(inp, newline="") as f:
        rows = list(csv.reader(f))
    names, table = [n.strip().strip('"') for n in rows[0]], [[float(x) for x in r] for r in rows[1:] if r]


def write_result(rows):
    with open(out, "w") as f:
        f.write(",".join(f'"{x}"' for x in ["time"] + outs) + "\n")
        for r in rows:
            f.write(",".join(repr(x) for x in r) + "\n")
"""
"""What every driver starts with: its arguments (FMU, input file or "-", result file, start, stop,
step, outputs), the input table, and the writer of the Cross-Check CSV."""

OMS_DRIVER = r"""
from OMSimulator import SSP, CRef
model = SSP()
model.addResource(fmu, new_name="resources/model.fmu")
model.addComponent(CRef("default", "model"), "resources/model.fmu")
if table:  # the input file as a table component (a CSV without quotes), one connection per column
    # its table is out of range at its last time: one more row, the last held, one step after it
    rows = table + [[table[-1][0] + h] + table[-1][1:]]
    with open("input.csv", "w") as f:
        f.write("\n".join(",".join(map(repr, r)) if k else ",".join(r) for k, r in enumerate([names] + rows)) + "\n")
    model.addResource("input.csv", new_name="resources/input.csv")
    model.addComponent(CRef("default", "input"), "resources/input.csv")
    for name in names[1:]:
        model.addConnection(CRef("default", "input", name), CRef("default", "model", name))
im = model.instantiate()
im.setResultFile("oms.csv")
im.setStartTime(start)
im.setStopTime(stop + h)  # one step more: the stop time gets both its rows too (the extra one is cut)
im.setFixedStepSize(h)
im.setLoggingInterval(h)
im.initialize()
im.simulate()
im.terminate()
im.delete()
# two rows per communication point: after the step, then after the next inputs are set.  The
# first of each time, as fmpy and fmusim record (a direct-feedthrough output before its new inputs)
with open("oms.csv", newline="") as f:
    rows = list(csv.reader(f))
head = [c.strip().strip('"') for c in rows[0]]
col = {c[len("default.model."):]: i for i, c in enumerate(head) if c.startswith("default.model.")}
missing = [o for o in outs if o not in col]
if missing:
    sys.exit(f"OMSimulator's result has no {missing}")
data = [[float(x) for x in r] for r in rows[1:] if r and float(r[0]) <= stop + h / 2]
keep = [r for k, r in enumerate(data) if k == 0 or data[k - 1][0] != r[0]]
write_result([[r[0]] + [r[col[o]] for o in outs] for r in keep])
print("OMS-DONE", len(keep))
"""

ECOS_DRIVER = r"""
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
EcosLib.set_log_level("warn")
ss = EcosSimulationStructure()
ss.add_model("model", fmu)
sim = EcosSimulation(structure=ss, step_size=h)
def feed(k):
    for j, name in enumerate(names[1:], 1):
        sim.set_real("model::" + name, table[min(k, len(table) - 1)][j])
n = int(round((stop - start) / h))
if table:
    feed(0)
sim.init(start_time=start)
res = []
def rec(k):
    res.append([start + k * h] + [sim.get_real("model::" + o) for o in outs])
rec(0)
for k in range(n):
    if table:
        feed(k)
    sim.step(1)
    rec(k + 1)
sim.terminate()
sim.free()
ss.free()
write_result(res)
print("ECOS-DONE", len(res))
"""

LIBCOSIM_DRIVER = r"""
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.WARNING)
ns, n = int(round(h * 1e9)), int(round((stop - start) / h))
ex = CosimExecution.from_step_size(step_size=ns)
idx = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="model"))
vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
ins, orefs = [vr[x] for x in names[1:]], [vr[o] for o in outs]
obs = CosimObserver.create_time_series(buffer_size=n + 16)
ex.add_observer(obs)
man = CosimManipulator.create_override()
ex.add_manipulator(man)
for r in orefs:
    obs.start_time_series(idx, r, CosimVariableType.REAL)
for r, v in zip(ins, table[0][1:] if table else []):
    ex.real_initial_value(idx, r, v)
# the observer hands out a step's sample only a step later (and a sample_count of m gives m - 1
# samples): step on, the inputs held at their last row, until the samples reach the stop time
k = 0
while True:
    if ins:
        man.slave_real_values(idx, ins, table[min(k, len(table) - 1)][1:])
    if not ex.step():
        sys.exit(f"libcosim: step {k} failed")
    k += 1
    t = obs.time_series_real_samples(idx, orefs[0], from_step=0, sample_count=n + 2)[0][:n + 1]
    if len(t) == n + 1 or k > n + 8:
        break
cols = [list(obs.time_series_real_samples(idx, r, from_step=0, sample_count=n + 2)[2])[:n + 1] for r in orefs]
if len(t) != n + 1:
    sys.exit(f"libcosim: {len(t)} samples after {k} steps, not {n + 1}")
write_result([[start + t[i] * 1e-9] + [c[i] for c in cols] for i in range(n + 1)])
print("LIBCOSIM-DONE", n + 1, k)
"""


@dataclass
class Driven(Importer):
    """A host driven through its Python API by a driver script in the host's own Python."""

    python: str = ""
    driver: str = ""
    version_code: str = ""
    done: str = ""
    error: str = ""  # what the host's log says on an error it does not exit for (OMSimulator: "error:")

    def _python(self) -> Path:
        return Path(self.python)

    def missing(self) -> str | None:
        return None if self._python().is_file() else f"{self.name} is not installed ({self._python()})"

    def version(self) -> str:
        r = _run([str(self._python()), "-c", self.version_code], Path.cwd())
        if r.returncode != 0 or not r.stdout.strip():
            raise ImporterError(f"{self.name}: no version: {_tail(r.stdout + r.stderr)}")
        return r.stdout.strip()

    def simulate(self, fmu, in_csv, outputs, out_csv, work):
        script = work / f"{self.name}_driver.py"
        script.write_text(DRIVER_HEAD + self.driver)
        r = _run([str(self._python()), str(script), str(fmu.resolve()), str(in_csv.resolve()) if in_csv else "-",
                  str(out_csv.resolve()), repr(START), repr(STOP), repr(STEP), ",".join(outputs)], work)
        log = r.stdout + r.stderr
        if r.returncode != 0 or self.done not in r.stdout or not out_csv.is_file():
            raise ImporterError(f"exit {r.returncode}: {_tail(log)}")
        if self.error and self.error in log:
            raise ImporterError(" | ".join(ln.strip() for ln in log.splitlines() if self.error in ln)[:500])
        return _tail(log)


def omsimulator() -> Driven:
    return Driven("OMSimulator", python=str(cache() / "omsimulator" / "bin" / "omspython"), driver=OMS_DRIVER,
                  done="OMS-DONE", error="error:",
                  # "OMSimulator v3.0.0-114-gacb56d9-linux": the version without the platform
                  version_code="from OMSimulator import Capi; print(Capi.getVersion().split()[-1]"
                               ".removesuffix('-linux'))")


def ecos() -> Driven:
    return Driven("Ecos", python=str(cache() / "ecos" / "bin" / "python"), driver=ECOS_DRIVER, done="ECOS-DONE",
                  version_code="from ecospy import EcosLib; print(str(EcosLib.version()).lstrip('v'))")


@dataclass
class Libcosim(Driven):
    """libcosim through libcosimpy, in this Python (the test extra installs it)."""

    def refuses(self, fmu):
        if fmu.fmi != "2.0":  # measured with libcosimpy 0.0.6: exit -11 (SIGSEGV) in add_local_slave
            return ("libcosim (FMI Library) loads FMI 1.0 and 2.0 FMUs: an FMI 3.0 FMU ends its process with "
                    "a segmentation fault (libcosim 0.11.2)")
        return None

    def missing(self) -> str | None:
        if importlib.util.find_spec("libcosimpy") is None:
            return "libcosimpy is not installed in this Python (pip install libcosimpy, or the test extra)"
        return None


def libcosim() -> Libcosim:
    # libcosim's own version (cosim_libcosim_version), not the wrapper's (libcosimpy 0.0.6)
    code = ("from ctypes import Structure, c_int\nfrom libcosimpy._internal import libcosimc\n"
            "class V(Structure):\n    _fields_ = [('major', c_int), ('minor', c_int), ('patch', c_int)]\n"
            "f = libcosimc().cosim_libcosim_version\nf.restype = V\nv = f()\nprint(f'{v.major}.{v.minor}.{v.patch}')")
    return Libcosim("libcosim", fmi=("2.0",), python=sys.executable, driver=LIBCOSIM_DRIVER, done="LIBCOSIM-DONE",
                    version_code=code)


def all_importers() -> list[Importer]:
    """Every importer compat knows, available here or not (fmpy, the reference, apart)."""
    return [Fmusim(), FmuCheck(), omsimulator(), ecos(), libcosim(), FmuCheck(system="windows")]


def label(imp: Importer) -> str:
    """The importer's name in tables: under wine for the Windows ones."""
    return f"{imp.name} (win64, wine)" if imp.system == "windows" else imp.name


def scratch() -> tempfile.TemporaryDirectory:
    return tempfile.TemporaryDirectory(prefix="mwip_compat_")
