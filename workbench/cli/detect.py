"""``workbench detect``: CALTag saddle points of images, as JSON lines or a summary."""

from __future__ import annotations

import sys
from pathlib import Path

from workbench.cli.common import Progress, add_command, output_folder, output_option, print_json


def register(sub) -> None:
    p = add_command(
        sub, "detect", help="find the CALTag marker's saddle points in images",
        description="Detect a CALTag marker (checker or rotated layout) in each image and report every saddle point "
        "(grid row/col in the original convention, OpenCV pixel position, board mm, quality) and "
        "the decoded marker IDs. Several images run on all cores. An unreadable image is reported "
        "in its own line (ok: false); the exit code is 2 only if no image could be read. A board seen "
        "mirrored is still read (\"mirrored\": true, and a note on stderr); --unmirror flips the images first.",
        example="workbench detect photos/*.png --marker markers/m228.json --json\n"
        "workbench detect test1.png --marker output.mat --scale-unit in --draw overlays/\n"
        "workbench detect webcam.png --marker markers/m228.json --unmirror",
        func=run)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (grey or colour, 8 or 16 bit)")
    p.add_argument("--marker", required=True, metavar="LAYOUT", help="layout .json or original .mat pattern")
    p.add_argument("--square-mm", type=float, help="printed square size for a .mat pattern (mm)")
    p.add_argument("--scale-unit", choices=("in", "cm"), help="unit of a .mat pattern's scale field")
    p.add_argument("--json", action="store_true", help="one JSON object per line and image")
    p.add_argument("--draw", type=output_option("--draw", output_folder), metavar="OUTDIR", help="write an overlay PNG per image into OUTDIR")
    p.add_argument("--force", action="store_true", help="overwrite existing overlay PNGs")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: one per core)")
    p.add_argument("--unmirror", action="store_true",
                   help="flip each image left-right before detection (a camera or app that mirrors "
                   "its picture); points are then positions in the flipped image")


def run(args) -> int:
    import cv2

    from workbench.caltag.detect import MIRRORED_FIX
    from workbench.caltag.files import FileJob, detect_file
    from workbench.caltag.matfile import load_marker
    from workbench.errors import UserError
    from workbench.fileio import check_output_path
    from workbench.parallel import imap_ordered

    layout = load_marker(args.marker, square_mm=args.square_mm, scale_unit=args.scale_unit)
    # frames run in parallel processes; OpenCV's own thread pool would only oversubscribe the
    # cores (it costs ~40 % more CPU per frame, benchmarks/bench_detect_speed.py)
    cv2.setNumThreads(1)
    draw: list[str | None] = [None] * len(args.images)
    if args.draw:
        paths = overlay_paths(args.images, Path(args.draw))
        for path in paths:
            check_output_path(path, args.force)
        draw = list(paths)
    jobs = [FileJob(str(p), layout, None, d, args.force, args.unmirror) for p, d in zip(args.images, draw)]
    bar = Progress(len(jobs), "detect")
    n_read = 0
    for result in imap_ordered(detect_file, jobs, workers=args.workers, progress=bar.callback):
        if result.write_error:  # a full disk: stop at the first overlay that cannot be written
            raise UserError(result.write_error)
        obj = result.json
        n_read += result.readable
        if not result.readable:
            print(f"workbench: error: {obj['error']}", file=sys.stderr)
        if obj.get("mirrored"):
            print(f"workbench: note: {obj['image']}: the marker is seen mirrored; its points carry their "
                  f"true (row, col); for a pose {MIRRORED_FIX}", file=sys.stderr)
        if args.json:
            print_json(obj)
        elif obj["ok"]:
            print(f"{obj['image']}: {len(obj['points'])} points, {len(obj['ids'])} IDs decoded")
        elif result.readable:
            print(f"{obj['image']}: {obj['error'] or 'no marker found'}")
    bar.close()
    return 0 if n_read else 2


def overlay_paths(images: list[str], out_dir: Path) -> list[str]:
    """``OUTDIR/STEM_detect.png`` per image; images whose stems clash (``a/x.png``,
    ``b/x.png``) get their position in the argument list appended, so none is lost."""
    stems = [Path(p).stem for p in images]
    clash = {s for s in stems if stems.count(s) > 1}
    return [str(out_dir / (f"{s}_{i}_detect.png" if s in clash else f"{s}_detect.png"))
            for i, s in enumerate(stems)]
