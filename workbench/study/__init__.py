"""Design studies by simulation: the marker-size study (CALTag sizes and
grids against a single AprilTag 36h11 and a ChArUco board of the same outer
size, same camera, noise and occlusion test)."""

from workbench.study.candidates import Candidate, candidates, parse_grids, parse_sizes
from workbench.study.marker_size import StudyOptions, StudyResult, run_marker_size_study

__all__ = ["Candidate", "candidates", "parse_grids", "parse_sizes", "StudyOptions", "StudyResult",
           "run_marker_size_study"]
