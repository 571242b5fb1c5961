"""Our FMUs described as FMU vendors describe theirs: ``mwip-fmi compat OUT/`` (issue 34.4).

For every FMU of a build, in the layout of the FMI Cross-Check rules (4.1, 9.1.4-9.2.4; checked by
``python -m fmpy.cross_check.validate_vendor_repo``):

- ``fmus/<fmi>/cs/<platform>/mwip-fmi/<version>/<Model>/``: the FMU, ``<Model>_ref.csv`` (fmpy's run
  of the FMU itself), ``<Model>_in.csv`` (its inputs), ``<Model>_ref.opt`` and a ``ReadMe.md`` that
  lists the importers it ran in; once for its Linux binary (linux64 / x86_64-linux) and once for
  its win64 one (win64 / x86_64-windows, the same reference);
- ``results/<fmi>/cs/<platform>/<importer>/<version>/mwip-fmi/<version>/<Model>/``: each importer's
  ``<Model>_out.csv``, ``passed``, ``failed`` or ``rejected`` (not run, the ReadMe.md says why);
- ``compatibility.md``: the table of every FMU and importer, and the importers not available here
  with the reason.

The importers are those of :mod:`.importers` found on this machine (fmpy, the reference, always);
each version is read from the tool itself.  The pythonfmu and the standalone families share model
names, so the standalone and loop FMUs are filed under the version ``<version>-standalone``.

The experiment: 1 s at h = 1 ms from the FMU's start values; an input is fed from the closed LQR
loop (``plant_lqr``: the torque the plant gets, the measurements the controller gets), or held at
its start value.  The plant alone is unstable: with the loop's torque it follows the loop's
trajectory for the second recorded, where it stays upright.
"""
from __future__ import annotations

import platform
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from importlib.metadata import version
from typing import Any

import numpy as np

from . import importers
from .importers import START, STEP, STOP

TOOL = "mwip-fmi"
__version__ = version(TOOL)  # the installed distribution's (not mwip_fmi.__version__: a layer above)
REL_TOL = 1e-4  # fixed step: only for the rules' required field (and fmpy's tolerance argument)
DIFF_TOL = 1e-8
"""An importer's result passes when every signal is within this of the reference, relative to the
signal's largest magnitude (at least 1), besides fmpy's band (which lets 10 % of the samples out).
Every importer runs the same fixed-step loop as fmpy for one FMU, so what remains is rounding:
OMSimulator's CSV has 12 significant digits; fmuCheck's and Ecos' times and inputs differ in the
last bits (measured: about 2e-10 at most, docs/compat.md).  A step's shift of the inputs is 1e-3."""
MAX_SIGNALS = 10  # "limit the file to at most 10 of the important variables" (rules 9.1.4)


@dataclass
class Fmu:
    path: Path
    family: str  # pythonfmu | standalone | loop
    fmi: str

    @property
    def model(self) -> str:
        return self.path.stem

    @property
    def version(self) -> str:
        return __version__ if self.family == "pythonfmu" else f"{__version__}-standalone"

    @property
    def platform(self) -> str:
        return ("linux64" if self.fmi == "2.0" else "x86_64-linux") if platform.system() == "Linux" else \
            platform.system().lower()


@dataclass
class Outcome:
    importer: str
    version: str
    passed: bool
    detail: str
    out_csv: Path | None = None
    status: str = "passed"  # passed | failed | rejected (not run: the detail says why)
    difference: float | None = None  # the largest relative difference from the reference


@dataclass
class Entry:
    fmu: Fmu
    folder: Path  # the linux64 / x86_64-linux folder
    outcomes: list[Outcome] = field(default_factory=list)
    folders: dict[str, Path] = field(default_factory=dict)  # {"linux": ..., "windows": ...}


def shipped(build: Path) -> list[Fmu]:
    """Every FMU a build holds: pythonfmu, standalone and loop, FMI 2.0 and 3.0."""
    from ..fmu.build import fmu_dir
    from ..fmu.loop import loop_dir
    from ..fmu.standalone import standalone_dir

    out = []
    for fmi in ("2.0", "3.0"):
        for family, folder in (("pythonfmu", fmu_dir(build, fmi)), ("standalone", standalone_dir(build, fmi)),
                               ("loop", loop_dir(build, fmi))):
            out += [Fmu(p, family, fmi) for p in sorted(folder.glob("*.fmu"))]
    return [f for f in out if co_simulation(f.path)]


