"""``workbench marker create|fit|import-mat|export-mat|info``: CALTag marker design and files.

Only the layout module (numpy) is imported to build these parsers; the PDF
writer, OpenCV and scipy are imported by the commands that use them, so that
``workbench marker info`` starts fast (benchmarks/bench_cli_startup.py).
"""

from __future__ import annotations

import math

from workbench.caltag.layout import LAYOUT_KINDS, create_layout, save_layout
from workbench.cli import marker_measured
from workbench.cli.common import HelpFormatter, Progress, add_command, output_file, output_option, print_json
from workbench.errors import UserError
from workbench.printing.fit import (DEFAULT_MIN_PX_PER_DOT, DEPTH_HEADROOM, MIN_DOT_MM_NO_CAMERA, fit_candidates,
                                    recommended_layout)

SCALE_UNITS = ("in", "cm", "mm")  # workbench.caltag.matfile.MM_PER_UNIT (tests check they agree)


def register(sub) -> None:
    group = sub.add_parser("marker", help="design, print and convert CALTag markers",
                           description="CALTag markers: printable PDFs at exact scale, sizing to the "
                           "manipulator, and the original generator's .mat files.",
                           epilog="example:\n  workbench marker create --rows 4 --cols 4 --square-mm 45.6 "
                           "--out markers/m228", formatter_class=HelpFormatter)
    cmds = group.add_subparsers(dest="marker_command", metavar="SUBCOMMAND")

    p = add_command(cmds, "create", help="write a printable marker PDF and its layout JSON", func=cmd_create,
                    description="Make a CALTag pattern of R x C markers: PREFIX.pdf (vector, exact scale, "
                    "tiled when larger than the page) and PREFIX.json (the layout file detection needs).",
                    example="workbench marker create --rows 4 --cols 4 --square-mm 45.6 --out markers/m228 --page a3")
    p.add_argument("--rows", type=int, required=True, help="markers per column (>= 1)")
    p.add_argument("--cols", type=int, required=True, help="markers per row (>= 1)")
    p.add_argument("--square-mm", type=float, required=True, help="printed square (marker) size, mm")
    _add_code_options(p)
    _add_output_options(p)

    p = add_command(cmds, "fit", help="candidate markers for a manipulator width (and a camera)", func=cmd_fit,
                    description="List n x n CALTag markers (2..6) whose cut plate (pattern plus quiet zone) fits the "
                    "manipulator width minus the margin on each side (and one sheet of --page when given), with "
                    "code dot size and saddle points; with --camera and --max-depth-m also pixels per code dot at "
                    "that depth, the predicted maximum decode depth (fx * dot_mm / P) and the predicted error "
                    "budget there (corners, camera from the file's calibration covariance, print; the model of "
                    f"`study marker-size`). Recommends the grid with the most saddle points that still "
                    f"decodes at the depth x {DEPTH_HEADROOM:g} (tilt headroom), or without a camera whose "
                    f"dots are >= {MIN_DOT_MM_NO_CAMERA:g} mm.",
                    example="workbench marker fit --manipulator-width-mm 228\n"
                    "workbench marker fit --manipulator-width-mm 300 --margin-mm 20 \\\n"
                    "    --camera calib_data/paper-2021.yaml --max-depth-m 11 --out markers/m300")
    p.add_argument("--manipulator-width-mm", type=float, required=True, help="width of the stick/boom face, mm")
    p.add_argument("--margin-mm", type=float, default=0.0, help="free space kept on each side, mm (default 0)")
    p.add_argument("--camera", help="camera YAML (from `workbench calibrate` or `camera from-values`)")
    p.add_argument("--max-depth-m", type=float, help="farthest camera-to-marker depth that must work, m")
    p.add_argument("--min-px-per-dot", type=float, default=DEFAULT_MIN_PX_PER_DOT,
                   help=f"pixels per code dot the detector needs (default {DEFAULT_MIN_PX_PER_DOT:g})")
    p.add_argument("--layout", choices=LAYOUT_KINDS, default="checker", help="layout kind (default checker)")
    p.add_argument("--out", type=output_file, help="write the recommended marker as OUT.pdf and OUT.json")
    p.add_argument("--page", help="sheet the cut plate must fit on one of: a4, a3, letter or WxHmm; with --out also "
                   "the PDF's page (default: any size, the PDF on a4, tiled when larger)")
    p.add_argument("--force", action="store_true", help="with --out: overwrite existing files")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add_command(cmds, "import-mat", help="convert an original CALTag .mat pattern to a layout JSON",
                    func=cmd_import_mat,
                    description="Read a pattern file of the original MATLAB generator. Its scale field is in "
                    "the unit it was printed with, so give the square size or that unit.",
                    example="workbench marker import-mat output.mat --scale-unit in --out markers/output.json")
    p.add_argument("mat", help="original .mat pattern file")
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--square-mm", type=float, help="printed square size, mm")
    size.add_argument("--scale-unit", choices=("in", "cm"), help="unit of the file's scale field")
    p.add_argument("--out", type=output_file, required=True, help="layout JSON to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")

    p = add_command(cmds, "export-mat", help="write a layout as an original CALTag .mat pattern",
                    func=cmd_export_mat,
                    description="Write the fields of the original generator (CODE, ID, scale, layout, ...); "
                    "scale is the square size in --scale-unit (default in, as the original).",
                    example="workbench marker export-mat markers/caltag-4x4-228mm.json m228.mat")
    p.add_argument("layout", help="layout JSON")
    p.add_argument("out", type=output_option("export-mat OUT"), help=".mat file to write")
    p.add_argument("--scale-unit", choices=SCALE_UNITS, default="in", help="unit of scale (default in)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")

    p = add_command(cmds, "info", help="show a layout JSON or .mat pattern", func=cmd_info,
                    description="Grid, sizes, saddle points, code options and IDs of a marker. A .mat file "
                    "without --square-mm is read with its scale in inches (the original's default).",
                    example="workbench marker info markers/caltag-4x4-228mm.json --json")
    p.add_argument("marker", help="layout .json or original .mat")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--square-mm", type=float, help=".mat only: printed square size, mm")
    size.add_argument("--scale-unit", choices=("in", "cm"), help=".mat only: unit of the scale field")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    marker_measured.register(cmds)


