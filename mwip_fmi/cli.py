"""mwip-fmi: build, run and check the MWIP FMUs and SSP systems.

  mwip-fmi build                      build + validate every FMU and SSP archive
  mwip-fmi run SSP [options]          co-simulate an SSP system with the fmpy master
  mwip-fmi info SSP                   components, connectors, connections, parameters
  mwip-fmi generate-ssp               regenerate ssp/*.ssd and ssp/resources/*.ssv from the core
  mwip-fmi reproduce                  the paper's Section V through the FMUs -> REPORT.md
  mwip-fmi sweep [options]            robustness study: seeds x parameter grid, in parallel
  mwip-fmi map [options]              stability maps over two parameters, controllers side by side
  mwip-fmi feasibility [options]      search the paper's open quantities: do all Section V claims hold?
  mwip-fmi compare-modelica           compile modelica/MWIP with rumoca and compare it with the FMUs
  mwip-fmi generate-modelica          rewrite the Modelica package's parameter defaults from the specs
  mwip-fmi doctor [--shell]           what a C/C++/Simulink/OpenModelica host needs for these FMUs
  mwip-fmi linearize [FMU] --at X=V   A, B, C, D at an operating point (the core's or an FMU's)
  mwip-fmi compat OUT                 the FMUs described as vendors do (FMI Cross-Check layout)
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from .cosim import exits

EXAMPLES: dict[str, tuple[str, ...]] = {
    "build": ("mwip-fmi build                           # FMUs in build/fmus, SSP archives in build/ssp",
              "mwip-fmi build --out dist --force        # rebuild everything into dist/"),
    "run": ("mwip-fmi run build/ssp/plant_lqr.ssp --plot            # the LQR loop, 20 s; exits 0",
            "mwip-fmi run build/ssp/plant_smc2.ssp                  # the body falls at 3.9 s; exits 3",
            "mwip-fmi run build/ssp/plant_smc1.ssp --set plant.m_b=200 --ssv plant=resources/slope_p5.ssv",
            "mwip-fmi run build/fmus/standalone/MwipPlant.fmu --stop 2 --set tau=1   # one FMU alone",
            "mwip-fmi run build/ssp/plant_lqr.ssp --swap controller=their.fmu --map-file map.toml --write-ssp theirs.ssp"),
    "info": ("mwip-fmi info build/ssp/plant_smc2.ssp             # components, connections, parameters",
             "mwip-fmi info build/fmus/MwipPlant.fmu             # one FMU: variables, units, FMI version",
             "mwip-fmi info ssp/plant_lqr.ssd --fmu-dir build/fmus"),
    "generate-ssp": ("mwip-fmi generate-ssp                     # rewrite the repository's ssp/",
                     "mwip-fmi generate-ssp --out my_ssp        # the SSD and SSV sources into my_ssp/"),
    "reproduce": ("mwip-fmi reproduce --engine reference --no-gifs --no-maps --no-slopes   # about a minute",
                  "mwip-fmi reproduce --out report --readings                               # the full report"),
    "sweep": ("mwip-fmi sweep --controller smc2 --seeds 0:20 --vary m_b=137.6,200,310.6",
              "mwip-fmi sweep --controller pid --engine batch --alpha-deg 0,5,-5 --out out/sweep_pid"),
    "map": ("mwip-fmi map                                   # alpha_deg x m_b, every controller",
            "mwip-fmi map --controllers smc1,smc2 --x alpha_deg=-30:30:13 --out out/map_smc"),
    "feasibility": ("mwip-fmi feasibility                           # 256 + 64 points x 3 seeds, a few minutes",
                    "mwip-fmi feasibility --points 131072 --out report/feasibility --report report/REPORT.md"),
    "compare-modelica": ("mwip-fmi compare-modelica --out build/modelica",
                         "mwip-fmi compare-modelica --scenario smc2_flat --stop 5"),
    "generate-modelica": ("mwip-fmi generate-modelica     # rewrite modelica/MWIP's defaults from the specs",
                          "git diff modelica/             # what changed"),
    "doctor": ("mwip-fmi doctor                                # which Python the FMUs run in a C host",
               "mwip-fmi doctor --shell                        # the export lines for such a host",
               "mwip-fmi doctor --fmu build/fmus/MwipSMC2.fmu  # what this FMU needs"),
    "compat": ("mwip-fmi compat out/compat                      # every FMU: _ref.csv, _in.csv, _ref.opt, ReadMe",
               "mwip-fmi compat out/compat --only MwipPlant --no-hosts   # one model, fmpy's reference run only"),
    "linearize": ("mwip-fmi linearize --at dth_w=7                  # A, B, C, D at the 7 rad/s equilibrium",
                  "mwip-fmi linearize --at th_b=0.1,tau=0 --set m_b=200  # another point and body",
                  "mwip-fmi linearize build/fmus/standalone/MwipPlantME.fmu --at dth_w=7  # the ME FMU's own derivatives"),
}
"""Two or three examples per command, printed at the end of its --help (tests/test_cli.py parses them)."""
TOUR = ("mwip-fmi build                                     # every FMU and SSP archive into build/",
        "mwip-fmi run build/ssp/plant_lqr.ssp --stop 5      # a closed loop; out/plant_lqr.csv, .json",
        "mwip-fmi info build/fmus/MwipSMC2.fmu              # one FMU's variables, units, platforms",
        "mwip-fmi COMMAND --help                            # a command's options and examples")
"""The examples at the end of ``mwip-fmi --help``."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' layout and adds an option's default where its help does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        shown = action.default not in (None, False, argparse.SUPPRESS) and action.option_strings
        if shown and "default" not in text and "%(default)" not in text:
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """argparse with a close match for a mistyped choice (``--controller smc3``: did you mean 'smc2'?)
    and, for an unknown option, the command it was given to and its close match (``run --stpo``:
    ``mwip-fmi run: error: unrecognized arguments: --stpo (did you mean '--stop'?)``)."""

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            from .cosim.names import did_you_mean

            command = getattr(parsed, "command", None)
            target = subcommands(self)[command][0] if command and self._subparsers is not None else self
            message = "unrecognized arguments: " + " ".join(extras)
            option = next((e.split("=", 1)[0] for e in extras if e.startswith("--")), None)
            if option:
                message += did_you_mean(option, [o for o in target._option_string_actions if o.startswith("--")])
            target.error(message)
        return parsed

    def error(self, message: str):
        import re

        from .cosim.names import did_you_mean

        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            message += did_you_mean(m.group(1), re.findall(r"'([^']*)'", m.group(2)))
        super().error(message)


