"""Files written safely: an output folder checked before a run, and files that are either complete
or absent (written under a temporary name beside the destination, then renamed)."""
from __future__ import annotations

import os
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


class OutputError(OSError):
    """An output folder that cannot be written (message names it)."""


def check_out_dir(out: str | Path, create: bool = True) -> Path:
    """Make sure files can be created in ``out`` (created if ``create``).  Called before a run
    with ``create=False``, so no result is lost to an unwritable folder and a failing input
    leaves nothing behind."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    if not create:
        folder = out
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(f"--out {out}: cannot write there ({folder} is not a writable folder)")
        return out
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return out


@contextmanager
def atomic_file(dest: Path) -> Iterator[Path]:
    """A fresh temporary file beside ``dest`` (created exclusively, so a planted symlink or
    another process's file is never followed), renamed onto ``dest`` when the block succeeds."""
    # the suffix keeps dest's, for writers that pick the format from it (matplotlib)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".part" + dest.suffix)
    os.close(fd)
    umask = os.umask(0o022)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make the result private
    try:
        yield Path(tmp)
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_HELD: dict[tuple[int, str], int] = {}


@contextmanager
def folder_lock(folder: Path, name: str = ".lock") -> Iterator[None]:
    """One writer at a time into ``folder`` across the processes of a machine (two shells that run
    ``mwip-fmi build``, the workers of ``pytest -n``): an advisory lock on ``folder/name``, held
    until the block ends (another ``name``: one of several things in the folder).  Reentrant
    within a thread; another thread of the process waits as another process does (the lock is
    taken on a file descriptor of its own).  Where the platform has no ``fcntl`` (Windows) it is
    ``msvcrt.locking`` on the same file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = (threading.get_ident(), str(folder.resolve() / name))
    if _HELD.get(key):
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    fd = os.open(folder / name, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX)
        except ImportError:  # Windows
            import msvcrt

            while True:
                try:
                    msvcrt.locking(fd, msvcrt.LK_LOCK, 1)  # retries for 10 s, then raises
                    break
                except OSError:
                    continue
        _HELD[key] = 1
        try:
            yield
        finally:
            _HELD.pop(key, None)
    finally:
        os.close(fd)  # closing releases the lock
