"""One writer at a time into a folder (``mwip-fmi build`` under pytest-xdist, two shells)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from mwip_fmi.cosim.files import folder_lock

fcntl = pytest.importorskip("fcntl", reason="the POSIX lock (Windows uses msvcrt.locking)")

_TRY = """
import fcntl, os, sys
fd = os.open(sys.argv[1], os.O_RDWR)
try:
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
except BlockingIOError:
    sys.exit(7)
"""


def _other_process_gets_it(folder) -> bool:
    r = subprocess.run([sys.executable, "-c", _TRY, str(folder / ".lock")], timeout=60)
    assert r.returncode in (0, 7), r
    return r.returncode == 0


def test_the_lock_keeps_other_processes_out_until_released_and_is_reentrant(tmp_path):
    folder = tmp_path / "build"
    with folder_lock(folder):
        assert not _other_process_gets_it(folder)
        with folder_lock(folder):  # the same process again: no deadlock
            assert not _other_process_gets_it(folder)
        assert not _other_process_gets_it(folder)  # still held by the outer block
    assert _other_process_gets_it(folder)
