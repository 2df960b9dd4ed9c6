"""Accuracy of a rig session: joint-angle and tip errors, sigma honesty, working range,
per-distance statistics and the PASS/FAIL verdict against the session's joint thresholds.

Input is a rig session's results table (:mod:`workbench.sessions.rig_run`): per frame, per
joint ``<joint>_deg``, ``sigma_<joint>_deg``, ``err_<joint>_deg`` (``|true - estimate|``,
NaN without truth) and ``depth_<joint>_mm`` (camera distance of the joint's child marker);
``err_tip_mm`` (distance of the estimated to the true tip). Errors are Eq. 4-style absolute
errors, as everywhere in workbench.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

#: Thresholds a rig session is judged against (session.toml ``[acceptance]``), with defaults:
#: the largest joint-angle error (deg) and the largest tip position error (mm).
RIG_THRESHOLDS = {"joint_deg": 0.5, "tip_mm": 30.0}


@dataclass(frozen=True)
class JointStats:
    """One joint over a session: frames with an angle (``n``) and gaps (``n_gap``); with truth,
    the error's mean and max (deg) and the share of frames within 3 sigma; the mean sigma and
    the measured working range (min, max deg)."""

    n: int
    n_gap: int
    n_truth: int
    error_deg_mean: float
    error_deg_max: float
    within_3sigma: float
    sigma_deg_mean: float
    range_deg: tuple[float, float]


@dataclass(frozen=True)
class TipStats:
    """The tip position error (mm) over the frames that have both an estimate and truth."""

    n: int
    error_mm_mean: float
    error_mm_max: float


@dataclass(frozen=True)
class DistanceStats:
    """Joint-angle errors of the frames whose child marker is about ``distance_m`` away."""

    distance_m: float
    joints: dict[str, dict[str, float]]


@dataclass(frozen=True)
class RigVerdict:
    """PASS/FAIL against ``thresholds``; ``passed`` is None when nothing could be judged."""

    thresholds: dict[str, float]
    max_joint_error_deg: float
    max_tip_error_mm: float
    passed: bool | None


@dataclass
class RigAccuracy:
    """Everything :func:`rig_accuracy` finds (typed; :meth:`to_dict` for summary.json)."""

    joints: dict[str, JointStats]
    tip: TipStats
    distances: list[DistanceStats] = field(default_factory=list)
    verdict: RigVerdict | None = None

    def to_dict(self) -> dict:
        return {"joints": {k: asdict(v) for k, v in self.joints.items()}, "tip": asdict(self.tip),
                "distances": [asdict(d) for d in self.distances],
                "acceptance": None if self.verdict is None else asdict(self.verdict)}


def _finite(s: pd.Series) -> np.ndarray:
    a = pd.to_numeric(s, errors="coerce").to_numpy(float)
    return a[np.isfinite(a)]


def joint_stats(df: pd.DataFrame, joint: str) -> JointStats:
    """Statistics of one joint's columns of a rig results table."""
    angle = pd.to_numeric(df[f"{joint}_deg"], errors="coerce").to_numpy(float)
    sigma = pd.to_numeric(df[f"sigma_{joint}_deg"], errors="coerce").to_numpy(float)
    err = pd.to_numeric(df[f"err_{joint}_deg"], errors="coerce").to_numpy(float)
    have = np.isfinite(angle)
    judged = have & np.isfinite(err)
    e = err[judged]
    within = float(np.mean(e <= 3 * sigma[judged])) if judged.any() else math.nan
    rng = (float(np.min(angle[have])), float(np.max(angle[have]))) if have.any() else (math.nan, math.nan)
    return JointStats(int(have.sum()), int((~have).sum()), int(judged.sum()),
                      float(e.mean()) if e.size else math.nan, float(e.max()) if e.size else math.nan, within,
                      float(np.mean(sigma[have])) if have.any() else math.nan, rng)


def tip_stats(df: pd.DataFrame) -> TipStats:
    e = _finite(df["err_tip_mm"]) if "err_tip_mm" in df else np.zeros(0)
    return TipStats(int(e.size), float(e.mean()) if e.size else math.nan, float(e.max()) if e.size else math.nan)


def distance_stats(df: pd.DataFrame, joints: list[str], bin_m: float = 1.0) -> list[DistanceStats]:
    """Per distance bin (``bin_m``, of the joint's child marker), each joint's error n/mean/max."""
    rows: dict[float, dict[str, dict[str, float]]] = {}
    for j in joints:
        depth = pd.to_numeric(df[f"depth_{j}_mm"], errors="coerce").to_numpy(float)
        err = pd.to_numeric(df[f"err_{j}_deg"], errors="coerce").to_numpy(float)
        ok = np.isfinite(depth) & np.isfinite(err)
        bins = np.round(depth[ok] / 1000.0 / bin_m) * bin_m
        for b in np.unique(bins):
            e = err[ok][bins == b]
            rows.setdefault(float(b), {})[j] = {"n": int(e.size), "error_deg_mean": float(e.mean()),
                                                "error_deg_max": float(e.max())}
    return [DistanceStats(d, rows[d]) for d in sorted(rows)]


def verdict(stats: dict[str, JointStats], tip: TipStats, thresholds: dict[str, float]) -> RigVerdict:
    """PASS when every judged joint's max error is within ``joint_deg`` and the tip's within
    ``tip_mm``; FAIL otherwise; None when no frame had truth."""
    th = {k: float(thresholds.get(k, v)) for k, v in RIG_THRESHOLDS.items()}
    errs = [s.error_deg_max for s in stats.values() if s.n_truth]
    max_joint = max(errs) if errs else math.nan
    max_tip = tip.error_mm_max if tip.n else math.nan
    if not errs and not tip.n:
        return RigVerdict(th, max_joint, max_tip, None)
    ok = (not errs or max_joint <= th["joint_deg"]) and (not tip.n or max_tip <= th["tip_mm"])
    return RigVerdict(th, max_joint, max_tip, bool(ok))


def rig_accuracy(df: pd.DataFrame, joints: list[str], thresholds: dict[str, float] | None = None) -> RigAccuracy:
    """Joint, tip and per-distance statistics and the verdict of a rig results table."""
    stats = {j: joint_stats(df, j) for j in joints}
    tip = tip_stats(df)
    return RigAccuracy(stats, tip, distance_stats(df, joints), verdict(stats, tip, thresholds or {}))
