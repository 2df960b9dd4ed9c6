"""An exclusive lock on a session folder for ``run``, ``capture`` and ``report``.

Two commands writing one session at once lose data (one run's checkpoint replaces the other's).
The lock is ``fcntl.flock`` on ``SESSION/.workbench.lock``, which holds the holder's PID and
command. The kernel drops a flock when its holder dies, so a lock file left by a killed process
is simply taken over; a live holder makes the second command stop with one line naming its PID.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path
from typing import Iterator

from workbench.errors import UserError
from workbench.sessions.config import no_session_file

LOCK_FILE = ".workbench.lock"
_held: set[int] = set()  # lock descriptors of this process


def _close_in_child() -> None:
    """A forked worker must not keep the parent's lock alive after the parent is gone."""
    for fd in list(_held):
        try:
            os.close(fd)
        except OSError:
            pass
    _held.clear()


os.register_at_fork(after_in_child=_close_in_child)


def _holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return os.read(fd, 200).decode("utf-8", "replace").strip() or "another process"
    except OSError:
        return "another process"


@contextlib.contextmanager
def session_lock(folder: str | Path, command: str) -> Iterator[Path]:
    """Hold the lock of ``folder`` while the block runs; UserError if it is held or unwritable."""
    folder = Path(folder)
    path = folder / LOCK_FILE
    if not folder.is_dir():
        raise no_session_file(folder)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        why = "read-only" if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM) else (exc.strerror or str(exc))
        raise UserError(f"{folder}: cannot write in the session folder ({why}); make it writable or copy the "
                        f"session to a writable place")
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"{folder}: in use by {_holder(fd)}; wait for it to finish or stop it") from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"`workbench {command}` (PID {os.getpid()})\n".encode())
        except OSError as exc:
            raise UserError(f"{folder}: cannot write in the session folder ({exc.strerror or exc}); free some "
                            "space or make it writable") from None
        _held.add(fd)
        yield path
    finally:
        _held.discard(fd)
        os.close(fd)  # releases the flock; the file stays (removing it would race a waiting locker)
