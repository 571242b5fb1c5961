"""Command line: ``mwip-fmi build | simulate | run | info | reproduce | ...``."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _build(args: argparse.Namespace) -> int:
    from .build import build_fmus, build_ssps, fmu_dir, ssp_table, table

    out = Path(args.out)
    infos = build_fmus(out, force=args.force)
    print(table(infos))
    print(f"FMUs in {fmu_dir(out)}\n")
    if not all(i.ok for i in infos):
        return 1
    sinfos = build_ssps(out)
    print(ssp_table(sinfos))
    print(f"SSP archives in {out / 'ssp'}")
    return 0 if all(i.ok for i in sinfos) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mwip-fmi", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build and validate all FMUs and SSP archives")
    b.add_argument("--out", default="build", help="output folder (default: build)")
    b.add_argument("--force", action="store_true", help="rebuild even if nothing changed")
    b.set_defaults(func=_build)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