def _add_code_options(p) -> None:
    p.add_argument("--layout", choices=LAYOUT_KINDS, default="checker", help="layout kind (default checker)")
    p.add_argument("--bits", type=int, default=16, help="code bits, a square: 9, 16, 25, 36 (default 16)")
    p.add_argument("--crc-bits", type=int, default=6, help="CRC bits (default 6)")
    p.add_argument("--min-hamming", type=int, default=2, help="minimum Hamming distance to rotations (default 2)")
    p.add_argument("--offset", type=int, default=0, help="first code-set position, for distinct markers (default 0)")


def _add_output_options(p) -> None:
    p.add_argument("--out", type=output_file, required=True, help="file prefix: writes PREFIX.pdf and PREFIX.json")
    p.add_argument("--page", default="a4", help="a4, a3, letter or WxHmm, e.g. 600x900mm (default a4)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--json", action="store_true", help="print the written files as JSON")


def describe_layout(layout) -> dict:
    """Summary of a layout for `marker info` and `marker create --json`."""
    spec = layout.spec
    return {"kind": layout.kind, "rows": layout.rows, "cols": layout.cols, "square_mm": layout.square_mm,
            "dot_mm": layout.dot_mm, "width_mm": layout.width_mm, "height_mm": layout.height_mm,
            "saddle_points": layout.n_points, "markers": layout.rows * layout.cols,
            "code": {"bits": spec.bits, "crc_bits": spec.crc_bits, "min_hamming": spec.min_hamming,
                     "offset": layout.offset},
            "id_min": int(layout.ids.min()), "id_max": int(layout.ids.max()),
            "ids_top_row_first": layout.ids[::-1].tolist()}


def _print_written(pdf, json_path, plan, layout, as_json: bool) -> None:
    if as_json:
        print_json({"pdf": str(pdf), "layout": str(json_path), "pages": plan.n_pages,
                    "page_mm": list(plan.page_mm), "landscape": plan.landscape, "turned": plan.turned,
                    "tiles": [plan.tiles_y, plan.tiles_x], "sheets_reason": plan.reason,
                    "marker": describe_layout(layout)})
        return
    sheets = (f"{plan.n_pages} sheets ({plan.tiles_y} x {plan.tiles_x}, overlap {plan.overlap_mm:g} mm)"
              if plan.tiled else "1 sheet")
    orient = "landscape" if plan.landscape else "portrait"
    print(f"wrote {pdf} ({sheets}, {plan.page_mm[0]:g} x {plan.page_mm[1]:g} mm {orient})")
    print(f"  {sheets}: {plan.reason}")
    print(f"wrote {json_path}")
    print(f"pattern {layout.width_mm:.1f} x {layout.height_mm:.1f} mm; print at 100 % and check both 100 mm bars")


def cmd_create(args) -> int:
    from workbench.printing.pdf import write_marker

    layout = create_layout(args.rows, args.cols, args.square_mm, kind=args.layout, bits=args.bits,
                           crc_bits=args.crc_bits, min_hamming=args.min_hamming, offset=args.offset)
    bar = Progress(1, "pdf")
    try:
        pdf, json_path, plan = write_marker(layout, args.out, args.page, force=args.force, progress=bar.callback)
    finally:
        bar.close()
    _print_written(pdf, json_path, plan, layout, args.json)
    return 0


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _fmt_range_m(value: float | None) -> str:
    """A predicted range, 2 decimals, rounded down: 13.746 m is not shown as the 13.75 m it misses."""
    return "-" if value is None else f"{math.floor(value * 100) / 100:.2f}"


