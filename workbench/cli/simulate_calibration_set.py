"""``workbench simulate calibration-set``: a synthetic yard calibration session with truth."""

from __future__ import annotations

from workbench.cli.common import Progress, add_command, print_json


def register(sub) -> None:
    p = add_command(
        sub, "calibration-set", help="render a calibration session (views of a board) with the true camera",
        description="Render N views of a CALTag board as a good yard session takes them (centre, borders, "
        "corners, some cut by the image edge; tilted 15-45 deg; board a quarter to a half of the frame wide) "
        "through CAM.yaml (pinhole or fisheye), and write DIR/view_NNN.png, the true camera "
        "(DIR/camera_true.yaml), the layout (DIR/marker.json) and the true poses (DIR/truth.json). "
        "Rehearse a calibration, or check `workbench calibrate` against the truth.",
        example="workbench simulate calibration-set --camera calib_data/paper-2021.yaml "
        "--marker markers/caltag-4x4-228mm.json --views 20 --out sim/calib\n"
        "workbench calibrate sim/calib/view_*.png --target caltag:sim/calib/marker.json --out sim/cam.yaml",
        func=run)
    p.add_argument("--camera", required=True, metavar="CAM.yaml", help="the true camera (renders through it)")
    p.add_argument("--marker", required=True, metavar="LAYOUT.json", help="CALTag layout of the board")
    p.add_argument("--views", type=int, default=20, help="number of views (default 20)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write")
    p.add_argument("--seed", type=int, default=0, help="seed of poses and noise (default 0)")
    p.add_argument("--supersample", type=int, default=4, help="samples per pixel side (default 4)")
    p.add_argument("--workers", type=int, help="render processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="replace an existing set in DIR")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")


def run(args) -> int:
    from workbench.camera import load_camera
    from workbench.caltag.matfile import load_marker
    from workbench.simulate.calibration_set import TRUTH_FILE, write_calibration_set
    from workbench.simulate.options import SceneOptions

    camera = load_camera(args.camera)
    layout = load_marker(args.marker)
    bar = Progress(args.views, "render")
    try:
        out = write_calibration_set(camera, layout, args.views, args.out, seed=args.seed, force=args.force,
                                    options=SceneOptions(supersample=args.supersample), workers=args.workers,
                                    progress=bar.callback)
    finally:
        bar.close()
    if args.json:
        print_json({"folder": str(out), "views": args.views, "truth": str(out / TRUTH_FILE)})
    else:
        print(f"wrote {args.views} views to {out} (true camera {out / 'camera_true.yaml'}); next: "
              f"workbench calibrate {out}/view_*.png --target caltag:{out}/marker.json --out camera.yaml")
    return 0
