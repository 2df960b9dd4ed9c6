"""Error analysis of a session run: the paper's Eq. 4/5 errors per frame,
statistics per configuration, the maximum detectable depth per pitch group,
the site-acceptance criteria and the one verdict (PASS / FAIL / INCOMPLETE).

Everything works on the ``results.csv`` DataFrame of
:mod:`workbench.sessions.results`; angles in degrees, lengths in mm.
"""

from workbench.analysis.pose_errors import ERROR_QUANTITIES, frame_errors, truth_errors
from workbench.analysis.configs import config_table, pitch_groups
from workbench.analysis.maxdepth import MaxDepth, MaxDepthRule, max_detectable_depth
from workbench.analysis.acceptance import (FAIL, INCOMPLETE, PASS, Criterion, Thresholds, evaluate_acceptance,
                                           load_thresholds, thresholds_from_mapping, verdict)
from workbench.analysis.run_status import RunStatus, report_staleness, run_status
from workbench.analysis.session import (Analysis, analyse_frames, analyse_session, read_session_info,
                                        session_thresholds)

__all__ = [
    "ERROR_QUANTITIES", "frame_errors", "truth_errors", "config_table", "pitch_groups", "MaxDepth",
    "MaxDepthRule", "max_detectable_depth", "PASS", "FAIL", "INCOMPLETE", "Criterion", "Thresholds",
    "evaluate_acceptance", "load_thresholds", "thresholds_from_mapping", "verdict", "RunStatus",
    "report_staleness", "run_status", "Analysis", "analyse_frames", "analyse_session", "read_session_info",
    "session_thresholds",
]
