"""Design studies by simulation and prediction: the marker-size study (CALTag sizes and grids
against a single AprilTag 36h11 and a ChArUco board of the same outer size, same camera, noise
and occlusion test), the predicted range and error budget of a design (:mod:`.predict`, shared
with ``marker fit``) and the simulated yard calibration (:mod:`.yard`).

The names below are imported on first use, so that ``workbench.study.predict`` (needed by the
marker commands) does not load the study's simulation stack.
"""

from importlib import import_module

_EXPORTS = {"StudyCandidate": "candidates", "candidates": "candidates", "parse_grids": "candidates",
            "parse_sizes": "candidates", "StudyOptions": "marker_size", "StudyResult": "marker_size",
            "run_marker_size_study": "marker_size"}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f"workbench.study.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'workbench.study' has no attribute {name!r}")
