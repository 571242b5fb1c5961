#!/usr/bin/env python3
"""Other people's FMUs, run by our master and compared with their references (issue 34).

Two sources, each cached outside the repository (no third-party binary is ever committed):

* the Reference-FMUs 0.0.39, built here with cmake from ``../shared/tools/fmi-hosts/`` (the
  archive has no stored results: their references are fmpy's and fmusim's runs);
* the FMUs exported by MapleSim (``Maplesoft-fmigroup/MapleSim_FMI`` on GitHub, at the pinned
  :data:`MAPLESIM_COMMIT`), with x86_64-linux binaries and the vendor's reference CSVs.

Each case runs in our master (``mwip_fmi.cosim.single.run_fmu``), in fmpy's ``simulate_fmu`` (and
fmusim, for the Reference-FMUs) with the same start, stop, step and input, and is compared with
every reference it has.  A case the master cannot run is a refusal with the master's message.
The Reference-FMUs offer both interfaces: each is also a Model Exchange case, a copy whose
modelDescription offers only Model Exchange (:func:`model_exchange_only`), integrated by fmpy's CVODE
at :data:`ME_TOL` in our run, fmpy's and fmusim's.

    python tests/third_party.py build              # the Reference-FMUs into the cache (skipped when there)
    python tests/third_party.py maplesim CLONE     # MapleSim's FMUs from a clone (or its bare git dir)
    python tests/third_party.py table              # run every case, rewrite the table in docs/third-party.md

The cache is ``$XDG_CACHE_HOME/mwip-fmi`` (default ``~/.cache/mwip-fmi``); ``MWIP_FMI_MAPLESIM``
may name a clone of MapleSim_FMI instead of the ``maplesim`` step.
"""
from __future__ import annotations

import contextlib
import fcntl
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy only where results are compared: `build` runs with a bare python3 (.ci/run)
    import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mwip-fmi"
RF_VERSION = "0.0.39"
RF_TAR = Path(os.environ.get("MWIP_FMI_REFERENCE_FMUS_TAR")
              or ROOT.parent / "shared" / "tools" / "fmi-hosts" / f"reference-fmus-{RF_VERSION}.tar.gz")
RF_DIR = CACHE / f"reference-fmus-{RF_VERSION}"
MAPLESIM_REPO = "https://github.com/Maplesoft-fmigroup/MapleSim_FMI"
MAPLESIM_COMMIT = "898346f1a3b6d6531a83eca036e6bf3414f46d87"  # "Merge pull request #7 (MapleSim2024_Update)"
MAPLESIM_DIR = CACHE / f"maplesim-fmi-{MAPLESIM_COMMIT[:12]}"
MAPLESIM_HOW = (f"MapleSim's FMUs are not in the cache ({MAPLESIM_DIR.name}): `git clone {MAPLESIM_REPO}` "
                f"(commit {MAPLESIM_COMMIT[:12]}), then `python tests/third_party.py maplesim CLONE` or set "
                "MWIP_FMI_MAPLESIM=CLONE")
DOC = ROOT / "docs" / "third-party.md"
TABLE = re.compile(r"(<!-- third-party table: python tests/third_party.py table -->\n)(.*?)(<!-- /third-party table -->)",
                   re.S)

ME_TOL = 1e-8
"""CVODE's relative tolerance for the Model Exchange runs (ours, fmpy's and fmusim's)."""
ME_FMUSIM_TOL = 1e-5
"""Our Model Exchange run (fmpy's CVODE) against fmusim's (its own CVODE driver, other step control, both at
:data:`ME_TOL`) at the communication points: each solver's error is about its tolerance times the growth
of the model's errors, so the two differ by more than the last bits but far less than a wrong event or a
one-step shift (1e-2 of the range and more)."""
ME_VENDOR_FACTOR = 100
"""A vendor's Model Exchange CSV is a variable-step solution at some relative tolerance r (its _ref.opt's
RelTol, or the --tolerance of its ReadMe's command): its own error is about r times the growth of the
model's errors, ours (at :data:`ME_TOL`) far smaller; the limit is 100 r (1e-3 for MapleSim's 1e-5).  A CSV
of no stated tolerance is held to :data:`VENDOR_TOL`."""
FMPY_TOL = 1e-12
"""Our master against fmpy's simulate_fmu (and fmusim) on the same FMU: the same FMI calls with the same
arguments, so the same numbers up to the last bits (relative to the signal's largest magnitude)."""
VENDOR_TOL = 1e-6
"""Our master against the vendor's reference CSV: the same FMU and steps on another machine and build of
the importer (the MapleSim references were written by MapleSim itself, RelTol 0 in their _ref.opt)."""

