"""Tracking speed: CPU of a tracked frame against OpenCV's ChArUco detector, and the latency
grab -> pose of a 1280 x 960 stream on one core.

Frames: clips of the 228 mm 4 x 4 CALTag marker seen by the paper's camera (1280 x 960), swaying
300 mm sideways (period 4 s) while receding at 1 m/s from 3, 6, 10 and 15 m, 30 frames/s, with the
benchmark noise (blur 0.6 px, noise 1.2 %, JPEG 90, clutter, uneven light) and the motion blur of
a 10 ms exposure. The peer's frames: a ChArUco 5 x 5 board with the same squares and the same
pixel size pasted into the same backgrounds, blurred, noised and JPEG'd alike
(bench_detect_speed.charuco_frame).

1. Per frame, alternating (both see the same machine load): ``Tracker.update`` on our clip and
   ``cv2.aruco.CharucoDetector.detectBoard`` on the peer's frame, CPU time of this process
   (time.process_time, one OpenCV thread). Medians over the frames the tracker *tracked* (the
   first frames of a clip are detections from scratch, reported apart). Target: tracked <= 0.25 x
   ChArUco.
2. The clips written as MJPG AVI and read through the live path (``workbench.live``: decode, grey,
   track, corner pose with sigmas; no whole-marker refinement): CPU per frame and latency grab ->
   pose (wall clock, median and 95th percentile); frames/s on one core = 1 / CPU per frame.
   Target: >= 30 frames/s.

    nice .venv/bin/python benchmarks/bench_track.py [--frames 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench_detect_speed import charuco_frame
from workbench.camera import paper_camera
from workbench.caltag.layout import create_layout
from workbench.caltag.track import Tracker
from workbench.live.process import LiveProcessor
from workbench.live.source import LiveSource
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_at
from workbench.simulate.video import MarkerPath, render_video, write_video

LAYOUT = create_layout(4, 4, 45.6)
START_DEPTHS_M = (3.0, 6.0, 10.0, 15.0)


def clip(depth_m: float, frames: int):
    """(our frames, the peer's frames) of one clip."""
    path = MarkerPath(depth_m * 1000, depth_m * 1000 + 5000, 1000.0, sway_mm=300, sway_period_s=4)
    ours, theirs = [], []
    for k, (t, r) in enumerate(render_video(LAYOUT, path, fps=30, times_s=np.arange(frames) / 30,
                                            seed=int(depth_m * 100))):
        bg = render_at(LAYOUT, path.depth_mm(t), offset_mm=(1e5, 0), options=BENCHMARK_OPTIONS, seed=k).image
        side = int(round(5 * 45.6 * r.camera.fx / path.depth_mm(t)))
        ours.append(r.image)
        theirs.append(charuco_frame(bg, side, k))
    return ours, theirs


def cpu_ms(fn, arg) -> tuple[float, object]:
    t0 = time.process_time()
    out = fn(arg)
    return 1000 * (time.process_time() - t0), out


def compare(ours, theirs, repeats: int):
    """Per-frame CPU ms of the tracker (tracked frames, detected frames) and of ChArUco."""
    board = cv2.aruco.CharucoBoard((5, 5), 45.6, 34.2, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    charuco = cv2.aruco.CharucoDetector(board)
    tracked, detected, peer, n_peer_points = [], [], [], []
    for _ in range(repeats):
        tracker = Tracker(LAYOUT)
        for a, b in zip(ours, theirs):
            ms, res = cpu_ms(tracker.update, a)
            (tracked if res.tracked else detected).append(ms)
            ms, corners = cpu_ms(charuco.detectBoard, b)
            peer.append(ms)
            n_peer_points.append(0 if corners[0] is None else len(corners[0]))
    return tracked, detected, peer, float(np.mean(n_peer_points))


def live_path(frames, folder: Path, camera):
    """CPU ms per frame and latency (ms) grab -> pose through workbench.live on an AVI of ``frames``."""
    video = write_video(frames, folder / "clip.avi", fps=30, force=True)
    processor = LiveProcessor(LAYOUT, camera)
    cpu, latency, ok = [], [], 0
    source = LiveSource(str(video))
    it = iter(source)
    while True:
        t0 = time.process_time()
        try:
            grab = next(it)
        except StopIteration:
            break
        frame = processor.process(grab)
        cpu.append(1000 * (time.process_time() - t0))
        latency.append(1000 * frame.latency_s)
        ok += frame.pose.ok
    source.close()
    return cpu, latency, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames per clip")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    camera = paper_camera()
    print("one OpenCV thread; CPU ms per 1280x960 frame (medians); tracked = frames the tracker followed")
    print(f"{'from m':>6} {'tracked ms':>10} {'detect ms':>9} {'charuco ms':>10} {'ratio':>6} {'tracked':>8} "
          f"{'charuco pts':>11} | {'live cpu ms':>11} {'frames/s':>8} {'lat med ms':>10} {'lat p95 ms':>10}")
    all_tr, all_peer, all_cpu, all_lat = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for depth in START_DEPTHS_M:
            ours, theirs = clip(depth, args.frames)
            tracked, detected, peer, n_peer = compare(ours, theirs, args.repeats)
            cpu, latency, ok = [], [], 0
            for _ in range(args.repeats):
                c, lat, ok = live_path(ours, Path(tmp), camera)
                cpu += c[3:]  # past the first detections
                latency += lat[3:]
            mt, mp = statistics.median(tracked), statistics.median(peer)
            md = statistics.median(detected) if detected else float("nan")
            mc = statistics.median(cpu)
            share = len(tracked) / (len(tracked) + len(detected))
            print(f"{depth:6.1f} {mt:10.2f} {md:9.2f} {mp:10.2f} {mt / mp:6.2f} {share:8.0%} {n_peer:11.1f} | "
                  f"{mc:11.2f} {1000 / mc:8.1f} {statistics.median(latency):10.2f} {np.percentile(latency, 95):10.2f}")
            all_tr += tracked
            all_peer += peer
            all_cpu += cpu
            all_lat += latency
    mt, mp, mc = statistics.median(all_tr), statistics.median(all_peer), statistics.median(all_cpu)
    print(f"{'all':>6} {mt:10.2f} {'':>9} {mp:10.2f} {mt / mp:6.2f}   (ratio target <= 0.25)")
    print(f"live path: {mc:.2f} ms CPU per frame = {1000 / mc:.1f} frames/s on one core (target >= 30); "
          f"latency grab -> pose median {statistics.median(all_lat):.2f} ms, 95 % {np.percentile(all_lat, 95):.2f} ms")


if __name__ == "__main__":
    main()
