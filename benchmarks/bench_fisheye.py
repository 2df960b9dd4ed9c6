"""Fisheye truth (issue 14): a 186-degree Kannala-Brandt camera (1280 x 960), 20 rendered
views of an 8 x 6 CALTag board (60 mm squares) from `simulate calibration-set` (some cut by
the image edge), calibrated with --model fisheye; the projection difference to the true
camera after the aligning rotation over the whole image (targets RMS <= 0.15 px,
max <= 0.4 px), and the pose error on that camera against the paper's pinhole camera at the
same pixels per square (4 x 4 marker, 45.6 mm squares, 30 px per square on axis).

    nice .venv/bin/python benchmarks/bench_fisheye.py [--views 20] [--frames 12]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from workbench.calibration import CalibrationOptions, calibrate_images
from workbench.calibration import diagnostics as dg
from workbench.calibration.fit import Fit
from workbench.camera import from_values, paper_camera
from workbench.caltag.layout import create_layout, save_layout
from workbench.pose.angles import pose_looking_at_centre, rotation_angle_deg
from workbench.pose.image import pose_from_image
from workbench.simulate.calibration_set import write_calibration_set
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene
from workbench.targets import parse_target

FISHEYE = from_values(480, 481, 640.2, 478.9, 1280, 960, k1=0.02, k2=-0.005, k3=0.001, k4=-0.0002,
                      model="fisheye")


def calibration_truth(n_views: int) -> None:
    layout = create_layout(6, 8, 60.0)
    with tempfile.TemporaryDirectory() as tmp:
        write_calibration_set(FISHEYE, layout, n_views, tmp, seed=0, options=SceneOptions(supersample=4))
        spec = f"caltag:{save_layout(layout, Path(tmp) / 'board.json', force=True)}"
        paths = sorted(str(p) for p in Path(tmp).glob("view_*.png"))
        r = calibrate_images(paths, parse_target(spec), CalibrationOptions(model="fisheye"))
    truth = Fit([], 0.0, FISHEYE.K, FISHEYE.dist, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), "fisheye",
                FISHEYE.size)
    d = dg.model_difference(r.fit, truth, FISHEYE.size)
    fov = 2 * np.degrees(np.arccos(FISHEYE.rays([[0.0, 0.0]])[0, 2]))
    print(f"fisheye calibration ({fov:.0f} deg diagonal FOV), {len(r.views)} of {n_views} views used "
          f"({len(r.dropped)} dropped), RMS {r.fit.rms_px:.3f} px, verdict {r.verdict.level}")
    print(f"  vs the true camera after the aligning rotation ({d['rotation_deg']:.4f} deg), whole image "
          f"({d['valid_fraction']:.0%} of the grid): RMS {d['rms_px']:.3f} px, max {d['max_px']:.3f} px "
          "(targets 0.15 / 0.4)")
    print(f"  fx {r.camera.fx:.3f} (true {FISHEYE.fx}), k1 {r.camera.dist[0]:.5f} (true {FISHEYE.dist[0]})")


def pose_errors(camera, layout, frames: int, refine: str) -> tuple[float, float, float]:
    depth = 45.6 * camera.fx / 30.0
    rot, dep = [], []
    for s in range(frames):
        R, t = pose_looking_at_centre(layout.centre_mm(), depth, 20.0 * np.sin(s), 30.0 * np.cos(1.7 * s),
                                      25.0 * np.sin(2.3 * s))
        pose = pose_from_image(render_scene(layout, camera, R, t, SceneOptions(supersample=8), seed=s).image,
                               layout, camera, refine=refine).pose
        rot.append(rotation_angle_deg(pose.R, R))
        dep.append(abs(pose.depth_mm - depth) / depth)
    return float(np.mean(rot)), float(np.max(rot)), float(np.mean(dep))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--frames", type=int, default=12)
    args = ap.parse_args()
    calibration_truth(args.views)
    layout = create_layout(4, 4, 45.6)
    for refine in ("off", "on"):
        for name, cam in (("fisheye", FISHEYE), ("paper pinhole", paper_camera())):
            mean_r, max_r, rel_d = pose_errors(cam, layout, args.frames, refine)
            print(f"pose, refine {refine}, {name} at 30 px per square, {args.frames} frames: rotation error mean "
                  f"{mean_r:.3f} deg, max {max_r:.3f} deg; depth error mean {100 * rel_d:.3f} % of the depth")
    return 0


if __name__ == "__main__":
    sys.exit(main())
