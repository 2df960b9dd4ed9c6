"""``workbench calibrate``: Zhang calibration from images of a target, with diagnostics."""

from __future__ import annotations

import argparse
import sys

from workbench.cli.common import Progress, add_command, output_file, output_option, print_json


def register(sub) -> None:
    p = add_command(
        sub, "calibrate", help="calibrate a camera from images of a target", func=cmd_calibrate,
        description="Detect the target in every image (both cores), calibrate (OpenCV's Zhang + LM), "
        "drop outlier views, and report sigmas, cross-validation, projection uncertainty, coverage, the "
        "verdict GOOD | MARGINAL | REDO with its reasons, and which views to add. A REDO calibration "
        "writes no camera file (exit 2) unless --allow-redo. "
        "Targets: caltag:LAYOUT.json, caltag:PATTERN.mat:SQUARE_MM, chessboard:COLSxROWS:SQUARE_MM, "
        "charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT, circles:COLSxROWS:SPACING_MM, "
        "acircles:COLSxROWS:SPACING_MM.",
        example="workbench calibrate imgs/*.png --target chessboard:9x6:25 --out camera.yaml --report calib.pdf\n"
        "workbench calibrate yard/*.png --target caltag:markers/caltag-4x4-228mm.json --model fisheye --out cab.yaml\n"
        "workbench calibrate left*.jpg --target acircles:4x11:20 --fix-aspect-ratio --fix-principal-point \\\n"
        "    --zero-tangent --out ximea.yaml --json")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="calibration photos")
    p.add_argument("--target", required=True, metavar="SPEC", help="target spec string (see above)")
    p.add_argument("--out", type=output_file, required=True, metavar="CAMERA.yaml", help="camera file to write")
    p.add_argument("--report", type=output_option("--report"), metavar="CALIB.pdf", help="also write the diagnostics PDF")
    p.add_argument("--fix-aspect-ratio", action="store_true", help="keep fx/fy (1, or the guess's)")
    p.add_argument("--fix-principal-point", action="store_true",
                   help="hold (cx, cy) at the image centre (or the guess's)")
    p.add_argument("--zero-tangent", action="store_true", help="p1 = p2 = 0")
    p.add_argument("--fix-k3", action="store_true", help="hold k3 (0, or the guess's)")
    p.add_argument("--model", choices=("pinhole", "fisheye"), default="pinhole",
                   help="lens model: pinhole (OpenCV's, k1 k2 p1 p2 k3; default) or fisheye "
                   "(Kannala-Brandt, k1-k4, for lenses beyond ~100 deg)")
    p.add_argument("--rational", action="store_true", help="pinhole: rational model, add k4 k5 k6")
    p.add_argument("--guess", metavar="CAM.yaml", help="initial intrinsics from a camera file")
    p.add_argument("--keep-outliers", action="store_true", help="do not drop outlier views")
    p.add_argument("--working-distance-mm", type=float, default=5000.0,
                   help="distance for the projection-uncertainty map (default 5000)")
    p.add_argument("--workers", type=int, default=None, help="detection processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="overwrite existing --out / --report files")
    p.add_argument("--allow-redo", action="store_true",
                   help="write the camera file even when the verdict is REDO (default: refuse, exit 2)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def cmd_calibrate(args: argparse.Namespace) -> int:
    from workbench.calibration import CalibrationOptions, calibrate_views, detect_views
    from workbench.camera import load_camera, save_camera
    from workbench.fileio import check_overwrite
    from workbench.targets import parse_target

    target = parse_target(args.target)
    check_overwrite(args.out, args.force)  # where it may be written was checked when parsing
    if args.report:
        check_overwrite(args.report, args.force)
    guess = load_camera(args.guess) if args.guess else None
    options = CalibrationOptions(rational=args.rational, fix_aspect_ratio=args.fix_aspect_ratio,
                                 fix_principal_point=args.fix_principal_point, zero_tangent=args.zero_tangent,
                                 fix_k3=args.fix_k3, guess=guess, drop_outliers=not args.keep_outliers,
                                 working_distance_mm=args.working_distance_mm, model=args.model)
    bar = Progress(len(args.images), "detect")
    dups: list[tuple[str, str]] = []
    views, missing, size = detect_views(args.images, target, workers=args.workers, progress=bar.callback,
                                        duplicates=dups)
    bar.close()
    for path in missing:
        print(f"workbench: target not found in {path}", file=sys.stderr)
    for copy, original in dups:
        print(f"workbench: {copy} is a copy of {original}: not used again", file=sys.stderr)
    bar = Progress(4, "calibrate")
    result = calibrate_views(views, size, options, target=args.target, missing=missing, duplicates=dups,
                             progress=bar.callback)
    bar.close()
    redo = None if args.allow_redo else result.redo_error(args.out)
    if args.report:  # first: a Ctrl-C during its seconds of figures must not leave a camera file alone
        from workbench.reports.calibration import build_calibration_report
        build_calibration_report(result, args.report, force=args.force)
    if redo is None:
        save_camera(result.camera, args.out, force=args.force)
    if args.json:
        print_json(result.summary())
    else:
        _print_summary(result, args, written=redo is None)
    if redo is not None:
        raise redo
    return 0


def _print_summary(result, args, written: bool = True) -> None:
    s = result.summary()
    dest = f"-> {args.out}" if written else "(no camera file written)"
    print(f"{s['verdict']}: {result.camera.describe_model()} from {s['views_used']} views, "
          f"RMS {s['rms_px']:.4f} px {dest}")
    for reason in result.verdict.reasons:
        print(f"  * {reason}")
    print(f"  {result.covariance_scale_text()}")
    for name, sigma in result.std.items():
        lo, hi = result.ci95[name]
        print(f"  {name:>3} = {result.camera.params()[name]:.6g} ± {sigma:.3g}  (95 %: {lo:.6g} .. {hi:.6g})")
    for d in s["views_dropped"]:
        print(f"  dropped {d['view']} (RMS {d['rms_px']:.3f} px)")
    cv = s["cross_validation_px"]
    if cv["max"] is not None:
        print(f"  cross-validation (where the views saw the target): max {cv['max']:.3f} px, RMS {cv['rms']:.3f} px")
    u = result.uncertainty
    print(f"  coverage {s['coverage']:.0%}; projection uncertainty (1 sigma, at {u['working_distance_mm']:.0f} mm): "
          f"centre {u['centre_px']:.3f} px, corners {u['corners_px']:.3f} px, max {u['max_px']:.3f} px")
    for line in result.recommendations:
        print(f"  - {line}")
    print("  next views:")
    for line in result.next_views:
        print(f"  - {line}")
    if args.report:
        print(f"report: {args.report}")
