"""``results.csv``: one row per frame of a session run. Read and written here only.

Conventions stated in every file's header comment line and in docs/formats.md:
pose maps board to camera (X_cam = R X_board + t, mm); angles in degrees are
the orientation relative to the reference, R_rel = R_ref^T R decomposed as
R_rel = Rz(roll) Ry(yaw) Rx(pitch) about the board's own axes (x horizontal
along the columns, y up the rows, z the face normal; see
``workbench.pose.angles``): pitch is the paper's rotation about a horizontal
axis, positive when the top of the board tilts toward the camera; depth is z of the board centre in the camera frame.
Errors follow the paper: Eq. 4 ``err_<angle>_deg = |true - estimate|`` and
Eq. 5 ``err_<axis>_mm = |true - estimate|``; ``err_rot_deg`` is the geodesic
angle between true and estimated rotation.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from workbench.errors import UserError
from workbench.fileio import write_text_atomic

RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.json"
#: what a run derives from the frames (removed when the frames are replaced)
RUN_OUTPUTS = (RESULTS_FILE, "points.csv", SUMMARY_FILE)


def clear_run_outputs(folder: str | Path) -> list[Path]:
    """Remove a run's outputs (results.csv, points.csv, summary.json) from a session whose frames
    are being replaced, so no result of the old frames survives; returns the files removed."""
    removed = []
    for name in RUN_OUTPUTS:
        path = Path(folder) / name
        if path.is_file():
            path.unlink()
            removed.append(path)
    return removed


#: Column name -> meaning. Order is the file's column order.
RESULT_COLUMNS: dict[str, str] = {
    "frame": "frame index in the session's frame source (0-based)",
    "image": "image file name, or video name#frame",
    "timestamp_s": "capture time of the frame, seconds (NaN when unknown)",
    "config": "configuration label from ground_truth.csv ('' when none)",
    "ok": "1 when a pose was estimated, else 0",
    "n_points": "saddle points used in the pose",
    "n_ids": "marker IDs decoded",
    "rms_px": "RMS re-projection error of the refined pose, px",
    "ambiguous": "1 when the planar ambiguity could not be resolved",
    "rvec_x": "rotation vector (board to camera), rad", "rvec_y": "", "rvec_z": "",
    "t_x_mm": "translation of the board origin in the camera frame, mm", "t_y_mm": "", "t_z_mm": "",
    "roll_deg": "roll relative to the reference orientation, deg", "pitch_deg": "", "yaw_deg": "",
    "x_mm": "board centre in the camera frame, mm", "y_mm": "", "depth_mm": "z of the board centre, mm",
    "sigma_roll_deg": "1-sigma uncertainty, deg", "sigma_pitch_deg": "", "sigma_yaw_deg": "",
    "sigma_x_mm": "1-sigma uncertainty of the board centre, mm", "sigma_y_mm": "", "sigma_depth_mm": "",
    "sigma_rotation_deg": "1-sigma (RMS angle) of the rotation, deg; every sigma_* here is the total of the known "
                          "terms of the error budget",
    "true_roll_deg": "ground truth (NaN when not given)", "true_pitch_deg": "", "true_yaw_deg": "",
    "true_x_mm": "", "true_y_mm": "", "true_depth_mm": "",
    "err_roll_deg": "Eq. 4 absolute error, deg", "err_pitch_deg": "", "err_yaw_deg": "",
    "err_x_mm": "Eq. 5 absolute error, mm", "err_y_mm": "", "err_depth_mm": "",
    "err_rot_deg": "geodesic angle between true and estimated rotation, deg (needs all three true angles)",
    "error": "why no pose was estimated ('' when ok)",
    "refined": "1 when the whole-marker refinement replaced the corner-only pose",
    "tracked": "1 when the points came from the track of the frames before (video sessions, caltag.track), "
               "0 when detected from scratch",
    "alt_rms_px": "RMS re-projection error of the other planar solution, px (NaN when none distinct)",
    "frame_sha256": "fingerprint of the frame's content (workbench.sessions.fingerprint)",
    "setup_sha256": "fingerprint of the camera file, marker file and pose options the row was computed with",
}
#: The pose's error budget per term (docs/pose.md, "Error budget"): ``sigma_<term>_<quantity>``,
#: empty (NaN) for a term that is unknown (camera file without calibration covariance, print not measured).
SIGMA_TERMS = ("corners", "camera", "print")
SIGMA_QUANTITIES = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "depth_mm", "rotation_deg")
TOTAL_SIGMA_COLUMNS = tuple(f"sigma_{q}" for q in SIGMA_QUANTITIES)
TERM_SIGMA_COLUMNS = tuple(f"sigma_{t}_{q}" for t in SIGMA_TERMS for q in SIGMA_QUANTITIES)
RESULT_COLUMNS.update({c: ("1-sigma of one term of the error budget (corners, camera, print), empty when "
                           "unknown" if i == 0 else "") for i, c in enumerate(TERM_SIGMA_COLUMNS)})

HEADER_COMMENT = ("# workbench results: X_cam = R X_board + t (mm); angles deg relative to the reference, "
                  "R_rel = R_ref^T R = Rz(roll) Ry(yaw) Rx(pitch); depth = z of board centre (mm); errors |true - est|")

STRING_COLUMNS = ("image", "config", "error", "frame_sha256", "setup_sha256")
INT_COLUMNS = ("frame", "ok", "n_points", "n_ids", "ambiguous", "refined", "tracked")
FLAG_COLUMNS = ("ok", "ambiguous", "refined", "tracked")
FLOAT_COLUMNS = tuple(c for c in RESULT_COLUMNS if c not in STRING_COLUMNS + INT_COLUMNS)
#: what a row with a pose must have: finite pose, angles, centre and (total) sigmas
POSE_COLUMNS = ("rms_px", "rvec_x", "rvec_y", "rvec_z", "t_x_mm", "t_y_mm", "t_z_mm", "roll_deg", "pitch_deg",
                "yaw_deg", "x_mm", "y_mm", "depth_mm") + TOTAL_SIGMA_COLUMNS
#: Bounds no pose this tool writes can exceed: a rotation vector of at most 4 pi (solvers return
#: <= pi), positions within 100 km, angles within one turn. A finite value beyond them (1e300) is
#: a damaged row, never a pose to keep (it would poison the summary's means).
MAX_RVEC_NORM = 4 * np.pi
MAX_POSITION_MM = 1e8
MAX_ANGLE_DEG = 360.0


def empty_row() -> dict:
    """A row with every column present: NaN numbers, empty strings, zero flags."""
    row: dict[str, object] = {c: np.nan for c in RESULT_COLUMNS}
    row.update({c: "" for c in STRING_COLUMNS})
    row.update({c: 0 for c in INT_COLUMNS})
    return row


def results_frame(rows: list[dict]) -> pd.DataFrame:
    """Rows (dicts) as a DataFrame with the schema's columns in order."""
    df = pd.DataFrame([{**empty_row(), **r} for r in rows], columns=list(RESULT_COLUMNS))
    for c in INT_COLUMNS:
        df[c] = df[c].astype(int)
    return df.sort_values("frame", kind="stable").reset_index(drop=True)