def co_simulation(path: Path) -> bool:
    """Whether an FMU has a co-simulation interface (the tree is the ``cs`` one: the Model Exchange
    plant, MwipPlantME, is not in it)."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return b"<CoSimulation" in z.read("modelDescription.xml")


def closed_loop(build: Path) -> Any:
    """The LQR loop's first second: the signals that feed a lone FMU's inputs."""
    from ..cosim import run
    from ..fmu.build import ssp_path

    return run(ssp_path("plant_lqr", build), stop=STOP, step=STEP, progress=False)


def inputs_for(md: Any, loop: Any) -> tuple[np.ndarray | None, list[str]]:
    """The ``_in.csv`` of an FMU: each continuous input from the loop (``plant.<name>`` or
    ``controller.<name>``), else held at its start value; and what fed each input."""
    names = [v for v in md.modelVariables if v.causality == "input"]
    if not names:
        return None, []
    cols, said = {"time": loop["time"]}, []
    for v in names:
        src = next((c for c in (f"plant.{v.name}", f"controller.{v.name}", v.name) if c in loop.names), None)
        cols[v.name] = loop[src] if src else np.full(len(loop["time"]), float(v.start or 0.0))
        said.append(f"`{v.name}`: " + (f"the loop's `{src}`" if src else f"held at its start value {v.start}"))
    data = np.zeros(len(loop["time"]), dtype=[(k, np.float64) for k in cols])
    for k, values in cols.items():
        data[k] = values
    return data, said


def write_csv(path: Path, data: np.ndarray) -> None:
    """A CSV as the rules' Appendix B says: names quoted, numbers as C literals (repr), no comments."""
    with path.open("w", newline="") as f:
        f.write(",".join(f'"{n}"' for n in data.dtype.names) + "\n")
        for row in data:
            f.write(",".join(repr(float(x)) for x in row) + "\n")


def reference(fmu: Fmu, inputs: np.ndarray | None, outputs: list[str]) -> np.ndarray:
    """fmpy's co-simulation run of the FMU: the reference result."""
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu.path), start_time=START, stop_time=STOP, step_size=STEP, output_interval=STEP,
                        relative_tolerance=REL_TOL, fmi_type="CoSimulation", input=inputs, output=outputs)


def judge(out_csv: Path, ref: np.ndarray) -> tuple[bool, str]:
    """Passed: fmpy's cross-check test (``fmpy.cross_check.validate_result``, an epsilon band
    around the reference) and every signal within :data:`DIFF_TOL` of its reference, relative to
    the signal's largest magnitude (at least 1).  The detail names the largest difference."""
    ok, detail, _ = compare(out_csv, ref)
    return ok, detail


def compare(out_csv: Path, ref: np.ndarray) -> tuple[bool, str, float | None]:
    """:func:`judge`, and the largest relative difference (None: no result to compare)."""
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import read_csv

    try:
        res = read_csv(str(out_csv))
    except Exception as e:  # a file the importer wrote but fmpy cannot read
        return False, f"its result file cannot be read: {e}", None
    problem = validate_result(result=res, reference=ref, t_start=START, t_stop=STOP)
    worst, where = 0.0, ""
    for n in ref.dtype.names[1:]:
        if n in res.dtype.names:
            y = np.interp(ref["time"], res["time"], res[n])
            d = float(np.max(np.abs(y - ref[n])) / max(1.0, float(np.max(np.abs(ref[n])))))
            if d > worst or not where:
                worst, where = d, n
    if problem is None and worst > DIFF_TOL:
        problem = f'"{where}" differs from the reference by {worst:.3g} (relative), more than {DIFF_TOL:g}'
    return (problem is None, problem or f"largest relative difference from the reference {worst:.3g} ({where})",
            worst)


