"""Per-frame absolute errors, the paper's Eq. 4 (per Euler angle, deg) and
Eq. 5 (per translation axis of the board centre and for depth, mm)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from workbench.pose.angles import angle_error_deg

#: quantity -> (estimate column, truth column, error column, sigma column or None, unit)
ERROR_QUANTITIES: dict[str, tuple[str, str, str, str | None, str]] = {
    "roll": ("roll_deg", "true_roll_deg", "err_roll_deg", "sigma_roll_deg", "deg"),
    "pitch": ("pitch_deg", "true_pitch_deg", "err_pitch_deg", "sigma_pitch_deg", "deg"),
    "yaw": ("yaw_deg", "true_yaw_deg", "err_yaw_deg", "sigma_yaw_deg", "deg"),
    "x": ("x_mm", "true_x_mm", "err_x_mm", "sigma_x_mm", "mm"),
    "y": ("y_mm", "true_y_mm", "err_y_mm", "sigma_y_mm", "mm"),
    "depth": ("depth_mm", "true_depth_mm", "err_depth_mm", "sigma_depth_mm", "mm"),
}


def frame_errors(results: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``results`` with every Eq. 4/5 error filled in.

    ``err = |true - estimate|`` wherever both are known (angle differences
    wrapped to +-180 deg); an error the run already wrote is kept where the
    estimate or truth is missing. Frames without a pose (``ok == 0``) get NaN
    errors: they count against the detection rate, not the accuracy.
    """
    df = results.copy()
    ok = df["ok"].astype(int) == 1
    for est, true, err, _, unit in ERROR_QUANTITIES.values():
        if unit == "deg":
            computed = pd.Series(angle_error_deg(df[true], df[est]), index=df.index)
        else:
            computed = (df[true].astype(float) - df[est].astype(float)).abs()
        df[err] = computed.where(computed.notna(), df[err].astype(float))
        df.loc[~ok, err] = np.nan
    df.loc[~ok, "err_rot_deg"] = np.nan
    return df
