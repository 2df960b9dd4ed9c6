"""Rig benchmark on the excavator twin: joint angles, tip, sigma honesty, link assignment, and the
cost of detecting every marker of the rig in one search.

Two sessions of the twin (docs/rig.md) at a tripod station (default 8 m to the boom's side
face): a calibration session (trajectory seed 1) and a test session (seed 2), 60 frames each.
The as-measured rig (mounts ~1° and 5 mm off, hinges 3 mm and 0.3° off) is calibrated on the
first with its true joint angles (the machine's inclinometers), then every test frame goes
through the run's own path (one search for all markers, each marker's pose, the chain fit).

Prints, per joint: frames with an angle, gaps, mean / max error, share within 3 sigma; the tip
error; frames in which a marker is hidden by another link and what was reported for them;
markers assigned to the wrong link (a detected point more than 1/4 square from its own truth);
and detection CPU time per frame: ``detect_markers`` of 3 (and 4) layouts against ``detect``
of one layout on the same frames (the target: <= 1.3x), and against 3 separate searches.

With ``--video N``, a rig *video* too: N consecutive frames (30 frames/s) of a working cycle of
``--cycle-frames`` (default 600: 20 s) of the test trajectory, every frame run two ways in this
process, alternating: tracked (``MarkerTracker.update``, each marker followed from the frame before,
the others searched) and detected from scratch (``detect_markers``, one search); prints the CPU per
frame of each (medians; all frames, frames where every marker found was tracked, frames with a
search), the share of markers tracked, and the accuracy of both with the calibrated rig (the same
tables), plus markers whose points are not their own (wrong link, or tracked onto something else).

With ``--camera cab`` the camera is fixed on the cab (``twin("cab")``: it slews with the cab,
markers on brackets turned toward it, no cab marker; the camera's mount defines the cab frame)
and detection is not timed.

    nice .venv/bin/python benchmarks/bench_rig.py [--frames 60] [--station d08] [--workers 2]
    nice .venv/bin/python benchmarks/bench_rig.py --camera cab [--frames 60] [--workers 2]
    nice .venv/bin/python benchmarks/bench_rig.py --frames 60 --video 150 --workers 1
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import dataclass

import cv2
import numpy as np

from workbench.caltag.detect import detect
from workbench.caltag.multi import detect_markers
from workbench.parallel import imap_ordered
from workbench.rig.calibrate import calibrate_rig
from workbench.rig.frame import (frame_from_markers, marker_results, observations, rig_detect_options, rig_markers,
                                 rig_tracker)
from workbench.rig.transforms import rotation_vector
from workbench.simulate.excavator import (JOINTS, LINKS, cab_camera_view, joint_trajectory, marker_depth_mm,
                                          render_twin, site_camera, tripod_view, twin)
from workbench.simulate.presets import SESSION_OPTIONS
from workbench.simulate.rig_session import STATIONS_MM

#: The tip is "within 3 sigma" when its error lies inside the ellipsoid holding 99.73 % of a 3-D normal
#: (chi-square, 3 degrees of freedom), as |error| <= 3 sigma holds 99.73 % of a 1-D one.
TIP_3SIGMA_CHI2 = 14.16
HIDDEN_BELOW = 6  # a marker with fewer visible saddle points (of 25) is hidden: its joints must be gaps


@dataclass
class FrameOut:
    angles_deg: dict
    tip_mm: np.ndarray
    markers: list           # MarkerResult per rig marker (the measured rig's order)
    n_visible: dict         # true visible points per marker
    wrong: int              # markers whose points are not their own
    t_multi3: float
    t_multi4: float
    t_single: float
    t_three: float
    t_costliest: float      # the costliest of the three one-marker searches
    all_found: bool         # boom, stick and bucket markers all found (the timed three)


def _frame(args) -> FrameOut:
    cv2.setNumThreads(1)
    k, angles, slew, seed, distance, time_it, camera_mount = args
    true, measured = twin(camera_mount)
    camera = site_camera()
    view = cab_camera_view(slew) if camera_mount == "cab" else tripod_view(distance)
    f = render_twin(true, camera, view, dict(zip(JOINTS, angles)), slew, SESSION_OPTIONS, seed)
    image = f.render.image
    results = rig_markers(image, measured, camera)
    wrong = _wrong(results, f, true, measured, camera, distance, camera_mount)
    times = [math.nan] * 5
    if time_it:
        lays = [m.layout for m in measured.markers]
        opts = rig_detect_options(image.shape)  # the rig's settings for every detector timed
        fns = [lambda: detect_markers(image, lays[1:], opts), lambda: detect_markers(image, lays, opts)] + \
            [lambda la=la: detect(image, la, opts) for la in lays[1:]]
        best = [math.inf] * len(fns)
        for rep in range(2):  # each twice, in an order turned by the frame: the lower CPU time counts
            for i in np.roll(np.arange(len(fns)), k + rep):
                t0 = time.process_time()
                fns[i]()
                best[i] = min(best[i], 1000 * (time.process_time() - t0))
        times = [best[0], best[1], best[2], sum(best[2:]), max(best[2:])]
    all_found = all(len(r.rows) >= 6 for r in results if r.link in JOINTS)
    return FrameOut(dict(f.angles_deg), f.tip_mm, results, f.n_visible, wrong, *times, all_found)


def _wrong(results, f, true, measured, camera, distance: float, camera_mount: str) -> int:
    """Markers whose points are not their own: a point more than 1/4 square from its own truth."""
    wrong = 0
    for i, res in enumerate(results):
        if len(res.rows):
            truth = f.render.points_px[len(LINKS) + i][res.rows * (measured.markers[i].layout.cols + 1) + res.cols]
            depth = marker_depth_mm(f, true, res.name) if camera_mount == "cab" else distance + 1000.0
            sq = measured.markers[i].layout.square_mm * camera.fx / depth  # a square, px (at most on a tripod)
            wrong += int(np.nanmax(np.hypot(*(res.image_px - truth).T)) > 0.25 * sq)
    return wrong


def _render_video_frame(args):
    """One frame of the video: the twin's render (in a worker)."""
    k, angles, slew, seed, distance = args
    true, _ = twin("tripod")
    return render_twin(true, site_camera(), tripod_view(distance), dict(zip(JOINTS, angles)), slew, SESSION_OPTIONS,
                       seed)


