"""Sessions with a rig: every frame's markers, joint angles and tip, on every core, resumable.

A session is a rig session when its ``session.toml`` names a rig file (``rig = "rig.toml"``,
docs/rig.md); ``workbench run`` then calls :func:`run_rig_session`, which writes in the folder:

* ``results.csv`` - one row per frame (:func:`result_columns`): per joint the angle, its
  sigma, truth, error and, for a gap, the reason; the tip; per marker its own pose;
* ``points.csv`` - every marker's detected saddle points per frame (``frame,marker,row,col,
  board_x_mm,board_y_mm,u_px,v_px``), for resuming and for ``workbench rig calibrate``;
* ``summary.json`` - ``"type": "workbench-rig-session-summary"`` with ``"joints"``, ``"tip"``,
  per-distance statistics and the verdict against ``[acceptance] joint_deg`` / ``tip_mm``
  (:mod:`workbench.analysis.joints`), and the fingerprints of the inputs and of results.csv.

A video's markers are tracked from frame to frame (:class:`workbench.caltag.track.MarkerTracker`,
in the one-marker run's segments, :func:`workbench.sessions.run.frame_results`) unless
``track=False`` (``--no-track``); image folders are detected frame by frame.

The run loop is :mod:`workbench.sessions.run`'s: one worker pool for the whole run, each finished
frame appended to both CSVs (points first, :class:`~workbench.sessions.run.Checkpoint`) and flushed
every couple of seconds, SIGTERM handled like Ctrl-C (the frames done are written, sorted, with a
summary saying the run is incomplete; the workers die with their parent); a line cut short by a
``kill -9`` is left out on resume and its frame run again. Every row records the fingerprints of
its frame and of the set-up (camera, rig file and its layouts, pose options, tracking;
:mod:`workbench.sessions.fingerprint`); a rerun keeps the rows whose fingerprints still match (and
re-applies an edited ground truth) and runs the rest, unless ``force``. The folder is locked for
the run (:mod:`workbench.sessions.lock`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np
import pandas as pd

from workbench.analysis.joints import rig_accuracy
from workbench.camera import CameraModel, load_camera
from workbench.errors import UserError
from workbench.fileio import write_text_atomic
from workbench.parallel import WorkerPool, imap_ordered
from workbench.pose.image import whole_marker_refiner
from workbench.pose.printed import print_model
from workbench.rig.chain import MarkerPoints
from workbench.rig.frame import RigFrame, observations, rig_frame, rig_markers, rig_tracker
from workbench.rig.model import Rig
from workbench.rig.rigfile import load_rig
from workbench.rig.transforms import transform
from workbench.rig.truth import JointTruth, load_joint_truth
from workbench.sessions.config import SESSION_FILE, SessionConfig, load_session_config
from workbench.sessions import fingerprint
from workbench.sessions.fingerprint import MODEL_CHANGED, RecordedSetup, frame_fingerprints, frames_fingerprint, \
    sha_file, truth_fingerprint
from workbench.sessions.frames import FrameSource, image_source, read_frame_file, video_source
from workbench.sessions.lock import session_lock
from workbench.sessions.run import (CHECKPOINT_S, Checkpoint, ResumeReport, drive_rows, frame_results,
                                    keeping_done_frames, recorded_summary, sigterm_as_interrupt)
from workbench.sessions.session import check_frame_size

RESULTS_FILE, POINTS_FILE, SUMMARY_FILE = "results.csv", "points.csv", "summary.json"
OTHER_COLUMNS = "the results.csv columns (the rig's markers or joints, or the workbench version)"
POINT_COLUMNS = ("frame", "marker", "row", "col", "board_x_mm", "board_y_mm", "u_px", "v_px")
HEADER = ("# workbench rig results: joint angles deg (rig convention, docs/rig.md), errors |true - est|; "
          "tip mm in the root link frame; marker poses X_cam = R X_board + t (mm), angles as workbench.pose.angles")
HEADER_MARK = HEADER[:HEADER.index(":")]  # what tells a rig results.csv from another file of that name
MARKER_FIELDS = ("ok", "n_points", "n_ids", "tracked", "rms_px", "ambiguous", "rvec_x", "rvec_y", "rvec_z", "t_x_mm", "t_y_mm",
                 "t_z_mm", "roll_deg", "pitch_deg", "yaw_deg", "depth_mm", "sigma_roll_deg", "sigma_pitch_deg",
                 "sigma_yaw_deg", "sigma_depth_mm")


# ---- the session ---------------------------------------------------------------------------
def session_rig_file(folder: str | Path) -> Path | None:
    """The rig file a session folder's session.toml names, or None for a one-marker session
    (or a folder whose session.toml cannot be read: the run gives that error)."""
    try:
        cfg = load_session_config(folder)
    except UserError:
        return None
    return cfg.path(cfg.rig) if cfg.rig else None


@dataclass
class RigSession:
    """A loaded rig session: config, rig, camera, frames and per-frame joint truth."""

    config: SessionConfig
    rig: Rig
    camera: CameraModel
    frames: FrameSource
    truth: dict[int, JointTruth]

    @property
    def folder(self) -> Path:
        return self.config.folder


def load_rig_session(folder: str | Path) -> RigSession:
    """Load and validate a rig session folder (the first frame's size is checked)."""
    cfg = load_session_config(folder)
    rig_path = session_rig_file(cfg.folder)
    if rig_path is None:
        raise UserError(f"{cfg.folder / SESSION_FILE}: names no rig file; add rig = \"rig.toml\" "
                        "(see docs/rig.md) or run it as a one-marker session")
    rig = load_rig(rig_path)
    camera = load_camera(cfg.camera_path)
    frames = video_source(cfg.path(cfg.video), cfg.frame_rate_hz) if cfg.video else \
        image_source(cfg.folder, cfg.images, cfg.frame_rate_hz)
    truth = load_joint_truth(cfg.truth_path, frames.names, rig) if cfg.truth_path.is_file() else {}
    check_frame_size(frames.read(0), camera, frames.names[0], cfg.camera_path)
    return RigSession(cfg, rig, camera, frames, truth)


# ---- one frame (in the workers) --------------------------------------------------------------
@dataclass(frozen=True)
class RigFrameJob:
    """What one worker needs for one frame (picklable)."""

    index: int
    name: str
    rig: Rig
    camera: CameraModel
    camera_path: str
    robust: bool
    refine: str
    path: str = ""
    image: np.ndarray | None = None


def process_rig_frame(job: RigFrameJob) -> tuple[int, RigFrame]:
    """Detect the rig's markers in one frame and fit the chain."""
    image = job.image if job.image is not None else read_frame_file(Path(job.path))
    check_frame_size(image, job.camera, job.name, job.camera_path)
    return job.index, rig_frame(image, job.rig, job.camera, robust=job.robust, refine=job.refine)


def process_rig_segment(jobs: list[RigFrameJob]) -> list[tuple[int, RigFrame]]:
    """Consecutive video frames with the rig's markers tracked from frame to frame
    (:func:`workbench.rig.frame.rig_tracker`; the first frame, and every marker not followed,
    detected from scratch), the chain fitted in each."""
    out = []
    tracker = None
    for job in jobs:
        assert job.image is not None  # segments are made of decoded video frames
        check_frame_size(job.image, job.camera, job.name, job.camera_path)
        tracker = tracker or rig_tracker(job.rig, job.image.shape)
        out.append((job.index, rig_frame(job.image, job.rig, job.camera, robust=job.robust, refine=job.refine,
                                         tracker=tracker)))
    return out


# ---- rows ------------------------------------------------------------------------------------
def result_columns(rig: Rig) -> list[str]:
    """The columns of a rig session's results.csv, in order."""
    cols = ["frame", "image", "timestamp_s", "config", "ok", "n_markers", "rms_px", "error", "frame_sha256",
            "setup_sha256"]
    for j in rig.joints:
        cols += [f"{j.name}_deg", f"sigma_{j.name}_deg", f"true_{j.name}_deg", f"err_{j.name}_deg",
                 f"depth_{j.name}_mm", f"gap_{j.name}"]
    cols += ["tip_x_mm", "tip_y_mm", "tip_z_mm", "sigma_tip_x_mm", "sigma_tip_y_mm", "sigma_tip_z_mm",
             "true_tip_x_mm", "true_tip_y_mm", "true_tip_z_mm", "err_tip_mm"]
    for m in rig.markers:
        cols += [f"{m.name}_{f}" for f in MARKER_FIELDS]
    return cols


def frame_row(index: int, name: str, timestamp_s: float, frame: RigFrame, rig: Rig) -> dict:
    """One results.csv row without truth (see :func:`apply_truth`)."""
    row: dict = {c: math.nan for c in result_columns(rig)}
    fit = frame.fit
    seen = [m for m in frame.markers if m.pose.ok]
    row.update(frame=index, image=name, timestamp_s=timestamp_s, config="", ok=int(fit.ok), n_markers=len(seen),
               rms_px=fit.rms_px, error=fit.error)
    depth = {m.link: m.pose.depth_mm for m in frame.markers if m.pose.ok}
    for j in rig.joints:
        row[f"{j.name}_deg"] = frame.angles_deg[j.name]
        row[f"sigma_{j.name}_deg"] = frame.sigma_deg[j.name]
        row[f"depth_{j.name}_mm"] = depth.get(j.child, math.nan) if j.name in fit.angles_rad else math.nan
        row[f"gap_{j.name}"] = frame.gaps.get(j.name, "")
    for a, v, s in zip("xyz", frame.tip_mm, frame.sigma_tip_mm):
        row[f"tip_{a}_mm"], row[f"sigma_tip_{a}_mm"] = float(v), float(s)
    for m in frame.markers:
        p = m.pose
        row[f"{m.name}_ok"], row[f"{m.name}_n_points"], row[f"{m.name}_n_ids"] = int(p.ok), len(m.rows), m.n_ids
        row[f"{m.name}_tracked"] = int(m.tracked)
        if p.ok:
            vals = [p.rms_px, int(p.ambiguous), *p.rvec, *p.t_mm, p.roll_deg, p.pitch_deg, p.yaw_deg, p.depth_mm,
                    p.sigma["roll_deg"], p.sigma["pitch_deg"], p.sigma["yaw_deg"], p.sigma["depth_mm"]]
            row.update({f"{m.name}_{f}": v for f, v in zip(MARKER_FIELDS[4:], vals)})
    return row


def apply_truth(row: dict, truth: JointTruth | None, rig: Rig) -> dict:
    """Set ``config``, the true values and the errors of a row (also on resumed rows)."""
    row["config"] = truth.config if truth else ""
    for j in rig.joints:
        t = truth.angles_deg.get(j.name, math.nan) if truth else math.nan
        row[f"true_{j.name}_deg"] = t
        e = abs((row[f"{j.name}_deg"] - t + 180.0) % 360.0 - 180.0)
        row[f"err_{j.name}_deg"] = e if math.isfinite(e) else math.nan
    tip_true = np.array(truth.tip_mm if truth else (math.nan,) * 3, float)
    for a, v in zip("xyz", tip_true):
        row[f"true_tip_{a}_mm"] = float(v)
    est = np.array([row[f"tip_{a}_mm"] for a in "xyz"], float)
    d = float(np.linalg.norm(est - tip_true))
    row["err_tip_mm"] = d if math.isfinite(d) else math.nan
    return row


# ---- files -----------------------------------------------------------------------------------
def _results_text(rows: dict[int, dict], rig: Rig) -> str:
    df = pd.DataFrame([rows[k] for k in sorted(rows)], columns=result_columns(rig))
    return HEADER + "\n" + df.to_csv(index=False)


def write_results(rows: dict[int, dict], rig: Rig, path: Path) -> Path:
    return write_text_atomic(path, _results_text(rows, rig), force=True)


def _fields(row: dict, rig: Rig) -> list[str]:
    """A row's CSV fields for the checkpoint: exact floats (a resume reads back the same values;
    the final, sorted rewrite is :func:`write_results`), ints as ints, NaN and None empty."""
    out = []
    for c in result_columns(rig):
        v = row[c]
        if v is None or isinstance(v, str):
            out.append(v or "")
        elif isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
            out.append(str(int(v)))
        else:
            f = float(v)
            out.append("" if f != f else repr(f))
    return out


def _whole_lines(path: Path) -> io.StringIO:
    """A checkpointed file up to its last newline: a line a kill cut short is left out."""
    text = path.read_text(encoding="utf-8", errors="replace")
    return io.StringIO(text[: text.rfind("\n") + 1])


def read_results(path: Path, rig: Rig, partial: bool = False) -> pd.DataFrame:
    """A rig results.csv as a DataFrame (the header comment skipped); empty when absent.
    ``partial``: a file a killed run left, its last line cut short (that line is left out)."""
    if not path.is_file():
        return pd.DataFrame(columns=result_columns(rig))
    return _results_table(_whole_lines(path) if partial else path, path, rig)


def _results_table(source: Path | io.StringIO, path: Path, rig: Rig) -> pd.DataFrame:
    """:func:`read_results` of the file at ``path``, or of its text already read (``source``)."""
    text_cols = ["image", "config", "error", "frame_sha256", "setup_sha256"] + [f"gap_{j.name}" for j in rig.joints]
    try:
        df = pd.read_csv(source, skiprows=1, dtype={c: str for c in text_cols})
    except (pd.errors.EmptyDataError, pd.errors.ParserError) as exc:
        raise UserError(f"{path}: not a rig results file ({exc}); rerun with --force")
    if list(df.columns) != result_columns(rig):
        raise UserError(f"{path}: its columns do not match the rig (its markers or joints changed, or an "
                        "older workbench wrote it); run the session again (workbench run) to redo it")
    df[text_cols] = df[text_cols].fillna("")
    return df


PointRows = list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]  # marker, rows, cols, board, px