def platforms(fmu: Fmu) -> dict[str, str]:
    """The tree's platform folders for ``fmu``: {"linux": linux64 / x86_64-linux} and, if it
    carries a win64 binary, {"windows": win64 / x86_64-windows}."""
    from ..cosim.binaries import binary_kinds

    out = {"linux": fmu.platform}
    if binary_kinds(fmu.path)["win64"] != "none":
        out["windows"] = importers.WINDOWS[fmu.fmi]
    return out


def refusal(imp: importers.Importer, fmu: Fmu) -> str | None:
    """Why ``imp`` does not run ``fmu``: its own reason, or (under wine) a win64 binary that needs
    a Windows Python."""
    from ..cosim.binaries import binary_kinds, is_standalone

    why = imp.refuses(fmu)
    if why is None and imp.system == "windows":
        kind = binary_kinds(fmu.path)["win64"]
        if not is_standalone(kind):
            why = (f"its win64 binary ({kind}) runs the FMU's Python slave in a Windows CPython 3 (py launcher, "
                   "PATH or the registry; see docs/IMPORT_GUIDE.md); the wine prefix has none, so "
                   "instantiation fails (tests/test_binaries.py checks that message)")
    return why


@dataclass
class Available:
    """The importers of a run: those found, with the version each printed, and those not, with why."""

    found: list[tuple[importers.Importer, str]]
    missing: list[tuple[importers.Importer, str]]


def find_importers(chosen: list[importers.Importer] | None = None) -> Available:
    found, missing = [], []
    for imp in chosen if chosen is not None else importers.all_importers():
        why = imp.missing()
        if why is None:
            try:
                found.append((imp, imp.version()))
            except importers.ImporterError as e:
                missing.append((imp, f"it does not say its version: {e}"))
        else:
            missing.append((imp, why))
    return Available(found, missing)


def run_importer(imp: importers.Importer, version_: str, fmu: Fmu, platform_: str, out: Path,
                 in_csv: Path | None, outputs: list[str], ref: np.ndarray) -> Outcome:
    """One importer on one FMU, filed in ``results/``: ``<Model>_out.csv``, ``passed``, ``failed`` or
    ``rejected``, and a ReadMe.md that says what was run and the outcome's reason."""
    res_dir = (out / "results" / fmu.fmi / "cs" / platform_ / imp.name / version_ / TOOL / fmu.version
               / fmu.model)
    res_dir.mkdir(parents=True, exist_ok=True)
    out_csv = res_dir / f"{fmu.model}_out.csv"
    why = refusal(imp, fmu)
    if why is not None:
        outcome = Outcome(importers.label(imp), version_, False, why, status="rejected")
    else:
        with importers.scratch() as work:
            try:
                imp.simulate(fmu.path, in_csv, outputs, out_csv, Path(work))
                ok, detail, worst = compare(out_csv, ref)
            except importers.ImporterError as e:
                ok, detail, worst = False, f"did not run: {e}", None
        outcome = Outcome(importers.label(imp), version_, ok, detail, out_csv if out_csv.exists() else None,
                          status="passed" if ok else "failed", difference=worst)
    for name in ("passed", "failed", "rejected"):
        (res_dir / name).unlink(missing_ok=True)
    (res_dir / outcome.status).write_text("")
    how = {"linux": "", "windows": f" under {importers.wine_version()}"}[imp.system]
    (res_dir / "ReadMe.md").write_text(
        f"# {fmu.model}.fmu ({TOOL} {fmu.version}) in {imp.name} {version_}{how}\n\n"
        f"{STOP:g} s from the FMU's start values at a communication step of {STEP:g} s, its inputs from "
        f"`{fmu.model}_in.csv` at every communication point ({DIFF_TOL:g} relative to each signal's largest "
        f"magnitude, and fmpy's epsilon band, against `{fmu.model}_ref.csv`).\n\n"
        f"Result: **{outcome.status}**: {outcome.detail}\n")
    return outcome


