"""The run loop: detection + pose on every frame of a session, on every core, resumable.

``run_session`` writes, in the session folder:

* ``results.csv`` — one row per frame (schema: :mod:`workbench.sessions.results`);
* ``points.csv`` — the detected saddle points per frame (:mod:`workbench.sessions.points`), used for
  the joint per-configuration estimate and for resuming;
* ``summary.json`` — the run record: statistics, joint estimates, the acceptance verdict, the
  fingerprints of the inputs and of the ``results.csv`` it describes (:mod:`workbench.sessions.summary`).

While the run goes, each finished frame is appended to both CSVs (points first) and flushed every
``checkpoint_s`` seconds, so Ctrl-C, SIGTERM, ``kill -9`` or a crash leaves every frame done so far;
a line cut short by a kill is found damaged on resume and its frame run again. At the end both
files are rewritten sorted, atomically. A rerun keeps the rows whose frame and set-up fingerprints
(:mod:`workbench.sessions.fingerprint`) still match and that pass validation, and runs the rest.
The session folder is locked for the whole run (:mod:`workbench.sessions.lock`).
"""

from __future__ import annotations

import contextlib
import csv
import math
import signal
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from workbench.analysis.pose_errors import truth_errors
from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.fileio import output_error, write_text_atomic
from workbench.parallel import WorkerPool
from workbench.pose.angles import R_FACING_CAMERA
from workbench.pose.estimate import PoseEstimate
from workbench.pose.image import pose_from_image, whole_marker_refiner
from workbench.sessions.config import load_session_config
from workbench.sessions.fingerprint import SetupFingerprint, frame_fingerprints, setup_fingerprint
from workbench.sessions.lock import session_lock
from workbench.sessions.points import (POINTS_FILE, FramePoints, point_lines, points_text, read_points_csv,
                                       write_points_csv)
from workbench.sessions.results import (RESULTS_FILE, SIGMA_QUANTITIES, SIGMA_TERMS, SUMMARY_FILE,
                                        TOTAL_SIGMA_COLUMNS, empty_row, format_row, read_checkpoint_rows,
                                        results_frame, results_header, write_results_csv)
from workbench.sessions.session import Session, check_frame_size, load_session
from workbench.sessions.summary import RunSummary, summarize, write_summary
from workbench.sessions.truth import TRUE_FIELDS, TruthRow

#: checkpoint interval: appended rows reach the files at least this often (seconds)
CHECKPOINT_S = 2.0
#: a tracked video is cut into runs of this many frames, one per worker job: each starts with a
#: detection from scratch (the tracker re-reads the codes every 30 frames anyway), so the cut
#: costs ~1 detection per 60 frames, and the runs use both cores
SEGMENT_FRAMES = 60


@dataclass
class FrameJob:
    """Everything one worker needs for one frame (picklable)."""

    index: int
    name: str
    layout: Layout
    camera: CameraModel
    camera_path: str
    R_ref: np.ndarray
    robust: bool
    refine: str
    path: str = ""               # image file, or
    image: np.ndarray | None = None  # a decoded video frame


@dataclass
class FrameResult:
    index: int
    pose: PoseEstimate
    n_ids: int
    refined: bool
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tracked: bool = False  # points from the track of the frames before (caltag.track), not detected


@dataclass
class ResumeReport:
    """Why rows of an earlier run were not kept (each is run again)."""

    n_damaged: int = 0           # lines that failed validation, or rows with a pose but no points
    n_changed_frames: int = 0    # frame content changed (e.g. `capture --force` onto new frames)
    changed_setup: list[str] = field(default_factory=list)  # camera / marker / options that changed
    n_changed_setup: int = 0

    def lines(self) -> list[str]:
        """One human line per reason (empty when every earlier row was kept)."""
        out = []
        if self.n_changed_setup:
            out.append(f"{', '.join(self.changed_setup) or 'the set-up'} changed since the last run: "
                       f"re-running {self.n_changed_setup} frame(s)")
        if self.n_changed_frames:
            out.append(f"{self.n_changed_frames} frame(s) changed since the last run: re-running them")
        if self.n_damaged:
            out.append(f"{self.n_damaged} damaged checkpoint row(s) in results.csv/points.csv: re-running them")
        return out


@dataclass
class RunResult:
    """What a run did: files written, frames done, whether it was cancelled, the summary."""

    results_path: Path
    summary_path: Path | None
    n_frames: int
    n_done: int
    n_new: int
    cancelled: bool
    summary: RunSummary
    resume: ResumeReport = field(default_factory=ResumeReport)


