"""Plain-words notes on the terms of the error budget that cannot be computed (one wording for
the CLI, the TUI and the reports)."""

from __future__ import annotations

from workbench.camera import CameraModel
from workbench.caltag.layout import Layout


def camera_term_note(camera: CameraModel, camera_file: str = "the camera file") -> str | None:
    """Why the camera term is unknown, or None when the camera carries its calibration covariance."""
    if camera.intrinsics_covariance() is not None:
        return None
    return (f"{camera_file} has no calibration covariance (e.g. from `camera from-values`): the camera term "
            "of every sigma is unknown; calibrate with `workbench calibrate` to include it")


def print_term_note(layout: Layout, layout_file: str = "the layout") -> str | None:
    """Why the print term is unknown, or None when the print was measured."""
    if layout.measured is not None:
        return None
    return (f"{layout_file} records no print measurement: the print term (scale of the printed marker) "
            "is unknown; measure the scale bar and run `workbench marker measured`")


def unknown_term_notes(camera: CameraModel, layout: Layout, *, camera_file: str = "the camera file",
                       layout_file: str = "the layout") -> list[str]:
    """The notes of :func:`camera_term_note` and :func:`print_term_note` that apply."""
    return [n for n in (camera_term_note(camera, camera_file), print_term_note(layout, layout_file)) if n]
