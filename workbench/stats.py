"""Small robust statistics shared by the analysis, calibration and detection code."""

from __future__ import annotations

import numpy as np

#: MAD -> standard deviation of a normal distribution (1 / Phi^-1(3/4))
MAD_TO_SIGMA = 1.4826


def robust_sigma(values) -> float:
    """``1.4826 x median(|x - median(x)|)``: the sigma of normal data, robust to outliers.

    NaNs are ignored; NaN when nothing is left.
    """
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if not v.size:
        return float("nan")
    return MAD_TO_SIGMA * float(np.median(np.abs(v - np.median(v))))
