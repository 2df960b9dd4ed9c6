"""``workbench pose | run | capture | session new``: pose of images and whole sessions."""

from __future__ import annotations

from workbench.cli.common import Progress, add_command, add_group, output_folder, output_option, print_json


def register(sub) -> None:
    p = add_command(
        sub, "pose", help="marker pose (R, t, angles, depth, sigmas) of images",
        description="Detect the marker in each image and estimate its pose: EPnP + IPPE starts, "
        "Levenberg-Marquardt on the re-projection error, whole-marker refinement when available. "
        "R, t map board to camera (X_cam = R X_board + t, mm); angles: R = R_ref Rz(roll) Ry(yaw) "
        "Rx(pitch), R_ref = board facing the camera; depth = z of the board centre (mm). Sigmas are the "
        "error budget: corners, camera (the camera file's calibration covariance) and print (the layout's "
        "`marker measured` record), each in sigma_terms and together in sigma; a term without its input "
        "is named unknown. Several images run on all cores. A bad image is reported in its own line "
        "(ok: false) and on stderr; exit 0 if any image has a pose, 1 if none has, 2 if no image could be read.",
        example="workbench pose frames/*.png --camera camera.yaml --marker markers/m228.json --json",
        func=cmd_pose)
    p.add_argument("images", nargs="+", metavar="IMAGE")
    p.add_argument("--camera", required=True, metavar="CAM.yaml", help="camera file (OpenCV YAML)")
    p.add_argument("--marker", metavar="LAYOUT", help="layout .json or original .mat")
    p.add_argument("--rig", metavar="RIG.toml", help="instead of --marker: every marker of a rig, its joint "
                   "angles and tip (docs/rig.md)")
    p.add_argument("--robust", action="store_true", help="Huber-loss refinement (outlier points)")
    p.add_argument("--refine", choices=("auto", "on", "off"), default="auto",
                   help="whole-marker refinement (default: when available)")
    p.add_argument("--json", action="store_true", help="one JSON object per image and line")
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument("--unmirror", action="store_true",
                   help="flip each image left-right first (a camera that mirrors its picture)")

    p = add_command(
        sub, "run", help="detection + pose on every frame of a session (resumable)",
        description="Run a session: detection and pose on every frame on all cores; writes "
        "results.csv, points.csv and summary.json in the session folder. A rerun skips frames "
        "already done unless --force, and re-runs frames whose image, camera file, marker or pose "
        "options changed since (fingerprints in results.csv) and damaged checkpoint rows; Ctrl-C or "
        "SIGTERM keeps everything done so far. The session folder is locked while the run goes. A video "
        "session is tracked from frame to frame, a rig session's markers each on its own (codes re-read every 30 "
        "frames; --no-track detects each frame).",
        example="workbench run sessions/yard-1 --workers 2\nworkbench run sessions/yard-1 --force --json",
        func=cmd_run)
    p.add_argument("session", metavar="SESSION", help="session folder (with session.toml)")
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="redo every frame")
    p.add_argument("--no-track", action="store_true", help="detect every frame of a video session from scratch "
                   "(default: the board, or each marker of a rig, is tracked from frame to frame; results.csv "
                   "says which per frame)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")

    p = add_command(
        sub, "capture", help="record frames from a camera, stream or video into a session",
        description="Record frames through OpenCV's VideoCapture into SESSION/frames/*.png with "
        "timestamps (frames/timestamps.csv); creates session.toml when the folder has none. With --config "
        "NAME and the measured --true-depth-mm/--true-pitch-deg, the next --frames N frames are appended as "
        "one configuration and its truth row is added to ground_truth.csv (the session is then ready for "
        "`workbench run` and `workbench report`).",
        example="workbench capture --source 0 --out sessions/yard-1 --every 10 --count 200\n"
        "workbench capture --source clip.avi --out sessions/clip --every 5\n"
        "workbench capture --source 0 --out sessions/yard-1 --config d4000_p45 --true-depth-mm 4000 "
        "--true-pitch-deg 45 --frames 10",
        func=cmd_capture)
    p.add_argument("--source", required=True, help="camera index (0), stream URL or video file")
    p.add_argument("--out", type=output_folder, required=True, metavar="SESSION", help="session folder")
    p.add_argument("--every", type=int, default=1, help="keep every N-th frame")
    p.add_argument("--count", type=int, help="stop after K saved frames")
    p.add_argument("--force", action="store_true", help="replace frames already captured")
    from workbench.cli.live import add_truth_options
    add_truth_options(p, "with --config: frames to record (default 10)")
    p.add_argument("--camera", metavar="CAM.yaml", help="with --config into a new folder: its camera file")
    p.add_argument("--marker", metavar="LAYOUT", help="with --config into a new folder: its marker layout")

    group = add_group(sub, "session", help="create session folders",
                      description="Create and manage session folders.",
                      example="workbench session new sessions/site-a --camera calib_data/paper-2021.yaml "
                      "--marker markers/caltag-4x4-228mm.json --images 'frames/*.png'",
                      dest="session_command", metavar="WHAT")
    p = add_command(
        group, "new", help="create a session folder with session.toml",
        description="Create a session folder: copies of the camera file and marker layout and a "
        "session.toml (see docs/sessions.md). Add ground_truth.csv by hand for accuracy figures.",
        example="workbench session new sessions/yard-1 --camera camera.yaml --marker markers/m228.json "
        "--images 'frames/*.png' --site 'Yard 1' --machine 'ZX85'",
        func=cmd_session_new)
    p.add_argument("folder", type=output_option("SESSION", output_folder), metavar="SESSION")
    p.add_argument("--camera", required=True, metavar="CAM.yaml")
    p.add_argument("--marker", required=True, metavar="LAYOUT")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--images", default="", metavar="GLOB", help="image glob inside the folder "
                     "(default frames/*.png)")
    src.add_argument("--video", default="", metavar="FILE", help="video file (path relative to the folder)")
    p.add_argument("--frame-rate-hz", type=float, help="frames per second (for timestamps)")
    p.add_argument("--reference-frame", default="", help="frame name or index whose pose is the angles' zero")
    for key in ("name", "site", "machine", "operator", "notes"):
        p.add_argument(f"--{key}", help=f"session {key}")
    p.add_argument("--thresholds", metavar="FILE", help="acceptance thresholds (TOML/JSON, as `report "
                   "--thresholds`; see docs/reports.md) recorded in session.toml")
    p.add_argument("--required-depth-m", type=float, metavar="M", help="working depth the marker must serve, m "
                   "(recorded in session.toml; the report's maximum-depth verdict)")
    p.add_argument("--force", action="store_true", help="replace an existing session.toml")