# ---- per frame (runs in the workers) ---------------------------------------------------
def process_frame(job: FrameJob) -> FrameResult:
    """Detect the marker in one frame and estimate its pose (optionally whole-marker refined)."""
    from workbench.sessions.frames import read_frame_file

    image = job.image if job.image is not None else read_frame_file(Path(job.path))
    check_frame_size(image, job.camera, job.name, job.camera_path)
    res = pose_from_image(image, job.layout, job.camera, robust=job.robust, refine=job.refine, R_ref=job.R_ref)
    return FrameResult(job.index, res.pose, res.n_ids, res.refined, res.rows, res.cols, res.image_px)


def process_segment(jobs: list[FrameJob]) -> list[FrameResult]:
    """Consecutive video frames tracked from frame to frame (:class:`workbench.caltag.track.Tracker`,
    the first one detected from scratch), each posed from the points the tracker found."""
    from workbench.caltag.track import Tracker

    out = []
    tracker = Tracker(jobs[0].layout) if jobs else None
    for job in jobs:
        assert job.image is not None and tracker is not None  # segments are made of decoded video frames
        check_frame_size(job.image, job.camera, job.name, job.camera_path)
        found = tracker.update(job.image)
        res = pose_from_image(job.image, job.layout, job.camera, robust=job.robust, refine=job.refine,
                              R_ref=job.R_ref, detection=found.detection)
        out.append(FrameResult(job.index, res.pose, res.n_ids, res.refined, res.rows, res.cols, res.image_px,
                               found.tracked))
    return out


# ---- rows ----------------------------------------------------------------------------
def pose_row(index: int, name: str, timestamp_s: float, res: FrameResult, truth: TruthRow | None,
             R_ref: np.ndarray, frame_sha256: str = "", setup_sha256: str = "") -> dict:
    """One ``results.csv`` row: detection counts, pose, sigmas, truth, Eq. 4/5 errors, fingerprints."""
    p = res.pose
    row = empty_row()
    row.update(frame=index, image=name, timestamp_s=timestamp_s, ok=int(p.ok), n_points=int(p.n_points),
               n_ids=int(res.n_ids), ambiguous=int(p.ambiguous), refined=int(res.refined),
               error=p.error or "", frame_sha256=frame_sha256, setup_sha256=setup_sha256,
               tracked=int(res.tracked))
    if p.ok:
        row.update(rms_px=p.rms_px, alt_rms_px=p.alt_rms_px, roll_deg=p.roll_deg, pitch_deg=p.pitch_deg,
                   yaw_deg=p.yaw_deg, x_mm=p.centre_cam_mm[0], y_mm=p.centre_cam_mm[1], depth_mm=p.depth_mm)
        row.update({f"rvec_{a}": v for a, v in zip("xyz", p.rvec)})
        row.update({f"t_{a}_mm": v for a, v in zip("xyz", p.t_mm)})
        row.update({c: p.sigma.get(c[len("sigma_"):], math.nan) for c in TOTAL_SIGMA_COLUMNS})
        row.update({f"sigma_{t}_{q}": p.sigma_terms[t][q] for t in SIGMA_TERMS for q in SIGMA_QUANTITIES})
    return apply_truth(row, truth, R_ref)


def apply_truth(row: dict, truth: TruthRow | None, R_ref: np.ndarray) -> dict:
    """Set ``config``, ``true_*`` and the Eq. 4/5 errors (:func:`~workbench.analysis.pose_errors.truth_errors`)
    of a row from its estimate and ``truth``.

    Also used on the rows kept by a resumed run, so an edited ground_truth.csv takes effect
    without redoing the frames.
    """
    row["config"] = truth.config if truth else ""
    row.update(truth.values() if truth else {k: math.nan for k in TRUE_FIELDS})
    R = None
    if row["ok"]:
        R = cv2.Rodrigues(np.array([row["rvec_x"], row["rvec_y"], row["rvec_z"]], float))[0]
    errors = truth_errors(row, row, R, R_ref)
    row.update({k: (v if row["ok"] else math.nan) for k, v in errors.items()})
    return row


