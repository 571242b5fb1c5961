#!/usr/bin/env python3
"""Speed and memory of the co-simulation, side by side in one run (not part of the tests).

    python benchmarks/bench_cosim.py [--repeat 3] [--json benchmarks/results/bench_cosim.json]
                                     [--base e2f292d] [--no-base]

Plant + SMC2, h = 1 ms, Table III switched off, every engine in its own process:

* ``master``: ``mwip_fmi.cosim.run`` of ``plant_smc2.ssp``; ``master_fmi3``: the same of
  ``plant_smc2_fmi3.ssp`` (the FMI 3.0 FMUs);
* ``bare``: a bare raw-ctypes loop in Python over the same FMUs (the six FMI calls the coupling
  needs, no recording): the floor for any master that steps in Python (the master's own loop
  runs in C, ``mwip_fmi/cosim/cloop.c``, and so costs less);
* ``trivial``: the same loop over two trivial pythonfmu FMUs (y = k u, x' = u) with the same
  runtime: the floor of any Python FMU;
* ``fmpy_ssp``: ``fmpy.ssp.simulate_ssp``; ``libcosim``: libcosim's SSP master;
* ``reference``: the in-process reference simulator;
* ``base master`` / ``base reference``: the same at the commit ``--base`` (default: the
  commit issue 14 started from), checked out with ``git archive`` into build/bench_base and
  its FMUs built there, so "faster than before" is measured on this machine in this run.

Per-step cost is CPU time (``time.process_time``; the machine may be shared), the minimum over
``--repeat`` rounds (each round runs every engine once, so a change of the machine's load hits
all of them), as the slope between the 5 s and the 20 s run (so loading the FMUs does not count).  Memory: peak RSS of a process that runs the master once for 5, 20 and 80 s, and the
bytes per recorded point (tracemalloc peak of the run / rows; the marginal one is the slope
from 5 to 80 s).  ``sweep --engine fmu`` runs per second: 6 paper-disturbance SMC2 runs (20 s
horizon; they fall at 2-4 s) through ``engine.run_scenario``.

Also kept for the docs (docs/include.py): the wall time of a 20 s plant + SMC1 run through the
FMUs (``fmu_cosim_20s``, target <= 3 s) and of the reference (``reference_20s``, <= 1 s).
Exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = "e2f292d"  # the commit issue 14 started from
H = 1e-3
SHORT, LONG = 5.0, 20.0
MEMORY_STOPS = (5.0, 20.0, 80.0)
QUIET = {"plant.noise_on": "false", "plant.damping_random": "false", "plant.tau1_on": "false"}
WALL_TARGETS = {"fmu_cosim_20s": 3.0, "reference_20s": 1.0}
RSS_TARGET_MB = 150.0
KEEP = 10
"""records kept in the --json file: the docs quote the range over them"""
RATIO_TARGETS = {  # issue 14's targets, checked here and never in timed tests
    "master / bare": ("<=", 1.15),
    "base master / master": (">=", 2.0),
    "base reference / reference": (">=", 1.5),
    "engine runs/s / base engine runs/s": (">=", 1.5),
}
BYTES_TARGET = 170.0


# ----------------------------------------------------------------------------------------
# workers: one measurement per process, the code under test found on sys.path
# ----------------------------------------------------------------------------------------
def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _names(new: str, old: str, *names: str) -> tuple:
    """``from new import names``, or from ``old``, the module's name in a --base tree from before
    the layout of issue 20 (mwip_fmi.build, mwip_fmi.params, ...)."""
    import importlib

    try:
        module = importlib.import_module(new)
    except ModuleNotFoundError:
        module = importlib.import_module(old)
    return tuple(getattr(module, n) for n in names)


def _master(stop: float) -> None:
    from mwip_fmi.cosim import run
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run(ssp_path("plant_smc2"), stop=stop, set=QUIET, progress=False)


def _master_fmi3(stop: float) -> None:
    from mwip_fmi.cosim import run
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run(ssp_path("plant_smc2", fmi="3.0"), stop=stop, set=QUIET, progress=False)


def _reference(stop: float) -> None:
    SMC2, = _names("mwip_fmi.core.controllers", "mwip_fmi.controllers", "SMC2")
    DisturbanceParams, = _names("mwip_fmi.core.params", "mwip_fmi.params", "DisturbanceParams")
    simulate, = _names("mwip_fmi.studies.reference", "mwip_fmi.reference", "simulate")

    simulate(SMC2(), dist=DisturbanceParams.OFF, t_stop=stop)


class _Fmu:
    """One FMU through fmpy, driven by its bare C functions."""

    def __init__(self, path: Path, name: str, booleans: dict[str, bool] | None = None) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dir = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for k, v in (booleans or {}).items():
            self.fmu.setBoolean([self.vr[k]], [v])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.real_outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]

    def call(self, name: str, names: list[str], values: ctypes.Array):
        from fmpy.fmi2 import fmi2ValueReference

        vr = (fmi2ValueReference * len(names))(*[self.vr[n] for n in names])
        raw, comp, n = self.fmu._functions[name], self.fmu.component, len(names)
        return lambda: raw(comp, vr, n, values)

    def stepper(self):
        raw, comp = self.fmu._functions["fmi2DoStep"], self.fmu.component
        return lambda t, h: raw(comp, t, h, 1)


def _coupled_loop(a: _Fmu, a_out: list[str], a_in: list[str], b: _Fmu, b_out: list[str], b_in: list[str],
                  feed_b: list[int], feed_a: list[int], stop: float) -> None:
    """Gauss-Seidel without recording: read a, feed and read b, feed a, step both.
    ``feed_b[i]``: index in a's outputs of b's input i (``feed_a`` likewise)."""
    ya, yb = (ctypes.c_double * len(a_out))(), (ctypes.c_double * len(b_out))()
    ub, ua = (ctypes.c_double * len(b_in))(), (ctypes.c_double * len(a_in))()
    get_a, get_b = a.call("fmi2GetReal", a_out, ya), b.call("fmi2GetReal", b_out, yb)
    set_b, set_a = b.call("fmi2SetReal", b_in, ub), a.call("fmi2SetReal", a_in, ua)
    step_a, step_b = a.stepper(), b.stepper()
    fb, fa = list(enumerate(feed_b)), list(enumerate(feed_a))
    for k in range(int(round(stop / H)) + 1):
        t = k * H
        get_a()
        for i, j in fb:
            ub[i] = ya[j]
        set_b()
        get_b()
        for i, j in fa:
            ua[i] = yb[j]
        set_a()
        if step_a(t, H) > 1 or step_b(t, H) > 1:
            raise RuntimeError(f"a step failed at t = {t}")


def _bare(stop: float) -> None:
    fmu_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "fmu_path")

    quiet = {k.split(".", 1)[1]: False for k in QUIET}
    plant, ctrl = _Fmu(fmu_path("plant"), "plant", quiet), _Fmu(fmu_path("smc2"), "controller")
    meas = ["th_w_meas", "th_b_meas", "dth_w_meas", "dth_b_meas"]
    _coupled_loop(plant, plant.real_outputs, ["tau"], ctrl, ctrl.real_outputs, ["th_w", "th_b", "dth_w", "dth_b"],
                  [plant.real_outputs.index(m) for m in meas], [ctrl.real_outputs.index("tau")], stop)


TRIVIAL = '''from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {name}(Fmi2Slave):
    """{doc}"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        {step}
        return True
