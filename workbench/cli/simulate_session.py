"""``workbench simulate session``: render a synthetic session with known truth."""

from __future__ import annotations

from workbench.cli.common import Progress, add_command, output_folder, print_json
from workbench.errors import UserError


def register(sub) -> None:
    p = add_command(
        sub, "session", help="render a synthetic session (frames + ground truth)",
        description="Render a session folder that `workbench run` reads: session.toml, camera.yaml, "
        "marker.json, frames/*.png and ground_truth.csv. Preset paper-2021: the paper's camera and "
        "228 mm 4 x 4 marker; parts depth (1963-7558 mm, 12 steps, pitch 0 and 45 deg), pitch "
        "(0-60 deg at 4 m) and range (2-16 m, pitch 0 and 45 deg). Preset smoke: 3 configurations. "
        "Preset excavator-rig: the excavator twin (boom, stick, bucket, cab; a 228 mm marker on each) driven "
        "through a joint trajectory, tripod stations as parts d08, d11, d15 (default d08), "
        "--frames-per-config frames each (default 60); --camera cab fixes the camera on the cab instead (it slews "
        "with it; markers on brackets turned toward it, no cab marker, the camera's mount in rig.toml); "
        "see docs/rig.md. "
        "Noise: the detector benchmark's (blur 0.6 px, noise 1.2 %, JPEG 90, clutter). With --calibrate-views N "
        "the yard is simulated first: N views of the marker rendered, found and calibrated, and the session is "
        "posed with that estimated camera (camera.yaml, with its calibration covariance; camera_true.yaml "
        "rendered the frames), as a real yard would be.",
        example="workbench simulate session --preset paper-2021 --out sessions/paper --parts depth\n"
        "workbench simulate session --preset paper-2021 --out sessions/yard --calibrate-views 10\n"
        "workbench simulate session --preset excavator-rig --out sessions/rig-cal --seed 1\n"
        "workbench simulate session --preset excavator-rig --camera cab --out sessions/cab-cal --seed 1\n"
        "workbench simulate session --spec my_setup.toml --out sessions/custom --seed 3",
        func=run)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", default=None, help="paper-2021 (default), smoke or excavator-rig")
    src.add_argument("--spec", metavar="SETUP.toml", help="a set-up file (docs/sessions.md)")
    p.add_argument("--out", type=output_folder, required=True, metavar="SESSION", help="session folder to write")
    p.add_argument("--frames-per-config", type=int, help="frames per configuration (default 5; smoke 2)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--parts", help="paper-2021 parts, comma separated: depth,pitch,range")
    p.add_argument("--camera", choices=("tripod", "cab"), default=None,
                   help="excavator-rig: the camera on a tripod (default) or fixed on the cab")
    p.add_argument("--calibrate-views", type=int, default=0, metavar="N",
                   help="calibrate the camera from N simulated yard views first and pose with it (default 0: "
                   "the true camera, exact)")
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="replace an existing session")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")


def run(args) -> int:
    from workbench.simulate.presets import load_spec, preset
    from workbench.simulate.rig_session import RIG_PRESET
    from workbench.simulate.session import simulate_session

    if args.preset == RIG_PRESET:
        return run_rig(args)
    if args.camera is not None:
        raise UserError(f"--camera is an option of --preset {RIG_PRESET}; leave it out")

    parts = [s.strip() for s in args.parts.split(",") if s.strip()] if args.parts is not None else None
    if parts == []:  # `--parts ''` rendered the whole preset (issue 10)
        raise UserError(f"--parts {args.parts!r} names no part; choose from depth,pitch,range")
    spec = load_spec(args.spec) if args.spec else preset(args.preset or "paper-2021", parts)
    fpc = spec.frames_per_config if args.frames_per_config is None else args.frames_per_config
    if fpc < 1:
        raise UserError(f"--frames-per-config must be at least 1 (got {fpc}); pass a positive count")
    if args.calibrate_views and not 3 <= args.calibrate_views <= 500:
        raise UserError(f"--calibrate-views must be 0 (the true camera) or 3 to 500 (got {args.calibrate_views})")
    bar = Progress(len(spec.configs) * fpc, "render")
    try:
        out = simulate_session(spec, args.out, frames_per_config=fpc, seed=args.seed, force=args.force,
                               workers=args.workers, progress=bar.callback, calibrate_views=args.calibrate_views)
    finally:
        bar.close()
    n = len(spec.configs) * fpc
    if args.json:
        print_json({"session": str(out), "configs": len(spec.configs), "frames": n, "seed": args.seed})
    else:
        print(f"wrote {out}: {len(spec.configs)} configurations x {fpc} frames = {n} frames; "
              f"next: workbench run {out}")
    return 0


def run_rig(args) -> int:
    """``simulate session --preset excavator-rig``."""
    from workbench.simulate.rig_session import rig_preset, simulate_rig_session

    parts = [s.strip() for s in args.parts.split(",") if s.strip()] if args.parts else None
    spec = rig_preset(parts, args.frames_per_config, args.camera or "tripod")
    n = len(spec.stations) * spec.frames_per_station
    bar = Progress(n, "render")
    try:
        out = simulate_rig_session(spec, args.out, seed=args.seed, force=args.force, workers=args.workers,
                                   progress=bar.callback)
    finally:
        bar.close()
    if args.json:
        print_json({"session": str(out), "camera": spec.camera_mount, "stations": list(spec.stations), "frames": n,
                    "seed": args.seed})
    else:
        where = "camera on the cab" if spec.camera_mount == "cab" else f"{len(spec.stations)} stations"
        print(f"wrote {out}: {where} x {spec.frames_per_station} frames = {n} frames; next: "
              f"workbench rig calibrate {out}/rig.toml --session {out} --force, then workbench run {out}")
    return 0