# ---- resuming --------------------------------------------------------------------------
def _kept_rows(session: Session, results_path: Path, points_path: Path, frame_sha: list[str],
               setup: SetupFingerprint, recorded_setup: dict) -> tuple[dict, dict, ResumeReport]:
    """Rows (and their points) of an earlier run that still hold for this session's inputs."""
    rows, damaged = read_checkpoint_rows(results_path)
    names = session.frames.names
    for f, row in sorted(rows.items()):
        if f >= len(names) or row["image"] != names[f]:
            raise UserError(f"{results_path}: frame {f} is {row['image']!r} but the session now has "
                            f"{names[f] if f < len(names) else 'no such frame'}; "
                            f"rerun with `workbench run {session.folder} --force`")
    points = read_points_csv(points_path)
    report = ResumeReport(n_damaged=damaged)
    kept, kept_points = {}, {}
    for f, row in rows.items():
        if row["setup_sha256"] != setup.sha256:
            report.n_changed_setup += 1
        elif row["frame_sha256"] != frame_sha[f]:
            report.n_changed_frames += 1
        elif row["ok"] and (f not in points or len(points[f].rows) != row["n_points"]):
            report.n_damaged += 1  # a pose without its points (points.csv cut short)
        else:
            kept[f] = row
            if row["ok"]:
                kept_points[f] = points[f]
    if report.n_changed_setup:
        report.changed_setup = setup.changed(recorded_setup) if recorded_setup else []
    return kept, kept_points, report


def recorded_summary(summary_path: Path) -> dict:
    """The earlier run's summary.json (``{}`` when missing or unreadable)."""
    import json

    try:
        data = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):  # RecursionError: nested too deep
        return {}
    return data if isinstance(data, dict) else {}


def _check_same_reference(recorded: dict, R_ref: np.ndarray, folder: Path) -> None:
    """Kept rows hold angles relative to the earlier run's reference; refuse if it changed."""
    old = recorded.get("R_ref")
    try:
        same = old is None or np.allclose(np.asarray(old, float), R_ref, atol=1e-9)
    except (TypeError, ValueError):
        same = False
    if not same:
        raise UserError(f"{folder / 'session.toml'}: the reference orientation changed since the last run; "
                        f"rerun with `workbench run {folder} --force`")


# ---- checkpoints -----------------------------------------------------------------------
class Checkpoint:
    """Appends finished frames to a points file and a results file (points first), flushing at
    least every ``interval_s`` seconds: O(1) per frame instead of rewriting both files.

    ``results_start`` and ``points_start`` start the files (their headers and the rows an earlier
    run left that are kept), written atomically once; :meth:`add` appends one frame. The columns
    are the caller's: one-marker runs (:func:`_checkpoint`) and rig runs
    (:mod:`workbench.sessions.rig_run`) share it.
    """

    def __init__(self, results_path: Path, points_path: Path, results_start: str, points_start: str,
                 interval_s: float):
        self.interval_s = interval_s
        write_text_atomic(results_path, results_start, force=True)
        write_text_atomic(points_path, points_start, force=True)
        self._points = points_path.open("a", encoding="utf-8", newline="")
        self._results = results_path.open("a", encoding="utf-8", newline="")
        self._writer = csv.writer(self._results, lineterminator="\n")
        self._last = time.monotonic()

    def add(self, fields: list[str], point_text: str = "") -> None:
        """Append one frame: its points' lines (``point_text``, may be empty), then its results row."""
        with self._writing():
            self._points.write(point_text)
            self._writer.writerow(fields)
            if time.monotonic() - self._last >= self.interval_s:
                self.flush()

    def flush(self) -> None:
        with self._writing():
            self._points.flush()   # points before results: a row with a pose always has its points
            self._results.flush()
        self._last = time.monotonic()

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        try:
            yield
        except OSError as exc:  # e.g. the disk is full: the frames already flushed are kept for the rerun
            raise output_error(self._results.name, exc) from None

    def close(self) -> None:
        if self._results.closed:
            return
        with contextlib.suppress(UserError, ValueError):
            self.flush()
        for fh in (self._points, self._results):
            with contextlib.suppress(OSError):
                fh.close()


def _checkpoint(results_path: Path, points_path: Path, rows: dict, points: dict, interval_s: float) -> Checkpoint:
    """The checkpoint of a one-marker run, started with the rows (and points) kept from an earlier run."""
    text = results_header() + "".join(_csv_line(format_row(rows[f])) for f in sorted(rows))
    return Checkpoint(results_path, points_path, text, points_text(points), interval_s)


def _csv_line(fields: list[str]) -> str:
    import io
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(fields)
    return buf.getvalue()


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: the run stops, keeping every finished frame."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`Terminated` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


# ---- the loop ------------------------------------------------------------------------
def _reference_rotation(session: Session) -> np.ndarray:
    idx = session.reference_index()
    if idx is None:
        return R_FACING_CAMERA
    job = _job(session, idx, R_FACING_CAMERA, image=session.frames.read(idx))
    res = process_frame(job)
    if not res.pose.ok:
        raise UserError(f"{session.folder / 'session.toml'}: reference_frame {session.frames.names[idx]!r} "
                        f"has no pose ({res.pose.error}); name a frame where the marker is visible")
    return res.pose.R


