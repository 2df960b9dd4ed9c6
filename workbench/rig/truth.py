"""``ground_truth.csv`` of a rig session: true joint angles (and tip) per frame.

The same file and frame selection as a one-marker session (docs/sessions.md: ``config`` and
``frames`` ranges or an ``image`` pattern), with the rig's own columns instead of the marker
pose: ``true_<joint>_deg`` for any of the rig's joints (e.g. from the machine's
inclinometers) and ``true_tip_x_mm``, ``true_tip_y_mm``, ``true_tip_z_mm`` (the tip in the
root link's frame). Every truth column is optional; an empty cell is unknown::

    config,frames,true_boom_deg,true_stick_deg,true_bucket_deg
    dig-1,0-9,12.5,-96.0,-40.2
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from workbench.fileio import write_text_atomic
from workbench.rig.model import Rig
from workbench.sessions.truth import assign_frames, read_truth_lines

TIP_COLUMNS = ("true_tip_x_mm", "true_tip_y_mm", "true_tip_z_mm")


@dataclass(frozen=True)
class JointTruth:
    """The truth of one frame: configuration label, joint angles (deg, by joint name; a joint
    not listed is unknown) and the tip in the root frame (mm, NaN unknown)."""

    config: str
    angles_deg: dict[str, float] = field(default_factory=dict)
    tip_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)


def truth_columns(rig: Rig) -> tuple[str, ...]:
    """The truth columns a rig session's ground_truth.csv may hold."""
    return tuple(f"true_{j.name}_deg" for j in rig.joints) + TIP_COLUMNS


def load_joint_truth(path: str | Path, frame_names: list[str], rig: Rig) -> dict[int, JointTruth]:
    """Frame index -> :class:`JointTruth` for every frame the file names; errors name the file
    and line (unknown columns, non-numbers, labels matching no frame, frames named twice)."""
    out: dict[int, JointTruth] = {}
    for line in read_truth_lines(path, frame_names, (), ("config", "frames", "image") + truth_columns(rig)):
        angles = {j.name: line.number(f"true_{j.name}_deg") for j in rig.joints}
        tip = tuple(line.number(c) for c in TIP_COLUMNS)
        truth = JointTruth(line.label, {k: v for k, v in angles.items() if math.isfinite(v)},
                           (tip[0], tip[1], tip[2]))
        assign_frames(out, line, truth, frame_names)
    return out


def write_joint_truth(path: str | Path, rows: list[tuple[str, str, JointTruth]], rig: Rig,
                      force: bool = False) -> Path:
    """Write ``(config, frames, truth)`` rows as a rig session's ``ground_truth.csv``."""
    cols = ["config", "frames"] + list(truth_columns(rig))
    lines = ["# rig ground truth: joint angles deg (rig convention, docs/rig.md); tip mm in the root link frame",
             ",".join(cols)]
    for config, frames, t in rows:
        vals = [t.angles_deg.get(j.name, math.nan) for j in rig.joints] + list(t.tip_mm)
        lines.append(",".join([config, frames] + ["" if not math.isfinite(v) else f"{v:.6f}" for v in vals]))
    return write_text_atomic(path, "\n".join(lines) + "\n", force)
