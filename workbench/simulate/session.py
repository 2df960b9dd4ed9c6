"""Synthetic sessions: render a set-up into a session folder that `workbench run` reads.

The folder gets ``session.toml``, ``camera.yaml``, ``marker.json``, ``frames/NNNNN_<label>.png``
(lossless PNG) and ``ground_truth.csv`` with one line per configuration (frame ranges).
Frame ``k`` of configuration ``j`` is rendered with seed ``seed + 1000 * j + k``, so a session is
reproducible and every frame has independent noise. Rendering runs on every core.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2

from workbench.camera import CameraModel, save_camera
from workbench.caltag.layout import Layout, save_layout
from workbench.errors import UserError
from workbench.fileio import check_overwrite, creating_folder
from workbench.imageio import write_image
from workbench.parallel import imap_ordered
from workbench.pose.angles import pose_looking_at_centre
from workbench.sessions.config import SESSION_FILE, new_session_config, save_session_config
from workbench.sessions.results import clear_run_outputs
from workbench.sessions.truth import write_ground_truth
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions
from workbench.simulate.presets import ConfigSpec, SessionSpec
from workbench.simulate.scene import render_scene


@dataclass(frozen=True)
class _FrameJob:
    path: str
    layout: Layout
    camera: CameraModel
    config: ConfigSpec
    options: SceneOptions
    seed: int


def _render_frame(job: _FrameJob) -> str:
    c = job.config
    R, t = pose_looking_at_centre(job.layout.centre_mm(), c.depth_mm, c.roll_deg, c.pitch_deg, c.yaw_deg,
                                  (c.x_mm, c.y_mm))
    if not cv2.haveImageWriter(job.path):  # imwrite raises (not returns False) on an unknown suffix
        raise UserError(f"{job.path}: OpenCV cannot write this image type; use .png")
    render = render_scene(job.layout, job.camera, R, t, job.options, job.seed)
    write_image(job.path, render.image, force=True)
    return job.path


def simulate_session(spec: SessionSpec, out: str | Path, *, frames_per_config: int | None = None,
                     seed: int = 0, force: bool = False, workers: int | None = None,
                     progress: Callable[[int, int], None] | None = None, calibrate_views: int = 0) -> Path:
    """Render ``spec`` into the session folder ``out``; returns the folder.

    With ``calibrate_views`` N > 0 the yard is simulated first: N views of the marker through the
    true camera, found by the CALTag detector and calibrated (:func:`workbench.study.yard.calibrate_yard`);
    camera.yaml is then that *estimated* camera, with its calibration covariance (the camera term
    of every sigma), and camera_true.yaml the one that rendered the frames.
    Refuses to write into an existing session unless ``force``.
    """
    out = Path(out)
    fpc = spec.frames_per_config if frames_per_config is None else int(frames_per_config)
    if fpc < 1:
        raise UserError(f"--frames-per-config must be >= 1 (got {fpc})")
    check_overwrite(out / SESSION_FILE, force)
    camera, calibration_note = spec.camera, ""
    if calibrate_views:
        from workbench.study.yard import calibrate_yard

        cal = calibrate_yard(spec.camera, spec.layout, calibrate_views, seed=seed, options=BENCHMARK_OPTIONS,
                             workers=workers)
        camera = cal.camera
        calibration_note = (f" Posed with a camera calibrated from {calibrate_views} simulated yard views of the "
                            f"marker (RMS {cal.fit.rms_px:.3f} px, {len(cal.views)} used); the true camera is "
                            f"camera_true.yaml.")
    frames_dir = out / "frames"
    if frames_dir.is_dir() and force:
        for old in frames_dir.glob("*.png"):
            old.unlink()
        clear_run_outputs(out)  # no result of the old frames may survive them
    with creating_folder(frames_dir):  # a failed render leaves no half session
        jobs: list = []
        truth: list = []
        for j, c in enumerate(spec.configs):
            first = len(jobs)
            for k in range(fpc):
                name = frames_dir / f"{len(jobs):05d}_{c.label}.png"
                jobs.append(_FrameJob(str(name), spec.layout, spec.camera, c, spec.options, seed + 1000 * j + k))
            truth.append({"config": c.label, "frames": f"{first}-{len(jobs) - 1}", "true_depth_mm": c.depth_mm,
                          "true_pitch_deg": c.pitch_deg, "true_roll_deg": c.roll_deg, "true_yaw_deg": c.yaw_deg,
                          "true_x_mm": c.x_mm, "true_y_mm": c.y_mm})
        for _ in imap_ordered(_render_frame, jobs, workers=workers, progress=progress):
            pass
        save_camera(camera, out / "camera.yaml", force=True)
        if calibrate_views:
            save_camera(spec.camera, out / "camera_true.yaml", force=True)
        elif (out / "camera_true.yaml").is_file() and force:
            (out / "camera_true.yaml").unlink()
        save_layout(spec.layout, out / "marker.json", force=True)
        write_ground_truth(out / "ground_truth.csv", truth, force=True)
        opts = spec.options
        notes = (f"synthetic: {spec.name}; {fpc} frames per configuration; seed {seed}; noise blur_px "
                 f"{opts.blur_px}, noise {opts.noise}, jpeg {opts.jpeg_quality}, lighting {opts.lighting}, supersample {opts.supersample}, "
                 f"clutter {opts.clutter}. {spec.notes}{calibration_note}").strip()
        cfg = new_session_config(out, name=out.name, images="frames/*.png", site="simulated",
                                 machine="digital twin", operator="workbench simulate", notes=notes)
        save_session_config(cfg, force=True)  # last: a session exists only once complete
    return out
