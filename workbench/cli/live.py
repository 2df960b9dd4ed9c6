"""``workbench live``: the marker tracked and posed at camera rate (TUI, JSON lines or text)."""

from __future__ import annotations

import math

from workbench.cli.common import add_command, output_folder


def add_truth_options(p, frames_help: str) -> None:
    """The labelled-capture options shared by ``live`` and ``capture``."""
    p.add_argument("--config", metavar="NAME", help="record the frames as this configuration (label) and "
                   "append its truth row to ground_truth.csv")
    p.add_argument("--true-depth-mm", type=float, metavar="D", help="measured depth of the board centre, mm")
    p.add_argument("--true-pitch-deg", type=float, metavar="P", help="measured pitch, deg")
    p.add_argument("--true-roll-deg", type=float, default=math.nan, metavar="R", help="measured roll, deg (optional)")
    p.add_argument("--true-yaw-deg", type=float, default=math.nan, metavar="Y", help="measured yaw, deg (optional)")
    p.add_argument("--frames", type=int, default=10, metavar="N", help=frames_help)


def config_request(args):
    """The ``--config ...`` options as a :class:`workbench.live.record.ConfigRequest`, or None
    without ``--config``; UserError when the truth is incomplete or invalid."""
    from workbench.errors import UserError
    from workbench.live.record import ConfigRequest

    if args.config is None:
        if args.true_depth_mm is not None or args.true_pitch_deg is not None:
            raise UserError("--true-depth-mm/--true-pitch-deg need --config NAME (the configuration's label)")
        return None
    if args.true_depth_mm is None or args.true_pitch_deg is None:
        raise UserError(f"--config {args.config}: give the measured --true-depth-mm and --true-pitch-deg too")
    return ConfigRequest(args.config, args.true_depth_mm, args.true_pitch_deg, args.frames, args.true_roll_deg,
                         args.true_yaw_deg)


def register(sub) -> None:
    p = add_command(
        sub, "live", help="live view: the marker tracked and posed at camera rate",
        description="Read a camera index, a network stream (RTSP, HTTP MJPEG) or a video file; track the "
        "marker from frame to frame (codes re-read every 30 frames; detection from scratch when the track is "
        "lost) and estimate its pose in every frame. On a terminal it opens the TUI's Live tab (picture, "
        "grid, pose with sigmas, frames/s, depth and pitch plot; key c records a labelled configuration); "
        "--json prints one JSON object per frame instead. A file is processed frame by frame as fast as "
        "possible unless --realtime. A dropped or stalled stream is reported and reopened. Exit 0 if any "
        "frame had a pose, 1 if none had, 2 on an error.",
        example="workbench live --camera camera.yaml --marker markers/m228.json --source 0\n"
        "workbench live --camera camera.yaml --marker m228.json --source rtsp://192.168.1.20/stream --json\n"
        "workbench live --camera camera.yaml --marker m228.json --source clip.avi --record sessions/yard-1 "
        "--config d4000_p00 --true-depth-mm 4000 --true-pitch-deg 0 --frames 10 --json",
        func=cmd_live)
    p.add_argument("--camera", required=True, metavar="CAM.yaml", help="camera file (OpenCV YAML)")
    p.add_argument("--marker", required=True, metavar="LAYOUT", help="layout .json or original .mat")
    p.add_argument("--source", required=True, help="camera index (0), stream URL or video file")
    p.add_argument("--record", type=output_folder, metavar="SESSION",
                   help="session folder for labelled captures (created with the camera and marker if new)")
    add_truth_options(p, "frames to record for --config (default 10)")
    p.add_argument("--json", action="store_true", help="one JSON object per frame on stdout (no TUI)")
    p.add_argument("--realtime", action="store_true", help="play a video file at its own frame rate")
    p.add_argument("--no-track", action="store_true", help="detect every frame from scratch")
    p.add_argument("--refine", choices=("off", "auto", "on"), default="off",
                   help="whole-marker refinement (default off: tens of ms per frame)")
    p.add_argument("--max-frames", type=int, metavar="K", help="stop after K frames")
    p.add_argument("--stall-s", type=float, default=5.0, metavar="S",
                   help="a stream without a frame for S seconds is reopened (default 5)")


def live_request(args):
    """The command's options as a :class:`workbench.live.process.LiveRequest`."""
    from workbench.live.process import LiveRequest

    return LiveRequest(args.camera, args.marker, args.source, record=args.record, config=config_request(args),
                       track=not args.no_track, realtime=args.realtime, refine=args.refine,
                       stall_s=args.stall_s, max_frames=args.max_frames)


def frame_text(frame) -> str:
    """One line per frame for logs: what was found and the pose."""
    d = frame.to_json()
    head = f"frame {d['frame']} t {d['time_s']:.3f} s: {frame.track.event} {d['n_points']} points"
    if not d["ok"]:
        return f"{head}, no pose ({d['error']})"
    s = d["sigma"]
    return (f"{head}, depth {d['depth_mm']:.1f} ± {s['depth_mm']:.1f} mm, pitch {d['pitch_deg']:.2f} ± "
            f"{s['pitch_deg']:.2f}°, roll {d['roll_deg']:.2f}°, yaw {d['yaw_deg']:.2f}°, "
            f"{d['latency_ms']:.1f} ms")


def cmd_live(args) -> int:
    import os
    import sys

    # a stream's own complaints (FFmpeg, OpenCV warnings) would interleave with the JSON lines'
    # stderr notes; the one-line messages below say what happened
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    import cv2
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)

    from workbench.cli.common import print_json
    from workbench.live.process import open_live, run_live

    def message(text: str) -> None:
        print(f"workbench live: {text}", file=sys.stderr, flush=True)

    request = live_request(args)  # a bad option is one line before anything opens
    if not args.json and sys.stdout.isatty() and sys.stdin.isatty():
        from workbench.tui.app import WorkbenchApp
        WorkbenchApp(live=request).run()
        return 0
    processor, source, recorder = open_live(request, message)
    show = (lambda f: print_json(f.to_json())) if args.json else (lambda f: print(frame_text(f), flush=True))
    summary = run_live(source, processor, show, recorder=recorder, max_frames=request.max_frames)
    message(f"{summary.n_frames} frames, {summary.n_ok} with a pose, {summary.n_tracked} tracked; latency grab -> "
            f"pose median {1000 * summary.latency_median_s:.1f} ms, 95 % {1000 * summary.latency_p95_s:.1f} ms"
            + (f"; {summary.dropped} frames dropped (processing slower than the source)" if summary.dropped else "")
            + (f"; {summary.reconnects} reconnects" if summary.reconnects else ""))
    return 0 if summary.n_ok else 1