def _job(session: Session, index: int, R_ref, image=None) -> FrameJob:
    cfg = session.config
    path = str(session.frames.paths[index]) if session.frames.kind == "images" else ""
    return FrameJob(index, session.frames.names[index], session.layout, session.camera,
                    str(cfg.camera_path), np.asarray(R_ref), cfg.robust, cfg.refine, path=path,
                    image=image)


def _jobs(session: Session, pending: list[int], R_ref) -> Iterator[FrameJob]:
    """Jobs in frame order; a video is decoded once, lazily (the pool holds a few frames at a time)."""
    if session.frames.kind == "video":
        for i, img in session.frames.iter_frames(pending):
            yield _job(session, i, R_ref, image=img)
    else:
        for i in pending:
            yield _job(session, i, R_ref)


def segments(jobs: Iterator, length: int = SEGMENT_FRAMES) -> Iterator[list]:
    """Runs of at most ``length`` consecutive frames (a gap in the jobs' ``index`` starts a new run)."""
    run: list = []
    for job in jobs:
        if run and (len(run) >= length or job.index != run[-1].index + 1):
            yield run
            run = []
        run.append(job)
    if run:
        yield run


def frame_results(pool: WorkerPool, jobs: Iterator, per_frame: Callable, per_segment: Callable,
                  track: bool) -> Iterator:
    """Worker results in frame order, for one-marker and rig runs alike: with ``track``, the jobs
    (video frames, each with an ``index``) cut into :func:`segments` of :data:`SEGMENT_FRAMES`, each
    tracked from frame to frame by ``per_segment(list of jobs) -> list of results`` in one worker
    job (one segment in flight per worker, one queued); else ``per_frame(job)`` on every frame."""
    if track:
        for segment in pool.imap(per_segment, segments(jobs), window=pool.workers + 1):
            yield from segment
    else:
        yield from pool.imap(per_frame, jobs)


def _results(pool: WorkerPool, session: Session, pending: list[int], R_ref, track: bool) -> Iterator[FrameResult]:
    """Frame results in frame order: a video tracked in segments (one per job), else frame by frame."""
    return frame_results(pool, _jobs(session, pending, R_ref), process_frame, process_segment, track)