def _point_lines(f: int, items: PointRows) -> str:
    """The points.csv lines of frame ``f``."""
    return "".join(f"{f},{marker},{r},{c},{bxy[0]:.6g},{bxy[1]:.6g},{u[0]:.4f},{u[1]:.4f}\n"
                   for marker, rows, cols, board, img in items for r, c, bxy, u in zip(rows, cols, board, img))


def _points_text(points: dict[int, PointRows]) -> str:
    return ",".join(POINT_COLUMNS) + "\n" + "".join(_point_lines(f, points[f]) for f in sorted(points))


def write_points(points: dict[int, PointRows], path: Path) -> Path:
    return write_text_atomic(path, _points_text(points), force=True)


def _read_point_rows(path: Path) -> dict[int, PointRows]:
    """Frame -> its markers' points, in file order (a last line cut short by a kill is left out)."""
    if not path.is_file():
        return {}
    try:
        df = pd.read_csv(_whole_lines(path))
    except (pd.errors.EmptyDataError, pd.errors.ParserError):
        return {}
    if list(df.columns) != list(POINT_COLUMNS):
        return {}
    out: dict[int, PointRows] = {}
    for (f, marker), g in df.groupby(["frame", "marker"], sort=False):
        out.setdefault(int(f), []).append((str(marker), g["row"].to_numpy(int), g["col"].to_numpy(int),
                                           g[["board_x_mm", "board_y_mm"]].to_numpy(float),
                                           g[["u_px", "v_px"]].to_numpy(float)))
    return out


