"""Full pose pipeline per frame against OpenCV's CharucoDetector + solvePnP (issue 12 item 1).

Ours: :func:`workbench.pose.image.pose_from_image` with the whole-marker refinement on
(detection, EPnP/IPPE + LM, refinement, error budget) on the 228 mm 4 x 4 CALTag marker rendered
by the scene renderer (BENCHMARK_OPTIONS) at near / mid / far depth and pitch 0 / 20 / 40 deg.
Peer: ``cv2.aruco.CharucoDetector.detectBoard`` + ``cv2.solvePnP`` (iterative) on a ChArUco board
with the same 5 x 5 squares and pixel size pasted into the same background, blurred, noised and
JPEG'd alike (bench_detect_speed.charuco_frame). Both in this process, one thread each
(``cv2.setNumThreads(1)``, OPENBLAS_NUM_THREADS=1), alternating frame by frame so that both see
the same machine load; CPU time per call (``time.process_time``), medians.

    nice .venv/bin/python benchmarks/bench_pipeline.py [--frames 6] [--repeats 3] [--profile]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import datetime as dt  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect_speed import charuco_frame  # noqa: E402

from workbench.caltag.detect import detect  # noqa: E402
from workbench.caltag.layout import create_layout  # noqa: E402
from workbench.pose.image import pose_from_image  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.simulate.scene import render_at  # noqa: E402

DEPTHS_M = {"near": 2.0, "mid": 4.5, "far": 7.5}
TARGET_RATIO = 2.0


def scenes(layout, depth_m: float, frames: int):
    """``(caltag images, charuco images, camera)`` at one depth, pitch cycling 0/20/40 deg."""
    ours, theirs, camera = [], [], None
    for seed in range(frames):
        r = render_at(layout, depth_m * 1000, pitch_deg=20 * (seed % 3), options=BENCHMARK_OPTIONS, seed=seed)
        bg = render_at(layout, depth_m * 1000, offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=seed).image
        side = int(round(5 * 45.6 * r.camera.fx / (depth_m * 1000)))
        ours.append(r.image)
        theirs.append(charuco_frame(bg, side, seed))
        camera = r.camera
    return ours, theirs, camera


def charuco_pose(detector, board, camera):
    """The peer: ChArUco corners, then solvePnP on them (None when fewer than 4)."""
    def run(image):
        corners, ids, _, _ = detector.detectBoard(image)
        if ids is None or len(ids) < 4:
            return None
        obj = board.getChessboardCorners()[ids.ravel()]
        return cv2.solvePnP(obj, corners, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    return run


def interleaved_cpu_ms(ours, theirs, a, b, repeats: int) -> tuple[list[float], list[float]]:
    """CPU ms of ``ours(a[i])`` and ``theirs(b[i])``, alternating call by call."""
    t_a, t_b = [], []
    for _ in range(repeats):
        for x, y in zip(a, b):
            t0 = time.process_time()
            ours(x)
            t1 = time.process_time()
            theirs(y)
            t2 = time.process_time()
            t_a.append(1000 * (t1 - t0))
            t_b.append(1000 * (t2 - t1))
    return t_a, t_b


def stage_ms(images, layout, camera) -> dict:
    """Median CPU ms of the stages: detection, corner pose (detect + LM), full (+ refinement)."""
    out = {}
    for name, fn in (("detect", lambda im: detect(im, layout)),
                     ("corner", lambda im: pose_from_image(im, layout, camera, refine="off")),
                     ("full", lambda im: pose_from_image(im, layout, camera))):
        ts = []
        for im in images:
            t0 = time.process_time()
            fn(im)
            ts.append(1000 * (time.process_time() - t0))
        out[name] = statistics.median(ts)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6, help="frames per depth")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="print the top entries of a cProfile of ours")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    layout = create_layout(4, 4, 45.6)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    board = cv2.aruco.CharucoBoard((5, 5), 45.6, 34.2, dictionary)
    detector = cv2.aruco.CharucoDetector(board)
    print(f"# bench_pipeline {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; one thread each; CPU ms per 1280x960 frame")
    print(f"{'scene':>6} {'depth m':>7} {'ours ms':>8} {'peer ms':>8} {'ratio':>6} | {'detect':>7} {'corner':>7} "
          f"{'refine':>7} {'refined':>8}")
    all_a, all_b, all_images = [], [], []
    for name, depth in DEPTHS_M.items():
        ours_imgs, peer_imgs, camera = scenes(layout, depth, args.frames)
        all_images += ours_imgs
        ours = lambda im: pose_from_image(im, layout, camera)  # noqa: E731
        peer = charuco_pose(detector, board, camera)
        ours(ours_imgs[0]), peer(peer_imgs[0])  # warm caches (cell table, ray grids)
        n_refined = sum(pose_from_image(im, layout, camera).refined for im in ours_imgs)
        t_a, t_b = interleaved_cpu_ms(ours, peer, ours_imgs, peer_imgs, args.repeats)
        all_a += t_a
        all_b += t_b
        st = stage_ms(ours_imgs, layout, camera)
        ma, mb = statistics.median(t_a), statistics.median(t_b)
        print(f"{name:>6} {depth:7.1f} {ma:8.1f} {mb:8.1f} {ma / mb:6.2f} | {st['detect']:7.1f} {st['corner']:7.1f} "
              f"{st['full'] - st['corner']:7.1f} {n_refined:>4}/{len(ours_imgs)}")
    ma, mb = statistics.median(all_a), statistics.median(all_b)
    verdict = "PASS" if ma / mb <= TARGET_RATIO else "FAIL"
    print(f"{'all':>6} {'':7} {ma:8.1f} {mb:8.1f} {ma / mb:6.2f}   {verdict} (target ratio <= {TARGET_RATIO:g})")
    if args.profile:
        camera = scenes(layout, 2.0, 1)[2]
        prof = cProfile.Profile()
        prof.enable()
        for im in all_images:
            pose_from_image(im, layout, camera)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)
    return 0


if __name__ == "__main__":
    sys.exit(main())