def finish_help(p: argparse.ArgumentParser, command: str | None) -> None:
    """Give a (sub)parser the project's formatter and an epilog of examples and exit codes."""
    ex = EXAMPLES.get(command, ()) if command else TOUR
    p.formatter_class = HelpFormatter
    p.epilog = ("examples:\n" + "\n".join(f"  {e}" for e in ex) + "\n\n" if ex else "") + exits.epilog()


def _build(args: argparse.Namespace) -> int:
    from .cosim.files import folder_lock

    with folder_lock(Path(args.out)):  # two builds into one folder (pytest -n workers) take turns
        return _build_locked(args)


def _build_locked(args: argparse.Namespace) -> int:
    from .fmu.build import build_fmus, build_ssps, fmu_dir, ssp_table, table

    out = Path(args.out)
    infos = build_fmus(out, force=args.force, record_python=args.record_python or None)
    print(table(infos))
    print(f"FMUs in {fmu_dir(out)}\n")
    if not all(i.ok for i in infos):
        return exits.BAD_INPUT
    from .fmu.standalone import build_standalone, standalone_dir
    from .fmu.standalone import table as standalone_table

    alone = build_standalone(out)
    print(standalone_table(alone))
    print(f"standalone FMUs (C, no Python needed) in {standalone_dir(out)} and {standalone_dir(out, '3.0')}\n")
    if not all(i.ok for i in alone):
        return exits.BAD_INPUT
    sinfos = build_ssps(out)
    from .fmu.standalone import build_ssps as build_standalone_ssps

    sinfos += build_standalone_ssps(out, alone)
    print(ssp_table(sinfos))
    print(f"SSP archives in {out / 'ssp'}")
    from .fmu.loop import build_loops, loop_dir
    from .fmu.loop import table as loop_table

    loops = build_loops(out)
    print(f"\n{loop_table(loops)}\nloop FMUs (plant + controller in one standalone FMU, C, no Python needed) in "
          f"{loop_dir(out)} and {loop_dir(out, '3.0')}")
    return exits.OK if all(i.ok for i in (*sinfos, *loops)) else exits.BAD_INPUT


