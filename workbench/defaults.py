"""The paper's figures used as defaults everywhere (Zhao, Hu & Tian 2021; docs/reports.md).

One place for the numbers: the acceptance thresholds (:class:`workbench.analysis.acceptance.Thresholds`),
the thresholds a new ``session.toml`` gets, the marker-size study's required depth and the
placeholders of the TUI's report form all read them from here.
"""

#: maximum |pitch error| over the working range, deg (the paper's worst pitch error)
MAX_PITCH_ERROR_DEG = 8.5
#: maximum |depth error| over the working range, mm (the paper's worst depth error)
MAX_DEPTH_ERROR_MM = 22.0
#: the working depth the marker must be read at, mm (7 m: the excavator's reach)
REQUIRED_DEPTH_MM = 7000.0
#: share of frames with a pose below which a configuration ends the working range
MIN_DETECTION_RATE = 0.8
