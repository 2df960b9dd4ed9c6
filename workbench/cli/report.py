"""``workbench report``, ``workbench study marker-size`` and ``workbench demo``:
parse, call the core (analysis, reports, study, demo), print."""

from __future__ import annotations

import math

from workbench import defaults
from workbench.cli.common import Progress, add_command, add_group, output_file, output_folder, print_json


def register(sub) -> None:
    p = add_command(sub, "report", help="site-acceptance PDF of a session that has been run",
                    description="Analyse a run session (Eq. 4/5 errors, per-configuration statistics, "
                    "maximum detectable depth, acceptance thresholds) and write the acceptance PDF with "
                    "acceptance.json, configurations.csv and every figure as PNG beside it (--out NAME.pdf: NAME.json, "
                    "NAME-configurations.csv, NAME-fig-*.png). A run that is "
                    "incomplete, or whose frames, camera, marker or ground truth changed since, is refused "
                    "(INCOMPLETE, listing what is missing) unless --allow-incomplete; that report says "
                    "INCOMPLETE on every page and never PASS.",
                    example="workbench report sessions/yard-1 --thresholds site.toml --out yard-1.pdf\n"
                    "workbench report sessions/yard-1 --allow-incomplete --force",
                    func=cmd_report)
    p.add_argument("session", help="session folder (session.toml, ground_truth.csv, results.csv)")
    p.add_argument("--out", type=output_file, help="report PDF (default SESSION/report/acceptance.pdf)")
    p.add_argument("--thresholds", help="TOML or JSON file of acceptance thresholds (see docs/reports.md)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="report on an incomplete or stale run, marked INCOMPLETE on every page")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")

    group = add_group(sub, "study", help="design studies (marker size)",
                      description="Simulated design studies.",
                      example="workbench study marker-size --camera calib_data/paper-2021.yaml "
                      "--manipulator-width-mm 300",
                      dest="study_command", metavar="STUDY")
    s = add_command(group, "marker-size", help="compare marker sizes and grids (and AprilTag, ChArUco)",
                    description="Simulate range and accuracy sweeps for each candidate marker with the scene "
                    "renderer and the real detector and pose pipeline; write a table, a plot and a PDF and "
                    "recommend the marker that meets the required depth with the best accuracy.",
                    example="workbench study marker-size --camera camera.yaml --manipulator-width-mm 300 "
                    "--sizes-mm 150,228,300 --grids 3x3,4x4", func=cmd_study)
    s.add_argument("--camera", help="camera file (default: the paper's camera)")
    s.add_argument("--manipulator-width-mm", type=float, default=300.0,
                   help="widest cut plate (pattern plus quiet zone) that fits the manipulator, mm (default 300)")
    s.add_argument("--sizes-mm", default="150,228,300", help="outer marker sizes, mm (default 150,228,300)")
    s.add_argument("--grids", default="2x2,3x3,4x4,5x5,6x6",
                   help="CALTag grids ROWSxCOLS (default 2x2,3x3,4x4,5x5,6x6: those `marker fit` proposes)")
    s.add_argument("--page", help="a CALTag's cut plate must also fit one sheet of this page (a4, a3, letter, WxHmm)")
    s.add_argument("--required-depth-mm", type=float, default=defaults.REQUIRED_DEPTH_MM,
                   help=f"working depth to meet (default {defaults.REQUIRED_DEPTH_MM:g})")
    s.add_argument("--frames", type=int, default=None, help="frames per sweep point (default 1, 3 with --full)")
    s.add_argument("--full", action="store_true", help="denser sweeps and more frames (tens of minutes)")
    s.add_argument("--no-references", action="store_true", help="skip the AprilTag and ChArUco references")
    s.add_argument("--out", type=output_folder, default="reports/marker-size", help="output folder (default reports/marker-size)")
    s.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    s.add_argument("--force", action="store_true", help="overwrite existing study files")
    s.add_argument("--json", action="store_true", help="print the result as one JSON line")

    d = add_command(sub, "demo", help="the whole pipeline on the built-in default marker",
                    description="Default marker PDF -> the paper's camera -> simulated paper-2021 session (posed "
                    "with a camera calibrated from simulated yard views, as a real yard would be) -> run -> "
                    "acceptance report, all into one folder; prints the paths and headline figures.",
                    example="workbench demo --frames-per-config 4 --out reports/demo --force", func=cmd_demo)
    d.add_argument("--frames-per-config", type=int, default=None, help="frames per configuration (default 3; the full benchmark uses 5)")
    d.add_argument("--out", type=output_folder, default="reports/demo", help="output folder (default reports/demo)")
    d.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    d.add_argument("--calibrate-views", type=int, default=None, metavar="N",
                   help="calibrate the camera from N simulated yard views first and pose with it (default 10; "
                   "0: the true camera)")
    d.add_argument("--force", action="store_true", help="replace an earlier demo in the folder")
    d.add_argument("--json", action="store_true", help="print the result as one JSON line")