def read_points(path: Path, rig: Rig) -> dict[int, list[MarkerPoints]]:
    """Frame -> the rig markers' points of a rig run's points.csv (no poses); {} when absent."""
    names = {m.name for m in rig.markers}
    return {f: [MarkerPoints(m, np.column_stack([b, np.zeros(len(b))]), u) for m, _, _, b, u in items if m in names]
            for f, items in _read_point_rows(path).items()}


def frame_points(frame: RigFrame, rig: Rig):
    """The points of a frame's seen markers, for points.csv."""
    out = []
    for m, res in zip(rig.markers, frame.markers):
        if res.pose.ok:
            board = print_model(m.layout).board_points(m.layout.point_mm(res.rows, res.cols))  # as printed
            out.append((m.name, res.rows, res.cols, board, res.image_px))
    return out


# ---- the loop ------------------------------------------------------------------------------
@dataclass
class RigRunResult:
    """What a rig run did: files, frames done, whether cancelled, and the summary."""

    results_path: Path
    summary_path: Path
    n_frames: int
    n_done: int
    n_new: int
    cancelled: bool
    summary: dict
    resume: ResumeReport = field(default_factory=ResumeReport)


def _job(session: RigSession, index: int, image=None) -> RigFrameJob:
    cfg = session.config
    path = str(session.frames.paths[index]) if session.frames.kind == "images" else ""
    return RigFrameJob(index, session.frames.names[index], session.rig, session.camera, str(cfg.camera_path),
                       cfg.robust, cfg.refine, path, image)


