"""Where the chunks of a study run: in process, a local process pool, or Dask distributed.

Each executor maps :func:`~mwip_fmi.studies.plan.run_chunk` over chunks of run indices and
yields each chunk's rows as it finishes, keeping only a bounded number of chunks in flight
(so a study of 10^8 runs is never materialised).  ``close(cancel=True)`` stops at once:
queued chunks are dropped and busy workers are ended (what Ctrl-C needs).
"""
from __future__ import annotations

import contextlib
import logging
import signal
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterable, Iterator, Sequence

from ..core.params import ParameterError
from .plan import run_chunk

Rows = list[dict[str, Any]]
DASK_MISSING = 'Dask is not installed; install the extra: pip install "mwip-fmi[dask]"'


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the main process, which stops them (no tracebacks from workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_init(parent: int) -> None:
    """A local worker: Ctrl-C is the main process' business, and the worker ends with it even when
    it is killed with SIGKILL (Linux: the kernel sends SIGTERM on the parent's death)."""
    import os
    import sys

    _ignore_sigint()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the main process' handler (forked after it was set)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)


def worker_pool(jobs: int) -> ProcessPoolExecutor:
    """A process pool of ``jobs`` workers that leave Ctrl-C to this process and end when it ends,
    however it ends (:func:`_worker_init`)."""
    import os

    return ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init, initargs=(os.getpid(),))


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """End the pool's workers now, busy or not (ProcessPoolExecutor cannot end busy workers; without
    this a Ctrl-C waits for every running task)."""
    for p in list((getattr(pool, "_processes", None) or {}).values()):
        p.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def pool_of(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """:func:`worker_pool` for a ``with`` block: an exception in the block (Ctrl-C) ends the
    workers at once instead of waiting for their tasks."""
    pool = worker_pool(jobs)
    try:
        yield pool
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


class InProcess:
    """One chunk after another in this process (``--jobs 1``)."""

    workers = 1

    def map(self, spec: dict[str, Any], chunks: Iterable[Sequence[int]]) -> Iterator[Rows]:
        for c in chunks:
            yield run_chunk(spec, c)

    def close(self, cancel: bool = False) -> None:
        pass


class LocalPool:
    """A process pool of ``jobs`` workers (the default executor)."""

    def __init__(self, jobs: int) -> None:
        self.workers = jobs
        self.pool = worker_pool(jobs)

    def map(self, spec: dict[str, Any], chunks: Iterable[Sequence[int]]) -> Iterator[Rows]:
        return _bounded(lambda c: self.pool.submit(run_chunk, spec, list(c)), chunks, 2 * self.workers,
                        lambda fs: wait(fs, return_when=FIRST_COMPLETED).done)

    def close(self, cancel: bool = False) -> None:
        if cancel:
            stop_pool(self.pool)
        else:
            self.pool.shutdown(wait=True)


class DaskExecutor:
    """Dask distributed: an existing scheduler (``tcp://HOST:PORT``) or a LocalCluster of ``workers``."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, **cluster: Any) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ParameterError(DASK_MISSING) from None
        self.cluster = None
        if scheduler:
            # Dask's own connect timeout (distributed.comm.timeouts.connect, 30 s unless configured,
            # e.g. DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s): one setting for the user to change
            self.client = Client(scheduler)
        else:
            opts = dict(n_workers=workers, threads_per_worker=1, dashboard_address=":0", silence_logs=logging.ERROR)
            opts.update(cluster)
            with _workers_ignore_sigint():
                self.cluster = LocalCluster(**opts)
            self.client = Client(self.cluster)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})) or (workers or 1))

    def map(self, spec: dict[str, Any], chunks: Iterable[Sequence[int]]) -> Iterator[Rows]:
        from distributed import wait as dwait

        def wait_some(fs: set) -> set:
            while True:  # polled: a Ctrl-C held during one wait is acted on when it returns
                with deferred_signals():
                    try:
                        return dwait(fs, timeout=POLL_S, return_when="FIRST_COMPLETED").done
                    except TimeoutError:
                        pass

        def result(f: Any) -> Rows:
            with deferred_signals():
                return f.result()

        return _bounded(lambda c: self.client.submit(run_chunk, spec, list(c), pure=False), chunks,
                        2 * self.workers, wait_some, result)

    def close(self, cancel: bool = False) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


@contextlib.contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Start processes with Ctrl-C ignored (inherited through exec; asyncio and Python then leave it
    so), as :func:`_ignore_sigint` does for the local pool: a terminal's Ctrl-C reaches the whole
    process group, and only the main process must act on it (else every Dask worker prints a
    KeyboardInterrupt traceback)."""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may change signal handlers (and only it gets Ctrl-C)
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


POLL_S = 0.25


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold Ctrl-C and a Python SIGTERM handler until the block ends, then run the handler.

    Dask's blocking calls (``wait``, ``Future.result``) wait in ``distributed.utils.sync``; a
    KeyboardInterrupt raised inside it schedules a ``cancel`` on the event loop that, before the
    loop has started the call, fails with a NameError and prints its traceback (distributed
    2026.11).  Raised here, after the call has returned, the interrupt is an ordinary one.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread gets signals (and may set their handlers)
        return
    caught: list[tuple[int, Callable]] = []
    held = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):
            held[sig] = handler
            signal.signal(sig, lambda signum, frame, h=handler: caught.append((signum, h)))
    try:
        yield
    finally:
        for sig, handler in held.items():
            signal.signal(sig, handler)
        if caught:
            signum, handler = caught[0]
            handler(signum, None)


