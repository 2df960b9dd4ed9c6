"""``workbench camera info|from-values|export-ros``: camera files."""

from __future__ import annotations

import argparse

from workbench.cli.common import HelpFormatter, add_command, output_file, print_json


def register(sub) -> None:
    group = sub.add_parser("camera", help="camera files: show, create from values, export to ROS",
                           description="Camera model files (OpenCV FileStorage YAML).",
                           epilog="example:\n  workbench camera info calib_data/paper-2021.yaml",
                           formatter_class=HelpFormatter)
    cmds = group.add_subparsers(dest="camera_command", metavar="SUBCOMMAND")

    p = add_command(cmds, "info", help="show a camera file", func=cmd_info,
                    description="Print the image size, camera matrix, distortion and sigmas of a camera file.",
                    example="workbench camera info camera.yaml --json")
    p.add_argument("camera", help="camera YAML file")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add_command(cmds, "from-values", help="make a camera file from plain numbers", func=cmd_from_values,
                    description="Write a camera file from focal lengths, principal point and distortion "
                    "(px, OpenCV's 0-based pixels unless --one-based).",
                    example="workbench camera from-values --fx 3172.2 --fy 3144.8 --cx 590.0959 --cy 485.6238 \\\n"
                    "    --k1 0.0353 --k2 -0.7045 --p1 -0.0015 --p2 -0.0043 --k3 -0.7541 \\\n"
                    "    --width 1280 --height 960 --one-based --out calib_data/paper-2021.yaml")
    for name in ("fx", "fy", "cx", "cy"):
        p.add_argument(f"--{name}", type=float, required=True, help=f"{name}, px")
    for name in ("k1", "k2", "p1", "p2", "k3"):
        p.add_argument(f"--{name}", type=float, default=0.0, help=f"distortion {name} (default 0)")
    for name in ("k4", "k5", "k6"):
        p.add_argument(f"--{name}", type=float, default=None,
                       help=f"rational distortion {name}" + (" (or the fisheye's k4)" if name == "k4" else ""))
    p.add_argument("--model", choices=("pinhole", "fisheye"), default="pinhole",
                   help="lens model: pinhole (k1 k2 p1 p2 k3 [k4 k5 k6]) or fisheye (Kannala-Brandt k1-k4)")
    p.add_argument("--width", type=int, required=True, help="image width, px")
    p.add_argument("--height", type=int, required=True, help="image height, px")
    p.add_argument("--one-based", action="store_true",
                   help="cx, cy are MATLAB's 1-based values: subtract 1 px")
    p.add_argument("--target", default="from values", help="text stored as the file's target field")
    p.add_argument("--out", type=output_file, required=True, help="camera YAML to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.add_argument("--json", action="store_true", help="print the written camera as JSON")

    p = add_command(cmds, "export-ros", help="write a ROS camera_info YAML", func=cmd_export_ros,
                    description="Convert a camera file to ROS camera_info YAML (camera_calibration_parsers).",
                    example="workbench camera export-ros camera.yaml --out camera_info.yaml --name yard_cam")
    p.add_argument("camera", help="camera YAML file")
    p.add_argument("--out", type=output_file, required=True, help="ROS YAML to write")
    p.add_argument("--name", default="camera", help="camera_name field (default camera)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")


def _describe(cam) -> dict:
    return {"image_width": cam.width, "image_height": cam.height, "model": cam.model,
            "distortion_model": cam.file_model_name(), "camera_matrix": cam.K, "dist": cam.dist,
            "params": cam.params(), "std": cam.std, "rms_px": cam.rms_px,
            "target": cam.target, "date": cam.date, "version": cam.version}


def _print_text(cam, path) -> None:
    print(f"{path}: {cam.width} x {cam.height} px, {cam.describe_model()}")
    for name, value in cam.params().items():
        sigma = f"  ± {cam.std[name]:.4g}" if name in cam.std else ""
        print(f"  {name:>3} = {value:.6g}{sigma}")
    if cam.rms_px is not None:
        print(f"  reprojection RMS {cam.rms_px:.4f} px")
    print(f"  target: {cam.target or '-'}; date: {cam.date or '-'}; workbench {cam.version or '-'}")


def cmd_info(args: argparse.Namespace) -> int:
    from workbench.camera import load_camera

    cam = load_camera(args.camera)
    print_json(_describe(cam)) if args.json else _print_text(cam, args.camera)
    return 0


def cmd_from_values(args: argparse.Namespace) -> int:
    from workbench.camera import from_values, save_camera

    cam = from_values(args.fx, args.fy, args.cx, args.cy, args.width, args.height, k1=args.k1, k2=args.k2,
                      p1=args.p1, p2=args.p2, k3=args.k3, k4=args.k4, k5=args.k5, k6=args.k6,
                      one_based=args.one_based, target=args.target, model=args.model)
    save_camera(cam, args.out, force=args.force)
    print_json(_describe(cam)) if args.json else print(f"wrote {args.out}")
    return 0


def cmd_export_ros(args: argparse.Namespace) -> int:
    from workbench.camera import export_ros, load_camera

    export_ros(load_camera(args.camera), args.out, camera_name=args.name, force=args.force)
    print(f"wrote {args.out}")
    return 0
