"""``workbench marker measured``: record what the user measured on the printed marker."""

from __future__ import annotations

from workbench.cli.common import add_command, print_json

NOMINAL_BAR_MM = 100.0   # the scale bar every marker PDF prints (workbench.printing.pdf.SCALE_BAR_MM)
EXAMPLE_DEPTHS_MM = (2000.0, 5000.0, 10000.0)


def register(cmds) -> None:
    p = add_command(
        cmds, "measured", help="record the printed marker's measured scale and flatness in its layout",
        description="Measure the printed sheet before mounting it: the 100 mm scale bar along the "
        "pattern's x (left to right) and, with the ruler laid up the page, 100 mm along y; the plate's "
        "flatness once mounted (peak to valley). The layout JSON keeps the numbers; pose then corrects "
        "the board to the printed scale and carries its uncertainty (the ruler's reading) as the print "
        "term of every sigma. A longer measured length (--nominal-mm, e.g. the pattern's width) gives a "
        "smaller uncertainty.",
        example="workbench marker measured markers/m228.json --bar-mm 99.8 --bar-y-mm 100.1 --flatness-mm 0.5\n"
        "workbench marker measured markers/m228.json --bar-mm 228.3 --nominal-mm 228 --read-mm 0.5 --force",
        func=cmd_measured)
    p.add_argument("layout", metavar="LAYOUT.json", help="layout file of the printed marker")
    p.add_argument("--bar-mm", type=float, required=True, help="measured length of the x scale bar, mm")
    p.add_argument("--bar-y-mm", type=float, help="measured length of the same nominal length along y, mm "
                   "(default: not measured, y scale taken equal to x)")
    p.add_argument("--nominal-mm", type=float, default=NOMINAL_BAR_MM,
                   help=f"printed (nominal) length that was measured, mm (default {NOMINAL_BAR_MM:g}: the scale bar)")
    p.add_argument("--read-mm", type=float, default=0.5, help="ruler resolution, mm (default 0.5)")
    p.add_argument("--flatness-mm", type=float, help="flatness of the mounted plate, peak to valley, mm")
    p.add_argument("--force", action="store_true", help="replace a measurement already recorded")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def cmd_measured(args) -> int:
    from workbench.caltag.layout import PrintMeasurement
    from workbench.pose.printed import depth_effect_mm, print_model, record_measurement

    m = PrintMeasurement(args.bar_mm, args.bar_y_mm, args.nominal_mm, args.read_mm, args.flatness_mm)
    layout = record_measurement(args.layout, m, force=args.force)
    printed = print_model(layout)
    effects = {f"{d / 1000:g} m": depth_effect_mm(printed, d) for d in EXAMPLE_DEPTHS_MM}
    if args.json:
        sx, sy = printed.sigma_scale
        print_json({"layout": args.layout, "measured": layout.measured.to_dict() if layout.measured else None,
                    "scale_x": printed.scale_x, "scale_y": printed.scale_y, "sigma_scale_x": sx,
                    "sigma_scale_y": sy, "depth_mm": {k: {"correction": c, "sigma": s} for k, (c, s) in effects.items()},
                    "note": printed.note})
        return 0
    print(f"wrote the measurement into {args.layout}: {printed.note}")
    print("depth correction and print-term sigma: " + ", ".join(
        f"{k} {c:+.1f} ± {s:.1f} mm" for k, (c, s) in effects.items()))
    return 0
