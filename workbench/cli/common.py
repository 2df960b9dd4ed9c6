"""Helpers shared by every CLI command: errors, JSON lines, progress, output paths.

This module is imported by ``workbench --help``: it must stay light (no numpy,
OpenCV or scipy at import time; see benchmarks/bench_cli_startup.py).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable

from workbench.errors import UserError
from workbench.jsonio import dumps

#: Seconds between two progress lines when stderr is not a terminal (a log, ``nohup``).
LOG_INTERVAL_S = 5.0


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keep the examples in epilogs as written."""


def _add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress bar or progress lines on stderr (errors are still printed)")


def add_command(subparsers, name: str, *, help: str, description: str, example: str, func: Callable):
    """Add a subcommand whose ``--help`` ends with an example; ``func(args) -> int``.
    Every command takes ``--quiet``."""
    parser = subparsers.add_parser(
        name,
        help=help,
        description=description,
        epilog="example:\n  " + "\n  ".join(example.strip().splitlines()),
        formatter_class=HelpFormatter,
    )
    parser.set_defaults(func=func)
    _add_quiet(parser)
    return parser


def add_group(subparsers, name: str, *, help: str, description: str, example: str, dest: str,
              metavar: str = "SUBCOMMAND"):
    """Add a command group (``workbench NAME SUB ...``) whose ``--help`` ends with an
    example; returns the group's subparsers for :func:`add_command`."""
    parser = subparsers.add_parser(
        name, help=help, description=description,
        epilog="example:\n  " + "\n  ".join(example.strip().splitlines()),
        formatter_class=HelpFormatter)
    return parser.add_subparsers(dest=dest, metavar=metavar)


# ---- output paths ---------------------------------------------------------------------
# argparse ``type=`` checks, so a path that cannot be written ends the command at once
# (exit 2, one line) before any work. Existing files are refused later, by the writers,
# unless --force.
def output_file(text: str, option: str = "--out") -> str:
    """An output file: not a folder, not under a file, in a folder we may write
    (missing folders are created): :func:`workbench.fileio.check_output_path`."""
    from workbench.fileio import check_output_path

    if Path(text).expanduser().is_dir():
        raise UserError(f"{option} {text} is a folder; give a file name inside it")
    try:
        check_output_path(Path(text).expanduser(), force=True)
    except UserError as exc:
        raise UserError(f"{option} {exc}") from None
    return text


def output_folder(text: str, option: str = "--out") -> str:
    """An output folder: an existing folder, or a path where one can be made."""
    path = Path(text).expanduser()
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {text} is a file; give a folder")
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UserError(f"{option} {text}: {parent} is a file, not a folder; choose another output folder")
    return text


def output_option(option: str, kind: Callable[..., str] = output_file) -> Callable[[str], str]:
    """An argparse ``type=`` for an output option other than ``--out`` (its messages name it)."""
    def check(text: str) -> str:
        return kind(text, option)
    check.__name__ = kind.__name__
    return check


def print_json(obj: Any) -> None:
    """Print one JSON object on one line to stdout."""
    print(dumps(obj), flush=True)  # workbench.jsonio: numpy allowed, NaN -> null


# ---- progress -------------------------------------------------------------------------
def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"


class Progress:
    """Progress of a long command on stderr.

    On a terminal: a bar redrawn in place. Otherwise (a log file, ``nohup``, a
    pipe): one line every ``interval_s`` seconds and one at the end, e.g.
    ``workbench run: 12/67 (18 %) after 10 s, about 46 s left``, so a log shows
    the job is alive (a job shorter than ``interval_s`` writes none). Nothing at all when :attr:`quiet` is set (``--quiet``).
    Core functions report through :meth:`callback` (``progress(done, total)``).
    """

    #: set by ``--quiet`` for the whole command (:func:`workbench.cli.main`)
    quiet = False

    def __init__(self, total: int, label: str, *, stream=None, interval_s: float = LOG_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic):
        self.total = max(int(total), 0)
        self.label = label
        self.done = 0
        self.stream = stream or sys.stderr
        self.enabled = not Progress.quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s
        self.clock = clock
        self.start = clock()
        self._last_line = self.start
        self._finished = False

    def advance(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        if self.tty:
            self._draw()
            return
        now = self.clock()
        complete = self.total and self.done >= self.total
        if complete and not self._finished:
            self._finished = True
            if now - self.start >= self.interval_s:  # a job of a second needs no log line
                self._line(now)
        elif not complete and now - self._last_line >= self.interval_s:
            self._line(now)

    def _line(self, now: float) -> None:
        self._last_line = now
        elapsed = now - self.start
        text = f"workbench {self.label}: {self.done}"
        if self.total:
            frac = self.done / self.total
            text += f"/{self.total} ({frac:.0%}) after {_duration(elapsed)}"
            if 0 < frac < 1:
                text += f", about {_duration(elapsed * (1 - frac) / frac)} left"
        else:
            text += f" done after {_duration(elapsed)}"
        self.stream.write(text + "\n")
        self.stream.flush()

    def _draw(self) -> None:
        width = 30
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * width))
        elapsed = self.clock() - self.start
        bar = "#" * filled + "-" * (width - filled)
        end = "\n" if self.done >= self.total else ""
        self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:5.1f}s{end}")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal (a log line was written at completion)."""
        if self.enabled and self.tty and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()

    def callback(self, done: int, total: int) -> None:
        """Adapter for core functions that report ``progress(done, total)``."""
        self.total = total
        self.advance(done - self.done)

