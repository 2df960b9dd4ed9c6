"""Truth-vs-estimate pose errors: the paper's Eq. 4 (per Euler angle, deg) and Eq. 5 (per
translation axis of the board centre and for depth, mm), plus the geodesic rotation error.

:func:`truth_errors` is the one computation of these errors: the run uses it for each
``results.csv`` row, the run summary for its joint and fused estimates, the analysis (through
:func:`frame_errors`) for a whole results table.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import pandas as pd

from workbench.pose.angles import angle_error_deg, rotation_angle_deg, rotation_from_euler

#: quantity -> (estimate column, truth column, error column, sigma column or None, unit)
ERROR_QUANTITIES: dict[str, tuple[str, str, str, str | None, str]] = {
    "roll": ("roll_deg", "true_roll_deg", "err_roll_deg", "sigma_roll_deg", "deg"),
    "pitch": ("pitch_deg", "true_pitch_deg", "err_pitch_deg", "sigma_pitch_deg", "deg"),
    "yaw": ("yaw_deg", "true_yaw_deg", "err_yaw_deg", "sigma_yaw_deg", "deg"),
    "x": ("x_mm", "true_x_mm", "err_x_mm", "sigma_x_mm", "mm"),
    "y": ("y_mm", "true_y_mm", "err_y_mm", "sigma_y_mm", "mm"),
    "depth": ("depth_mm", "true_depth_mm", "err_depth_mm", "sigma_depth_mm", "mm"),
}
ERROR_COLUMNS = tuple(q[2] for q in ERROR_QUANTITIES.values()) + ("err_rot_deg",)


def _scalar(v):
    return float(v) if np.ndim(v) == 0 else v


def truth_errors(estimate: Mapping[str, Any], truth: Mapping[str, Any], R_est=None,
                 R_ref=None) -> dict[str, Any]:
    """``err_<q>`` for every quantity of :data:`ERROR_QUANTITIES`, and ``err_rot_deg``.

    ``estimate`` maps ``roll_deg`` .. ``depth_mm`` and ``truth`` maps ``true_roll_deg`` ..
    ``true_depth_mm`` to scalars or equal-length arrays (a missing key counts as NaN). Angle
    errors are wrapped to [0, 180] deg; NaN where either side is unknown. ``err_rot_deg`` (the
    geodesic angle between the true rotation, from the three true angles relative to ``R_ref``,
    and ``R_est``, one 3 x 3 estimated rotation) is NaN without ``R_est``/``R_ref`` or a true angle.
    """
    def get(m, k):
        return m.get(k, math.nan) if hasattr(m, "get") else m[k]

    out: dict[str, Any] = {}
    for est, true, err, _, unit in ERROR_QUANTITIES.values():
        if unit == "deg":
            out[err] = angle_error_deg(get(truth, true), get(estimate, est))
        else:
            out[err] = _scalar(np.abs(np.asarray(get(truth, true), float) - np.asarray(get(estimate, est), float)))
    angles = [get(truth, f"true_{k}_deg") for k in ("roll", "pitch", "yaw")]
    out["err_rot_deg"] = math.nan
    if R_est is not None and R_ref is not None and all(np.ndim(a) == 0 and math.isfinite(a) for a in angles):
        R_est = np.asarray(R_est, float)
        if np.all(np.isfinite(R_est)):
            out["err_rot_deg"] = rotation_angle_deg(rotation_from_euler(angles[0], angles[1], angles[2], R_ref), R_est)
    return out


def frame_errors(results: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``results`` with every Eq. 4/5 error filled in by :func:`truth_errors`.

    An error the run already wrote is kept where the estimate or truth is missing (and
    ``err_rot_deg``, which needs the session's reference rotation, is the run's). Frames
    without a pose (``ok == 0``) get NaN errors: they count against the detection rate, not
    the accuracy.
    """
    df = results.copy()
    ok = df["ok"].astype(int) == 1
    cols = {c: df[c].astype(float).to_numpy() for q in ERROR_QUANTITIES.values() for c in q[:2]}
    computed = truth_errors(cols, cols)
    for err in ERROR_COLUMNS[:-1]:
        value = pd.Series(computed[err], index=df.index)
        df[err] = value.where(value.notna(), df[err].astype(float))
        df.loc[~ok, err] = np.nan
    df.loc[~ok, "err_rot_deg"] = np.nan
    return df