def _pose_line(name: str, res=None, error: str | None = None) -> dict:
    if res is None:
        from workbench.pose.estimate import failed_pose
        d = failed_pose(error or "").to_dict()
    else:
        d = res.pose.to_dict()
        d["n_ids"], d["refined"] = res.n_ids, res.refined
    return {"image": name, **d}


def cmd_pose(args) -> int:
    import sys

    if args.rig:
        from workbench.cli.rig import cmd_pose_rig
        return cmd_pose_rig(args)
    if not args.marker:
        from workbench.errors import UserError
        raise UserError("pose needs --marker LAYOUT (one marker) or --rig RIG.toml (a rig)")

    from workbench.camera import load_camera
    from workbench.caltag.matfile import load_marker
    from workbench.pose.image import pose_files

    from workbench.pose.budget_notes import unknown_term_notes

    camera = load_camera(args.camera)
    layout = load_marker(args.marker)
    bar = Progress(len(args.images), "pose")
    n_ok = n_read = 0
    try:
        for item in pose_files(args.images, layout, camera, robust=args.robust, refine=args.refine,
                               workers=args.workers, progress=bar.callback, unmirror=args.unmirror):
            line = _pose_line(item.path, item.result, item.error)
            n_ok += bool(line["ok"])
            n_read += item.readable
            if item.error:
                print(f"workbench: error: {item.error}", file=sys.stderr)
            if args.json:
                print_json(line)
            else:
                print(_pose_text(line))
    finally:
        bar.close()
    if n_ok:   # what the sigmas above leave out, and how to supply it
        for note in unknown_term_notes(camera, layout, camera_file=args.camera, layout_file=args.marker):
            print(f"workbench: note: {note}", file=sys.stderr)
    return 0 if n_ok else (1 if n_read else 2)


def _pose_text(line: dict) -> str:
    if not line["ok"]:
        return f"{line['image']}: no pose ({line['error']})"
    s = line["sigma"]
    unknown = line.get("unknown_terms") or []
    return (f"{line['image']}: depth {line['depth_mm']:.1f} ± {s['depth_mm']:.1f} mm, pitch "
            f"{line['pitch_deg']:.2f} ± {s['pitch_deg']:.2f}°, roll {line['roll_deg']:.2f}°, yaw "
            f"{line['yaw_deg']:.2f}°, rotation ± {s['rotation_deg']:.2f}°, {line['n_points']} points, "
            f"rms {line['rms_px']:.3f} px" + (" (ambiguous)" if line["ambiguous"] else "")
            + (f" [± without the {' and '.join(unknown)} term{'s' if len(unknown) > 1 else ''}: unknown]"
               if unknown else ""))