def owner_hint(variable: str, component: str) -> str:
    """Where a parameter the component lacks does belong: another controller, or the plant."""
    from .core.controllers import REGISTRY
    from .core.params import DisturbanceParams, InitialState, PlantParams

    owners = [r for r in REGISTRY if variable in r.params.names()]
    if owners:
        return "; " + variable + " is a parameter of " + " and ".join(
            f"{r.kind.upper()} ({r.model_name}.fmu, system plant_{r.kind}.ssp)" for r in owners)
    if component != "plant" and variable in PlantParams.names() + DisturbanceParams.names() + InitialState.names():
        return f"; {variable} is a parameter of the plant: --set plant.{variable}=..."
    return ""


def missing_file_hint(path: str) -> str:
    """The next step when the archive or FMU named is not there: build it, or the close match."""
    from .cosim.names import did_you_mean

    p = Path(path)
    if p.exists():
        return ""
    if not p.parent.is_dir():
        return f"; {p.parent} does not exist: build the FMUs and SSP archives first (`python build_fmu.py`)"
    return did_you_mean(p.name, [q.name for q in p.parent.iterdir() if q.suffix.lower() in (".ssp", ".ssd", ".fmu")])


ALONE_ONLY = ("input", "tolerance")
"""Options of `run` for one FMU alone only."""
SYSTEM_ONLY = ("swap", "ssv", "fmu_dir", "set_at", "map", "map_file", "write_ssp")
"""Options of `run` for an SSP system only (an FMU alone has no components to swap or bind)."""


def _check_alone_options(args: argparse.Namespace, alone: bool) -> None:
    """Refuse an option that does not apply to what is run, naming it and what it needs."""
    from .cosim.errors import CosimError

    for dest in SYSTEM_ONLY if alone else ALONE_ONLY:
        if getattr(args, dest):
            option = "--" + dest.replace("_", "-")
            raise CosimError(f"{option} applies to an SSP system (.ssp, .ssd), not to the FMU {args.ssp} alone"
                             if alone else f"{option} applies to one FMU run alone (mwip-fmi run MODEL.fmu "
                             f"{option} FILE), not to the system {args.ssp}, whose inputs are fed by its connections "
                             "(change an unconnected one during the run with --set-at)")


@contextlib.contextmanager
def file_hint(path: str) -> Iterator[None]:
    """An SSP error about ``path`` gains :func:`missing_file_hint`'s next step."""
    from .cosim.errors import SSPError

    try:
        yield
    except SSPError as e:
        hint = missing_file_hint(path)
        if hint:
            raise SSPError(f"{e}{hint}") from None
        raise