@dataclass(frozen=True)
class RigSetup(RecordedSetup):
    """What every frame's result depends on besides the frame: the camera file, the rig file and
    its layout files, the pose options (recorded in summary.json, so a resume can say which changed)."""

    LABELS: ClassVar[dict[str, str]] = {
        "camera_sha256": "the camera file", "rig_sha256": "the rig file", "layouts_sha256": "the rig's layout files",
        "robust": "[pose] robust", "refine": "[pose] refine", "track": "tracking (run --no-track)",
        "results_model": MODEL_CHANGED}

    camera_sha256: str
    rig_sha256: str
    layouts_sha256: tuple[str, ...]
    robust: bool
    refine: str
    track: bool = False  # markers tracked from frame to frame (video sessions) instead of detected in each
    results_model: str = ""  # fingerprint.RESULTS_MODEL, given by rig_setup


def rig_setup(session: RigSession, track: bool = False) -> RigSetup:
    """The :class:`RigSetup` of a loaded rig session (``track``: whether its frames are tracked)."""
    cfg = session.config
    return RigSetup(sha_file(cfg.camera_path), sha_file(cfg.path(cfg.rig)),
                    tuple(sha_file(session.rig.folder / m.layout_file) for m in session.rig.markers),
                    bool(cfg.robust), cfg.refine, bool(track), fingerprint.RESULTS_MODEL)