def write_results_csv(df: pd.DataFrame, path: str | Path, force: bool = True) -> Path:
    """Write results atomically (a crash never leaves a truncated file), rows as :func:`format_row`
    (floats exact: a resume recomputes the errors of kept rows from the values read back, and must
    reproduce the file byte for byte)."""
    buf = io.StringIO()
    buf.write(results_header())
    writer = csv.writer(buf, lineterminator="\n")
    for rec in df[list(RESULT_COLUMNS)].to_dict("records"):
        writer.writerow(format_row(rec))
    return write_text_atomic(path, buf.getvalue(), force=force)


def _check_complete(path: Path, skip: int) -> None:
    """Every row must have every column: pandas would read a cut-off last line
    as a frame with empty fields."""
    with path.open(newline="", encoding="utf-8", errors="replace") as fh:
        for _ in range(skip):
            next(fh)
        rows = csv.reader(fh)
        width = len(next(rows, []))
        for n, row in enumerate(rows, start=skip + 2):
            if row and len(row) != width:
                raise UserError(f"{path}: truncated or damaged at line {n} ({len(row)} of {width} "
                                f"fields); rerun with `workbench run {path.parent} --force`")


def read_results_csv(path: str | Path) -> pd.DataFrame:
    """Read and validate a ``results.csv``; clear errors for missing or truncated files."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no results; run the session first with `workbench run {path.parent}`")
    try:
        with path.open(encoding="utf-8") as fh:  # only leading lines are comments: '#' is valid in names
            skip = 0
            for line in fh:
                if not line.startswith("#"):
                    break
                skip += 1
        _check_complete(path, skip)
        df = pd.read_csv(path, skiprows=skip, keep_default_na=True, dtype={c: str for c in STRING_COLUMNS})
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: unreadable or truncated results file ({exc.__class__.__name__}); "
                        f"rerun with `workbench run {path.parent} --force`")
    missing = [c for c in RESULT_COLUMNS if c not in df.columns]
    if missing:
        raise UserError(f"{path}: missing columns {', '.join(missing[:6])}; "
                        f"rerun with `workbench run {path.parent} --force`")
    if df.empty:
        raise UserError(f"{path}: has no frames; check the session's frame source and rerun")
    for c in STRING_COLUMNS:
        df[c] = df[c].fillna("")
    return df


# ---- checkpoints: rows appended while a run goes, validated when it resumes ------------------
def format_row(row: dict) -> list[str]:
    """The CSV fields of one row: floats as their shortest exact repr (a resume reads back the
    same float64), NaN as empty."""
    out = []
    for c in RESULT_COLUMNS:
        v = row.get(c, "")
        if c in STRING_COLUMNS:
            out.append("" if isinstance(v, float) and v != v else str(v))
        elif c in INT_COLUMNS:
            out.append(str(int(v)))
        else:
            f = float(v)
            out.append(repr(f) if np.isfinite(f) else "")
    return out


def parse_row(rec: dict[str, str]) -> dict | None:
    """One checkpoint row as typed values, or None when it is damaged: a field missing or not of
    its type (``ok=2``, ``ok=abc``, ``frame=nan``, ``depth_mm=deep``), or a row with a pose whose
    pose, angles or sigmas are not finite (a NaN rvec) or beyond any real pose (an rvec of 1e300)."""
    try:
        row: dict = {c: rec[c] for c in STRING_COLUMNS}
        for c in INT_COLUMNS:
            text = rec[c].strip()
            if not text.isdigit():
                return None
            row[c] = int(text)
        for c in FLOAT_COLUMNS:
            text = rec[c].strip()
            row[c] = float(text) if text else np.nan
    except (KeyError, AttributeError, ValueError):
        return None
    if any(row[c] not in (0, 1) for c in FLAG_COLUMNS) or not row["image"]:
        return None
    if row["ok"] and (row["n_points"] < 4 or not all(np.isfinite(row[c]) for c in POSE_COLUMNS)
                      or not _plausible_pose(row)):
        return None
    return row


def _plausible_pose(row: dict) -> bool:
    """A pose within the bounds any real one has (:data:`MAX_RVEC_NORM` etc.)."""
    rvec = np.array([row["rvec_x"], row["rvec_y"], row["rvec_z"]])
    if np.max(np.abs(rvec)) > MAX_RVEC_NORM:  # before the norm, which would overflow
        return False
    positions = [row[c] for c in ("t_x_mm", "t_y_mm", "t_z_mm", "x_mm", "y_mm", "depth_mm")]
    angles = [row[c] for c in ("roll_deg", "pitch_deg", "yaw_deg")]
    return (float(np.linalg.norm(rvec)) <= MAX_RVEC_NORM and max(map(abs, positions)) <= MAX_POSITION_MM
            and max(map(abs, angles)) <= MAX_ANGLE_DEG)


def read_checkpoint_rows(path: str | Path) -> tuple[dict[int, dict], int]:
    """Rows of a ``results.csv`` left by an earlier (possibly killed) run, for resuming:
    ``(frame -> row, number of damaged lines)``. Damaged lines (:func:`parse_row`, a line cut
    short, bytes that are not UTF-8, a frame listed twice) are counted and left out, so their
    frames are run again; an unreadable header leaves nothing."""
    path = Path(path)
    if not path.is_file():
        return {}, 0
    with path.open(newline="", encoding="utf-8", errors="replace") as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    reader = _csv_records(csv.reader(lines))
    header = next(reader, []) or []
    if "frame" not in header:
        return {}, max(0, len(lines) - 1)
    rows: dict[int, dict] = {}
    damaged = 0
    for fields in reader:
        if fields is None:
            damaged += 1
            continue
        if not fields:
            continue
        row = parse_row(dict(zip(header, fields))) if len(fields) == len(header) else None
        if row is None or row["frame"] in rows:
            damaged += 1
            rows.pop(row["frame"], None) if row is not None else None
            continue
        rows[row["frame"]] = row
    return rows, damaged


def _csv_records(reader) -> Iterator[list[str] | None]:
    """The records of a csv reader; None for a line it cannot parse (a field beyond its size limit)."""
    while True:
        try:
            yield next(reader)
        except StopIteration:
            return
        except csv.Error:
            yield None


def results_header() -> str:
    """The first lines of every ``results.csv``: the conventions comment and the column names."""
    buf = io.StringIO()
    buf.write(HEADER_COMMENT + "\n")
    csv.writer(buf, lineterminator="\n").writerow(RESULT_COLUMNS)
    return buf.getvalue()
