"""``summary.json``: the run record — statistics, joint estimates, the verdict and the fingerprints.

Figures (docs/sessions.md): frame counts; per-frame error mean/max of the geodesic rotation
error, pitch (Eq. 4) and depth (Eq. 5); the share of frames with |error| <= 3 sigma and the
ratio RMS error / mean sigma for pitch and depth (the honesty of the uncertainty); per
configuration the joint estimate of one pose from all its frames (Eq. 3 summed over
images) and its errors, the inverse-variance fusion of the per-frame poses, and — when the
whole-marker refiner is available — the joint whole-marker pose of all its frames; the one
acceptance verdict (:func:`workbench.analysis.acceptance.verdict`, INCOMPLETE for a partial run);
the fingerprints of the inputs and of the ``results.csv`` this summary was computed from.

The hand-off is typed: :class:`RunSummary` (with :class:`ConfigSummary` and :class:`ErrorStats`);
:meth:`RunSummary.to_dict` is the JSON schema (``type = "workbench-session-summary"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pandas as pd

from workbench import __version__
from workbench.analysis.acceptance import INCOMPLETE, verdict
from workbench.analysis.pose_errors import truth_errors
from workbench.errors import UserError
from workbench.jsonio import write_json
from workbench.pose.angles import CONVENTION, rotation_from_euler
from workbench.pose.estimate import PoseEstimate, estimate_joint_pose
from workbench.pose.printed import print_model
from workbench.sessions.fingerprint import SetupFingerprint, frames_fingerprint, sha_file, truth_fingerprint
from workbench.sessions.points import FramePoints
from workbench.sessions.results import SIGMA_QUANTITIES, SIGMA_TERMS, TOTAL_SIGMA_COLUMNS
from workbench.sessions.truth import TruthRow

SUMMARY_FORMAT = 1
SUMMARY_TYPE = "workbench-session-summary"
ESTIMATE_KEYS = ("roll_deg", "pitch_deg", "yaw_deg", "x_mm", "y_mm", "depth_mm")


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class ErrorStats:
    """n, mean, max and RMS of the finite values (None when there are none)."""

    n: int
    mean: float | None
    max: float | None
    rms: float | None

    @classmethod
    def of(cls, values) -> "ErrorStats":
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        if not v.size:
            return cls(0, None, None, None)
        return cls(int(v.size), _f(v.mean()), _f(v.max()), _f(np.sqrt(np.mean(v ** 2))))

    def to_dict(self) -> dict:
        return {"n": self.n, "mean": self.mean, "max": self.max, "rms": self.rms}


def honesty(err, sigma) -> dict:
    """How well the predicted sigmas hold the errors, over frames with both known.

    ``within_3sigma``: share of |err| <= 3 sigma; ``rms_z``: RMS of err / sigma (1 = exact,
    frame by frame); ``rms_over_mean_sigma``: RMS(err) / mean(sigma), meaningful within one
    configuration (over mixed configurations the largest errors dominate it).
    """
    e, s = np.asarray(err, float), np.asarray(sigma, float)
    m = np.isfinite(e) & np.isfinite(s) & (s > 0)
    if not m.any():
        return {"n": 0, "within_3sigma": None, "rms_z": None, "rms_over_mean_sigma": None}
    e, s = e[m], s[m]
    return {"n": int(m.sum()), "within_3sigma": _f(np.mean(np.abs(e) <= 3 * s)),
            "rms_z": _f(np.sqrt(np.mean((e / s) ** 2))),
            "rms_over_mean_sigma": _f(np.sqrt(np.mean(e ** 2)) / s.mean())}


def _honesty_pitch_depth(ok: pd.DataFrame) -> dict:
    """:func:`honesty` of the pitch and depth sigmas over frames with a pose."""
    return {"pitch_deg": honesty(ok["true_pitch_deg"] - ok["pitch_deg"], ok["sigma_pitch_deg"]),
            "depth_mm": honesty(ok["true_depth_mm"] - ok["depth_mm"], ok["sigma_depth_mm"])}


def error_stats(df: pd.DataFrame) -> dict[str, ErrorStats]:
    ok = df[df["ok"] == 1]
    return {"rotation_deg": ErrorStats.of(ok["err_rot_deg"]), "pitch_deg": ErrorStats.of(ok["err_pitch_deg"]),
            "roll_deg": ErrorStats.of(ok["err_roll_deg"]), "yaw_deg": ErrorStats.of(ok["err_yaw_deg"]),
            "depth_mm": ErrorStats.of(ok["err_depth_mm"])}


# ---- estimates of one configuration ----------------------------------------------------
def _estimate_record(values: dict, sigma: dict, R, truth: TruthRow, R_ref, sigma_terms: dict | None = None,
                     **extra) -> dict:
    """An estimate with its Eq. 4/5 errors against ``truth`` (the JSON record of joint estimates);
    ``sigma`` the total, ``sigma_terms`` per term of the error budget (None: an unknown term)."""
    errs = truth_errors(values, truth.values(), R, R_ref)
    out = {"ok": True, **extra, **{k: _f(values[k]) for k in ESTIMATE_KEYS},
           "sigma": {k: _f(v) for k, v in sigma.items()},
           "sigma_terms": {t: None if s is None else {k: _f(v) for k, v in s.items()}
                           for t, s in (sigma_terms or {}).items()},
           "err_depth_mm": _f(errs["err_depth_mm"]), "err_pitch_deg": _f(errs["err_pitch_deg"])}
    if math.isfinite(errs["err_rot_deg"]):
        out["err_rot_deg"] = errs["err_rot_deg"]
    return out


def pose_record(p: PoseEstimate, truth: TruthRow, R_ref, **extra) -> dict:
    """:func:`_estimate_record` of a :class:`PoseEstimate`."""
    values = {"roll_deg": p.roll_deg, "pitch_deg": p.pitch_deg, "yaw_deg": p.yaw_deg, "depth_mm": p.depth_mm,
              "x_mm": p.centre_cam_mm[0], "y_mm": p.centre_cam_mm[1]}
    terms = {t: None if t in p.unknown_terms else s for t, s in p.sigma_terms.items()}
    return _estimate_record(values, p.sigma, p.R, truth, R_ref, terms, **extra, n_points=int(p.n_points),
                            rms_px=_f(p.rms_px), ambiguous=bool(p.ambiguous))


def _row_terms(row: pd.Series) -> dict:
    """Per term of the budget, its sigmas in a results row (None: the term is unknown)."""
    out: dict[str, dict | None] = {}
    for t in SIGMA_TERMS:
        s = {q: row[f"sigma_{t}_{q}"] for q in SIGMA_QUANTITIES}
        out[t] = s if any(math.isfinite(float(v)) for v in s.values()) else None
    return out


def _row_record(row: pd.Series, truth: TruthRow, R_ref, **extra) -> dict:
    """:func:`_estimate_record` of one results row (a one-frame configuration's joint pose is its frame's)."""
    R = cv2.Rodrigues(np.array([row["rvec_x"], row["rvec_y"], row["rvec_z"]], float))[0]
    sigma = {k[len("sigma_"):]: row[k] for k in TOTAL_SIGMA_COLUMNS}
    return _estimate_record({k: row[k] for k in ESTIMATE_KEYS}, sigma, R, truth, R_ref, _row_terms(row), **extra,
                            n_points=int(row["n_points"]), rms_px=_f(row["rms_px"]),
                            ambiguous=bool(row["ambiguous"]))


def joint_estimate(frames, points: dict[int, FramePoints], session, R_ref, truth: TruthRow) -> dict:
    """Corner joint pose of one configuration from the points of its frames, with errors."""
    printed = print_model(session.layout)   # points.csv holds the nominal board points
    views = [(printed.board_points(points[f].board_mm), points[f].image_px) for f in frames if f in points]
    if not views:
        return {"ok": False, "n_frames": 0}
    p = estimate_joint_pose(views, session.camera, robust=session.config.robust, R_ref=R_ref,
                            centre_mm=session.layout.centre_mm(), printed=printed)
    if not p.ok:
        return {"ok": False, "n_frames": len(views), "error": p.error}
    return pose_record(p, truth, R_ref, n_frames=len(views))


@dataclass
class _JointJob:
    frames: list
    paths: list
    images: list
    views: list
    layout: Any
    camera: Any
    robust: bool
    refine: str
    R_ref: np.ndarray
    start: tuple[np.ndarray, np.ndarray]


def _joint_marker(job: _JointJob):
    from workbench.pose.image import joint_pose_from_images
    from workbench.sessions.frames import read_frame_file

    images = job.images or [read_frame_file(Path(p)) for p in job.paths]
    return joint_pose_from_images(images, job.views, job.layout, job.camera, robust=job.robust,
                                  refine=job.refine, R_ref=job.R_ref, start=job.start, fine_only=True)


def mean_pose(g: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """The chordal mean rotation and the mean translation of the per-frame poses of ``g``."""
    Rs = [cv2.Rodrigues(np.array([r["rvec_x"], r["rvec_y"], r["rvec_z"]], float))[0] for _, r in g.iterrows()]
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return R, g[["t_x_mm", "t_y_mm", "t_z_mm"]].to_numpy(float).mean(axis=0)


def joint_marker_estimates(df: pd.DataFrame, session, points: dict[int, FramePoints], R_ref,
                           pool=None, progress: Callable[[int, int], None] | None = None) -> dict:
    """Per configuration label: the joint whole-marker pose of all its frames with a pose
    (``{}`` when no joint refiner is available or ``pool`` is None: an interrupted run).

    No refinement is repeated: a configuration with one frame reuses that frame's refined pose;
    one with several starts from the mean of its frames' refined poses and runs only the fine
    joint stages (:func:`workbench.pose.image.joint_pose_from_images` ``fine_only``), one job per
    configuration on ``pool``; ``progress(done, total)`` counts those jobs as they finish.
    """
    from workbench.pose.image import joint_marker_refiner

    if pool is None or joint_marker_refiner(session.config.refine) is None:
        return {}
    out, jobs, labels = {}, [], []
    for label, g in df[(df["config"] != "") & (df["ok"] == 1)].groupby("config", sort=False):
        g = g[[int(f) in points for f in g["frame"]]]
        frames = [int(f) for f in g["frame"]]
        if not frames:
            continue
        truth = session.truth[frames[0]]
        if len(frames) == 1:
            row = g.iloc[0]
            out[label] = _row_record(row, truth, R_ref, n_frames=1, refined=bool(row["refined"]))
            continue
        src = session.frames
        paths = [str(src.paths[f]) for f in frames] if src.kind == "images" else []
        images = [] if paths else [im for _, im in src.iter_frames(frames)]
        views = [(points[f].board_mm, points[f].image_px) for f in frames]
        jobs.append(_JointJob(frames, paths, images, views, session.layout, session.camera,
                              session.config.robust, session.config.refine, np.asarray(R_ref), mean_pose(g)))
        labels.append(label)
    for done, (label, job, (pose, refined)) in enumerate(zip(labels, jobs, pool.imap(_joint_marker, jobs)), 1):
        if progress:
            progress(done, len(jobs))
        truth = session.truth[job.frames[0]]
        out[label] = (pose_record(pose, truth, R_ref, n_frames=len(job.frames), refined=refined)
                      if pose.ok else {"ok": False, "n_frames": len(job.frames), "error": pose.error})
    return out


def fused_estimate(g: pd.DataFrame, R_ref, truth: TruthRow) -> dict:
    """Inverse-variance mean of the per-frame estimates of one configuration.

    Cheap stand-in for a joint whole-marker fit: each angle and centre coordinate is the
    corners-sigma-weighted mean of its per-frame values; its sigma has the corners term of the
    mean (``1 / sqrt(sum 1/sigma_i^2)``) and the camera and print terms of one frame, which are
    common to every frame of a session and do not average away. The rotation error compares the
    fused angles with the truth.
    """
    ok = g[g["ok"] == 1]
    if ok.empty:
        return {"ok": False, "n_frames": 0}
    values, sigma = {}, {}
    terms: dict[str, dict | None] = {t: {} for t in SIGMA_TERMS}
    for q in ESTIMATE_KEYS:
        v, sd = ok[q].to_numpy(float), ok[f"sigma_corners_{q}"].to_numpy(float)
        w = 1.0 / np.maximum(sd, 1e-9) ** 2
        good = np.isfinite(v) & np.isfinite(w)
        values[q] = np.sum(w[good] * v[good]) / np.sum(w[good]) if good.any() else math.nan
        common = {t: float(np.sqrt(np.nanmean(ok[f"sigma_{t}_{q}"].to_numpy(float) ** 2)))
                  if ok[f"sigma_{t}_{q}"].notna().any() else math.nan for t in ("camera", "print")}
        corners = 1.0 / np.sqrt(np.sum(w[good])) if good.any() else math.nan
        for t, value in {"corners": corners, **common}.items():
            terms[t][q] = value  # type: ignore[index]
        sigma[q] = float(np.sqrt(corners ** 2 + sum(c ** 2 for c in common.values() if math.isfinite(c))))
    terms = {t: None if not any(math.isfinite(v) for v in s.values()) else s for t, s in terms.items() if s is not None}
    angles = [values[k] for k in ("roll_deg", "pitch_deg", "yaw_deg")]
    R = rotation_from_euler(angles[0], angles[1], angles[2], R_ref) if all(map(math.isfinite, angles)) else None
    return _estimate_record(values, sigma, R, truth, R_ref, terms, n_frames=len(ok))


# ---- the summary ---------------------------------------------------------------------
@dataclass
class ConfigSummary:
    """One configuration of the run: counts, truth, error statistics and joint estimates."""

    config: str
    n_frames: int
    n_ok: int
    n_ambiguous: int
    truth: TruthRow
    errors: dict[str, ErrorStats]
    honesty: dict
    joint: dict
    fused: dict
    joint_marker: dict | None

    def to_dict(self) -> dict:
        return {"config": self.config, "n_frames": self.n_frames, "n_ok": self.n_ok,
                "n_ambiguous": self.n_ambiguous, **{k: _f(v) for k, v in self.truth.values().items()},
                "errors": {k: v.to_dict() for k, v in self.errors.items()}, "honesty": self.honesty,
                "joint": self.joint, "fused": self.fused, "joint_marker": self.joint_marker}


@dataclass
class RunAcceptance:
    """The one verdict (PASS / FAIL / INCOMPLETE, or None without ground truth) and its criteria."""

    overall: str | None
    thresholds: dict
    criteria: list[dict]
    max_orientation_error_deg: float | None
    max_depth_error_mm: float | None
    note: str = ""

    def to_dict(self) -> dict:
        return {"overall": self.overall, "pass": None if self.overall is None else self.overall == "PASS",
                "thresholds": self.thresholds, "criteria": self.criteria,
                "max_orientation_error_deg": self.max_orientation_error_deg,
                "max_depth_error_mm": self.max_depth_error_mm, "note": self.note}


@dataclass
class RunSummary:
    """What a run found (see the module docstring); :meth:`to_dict` is ``summary.json``."""

    session: str
    site: str
    machine: str
    reference_frame: str | None
    R_ref: list
    complete: bool
    n_frames: int
    n_processed: int
    n_ok: int
    n_ambiguous: int
    n_refined: int
    rms_px: ErrorStats
    errors: dict[str, ErrorStats]
    honesty: dict
    acceptance: RunAcceptance
    configs: list[ConfigSummary]
    inputs: dict = field(default_factory=dict)
    results_sha256: str = ""
    budget: dict = field(default_factory=dict)   # :func:`budget_record`

    def to_dict(self) -> dict:
        return {
            "format": SUMMARY_FORMAT, "type": SUMMARY_TYPE, "workbench_version": __version__,
            "session": self.session, "site": self.site, "machine": self.machine,
            "convention": CONVENTION + "; X_cam = R X_board + t (mm); depth = z of board centre (mm)",
            "reference_frame": self.reference_frame, "R_ref": self.R_ref, "complete": self.complete,
            "n_frames": self.n_frames, "n_processed": self.n_processed, "n_ok": self.n_ok,
            "n_ambiguous": self.n_ambiguous, "n_refined": self.n_refined, "rms_px": self.rms_px.to_dict(),
            "errors": {k: v.to_dict() for k, v in self.errors.items()}, "honesty": self.honesty,
            "acceptance": self.acceptance.to_dict(), "configs": [c.to_dict() for c in self.configs],
            "inputs": self.inputs, "results_sha256": self.results_sha256, **self.budget}


def run_acceptance(df: pd.DataFrame, session, complete: bool) -> RunAcceptance:
    """The verdict of the run's rows with the session's thresholds: the analysis' own
    (:func:`workbench.analysis.analyse_frames`), INCOMPLETE while frames are missing."""
    from workbench.analysis.session import analyse_frames, session_thresholds

    thresholds = session_thresholds(session.config)
    errs = error_stats(df)
    worst = (errs["pitch_deg"].max, errs["depth_mm"].max)
    try:
        a = analyse_frames(df, thresholds, instruments=session.config.truth)
    except UserError as exc:  # no ground truth: nothing to judge
        return RunAcceptance(None, thresholds.to_dict(), [], *worst, note=str(exc))
    overall = verdict(a.criteria, complete)
    note = "" if overall != INCOMPLETE else f"{len(df)} of {len(session.frames)} frames processed"
    return RunAcceptance(overall, thresholds.to_dict(), [c.to_dict() for c in a.criteria], *worst, note=note)


def budget_record(ok: pd.DataFrame, session) -> dict:
    """``sigma_terms``: per term of the error budget its RMS 1-sigma over the frames with a pose
    (None: unknown), ``unknown_terms`` and why (``budget_notes``), and ``error_budget`` per depth band
    with the reference instruments (:func:`workbench.analysis.budget.error_budget`)."""
    from workbench.analysis.budget import error_budget
    from workbench.pose.budget_notes import unknown_term_notes

    terms: dict[str, dict | None] = {}
    for t in SIGMA_TERMS:
        cols = {q: ok[f"sigma_{t}_{q}"].astype(float) for q in SIGMA_QUANTITIES}
        terms[t] = ({q: _f(float(np.sqrt(np.nanmean(v ** 2)))) for q, v in cols.items()}
                    if any(v.notna().any() for v in cols.values()) else None)
    cfg = session.config
    return {"sigma_terms": terms, "unknown_terms": [t for t, v in terms.items() if v is None],
            "unknown_term_notes": unknown_term_notes(session.camera, session.layout, camera_file=cfg.camera,
                                                     layout_file=cfg.marker),
            "error_budget": error_budget(ok, cfg.truth).to_dict() if len(ok) else None}


def run_inputs(session, setup: SetupFingerprint, frame_sha: list[str]) -> dict:
    """The ``inputs`` record: what the results were computed from (compared by the report)."""
    cfg = session.config
    return {"setup": setup.to_dict(), "camera_file": cfg.camera, "marker_file": cfg.marker,
            "frames": {"n": len(frame_sha), "sha256": frames_fingerprint(session.frames.names, frame_sha)},
            "ground_truth": {"file": cfg.ground_truth, "sha256": truth_fingerprint(cfg.truth_path)}}


def summarize(df: pd.DataFrame, session, points: dict[int, FramePoints], R_ref, complete: bool = True,
              pool=None, setup: SetupFingerprint | None = None, frame_sha: list[str] | None = None,
              results_path: Path | None = None, progress: Callable[[int, int], None] | None = None) -> RunSummary:
    """The :class:`RunSummary` of a run's rows ``df`` (exactly the rows of ``results_path``, whose
    fingerprint it records). ``pool`` (a :class:`~workbench.parallel.WorkerPool`) runs the joint
    whole-marker estimates, reported to ``progress(done, total)`` per configuration; without a
    pool they are left out (an interrupted run)."""
    ok = df[df["ok"] == 1]
    marker_joint = joint_marker_estimates(df, session, points, R_ref, pool, progress)
    configs = []
    for label, g in df[df["config"] != ""].groupby("config", sort=False):
        frames = g["frame"].tolist()
        truth = session.truth[frames[0]]
        gok = g[g["ok"] == 1]
        configs.append(ConfigSummary(
            label, len(g), len(gok), int(gok["ambiguous"].sum()), truth, error_stats(g),
            _honesty_pitch_depth(gok), joint_estimate(frames, points, session, R_ref, truth),
            fused_estimate(g, R_ref, truth), marker_joint.get(label)))
    cfg = session.config
    return RunSummary(
        cfg.name, cfg.site, cfg.machine, cfg.reference_frame or None, np.asarray(R_ref, float).tolist(),
        bool(complete), len(session.frames), len(df), len(ok), int(ok["ambiguous"].sum()),
        int(ok["refined"].sum()), ErrorStats.of(ok["rms_px"]), error_stats(df), _honesty_pitch_depth(ok),
        run_acceptance(df, session, complete), configs,
        run_inputs(session, setup, frame_sha) if setup is not None and frame_sha is not None else {},
        sha_file(results_path) if results_path is not None else "", budget_record(ok, session))


def write_summary(summary: RunSummary, path: Path) -> Path:
    """Write ``summary.json`` atomically (it is rewritten by every run)."""
    return write_json(path, summary.to_dict(), force=True, indent=1)
