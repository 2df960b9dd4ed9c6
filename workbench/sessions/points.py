"""``points.csv``: the detected saddle points of every frame with a pose.

Columns ``frame,row,col,board_x_mm,board_y_mm,u_px,v_px`` (board mm in the board frame, image px
in OpenCV's convention). The run appends each frame's points as it finishes (before its
``results.csv`` row, so a row with a pose always has its points) and rewrites the file sorted at
the end; the joint per-configuration estimates and resumed runs read it back.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from workbench.fileio import write_text_atomic

POINTS_FILE = "points.csv"
POINT_COLUMNS = ("frame", "row", "col", "board_x_mm", "board_y_mm", "u_px", "v_px")


class FramePoints(NamedTuple):
    """The saddle points of one frame: grid rows and cols, board mm (N, 2), image px (N, 2)."""

    rows: np.ndarray
    cols: np.ndarray
    board_mm: np.ndarray
    image_px: np.ndarray


def point_lines(frame: int, pts: FramePoints) -> str:
    """The CSV lines of one frame's points (exact floats: a resume reads back the same values)."""
    return "".join(f"{frame},{r},{c},{b[0]!r},{b[1]!r},{u[0]!r},{u[1]!r}\n"
                   for r, c, b, u in zip(pts.rows.tolist(), pts.cols.tolist(), pts.board_mm.tolist(),
                                         pts.image_px.tolist()))


def points_header() -> str:
    return ",".join(POINT_COLUMNS) + "\n"


def points_text(points: dict[int, FramePoints]) -> str:
    """The text of a ``points.csv`` with every frame's points, sorted by frame."""
    buf = io.StringIO()
    buf.write(points_header())
    for f in sorted(points):
        buf.write(point_lines(f, points[f]))
    return buf.getvalue()


def write_points_csv(points: dict[int, FramePoints], path: Path) -> Path:
    """Write every frame's points, sorted by frame, atomically."""
    return write_text_atomic(path, points_text(points), force=True)


def read_points_csv(path: Path) -> dict[int, FramePoints]:
    """Frame -> :class:`FramePoints`; {} when absent or not a points file. A frame with a damaged
    line (cut short, not numeric, not finite) is left out, so its frame is run again."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        return _read_points(path)
    except csv.Error:  # a line csv cannot parse (a field beyond its size limit): which frame's is unknown
        return {}


def _read_points(path: Path) -> dict[int, FramePoints]:
    with path.open(newline="", encoding="utf-8", errors="replace") as fh:
        reader = csv.reader(fh)
        if tuple(next(reader, [])) != POINT_COLUMNS:
            return {}
        parsed: dict[int, list] = {}
        damaged: set[int] = set()
        for fields in reader:
            if not fields:
                continue
            frame = fields[0].strip()
            if not frame.isdigit():
                continue
            try:
                if len(fields) != len(POINT_COLUMNS):
                    raise ValueError
                rec = [int(fields[1]), int(fields[2])] + [float(v) for v in fields[3:]]
                if not all(math.isfinite(v) for v in rec[2:]) or not all(0 <= v < 2**31 for v in rec[:2]):
                    raise ValueError  # (a row or col of 400 digits overflowed the float array below)
            except ValueError:
                damaged.add(int(frame))
                continue
            parsed.setdefault(int(frame), []).append(rec)
    out = {}
    for f, recs in parsed.items():
        if f in damaged:
            continue
        a = np.asarray(recs, float)
        out[f] = FramePoints(a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:4].copy(), a[:, 4:6].copy())
    return out