DEVIATIONS = {
    "MapleSim-2023-2.0-CS-CoupledClutches": (
        "vendor", "its CSV starts the input step of t = 0.9 s one step later than fmpy and our master do (the "
        "CSV holds the numbers of the 2024 release's)"),
    "MapleSim-2023-2.0-CS-Rectifier": (
        "vendor", "our master and fmpy agree to 4e-14, the CSV is 5e-4 of the signal's magnitude away (the 2024 "
        "release's CSV of the same model is met to 1e-13)"),
    "MapleSim-2024-2.0-CS-CoupledClutches": (
        "fmpy", "this FMU's result depends on the order of calls at the input step: our master reads the outputs "
        "after setting the inputs (its exchange), fmpy before; ours is the vendor's CSV to 1e-15"),
    "MapleSim-2025-3.0-CS-CoupledClutches3": (
        "fmpy", "as the 2024 release's FMI 2.0 CoupledClutches: the result depends on the order of calls at the input "
        "step of t = 0.9 s, where our master sets the input before it reads the outputs, fmpy and fmusim after (and "
        "agree with each other); this release ships no CSV to say which the vendor meant"),
    "MapleSim-2024-2.0-ME-CoupledClutches": (
        "vendor", "the CSV is the run of its ReadMe's command, fmusim with its default solver (forward Euler at the "
        "output interval: reproduced here bit for bit), not a converged solution; ours is CVODE at rtol 1e-8, "
        "fmpy's numbers"),
}
"""Cases measured beyond a limit, with the reference they miss and why (tests/test_third_party.py checks
that each still misses it and meets every other one, so the list stays true)."""