def setup_fingerprint(session: RigSession, track: bool = False) -> str:
    """The fingerprint of :func:`rig_setup` (what each results.csv row records)."""
    return rig_setup(session, track).sha256


def _recorded_setup(folder: Path) -> dict:
    """The set-up the earlier run recorded in summary.json (``{}`` when missing or unreadable)."""
    prints = recorded_summary(folder / SUMMARY_FILE).get("fingerprints")
    setup = prints.get("setup") if isinstance(prints, dict) else None
    return setup if isinstance(setup, dict) else {}


def _kept_rows(session: RigSession, path: Path, points: dict[int, PointRows], frame_sha: list[str],
               setup: RigSetup) -> tuple[dict[int, dict], ResumeReport]:
    """Rows of an earlier (maybe killed) run whose frame (by name and content) and set-up are
    unchanged and whose markers' points are all in ``points``, and why the others are run again."""
    rows: dict[int, dict] = {}
    text = _whole_lines(path)  # read once: the checks below and the table
    lines = text.getvalue().splitlines()
    if lines and not lines[0].startswith(HEADER_MARK):
        raise UserError(f"{path}: not a workbench rig results file, so the run will not replace it; "
                        "move it out of the session folder, or pass --force to overwrite it")
    if len(lines) >= 2 and next(csv.reader([lines[1]])) != result_columns(session.rig):
        # another rig's markers or joints, or an older workbench's columns: nothing can be kept
        return rows, ResumeReport(n_changed_setup=len(lines) - 2, changed_setup=[OTHER_COLUMNS])
    report = ResumeReport(n_damaged=int(_cut_short(path)))
    for rec in _results_table(text, path, session.rig).to_dict("records"):
        f = int(rec["frame"])
        if rec["setup_sha256"] != setup.sha256:
            report.n_changed_setup += 1
        elif f >= len(session.frames) or rec["image"] != session.frames.names[f] or rec["frame_sha256"] != frame_sha[f]:
            report.n_changed_frames += 1
        elif not _has_its_points(rec, points.get(f, []), session.rig):
            report.n_damaged += 1  # a row whose points a kill left out of points.csv
        else:
            rows[f] = rec
    if report.n_changed_setup:
        recorded = _recorded_setup(session.folder)
        report.changed_setup = setup.changed(recorded) if recorded else []
    return rows, report


def _cut_short(path: Path) -> bool:
    """Whether a checkpointed file's last line was cut short (by a kill): it is left out."""
    with path.open("rb") as fh:
        fh.seek(0, 2)
        if fh.tell() == 0:
            return False
        fh.seek(-1, 2)
        return fh.read(1) != b"\n"


def _has_its_points(row: dict, items: PointRows, rig: Rig) -> bool:
    """Every marker the row saw has all its points (a kill can leave points.csv behind results.csv)."""
    n = {marker: len(r) for marker, r, *_ in items}
    return all(n.get(m.name, 0) == row[f"{m.name}_n_points"] for m in rig.markers if row[f"{m.name}_ok"] == 1)


def _jobs(session: RigSession, pending: list[int]) -> Iterator[RigFrameJob]:
    """Jobs in frame order; a video is decoded once, lazily (the pool holds a few frames at a time)."""
    if session.frames.kind == "video":
        for i, img in session.frames.iter_frames(pending):
            yield _job(session, i, img)
    else:
        for i in pending:
            yield _job(session, i)


