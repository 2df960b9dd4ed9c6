"""``workbench rig new|info|calibrate|report``, and the rig side of ``pose --rig``, ``run`` and
``report``: parse, call the core (workbench.rig, sessions.rig_run, reports.rig), print."""

from __future__ import annotations

import math
import sys

from workbench.cli.common import Progress, add_command, add_group, output_file, output_folder, output_option, \
    print_json
from workbench.errors import UserError


def register(sub) -> None:
    group = add_group(sub, "rig", help="several markers on a machine's links: joint angles, mount calibration",
                      description="Rigs: markers on the links of a machine (cab, boom, stick, bucket), the "
                      "hinges between them and what follows - joint angles with sigmas, the tip position, "
                      "mount calibration. See docs/rig.md.",
                      example="workbench rig new rigs/zx85 --links cab,boom,stick,bucket --geometry excavator-13t\n"
                      "workbench rig calibrate sessions/cal/rig.toml --session sessions/cal --force",
                      dest="rig_command", metavar="WHAT")
    p = add_command(group, "new", help="rig file and one marker per link (layouts + PDFs)",
                    description="Write FOLDER/rig.toml and FOLDER/markers/<link>.json and .pdf: one CALTag "
                    "per link, each with its own code-set offset so no ID is on two markers. The root "
                    "(first) link's marker defines the machine frame; measure its mount into rig.toml, "
                    "then calibrate the others with `workbench rig calibrate`. With --camera-on-root the camera "
                    "is fixed on the root link (a cab camera): no root marker, a [camera] table whose mount defines "
                    "the machine frame (docs/rig.md, \"A camera on the cab\").",
                    example="workbench rig new rigs/zx85 --links cab,boom,stick,bucket --geometry excavator-13t\n"
                    "workbench rig new rigs/zx85-cab --geometry excavator-13t --camera-on-root",
                    func=cmd_new)
    p.add_argument("folder", type=output_option("FOLDER", output_folder), metavar="FOLDER")
    p.add_argument("--links", default="cab,boom,stick,bucket", help="link names, root first (default "
                   "cab,boom,stick,bucket)")
    p.add_argument("--rows", type=int, default=4, help="marker rows (default 4)")
    p.add_argument("--cols", type=int, default=4, help="marker columns (default 4)")
    p.add_argument("--square-mm", type=float, default=45.6, help="square size, mm (default 45.6: 228 mm wide)")
    p.add_argument("--geometry", default="none", help="excavator-13t (hinges, ranges, tip of a 13 t machine) "
                   "or none (placeholders to measure; default)")
    p.add_argument("--page", default="a4", help="PDF page size (default a4)")
    p.add_argument("--camera-on-root", action="store_true", help="the camera is fixed on the root link (the cab): "
                   "no marker there, its mount in [camera]")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")

    p = add_command(group, "info", help="what a rig file holds and whether it is calibrated",
                    description="Markers (link, layout, IDs, mount), joints (hinge, range), tip and calibration "
                    "of a rig file, checked as a run would check it.",
                    example="workbench rig info sessions/cal/rig.toml --json", func=cmd_info)
    p.add_argument("rig", metavar="RIG.toml")
    p.add_argument("--json", action="store_true", help="print as one JSON line")

    p = add_command(group, "calibrate", help="mounts and hinges from a session that moves the joints",
                    description="Estimate every marker's mount on its link and every hinge from a session in "
                    "which the machine moves its joints (least squares over all frames, scipy), with their "
                    "covariance, and write the calibrated rig file. The zero of each joint angle comes from "
                    "true angles in the session's ground_truth.csv (true_<joint>_deg) or from measured mounts "
                    "with sigma_deg. Uses the session's points.csv when it has been run, else detects.",
                    example="workbench rig calibrate sessions/cal/rig.toml --session sessions/cal --force\n"
                    "workbench rig calibrate rig.toml --session sessions/cal --out rig-calibrated.toml",
                    func=cmd_calibrate)
    p.add_argument("rig", metavar="RIG.toml", help="the rig to calibrate")
    p.add_argument("--session", required=True, metavar="SESSION", help="rig session folder (frames, truth)")
    p.add_argument("--out", type=output_file, metavar="RIG.toml",
                   help="calibrated rig file (default: overwrite RIG with --force)")
    p.add_argument("--angle-sigma-deg", type=float, default=0.05,
                   help="1-sigma of the true joint angles (inclinometers), deg (default 0.05)")
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="overwrite an existing rig file")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")

    p = add_command(group, "report", help="joint-angle accuracy PDF of a run rig session",
                    description="Box plots of the joint-angle error per joint and per distance, the tip "
                    "position error, the working range per joint, sigma honesty and gaps, and PASS/FAIL "
                    "against [acceptance] joint_deg and tip_mm of session.toml. Same as `workbench report` "
                    "on a rig session.",
                    example="workbench rig report sessions/test --out reports/test/rig.pdf", func=cmd_report)
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--out", type=output_file, help="report PDF (default SESSION/report/rig.pdf)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")


