"""Our FMUs described as FMU vendors describe theirs: ``mwip-fmi compat OUT/`` (issue 34.4).

For every FMU of a build, in the layout of the FMI Cross-Check rules (4.1, 9.1.4-9.2.4; checked by
``python -m fmpy.cross_check.validate_vendor_repo``):

- ``fmus/<fmi>/cs/<platform>/mwip-fmi/<version>/<Model>/``: the FMU, ``<Model>_ref.csv`` (fmpy's run
  of the FMU itself), ``<Model>_in.csv`` (its inputs), ``<Model>_ref.opt`` and a ``ReadMe.md`` that
  lists the importers it ran in;
- ``results/<fmi>/cs/<platform>/<importer>/<version>/mwip-fmi/<version>/<Model>/``: each importer's
  ``<Model>_out.csv`` and ``passed`` or ``failed`` (fmpy's epsilon-band check against the
  reference);
- ``compatibility.md``: the table of every FMU and importer.

The importers are the hosts found on this machine (fmpy always; fmusim and fmuCheck from
``FMI_HOSTS_DIR`` or ``~/.cache/fmi-hosts/bin``); each version is what the host prints, read
from a run.  The pythonfmu and the standalone families share model names, so the standalone and
loop FMUs are filed under the version ``<version>-standalone``.

The experiment: 1 s at h = 1 ms from the FMU's start values; an input is fed from the closed LQR
loop (``plant_lqr``: the torque the plant gets, the measurements the controller gets), or held at
its start value.  The plant alone is unstable: with the loop's torque it follows the loop's
trajectory for the second recorded, where it stays upright.
"""
from __future__ import annotations

import os
import platform
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from importlib.metadata import version
from typing import Any

import numpy as np


TOOL = "mwip-fmi"
__version__ = version(TOOL)  # the installed distribution's (not mwip_fmi.__version__: a layer above)
START, STOP, STEP = 0.0, 1.0, 1e-3
REL_TOL = 1e-4  # fixed step: only for the rules' required field (and fmpy's tolerance argument)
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


@dataclass
class Entry:
    fmu: Fmu
    folder: Path
    outcomes: list[Outcome] = field(default_factory=list)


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
    return out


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


def hosts() -> dict[str, Path]:
    """The C hosts of ../shared/tools/fmi-hosts that are built here."""
    base = Path(os.environ.get("FMI_HOSTS_DIR") or Path.home() / ".cache" / "fmi-hosts") / "bin"
    return {name: base / name for name in ("fmusim", "fmuCheck") if (base / name).is_file()}


def host_version(name: str, exe: Path) -> str:
    """What the host says its version is (``fmusim --version``: "fmusim 0.0.39 (x86_64-linux)";
    ``fmuCheck -v``: "FMI compliance checker Test [FMILibrary: Test] ...", a build from source)."""
    r = subprocess.run([str(exe), "--version" if name == "fmusim" else "-v"], capture_output=True, text=True,
                       timeout=60)
    words = (r.stdout + r.stderr).split()
    if name == "fmusim" and len(words) > 1:
        return words[1]
    if "checker" in words and words.index("checker") + 1 < len(words):
        return words[words.index("checker") + 1]
    raise RuntimeError(f"{exe}: no version in its output {r.stdout + r.stderr!r}")


def run_host(name: str, exe: Path, fmu: Fmu, in_csv: Path | None, out: Path) -> tuple[bool, str]:
    """One run of ``fmu`` in a C host; (ran, its log's last lines)."""
    if name == "fmusim":
        cmd = [str(exe), "--interface-type", "cs", "--start-time", repr(START), "--stop-time", repr(STOP),
               "--output-interval", repr(STEP), "--output-file", str(out)]
        cmd += ["--input-file", str(in_csv)] if in_csv else []
    else:
        cmd = [str(exe), "-k", "cs", "-h", repr(STEP), "-s", repr(STOP), "-n", "0", "-l", "3", "-o", str(out),
               "-e", str(out.with_suffix(".log"))] + (["-i", str(in_csv)] if in_csv else [])
    r = subprocess.run(cmd + [str(fmu.path)], capture_output=True, text=True, timeout=600)
    log = (r.stdout + r.stderr + (out.with_suffix(".log").read_text() if out.with_suffix(".log").exists() else ""))
    return r.returncode == 0 and out.is_file(), " | ".join(log.strip().splitlines()[-2:])


def judge(out_csv: Path, ref: np.ndarray) -> tuple[bool, str]:
    """fmpy's cross-check test (fmpy.cross_check.validate_result) and the largest difference."""
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import read_csv

    res = read_csv(str(out_csv))
    problem = validate_result(result=res, reference=ref, t_start=START, t_stop=STOP)
    worst = 0.0
    for n in ref.dtype.names[1:]:
        if n in res.dtype.names:
            y = np.interp(ref["time"], res["time"], res[n])
            worst = max(worst, float(np.max(np.abs(y - ref[n]))))
    return problem is None, problem or f"largest difference from the reference {worst:.3g}"


