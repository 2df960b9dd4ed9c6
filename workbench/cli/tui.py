"""``workbench tui`` (and ``workbench`` with no arguments): the terminal UI."""

from __future__ import annotations

from workbench.cli.common import add_command


def cmd_tui(args) -> int:
    import sys
    from pathlib import Path

    from workbench.errors import UserError
    if args.dir is not None and not Path(args.dir).is_dir():
        raise UserError(f"--dir {args.dir}: no such folder; create it or pass an existing folder")
    for name, stream in (("standard input", sys.stdin), ("standard output", sys.stdout)):
        if stream is None or not stream.isatty():  # the app would wait for keys that never come
            raise UserError(f"the terminal UI needs a terminal, and {name} is not one; run it in a "
                            "terminal, or use a command (workbench --help lists them)")
    from workbench.tui.app import WorkbenchApp
    WorkbenchApp(start_dir=args.dir).run()
    return 0


def register(sub) -> None:
    p = add_command(
        sub, "tui", help="the terminal UI over the whole workflow (also: `workbench` alone)",
        description="Markers, calibration, sessions and reports in one Textual app. "
        "F1-F4 switch tabs, F5 shows or hides the log, q quits.",
        example="workbench tui --dir sessions/\nworkbench", func=cmd_tui)
    p.add_argument("--dir", default=None, help="folder the default paths point into (default: current folder)")
