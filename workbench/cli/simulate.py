"""``workbench simulate frame|session|calibration-set``: the scene renderer from the command line."""

from __future__ import annotations

from workbench.cli import simulate_calibration_set, simulate_frame, simulate_session
from workbench.cli.common import add_group


def register(sub) -> None:
    group = add_group(sub, "simulate", help="render synthetic frames and sessions with known truth",
                      description="Render synthetic frames and sessions with known truth.",
                      example="workbench simulate frame --marker markers/caltag-4x4-228mm.json "
                      "--depth-mm 5000 --pitch-deg 30 --out frame.png\n"
                      "workbench simulate session --preset paper-2021 --out sessions/sim",
                      dest="simulate_command", metavar="WHAT")
    simulate_frame.register(group)
    simulate_session.register(group)
    simulate_calibration_set.register(group)
