"""Batch detection on image files: one picklable job per file, for worker processes.

Kept apart from :mod:`workbench.caltag.detect` (pure arrays in, detections out) so that the
detector imports neither the image reader nor the overlay writer.
"""

from __future__ import annotations

from dataclasses import dataclass

from workbench.caltag.detect import DetectOptions, detect, unmirror
from workbench.caltag.layout import Layout
from workbench.caltag.overlay import write_overlay
from workbench.errors import UserError
from workbench.imageio import read_image


@dataclass(frozen=True)
class FileJob:
    """One image file to detect in; ``draw_path`` the overlay PNG to write, or None;
    ``unmirror``: flip the image left-right before detection (a mirroring camera)."""

    path: str
    layout: Layout
    options: DetectOptions | None = None
    draw_path: str | None = None
    force: bool = False
    unmirror: bool = False


@dataclass(frozen=True)
class FileResult:
    """``json``: the image's JSON object; ``readable``: whether the image could be read;
    ``write_error``: why the overlay PNG could not be written (full disk...), or None."""

    json: dict
    readable: bool
    write_error: str | None = None


def detect_file(job: FileJob) -> FileResult:
    """Detect in one file; an unreadable image gives ``ok: false`` with its
    ``error`` instead of raising. With ``unmirror`` the points are positions in the flipped
    image (``"unmirrored": true`` in the JSON)."""
    try:
        image = read_image(job.path, "stored")
    except UserError as exc:
        return FileResult({"image": str(job.path), "ok": False, "points": [], "ids": [], "error": str(exc),
                           "mirrored": False}, False)
    if job.unmirror:
        image = unmirror(image)
    try:
        det = detect(image, job.layout, job.options)
    except UserError as exc:
        return FileResult({"image": str(job.path), "ok": False, "points": [], "ids": [],
                           "error": f"{job.path}: {exc}", "mirrored": False}, False)
    obj = det.to_json(job.path)
    if job.unmirror:
        obj["unmirrored"] = True
    if job.draw_path:
        try:
            write_overlay(job.draw_path, image, det, job.layout, force=job.force)
        except UserError as exc:
            return FileResult(obj, True, str(exc))
    return FileResult(obj, True)
