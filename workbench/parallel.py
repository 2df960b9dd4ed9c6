"""Run independent per-frame jobs on every core, reporting progress.

Front ends pass a ``progress(done, total)`` callback (a CLI bar, a Textual
ProgressBar); the core never prints.

Worker processes are set up by :func:`_init_worker` (and OpenCV's thread count by the pool before
it forks them): one BLAS/OpenMP/OpenCV thread each (two
workers with two BLAS threads each on two cores only fight for them), Ctrl-C left to the parent
(which stops the pool and writes its checkpoint), and death with the parent: a parent killed with
``kill -9`` takes its workers with it instead of leaving orphans holding memory and the session lock.
"""

from __future__ import annotations

import collections
import ctypes
import os
import signal
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

import cv2

T = TypeVar("T")
R = TypeVar("R")

ProgressCallback = Callable[[int, int], None]

#: environment variables that cap the thread pools of BLAS / OpenMP builds
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_PR_SET_PDEATHSIG = 1


def default_workers() -> int:
    """Number of worker processes to use by default: one per core."""
    return max(1, os.cpu_count() or 1)


def _limit_loaded_blas() -> None:
    """One thread in every OpenBLAS already loaded in this process.

    Forked workers inherit numpy's and OpenCV's OpenBLAS with their thread count already set, so
    the environment variables alone come too late; this calls each library's own setter (what
    threadpoolctl does, without the dependency).
    """
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            libs = {line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line}
    except OSError:
        return
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_",
                     "openblas_set_num_threads64_"):
            setter = getattr(lib, name, None)
            if setter is not None:
                setter(1)
                break


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies; elsewhere poll the parent."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
            if os.getppid() != parent_pid:  # the parent died before prctl took effect
                os._exit(1)
            return
    except (OSError, AttributeError):
        pass

    def watch():
        import time
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _init_worker(parent_pid: int) -> None:
    """Initializer of every worker process (see the module docstring)."""
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    _limit_loaded_blas()


class WorkerPool:
    """One pool of worker processes for a whole job (a run and its summary share one).

    With one worker everything runs in this process, which keeps tracebacks simple. Use as a
    context manager; leaving it (normally, on an exception or Ctrl-C) cancels the jobs not yet
    started and waits for the ones running.
    """

    def __init__(self, workers: int | None = None):
        self.workers = default_workers() if workers is None else max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None
        self._cv_threads = 0

    def __enter__(self) -> "WorkerPool":
        if self.workers > 1:
            for var in THREAD_VARIABLES:  # for any library a worker loads later
                os.environ.setdefault(var, "1")
            # OpenCV's thread count is set here, before the fork, not in the worker: changing it in
            # a forked child whose parent had used OpenCV's thread pool deadlocks
            self._cv_threads = cv2.getNumThreads()
            cv2.setNumThreads(1)
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                             initargs=(os.getpid(),))
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            try:
                self._pool.shutdown(wait=True, cancel_futures=True)
            finally:
                self._pool = None
                cv2.setNumThreads(self._cv_threads)

    def imap(self, func: Callable[[T], R], items: Iterable[T], *, window: int | None = None) -> Iterator[R]:
        """Yield ``func(item)`` for each item in input order.

        At most ``window`` jobs (default 2 per worker) are in flight, so ``items`` may be a lazy
        iterator of large jobs (decoded video frames) without holding them all in memory.
        """
        if self._pool is None:
            for item in items:
                yield func(item)
            return
        window = max(1, window or 2 * self.workers)
        pending: collections.deque[Future] = collections.deque()
        it = iter(items)
        try:
            for item in it:
                pending.append(self._pool.submit(func, item))
                if len(pending) >= window:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for fut in pending:
                fut.cancel()


def imap_ordered(func: Callable[[T], R], items: Sequence[T], *, workers: int | None = None,
                 progress: ProgressCallback | None = None) -> Iterator[R]:
    """Yield ``func(item)`` for each item, in input order, using ``workers`` processes.

    ``func`` must be a picklable module-level function. With one worker (or one
    item) everything runs in this process. Stopping the iteration early (``break``,
    an exception, Ctrl-C) cancels the jobs not yet started.
    """
    total = len(items)
    workers = default_workers() if workers is None else max(1, int(workers))
    if progress:
        progress(0, total)
    with WorkerPool(1 if total <= 1 else workers) as pool:
        for i, result in enumerate(pool.imap(func, items, window=max(total, 1))):
            yield result
            if progress:
                progress(i + 1, total)
