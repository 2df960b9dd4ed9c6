"""Maximum detectable depth per pitch group — the paper's range test.

The rule (documented in docs/reports.md): walk a pitch group's
configurations in order of true depth. The first configuration that fails
one of these tests ends the range, and the maximum detectable depth is the
true depth of the configuration before it:

1. ``detection-rate``: the share of frames with a pose is below
   ``min_detection_rate``;
2. ``tolerance``: the median absolute depth error exceeds ``tolerance_mm``;
3. ``jump``: the median absolute depth error, scaled by 1/depth² (pixel
   noise makes depth error grow with the square of depth, so the scaled
   error is flat while the marker is read properly), lies beyond
   ``median + k_mad * MAD`` of the same scaled error over the nearer
   configurations (MAD scaled by 1.4826 to a sigma, floored at
   ``mad_floor`` x the median so a run of near-identical errors does not
   make the test hair-trigger) and beyond ``jump_floor_mm`` (a wobble of
   sub-millimetre errors is no outlier). Needs ``min_reference`` nearer
   configurations; the paper's "outlier".

Only pitch groups with at least ``min_depths`` distinct depths are range
tests; a pitch sweep at one depth gets no maximum depth.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from workbench.analysis.configs import pitch_groups
from workbench.stats import robust_sigma


@dataclass(frozen=True)
class MaxDepthRule:
    """Parameters of the maximum-depth rule (see the module docstring)."""

    min_detection_rate: float = 0.8
    tolerance_mm: float = 100.0
    k_mad: float = 6.0
    mad_floor: float = 0.25
    min_reference: int = 3
    jump_floor_mm: float = 10.0  # errors this small are never a jump: noise on sub-mm errors is no outlier
    min_depths: int = 3  # a pitch group with fewer distinct depths is no range test (e.g. a pitch sweep)

    def describe(self) -> str:
        return (f"detection rate >= {self.min_detection_rate:.0%}, median |depth error| <= "
                f"{self.tolerance_mm:g} mm and no jump beyond median + {self.k_mad:g} MAD of the "
                f"depth-normalised error of the nearer configurations (and beyond {self.jump_floor_mm:g} mm)")


@dataclass(frozen=True)
class MaxDepth:
    """The range found for one pitch group. ``depth_mm`` is NaN when even the
    nearest configuration fails; ``beyond_tested`` when none fails (the true
    limit is farther than the deepest configuration)."""

    pitch_group_deg: float
    depth_mm: float
    last_passing_config: str
    ended_by: str  # "detection-rate" | "tolerance" | "jump" | "none"
    reason: str
    first_failing_config: str
    first_failing_depth_mm: float
    beyond_tested: bool

    def to_dict(self) -> dict:
        return asdict(self)


def _failure(row, reference: list[tuple[float, float]], rule: MaxDepthRule) -> tuple[str, str]:
    """``(ended_by, reason)`` when this configuration fails, else ``("", "")``."""
    rate = float(row["detection_rate"])
    if rate < rule.min_detection_rate:
        return "detection-rate", (f"detection rate {rate:.0%} < {rule.min_detection_rate:.0%} "
                                  f"({int(row['detected'])}/{int(row['frames'])} frames)")
    err, depth = float(row["err_depth_mm_median"]), float(row["depth_mm"])
    if not np.isfinite(err):
        return "detection-rate", "no frame with a depth error (no ground truth depth?)"
    if err > rule.tolerance_mm:
        return "tolerance", f"median |depth error| {err:.1f} mm > tolerance {rule.tolerance_mm:g} mm"
    if len(reference) >= rule.min_reference:
        scaled = np.array([e / d ** 2 for d, e in reference])
        med = float(np.median(scaled))
        mad = max(robust_sigma(scaled), rule.mad_floor * med)
        limit = (med + rule.k_mad * mad) * depth ** 2
        if err > limit and err > rule.jump_floor_mm:
            return "jump", (f"median |depth error| {err:.1f} mm jumps beyond median + {rule.k_mad:g} MAD "
                            f"of the nearer configurations ({limit:.1f} mm expected at {depth:.0f} mm)")
    return "", ""


def _group_max_depth(group: pd.DataFrame, pitch: float, rule: MaxDepthRule) -> MaxDepth:
    group = group.sort_values("depth_mm", kind="stable")
    reference: list[tuple[float, float]] = []
    last_depth, last_config = np.nan, ""
    for _, row in group.iterrows():
        ended_by, reason = _failure(row, reference, rule)
        if ended_by:
            return MaxDepth(pitch, last_depth, last_config, ended_by, reason, str(row["config"]),
                            float(row["depth_mm"]), False)
        reference.append((float(row["depth_mm"]), float(row["err_depth_mm_median"])))
        last_depth, last_config = float(row["depth_mm"]), str(row["config"])
    return MaxDepth(pitch, last_depth, last_config, "none",
                    "every configuration passed; the limit lies beyond the deepest one tested", "",
                    np.nan, True)


def max_detectable_depth(configs: pd.DataFrame, rule: MaxDepthRule = MaxDepthRule()) -> list[MaxDepth]:
    """The maximum detectable depth of each pitch group of a :func:`config_table`
    that is a range test (at least ``rule.min_depths`` distinct true depths)."""
    out = []
    for pitch in pitch_groups(configs):
        sel = configs["pitch_group_deg"].isna() if not np.isfinite(pitch) else configs["pitch_group_deg"] == pitch
        group = configs[sel & configs["depth_mm"].notna()]
        if group["depth_mm"].round().nunique() >= rule.min_depths:
            out.append(_group_max_depth(group, pitch, rule))
    return out