def run_session(session_dir, workers: int | None = None, force: bool = False,
                progress: Callable[[int, int], None] | None = None,
                cancel: threading.Event | None = None,
                on_row: Callable[[dict], None] | None = None, checkpoint_every: int | None = None,
                checkpoint_s: float = CHECKPOINT_S, track: bool = True,
                summary_progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run detection + pose over every frame of the session at ``session_dir``.

    Resumes: rows already in ``results.csv`` whose fingerprints match are kept unless ``force``.
    ``progress(done, total)`` counts frames (including resumed ones); ``cancel`` (a
    :class:`threading.Event`) stops after the frames in flight, keeping everything done;
    ``on_row(row)`` sees each new row. Finished frames reach the files every ``checkpoint_s``
    seconds, or every ``checkpoint_every`` frames when that is given. SIGTERM and Ctrl-C stop the
    run the same way (the files keep every finished frame; the exception propagates).
    ``track``: a video session's frames are tracked from frame to frame in segments of
    :data:`SEGMENT_FRAMES` (each row's ``tracked`` says whether its points were tracked or
    detected); False detects every frame from scratch. Image folders are always detected.
    ``summary_progress(done, total)`` counts the per-configuration joint fits that follow the frames
    (:func:`workbench.sessions.summary.joint_marker_estimates`).
    """
    folder = Path(session_dir)
    load_session_config(folder)  # a folder that is no session gets that message, and no lock file
    with session_lock(folder, "run"), sigterm_as_interrupt():
        return _run_locked(folder, workers, force, progress, cancel, on_row, checkpoint_every, checkpoint_s, track,
                           summary_progress)


# ---- the loop both session kinds share ----------------------------------------------------
def drive_rows(results, record: Callable, ckpt: "Checkpoint", done: int, n: int, on_row=None, progress=None,
               cancel: threading.Event | None = None, checkpoint_every: int = 0) -> tuple[int, bool]:
    """Feed each worker result to ``record`` (which stores it and returns ``(row, CSV fields,
    point lines)``), append it to the checkpoint, report it, and stop once ``cancel`` is set:
    ``(frames added, cancelled)``. ``done`` of ``n`` frames were done before."""
    n_new = 0
    for res in results:
        row, fields, point_text = record(res)
        ckpt.add(fields, point_text)
        n_new += 1
        if checkpoint_every and n_new % checkpoint_every == 0:
            ckpt.flush()
        if on_row:
            on_row(row)
        if progress:
            progress(done + n_new, n)
        if cancel is not None and cancel.is_set():
            return n_new, True
    return n_new, False


@contextlib.contextmanager
def keeping_done_frames(folder: Path, ckpt: "Checkpoint", rows: dict, finish: Callable[[], object]) -> Iterator[None]:
    """Around a run's loop: on Ctrl-C, SIGTERM, a bad frame or a killed worker, close the
    checkpoint and ``finish()`` (both CSVs sorted, a summary saying incomplete) from the frames
    done, then let the error through (a killed worker as one line)."""
    try:
        yield
    except (KeyboardInterrupt, UserError, BrokenProcessPool) as exc:
        ckpt.close()
        if rows:
            finish()
        if isinstance(exc, BrokenProcessPool):
            raise UserError(f"{folder}: a worker process died ({exc}); the frames done so far are kept, "
                            f"rerun `workbench run {folder}` to continue") from None
        raise
    finally:
        ckpt.close()


def _run_locked(folder, workers, force, progress, cancel, on_row, checkpoint_every, checkpoint_s,
                track: bool = True, summary_progress=None) -> RunResult:
    session = load_session(folder)
    cfg = session.config
    whole_marker_refiner(cfg.refine)  # fail early when the mode is unknown
    folder = session.folder
    results_path, points_path, summary_path = folder / RESULTS_FILE, folder / POINTS_FILE, folder / SUMMARY_FILE
    track = track and session.frames.kind == "video"
    setup = setup_fingerprint(session, track)
    frame_sha = frame_fingerprints(session.frames)
    recorded = recorded_summary(summary_path)
    R_ref = _reference_rotation(session)
    rows: dict[int, dict] = {}
    points: dict[int, FramePoints] = {}
    resume = ResumeReport()
    if results_path.exists() and not force:
        rows, points, resume = _kept_rows(session, results_path, points_path, frame_sha, setup,
                                          (recorded.get("inputs") or {}).get("setup") or {})
    if rows:
        _check_same_reference(recorded, R_ref, folder)
    for f, row in rows.items():
        apply_truth(row, session.truth.get(f), R_ref)
    n = len(session.frames)
    pending = [i for i in range(n) if i not in rows]
    done = n - len(pending)
    if progress:
        progress(done, n)
    interval = 0.0 if checkpoint_every else checkpoint_s

    def record(res: FrameResult):
        i = res.index
        rows[i] = row = pose_row(i, session.frames.names[i], session.frames.timestamps_s[i], res,
                                 session.truth.get(i), R_ref, frame_sha[i], setup.sha256)
        pts = None
        if res.pose.ok:
            pts = points[i] = FramePoints(res.rows, res.cols, session.layout.point_mm(res.rows, res.cols),
                                          res.image_px)
        return row, format_row(row), point_lines(i, pts) if pts is not None else ""

    with WorkerPool(min(WorkerPool(workers).workers, max(1, len(pending)))) as pool:
        ckpt = _checkpoint(results_path, points_path, rows, points, interval)
        with keeping_done_frames(folder, ckpt, rows, lambda: _finish(session, rows, points, R_ref, setup, frame_sha,
                                                                      None, results_path, points_path, summary_path)):
            n_new, cancelled = drive_rows(_results(pool, session, pending, R_ref, track), record, ckpt, done, n,
                                          on_row, progress, cancel, checkpoint_every)
        if not rows:
            raise UserError(f"{folder}: no frames were processed")
        summary = _finish(session, rows, points, R_ref, setup, frame_sha, pool, results_path, points_path,
                          summary_path, summary_progress)
    return RunResult(results_path, summary_path, n, len(rows), n_new, cancelled, summary, resume)


def _finish(session, rows, points, R_ref, setup, frame_sha, pool, results_path, points_path, summary_path,
            progress=None):
    """Rewrite both CSVs sorted and write the summary from exactly the rows written, with the
    fingerprint of that results.csv. ``pool`` None: interrupted, no joint whole-marker step."""
    df = results_frame(list(rows.values()))
    write_points_csv(points, points_path)
    write_results_csv(df, results_path)
    summary = summarize(df, session, points, R_ref, complete=len(rows) == len(session.frames), pool=pool,
                        setup=setup, frame_sha=frame_sha, results_path=results_path, progress=progress)
    write_summary(summary, summary_path)
    return summary