def write_tree(out: Path, build: Path, fmus: list[Fmu] | None = None, with_hosts: bool = True,
               chosen: list[importers.Importer] | None = None) -> list[Entry]:
    """Write the compatibility tree of ``fmus`` (default: every FMU of ``build``) into ``out``, run
    in every importer found here (``chosen``: these only; ``with_hosts=False``: fmpy alone)."""
    import fmpy
    from fmpy import read_model_description

    loop = closed_loop(build)
    avail = find_importers(chosen if with_hosts else [])
    entries = []
    for fmu in fmus if fmus is not None else shipped(build):
        md = read_model_description(str(fmu.path), validate=True)
        inputs, fed = inputs_for(md, loop)
        outputs = [v.name for v in md.modelVariables if v.causality == "output"
                   and v.type in ("Real", "Float64")][:MAX_SIGNALS]
        ref = reference(fmu, inputs, outputs)
        folders = {}
        for system, platform_ in platforms(fmu).items():
            folder = out / "fmus" / fmu.fmi / "cs" / platform_ / TOOL / fmu.version / fmu.model
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(fmu.path, folder / f"{fmu.model}.fmu")
            if inputs is not None:
                write_csv(folder / f"{fmu.model}_in.csv", inputs)
            write_csv(folder / f"{fmu.model}_ref.csv", ref)
            (folder / f"{fmu.model}_ref.opt").write_text(
                # no SolverType line: fmpy's reader (fmpy.util.read_ref_opt_file) takes every value for a number
                f"StartTime, {START!r}\nStopTime, {STOP!r}\nStepSize, {STEP!r}\nRelTol, {REL_TOL!r}\n"
                f"OutputIntervalLength, {STEP!r}\n")
            folders[system] = folder
        entry = Entry(fmu, folders["linux"], [Outcome("fmpy", fmpy.__version__, True,
                                                      "the reference run (simulate_fmu)")], folders)
        for imp, version_ in avail.found:
            if imp.system not in folders:
                entry.outcomes.append(Outcome(importers.label(imp), version_, False,
                                              f"the FMU carries no {imp.system} binary", status="rejected"))
                continue
            in_csv = folders[imp.system] / f"{fmu.model}_in.csv" if inputs is not None else None
            entry.outcomes.append(run_importer(imp, version_, fmu, imp.platform(fmu.fmi), out, in_csv, outputs,
                                               ref))
        for system, folder in folders.items():
            _readme(entry, folder, system, md, fed, avail)
        entries.append(entry)
    (out / "compatibility.md").write_text(_table(entries, avail))
    return entries


def _readme(e: Entry, folder: Path, system: str, md: Any, fed: list[str], avail: Available) -> None:
    lines = [f"# {e.fmu.model} ({TOOL} {__version__}, {e.fmu.family}, FMI {e.fmu.fmi} co-simulation)", "",
             md.description or "", "",
             f"Generated by `mwip-fmi compat` from runs of this FMU: {STOP:g} s from its start values, "
             f"communication step {STEP:g} s. `{e.fmu.model}_ref.csv` is fmpy's run of the FMU "
             f"(`simulate_fmu`, co-simulation, its {e.fmu.platform} binary); the columns are its first "
             f"{MAX_SIGNALS} Real outputs at most.", ""]
    if system == "windows":
        lines += ["This folder holds the same FMU for its win64 binary: the reference is the same Linux run "
                  "(there is no Windows Python here for fmpy), and the importers below that ran under wine "
                  "are compared with it.", ""]
    if fed:
        lines += [f"Inputs (`{e.fmu.model}_in.csv`, at every communication point):", "", *(f"- {s}" for s in fed), ""]
    lines += ["## Importers it ran in", "",
              f"Passed: fmpy's epsilon band and every signal within {DIFF_TOL:g} of the reference, relative "
              "to its largest magnitude (at least 1).", "",
              "| importer | version | result | detail |", "|---|---|---|---|"]
    lines += [f"| {o.importer} | {o.version} | {o.status} | {o.detail} |" for o in e.outcomes
              if o.importer == "fmpy" or o.importer.endswith("(win64, wine)") == (system == "windows")]
    if avail.missing:
        lines += ["", "Not available on the machine that wrote this tree:", ""]
        lines += [f"- {importers.label(i)}: {why}" for i, why in avail.missing]
    (folder / "ReadMe.md").write_text("\n".join(lines) + "\n")