def _run(args: argparse.Namespace) -> int:
    from .cosim import read_system, run
    from .cosim.errors import SSPError, UnknownVariable
    from .report.output import check_out_dir, write_run

    alone = Path(args.ssp).suffix.lower() == ".fmu"  # one FMU run alone (mwip_fmi/cosim/single.py)
    _check_alone_options(args, alone)
    check_out_dir(args.out, create=False)  # before the run, so no result is lost to an unwritable folder
    from .cosim.results import format_problem
    from .report.output import OutputError

    if format_problem(args.format):  # pyarrow missing: said before the run, not after it
        raise OutputError(format_problem(args.format))
    try:
        with file_hint(args.ssp):
            if alone:
                from .cosim.single import run_fmu

                result = run_fmu(args.ssp, start=args.start, stop=args.stop, step=args.step, set=args.set,
                                 input=args.input, progress=False if args.no_progress else None,
                                 record_every=args.record_every, tolerance=args.tolerance)
            else:
                system = args.ssp if not args.fmu_dir else read_system(args.ssp, fmu_dir=args.fmu_dir)
                result = run(system, start=args.start, stop=args.stop, step=args.step, algorithm=args.algorithm,
                             set=args.set, swap=args.swap, ssv=args.ssv,
                             progress=False if args.no_progress else None,
                             record_every=args.record_every, set_at=args.set_at, map=args.map,
                             map_file=args.map_file, write_ssp=args.write_ssp)
    except UnknownVariable as e:
        raise UnknownVariable(f"{e}{owner_hint(e.variable, e.component)}", e.component, e.variable) from None
    earlier = set(Path(args.out).glob(f"{Path(args.ssp).stem}.*"))
    paths = write_run(result, args.out, name=Path(args.ssp).stem, plot=args.plot, fmt=args.format)
    ref = result.settings
    print(f"{Path(args.ssp).name}: {result.summary()}")
    if "plant.dth_w" in result.names:
        print(f"  final dth_w = {result['plant.dth_w'][-1]:.6g} rad/s, max |th_b| = "
              f"{abs(result['plant.th_b']).max():.4g} rad  ({ref['algorithm']}, h = {ref['step']:g} s)")
    if ref.get("interface") == "Model Exchange":
        print(f"  Model Exchange: integrated by {ref['solver']}, relative tolerance {ref['tolerance']:g} "
              f"(from {ref['tolerance_from']}), a row every {ref['step']:g} s")
    for name, skipped in ref.get("not_exchanged", {}).items():
        print(f"  note: variables of {name!r} the master does not exchange stay at their start values and are not "
              f"recorded: {', '.join(skipped[:6])}{f' and {len(skipped) - 6} more' if len(skipped) > 6 else ''}")
    for name, dropped in ref.get("dropped_parameters", {}).items():
        print(f"  note: parameters bound to {name!r} that the swapped FMU lacks were not applied: "
              f"{', '.join(dropped)}")
    for name, loose in ref.get("unconnected_inputs", {}).items():
        print(f"  note: inputs of the swapped {name!r} left at their start values: {', '.join(loose)}")
    from .cosim.mapping import notes

    for line in notes(ref):
        print(f"  {line}")
    print("  wrote " + ", ".join(str(p) for p in paths.values()))
    if earlier & {Path(p) for p in paths.values()}:
        print(f"  note: these replace the files of an earlier run of {Path(args.ssp).stem} in {args.out}/ "
              "(give each run its own --out DIR to keep both)")
    if result.interrupted:
        if result.status != "interrupted":  # the signal came in the step that ended the run
            print(f"  note: {ref['signal']} came as the run stopped ({result.status}); the rows are complete")
        return exits.TERMINATED if ref.get("signal") == "SIGTERM" else exits.INTERRUPTED
    return exits.OK if result.ok else exits.STOPPED  # a fall or an FMU error; the results are written


def _info(args: argparse.Namespace) -> int:
    from .cosim import read_system
    from .cosim.info import describe, describe_fmu

    if Path(args.ssp).suffix.lower() == ".fmu" and Path(args.ssp).is_file():
        print(describe_fmu(args.ssp))
        return exits.OK
    with file_hint(args.ssp):
        text = describe(read_system(args.ssp, fmu_dir=args.fmu_dir, models_only=True) if args.fmu_dir else args.ssp)
    print(text)
    return exits.OK


