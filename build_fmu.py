#!/usr/bin/env python3
"""Build every mwip-fmi FMU (and SSP archive), validate them, print where they are.

    python build_fmu.py [--out DIR] [--force]

Exits non-zero if any FMU or SSP fails validation.
"""
import sys

from mwip_fmi.cli import main

if __name__ == "__main__":
    sys.exit(main(["build", *sys.argv[1:]]))  # loads no FMU binary: a normal exit is safe