def _num(v: float) -> str:
    return "–" if not math.isfinite(v) else (f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}")


def _print_analysis(analysis, files) -> None:
    print(f"report:   {files.pdf}")
    print(f"summary:  {files.acceptance_json}")
    print(f"table:    {files.configurations_csv}")
    print(f"figures:  {files.figures_pattern}")
    from workbench.analysis.advice import max_depth_words

    for m in analysis.max_depths:
        label = "all" if not math.isfinite(m.pitch_group_deg) else f"{m.pitch_group_deg:g} deg"
        print(f"max detectable depth at pitch {label}: "
              + max_depth_words(m.depth_mm, m.beyond_tested, m.reason, m.first_failing_depth_mm))
    from workbench.analysis.advice import working_range_text

    print(f"accuracy figures: {working_range_text(analysis.thresholds.required_depth_mm)}")
    for c in analysis.criteria:
        sign = "+" if math.isfinite(c.margin) and c.margin >= 0 else ""
        print(f"  {'PASS' if c.passed else 'FAIL'}  {c.name}: {_num(c.measured)} {c.unit} "
              f"(required {c.comparison} {c.threshold:g}, margin {sign}{_num(c.margin)})")
    print(f"overall: {analysis.verdict}")
    if analysis.incomplete:
        print(analysis.incomplete_note())


def cmd_report(args) -> int:
    from workbench.sessions.rig_run import session_rig_file

    if session_rig_file(args.session):
        from workbench.cli.rig import cmd_report as cmd_rig_report
        return cmd_rig_report(args)
    from workbench.reports.acceptance import write_session_report

    bar = Progress(4, "report")
    try:
        analysis, files = write_session_report(args.session, args.out, args.thresholds, args.force, bar.callback,
                                               allow_incomplete=args.allow_incomplete)
    finally:
        bar.close()
    if args.json:
        summary = analysis.summary()
        summary["files"] = files.to_dict()
        print_json(summary)
    else:
        _print_analysis(analysis, files)
    return 0


def cmd_study(args) -> int:
    from workbench.study import StudyOptions, parse_grids, parse_sizes, run_marker_size_study

    opts = StudyOptions(sizes_mm=parse_sizes(args.sizes_mm), grids=parse_grids(args.grids),
                        manipulator_width_mm=args.manipulator_width_mm, required_depth_mm=args.required_depth_mm,
                        references=not args.no_references, full=args.full, frames=args.frames, page=args.page)
    bar = Progress(1, "study")
    result = run_marker_size_study(opts, camera_file=args.camera, out_dir=args.out, force=args.force,
                                   workers=args.workers, progress=bar.callback)
    bar.close()
    if args.json:
        print_json(result.to_dict())
        return 0
    print(result.table_text())
    for key, path in result.files.items():
        print(f"{key}: {path}")
    print(result.recommendation_text())
    return 0


def cmd_demo(args) -> int:
    from workbench.demo import DEFAULT_CALIBRATE_VIEWS, run_demo

    bar = Progress(1, "demo")
    views = DEFAULT_CALIBRATE_VIEWS if args.calibrate_views is None else args.calibrate_views
    result = run_demo(args.out, frames_per_config=args.frames_per_config, force=args.force, calibrate_views=views,
                      workers=args.workers, progress=bar.callback, log=None if args.json else print)
    bar.close()
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.headline_text())
    return 0
