"""Error analysis of a session run: the paper's Eq. 4/5 errors per frame,
statistics per configuration, the maximum detectable depth per pitch group
and the site-acceptance criteria (PASS/FAIL with margins).

Everything works on the ``results.csv`` DataFrame of
:mod:`workbench.sessions.results`; angles in degrees, lengths in mm.
"""

from workbench.analysis.errors import ERROR_QUANTITIES, frame_errors
from workbench.analysis.configs import config_table, pitch_groups
from workbench.analysis.maxdepth import MaxDepth, MaxDepthRule, max_detectable_depth
from workbench.analysis.acceptance import (Criterion, Thresholds, evaluate_acceptance, load_thresholds,
                                           thresholds_from_mapping)
from workbench.analysis.session import Analysis, analyse_frames, analyse_session, read_session_info

__all__ = [
    "ERROR_QUANTITIES", "frame_errors", "config_table", "pitch_groups", "MaxDepth", "MaxDepthRule",
    "max_detectable_depth", "Criterion", "Thresholds", "evaluate_acceptance", "load_thresholds",
    "thresholds_from_mapping", "Analysis", "analyse_frames", "analyse_session", "read_session_info",
]
