#!/usr/bin/env python3
"""How long the documented long commands take here: wall and CPU time, with the machine and its load.

    python benchmarks/time_commands.py [--only NAME ...] [--json benchmarks/results/commands.json]

Runs each command once from the repository root (FMUs built first) and appends a record
(wall s, CPU s of the command and its children, exit status, machine with load average) to the
JSON file, keeping the last 10 per command. The docs quote the range over those records
(docs/include.py), so a timing in the docs is always a measured one with its conditions.

Two commands are what a new user or CI waits for, each in a fresh clone of the committed tree
(beside a link to ``../shared``, as CI has it), outside this venv: ``ci`` is ``.ci/run`` (the
README's test command after the tool checks, with ``CI=true``), ``readme_main`` the README's
main job, its line read from the README.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from machine import machine, write_json  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KEEP = 10
COMMANDS = {
    "build": ["{python}", "build_fmu.py"],
    "build_force": ["{python}", "build_fmu.py", "--force"],
    "reproduce": ["mwip-fmi", "reproduce", "--out", "{tmp}/reproduce"],
    "tests": ["{python}", "-m", "pytest", "-q", "-p", "no:cacheprovider"],
    "tests_fast": ["{python}", "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow"],
    "test_modelica": ["{python}", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_modelica.py"],
    "test_docs": ["{python}", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_docs.py"],
    "compare_modelica": ["mwip-fmi", "compare-modelica", "--out", "{tmp}/modelica"],
    "ci": ["bash", ".ci/run"],
    "readme_main": ["bash", "-c", "{readme_main}"],
}
FRESH_CLONE = {"ci", "readme_main"}
"""Run in a fresh clone with the system's Python, not from this checkout and its venv."""


def readme_command(label: str) -> str:
    """The README's first-block command under the comment starting with ``# <label>``."""
    lines = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    for comment, command in zip(lines, lines[1:]):
        if comment.startswith(f"# {label}"):
            return command
    raise SystemExit(f"README.md: no '# {label}' line in its first bash block")


def fresh_clone(tmp: str) -> Path:
    """A clone of HEAD in ``tmp/main``, with ``tmp/shared`` linking to this checkout's ``../shared``."""
    clone = Path(tmp) / "main"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    if (ROOT.parent / "shared").is_dir():
        (Path(tmp) / "shared").symlink_to(ROOT.parent / "shared")
    return clone


def _outside_venv(env: dict[str, str]) -> dict[str, str]:
    venv = os.environ.get("VIRTUAL_ENV") or sys.prefix
    path = [d for d in env.get("PATH", "").split(os.pathsep) if d and not d.startswith(venv)]
    return {**{k: v for k, v in env.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")},
            "PATH": os.pathsep.join(path), "CI": "true"}


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _commit() -> str | None:
    """The measured tree's commit, so that a timing can be told from one of older code."""
    p = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return p.stdout.strip() or None if p.returncode == 0 else None


def time_command(name: str, tmp: str) -> dict:
    fresh = name in FRESH_CLONE
    argv = [a.format(python=sys.executable, tmp=tmp, readme_main=readme_command("main job") if fresh else "")
            for a in COMMANDS[name]]
    cwd = fresh_clone(tmp) if fresh else ROOT
    where = machine()
    cpu0, t0 = _cpu_children(), time.perf_counter()
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""),
               MPLBACKEND="Agg")
    if fresh:
        env = _outside_venv(env)
    # SIGINT as in a terminal: a background shell starts jobs with it ignored, which the Ctrl-C tests notice
    p = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wall, cpu = time.perf_counter() - t0, _cpu_children() - cpu0
    rec = {"wall_s": wall, "cpu_s": cpu, "exit": p.returncode, "machine": where, "commit": _commit(),
           "load_avg_end": list(os.getloadavg()), "output_tail": (p.stdout + p.stderr)[-1500:] if p.returncode else ""}
    summary = re.findall(r"^=+ (.*) in ([\d.]+)s\b", p.stdout, re.M)  # pytest's last line
    if summary:
        rec["pytest"] = {"summary": summary[-1][0], "wall_s": float(summary[-1][1])}
    return rec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=list(COMMANDS), help="time only this command (repeatable)")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "commands.json"), metavar="PATH")
    args = ap.parse_args()
    path = Path(args.json)
    data = json.loads(path.read_text()) if path.exists() else {}
    for name in args.only or list(COMMANDS):
        with tempfile.TemporaryDirectory() as tmp:
            rec = time_command(name, tmp)
        data.setdefault(name, []).append(rec)
        data[name] = data[name][-KEEP:]
        write_json(path, data)
        load = rec["machine"]["load_avg"]
        print(f"{name:<18} {rec['wall_s']:8.1f} s wall {rec['cpu_s']:8.1f} s CPU  exit {rec['exit']}  "
              f"load {load[0]:.1f} at the start", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
