"""The scriptable front end: ``workbench <command> ...``.

Each command module registers its parsers; command functions parse input,
call the core and present results. :class:`workbench.errors.UserError`
becomes one line on stderr and exit code 2.

Start-up is kept short (``workbench --help`` and ``marker info`` in about a
tenth of a second of CPU; benchmarks/bench_cli_startup.py): only the module of
the command being run is imported, and command modules import the core inside
their functions.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from workbench import __version__
from workbench.cli.common import HelpFormatter, Progress
from workbench.errors import UserError

EXAMPLES = """examples:
  workbench demo                                   # the whole pipeline on the built-in default
  workbench marker create --rows 4 --cols 4 --square-mm 45.6 --out markers/m228
  workbench marker fit --manipulator-width-mm 300 --margin-mm 20
  workbench detect photo.png --marker markers/m228.json --json
  workbench calibrate imgs/*.png --target chessboard:9x6:25 --out camera.yaml --report calib.pdf
  workbench live --camera camera.yaml --marker markers/m228.json --source 0
  workbench run sessions/yard-1 && workbench report sessions/yard-1
  workbench                                        # the terminal UI
"""

#: (command, module under workbench.cli that registers it, its one-line help), in the order
#: of `workbench --help`. tests/test_cli_help.py checks each help against the module's own.
COMMANDS = (
    ("marker", "marker", "design, print and convert CALTag markers"),
    ("detect", "detect", "find the CALTag marker's saddle points in images"),
    ("camera", "camera", "camera files: show, create from values, export to ROS"),
    ("calibrate", "calibrate", "calibrate a camera from images of a target"),
    ("pose", "session", "marker pose (R, t, angles, depth, sigmas) of images"),
    ("run", "session", "detection + pose on every frame of a session (resumable)"),
    ("capture", "session", "record frames from a camera, stream or video into a session"),
    ("live", "live", "live view: the marker tracked and posed at camera rate"),
    ("session", "session", "create session folders"),
    ("simulate", "simulate", "render synthetic frames and sessions with known truth"),
    ("report", "report", "site-acceptance PDF of a session that has been run"),
    ("study", "report", "design studies (marker size)"),
    ("demo", "report", "the whole pipeline on the built-in default marker"),
    ("rig", "rig", "several markers on a machine's links: joint angles, mount calibration"),
    ("tui", "tui", "the terminal UI over the whole workflow (also: `workbench` alone)"),
)
MODULES = tuple(dict.fromkeys(module for _, module, _ in COMMANDS))


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. With ``command`` (the first word of the command line)
    only that command's module is imported and the other commands are listed by
    name; without it every module registers (the whole tree, for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="CALTag marker design, camera calibration, pose estimation and "
        "site-acceptance reports for camera-based excavator monitoring.",
        epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = {module for name, module, _ in COMMANDS if name == command}
    for module in MODULES:
        if command is None or module in wanted:
            importlib.import_module(f"workbench.cli.{module}").register(sub)
    if command is not None:  # the others by name only (for `--help` and a mistyped command)
        for name, module, help_text in COMMANDS:
            if module not in wanted:
                sub.add_parser(name, help=help_text)
    _order(sub)
    return parser


def _order(sub: argparse._SubParsersAction) -> None:
    """List the commands in the order of :data:`COMMANDS` whichever module registered first."""
    rank = {name: i for i, (name, _, _) in enumerate(COMMANDS)}
    sub._choices_actions.sort(key=lambda a: rank.get(a.dest, len(rank)))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` console script; returns the exit code."""
    try:
        return _run(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:  # `workbench ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _first_word(argv: list[str]) -> str:
    words = [a for a in argv if not a.startswith("-")]
    return words[0] if words else ""


def _run(argv: list[str]) -> int:
    if not argv:
        argv = ["tui"]
    # Frames run in parallel processes, and the linear algebra is small: a BLAS thread
    # pool only costs start-up CPU (0.05-0.08 s per process here). The user's setting wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        parser = build_parser(_first_word(argv) or "")
        args = parser.parse_args(argv)  # output-path types (common.output_file) check here
        if not getattr(args, "func", None):
            # A group without its subcommand: show that group's help.
            parser.parse_args(argv + ["--help"])
            return 2
        Progress.quiet = bool(getattr(args, "quiet", False))
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("workbench: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