def write_tree(out: Path, build: Path, fmus: list[Fmu] | None = None, with_hosts: bool = True) -> list[Entry]:
    """Write the compatibility tree of ``fmus`` (default: every FMU of ``build``) into ``out``."""
    import fmpy
    from fmpy import read_model_description

    loop = closed_loop(build)
    found = hosts() if with_hosts else {}
    versions = {n: host_version(n, exe) for n, exe in found.items()}
    entries = []
    for fmu in fmus if fmus is not None else shipped(build):
        md = read_model_description(str(fmu.path), validate=True)
        folder = out / "fmus" / fmu.fmi / "cs" / fmu.platform / TOOL / fmu.version / fmu.model
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu.path, folder / f"{fmu.model}.fmu")
        inputs, fed = inputs_for(md, loop)
        in_csv = None
        if inputs is not None:
            in_csv = folder / f"{fmu.model}_in.csv"
            write_csv(in_csv, inputs)
        outputs = [v.name for v in md.modelVariables if v.causality == "output"
                   and v.type in ("Real", "Float64")][:MAX_SIGNALS]
        ref = reference(fmu, inputs, outputs)
        write_csv(folder / f"{fmu.model}_ref.csv", ref)
        (folder / f"{fmu.model}_ref.opt").write_text(
            # no SolverType line: fmpy's reader (fmpy.util.read_ref_opt_file) takes every value for a number
            f"StartTime, {START!r}\nStopTime, {STOP!r}\nStepSize, {STEP!r}\nRelTol, {REL_TOL!r}\n"
            f"OutputIntervalLength, {STEP!r}\n")
        entry = Entry(fmu, folder, [Outcome("fmpy", fmpy.__version__, True, "the reference run (simulate_fmu)")])
        for name, exe in found.items():
            if name == "fmuCheck" and fmu.fmi != "2.0":
                continue  # FMI Library 2.0.3: FMI 1.0 and 2.0 only
            res_dir = (out / "results" / fmu.fmi / "cs" / fmu.platform / name / versions[name] / TOOL / fmu.version
                       / fmu.model)
            res_dir.mkdir(parents=True, exist_ok=True)
            out_csv = res_dir / f"{fmu.model}_out.csv"
            ran, log = run_host(name, exe, fmu, in_csv, out_csv)
            ok, detail = judge(out_csv, ref) if ran else (False, f"did not run: {log}")
            out_csv.with_suffix(".log").unlink(missing_ok=True)
            (res_dir / ("passed" if ok else "failed")).write_text("")
            entry.outcomes.append(Outcome(name, versions[name], ok, detail, out_csv))
        _readme(entry, md, fed)
        entries.append(entry)
    (out / "compatibility.md").write_text(_table(entries))
    return entries


def _readme(e: Entry, md: Any, fed: list[str]) -> None:
    lines = [f"# {e.fmu.model} ({TOOL} {__version__}, {e.fmu.family}, FMI {e.fmu.fmi} co-simulation)", "",
             md.description or "", "",
             f"Generated by `mwip-fmi compat` from runs of this FMU: {STOP:g} s from its start values, "
             f"communication step {STEP:g} s. `{e.fmu.model}_ref.csv` is fmpy's run of the FMU "
             f"(`simulate_fmu`, co-simulation); the columns are its first {MAX_SIGNALS} Real outputs at most.", ""]
    if fed:
        lines += [f"Inputs (`{e.fmu.model}_in.csv`, at every communication point):", ""] + [f"- {s}" for s in fed] + [""]
    lines += ["## Importers it ran in", "", "| importer | version | result | detail |", "|---|---|---|---|"]
    lines += [f"| {o.importer} | {o.version} | {'passed' if o.passed else 'failed'} | {o.detail} |"
              for o in e.outcomes]
    (e.folder / "ReadMe.md").write_text("\n".join(lines) + "\n")


def _table(entries: list[Entry]) -> str:
    importers = sorted({(o.importer, o.version) for e in entries for o in e.outcomes})
    head = "| FMU | family | FMI | " + " | ".join(f"{i} {v}" for i, v in importers) + " |"
    rows = [head, "|" + "---|" * (3 + len(importers))]
    for e in entries:
        got = {(o.importer, o.version): o for o in e.outcomes}
        cells = [("passed" if got[k].passed else "failed") if k in got else "-" for k in importers]
        rows.append(f"| {e.fmu.model} | {e.fmu.family} | {e.fmu.fmi} | " + " | ".join(cells) + " |")
    return (f"# Compatibility information: {TOOL} {__version__}\n\nEach FMU of the build, run by each importer "
            f"found here ({STOP:g} s, h = {STEP:g} s), judged by fmpy's cross-check band against fmpy's "
            "reference run. `-`: not run (fmuCheck runs FMI 1.0 and 2.0 only).\n\n" + "\n".join(rows) + "\n")


def register_cli(sub: Any) -> None:
    p = sub.add_parser("compat", help="write the compatibility tree of the FMUs (FMI Cross-Check layout)")
    p.add_argument("out", help="folder for the tree (fmus/, results/, compatibility.md)")
    p.add_argument("--build", default=None, help="the build folder whose FMUs to describe (default: build)")
    p.add_argument("--only", action="append", metavar="MODEL",
                   help="only these FMUs (file name without .fmu, e.g. MwipPlant; repeatable)")
    p.add_argument("--no-hosts", action="store_true", help="only fmpy's reference run, no C host")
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
    return exits.OK if all(o.passed for e in entries for o in e.outcomes) else exits.BAD_INPUT