# ---- rig new / info -----------------------------------------------------------------------
def cmd_new(args) -> int:
    from workbench.rig.template import new_rig, parse_links

    path, written = new_rig(args.folder, parse_links(args.links), rows=args.rows, cols=args.cols,
                            square_mm=args.square_mm, geometry=args.geometry, page=args.page,
                            camera_on_root=args.camera_on_root, force=args.force)
    if args.json:
        print_json({"rig": str(path), "files": [str(p) for p in written]})
    else:
        what = "the camera's mount" if args.camera_on_root else "the root marker's mount"
        print(f"wrote {path} and {len(written)} marker files in {path.parent / 'markers'}; measure {what} "
              f"(and the hinges) into it, then `workbench rig calibrate {path} --session SESSION`")
    return 0


def rig_info(rig) -> dict:
    """The content of ``rig info --json``."""
    import numpy as np

    from workbench.rig.transforms import rotation_vector

    markers = []
    for m in rig.markers:
        d = {"name": m.name, "link": m.link, "layout": m.layout_file, "rows": m.layout.rows, "cols": m.layout.cols,
             "square_mm": m.layout.square_mm, "ids": [int(m.layout.ids.min()), int(m.layout.ids.max())],
             "mount": None}
        if m.mount is not None:
            d["mount"] = {"rotation_deg": np.degrees(rotation_vector(m.mount.R)).tolist(),
                          "t_mm": m.mount.t_mm.tolist(), "sigma_deg": m.mount.sigma_deg,
                          "sigma_mm": m.mount.sigma_mm}
        markers.append(d)
    joints = [{"name": j.name, "parent": j.parent, "child": j.child, "point_mm": j.point_mm.tolist(),
               "axis": j.axis.tolist(), "range_deg": list(j.range_deg) if j.range_deg else None} for j in rig.joints]
    c = rig.calibration
    cal = None if c is None else {"session": c.session, "date": c.date, "n_frames": c.n_frames, "rms_px": c.rms_px,
                                  "angle_source": c.angle_source, "parameters": len(c.names),
                                  "joints_not_calibrated": list(c.joints_not_calibrated)}
    cam = None if rig.camera is None else {
        "link": rig.camera.link, "rotation_deg": np.degrees(rotation_vector(rig.camera.mount.R)).tolist(),
        "t_mm": rig.camera.mount.t_mm.tolist(), "sigma_deg": rig.camera.mount.sigma_deg,
        "sigma_mm": rig.camera.mount.sigma_mm}
    return {"name": rig.name, "root": rig.root, "links": rig.links(), "markers": markers, "joints": joints,
            "tip": None if rig.tip is None else {"link": rig.tip.link, "point_mm": rig.tip.point_mm.tolist()},
            "camera": cam, "mounted": rig.mounted, "calibration": cal}