def run_rig_session(session_dir, workers: int | None = None, force: bool = False,
                    progress: Callable[[int, int], None] | None = None, cancel: threading.Event | None = None,
                    on_row: Callable[[dict], None] | None = None, checkpoint_every: int | None = None,
                    checkpoint_s: float = CHECKPOINT_S, track: bool = True) -> RigRunResult:
    """Run every frame of the rig session at ``session_dir`` (module doc); arguments as
    :func:`workbench.sessions.run.run_session` (finished frames reach the files every
    ``checkpoint_s`` seconds, or every ``checkpoint_every`` frames when that is given; the
    result's ``resume`` says why rows of an earlier run were run again). SIGTERM and Ctrl-C stop
    the run keeping every finished frame (the exception propagates). ``track``: a video session's
    markers are tracked from frame to frame, in segments of
    :data:`~workbench.sessions.run.SEGMENT_FRAMES` as the one-marker run
    (:func:`workbench.sessions.run.frame_results`; each marker's ``<marker>_tracked`` says whether
    its points were tracked or detected); False detects every frame from scratch (one search for
    all markers). Image folders are always detected."""
    session = load_rig_session(session_dir)
    whole_marker_refiner(session.config.refine)
    with session_lock(session.folder, "run"), sigterm_as_interrupt():
        return _run_locked(session, workers, force, progress, cancel, on_row, checkpoint_every or 0, checkpoint_s,
                           track and session.frames.kind == "video")


def _run_locked(session: RigSession, workers, force, progress, cancel, on_row, checkpoint_every: int,
                checkpoint_s, track: bool) -> RigRunResult:
    folder, rig = session.folder, session.rig
    results_path, points_path = folder / RESULTS_FILE, folder / POINTS_FILE
    setup = rig_setup(session, track)
    frame_sha, setup_sha = frame_fingerprints(session.frames), setup.sha256
    rows: dict[int, dict] = {}
    points: dict[int, PointRows] = {}
    resume = ResumeReport()
    if results_path.exists() and not force:
        points = _read_point_rows(points_path)
        rows, resume = _kept_rows(session, results_path, points, frame_sha, setup)
        points = {f: v for f, v in points.items() if f in rows}
    for f, row in rows.items():
        apply_truth(row, session.truth.get(f), rig)
    n = len(session.frames)
    pending = [i for i in range(n) if i not in rows]
    done = n - len(pending)
    if progress:
        progress(done, n)

    def record(result: tuple[int, RigFrame]):
        index, frame = result
        row = frame_row(index, session.frames.names[index], session.frames.timestamps_s[index], frame, rig)
        row.update(frame_sha256=frame_sha[index], setup_sha256=setup_sha)
        rows[index] = apply_truth(row, session.truth.get(index), rig)
        points[index] = frame_points(frame, rig)
        return row, _fields(row, rig), _point_lines(index, points[index])

    interval = 0.0 if checkpoint_every else checkpoint_s  # as the one-marker run
    with WorkerPool(min(WorkerPool(workers).workers, max(1, len(pending)))) as pool:
        ckpt = Checkpoint(results_path, points_path, _results_text(rows, rig), _points_text(points), interval)
        with keeping_done_frames(folder, ckpt, rows, lambda: _finish(session, rows, points, frame_sha, setup)):
            results = frame_results(pool, _jobs(session, pending), process_rig_frame, process_rig_segment, track)
            n_new, cancelled = drive_rows(results, record, ckpt, done, n, on_row, progress, cancel, checkpoint_every)
    if not rows:
        raise UserError(f"{folder}: no frames were processed")
    summary_path, summary = _finish(session, rows, points, frame_sha, setup)
    return RigRunResult(results_path, summary_path, n, len(rows), n_new, cancelled, summary, resume)


def _finish(session: RigSession, rows: dict[int, dict], points: dict[int, PointRows], frame_sha: list[str],
            setup: RigSetup) -> tuple[Path, dict]:
    """Rewrite both CSVs sorted (the kept rows with the current truth) and write summary.json from
    exactly the rows written, with the fingerprint of that results.csv."""
    folder, rig = session.folder, session.rig
    results_path = folder / RESULTS_FILE
    write_points(points, folder / POINTS_FILE)
    write_results(rows, rig, results_path)
    summary = rig_summary(session, read_results(results_path, rig), complete=len(rows) == len(session.frames))
    summary["fingerprints"] = {"setup_sha256": setup.sha256, "setup": setup.to_dict(),
                               "frames_sha256": frames_fingerprint(session.frames.names, frame_sha),
                               "truth_sha256": truth_fingerprint(session.config.truth_path),
                               "results_sha256": sha_file(results_path)}
    summary_path = write_text_atomic(folder / SUMMARY_FILE, json.dumps(_jsonable(summary), indent=1) + "\n",
                                     force=True)
    return summary_path, summary


