"""Safe output files: never half-written, never overwritten by surprise.

Every writer in the package goes through :func:`atomic_output`: the content is
written to a temporary file in the target's folder and renamed over the target
only when complete, so a crash or Ctrl-C leaves the old file (or none). Any
operating-system failure while doing so (read-only folder, full disk, a path
that is a folder or lies under a file) becomes one :class:`UserError` naming the
path and the fix, and folders made for the output are removed again. Writers of a
folder of files create it with :func:`creating_folder`, which removes it again when
the writer fails. :func:`check_output_path` runs the same checks before any work,
so a long job does not fail at its last step.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from workbench.errors import UserError


def check_overwrite(path: str | os.PathLike, force: bool) -> Path:
    """Raise :class:`UserError` if ``path`` exists and ``force`` is false."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path} is a folder; give a file name")
    if path.exists() and not force:
        raise UserError(f"{path} already exists; pass --force to overwrite it")
    return path


def check_output_path(path: str | os.PathLike, force: bool = False) -> Path:
    """Check, before any work, that a file can be written at ``path``: not a folder, not
    existing unless ``force``, and its nearest existing parent a writable folder (missing
    folders below it are created by the writer). Raises :class:`UserError` otherwise."""
    path = check_overwrite(path, force)
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UserError(f"{path}: {parent} is a file, not a folder; choose another output path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{path}: cannot write in {parent} (permission denied); choose another output "
                        "folder or fix its permissions")
    return path


def output_error(path: str | os.PathLike, exc: OSError) -> UserError:
    """The one-line :class:`UserError` for an operating-system failure writing ``path``."""
    path = Path(path)
    code = exc.errno
    if code == errno.ENOSPC or code == errno.EDQUOT:
        return UserError(f"{path}: the disk is full; free some space and rerun (nothing was written)")
    if code == errno.EROFS:
        return UserError(f"{path}: the file system is read-only; choose another output folder")
    if code in (errno.EACCES, errno.EPERM):
        return UserError(f"{path}: permission denied; choose another output folder or fix its permissions")
    if code == errno.EISDIR:
        return UserError(f"{path} is a folder; give a file name")
    if code in (errno.ENOTDIR, errno.EEXIST):
        return UserError(f"{path}: a part of this path is a file, not a folder; choose another output path")
    if code == errno.ENAMETOOLONG:
        return UserError(f"{path}: the file name is too long; choose a shorter one")
    return UserError(f"{path}: cannot write ({exc.strerror or exc}); choose another output path")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    The temporary file keeps the target's suffix so that libraries which pick
    a format from the extension (OpenCV, matplotlib) still work. On any
    exception the temporary file is removed and ``path`` is untouched; an
    ``OSError`` about the output (creating the folder, writing the temporary
    file, renaming it) is raised as :func:`output_error`.
    """
    path = check_overwrite(path, force)
    made = _missing_top(path.parent)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:64]}.", suffix=f".part{path.suffix}", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        _remove_empty(path.parent, made)
        raise output_error(path, exc)
    tmp_path = Path(tmp)
    done = False
    try:
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        yield tmp_path
        os.replace(tmp_path, path)
        done = True
    except OSError as exc:
        if exc.filename not in (None, str(tmp_path), str(path)):
            raise  # about some other file (an input read inside the block): not ours to relabel
        raise output_error(path, exc)
    finally:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if not done:
            _remove_empty(path.parent, made)


def _missing_top(folder: Path) -> Path | None:
    """The outermost missing folder on the way to ``folder`` (``folder`` itself if only it is
    missing), or None if ``folder`` exists: what a ``mkdir(parents=True)`` would create."""
    top = None
    while not folder.exists() and folder != folder.parent:
        top, folder = folder, folder.parent
    return top


def _remove_empty(folder: Path, top: Path | None) -> None:
    """Remove ``folder`` and its parents up to ``top`` (the folders a writer created) while empty."""
    if top is None:
        return
    while True:
        try:
            folder.rmdir()
        except OSError:
            return
        if folder == top or folder == folder.parent:
            return
        folder = folder.parent


@contextlib.contextmanager
def creating_folder(path: str | os.PathLike, keep_if: str = "") -> Iterator[Path]:
    """Create the output folder ``path`` (and missing parents) for a writer of several files.

    If the block fails (a full disk, Ctrl-C, any exception), the folders it created are removed
    with everything in them, so a failed writer leaves nothing half-written; with ``keep_if`` (a
    glob relative to the outermost created folder, e.g. ``"frames/*.png"``) they are kept when it
    matches a file: data that cannot be made again, such as captured frames. A folder that
    existed before is never removed. Creating it raises :func:`output_error` on an ``OSError``.
    """
    path = Path(path)
    made = _missing_top(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if made is not None:
            shutil.rmtree(made, ignore_errors=True)
        raise output_error(path, exc) from None
    try:
        yield path
    except OSError as exc:
        _discard(made, keep_if)
        target = Path(os.fsdecode(exc.filename)) if isinstance(exc.filename, (str, bytes)) else None
        if target is None or not target.is_relative_to(path):
            raise  # about some other file (an input): not ours to relabel
        raise output_error(target, exc) from None
    except BaseException:
        _discard(made, keep_if)
        raise


def _discard(made: Path | None, keep_if: str) -> None:
    if made is not None and not (keep_if and any(made.glob(keep_if))):
        shutil.rmtree(made, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, force: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, force) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_files_atomic(contents: dict[Path, bytes]) -> None:
    """Write a set of files all or nothing: every one into a temporary folder beside the first,
    then each renamed into place in order (put the file that marks the set complete last). On any
    error (a full disk) nothing is left behind and no target changes; an OSError becomes the one-line
    :class:`UserError` of :func:`output_error`. Overwrites: check with :func:`check_overwrite` first."""
    if not contents:
        return
    first = next(iter(contents))
    made = _missing_top(first.parent)
    try:
        first.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{first.stem}.", suffix=".part", dir=first.parent))
    except OSError as exc:
        _remove_empty(first.parent, made)
        raise output_error(first, exc) from None
    target = first
    try:
        staged = []
        for i, (path, data) in enumerate(contents.items()):
            target = path
            part = tmp / f"{i:04d}{path.suffix}"
            part.write_bytes(data)
            os.chmod(part, 0o666 & ~_umask())
            staged.append((part, path))
        for part, path in staged:
            target = path
            path.parent.mkdir(parents=True, exist_ok=True)
            os.replace(part, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_empty(first.parent, made)
        raise output_error(target, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
