"""``workbench simulate frame|session``: the scene renderer from the command line."""

from __future__ import annotations

from workbench.cli import simulate_frame, simulate_session


def register(sub) -> None:
    parser = sub.add_parser("simulate", help="render synthetic frames and sessions with known truth",
                            description="Render synthetic frames and sessions with known truth.")
    group = parser.add_subparsers(dest="simulate_command", metavar="WHAT")
    simulate_frame.register(group)
    simulate_session.register(group)
