"""The session error-budget table (workbench.analysis.budget)."""

import math

import numpy as np
import pandas as pd
import pytest

from workbench.analysis.budget import (PAPER_INSTRUMENTS, POSE_TERMS, Instruments, error_budget,
                                       instrument_allowance_k2, sigma_column)
from workbench.pose.estimate import TERMS


def _frames(camera=True):
    depth = np.repeat([2000.0, 4500.0, 7500.0], 4)
    df = pd.DataFrame({"ok": 1, "true_depth_mm": depth, "depth_mm": depth + 1.0})
    z = depth / 1000
    for q, scale in (("depth", 1.0), ("pitch", 0.01), ("rotation", 0.015)):
        df[sigma_column("corners", q)] = scale * 0.05 * z ** 2
        df[sigma_column("camera", q)] = scale * 0.4 * z if camera else np.nan
        df[sigma_column("print", q)] = (0.002 * depth) if q == "depth" else 1e-12
    return df


def test_budget_names_the_dominant_term_per_band():
    budget = error_budget(_frames(), PAPER_INSTRUMENTS)
    assert budget.unknown_terms == ()
    near, far = budget.row("near", "depth"), budget.row("far", "depth")
    assert near.depth_mm == 2000 and far.depth_mm == 7500
    assert near.dominant == far.dominant == "print" and "caliper" in far.remedy
    assert far.sigma["print"] == pytest.approx(15.0) and far.sigma["truth"] == 1.0
    total = math.sqrt(sum(s * s for s in far.sigma.values()))
    assert far.total == pytest.approx(total) and 0 < far.share("truth") < 0.01
    pitch_far = budget.row("far", "pitch")
    assert pitch_far.sigma["truth"] == pytest.approx(1 / 30)
    assert pitch_far.dominant == "truth" and "instrument" in pitch_far.remedy   # 1/30 deg > 0.03 deg of the pose
    assert budget.row("far", "rotation").sigma["truth"] == pytest.approx(math.sqrt(3) / 30)


def test_unknown_terms_are_named_not_counted():
    budget = error_budget(_frames(camera=False))
    assert budget.unknown_terms == ("camera", "truth")
    row = budget.row("mid", "pitch")
    assert math.isnan(row.sigma["camera"]) and math.isnan(row.sigma["truth"]) and math.isfinite(row.total)
    assert instrument_allowance_k2(Instruments(), "depth") == 0.0
    assert instrument_allowance_k2(PAPER_INSTRUMENTS, "depth") == 2.0
    assert POSE_TERMS == TERMS