def _table(entries: list[Entry], avail: Available) -> str:
    cols = sorted({(o.importer, o.version) for e in entries for o in e.outcomes})
    head = "| FMU | family | FMI | " + " | ".join(f"{i} {v}" for i, v in cols) + " |"
    rows = [head, "|" + "---|" * (3 + len(cols))]
    reasons: dict[str, str] = {}
    for e in entries:
        got = {(o.importer, o.version): o for o in e.outcomes}
        cells = []
        for k in cols:
            o = got.get(k)
            if o is None:
                cells.append("-")
                continue
            if o.status == "rejected":
                key = reasons.setdefault(o.detail, f"r{len(reasons) + 1}")
                cells.append(f"rejected ({key})")
            else:
                cells.append(o.status)
        rows.append(f"| {e.fmu.model} | {e.fmu.family} | {e.fmu.fmi} | " + " | ".join(cells) + " |")
    n = sum(1 for e in entries for o in e.outcomes if o.importer != "fmpy")
    passed = sum(1 for e in entries for o in e.outcomes if o.importer != "fmpy" and o.status == "passed")
    text = (f"# Compatibility information: {TOOL} {__version__}\n\nEach co-simulation FMU of the build (the Model "
            "Exchange plant MwipPlantME is not in this `cs` tree), run by each importer "
            f"found here ({STOP:g} s, h = {STEP:g} s, the inputs of its `_in.csv`). Passed: fmpy's cross-check "
            f"band and every signal within {DIFF_TOL:g} of fmpy's reference run, relative to its largest "
            f"magnitude (at least 1). {passed} of {n} runs passed.\n\n" + "\n".join(rows) + "\n")
    worst: dict[str, float] = {}
    for o in (o for e in entries for o in e.outcomes if o.difference is not None):
        worst[o.importer] = max(worst.get(o.importer, 0.0), o.difference)
    if worst:
        text += ("\nLargest relative difference from the reference, per importer: "
                 + ", ".join(f"{k} {v:.2g}" for k, v in sorted(worst.items())) + ".\n")
    if reasons:
        text += "\nRejected (not run), and why:\n\n" + "".join(f"- {k}: {why}\n" for why, k in reasons.items())
    if avail.missing:
        text += "\nNot available here:\n\n" + "".join(f"- {importers.label(i)}: {why}\n" for i, why in avail.missing)
    return text

def register_cli(sub: Any) -> None:
    p = sub.add_parser("compat", help="write the compatibility tree of the FMUs (FMI Cross-Check layout)")
    p.add_argument("out", help="folder for the tree (fmus/, results/, compatibility.md)")
    p.add_argument("--build", default=None, help="the build folder whose FMUs to describe (default: build)")
    p.add_argument("--only", action="append", metavar="MODEL",
                   help="only these FMUs (file name without .fmu, e.g. MwipPlant; repeatable)")
    p.add_argument("--no-hosts", action="store_true", help="only fmpy's reference run, no other importer")
    p.set_defaults(func=_cli)


def _cli(args: Any) -> int:
    from ..cosim import exits
    from ..fmu.build import DEFAULT_OUT
    from .output import OutputError

    build = Path(args.build) if args.build else DEFAULT_OUT
    fmus = shipped(build)
    if not fmus:
        raise OutputError(f"no FMUs in {build}/fmus: build them first (`mwip-fmi build`)")
    if args.only:
        unknown = sorted(set(args.only) - {f.model for f in fmus})
        if unknown:
            raise OutputError(f"--only {', '.join(unknown)}: no such FMU in {build}/fmus (FMUs: "
                              f"{', '.join(sorted({f.model for f in fmus}))})")
        fmus = [f for f in fmus if f.model in args.only]
    entries = write_tree(Path(args.out), build, fmus, with_hosts=not args.no_hosts)
    print((Path(args.out) / "compatibility.md").read_text())
    print(f"wrote {len(entries)} FMUs into {args.out}/fmus and their importers' results into {args.out}/results")
    return exits.OK if all(o.status != "failed" for e in entries for o in e.outcomes) else exits.BAD_INPUT