def _generate(args: argparse.Namespace) -> int:
    from .report.output import OutputError
    from .fmu.build import SSP_SRC
    from .fmu.systems import generate_sources

    if not args.out and SSP_SRC is None:
        raise OutputError("--out is needed outside a source checkout (there is no repository ssp/ to rewrite)")
    for p in generate_sources(Path(args.out) if args.out else SSP_SRC):
        print(p)
    return 0


def parser() -> argparse.ArgumentParser:
    from . import __version__

    p = Parser(prog="mwip-fmi", description=__doc__)
    p.add_argument("--version", action="version", version=f"mwip-fmi {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build and validate all FMUs and SSP archives")
    b.add_argument("--out", default="build", help="output folder (default: build)")
    b.add_argument("--force", action="store_true", help="rebuild even if nothing changed")
    b.add_argument("--record-python", action="store_true",
                   help="record this machine's Python (absolute paths) in the FMUs, for C hosts on this "
                        "machine; by default no file of an FMU names a path of the building machine")
    b.set_defaults(func=_build)
    r = sub.add_parser("run", help="co-simulate an SSP system, or run one FMU alone (fmpy master)")
    r.add_argument("ssp", metavar="ssp", help=".ssp archive or .ssd file, or one .fmu (ours or anyone's; a Model "
                   "Exchange one is integrated by fmpy's CVODE)")
    r.add_argument("--start", type=float, help="start time (s); default from the SSD (an FMU: its DefaultExperiment)")
    r.add_argument("--stop", type=float, help="stop time (s); default from the SSD (an FMU: its DefaultExperiment)")
    r.add_argument("--step", type=float, help="communication step (s); default from the SSD annotation (an FMU: its "
                   "DefaultExperiment's stepSize, else fmpy's rule 10^(round(log10(stop - start)) - 3))")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="gauss-seidel: the controller sees this step's measurement; jacobi: last step's "
                        "(a one-step delay)")
    r.add_argument("--set", action="append", metavar="COMP.NAME=VALUE",
                   help="override a parameter or input start value, e.g. plant.m_b=200 (repeatable); for an FMU "
                        "alone NAME=VALUE with the FMU's own names, e.g. th_b0=0.1")
    r.add_argument("--input", metavar="FILE.csv",
                   help="an FMU alone: its inputs over time, a CSV in fmpy's format (time, then one column per "
                        "input; interpolated as fmpy does)")
    r.add_argument("--tolerance", type=float, metavar="RTOL",
                   help="a Model Exchange FMU alone: CVODE's relative tolerance (default: its DefaultExperiment's "
                        "tolerance, else fmpy's 1e-5)")
    r.add_argument("--set-at", action="append", metavar="TIME:COMP.NAME=VALUE",
                   help="change a tunable parameter (a controller gain) or an unconnected input during the run, "
                        "e.g. 5:controller.mu1=2: from t = 5 s on (repeatable)")
    r.add_argument("--swap", action="append", metavar="COMP=PATH.fmu",
                   help="replace a component's FMU, e.g. controller=build/fmus/MwipLQR.fmu (repeatable)")
    r.add_argument("--map", action="append", metavar="[COMP.]OURS=THEIRS[UNIT]",
                   help="a swapped FMU's name for one of the SSD's connectors, e.g. th_b=theta_deg; [UNIT] gives "
                        "its unit when the FMU declares none, e.g. th_b=theta_deg[deg] (repeatable)")
    r.add_argument("--map-file", action="append", metavar="FILE.toml|json",
                   help="such names from a file: th_b = \"theta_deg\", or per component [controller] (repeatable)")
    r.add_argument("--write-ssp", metavar="OUT.ssp",
                   help="also write the system as run (swaps, mapping as connections, parameters) as an SSP archive")
    r.add_argument("--ssv", action="append", metavar="COMP=FILE.ssv",
                   help="bind another parameter set, e.g. plant=resources/slope_p5.ssv")
    r.add_argument("--out", default="out", help="folder for CSV, JSON and PNG (default: out)")
    r.add_argument("--format", choices=("csv", "parquet", "mat"), default="csv",
                   help="the results' file: csv (fmpy's read_csv, pandas, spreadsheets), parquet (pandas, "
                        "polars, MATLAB parquetread; needs pyarrow) or mat (MATLAB/Octave load, scipy.io.loadmat); "
                        "every value exact (default: csv)")
    r.add_argument("--plot", action="store_true", help="also write a PNG of th_b, dth_w, dth_b, tau (another "
                   "system or FMU: of its outputs)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--record-every", type=int, default=1, metavar="K",
                   help="keep every K-th communication point (and the last) in the results (default 1)")
    r.add_argument("--fmu-dir", help="where to find the FMUs of an .ssd whose sources are elsewhere "
                   "(e.g. ssp/plant_smc2.ssd with build/fmus)")
    r.set_defaults(func=_run)
    i = sub.add_parser("info", help="describe an SSP system or an FMU")
    i.add_argument("ssp", help=".ssp archive, .ssd file or .fmu")
    i.add_argument("--fmu-dir", help="where to find the FMUs of an .ssd (e.g. build/fmus)")
    i.set_defaults(func=_info)
    g = sub.add_parser("generate-ssp", help="regenerate the SSP sources in ssp/ from the core")
    g.add_argument("--out", help="folder (default: the repository's ssp/; needed for an installed wheel)")
    g.set_defaults(func=_generate)
    from . import doctor, linearize, modelica
    from .report import compat, feasibility, reproduce
    from .studies import stability, sweep

    for mod in (reproduce, sweep, stability, feasibility, modelica, doctor, linearize, compat):
        mod.register_cli(sub)
    finish_help(p, None)
    for name, sp in sub.choices.items():
        finish_help(sp, name)
    return p


