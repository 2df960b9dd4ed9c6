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

import csv
import fnmatch
import math
from dataclasses import dataclass, field
from pathlib import Path

from workbench.errors import UserError
from workbench.fileio import write_text_atomic
from workbench.rig.model import Rig
from workbench.sessions.truth import _number, _parse_frames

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
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise UserError(f"{path}: no such ground-truth file; write one (docs/rig.md) or remove it")
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text; save it as UTF-8")
    numbered = [(i, ln) for i, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise UserError(f"{path}: empty; needs a header line config,frames,true_<joint>_deg,...")
    reader = csv.reader([ln for _, ln in numbered])
    header = [h.strip() for h in next(reader)]
    hline = numbered[0][0]
    allowed = ("config", "frames", "image") + truth_columns(rig)
    if "config" not in header or not {"frames", "image"} & set(header):
        raise UserError(f"{path} line {hline}: needs the columns config and frames (or image)")
    unknown = [c for c in header if c not in allowed]
    if unknown:
        raise UserError(f"{path} line {hline}: unknown column(s) {', '.join(unknown)}; a rig session allows "
                        f"{', '.join(allowed)}")
    index_of = {n: i for i, n in enumerate(frame_names)}
    out: dict[int, JointTruth] = {}
    for (lineno, _), values in zip(numbered[1:], reader):
        where = f"{path} line {lineno}"
        if len(values) != len(header):
            raise UserError(f"{where}: {len(values)} fields, the header has {len(header)}")
        rec = dict(zip(header, (v.strip() for v in values)))
        label = rec["config"]
        if not label:
            raise UserError(f"{where}: config label is empty")
        frames = _parse_frames(rec["frames"], where) if rec.get("frames") else []
        beyond = [f for f in frames if f >= len(frame_names)]
        if beyond:
            raise UserError(f"{where}: frame {beyond[0]} does not exist (the source has {len(frame_names)} frames)")
        if rec.get("image"):
            frames += [index_of[n] for n in frame_names if fnmatch.fnmatchcase(n, rec["image"])]
        if not frames:
            raise UserError(f"{where}: configuration {label!r} matches no frame of the session")
        angles = {j.name: _number(rec.get(f"true_{j.name}_deg", ""), f"true_{j.name}_deg", where, False)
                  for j in rig.joints}
        tip = tuple(_number(rec.get(c, ""), c, where, False) for c in TIP_COLUMNS)
        truth = JointTruth(label, {k: v for k, v in angles.items() if math.isfinite(v)}, tip)  # type: ignore[arg-type]
        for f in frames:
            if f in out:
                raise UserError(f"{where}: frame {f} ({frame_names[f]}) is already in configuration "
                                f"{out[f].config!r}")
            out[f] = truth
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
