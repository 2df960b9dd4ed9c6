"""Tracking range: how far a track started near holds the 228 mm 4 x 4 CALTag marker with the
right (row, col), against single-frame detection on the same frames, and the pose along the track.

Video: the paper's camera (1280 x 960), the board receding from 2 to 30 m along the optical axis
at ``--speed-m-s`` and swaying 150 mm sideways (period 4 s), 30 frames/s, at pitch 0 and 45 deg;
every frame rendered with the benchmark noise (blur 0.6 px, 1.2 % noise, JPEG 90, clutter,
uneven light) and the motion blur of a 10 ms exposure (workbench.simulate.video).

A frame is **held** when the tracker (caltag.track.Tracker, fed every frame) returns >= half of
the 25 saddle points and none at a wrong grid position (farther than 1/4 square from its own true
point) - the scoring of bench_detect_range. Track range: the depth of the last frame before the
first frame not held (a track that is lost beyond detection range never comes back). Single-frame
range, on every ``--detect-every``-th frame of the same video: the largest depth up to which
every 0.5 m bin has >= 2/3 of its frames detected (bench_detect_range's rule). Pose along the
track: corner pose (EPnP + LM, no whole-marker refinement, as the live view) per 1 m bin, median
absolute depth and pitch errors, the median signed depth error (a bias), the median reported
sigmas, the share of frames whose pose says ``ambiguous`` (planar ambiguity unresolved), the share
whose depth error is within 3 sigma and the median small-square allowance (relative depth sigma,
workbench.pose.small_squares) in the sigma.

    nice .venv/bin/python benchmarks/bench_track_range.py [--speed-m-s 2] [--detect-every 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from bench_detect_range import score  # (points found, points at a wrong grid position)
from workbench.camera import paper_camera
from workbench.caltag.detect import detect
from workbench.caltag.layout import create_layout
from workbench.caltag.track import Tracker
from workbench.parallel import imap_ordered
from workbench.pose.image import pose_from_image
from workbench.simulate.video import MarkerPath, frame_times, render_video

LAYOUT = create_layout(4, 4, 45.6)
PITCHES = (0.0, 45.0)
START_MM, END_MM = 2000.0, 30000.0
FPS = 30.0


def path_of(pitch_deg: float, speed_m_s: float) -> MarkerPath:
    return MarkerPath(START_MM, END_MM, 1000 * speed_m_s, pitch_deg=pitch_deg, sway_mm=150, sway_period_s=4)


def render_frame(job):
    """Frame ``k`` (time ``t``) of the video at ``pitch`` (module-level: runs in a worker)."""
    pitch, speed, k, t = job
    (_, render), = render_video(LAYOUT, path_of(pitch, speed), fps=FPS, times_s=[t], seed=int(pitch) * 100000 + k)
    return render


def single_frame_range(rows: list[tuple[float, bool]]) -> float:
    """Largest depth (m) up to which every 0.5 m bin has >= 2/3 of its frames detected."""
    bins: dict[float, list[bool]] = {}
    for depth_m, ok in rows:
        bins.setdefault(math.floor(depth_m * 2) / 2, []).append(ok)
    best = 0.0
    for b in sorted(bins):
        if np.mean(bins[b]) < 2 / 3 - 1e-9:
            break
        best = b + 0.5
    return best


def run_pitch(pitch: float, args, camera) -> None:
    half = (LAYOUT.n_points + 1) // 2
    path = path_of(pitch, args.speed_m_s)
    times = frame_times(path, FPS)
    jobs = [(pitch, args.speed_m_s, k, float(t)) for k, t in enumerate(times)]
    tracker = Tracker(LAYOUT)
    held_to, lost_at, wrong_total, events = math.nan, math.nan, 0, {"tracked": 0, "verified": 0, "detected": 0,
                                                                     "none": 0}
    single: list[tuple[float, bool]] = []
    per_m: dict[int, list[tuple[float, ...]]] = {}
    for k, render in enumerate(imap_ordered(render_frame, jobs, workers=args.workers)):
        depth_mm = path.depth_mm(jobs[k][3])
        found = tracker.update(render.image)
        events[found.event] += 1
        n, wrong = score(render, found.detection)
        wrong_total += wrong
        held = n >= half and wrong == 0
        if held and math.isnan(lost_at):
            held_to = depth_mm / 1000
        elif not held and math.isnan(lost_at):
            lost_at = depth_mm / 1000
        if k % args.detect_every == 0:
            n1, w1 = score(render, detect(render.image, LAYOUT))
            single.append((depth_mm / 1000, n1 >= half and w1 == 0))
        if held:
            res = pose_from_image(render.image, LAYOUT, camera, refine="off", detection=found.detection)
            p = res.pose
            if p.ok:
                per_m.setdefault(int(depth_mm // 1000), []).append(
                    (abs(p.depth_mm - depth_mm), abs(p.pitch_deg - pitch), p.sigma["depth_mm"], p.sigma["pitch_deg"],
                     p.depth_mm - depth_mm, float(p.ambiguous), float(abs(p.depth_mm - depth_mm) <= 3 * p.sigma["depth_mm"]),
                     res.small_square_sigma))
    print(f"pitch {pitch:4.0f} deg: {len(jobs)} frames, track held to {held_to:.2f} m "
          f"(first frame not held at {lost_at:.2f} m); single-frame detection range {single_frame_range(single):.1f} m "
          f"(every {args.detect_every}th frame); points at a wrong grid position: {wrong_total}; events {events}")
    print(f"  {'depth m':>7} {'frames':>6} {'|dz| mm':>8} {'|dz| %':>7} {'dz mm':>8} {'sigma z mm':>10} "
          f"{'|dpitch| deg':>12} {'sigma pitch':>11} {'ambiguous':>9} {'dz in 3 sigma':>13} {'small-square %':>14}")
    for m in sorted(per_m):
        a = np.array(per_m[m])
        med = np.median(a, axis=0)
        print(f"  {m:3d}-{m + 1:<3d} {len(a):6d} {med[0]:8.1f} {100 * med[0] / (1000 * m + 500):7.2f} {med[4]:8.1f} "
              f"{med[2]:10.1f} {med[1]:12.2f} {med[3]:11.2f} {np.mean(a[:, 5]):9.0%} {np.mean(a[:, 6]):13.0%} "
              f"{100 * med[7]:14.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed-m-s", type=float, default=2.0, help="recession speed, m/s (frames = 28 m / speed x 30)")
    ap.add_argument("--detect-every", type=int, default=5, help="single-frame detection on every N-th frame")
    ap.add_argument("--workers", type=int, default=2, help="processes rendering the frames")
    ap.add_argument("--pitch", type=float, action="append", help="only this pitch (deg; repeatable)")
    args = ap.parse_args()
    camera = paper_camera()
    print(f"228 mm 4x4 marker, paper camera 1280x960, 2 -> 30 m at {args.speed_m_s:g} m/s, 30 frames/s, "
          "benchmark noise + motion blur; held = >= 13/25 points, none wrong")
    for pitch in args.pitch or PITCHES:
        run_pitch(pitch, args, camera)


if __name__ == "__main__":
    main()