def cmd_fit(args) -> int:
    from workbench.camera import load_camera
    from workbench.printing.pdf import write_marker

    camera = load_camera(args.camera) if args.camera else None
    result = fit_candidates(args.manipulator_width_mm, args.margin_mm, camera=camera,
                            max_depth_m=args.max_depth_m, min_px_per_dot=args.min_px_per_dot, kind=args.layout,
                            page=args.page)
    written = None
    if args.out:
        layout = recommended_layout(result)
        written = write_marker(layout, args.out, args.page or "a4", force=args.force)
    if args.json:
        out = result.to_dict()
        if written:
            out["written"] = {"pdf": str(written[0]), "layout": str(written[1]), "pages": written[2].n_pages}
        print_json(out)
        return 0
    usable = result.manipulator_width_mm - 2 * result.margin_mm
    print(f"manipulator {result.manipulator_width_mm:g} mm, margin {result.margin_mm:g} mm each side: "
          f"cut plate width <= {usable:g} mm" + (f", on one {args.page} sheet" if args.page else ""))
    if camera is not None:
        print(f"camera {args.camera}: fx {camera.fx:.1f} px; depth {args.max_depth_m:g} m; "
              f"decode needs {result.min_px_per_dot:g} px per dot; sigma: predicted error budget at that depth")
    head = f"{'grid':>6} {'square mm':>10} {'dot mm':>7} {'width mm':>9} {'plate mm':>9} {'points':>7}"
    if camera is not None:
        head += f" {'px/dot@D':>9} {'max depth m':>12} {'sigma depth mm':>15} {'sigma pitch deg':>16}"
    print(head)
    for c in result.candidates:
        mark = " <- recommended" if c == result.recommended else ""
        line = (f"{c.rows:>3} x{c.cols:<2} {c.square_mm:>10.1f} {c.dot_mm:>7.3f} {c.pattern_width_mm:>9.1f} "
                f"{c.plate_width_mm:>9.1f} {c.n_points:>7}")
        if camera is not None:
            s = (c.predicted or {}).get("sigma", {})
            line += (f" {_fmt(c.px_per_dot, '.2f'):>9} {_fmt_range_m(c.max_decode_depth_m):>12}"
                     f" {_fmt(s.get('depth_mm'), '.1f'):>15} {_fmt(s.get('pitch_deg'), '.2f'):>16}")
        print(line + mark)
    print(f"recommended {result.reason}")
    if result.camera_note:
        print(f"note: {result.camera_note}")
    if written:
        print(f"wrote {written[0]} and {written[1]}")
    return 0


def cmd_import_mat(args) -> int:
    from workbench.caltag.matfile import import_mat

    layout = import_mat(args.mat, square_mm=args.square_mm, scale_unit=args.scale_unit)
    path = save_layout(layout, args.out, args.force)
    print(f"wrote {path}: {layout.kind} {layout.rows} x {layout.cols}, square {layout.square_mm:g} mm")
    return 0


def cmd_export_mat(args) -> int:
    from workbench.caltag.matfile import MM_PER_UNIT, export_mat, load_marker

    if not str(args.layout).lower().endswith(".json"):
        raise UserError(f"{args.layout}: pass a layout .json (from `workbench marker create`)")
    if not str(args.out).lower().endswith(".mat"):
        raise UserError(f"{args.out}: the output must end in .mat")
    layout = load_marker(args.layout)
    path = export_mat(layout, args.out, scale_unit=args.scale_unit, force=args.force)
    print(f"wrote {path} (scale {layout.square_mm / MM_PER_UNIT[args.scale_unit]:g} {args.scale_unit})")
    return 0


def cmd_info(args) -> int:
    from workbench.caltag.matfile import load_marker

    is_mat = str(args.marker).lower().endswith(".mat")
    if not is_mat and (args.square_mm is not None or args.scale_unit is not None):
        raise UserError(f"{args.marker}: --square-mm and --scale-unit apply to .mat files only")
    unit = args.scale_unit or ("in" if is_mat and args.square_mm is None else None)
    layout = load_marker(args.marker, square_mm=args.square_mm, scale_unit=unit)
    info = describe_layout(layout)
    info["file"] = str(args.marker)
    if is_mat and args.square_mm is None:
        info["square_mm_from"] = f"file's scale field, read in {unit}"
    if args.json:
        print_json(info)
        return 0
    spec = info["code"]
    print(f"{args.marker}: CALTag {layout.kind} layout, {layout.rows} x {layout.cols} markers")
    print(f"  square {layout.square_mm:g} mm, code dot {layout.dot_mm:.4g} mm, pattern "
          f"{layout.width_mm:.1f} x {layout.height_mm:.1f} mm"
          + (f" (square from the {info['square_mm_from']})" if "square_mm_from" in info else ""))
    print(f"  saddle points {layout.rows + 1} x {layout.cols + 1} = {layout.n_points}")
    print(f"  codes {spec['bits']} bits, {spec['crc_bits']} CRC bits, min Hamming {spec['min_hamming']}, "
          f"offset {spec['offset']}; IDs {info['id_min']}-{info['id_max']}")
    print("  IDs as printed (top row first):")
    for row in info["ids_top_row_first"]:
        print("    " + " ".join(f"{i:>4}" for i in row))
    return 0
