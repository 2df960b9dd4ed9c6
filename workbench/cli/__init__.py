"""The scriptable front end: ``workbench <command> ...``.

Each command module registers its parsers; command functions parse input,
call the core and present results. :class:`workbench.errors.UserError`
becomes one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from workbench import __version__
from workbench.cli import calibrate, camera, detect, marker, report, rig, session, simulate, tui
from workbench.cli.common import HelpFormatter
from workbench.errors import UserError

EXAMPLES = """examples:
  workbench demo                                   # the whole pipeline on the built-in default
  workbench marker create --rows 4 --cols 4 --square-mm 45.6 --out markers/m228
  workbench marker fit --manipulator-width-mm 300 --margin-mm 20
  workbench detect photo.png --marker markers/m228.json --json
  workbench calibrate imgs/*.png --target chessboard:9x6:25 --out camera.yaml --report calib.pdf
  workbench run sessions/yard-1 && workbench report sessions/yard-1
  workbench                                        # the terminal UI
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="CALTag marker design, camera calibration, pose estimation and "
        "site-acceptance reports for camera-based excavator monitoring.",
        epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    marker.register(sub)
    detect.register(sub)
    camera.register(sub)
    calibrate.register(sub)
    session.register(sub)
    simulate.register(sub)
    report.register(sub)
    rig.register(sub)
    tui.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` console script; returns the exit code."""
    try:
        return _run(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:  # `workbench ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _run(argv: list[str]) -> int:
    if not argv:
        argv = ["tui"]
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        # A group without its subcommand: show that group's help.
        parser.parse_args(argv + ["--help"])
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("workbench: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
