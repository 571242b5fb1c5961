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


def _other_process_gets_it(folder, name: str = ".lock") -> bool:
    r = subprocess.run([sys.executable, "-c", _TRY, str(folder / name)], timeout=60)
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


def test_another_thread_waits_for_the_lock_as_another_process_does(tmp_path):
    import threading
    import time

    folder, order = tmp_path / "build", []

    def other():
        with folder_lock(folder, "x.lock"):
            order.append("other")

    with folder_lock(folder, "x.lock"):
        t = threading.Thread(target=other)
        t.start()
        time.sleep(0.3)  # long enough for the thread to have got the lock, were it not held
        order.append("first")
        assert not _other_process_gets_it(folder, "x.lock")
        with folder_lock(folder, "y.lock"):  # another name in the same folder: a lock of its own
            assert not _other_process_gets_it(folder, "y.lock")
        assert _other_process_gets_it(folder, "y.lock")
    t.join(timeout=60)
    assert order == ["first", "other"]


# a compiler that says each time it runs (and takes a while): `cc SOURCE -o OUT` copies SOURCE
_CC = """#!/bin/sh
echo run >> "$CC_LOG"
sleep 0.5
cp "$1" "$3"
"""


@pytest.mark.parametrize("workers", ["threads", "processes"])
def test_builds_side_by_side_compile_each_binary_once(tmp_path, monkeypatch, workers):
    """Two builds asking the compile cache for the same binary at once: one compiles, the other
    waits and copies it (the test suite's session build and the wheel's build run side by side)."""
    from mwip_fmi.fmu.runtime import COMPILE_CACHE_ENV, compile_cached

    cc, log, src = tmp_path / "cc", tmp_path / "cc.log", tmp_path / "model.c"
    cc.write_text(_CC)
    cc.chmod(0o755)
    src.write_text("int x;\n")
    monkeypatch.setenv("CC_LOG", str(log))
    monkeypatch.setenv(COMPILE_CACHE_ENV, str(tmp_path / "cache"))
    outs = [tmp_path / f"b{i}" / "model.so" for i in range(2)]
    for o in outs:
        o.parent.mkdir()
    if workers == "threads":
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(2) as pool:
            rs = list(pool.map(lambda o: compile_cached([str(cc), str(src), "-o", str(o)], o, [src],
                                                        [o.parent]), outs))
        assert all(r.returncode == 0 for r in rs)
    else:
        code = ("import sys; from pathlib import Path; from mwip_fmi.fmu.runtime import compile_cached; "
                "o = Path(sys.argv[4]); sys.exit(compile_cached(sys.argv[1:5], o, [Path(sys.argv[2])], [o.parent])"
                ".returncode)")
        ps = [subprocess.Popen([sys.executable, "-c", code, str(cc), str(src), "-o", str(o)]) for o in outs]
        assert [p.wait(timeout=120) for p in ps] == [0, 0]
    assert log.read_text().split() == ["run"]  # compiled once
    assert all(o.read_text() == "int x;\n" for o in outs)
    src.write_text("int y;\n")  # other bytes: compiled again
    assert compile_cached([str(cc), str(src), "-o", str(outs[0])], outs[0], [src], [outs[0].parent]).returncode == 0
    assert log.read_text().split() == ["run", "run"] and outs[0].read_text() == "int y;\n"