def _bounded(submit: Callable[[Sequence[int]], Any], chunks: Iterable[Sequence[int]], inflight: int,
             wait_some: Callable[[set], set], result: Callable[[Any], Rows] = lambda f: f.result()
             ) -> Iterator[Rows]:
    """Keep at most ``inflight`` chunks submitted; yield each one's rows as it finishes."""
    it = iter(chunks)
    pending: set = set()
    try:
        while True:
            while len(pending) < inflight:
                c = next(it, None)
                if c is None:
                    break
                pending.add(submit(c))
            if not pending:
                return
            for f in wait_some(pending):
                pending.discard(f)
                yield result(f)
    finally:
        for f in pending:
            f.cancel()


def make(jobs: int | None = None, scheduler: str | None = None, workers: int | None = None,
         **cluster: Any) -> InProcess | LocalPool | DaskExecutor:
    """The executor the options ask for; no Dask option keeps the local pool (no Dask needed)."""
    import os

    if scheduler and workers:
        raise ParameterError("give --scheduler (an existing cluster) or --workers (a local one), not both")
    if (scheduler or workers) and jobs:
        raise ParameterError("--jobs is for the local pool; with Dask the workers are the cluster's")
    cap = max(64, 4 * (os.cpu_count() or 1))  # processes: beyond this a typo, not a plan (each loads numpy)
    if workers is not None and workers < 1:
        raise ParameterError(f"--workers {workers}: must be >= 1")
    if workers is not None and workers > cap:
        raise ParameterError(f"--workers {workers}: at most {cap} local workers (4 x this machine's CPUs, at least "
                             "64); for more, start a cluster and give --scheduler")
    if jobs is not None and jobs > cap:
        raise ParameterError(f"--jobs {jobs}: at most {cap} processes (4 x this machine's CPUs, at least 64)")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise ParameterError(f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:PORT")
    if scheduler or workers:
        return DaskExecutor(scheduler, workers, **cluster)
    if jobs is not None and jobs < 1:
        raise ParameterError(f"--jobs {jobs}: must be >= 1")
    jobs = jobs or max(1, os.cpu_count() or 1)
    return InProcess() if jobs == 1 else LocalPool(jobs)
