"""``mwip-fmi linearize``: the plant's A, B, C, D at an operating point, exact (forward mode over
the traced core, :mod:`mwip_fmi.core.linearization`), printed with their units; or those of a
Model Exchange FMU, from its own directional derivatives (:mod:`mwip_fmi.linearize_fmu`).

    mwip-fmi linearize --at dth_w=7            # the equilibrium x*(7 rad/s) (eq. 4) and its holding torque
    mwip-fmi linearize --at th_b=0.1 --at tau=0 --set m_b=200
    mwip-fmi linearize build/fmus/standalone/MwipPlantME.fmu --at dth_w=7

States q = (th_w, th_b, dth_w, dth_b), inputs u = (tau, tau1), outputs the measured states
(th_w_meas, ...: the state plus noise, so C = I and D = 0 at zero noise, from the traced
measurement).  It linearizes the plant model the plant FMUs are generated from, with the FMUs'
default parameters unless ``--set`` changes them.
"""
from __future__ import annotations

import argparse
from typing import Any, Sequence

import numpy as np

from .core import signals as sig
from .core.linearization import INPUTS, STATES, Linearization, linearize
from .core.params import ParameterError, PlantParams
from .core.plant import measure
from .core.trace import Tape
from .linearize_fmu import matrix_lines, unit_per, linearize_fmu, operating_point, report as fmu_report

UNITS = {s.name: s.unit for s in sig.STATES} | {"tau": "N.m", "tau1": "N.m"}
DER_UNITS = {"th_w": "rad/s", "th_b": "rad/s", "dth_w": "rad/s2", "dth_b": "rad/s2"}
OUTPUTS = sig.MEASURED_NAMES


def output_matrices() -> tuple[np.ndarray, np.ndarray]:
    """C = d(measured)/dq and D = d(measured)/du, from the traced measurement at zero noise."""
    tape = Tape("cm")
    q, n = tape.inputs("q0", "q1", "q2", "q3"), tape.inputs("n0", "n1", "n2")
    y = [tape.operand(v) for v in measure(tuple(q), n)]
    values = {**{f"q{i}": 0.0 for i in range(4)}, **{f"n{i}": 0.0 for i in range(3)}}
    _, C = tape.jvp(values, {f"q{i}": np.eye(4)[i] for i in range(4)}, y)
    return C, np.zeros((len(y), len(INPUTS)))


def report(lin: Linearization, C: np.ndarray, D: np.ndarray) -> str:
    point = ", ".join(f"{n} = {v:.6g} {UNITS[n]}" for n, v in zip((*STATES, *INPUTS), (*lin.q0, *lin.u0)))
    der = [f"der({s})" for s in STATES]
    lines = [f"operating point: {point}",
             f"dq/dt there: {', '.join(f'{v:.6g}' for v in lin.f0)}", ""]
    lines += matrix_lines("A", lin.A, der, STATES, lambda r, c: unit_per(DER_UNITS[r[4:-1]], UNITS[c])) + [""]
    lines += matrix_lines("B", lin.B, der, INPUTS, lambda r, c: unit_per(DER_UNITS[r[4:-1]], UNITS[c])) + [""]
    lines += matrix_lines("C", C, OUTPUTS, STATES, lambda r, c: unit_per(UNITS[r.removesuffix("_meas")], UNITS[c])) + [""]
    lines += matrix_lines("D", D, OUTPUTS, INPUTS, lambda r, c: unit_per(UNITS[r.removesuffix("_meas")], UNITS[c]))
    return "\n".join(lines)


def _pairs(items: Sequence[str] | None, what: str, booleans: bool = False) -> dict[str, Any]:
    """NAME=NUMBER pairs (``booleans``: NAME=true / false too)."""
    out: dict[str, Any] = {}
    for item in items or ():
        for part in item.split(","):
            name, eq, value = part.partition("=")
            word = value.strip().lower()
            try:
                out[name.strip()] = (word == "true") if booleans and word in ("true", "false") else float(value)
            except ValueError:
                raise ParameterError(f"{what} {part!r}: expected NAME=NUMBER") from None
            if not eq:
                raise ParameterError(f"{what} {part!r}: expected NAME=NUMBER")
    return out


def _run(args: argparse.Namespace) -> int:
    if args.fmu:
        lin = linearize_fmu(args.fmu, _pairs(args.at, "--at"), _pairs(args.set, "--set", booleans=True), args.method)
        print(fmu_report(lin), end="")
        return 0
    p = PlantParams().replace(**_pairs(args.set, "--set")) if args.set else PlantParams()
    q, tau, tau1 = operating_point(p, _pairs(args.at, "--at"))
    print(report(linearize(p, q, tau, tau1), *output_matrices()))
    return 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``linearize`` subcommand to ``mwip-fmi``'s subparsers."""
    p = subparsers.add_parser("linearize", help="A, B, C, D at an operating point: of the plant model (exact), or of "
                              "a Model Exchange FMU", description=__doc__.split("\n\n")[0])
    p.add_argument("fmu", nargs="?", metavar="FMU",
                   help="a Model Exchange FMU (FMI 2.0 or 3.0) to linearize through its own directional derivatives "
                        "(finite differences if it has none); without it, the plant model of the core")
    p.add_argument("--at", action="append", metavar="NAME=VALUE",
                   help="operating point: dth_w=7 is the equilibrium at 7 rad/s with its holding torque; "
                        "th_w, th_b, dth_b, tau, tau1 override (repeatable, or comma-separated); "
                        "with an FMU, any of its states and Real inputs (the others at their start values)")
    p.add_argument("--set", action="append", metavar="PARAM=VALUE",
                   help="a plant parameter other than its default, e.g. m_b=200 (repeatable); with an FMU, any of "
                        "its parameters (true / false for a Boolean)")
    p.add_argument("--method", choices=("auto", "directional", "fd"), default="auto",
                   help="with an FMU: its directional derivatives where it provides them, else central finite "
                        "differences (auto); or insist on one")
    p.set_defaults(func=_run)
    return p