'''


def trivial_fmus(dest: Path) -> tuple[Path, Path]:
    """Two trivial pythonfmu FMUs (built once into ``dest``), with this build's FMU runtime."""
    from pythonfmu.builder import FmuBuilder

    from mwip_fmi.fmu import runtime

    made = []
    with tempfile.TemporaryDirectory() as tmp:
        native = runtime.build(Path(tmp) / "runtime")
        for name, doc, step in (("TrivialGain", "y = -0.5 u", "self.y = -0.5 * self.u"),
                                ("TrivialIntegrator", "y' = u", "self.y += h * self.u")):
            fmu = dest / f"{name}.fmu"
            if not fmu.exists():
                dest.mkdir(parents=True, exist_ok=True)
                script = Path(tmp) / f"{name.lower()}.py"
                script.write_text(TRIVIAL.format(name=name, doc=doc, step=step))
                built = Path(FmuBuilder.build_FMU(script, dest=Path(tmp)))
                if native.path is not None:
                    runtime.install(built, native.path, name, runtime.record(name, []))
                built.replace(fmu)
            made.append(fmu)
    return made[0], made[1]


def _trivial(stop: float) -> None:
    gain, integ = trivial_fmus(ROOT / "build" / "bench_trivial")
    a, b = _Fmu(integ, "integrator"), _Fmu(gain, "gain")
    _coupled_loop(a, ["y"], ["u"], b, ["y"], ["u"], [0], [0], stop)


def _fmpy_ssp(stop: float) -> None:
    from mwip_fmi.cosim.external import run_fmpy_ssp
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run_fmpy_ssp(ssp_path("plant_smc2"), stop, H, {k: False for k in QUIET})


def _libcosim(stop: float) -> None:
    from mwip_fmi.cosim.external import run_libcosim
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run_libcosim(ssp_path("plant_smc2"), stop, H, {"plant": ["th_b"]}, {k: False for k in QUIET})


def _engine(_stop: float) -> None:
    Scenario, = _names("mwip_fmi.core.scenarios", "mwip_fmi.scenarios", "Scenario")
    run_scenario, = _names("mwip_fmi.studies.engine", "mwip_fmi.engine", "run_scenario")

    for seed in range(6):
        run_scenario(Scenario(f"bench_{seed}", "bench", "bench", "smc2", dist_overrides={"seed": seed}), "fmu")


def _wall_smc1(_stop: float) -> None:
    from mwip_fmi.cosim import run
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run(ssp_path("plant_smc1"), stop=20.0, set=QUIET, progress=False)


def _wall_reference(_stop: float) -> None:
    SMC1, = _names("mwip_fmi.core.controllers", "mwip_fmi.controllers", "SMC1")
    DisturbanceParams, = _names("mwip_fmi.core.params", "mwip_fmi.params", "DisturbanceParams")
    simulate, = _names("mwip_fmi.studies.reference", "mwip_fmi.reference", "simulate")

    simulate(SMC1(), dist=DisturbanceParams.OFF, t_stop=20.0)


WORKERS = {"master": _master, "master_fmi3": _master_fmi3, "bare": _bare, "trivial": _trivial, "fmpy_ssp": _fmpy_ssp,
           "libcosim": _libcosim, "reference": _reference, "engine": _engine, "wall_smc1": _wall_smc1,
           "wall_reference": _wall_reference}


def worker(kind: str, stops: list[float], repeat: int) -> dict:
    """CPU seconds (and wall seconds) of every repeat at every stop time."""
    fn = WORKERS[kind]
    fn(0.01)  # load and warm what the first run would otherwise pay for
    out: dict = {"cpu": {}, "wall": {}}
    for stop in stops:
        cpus, walls = [], []
        for _ in range(repeat):
            w0 = time.perf_counter()
            cpus.append(_cpu(lambda: fn(stop)))
            walls.append(time.perf_counter() - w0)
        out["cpu"][str(stop)], out["wall"][str(stop)] = cpus, walls
    return out


def memory_worker(stop: float) -> dict:
    """Peak RSS growth of one master run, then the tracemalloc peak of a second one."""
    from mwip_fmi.cosim import run
    ssp_path, = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "ssp_path")

    run(ssp_path("plant_smc2"), stop=0.01, set=QUIET, progress=False)  # imports, extraction code
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res = run(ssp_path("plant_smc2"), stop=stop, set=QUIET, progress=False)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rows = len(res.data)
    del res
    tracemalloc.start()
    res = run(ssp_path("plant_smc2"), stop=stop, set=QUIET, progress=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return {"rows": rows, "rss_peak_mb": rss1 / 1024, "rss_growth_mb": (rss1 - rss0) / 1024,
            "traced_peak_bytes": peak, "result_bytes": int(res.data.nbytes)}


# ----------------------------------------------------------------------------------------
# the driver
# ----------------------------------------------------------------------------------------
def prepare_base(commit: str) -> Path:
    """``commit``'s tree in build/bench_base/<commit>, with its FMUs built (once)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", commit], check=True,
                         capture_output=True, text=True).stdout.strip()
    tree = ROOT / "build" / "bench_base" / sha
    if not (tree / "build" / "ssp" / "plant_smc2.ssp").exists():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        subprocess.run([sys.executable, "build_fmu.py"], cwd=tree, env=_env(tree), check=True,
                       stdout=subprocess.DEVNULL)
    return tree


def _env(tree: Path | None) -> dict:
    env = dict(os.environ)
    if tree is not None:  # the old code first on the path, ahead of the installed package
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _spawn(args: list[str], tree: Path | None) -> dict:
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], cwd=tree or ROOT, env=_env(tree),
                       capture_output=True, text=True)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        raise RuntimeError(f"benchmark worker {args} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return json.loads(lines[-1])


def per_step_us(rec: dict) -> float:
    """The marginal CPU cost of one step: slope between the short and the long run (minima)."""
    lo, hi = min(rec["cpu"][str(SHORT)]), min(rec["cpu"][str(LONG)])
    return (hi - lo) / ((LONG - SHORT) / H) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", metavar="PATH", help="also write the results, with the machine and its load, as JSON")
    ap.add_argument("--base", default=BASE, help=f"commit to compare with (default {BASE})")
    ap.add_argument("--no-base", action="store_true", help="skip the comparison with --base")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--stops", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, not {args.repeat}")
    if args.worker:
        stops = [float(s) for s in args.stops.split(",")]
        out = memory_worker(stops[0]) if args.worker == "memory" else worker(args.worker, stops, args.repeat)
        print(json.dumps(out))
        sys.stdout.flush()
        os._exit(0)  # FMUs with pythonfmu's own binary may crash in their destructors at exit
    where = machine()
    build_fmus, build_ssps = _names("mwip_fmi.fmu.build", "mwip_fmi.build", "build_fmus", "build_ssps")

    if not all(i.ok for i in build_fmus()) or not all(i.ok for i in build_ssps()):
        print("the FMUs or SSP archives do not build", file=sys.stderr)
        return 1
    trivial_fmus(ROOT / "build" / "bench_trivial")
    base = None if args.no_base else prepare_base(args.base)
    rep, stops = str(args.repeat), f"{SHORT},{LONG}"
    engines = [("master", None), ("master_fmi3", None), ("bare", None), ("trivial", None), ("fmpy_ssp", None),
               ("libcosim", None), ("reference", None)]
    if base is not None:
        engines += [("master", base), ("reference", base)]
    raw: dict[str, dict] = {}
    for r in range(args.repeat):  # rounds over all engines: a change of the machine's load hits all alike
        for kind, tree in engines:
            label = ("base " if tree else "") + kind
            print(f"  round {r + 1}/{args.repeat}: {label} ...", file=sys.stderr, flush=True)
            rec = _spawn(["--worker", kind, "--stops", stops, "--repeat", "1"], tree)
            for key in ("cpu", "wall"):
                for stop, values in rec[key].items():
                    raw.setdefault(label, {"cpu": {}, "wall": {}})[key].setdefault(stop, []).extend(values)
    steps = {label: per_step_us(rec) for label, rec in raw.items()}
    memory: dict[str, dict[str, dict]] = {}
    for label, tree in [("master", None)] + ([("base master", base)] if base else []):
        memory[label] = {str(s): _spawn(["--worker", "memory", "--stops", str(s)], tree) for s in MEMORY_STOPS}
    runs_per_s = {}
    for label, tree in [("engine", None)] + ([("base engine", base)] if base else []):
        rec = _spawn(["--worker", "engine", "--stops", "0", "--repeat", rep], tree)
        runs_per_s[label] = 6 / min(rec["cpu"]["0.0"])
    wall = {name: _spawn(["--worker", kind, "--stops", "0", "--repeat", rep], None)["wall"]["0.0"]
            for name, kind in (("fmu_cosim_20s", "wall_smc1"), ("reference_20s", "wall_reference"))}

    ok = True
    print(f"\nplant + SMC2, h = 1 ms, CPU per communication step (min of {args.repeat}; slope 5 s -> 20 s)")
    print(f"  {'engine':<16} {'us/step':>8} {'/ bare':>7} {'/ master':>9}")
    for label, us in steps.items():
        print(f"  {label:<16} {us:8.1f} {us / steps['bare']:7.2f} {us / steps['master']:9.2f}")
    ratios = {"master / bare": steps["master"] / steps["bare"]}
    if base is not None:
        ratios["base master / master"] = steps["base master"] / steps["master"]
        ratios["base reference / reference"] = steps["base reference"] / steps["reference"]
        ratios["engine runs/s / base engine runs/s"] = runs_per_s["engine"] / runs_per_s["base engine"]
    print("\nmemory of the master (plant + SMC2): peak RSS, bytes per recorded point (tracemalloc peak / rows)")
    print(f"  {'code':<12} {'stop':>5} {'rows':>6} {'RSS MB':>7} {'growth MB':>9} {'B/point':>8} {'result B/pt':>11}")
    marginal = {}
    for label, by_stop in memory.items():
        for s, m in by_stop.items():
            print(f"  {label:<12} {float(s):5.0f} {m['rows']:6d} {m['rss_peak_mb']:7.1f} {m['rss_growth_mb']:9.1f} "
                  f"{m['traced_peak_bytes'] / m['rows']:8.0f} {m['result_bytes'] / m['rows']:11.0f}")
        a, b = by_stop[str(MEMORY_STOPS[0])], by_stop[str(MEMORY_STOPS[-1])]
        marginal[label] = (b["traced_peak_bytes"] - a["traced_peak_bytes"]) / (b["rows"] - a["rows"])
        print(f"  {label:<12} marginal bytes per point ({MEMORY_STOPS[0]:g} s -> {MEMORY_STOPS[-1]:g} s): "
              f"{marginal[label]:.0f}")
    hit = marginal["master"] <= BYTES_TARGET
    ok &= hit
    print(f"  target: <= {BYTES_TARGET:g} bytes per point: {'ok' if hit else 'MISSED'}")
    print("\nsweep --engine fmu: runs per CPU second (6 SMC2 runs, paper disturbances)")
    for label, r in runs_per_s.items():
        print(f"  {label:<12} {r:6.2f}")
    print("\nratios (targets of issue 14)")
    for name, value in ratios.items():
        op, target = RATIO_TARGETS[name]
        hit = value <= target if op == "<=" else value >= target
        ok &= hit
        print(f"  {name:<36} {value:6.2f}   target {op} {target:g}   {'ok' if hit else 'MISSED'}")
    print("\nwall time, 20 s (docs)")
    rss = memory["master"][str(LONG)]["rss_growth_mb"]
    for name, times in wall.items():
        hit = min(times) <= WALL_TARGETS[name]
        ok &= hit
        print(f"  {name:<16} {min(times):7.3f} s   target <= {WALL_TARGETS[name]:.1f} s   {'ok' if hit else 'MISSED'}")
    ok &= rss <= RSS_TARGET_MB
    print(f"  {'peak RSS growth':<16} {rss:7.1f} MB  target <= {RSS_TARGET_MB:.0f} MB   "
          f"{'ok' if rss <= RSS_TARGET_MB else 'MISSED'}")
    if args.json:
        record = {
            "machine": where, "repeat": args.repeat, "ok": bool(ok), "base": None if base is None else args.base,
            "rss_growth_mb": rss, "rss_target_mb": RSS_TARGET_MB,
            "results": {name: {"runs_s": times, "best_s": min(times), "median_s": statistics.median(times),
                               "target_s": WALL_TARGETS[name], "ok": min(times) <= WALL_TARGETS[name]}
                        for name, times in wall.items()},
            "per_step_us": steps, "ratios": ratios,
            "ratio_targets": {k: list(v) for k, v in RATIO_TARGETS.items()},
            "memory": memory, "marginal_bytes_per_point": marginal, "bytes_target": BYTES_TARGET,
            "runs_per_cpu_s": runs_per_s, "raw": raw}
        path = Path(args.json)
        records = json.loads(path.read_text()).get("records", []) if path.exists() else []
        # the last KEEP records of this benchmark (the docs quote ranges over them); records of
        # the earlier benchmark, which measured other things, are not kept
        records = [r for r in records if "per_step_us" in r]
        write_json(path, {"records": (records + [record])[-KEEP:]})
        print(f"wrote {args.json} ({min(len(records) + 1, KEEP)} records)")
    sys.stdout.flush()
    return 0 if ok else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    os._exit(code)  # see the worker: no shared-library destructors at exit
