"""Run independent per-frame jobs on every core, reporting progress.

Front ends pass a ``progress(done, total)`` callback (a CLI bar, a Textual
ProgressBar); the core never prints.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

ProgressCallback = Callable[[int, int], None]


def default_workers() -> int:
    """Number of worker processes to use by default: one per core."""
    return max(1, os.cpu_count() or 1)


def imap_ordered(func: Callable[[T], R], items: Sequence[T], *, workers: int | None = None,
                 progress: ProgressCallback | None = None) -> Iterator[R]:
    """Yield ``func(item)`` for each item, in input order, using ``workers`` processes.

    ``func`` must be a picklable module-level function. With one worker (or one
    item) everything runs in this process, which keeps tracebacks simple.
    Stopping the iteration early (``break``, an exception, Ctrl-C) cancels the
    jobs not yet started.
    """
    workers = default_workers() if workers is None else max(1, int(workers))
    total = len(items)
    if progress:
        progress(0, total)
    if workers == 1 or total <= 1:
        for i, item in enumerate(items):
            yield func(item)
            if progress:
                progress(i + 1, total)
        return
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        futures = [pool.submit(func, item) for item in items]
        for i, fut in enumerate(futures):
            yield fut.result()
            if progress:
                progress(i + 1, total)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def map_ordered(func: Callable[[T], R], items: Sequence[T], *, workers: int | None = None,
                progress: ProgressCallback | None = None) -> list[R]:
    """List form of :func:`imap_ordered`."""
    return list(imap_ordered(func, items, workers=workers, progress=progress))