def video_session(n: int, cycle: int, seed: int, distance: float, workers: int):
    """The first ``n`` frames of a working cycle of ``cycle`` frames, each tracked and detected
    (alternating which runs first, this process, one OpenCV thread): ``(tracked, detected, cpu)``
    FrameOut lists and per frame ``(tracked ms, detected ms, markers tracked)``."""
    cv2.setNumThreads(1)
    true, measured = twin("tripod")
    camera = site_camera()
    angles, slew = joint_trajectory(cycle, seed)
    jobs = [(k, tuple(angles[k]), float(slew[k]), 1000 * seed + k, distance) for k in range(n)]
    tracker, opts = None, None
    outs: tuple[list, list] = ([], [])
    cpu = []
    for k, f in enumerate(imap_ordered(_render_video_frame, jobs, workers=workers)):
        image = f.render.image
        tracker = tracker or rig_tracker(measured, image.shape)
        opts = opts or rig_detect_options(image.shape)
        ms = [0.0, 0.0]
        found = None
        for which in ((0, 1) if k % 2 else (1, 0)):
            t0 = time.process_time()
            if which == 0:
                found = tracker.update(image)
            else:
                dets = detect_markers(image, measured.layouts, opts)
            ms[which] = 1000 * (time.process_time() - t0)
        assert found is not None
        both = [marker_results(image, measured, camera, [t.detection for t in found], [t.tracked for t in found]),
                marker_results(image, measured, camera, dets, [False] * len(dets))]
        for out, results in zip(outs, both):
            out.append(FrameOut(dict(f.angles_deg), f.tip_mm, results, f.n_visible,
                                _wrong(results, f, true, measured, camera, distance, "tripod"), *[math.nan] * 5,
                                all(len(r.rows) >= 6 for r in results if r.link in JOINTS)))
        cpu.append((ms[0], ms[1], sum(t.tracked for t in found), sum(t.detection.ok for t in found)))
    return outs[0], outs[1], cpu