def cmd_info(args) -> int:
    from workbench.rig.rigfile import load_rig

    rig = load_rig(args.rig)
    info = rig_info(rig)
    if args.json:
        print_json(info)
        return 0
    print(f"{args.rig}: rig {rig.name!r}, links {' > '.join(info['links'])} (root {rig.root})")
    for m in info["markers"]:
        mount = "no mount" if m["mount"] is None else (
            f"mount t = [{', '.join(f'{v:.1f}' for v in m['mount']['t_mm'])}] mm"
            + (f" ± {m['mount']['sigma_mm']:.2f} mm, ± {m['mount']['sigma_deg']:.3f}°"
               if math.isfinite(m["mount"]["sigma_mm"]) else ""))
        print(f"  marker {m['name']} on {m['link']}: {m['rows']} x {m['cols']} x {m['square_mm']:g} mm, IDs "
              f"{m['ids'][0]}-{m['ids'][1]}, {mount}")
    if info["camera"] is not None:
        print(f"  camera fixed on {info['camera']['link']} at [{', '.join(f'{v:.1f}' for v in info['camera']['t_mm'])}]"
              " mm (its mount defines the machine frame)")
    for j in info["joints"]:
        rng = f", range {j['range_deg'][0]:g}..{j['range_deg'][1]:g}°" if j["range_deg"] else ""
        print(f"  joint {j['name']}: {j['parent']} -> {j['child']}, axis [{', '.join(f'{v:.4f}' for v in j['axis'])}] "
              f"through [{', '.join(f'{v:.1f}' for v in j['point_mm'])}] mm{rng}")
    c, cal = info["calibration"], rig.calibration
    print("  calibrated: " + ("no" if c is None or cal is None else f"{c['date']} from {c['n_frames']} frames of "
                              f"{c['session']} (RMS {c['rms_px']:.3f} px, zero from {c['angle_source']})"
                              + cal.not_calibrated_note()))
    if not rig.mounted:
        print("  not ready for joint angles: markers without a mount; run `workbench rig calibrate`")
    return 0


# ---- rig calibrate ----------------------------------------------------------------------------
def cmd_calibrate(args) -> int:
    from pathlib import Path

    from workbench.fileio import check_overwrite
    from workbench.rig.calibrate import calibrate_rig
    from workbench.rig.rigfile import load_rig, save_rig
    from workbench.sessions.rig_run import calibration_frames, load_rig_session, truth_angles

    if not args.angle_sigma_deg > 0:
        raise UserError(f"--angle-sigma-deg must be a positive angle (got {args.angle_sigma_deg})")
    out = Path(args.out or args.rig)
    check_overwrite(out, args.force)  # before the work, not after
    rig = load_rig(args.rig)
    session = load_rig_session(args.session)
    _check_same_markers(rig, session.rig, args.rig, args.session)
    bar = Progress(len(session.frames), "detect")
    try:
        frames = calibration_frames(session, args.workers, bar.callback)
    finally:
        bar.close()
    result = calibrate_rig(rig, frames, session.camera, truth_angles(session), angle_sigma_deg=args.angle_sigma_deg,
                           session=str(Path(args.session).resolve()))
    save_rig(result.rig, out, force=args.force)
    summary = {"rig": str(out), "n_frames": result.n_frames, "n_points": result.n_points, "rms_px": result.rms_px,
               "angle_source": result.angle_source, "fixed": result.fixed, "joint_frames": result.joint_frames,
               "joint_span_deg": result.joint_span_deg,
               "joints_not_calibrated": list(result.calibration.joints_not_calibrated),
               "parameters": [{"name": p.name, "correction": p.correction, "sigma": p.sigma}
                              for p in result.parameters]}
    if args.json:
        print_json(summary)
        return 0
    missing = result.calibration.joints_not_calibrated
    print(f"wrote {out}: {result.n_frames} frames, {result.n_points} points, RMS {result.rms_px:.3f} px; zero "
          f"angles from {result.angle_source}; fixed: {', '.join(result.fixed) or 'none'}"
          + result.calibration.not_calibrated_note())
    mounts = {p.name.split(".mount.")[0] for p in result.parameters if ".mount." in p.name}
    for m in result.rig.markers:
        if m.name not in result.fixed and m.mount is not None:
            print(f"  {m.name}: mount ± {m.mount.sigma_deg:.3f}°, ± {m.mount.sigma_mm:.2f} mm"
                  + ("" if m.name in mounts else " (as measured: not calibrated)"))
    for j in result.rig.joints:
        note = "" if j.name not in missing else " - NOT calibrated (needs more frames over a wider range; its " \
            "drawn hinge and measured mount stay, with their uncertainty)"
        print(f"  joint {j.name}: {result.joint_frames[j.name]} frames over {result.joint_span_deg[j.name]:.0f}°{note}")
    return 0


