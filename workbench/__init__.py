"""workbench: CALTag markers, camera calibration, pose and acceptance reports.

A library first; ``workbench.cli`` and ``workbench.tui`` are thin front ends
over the same functions.
"""

__version__ = "0.1.0"