def _print_video(rig, n: int, cycle: int, distance: float, workers: int, camera) -> None:
    t0 = time.time()
    tracked, detected, cpu = video_session(n, cycle, 2, distance, workers)
    med = statistics.median
    print(f"\nrig video: {n} consecutive frames (30 frames/s) of a {cycle}-frame working cycle, test trajectory "
          f"(seed 2), at {distance / 1000:g} m; {time.time() - t0:.0f} s wall")
    all_tracked = [c for c in cpu if c[2] == c[3] and c[3]]
    searched = [c for c in cpu if c[2] < c[3] or not c[3]]
    print("CPU per frame, one OpenCV thread, medians (tracked = MarkerTracker.update, detected = detect_markers "
          "of all 4 layouts; ratio frame by frame):")
    print("| frames | n | tracked ms | detected ms | tracked / detected |")
    print("| --- | --- | --- | --- | --- |")
    for label, group in (("every marker found was tracked", all_tracked), ("some marker searched (lost, hidden, "
                                                                           "first frames)", searched),
                         ("all frames", cpu)):
        if group:
            print(f"| {label} | {len(group)} | {med([c[0] for c in group]):.1f} | {med([c[1] for c in group]):.1f} | "
                  f"{med([c[0] / c[1] for c in group]):.2f} |")
    total_t, total_d = sum(c[0] for c in cpu), sum(c[1] for c in cpu)
    print(f"total CPU: tracked {total_t / 1000:.2f} s, detected {total_d / 1000:.2f} s "
          f"({total_t / total_d:.2f}); markers tracked {sum(c[2] for c in cpu)} of {sum(c[3] for c in cpu)} found")
    names = [m.name for m in rig.markers]
    for label, frames in (("tracked", tracked), ("detected", detected)):
        found = {m: sum(len(r.rows) > 0 for fr in frames for r in fr.markers if r.name == m) for m in names}
        visible = {m: sum(fr.n_visible[m] >= HIDDEN_BELOW for fr in frames) for m in names}
        print(f"{label}: markers found / in view " + ", ".join(f"{m} {found[m]}/{visible[m]}" for m in names) +
              f"; markers whose points are not their own: {sum(fr.wrong for fr in frames)}")
    evaluate(rig, tracked, camera, "rig video, calibrated rig, TRACKED")
    evaluate(rig, detected, camera, "rig video, calibrated rig, DETECTED in every frame")
    _print_common(rig, tracked, detected, camera)


def _print_common(rig, tracked: list[FrameOut], detected: list[FrameOut], camera) -> None:
    """Tracked against detected on the frames where both give the joint's angle (the same frames)."""
    print("\nsame frames (both give the angle): tracked vs detected")
    print("| joint | frames | mean error deg tracked / detected | max error deg tracked / detected | "
          "max abs(tracked - detected) deg | frames only tracked / only detected give |")
    print("| --- | --- | --- | --- | --- | --- |")
    fits = [(frame_from_markers(rig, a.markers, camera), frame_from_markers(rig, b.markers, camera), a.angles_deg)
            for a, b in zip(tracked, detected)]
    for j in JOINTS:
        e_t, e_d, diff, only_t, only_d = [], [], [], 0, 0
        for ft, fd, true in fits:
            at, ad = ft.angles_deg[j], fd.angles_deg[j]
            only_t += math.isfinite(at) and not math.isfinite(ad)
            only_d += math.isfinite(ad) and not math.isfinite(at)
            if math.isfinite(at) and math.isfinite(ad):
                e_t.append(abs((at - true[j] + 180) % 360 - 180))
                e_d.append(abs((ad - true[j] + 180) % 360 - 180))
                diff.append(abs(at - ad))
        if diff:
            print(f"| {j} | {len(diff)} | {np.mean(e_t):.4f} / {np.mean(e_d):.4f} | {max(e_t):.4f} / {max(e_d):.4f} | "
                  f"{max(diff):.5f} | {only_t} / {only_d} |")
    tips = [(np.linalg.norm(ft.tip_mm - fr.tip_mm), np.linalg.norm(fd.tip_mm - fr.tip_mm))
            for (ft, fd, _), fr in zip(fits, tracked)
            if np.all(np.isfinite(ft.tip_mm)) and np.all(np.isfinite(fd.tip_mm))]
    if tips:
        t, d = np.array(tips).T
        print(f"tip, {len(tips)} frames: mean error tracked {t.mean():.2f} mm / detected {d.mean():.2f} mm, max "
              f"{t.max():.2f} / {d.max():.2f} mm")