def subcommands(p: argparse.ArgumentParser) -> dict[str, tuple[argparse.ArgumentParser, str]]:
    """Each command's parser and one-line summary (the site's table of options is made from them)."""
    action = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    summaries = {c.dest: c.help or "" for c in action._choices_actions}
    return {name: (sp, summaries.get(name, "")) for name, sp in action.choices.items()}


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from .core.params import ParameterError
    from .cosim.errors import CosimError, SSPError
    from .report.output import OutputError

    try:
        return args.func(args)
    except BrokenPipeError:  # the reader left (`| head`): no traceback, no more output
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return exits.PIPE_CLOSED
    except (CosimError, SSPError, ParameterError, OutputError) as e:
        print(f"mwip-fmi {args.command}: error: {e}", file=sys.stderr)
        return exits.BAD_INPUT
    except OSError as e:  # a file that cannot be read or written: the message names it
        print(f"mwip-fmi {args.command}: error: {e}", file=sys.stderr)
        return exits.BAD_INPUT
    except KeyboardInterrupt:
        print(f"mwip-fmi {args.command}: interrupted", file=sys.stderr)
        return exits.INTERRUPTED
    except MemoryError:
        print(f"mwip-fmi {args.command}: error: out of memory (a run too long for this machine? "
              "shorten --stop or use a larger --step)", file=sys.stderr)
        return exits.BAD_INPUT


def hard_exit(code: int) -> None:
    """Leave the process without running shared-library destructors.

    Only for FMUs that carry pythonfmu 0.7's own binary (a build without a C compiler):
    its library destructor can read freed memory when the process ends (seen under
    valgrind; "free(): corrupted unsorted chunks"), turning a finished run into a crash
    report.  The native runtime has no destructor.  Everything is written and flushed first.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def entry() -> None:
    """Console-script entry point."""
    code = main()
    try:
        sys.stdout.flush()  # here, not at interpreter exit, where a closed pipe prints a traceback
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = exits.PIPE_CLOSED
    from .cosim import component

    if component.pythonfmu_binary_loaded:
        hard_exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