# --- the Reference-FMUs ------------------------------------------------------------------------
@contextlib.contextmanager
def _locked(path: Path):
    """One builder at a time (pytest-xdist workers), the others wait and find the result."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def reference_fmus() -> dict[str, list[Path]]:
    """The built Reference-FMUs by FMI version ("2.0", "3.0"), building them first if needed.

    Raises ``FileNotFoundError`` (with what to do) when the source archive or cmake is missing."""
    done = RF_DIR / "DONE"
    if not done.is_file():
        with _locked(CACHE / f"reference-fmus-{RF_VERSION}.lock"):
            if not done.is_file():
                _build_reference_fmus()
    return {v: sorted((RF_DIR / f"fmi{v[0]}").glob("*.fmu")) for v in ("2.0", "3.0")}


def _build_reference_fmus() -> None:
    cmake = shutil.which("cmake")
    if not RF_TAR.is_file():
        raise FileNotFoundError(f"the Reference-FMUs source {RF_TAR.name} is not in ../shared/tools/fmi-hosts/ "
                                "(or MWIP_FMI_REFERENCE_FMUS_TAR)")
    if cmake is None:
        raise FileNotFoundError("cmake is not installed (apt-get install cmake)")
    with tempfile.TemporaryDirectory(prefix="reference-fmus-") as work:
        w = Path(work)
        subprocess.run(["tar", "-xzf", str(RF_TAR), "-C", work], check=True)
        src = w / f"reference-fmus-{RF_VERSION}"
        for major in ("2", "3"):
            out = w / f"fmi{major}"
            # gcc >= 12 warns on Resource/model.c's strncpy bound, and the project builds with -Werror
            _quiet([cmake, "-S", str(src), "-B", str(w / f"build{major}"), f"-DFMI_VERSION={major}",
                    "-DCMAKE_BUILD_TYPE=Release", "-DCMAKE_C_FLAGS=-Wno-error=stringop-truncation",
                    f"-DCMAKE_INSTALL_PREFIX={out}"])
            _quiet([cmake, "--build", str(w / f"build{major}"), "-j", str(os.cpu_count() or 2)])
            _quiet([cmake, "--install", str(w / f"build{major}")])
        tmp = RF_DIR.with_name(RF_DIR.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for major in ("2", "3"):
            shutil.copytree(w / f"fmi{major}", tmp / f"fmi{major}")
        (tmp / "DONE").write_text(f"Reference-FMUs {RF_VERSION} from {RF_TAR.name}\n")
        shutil.rmtree(RF_DIR, ignore_errors=True)
        tmp.rename(RF_DIR)


def _quiet(cmd: list[str]) -> None:
    """Run a build step; on failure raise with the last lines of its output."""
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        tail = "\n".join((p.stdout + p.stderr).splitlines()[-20:])
        raise RuntimeError(f"{' '.join(cmd[:3])} ... failed (exit {p.returncode}):\n{tail}")


# --- MapleSim's FMUs ----------------------------------------------------------------------------
def fetch_maplesim(clone: Path) -> Path:
    """Copy the files of MapleSim_FMI at :data:`MAPLESIM_COMMIT` from ``clone`` (a work tree or a bare
    git dir) into the cache; a file the clone lacks (a partial snapshot) is left out."""
    git = ["git", "--git-dir", str(clone if (clone / "objects").is_dir() else clone / ".git")]
    full = subprocess.run(git + ["rev-parse", "--verify", f"{MAPLESIM_COMMIT}^{{commit}}"], capture_output=True,
                          text=True)
    if full.returncode:
        raise FileNotFoundError(f"{clone} has no commit {MAPLESIM_COMMIT} of {MAPLESIM_REPO}: {full.stderr.strip()}")
    names = subprocess.run(git + ["ls-tree", "-r", "--name-only", MAPLESIM_COMMIT], capture_output=True, text=True,
                           check=True).stdout.split("\n")
    tmp = MAPLESIM_DIR.with_name(MAPLESIM_DIR.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    missing = []
    for name in (n for n in names if n.startswith("MapleSim_")):
        blob = subprocess.run(git + ["show", f"{MAPLESIM_COMMIT}:{name}"], capture_output=True)
        if blob.returncode:
            missing.append(name)
            continue
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_bytes(blob.stdout)
    (tmp / "COMMIT").write_text(full.stdout.strip() + "\n" + "".join(f"missing {m}\n" for m in missing))
    shutil.rmtree(MAPLESIM_DIR, ignore_errors=True)
    tmp.rename(MAPLESIM_DIR)
    return MAPLESIM_DIR


def maplesim_dir() -> Path | None:
    """The cached MapleSim files (fetched from ``MWIP_FMI_MAPLESIM`` first if that is set), or None."""
    if not (MAPLESIM_DIR / "COMMIT").is_file() and os.environ.get("MWIP_FMI_MAPLESIM"):
        with _locked(CACHE / "maplesim-fmi.lock"):
            if not (MAPLESIM_DIR / "COMMIT").is_file():
                fetch_maplesim(Path(os.environ["MWIP_FMI_MAPLESIM"]))
    return MAPLESIM_DIR if (MAPLESIM_DIR / "COMMIT").is_file() else None


# --- the cases ---------------------------------------------------------------------------------
@dataclass
class Case:
    """One FMU of the set, with what its vendor ships beside it."""

    source: str  # "Reference-FMUs 0.0.39", "MapleSim 2023"
    name: str  # "BouncingBall"
    fmi: str  # "2.0" / "3.0"
    fmu: Path
    ref: Path | None = None  # the vendor's reference CSV
    inputs: Path | None = None  # *_in.csv
    opt: dict[str, float] = field(default_factory=dict)  # *_ref.opt: StartTime, StopTime, StepSize, RelTol
    kind: str = ""  # "CS" / "ME": the folder the vendor put it in
    ref_tol: float | None = None  # the relative tolerance the vendor's CSV was computed with (ME: _ref.opt, ReadMe)

    @property
    def id(self) -> str:
        return f"{self.source.split()[0]}-{self.source.split()[-1]}-{self.fmi}-{self.kind}-{self.name}"


def reference_cases() -> list[Case]:
    """Each Reference-FMU as co-simulation, and (those that offer it) as Model Exchange: a copy that
    offers only Model Exchange, as an ME-only exporter ships it (the master then integrates it with
    fmpy's CVODE)."""
    fmus = reference_fmus()
    cs = [Case(f"Reference-FMUs {RF_VERSION}", f.stem, v, f, kind="CS") for v, fs in fmus.items() for f in fs]
    me = [Case(f"Reference-FMUs {RF_VERSION}", f.stem, v, g, kind="ME")
          for v, fs in fmus.items() for f in fs if (g := model_exchange_only(f, v)) is not None]
    return cs + me


_ME_DIR: list[Path] = []


def model_exchange_only(fmu: Path, fmi: str) -> Path | None:
    """A copy of ``fmu`` whose modelDescription.xml has no CoSimulation element (None when it offers no
    Model Exchange), in a folder of this process (removed at exit): the same binary, used as Model Exchange."""
    import atexit
    import zipfile

    with zipfile.ZipFile(fmu) as src:
        md = src.read("modelDescription.xml")
        if b"<ModelExchange" not in md:
            return None
        if not _ME_DIR:
            _ME_DIR.append(Path(tempfile.mkdtemp(prefix="reference-fmus-me-")))
            atexit.register(shutil.rmtree, _ME_DIR[0], True)
        dest = _ME_DIR[0] / f"fmi{fmi[0]}" / fmu.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        without = re.sub(rb"<CoSimulation\b[^>]*/>|<CoSimulation\b[^>]*[^/]>.*?</CoSimulation>", b"", md, count=1,
                         flags=re.S)
        with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as out:
            for item in src.infolist():
                out.writestr(item, without if item.filename == "modelDescription.xml" else src.read(item))
    return dest


def maplesim_cases(base: Path) -> list[Case]:
    """Every FMU of the snapshot, with its reference CSV (``X_ref.csv``, ``X.csv`` or ``XCS.csv``: the
    layouts of the three releases), ``X_in.csv`` and ``X_ref.opt``."""
    cases = []
    for fmu in sorted(base.glob("MapleSim_*/FMI_Export/FMI_*/**/*.fmu")):
        parts = fmu.relative_to(base).parts
        release, fmi = parts[0].split("_")[1], parts[2].split("_")[1] + ".0"
        kind = parts[3] if parts[3] in ("CS", "ME") else "CS"
        d, stem = fmu.parent, fmu.stem
        ref = next((p for p in (d / f"{stem}_ref.csv", d / f"{stem}.csv", d / f"{stem}{kind}.csv") if p.is_file()),
                   None)
        opt = {}
        if (d / f"{stem}_ref.opt").is_file():
            for line in (d / f"{stem}_ref.opt").read_text().splitlines():
                key, _, value = line.partition(",")
                if value.strip():
                    opt[key.strip()] = float(value)
        inputs = next(iter(sorted(d.glob("*_in.csv"))), None)
        readme = next(iter(sorted(d.glob("Readme*"))), None)
        said = re.search(r"--tolerance\s+(\S+)", readme.read_text(errors="replace")) if readme else None
        ref_tol = opt.get("RelTol") or (float(said.group(1)) if said else None)
        cases.append(Case(f"MapleSim {release}", stem, fmi, fmu, ref, inputs, opt, kind, ref_tol))
    return cases


# --- running and comparing ---------------------------------------------------------------------
@dataclass
class Outcome:
    """What one case gave: refused (with the master's message) or the errors against each reference."""

    case: Case
    refused: str = ""
    status: str = ""  # our run's status (completed, or error when the FMU asked to stop)
    stop_time: float = math.nan
    errors: dict[str, float] = field(default_factory=dict)  # "fmpy", "fmusim", "vendor" -> max relative error
    outside_band: int = -1  # our samples outside the cross-check band around the vendor's CSV (-1: no CSV)
    notes: list[str] = field(default_factory=list)

    def beyond(self) -> list[str]:
        """The references this case misses (its error above the limit)."""
        me = self.case.kind == "ME"
        vendor = max(VENDOR_TOL, ME_VENDOR_FACTOR * self.case.ref_tol) if me and self.case.ref_tol else VENDOR_TOL
        limits = {"fmpy": FMPY_TOL, "fmusim": ME_FMUSIM_TOL if me else FMPY_TOL, "vendor": vendor}
        return [k for k, e in self.errors.items() if not e <= limits[k]]


def experiment(case: Case) -> tuple[float | None, float | None, float | None]:
    """Start, stop and step: the vendor's _ref.opt where it has one, else the FMU's DefaultExperiment."""
    step = case.opt.get("StepSize") or None  # 0 in an ME _ref.opt: the solver's own steps (we take the FMU's)
    return case.opt.get("StartTime"), case.opt.get("StopTime"), step


def run_case(case: Case, fmusim: Path | None = None) -> Outcome:
    """Run ``case`` in our master, then in fmpy (and fmusim), and compare."""
    from mwip_fmi.cosim.errors import CosimError
    from mwip_fmi.cosim.single import run_fmu

    start, stop, step = experiment(case)
    me = case.kind == "ME"
    try:
        ours = run_fmu(case.fmu, start=start, stop=stop, step=step, input=case.inputs, progress=False,
                       tolerance=ME_TOL if me else None)
    except CosimError as e:
        return Outcome(case, refused=str(e))
    out = Outcome(case, status=ours.status, stop_time=ours.stop_time)
    s = ours.settings
    comp = next(iter(n.partition(".")[0] for n in s["outputs"]))
    outputs = [n.partition(".")[2] for n in s["outputs"]]
    t = ours["time"]
    mine = {n: ours[f"{comp}.{n}"] for n in outputs}
    other = fmpy_run(case, s["start"], s["stop"], s["step"], outputs, s.get("tolerance"))
    out.errors["fmpy"] = max_error(t, mine, other["time"], other, on_grid=me)
    if fmusim is not None and case.source.startswith("Reference-FMUs"):
        ref = fmusim_run(fmusim, case, s["start"], s["stop"], s["step"], s.get("tolerance"), outputs)
        out.errors["fmusim"] = max_error(t, mine, ref["time"], ref, on_grid=me)
    if case.ref is not None:
        from fmpy.util import read_csv

        ref = read_csv(str(case.ref))
        out.errors["vendor"] = max_error(t, mine, ref[ref.dtype.names[0]], ref)
        out.outside_band = outside_band(t, mine, ref)
    if ours.status != "completed":
        out.notes.append(f"stops at t = {ours.stop_time:g} s as the FMU asks (fmpy too)")
    if me:
        out.notes.append(f"Model Exchange: fmpy's CVODE, rtol {ours.settings['tolerance']:g}")
    return out


def fmpy_run(case: Case, start: float, stop: float, step: float, outputs: list[str],
             tolerance: float | None = None) -> np.ndarray:
    """fmpy's own simulate_fmu of the case, with our start, stop, step, input (and for Model Exchange, the
    tolerance; the rows on the communication points only, as ours)."""
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    me = case.kind == "ME"
    return simulate_fmu(str(case.fmu), start_time=start, stop_time=stop, output_interval=step,
                        fmi_type="ModelExchange" if me else "CoSimulation",
                        relative_tolerance=tolerance if me else None, record_events=not me,
                        input=read_csv(str(case.inputs)) if case.inputs else None, output=outputs)


def fmusim_run(fmusim: Path, case: Case, start: float, stop: float, step: float,
               tolerance: float | None = None, outputs: list[str] = ()) -> np.ndarray:
    """fmusim (Reference-FMUs 0.0.39) on the case with our start, stop and step: co-simulation, or for a
    Model Exchange case ``--interface-type me`` with its CVODE at ``tolerance``."""
    from fmpy.util import read_csv

    me = ["--interface-type", "me", "--solver", "cvode", "--tolerance", repr(tolerance)] if case.kind == "ME" else \
        ["--interface-type", "cs"]
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / "out.csv"
        record = [x for n in outputs for x in ("--output-variable", n)]  # ours only (no String column to parse)
        subprocess.run([str(fmusim), *me, "--start-time", repr(start), "--stop-time", repr(stop),
                        "--output-interval", repr(step), *record, "--output-file", str(csv), str(case.fmu)],
                       check=True, capture_output=True, timeout=120)
        return read_csv(str(csv))


def max_error(t: np.ndarray, mine: dict[str, np.ndarray], t_ref: np.ndarray, ref: np.ndarray,
              on_grid: bool = False) -> float:
    """The largest difference of any output over the reference's times (inside our run), relative to
    that output's largest magnitude in the reference; an output the reference lacks is skipped.

    ``on_grid``: only at the reference's times that are our communication points, the last row of a
    time given twice (the values after an event there): a variable-step solver's rows at events in
    between are not interpolated across the jump."""
    import numpy as np

    worst = 0.0
    t_ref = np.asarray(t_ref, dtype=np.float64)
    inside = (t_ref >= t[0] - 1e-12) & (t_ref <= t[-1] + 1e-12)
    if on_grid:
        k = np.searchsorted(t, t_ref).clip(0, len(t) - 1)
        inside &= np.isclose(t[k], t_ref, rtol=1e-9, atol=1e-12)
        inside &= np.append(t_ref[1:] != t_ref[:-1], True)
    for name, y in mine.items():
        if name not in ref.dtype.names:
            continue
        y_ref = np.asarray(ref[name], dtype=np.float64)[inside]
        y_at = np.interp(t_ref[inside], t, np.asarray(y, dtype=np.float64))
        scale = max(float(np.max(np.abs(y_ref))) if y_ref.size else 0.0, 1e-300)
        worst = max(worst, float(np.max(np.abs(y_at - y_ref))) / scale if y_ref.size else 0.0)
    return worst


def outside_band(t: np.ndarray, mine: dict[str, np.ndarray], ref: np.ndarray) -> int:
    """Our samples outside the band the FMI cross-check puts around a reference (fmpy's
    ``validate_signal``: 10 % of the signal's range, 20 of 1000 samples wide), over every output."""
    import numpy as np
    from fmpy.util import validate_signal

    t_ref = np.array(ref[ref.dtype.names[0]], dtype=np.float64)
    n = 0
    for name, y in mine.items():
        if name in ref.dtype.names:
            n += int(np.count_nonzero(validate_signal(t, np.asarray(y, dtype=np.float64), t_ref.copy(),
                                                      np.asarray(ref[name], dtype=np.float64))[3]))
    return n


# --- the table in the docs ---------------------------------------------------------------------
def row_result(o: Outcome) -> str:
    """The verdict column: passed / refused: why / FAILED."""
    if o.refused:
        return "refused: " + _why(o.refused)
    beyond = o.beyond()
    known = DEVIATIONS.get(o.case.id)
    if not beyond:
        verdict = "passed"
    elif known is not None and beyond == [known[0]]:
        verdict = f"passed but for {'the vendor CSV' if known[0] == 'vendor' else known[0]}: {known[1]}"
    else:
        verdict = "FAILED against " + ", ".join(beyond)
    return verdict + ("; " + "; ".join(o.notes) if o.notes else "")


def _why(message: str) -> str:
    """The master's refusal without the component prefix (the row names the FMU)."""
    return re.sub(r"^component '[^']*': \S+\.fmu ", "", message).split(" (fmpy integrates")[0]


def table(outcomes: list[Outcome]) -> str:
    """The Markdown table of ``outcomes`` (the errors as measured, the limits of this module)."""
    def err(o: Outcome, key: str) -> str:
        return f"{o.errors[key]:.1e}" if key in o.errors else ("" if o.refused else "-")

    def band(o: Outcome) -> str:
        return "" if o.refused else "-" if o.outside_band < 0 else "yes" if o.outside_band == 0 else \
            f"no ({o.outside_band} samples out)"

    lines = ["| source | FMU | FMI | interface | vs vendor CSV | in the cross-check band | vs fmpy | vs fmusim "
             "| result |", "|---|---|---|---|---|---|---|---|---|"]
    for o in outcomes:
        c = o.case
        lines.append(f"| {c.source} | {c.name} | {c.fmi} | {c.kind} | {err(o, 'vendor')} | {band(o)} | "
                     f"{err(o, 'fmpy')} | {err(o, 'fmusim')} | {row_result(o)} |")
    return "\n".join(lines) + "\n"


def all_cases() -> list[Case]:
    """The Reference-FMUs, and MapleSim's FMUs when they are in the cache."""
    base = maplesim_dir()
    return reference_cases() + (maplesim_cases(base) if base is not None else [])


def fmusim_path() -> Path | None:
    p = Path(os.environ.get("FMI_HOSTS_DIR") or CACHE.parent / "fmi-hosts") / "bin" / "fmusim"
    return p if p.is_file() else None


def write_table() -> str:
    fmusim = fmusim_path()
    if fmusim is None:
        raise SystemExit("fmusim not found (FMI_HOSTS_DIR/bin/fmusim): the table needs its column")
    if maplesim_dir() is None:
        raise SystemExit(MAPLESIM_HOW)
    text = table([run_case(c, fmusim) for c in all_cases()])
    doc = DOC.read_text()
    if not TABLE.search(doc):
        raise SystemExit(f"{DOC.relative_to(ROOT)} has no table markers")
    DOC.write_text(TABLE.sub(lambda m: m.group(1) + text + m.group(3), doc))
    return text


def main(argv: list[str]) -> int:
    if argv[:1] == ["build"]:
        for v, fmus in reference_fmus().items():
            print(f"FMI {v}: {', '.join(f.name for f in fmus)} in {RF_DIR / ('fmi' + v[0])}")
        return 0
    if argv[:1] == ["maplesim"] and len(argv) == 2:
        print(fetch_maplesim(Path(argv[1])))
        return 0
    if argv[:1] == ["table"]:
        print(write_table(), end="")
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main(sys.argv[1:]))