def cmd_run(args) -> int:
    import sys

    from workbench.analysis.run_status import report_staleness
    from workbench.reports.acceptance import default_report_path, output_paths
    from workbench.sessions.rig_run import session_rig_file
    from workbench.sessions.run import run_session

    if session_rig_file(args.session):
        from workbench.cli.rig import cmd_run_rig
        return cmd_run_rig(args)

    bar = Progress(0, "run")
    fits: list[Progress] = []  # the per-configuration joint fit after the frames, a bar of its own

    def fit_progress(done: int, total: int) -> None:
        if not fits:
            fits.append(Progress(total, "run: joint fit per configuration"))
        fits[0].callback(done, total)

    try:
        result = run_session(args.session, workers=args.workers, force=args.force, progress=bar.callback,
                             track=not args.no_track, summary_progress=fit_progress)
    finally:
        bar.close()
        for fit in fits:
            fit.close()
    for line in result.resume.lines():
        print(f"workbench: {line}", file=sys.stderr)
    s = result.summary
    if args.json:
        print_json({"results": str(result.results_path), "summary": str(result.summary_path),
                    "n_frames": result.n_frames, "n_done": result.n_done, "n_new": result.n_new, **s.to_dict()})
        return 0
    e = s.errors
    print(f"{result.results_path}: {result.n_done}/{result.n_frames} frames ({result.n_new} new), "
          f"{s.n_ok} with a pose, {s.n_ambiguous} ambiguous")
    if s.n_ambiguous:
        from workbench.analysis.advice import ambiguous_text
        print(f"  {ambiguous_text(s.n_ambiguous)}")
    if e["depth_mm"].n:
        print(f"depth error {_stats_text(e['depth_mm'], 'mm')}; pitch error {_stats_text(e['pitch_deg'], '°')}"
              + (f"; rotation error {_stats_text(e['rotation_deg'], '°')}" if e["rotation_deg"].n else ""))
    if s.acceptance.overall:
        print(f"acceptance: {s.acceptance.overall}" + (f" ({s.acceptance.note})" if s.acceptance.note else ""))
    print(f"summary: {result.summary_path}")
    report = output_paths(default_report_path(args.session)).acceptance_json
    stale = report_staleness(report, args.session)
    if stale:
        print(f"note: the report in {report.parent} is stale ({stale}); rebuild it with "
              f"`workbench report {args.session} --force`")
    return 0


def _num(v: float | None, unit: str) -> str:
    return "–" if v is None else (f"{v:.2f} {unit}" if abs(v) < 1e6 else f"{v:.3g} {unit}")


def _stats_text(st, unit: str) -> str:
    """``mean … max …`` of an :class:`~workbench.sessions.summary.ErrorStats` (– when unknown)."""
    return f"mean {_num(st.mean, unit)}, max {_num(st.max, unit)}"


def cmd_capture(args) -> int:
    from workbench.sessions.capture import capture

    if args.config is not None or args.true_depth_mm is not None or args.true_pitch_deg is not None:
        return _capture_config(args)

    bar = Progress(args.count or 0, "capture")
    try:
        n = capture(args.source, args.out, every=args.every, count=args.count, force=args.force,
                    progress=bar.callback)
    finally:
        bar.close()
    print(f"{args.out}: {n} frames in frames/ with timestamps.csv")
    return 0


def _capture_config(args) -> int:
    """``capture --config``: one labelled configuration appended to the session (workbench.live.record)."""
    import sys

    from workbench.cli.live import config_request
    from workbench.errors import UserError
    from workbench.live.record import SessionRecorder, record_configuration
    from workbench.live.source import LiveSource

    request = config_request(args)
    if args.count is not None or args.every != 1 or args.force:
        raise UserError("--config records --frames N consecutive frames and appends them; drop --count, "
                        "--every and --force")
    source = LiveSource(args.source, on_message=lambda text: print(f"capture: {text}", file=sys.stderr))
    try:
        recorder = SessionRecorder(args.out, camera_file=args.camera, marker_file=args.marker,
                                   on_message=print)
    except BaseException:
        source.close()
        raise
    done = record_configuration(source, recorder, request)
    if not done.done:
        raise UserError(f"{args.source}: ended after {done.written} of {done.n_frames} frames of {done.label}; "
                        f"those are kept with their truth row ({done.frames_text() or 'none'})")
    return 0


def _acceptance(thresholds: str | None, required_depth_m: float | None) -> dict | None:
    """The ``[acceptance]`` table from ``--thresholds`` and ``--required-depth-m`` (None: the defaults)."""
    import dataclasses
    import math

    from workbench.analysis.acceptance import Thresholds, acceptance_table, load_thresholds
    from workbench.errors import UserError

    if thresholds is None and required_depth_m is None:
        return None
    th = load_thresholds(thresholds) if thresholds else Thresholds()
    if required_depth_m is not None:
        if not (math.isfinite(required_depth_m) and 0 < required_depth_m <= 1000):
            raise UserError(f"--required-depth-m {required_depth_m:g}: give the working depth in metres (0-1000)")
        th = dataclasses.replace(th, required_depth_mm=1000.0 * required_depth_m)
    return acceptance_table(th)


def cmd_session_new(args) -> int:
    from workbench.sessions.session import new_session

    path = new_session(args.folder, args.camera, args.marker, images=args.images, video=args.video,
                       acceptance=_acceptance(args.thresholds, args.required_depth_m),
                       force=args.force, name=args.name, site=args.site, machine=args.machine,
                       operator=args.operator, notes=args.notes, reference_frame=args.reference_frame,
                       frame_rate_hz=args.frame_rate_hz)
    print(f"wrote {path} and a ground_truth.csv template; add frames (workbench capture --config NAME "
          "--true-depth-mm D --true-pitch-deg P appends one configuration with its truth), then `workbench run "
          f"{args.folder}`")
    return 0
