"""Run independent per-frame jobs on every core, reporting progress.

Front ends pass a ``progress(done, total)`` callback (a CLI bar, a Textual
ProgressBar); the core never prints.

Workers are started by a *fork server* (:data:`START_METHOD`), not forked from the process that
asks for them. That process often runs threads - the TUI starts a run from a Textual worker thread
while its event loop, the Live tab's reader or another pane's job run on - and a child forked from
it would inherit every lock another thread held at that instant, held forever (a worker stuck in an
import, in OpenCV or in FFmpeg, and a run that never ends). The fork server is one single-threaded
process per parent, started at the first pool with :data:`PRELOAD` imported; each worker is a fork of
it. Measured (docs/benchmarks.md, "Worker start-up"): the first pool of a process takes about 1 s
more than a fork did (the server imports numpy, SciPy and OpenCV once; 1.05 s against 0.07 s at
load 4), later pools 0.08 s as before.
Job functions are imported by name in the workers, so a script that uses more than one worker
needs the ``if __name__ == "__main__":`` guard.

Every worker is set up by :func:`_init_worker`: one BLAS/OpenMP/OpenCV thread each (two workers
with two BLAS threads each on two cores only fight for them; OpenCV's count is set in the worker,
which is safe because the fork server never ran OpenCV's thread pool, and the parent's own count
is left alone), Ctrl-C left to the parent (which stops the pool and writes its checkpoint), and death
with the parent: a parent killed with ``kill -9`` takes its workers with it instead of leaving
orphans holding memory (a worker watches the parent's pidfd; the fork server and multiprocessing's
resource tracker exit once the parent and the workers are gone).
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import ctypes
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

import cv2

from workbench.errors import UserError

T = TypeVar("T")
R = TypeVar("R")

ProgressCallback = Callable[[int, int], None]

#: environment variables that cap the thread pools of BLAS / OpenMP builds
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: how worker processes start (see the module docstring); spawn where there is no fork server
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
#: imported once by the fork server, in order, so a worker starts without importing numpy and
#: OpenCV again; the first makes the server ignore Ctrl-C before the slow imports
#: (:mod:`workbench.forkserver_preload`). A script's own job functions are imported by each worker.
PRELOAD = ("workbench.forkserver_preload", "workbench.sessions.run")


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


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _die_with_parent(parent_pid: int) -> None:
    """End this worker as soon as the process that asked for it (``parent_pid``) ends.

    The worker is a child of the fork server, which outlives the parent while any worker holds its
    "alive" pipe, so the kernel's parent-death signal cannot do this; a daemon thread waits on a
    pidfd of the parent (Linux), elsewhere polls it every second.
    """
    try:
        pidfd = os.pidfd_open(parent_pid)
    except ProcessLookupError:  # the parent died before this worker started
        os._exit(1)
    except (AttributeError, OSError):
        pidfd = None

    def watch() -> None:
        if pidfd is not None:
            select.select([pidfd], [], [])  # readable once the parent has exited
        else:
            while _pid_alive(parent_pid):
                time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="workbench-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int) -> None:
    """Initializer of every worker process (see the module docstring)."""
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    _limit_loaded_blas()
    cv2.setNumThreads(1)


def _context():
    """The multiprocessing context of every pool (:data:`START_METHOD`, :data:`PRELOAD`)."""
    ctx = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))  # read when the server starts, at the first pool
    return ctx


def _one_thread_env() -> None:
    for var in THREAD_VARIABLES:  # inherited by the fork server (its numpy and OpenCV load with one
        os.environ.setdefault(var, "1")  # BLAS thread) and by anything a worker runs


def stop_fork_server(timeout_s: float = 5.0) -> None:
    """Stop this process's fork server and reap it (at exit; benchmarks call it before reading
    ``RUSAGE_CHILDREN``): the server and the workers it reaped then count in this process's CPU time
    and peak RSS of children, and no server outlives the process. The next pool starts a new one.
    A server still busy after ``timeout_s`` (importing :data:`PRELOAD` when a command stopped early)
    is killed; call it only with no pool open.
    """
    from multiprocessing import forkserver

    server = getattr(forkserver, "_forkserver", None)  # CPython's one server per process
    if server is None or getattr(server, "_forkserver_pid", None) is None:
        return
    try:  # private names of CPython 3.11-3.14: another Python leaves its server to exit by itself
        with server._lock:  # not while another thread starts a pool
            pid, alive_fd = server._forkserver_pid, server._forkserver_alive_fd
            # forgotten, so that the next pool starts a new server
            server._forkserver_pid = server._forkserver_alive_fd = server._forkserver_address = None
        os.close(alive_fd)  # the server exits when no process holds this pipe's write end
    except (AttributeError, TypeError, OSError):
        return
    end = time.monotonic() + timeout_s
    try:
        while not os.waitpid(pid, os.WNOHANG)[0]:
            if time.monotonic() > end:
                _kill_and_reap(pid)
                return
            time.sleep(0.01)
    except (ChildProcessError, ProcessLookupError):
        pass
    except KeyboardInterrupt:  # no server left behind by a Ctrl-C during the wait
        _kill_and_reap(pid)
        raise


def _kill_and_reap(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ChildProcessError, ProcessLookupError):
        pass


def _stop_fork_server_at_exit() -> None:
    """:func:`stop_fork_server` as the process exits: a Ctrl-C (or SIGINT) that lands during the
    short wait is the user's wish to stop, which is what is happening - no traceback."""
    try:
        stop_fork_server(1.0)
    except KeyboardInterrupt:
        pass