def _check_same_markers(rig, session_rig, rig_path, session_path) -> None:
    a = [(m.name, tuple(m.layout.ids.ravel())) for m in rig.markers]
    b = [(m.name, tuple(m.layout.ids.ravel())) for m in session_rig.markers]
    if a != b:
        raise UserError(f"{rig_path}: its markers differ from those of the session {session_path}'s rig "
                        "(names or IDs); calibrate the rig the session was recorded with")


# ---- pose --rig, run, report ------------------------------------------------------------------
def cmd_pose_rig(args) -> int:
    """``workbench pose IMAGE... --rig RIG --camera CAM``."""
    from workbench.camera import load_camera
    from workbench.rig.frame import frame_dict, rig_images
    from workbench.rig.rigfile import load_rig

    rig = load_rig(args.rig)
    camera = load_camera(args.camera)
    refine = "off" if args.refine == "auto" else args.refine
    bar = Progress(len(args.images), "pose")
    n_ok = n_read = 0
    try:
        for item in rig_images(args.images, rig, camera, robust=args.robust, refine=refine, workers=args.workers,
                               progress=bar.callback):
            n_read += item.readable
            if item.frame is None:
                print(f"workbench: error: {item.error}", file=sys.stderr)
                line = {"image": item.path, "ok": False, "error": item.error}
            else:
                line = {"image": item.path, **frame_dict(item.frame, rig, camera)}
                n_ok += bool(line["ok"])
            print_json(line) if args.json else print(_pose_text(line))
    finally:
        bar.close()
    return 0 if n_ok else (1 if n_read else 2)


def _pose_text(line: dict) -> str:
    if not line.get("joints"):
        return f"{line['image']}: no rig pose ({line.get('error')})"
    parts = []
    for name, j in line["joints"].items():
        a = j["angle_deg"]
        parts.append(f"{name} {a:.3f} ± {j['sigma_deg']:.3f}°" if a is not None and math.isfinite(a)
                     else f"{name} – ({j['gap']})")
    tip = line["tip_mm"]
    tip_text = "" if not all(math.isfinite(v) for v in tip) else \
        f"; tip [{', '.join(f'{v:.0f}' for v in tip)}] mm"
    seen = sum(1 for m in line["markers"].values() if m["ok"])
    return f"{line['image']}: {'; '.join(parts)}{tip_text} ({seen}/{len(line['markers'])} markers)"


def cmd_run_rig(args) -> int:
    """``workbench run SESSION [--no-track]`` for a rig session."""
    import sys

    from workbench.sessions.rig_run import calibration_note, run_rig_session

    bar = Progress(0, "run")
    try:
        result = run_rig_session(args.session, workers=args.workers, force=args.force, progress=bar.callback,
                                 track=not args.no_track)
    finally:
        bar.close()
    for line in result.resume.lines():
        print(f"workbench: {line}", file=sys.stderr)
    s = result.summary
    if args.json:
        print_json({"results": str(result.results_path), "summary": str(result.summary_path),
                    "n_frames": result.n_frames, "n_done": result.n_done, "n_new": result.n_new, **s})
        return 0
    print(f"{result.results_path}: {result.n_done}/{result.n_frames} frames ({result.n_new} new), "
          f"{s['n_ok']} with joint angles" + calibration_note(s))
    for name, j in s["joints"].items():
        err = "" if not j["n_truth"] else f", error mean {j['error_deg_mean']:.3f}° max {j['error_deg_max']:.3f}°, " \
            f"{100 * j['within_3sigma']:.0f} % within 3σ"
        print(f"  {name}: {j['n']} frames, {j['n_gap']} gaps{err}")
    if s["tip"]["n"]:
        print(f"  tip: error mean {s['tip']['error_mm_mean']:.1f} mm, max {s['tip']['error_mm_max']:.1f} mm")
    print(f"summary: {result.summary_path}")
    return 0


def cmd_report(args) -> int:
    from workbench.reports.rig import rig_verdict, write_rig_report

    bar = Progress(2, "report")
    try:
        summary, files = write_rig_report(args.session, args.out, force=args.force, progress=bar.callback)
    finally:
        bar.close()
    if args.json:
        print_json({"pdf": str(files.pdf), "figures": {k: str(v) for k, v in files.figures.items()}, **summary})
    else:
        print(f"wrote {files.pdf}: {rig_verdict(summary)}")
    return 0
