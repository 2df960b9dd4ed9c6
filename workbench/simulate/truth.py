"""Truth files of renders: ``<image>.json`` beside each image (pose, camera, options,
every saddle point's true pixel position); see docs/formats.md.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench import jsonio
from workbench.fileio import check_overwrite, write_text_atomic
from workbench.imageio import write_image
from workbench.pose.angles import CONVENTION, euler_from_rotation
from workbench.simulate.scene import Render


def camera_summary(camera: CameraModel) -> dict:
    """The camera's size, intrinsics (px) and distortion, for truth files."""
    return {"width": int(camera.width), "height": int(camera.height), **camera.params(),
            "distortion_coefficients": camera.dist.tolist(), "distortion_model": camera.file_model_name(),
            "target": camera.target}


def truth_dict(render: Render, layout: Layout) -> dict:
    """JSON-ready truth of a render: pose (R, t_mm, Euler angles, depth of the
    grid centre), camera summary, options and every saddle point (row, col, x, y px,
    visible). Pixel positions are OpenCV's; angles follow workbench.pose.angles."""
    roll, pitch, yaw = (a + 0.0 for a in euler_from_rotation(render.R))  # no "-0.0"
    centre = np.array([*layout.centre_mm(), 0.0])
    opts = render.options
    coord = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (null behind the camera)
    points = [{"row": int(r), "col": int(c), "x": coord(p[0]), "y": coord(p[1]), "visible": bool(v)}
              for r, c, p, v in zip(render.rows, render.cols, render.points_px, render.visible)]
    return {
        "type": "workbench-render-truth",
        "format": 1,
        "pose": {"R": render.R.tolist(), "t_mm": render.t.tolist(), "roll_deg": roll, "pitch_deg": pitch,
                 "yaw_deg": yaw, "depth_mm": float((render.R @ centre + render.t)[2]),
                 "convention": "X_cam = R X_board + t (mm); " + CONVENTION},
        "camera": camera_summary(render.camera),
        "marker": {"kind": layout.kind, "rows": layout.rows, "cols": layout.cols,
                   "square_mm": layout.square_mm},
        "options": {"supersample": opts.supersample, "blur_px": opts.blur_px, "noise": opts.noise,
                    "paper_black": opts.paper_black, "paper_white": opts.paper_white,
                    "lighting": opts.lighting, "clutter": opts.clutter, "jpeg_quality": opts.jpeg_quality,
                    "bit_depth": opts.bit_depth, "occluders": len(opts.occluders),
                    "motion_px": list(opts.motion_px)},
        "pixel_convention": "OpenCV: (0, 0) is the centre of the top-left pixel",
        "points": points,
        "n_visible": int(np.count_nonzero(render.visible)),
    }


def _truth_json(truth: dict) -> str:
    """JSON with one line per top-level key and per point (readable, diff-friendly)."""
    dump = jsonio.dumps
    lines = []
    for key, value in truth.items():
        if key == "points":
            body = ",\n".join("  " + dump(p) for p in value)
            lines.append(f' {dump(key)}: [\n{body}\n ]')
        else:
            lines.append(f" {dump(key)}: {dump(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def write_render(render: Render, layout: Layout, image_path, force: bool = False, extra: dict | None = None):
    """Write the image (format from the suffix; PNG keeps it lossless) and its
    truth as ``<image>.json`` beside it, both atomically; returns both paths."""
    image_path = Path(image_path)
    json_path = image_path.with_suffix(".json")
    if image_path.suffix.lower() == ".json":
        raise UserError(f"{image_path}: the image needs an image suffix such as .png")
    if not cv2.haveImageWriter(str(image_path)):  # imwrite raises (not returns False) on an unknown suffix
        raise UserError(f"{image_path}: OpenCV cannot write '{image_path.suffix}' images; use .png or .tif")
    check_overwrite(image_path, force)
    check_overwrite(json_path, force)
    truth = {"image": image_path.name, **truth_dict(render, layout), **(extra or {})}
    text = _truth_json(truth)  # before the image: a truth that cannot be written leaves neither
    write_image(image_path, render.image, force)
    write_text_atomic(json_path, text, force)
    return image_path, json_path