atexit.register(_stop_fork_server_at_exit)


def _unguarded_script_hint() -> str | None:
    """The user's own script run as ``__main__`` (not workbench's entry points), whose top level
    every worker re-runs as ``__mp_main__``: without a ``__main__`` guard it starts pools in them."""
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    if not path:
        return None
    package = os.path.dirname(os.path.abspath(__file__))
    here = os.path.abspath(path)
    return None if here.startswith(package + os.sep) or os.path.basename(here) == "workbench" else path


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (the pool's semaphores start it otherwise) with the
    process's own stderr. A front end may have replaced ``sys.stderr``: inside a Textual app it is an
    object whose ``fileno()`` is -1, which the tracker passes on to its child, so the TUI's first
    pool failed with "bad value(s) in fds_to_keep". The swap lasts only the tracker's start."""
    from multiprocessing import resource_tracker

    replaced = sys.stderr
    try:
        usable = replaced.fileno() >= 0
    except (AttributeError, OSError, ValueError):  # None, or a stream without a descriptor
        usable = False
    try:
        if not usable and sys.__stderr__ is not None:
            sys.stderr = sys.__stderr__
        resource_tracker.ensure_running()
    finally:
        sys.stderr = replaced


@contextlib.contextmanager
def _stop_signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM that arrive inside the block and deliver them, to the handlers that
    were in place, when it ends (main thread only: elsewhere signals cannot be handled anyway).

    They are also blocked in this thread's signal mask, which the fork server started in the block
    inherits across its exec: a Ctrl-C to the terminal's process group that reached the server
    while its interpreter started, before :mod:`workbench.forkserver_preload` could ignore SIGINT,
    printed the server's KeyboardInterrupt traceback (1 in 3 at load 12). The preload ignores SIGINT
    and unblocks both; a signal the mask held for this process is delivered when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    stops = (signal.SIGINT, signal.SIGTERM)
    before = {sig: signal.signal(sig, lambda s, _frame: held.append(s)) for sig in stops}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, stops)
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for number in dict.fromkeys(held):
            signal.raise_signal(number)


class WorkerPool:
    """One pool of worker processes for a whole job (a run and its summary share one).

    With one worker everything runs in this process, which keeps tracebacks simple. Use as a
    context manager; leaving it (normally, on an exception or Ctrl-C) cancels the jobs not yet
    started and waits for the ones running.
    """

    def __init__(self, workers: int | None = None):
        self.workers = default_workers() if workers is None else max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> "WorkerPool":
        if self.workers > 1:
            _one_thread_env()
            _start_resource_tracker()
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=_context(),
                                             initializer=_init_worker, initargs=(os.getpid(),))
            try:
                with _stop_signals_deferred():
                    self._start_workers()
            except BaseException:
                self.__exit__()
                raise
        return self

    def _start_workers(self) -> None:
        """Start every worker now (the executor would start one per early job): a worker the
        fork server is still starting when the parent stops finds the pool's semaphores gone and
        prints a traceback, so workers start only where a Ctrl-C waits for them."""
        assert self._pool is not None
        try:
            for fut in [self._pool.submit(os.getpid) for _ in range(self.workers)]:
                fut.result()
        except BrokenProcessPool as exc:
            script = _unguarded_script_hint()
            if script is None:
                return  # a worker killed as it started: the first job raises it where the caller handles it
            raise UserError(f"{script}: the worker processes could not start ({exc}); a script that runs workbench "
                            "with more than one worker must keep its code under `if __name__ == \"__main__\":` "
                            "(docs/sessions.md, \"Worker processes\")") from None

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            try:
                self._pool.shutdown(wait=True, cancel_futures=True)
            finally:
                self._pool = None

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

    ``func`` must be a module-level function (workers import it by name). With one worker (or one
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
