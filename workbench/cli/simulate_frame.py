"""``workbench simulate frame``: render one frame of a marker with its truth."""

from __future__ import annotations

from workbench.cli.common import add_command, output_file, print_json


def register(sub) -> None:
    p = add_command(
        sub, "frame", help="render one frame of a marker with known pose and points",
        description="Render a CALTag marker seen by a camera (default: the paper's camera) and "
        "write the image plus IMAGE.json with the true pose and every true saddle point "
        "(OpenCV pixels). Defaults are the detector benchmark's (BENCHMARK_OPTIONS): blur 0.6 px, "
        "noise 1.2 %, JPEG 90, clutter, lighting 0.15, 8 x 8 samples. See docs/simulation.md.",
        example="workbench simulate frame --marker markers/m228.json --depth-mm 8000 --pitch-deg 45 "
        "--out sim/m228_8m.png\n"
        "workbench simulate frame --marker markers/m228.json --depth-mm 4000 --occlude bar --occlude-fraction 0.3 "
        "--out sim/m228_bar.png",
        func=run)
    p.add_argument("--marker", required=True, metavar="LAYOUT", help="layout .json or original .mat pattern")
    p.add_argument("--square-mm", type=float, help="square size for a .mat pattern (mm)")
    p.add_argument("--scale-unit", choices=("in", "cm"), help="read a .mat pattern's square size from its scale field")
    p.add_argument("--depth-mm", type=float, required=True, help="camera-frame z of the grid centre (mm)")
    p.add_argument("--pitch-deg", type=float, default=0.0, help="tilt about the board's x axis, + = top toward the camera (deg, default 0)")
    p.add_argument("--yaw-deg", type=float, default=0.0, help="turn about the board's y axis (deg, default 0)")
    p.add_argument("--roll-deg", type=float, default=0.0, help="turn about the face normal (deg, default 0)")
    p.add_argument("--offset-mm", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="camera-frame x, y of the grid centre (mm, default 0 0)")
    p.add_argument("--camera", metavar="CAM.yaml", help="camera file (default: the paper's camera)")
    p.add_argument("--blur-px", type=float, default=0.6, help="Gaussian blur sigma (px, default 0.6)")
    p.add_argument("--noise", type=float, default=0.012, help="noise std, fraction of full scale (default 0.012)")
    p.add_argument("--lighting", type=float, default=0.15, help="uneven-lighting amplitude, 0 = even (default 0.15)")
    p.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality 1..100, 0 for none (default 90)")
    p.add_argument("--bit-depth", type=int, choices=(8, 16), default=8, help="output bit depth (default 8; 16-bit is never JPEG-compressed)")
    p.add_argument("--supersample", type=int, default=8,
                   help="samples per pixel side (default 8, as the benchmarks; 4 is faster, 16 finer)")
    p.add_argument("--no-clutter", action="store_true", help="plain grey background")
    p.add_argument("--distractors", action="store_true",
                   help="add checkerboard patches and fake code squares to the clutter")
    p.add_argument("--occlude", choices=("blobs", "bar"), help="hide part of the pattern with random blobs or a bar")
    p.add_argument("--occlude-fraction", type=float, default=0.3,
                   help="fraction of the printed pattern to hide with --occlude (default 0.3)")
    p.add_argument("--seed", type=int, default=0, help="seed of clutter, lighting and noise (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite IMAGE and IMAGE.json")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")
    p.add_argument("--out", type=output_file, required=True, metavar="IMAGE.png", help="output image (PNG recommended)")


def run(args) -> int:
    from workbench.camera import load_camera, paper_camera
    from workbench.caltag.matfile import load_marker
    from workbench.simulate.occlusion import pattern_coverage, random_bar, random_blobs
    from workbench.simulate.options import BENCHMARK_OPTIONS
    from workbench.simulate.scene import render_at
    from workbench.simulate.truth import write_render

    layout = load_marker(args.marker, square_mm=args.square_mm, scale_unit=args.scale_unit)
    camera = load_camera(args.camera) if args.camera else paper_camera()
    occluders = []
    if args.occlude:
        make = random_blobs if args.occlude == "blobs" else random_bar
        occluders = make(layout, args.occlude_fraction, seed=args.seed)
    options = BENCHMARK_OPTIONS.with_(
        supersample=args.supersample, blur_px=args.blur_px, noise=args.noise, lighting=args.lighting,
        clutter=not args.no_clutter, distractors=args.distractors, occluders=tuple(occluders),
        jpeg_quality=args.jpeg_quality or None, bit_depth=args.bit_depth)
    render = render_at(layout, args.depth_mm, roll_deg=args.roll_deg, pitch_deg=args.pitch_deg,
                       yaw_deg=args.yaw_deg, offset_mm=args.offset_mm, camera=camera, options=options,
                       seed=args.seed)
    image_path, json_path = write_render(render, layout, args.out, force=args.force,
                                         extra={"seed": args.seed, "marker_file": str(args.marker),
                                                "occluded_fraction": pattern_coverage(layout, occluders)})
    n_vis = int(render.visible.sum())
    if args.json:
        print_json({"image": str(image_path), "truth": str(json_path), "visible": n_vis,
                    "points": len(render.visible)})
    else:
        print(f"wrote {image_path} and {json_path}: {n_vis} of {len(render.visible)} saddle points visible")
    return 0