def rig_summary(session: RigSession, df: pd.DataFrame, complete: bool) -> dict:
    """summary.json of a rig session (module doc)."""
    rig = session.rig
    acc = rig_accuracy(df, [j.name for j in rig.joints], session.config.acceptance)
    markers = {m.name: {"n_seen": int(pd.to_numeric(df[f"{m.name}_ok"], errors="coerce").fillna(0).sum()),
                        "n_tracked": int(pd.to_numeric(df[f"{m.name}_tracked"], errors="coerce").fillna(0).sum()),
                        "rms_px_mean": float(pd.to_numeric(df[f"{m.name}_rms_px"], errors="coerce").mean())}
               for m in rig.markers}
    return {"format": 1, "type": "workbench-rig-session-summary", "session": session.config.name,
            "site": session.config.site, "machine": session.config.machine, "rig": rig.name,
            "calibrated": rig.calibration is not None, "complete": bool(complete),
            "joints_not_calibrated": list(rig.calibration.joints_not_calibrated) if rig.calibration else [],
            "n_frames": len(session.frames), "n_processed": int(len(df)),
            "n_ok": int(pd.to_numeric(df["ok"], errors="coerce").fillna(0).sum()), "markers": markers,
            **acc.to_dict()}


def calibration_note(summary: dict) -> str:
    """What a run's status line adds about the rig's calibration (:func:`rig_summary`): "" when
    every joint is calibrated, else which are not."""
    if not summary.get("calibrated"):
        return "; the rig is NOT calibrated"
    missing = summary.get("joints_not_calibrated") or []
    return f"; joint(s) NOT calibrated: {', '.join(missing)}" if missing else ""


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def marker_points_with_poses(points: dict[int, list[MarkerPoints]], camera: CameraModel) -> list[list[MarkerPoints]]:
    """The frames of a points.csv with each marker's own pose added (the starts of a calibration)."""
    from workbench.pose.estimate import estimate_pose

    out = []
    for f in sorted(points):
        frame = []
        for o in points[f]:
            pose = estimate_pose(o.board_mm[:, :2], o.image_px, camera)
            if pose.ok:
                frame.append(MarkerPoints(o.marker, o.board_mm, o.image_px, transform(pose.R, pose.t_mm)))
        out.append(frame)
    return out


# ---- frames for a mount calibration ---------------------------------------------------------
def _detect_job(job: RigFrameJob) -> tuple[int, list[MarkerPoints]]:
    image = job.image if job.image is not None else read_frame_file(Path(job.path))
    check_frame_size(image, job.camera, job.name, job.camera_path)
    return job.index, observations(job.rig, rig_markers(image, job.rig, job.camera, robust=job.robust))


def calibration_frames(session: RigSession, workers: int | None = None,
                       progress: Callable[[int, int], None] | None = None) -> list[list[MarkerPoints]]:
    """Every frame's seen markers (points and own pose) for :func:`workbench.rig.calibrate.calibrate_rig`:
    from the points.csv of a complete run of this session when there is one, else detected
    afresh on every core."""
    n = len(session.frames)
    points = read_points(session.folder / POINTS_FILE, session.rig)
    done = read_results(session.folder / RESULTS_FILE, session.rig) if (session.folder / RESULTS_FILE).is_file() \
        else None
    if done is not None and len(done) == n:
        frames = marker_points_with_poses({f: points.get(f, []) for f in range(n)}, session.camera)
        if progress:
            progress(n, n)
        return frames
    if session.frames.kind == "video":
        jobs = [_job(session, i, img) for i, img in session.frames.iter_frames(range(n))]
    else:
        jobs = [_job(session, i) for i in range(n)]
    out: list[list[MarkerPoints]] = [[] for _ in range(n)]
    for index, obs in imap_ordered(_detect_job, jobs, workers=workers, progress=progress):
        out[index] = obs
    return out


def truth_angles(session: RigSession) -> dict[int, dict[str, float]]:
    """Frame -> joint -> true angle (deg), for the calibration."""
    return {f: dict(t.angles_deg) for f, t in session.truth.items() if t.angles_deg}