def render_session(n: int, seed: int, distance: float, workers: int, time_every: int,
                   camera_mount: str = "tripod") -> list[FrameOut]:
    angles, slew = joint_trajectory(n, seed)
    jobs = [(k, tuple(angles[k]), float(slew[k]), 1000 * seed + k, distance, time_every and k % time_every == 0,
             camera_mount) for k in range(n)]
    return list(imap_ordered(_frame, jobs, workers=workers))


def _stats(errors, sigmas):
    e, s = np.abs(np.array(errors)), np.array(sigmas)
    return (len(e), float(e.mean()) if len(e) else math.nan, float(e.max()) if len(e) else math.nan,
            float(np.mean(e <= 3 * s)) if len(e) else math.nan)


def evaluate(rig, frames: list[FrameOut], camera, label: str) -> dict:
    """Joint, tip and hidden-marker figures of ``rig`` on ``frames``; prints a table."""
    err = {j: [] for j in JOINTS}
    sig = {j: [] for j in JOINTS}
    gaps = {j: 0 for j in JOINTS}
    tip, hidden_frames, hidden_reported, hidden_max = [], 0, 0, 0.0
    tip_within: list[bool] = []
    for fr in frames:
        rf = frame_from_markers(rig, fr.markers, camera)
        hidden = [rig.marker(m).link for m, n in fr.n_visible.items() if n < HIDDEN_BELOW]
        hidden_frames += bool(hidden)
        for j in JOINTS:
            a = rf.angles_deg[j]
            if not math.isfinite(a):
                gaps[j] += 1
                continue
            e = (a - fr.angles_deg[j] + 180) % 360 - 180
            err[j].append(e)
            sig[j].append(rf.sigma_deg[j])
            joint = rig.joint(j)
            if joint.parent in hidden or joint.child in hidden:
                hidden_reported += 1
                hidden_max = max(hidden_max, abs(e))
        if np.all(np.isfinite(rf.tip_mm)):
            e = rf.tip_mm - fr.tip_mm
            tip.append(float(np.linalg.norm(e)))
            tip_within.append(float(e @ np.linalg.solve(rf.fit.cov_tip, e)) <= TIP_3SIGMA_CHI2)
    print(f"\n{label}")
    print("| joint | frames | gaps | mean error deg | max error deg | within 3 sigma | mean sigma deg |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    out = {}
    for j in JOINTS:
        n, mean, mx, within = _stats(err[j], sig[j])
        out[j] = (n, mean, mx, within)
        print(f"| {j} | {n} | {gaps[j]} | {mean:.4f} | {mx:.4f} | {100 * within:.0f} % | "
              f"{np.mean(sig[j]) if sig[j] else math.nan:.4f} |")
    tip_mean = float(np.mean(tip)) if tip else math.nan
    print(f"tip error: {len(tip)} frames, mean {tip_mean:.2f} mm, max {max(tip) if tip else math.nan:.2f} mm; "
          f"within its 3-sigma ellipsoid: {100 * np.mean(tip_within) if tip_within else math.nan:.0f} %")
    print(f"frames with a marker hidden (by another link, out of view or turned away): {hidden_frames}; joint angles "
          f"reported there with a hidden marker on one of their links: {hidden_reported} (max error "
          f"{hidden_max:.3f} deg)")
    out["tip"] = (len(tip), tip_mean)
    return out


#: A cab camera's mount measured off by this much (rotation vector deg, mm): what a tape and a
#: spirit level leave; the rig takes the mount as the machine frame's definition.
CAMERA_MOUNT_ERROR = ((0.3, -0.4, 0.2), (10.0, -8.0, 6.0))
CAMERA_MOUNT_SIGMA = (0.3, 8.0)  # what the engineer states for it (deg per axis, mm per coordinate)


def _camera_mount_error(measured, cal, test, camera) -> None:
    """The cab camera's mount measured off (:data:`CAMERA_MOUNT_ERROR`, stated sigma
    :data:`CAMERA_MOUNT_SIGMA`), calibrated and run with that same mount: the joint angles do not
    move (nothing in the images sees the frame's definition), the tip - reported in the frame the
    mount defines - moves with the mount's error, and its sigma (with the stated mount sigma)
    should cover that."""
    from dataclasses import replace

    from workbench.rig.model import CameraMount, Mount
    from workbench.rig.transforms import rotation

    d_rot, d_t = CAMERA_MOUNT_ERROR
    m = measured.camera.mount
    off = replace(measured, camera=CameraMount(measured.camera.link, Mount(rotation(np.radians(d_rot)) @ m.R,
                                                                          m.t_mm + np.array(d_t), *CAMERA_MOUNT_SIGMA)))
    res = calibrate_rig(off, [observations(off, fr.markers) for fr in cal], camera,
                        {k: fr.angles_deg for k, fr in enumerate(cal)}, session="bench calibration")
    evaluate(res.rig, test, camera, f"test session, calibrated rig, the camera's mount measured "
             f"{np.linalg.norm(d_rot):.2f} deg and {np.linalg.norm(d_t):.1f} mm off (stated sigma "
             f"{CAMERA_MOUNT_SIGMA[0]} deg, {CAMERA_MOUNT_SIGMA[1]} mm)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--station", default="d08", choices=sorted(STATIONS_MM))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-every", type=int, default=2, help="time detection on every N-th test frame")
    ap.add_argument("--camera", choices=("tripod", "cab"), default="tripod",
                    help="the camera on a tripod at --station (default) or fixed on the cab")
    ap.add_argument("--video", type=int, default=0, metavar="N",
                    help="also a rig video of N consecutive frames, tracked against detected (tripod only)")
    ap.add_argument("--cycle-frames", type=int, default=600, help="frames of the video's working cycle (30/s)")
    ap.add_argument("--video-only", action="store_true", help="with --video: skip the test session's tables")
    args = ap.parse_args()
    on_cab = args.camera == "cab"
    distance = 0.0 if on_cab else STATIONS_MM[args.station]
    camera = site_camera()
    true, measured = twin(args.camera)
    t0 = time.time()
    cal = render_session(args.frames, 1, distance, args.workers, 0, args.camera)
    test = [] if args.video_only else render_session(args.frames, 2, distance, args.workers,
                                                     0 if on_cab else args.time_every, args.camera)
    where = "from the cab camera" if on_cab else f"at {distance / 1000:g} m"
    print(f"rendered and detected {len(cal) + len(test)} frames {where} in {time.time() - t0:.0f} s wall; "
          f"camera {camera.width} x {camera.height}, fx {camera.fx:g} px; markers 228 mm (45.6 mm squares)")
    names = [m.name for m in measured.markers]
    seen = {m: sum(len(r.rows) > 0 for fr in cal + test for r in fr.markers if r.name == m) for m in names}
    visible = {m: sum(fr.n_visible[m] >= HIDDEN_BELOW for fr in cal + test) for m in names}
    print(f"markers found / in view (>= {HIDDEN_BELOW} true points visible): " +
          ", ".join(f"{m} {seen[m]}/{visible[m]}" for m in names))
    print(f"markers assigned to the wrong link: {sum(fr.wrong for fr in cal + test)} in {2 * args.frames} frames")
    t1 = time.process_time()
    res = calibrate_rig(measured, [observations(measured, fr.markers) for fr in cal], camera,
                        {k: fr.angles_deg for k, fr in enumerate(cal)}, session="bench calibration")
    print(f"\nmount calibration: {res.n_frames} frames, {res.n_points} points, RMS {res.rms_px:.3f} px, "
          f"{time.process_time() - t1:.1f} s CPU; joint frames {res.joint_frames}")
    print("| marker | rotation error before / after deg | in-plane position error before / after mm | sigma deg, mm |")
    print("| --- | --- | --- | --- |")
    for t, m, c in zip(true.markers, measured.markers, res.rig.markers):
        if t.name in res.fixed:
            continue
        rot = [math.degrees(np.linalg.norm(rotation_vector(x.mount.R @ t.mount.R.T))) for x in (m, c)]
        pos = [float(np.hypot(*(x.mount.t_mm - t.mount.t_mm)[[0, 2]])) for x in (m, c)]
        print(f"| {t.name} | {rot[0]:.3f} / {rot[1]:.3f} | {pos[0]:.2f} / {pos[1]:.2f} | "
              f"{c.mount.sigma_deg:.3f}, {c.mount.sigma_mm:.2f} |")
    if args.video and not on_cab:
        _print_video(res.rig, args.video, args.cycle_frames, distance, args.workers, camera)
        if args.video_only:
            return
    evaluate(measured, test, camera, "test session, as-measured rig (no calibration)")
    figures = evaluate(res.rig, test, camera, "test session, calibrated rig")
    if on_cab:
        _camera_mount_error(measured, cal, test, camera)
    timed = [fr for fr in test if math.isfinite(fr.t_single)]
    if timed:
        _print_timings(timed)
    _print_targets(figures)


def _print_timings(timed: list[FrameOut]) -> None:
    print("\ndetection CPU per frame, medians (one layout = the boom's; ratios frame by frame):")
    print("| frames | n | one layout ms | one search, 3 layouts ms (ratio) | 4 layouts ms (ratio) | "
          "3 separate searches ms (ratio) | costliest one-marker search ms (3 layouts / it) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    med = statistics.median
    for label, group in (("boom, stick, bucket markers all found", [f for f in timed if f.all_found]),
                         ("one of them hidden or missed", [f for f in timed if not f.all_found]),
                         ("all timed", timed)):
        if group:
            r = [med([getattr(f, k) / f.t_single for f in group]) for k in ("t_multi3", "t_multi4", "t_three")]
            ms = [med([getattr(f, k) for f in group]) for k in ("t_single", "t_multi3", "t_multi4", "t_three",
                                                                 "t_costliest")]
            rc = med([f.t_multi3 / f.t_costliest for f in group])
            print(f"| {label} | {len(group)} | {ms[0]:.0f} | {ms[1]:.0f} ({r[0]:.2f}) | {ms[2]:.0f} ({r[1]:.2f}) | "
                  f"{ms[3]:.0f} ({r[2]:.2f}) | {ms[4]:.0f} ({rc:.2f}) |")


def _print_targets(figures: dict) -> None:
    print("\ntargets: boom/stick mean <= 0.1 deg, max <= 0.5 deg; tip mean <= 10 mm; within 3 sigma >= 90 %; "
          "detection ratio <= 1.3")
    for j in ("boom", "stick"):
        n, mean, mx, within = figures[j]
        print(f"  {j}: mean {mean:.4f}, max {mx:.4f}, within 3 sigma {100 * within:.0f} % -> "
              f"{'PASS' if mean <= 0.1 and mx <= 0.5 and within >= 0.9 else 'FAIL'}")
    print(f"  tip: mean {figures['tip'][1]:.2f} mm -> {'PASS' if figures['tip'][1] <= 10 else 'FAIL'}")


if __name__ == "__main__":
    main()
