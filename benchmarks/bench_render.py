"""Scene renderer speed: a 1280 x 960 frame of the paper's camera, one core.

Prints, per depth and pitch, the median wall time of ``render_scene`` with the
detector benchmark's options (BENCHMARK_OPTIONS: 4x super-sampling, blur,
noise, JPEG, clutter), and two peers measured in the same run:

* ``full ss``: the same renderer super-sampling every pixel of the marker box
  (adaptive super-sampling off), i.e. what the adaptive scheme saves;
* ``cv2 warp``: the usual quick OpenCV renderer, ``cv2.warpPerspective`` of the
  pattern rasterised at 4x into a 4x image then ``INTER_AREA`` down-sampling
  (no lens distortion, no clutter, no noise - less work than ours).

Run: ``nice .venv/bin/python benchmarks/bench_render.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

import workbench.simulate.scene as scene
from workbench.camera import paper_camera
from workbench.caltag.layout import create_layout
from workbench.caltag.raster import rasterize
from workbench.pose.angles import pose_looking_at_centre


def _median_ms(func, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def _warp_peer(layout, camera, R, t, n=4):
    """Pattern texture -> image by one homography at n x resolution, then area down-sampling."""
    f_px = camera.fx * n
    z = float((R @ np.array([*layout.centre_mm(), 0.0]) + t)[2])
    px_per_mm = min(8.0, n * camera.fx / z * 1.5)
    tex = (rasterize(layout, px_per_mm, margin_mm=layout.square_mm / 2, levels=True) * 255).astype(np.uint8)
    x0, y0, x1, y1 = layout.extent_mm()
    x0, y1 = x0 - layout.square_mm / 2, y1 + layout.square_mm / 2
    # texture pixel (u, v) -> board (x0 + u/ppm, y1 - v/ppm) -> image at n x.
    T = np.array([[1 / px_per_mm, 0, x0], [0, -1 / px_per_mm, y1], [0, 0, 1]])
    K = camera.K.copy()
    K[:2] *= n
    K[0, 2] += (n - 1) / 2  # OpenCV pixel centres at n x
    K[1, 2] += (n - 1) / 2
    H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ T
    big = cv2.warpPerspective(tex, H, (camera.width * n, camera.height * n), flags=cv2.INTER_LINEAR,
                              borderValue=115)
    return cv2.resize(big, camera.size, interpolation=cv2.INTER_AREA), f_px


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cv2.setNumThreads(1)  # one core, as the target says
    camera = paper_camera()
    layout = create_layout(4, 4, 57.0)  # the paper's 228 mm 4 x 4 marker
    opts = scene.BENCHMARK_OPTIONS
    print(f"renderer speed, {camera.width} x {camera.height}, 228 mm 4 x 4 checker, BENCHMARK_OPTIONS, "
          f"median of {args.repeats}, cv2 threads 1")
    print(f"{'depth_m':>7} {'pitch':>5} {'ours_ms':>8} {'full_ss_ms':>10} {'cv2_warp_ms':>11} "
          f"{'ours/full':>9} {'ours/warp':>9}")
    for depth_m in (2, 5, 8, 11, 16):
        for pitch in (0, 45):
            R, t = pose_looking_at_centre(layout.centre_mm(), depth_m * 1000.0, 0.0, pitch, 0.0)
            scene.render_scene(layout, camera, R, t, opts)  # warm the ray cache
            ours = _median_ms(lambda: scene.render_scene(layout, camera, R, t, opts, seed=1), args.repeats)
            scene._ADAPTIVE = False
            full = _median_ms(lambda: scene.render_scene(layout, camera, R, t, opts, seed=1), args.repeats)
            scene._ADAPTIVE = True
            warp = _median_ms(lambda: _warp_peer(layout, camera, R, t), args.repeats)
            print(f"{depth_m:>7} {pitch:>5} {ours:>8.0f} {full:>10.0f} {warp:>11.0f} "
                  f"{ours / full:>9.2f} {ours / warp:>9.2f}")


if __name__ == "__main__":
    main()
