"""The exit codes of every mwip-fmi command and of the C hosts in chost/: one meaning each.

A script can tell a typo (2) from bad input (1) from a run that stopped early but wrote its
results (3).  chost/mwip_host.c and chost/mwip_host3.c use the same numbers.
"""
from __future__ import annotations

OK = 0
"""The command completed (a run reached its stop time, every check passed)."""
BAD_INPUT = 1
"""Bad input or a failed check: a missing file, a wrong name or value, an FMU that cannot load,
a verification that does not match.  A message on stderr names the problem."""
USAGE = 2
"""A usage error found by the option parser (an unknown option or choice, a missing value)."""
STOPPED = 3
"""The run stopped early: the body fell or an FMU returned an error; the results up to there are
written."""
INTERRUPTED = 130
"""Interrupted (Ctrl-C, SIGINT); what was finished is kept (sweeps and maps resume)."""
TERMINATED = 143
"""Stopped by SIGTERM (128 + 15): as for Ctrl-C, what was finished is written first."""
PIPE_CLOSED = 141
"""The reader of the output went away (``mwip-fmi info X | head``): 128 + SIGPIPE, as any Unix tool."""

CODES = {OK: "completed", BAD_INPUT: "bad input or a failed check (a message says which)",
         USAGE: "usage error (unknown option or choice, missing value)",
         STOPPED: "stopped early: the body fell or an FMU error; results written",
         INTERRUPTED: "interrupted (Ctrl-C); finished work kept",
         PIPE_CLOSED: "the reader of the output went away (a pipe into `head`); no traceback"}
"""The codes a user meets, in the words of every --help epilog and the docs."""


def epilog() -> str:
    """The 'exit codes' paragraph that ends every command's --help."""
    return "exit codes:\n" + "\n".join(f"  {code:<4} {text}" for code, text in CODES.items())
