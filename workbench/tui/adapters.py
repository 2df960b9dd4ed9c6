"""The TUI's only doorway into the core: each function calls the same library
function as the matching CLI command and turns its result into rows and
strings to show. No computation happens here beyond formatting.

Core modules are imported inside the functions so that the app starts
without loading OpenCV-heavy packages it may not need.
"""

from __future__ import annotations

from pathlib import Path


# ---- markers -------------------------------------------------------------------------
def parse_page(page: str):
    """Page size ``(w, h)`` mm of ``a4|a3|letter|WxHmm`` (UserError otherwise)."""
    from workbench.printing import pages
    return pages.parse_page(page)


def marker_paths(prefix: Path) -> tuple[Path, Path]:
    """``(PREFIX.pdf, PREFIX.json)`` as ``workbench marker create --out PREFIX`` writes them."""
    from workbench import printing
    return printing.marker_paths(prefix)


def write_marker(layout, prefix: Path, page: str, force: bool, progress=None):
    """PDF + layout JSON, both or neither: ``(pdf, json, page plan)``."""
    from workbench import printing
    return printing.write_marker(layout, prefix, page, force=force, progress=progress)


def fit_marker(width_mm: float, margin_mm: float, camera_file: str | None, max_depth_m: float | None,
               kind: str):
    """``workbench marker fit``: a FitResult (candidates, recommended, reason)."""
    from workbench.printing import fit_candidates
    from workbench.camera import load_camera
    camera = load_camera(camera_file) if camera_file else None
    return fit_candidates(width_mm, margin_mm, camera=camera, max_depth_m=max_depth_m, kind=kind)


# ---- calibration ---------------------------------------------------------------------
def parse_target(spec: str):
    from workbench import targets
    return targets.parse_target(spec)


def calibrate(images: list[str], spec: str, options: dict, progress=None, cancel=None):
    """Detection (both cores) + Zhang + diagnostics, as ``workbench calibrate``;
    ``options``: the CalibrationOptions flags, ``guess`` a camera file or None."""
    from workbench.calibration import CalibrationOptions, calibrate_images
    from workbench.camera import load_camera
    guess = options.get("guess")
    chosen = {k: v for k, v in options.items() if k != "guess"}
    opts = CalibrationOptions(**chosen, guess=load_camera(guess) if guess else None)
    return calibrate_images(images, spec, opts, progress=progress, cancel=cancel)


def calibration_view(result) -> dict:
    """What the Calibration tab shows of a ``CalibrationResult``."""
    s = result.summary()
    cv = s["cross_validation_px"]
    cam = result.camera
    lines = [f"{s['verdict']}: " + "; ".join(s["reasons"]),
             f"{cam.describe_model()}: RMS {s['rms_px']:.4f} px from {s['views_used']} views "
             f"({cam.width}x{cam.height} px); "
             f"coverage {s['coverage']:.0%}; projection uncertainty max {result.uncertainty['max_px']:.3f} px",
             "cross-validation: " + (f"max {cv['max']:.3f} px, RMS {cv['rms']:.3f} px" if cv["max"] is not None
                                     else "too few views to split"),
             result.covariance_scale_text()]
    if result.dropped:
        lines.append("dropped: " + ", ".join(f"{Path(n).name} ({e:.3f} px)" for n, e in result.dropped))
    if result.missing:
        lines.append("target not found: " + ", ".join(Path(n).name for n in result.missing))
    params = [(name, value, result.std.get(name)) for name, value in cam.params().items()]
    dropped = {n: e for n, e in result.dropped}
    views: list[tuple] = [(Path(v.name).name, float(e), len(v.image_px), "used")
             for v, e in zip(result.views, result.fit.per_view_rms_px)]
    views += [(Path(n).name, e, "", "dropped") for n, e in dropped.items()]
    views += [(Path(n).name, "", "", "no target") for n in result.missing]
    advice = "\n".join(f"- {line}" for line in result.recommendations + result.next_views) or "- no figure is poor"
    return {"summary": "\n".join(lines), "params": params, "views": views,
            "advice": "Recommendations:\n" + advice,
            "log": f"RMS {s['rms_px']:.4f} px from {s['views_used']} views, {len(result.dropped)} dropped"}


def save_calibration(result, path: Path, force: bool) -> Path:
    from workbench.camera import save_camera
    redo = result.redo_error(path)  # the CLI's rule: a REDO calibration writes no camera file
    if redo is not None:
        raise redo
    return save_camera(result.camera, path, force=force)


def write_calibration_report(result, path: Path, force: bool) -> Path:
    from workbench.reports.calibration import build_calibration_report
    return build_calibration_report(result, path, force=force)


# ---- sessions ------------------------------------------------------------------------
LIVE_COLUMNS = ["frame", "image", "ok", "pts", "depth mm", "pitch °", "roll °", "yaw °", "rms px"]


def live_cells(row: dict) -> list:
    """A results row (``workbench.sessions.results`` schema) as live-table cells."""
    return [row.get("frame"), Path(str(row.get("image", ""))).name, "yes" if row.get("ok") else "no",
            row.get("n_points"), row.get("depth_mm"), row.get("pitch_deg"), row.get("roll_deg"),
            row.get("yaw_deg"), row.get("rms_px")]


VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".mjpg", ".m4v")


def list_sessions(folder: Path) -> list[dict]:
    """The session folders (with ``session.toml``) directly inside ``folder``:
    name, frame count, frames in ``results.csv`` and a status (or the load error)."""
    from workbench.sessions.config import SESSION_FILE
    from workbench.sessions.results import read_results_csv
    from workbench.sessions.session import load_session
    from workbench.errors import UserError
    if not folder.is_dir():
        raise UserError(f"{folder}: no such folder; enter the folder that holds your sessions")
    rows = []
    for sub in sorted(p for p in folder.iterdir() if (p / SESSION_FILE).is_file()):
        row: dict = {"path": str(sub), "name": sub.name, "frames": "", "done": "", "status": ""}
        try:
            session = load_session(sub, check_size=False)
            row["name"], row["frames"] = session.config.name or sub.name, len(session.frames)
            if (sub / "results.csv").is_file():
                row["done"] = len(read_results_csv(sub / "results.csv"))
                row["status"] = "done" if row["done"] >= row["frames"] else "partial: run resumes"
            else:
                row["status"] = "not run"
        except UserError as exc:
            row["status"] = str(exc)
        rows.append(row)
    return rows


def create_session(folder: Path, camera: str, marker: str, frames: str, truth: str | None) -> Path:
    """``workbench session new``; ``frames`` is an image glob or a video file (relative to the
    folder); a ground-truth CSV is copied in as ``ground_truth.csv`` (checked when the session runs)."""
    from workbench.errors import UserError
    from workbench.fileio import write_bytes_atomic
    from workbench.sessions.session import new_session
    if not camera or not marker:
        raise UserError("a new session needs --camera CAM.yaml and --marker LAYOUT")
    video = frames if Path(frames).suffix.lower() in VIDEO_SUFFIXES else ""
    truth_bytes = None
    if truth:
        try:
            truth_bytes = Path(truth).read_bytes()
        except OSError:
            raise UserError(f"{truth}: cannot read the ground-truth file; give a CSV (see docs/sessions.md)")
    path = new_session(folder, camera, marker, images="" if video else frames, video=video,
                       truth_template=truth_bytes is None)
    if truth_bytes is not None:
        write_bytes_atomic(folder / "ground_truth.csv", truth_bytes, force=False)
    return path


def simulation_presets() -> list[str]:
    """Names accepted by ``workbench simulate session --preset``."""
    from workbench.simulate.presets import PRESET_NAMES
    return list(PRESET_NAMES)


def simulate_session(preset: str, out: Path, frames_per_config: int, seed: int, force: bool, progress=None):
    """``workbench simulate session --preset NAME --out OUT``."""
    from workbench.simulate import presets, session
    return session.simulate_session(presets.preset(preset), out, frames_per_config=frames_per_config,
                                    seed=seed, force=force, progress=progress)


def run_session(folder: Path, force: bool, progress, cancel, on_row, track: bool = True):
    """``workbench run SESSION [--no-track]``: resumable, cancellable; returns the RunResult."""
    from workbench.sessions import run
    return run.run_session(folder, force=force, progress=progress, cancel=cancel, on_row=on_row, track=track)


def run_message(outcome) -> str:
    """One line on a finished or cancelled run (a ``RunResult``) for the status bar and log."""
    s = outcome.summary
    head = (f"cancelled: {outcome.n_done}/{outcome.n_frames} frames kept in {outcome.results_path}; "
            "Run again to resume" if outcome.cancelled else
            f"{outcome.results_path}: {outcome.n_done}/{outcome.n_frames} frames ({outcome.n_new} new)")
    tail = f", {s.n_ok} with a pose"
    e = s.errors["depth_mm"]
    if e.n:
        tail += f"; depth error mean {_fmt(e.mean)} mm, max {_fmt(e.max)} mm"
    if s.acceptance.overall:
        tail += f"; acceptance {s.acceptance.overall}"
    return head + tail


# ---- reports -------------------------------------------------------------------------
def default_report_path(session: Path) -> Path:
    """Where ``workbench report SESSION`` writes by default."""
    from workbench.reports import acceptance
    return acceptance.default_report_path(session)


def report_outputs(pdf: Path) -> list[Path]:
    """Every file a report writes (PDF, acceptance.json, configurations.csv, figures)."""
    from workbench.reports.acceptance import output_paths
    files = output_paths(pdf)
    return [files.pdf, files.acceptance_json, files.configurations_csv, *files.figures.values()]


def build_report(session: Path, out: Path, thresholds_file, thresholds: dict, force: bool, progress=None,
                 allow_incomplete: bool = False):
    """``workbench report SESSION --out PDF [--thresholds FILE] [--allow-incomplete]`` plus the
    form's thresholds (applied after the file): ``(Analysis, ReportFiles)``."""
    from workbench.reports.acceptance import write_session_report
    return write_session_report(session, out, thresholds_file, force=force, progress=progress,
                                overrides=thresholds or None, allow_incomplete=allow_incomplete)


def _fmt(value, digits=2) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def report_view(outcome) -> dict:
    """What the Reports tab shows: headline figures and the acceptance table."""
    analysis, files = outcome
    s = analysis.summary()
    err = s["errors_in_range"]
    lines = [f"{s['overall']}  -  {s['detected']}/{s['frames']} frames with a pose "
             f"({s['detection_rate']:.0%}), {s['configurations']} configurations"]
    from workbench.analysis.advice import max_depth_words
    for m in analysis.max_depths:
        lines.append(f"max detectable depth at pitch {m.pitch_group_deg:g}°: "
                     + max_depth_words(m.depth_mm, m.beyond_tested, m.reason, m.first_failing_depth_mm))
    from workbench.analysis.advice import working_range_text
    p, d = err["pitch_deg"], err["depth_mm"]
    lines.append(f"{working_range_text(analysis.thresholds.required_depth_mm)}: pitch error mean "
                 f"{_fmt(p['mean'])}° max {_fmt(p['max'])}°; depth error mean {_fmt(d['mean'])} mm "
                 f"max {_fmt(d['max'])} mm")
    rows = [(c.name, _fmt(c.measured, 3), f"{c.comparison} {c.threshold:g} {c.unit}", _fmt(c.margin, 3),
             "PASS" if c.passed else "FAIL") for c in analysis.criteria]
    also = [str(files.acceptance_json), str(files.configurations_csv)]
    return {"headline": "\n".join(lines), "columns": ["criterion", "measured", "threshold", "margin", "result"],
            "rows": rows, "pdf": str(files.pdf), "overall": s["overall"], "also": also}


# ---- camera from values --------------------------------------------------------------
CAMERA_VALUE_FIELDS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def camera_from_values(values: dict, width: int, height: int, one_based: bool, out: Path, force: bool) -> Path:
    """``workbench camera from-values``: a camera file from plain numbers (px; ``one_based``:
    MATLAB's principal point, 1 px is subtracted)."""
    from workbench.camera import from_values, save_camera
    cam = from_values(values["fx"], values["fy"], values["cx"], values["cy"], width, height,
                      k1=values.get("k1", 0.0), k2=values.get("k2", 0.0), p1=values.get("p1", 0.0),
                      p2=values.get("p2", 0.0), k3=values.get("k3", 0.0), one_based=one_based,
                      target="from values")
    return save_camera(cam, out, force=force)


# ---- single-image detect -------------------------------------------------------------
def detect_image(image: Path, marker: Path, camera_file: Path | None) -> dict:
    """``workbench detect IMAGE --marker LAYOUT`` (and ``workbench pose`` with a camera):
    the grey image, the points found and lines describing them."""
    from workbench.caltag.detect import detect
    from workbench.caltag.matfile import load_marker
    from workbench.imageio import read_image
    layout = load_marker(marker)
    grey = read_image(image, fix="pick an image file")
    det = detect(grey, layout)
    lines = [f"{image.name}: {len(det)} saddle points of {layout.n_points}, {len(det.ids)} IDs decoded"
             + (f" ({', '.join(map(str, sorted(det.ids)[:12]))}{' ...' if len(det.ids) > 12 else ''})"
                if det.ids else "")]
    if not det.ok:
        lines.append("no marker found: check the layout file, the focus and that the whole code area is lit")
    if camera_file is not None and det.ok:
        from workbench.camera import load_camera
        from workbench.pose.image import pose_from_image
        pose = pose_from_image(grey, layout, load_camera(camera_file)).pose
        d = pose.to_dict()
        if d["ok"]:
            s = d["sigma"]
            lines.append(f"depth {d['depth_mm']:.1f} ± {s['depth_mm']:.1f} mm, pitch {d['pitch_deg']:.2f} ± "
                         f"{s['pitch_deg']:.2f}°, roll {d['roll_deg']:.2f}°, yaw {d['yaw_deg']:.2f}°, "
                         f"rms {d['rms_px']:.3f} px" + (" (ambiguous)" if d["ambiguous"] else ""))
        else:
            lines.append(f"no pose: {d['error']}")
    return {"grey": grey, "points": det.image_px, "text": "\n".join(lines), "ok": det.ok}


# ---- capture and ground truth ---------------------------------------------------------
def capture(source: str, out: Path, every: int, count: int | None, force: bool, progress=None, cancel=None) -> int:
    """``workbench capture --source S --out SESSION``: frames saved."""
    from workbench.sessions.capture import capture as capture_frames
    return capture_frames(source, out, every=every, count=count, force=force, progress=progress, cancel=cancel)


TRUTH_FIELDS = ("config", "frames", "true_depth_mm", "true_pitch_deg", "true_roll_deg", "true_yaw_deg")


def truth_path(session: Path) -> Path:
    """The session's ground-truth file (``ground_truth`` of session.toml, default ground_truth.csv)."""
    from workbench.sessions.config import load_session_config
    return load_session_config(session).truth_path


def read_truth_rows(path: Path) -> list[dict]:
    """The configurations of a ground-truth CSV as written (one dict per line,
    :data:`TRUTH_FIELDS` keys, text values); ``[]`` when the file does not exist."""
    import csv

    from workbench.errors import UserError
    if not path.is_file():
        return []
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read it as UTF-8 text ({exc}); fix or remove the file")
    rows = list(csv.DictReader(lines))
    if any((row.get("image") or "").strip() for row in rows):
        raise UserError(f"{path} names frames by image pattern; edit it in a text editor (the table here "
                        "edits frame indices)")
    return [{k: (row.get(k) or "").strip() for k in TRUTH_FIELDS} for row in rows]


def save_truth_rows(session: Path, rows: list[dict], force: bool) -> Path:
    """Check ``rows`` with the session's own reader (frames that exist, numbers, no
    frame twice) and only then write them as its ground-truth file."""
    import tempfile

    from workbench.sessions.session import load_session
    from workbench.sessions.truth import load_ground_truth, write_ground_truth
    path = truth_path(session)
    names = load_session(session, check_size=False).frames.names
    configs = []
    for r in rows:
        cfg = {"config": r["config"], "frames": r["frames"]}
        for key in TRUTH_FIELDS[2:]:
            text = r.get(key, "")
            cfg[key] = float(text) if _is_number(text) else (text or float("nan"))
        configs.append(cfg)
    with tempfile.TemporaryDirectory() as tmp:  # the core's checks, with its messages
        trial = write_ground_truth(Path(tmp) / path.name, configs)
        load_ground_truth(trial, names)
    return write_ground_truth(path, configs, force=force)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ---- marker-size study ---------------------------------------------------------------
def run_study(camera_file: Path | None, width_mm: float, sizes: str, grids: str, required_depth_mm: float,
              full: bool, references: bool, out: Path, force: bool, progress=None):
    """``workbench study marker-size``: a StudyResult (table, recommendation, files)."""
    from workbench.study import StudyOptions, parse_grids, parse_sizes, run_marker_size_study
    opts = StudyOptions(sizes_mm=parse_sizes(sizes), grids=parse_grids(grids), manipulator_width_mm=width_mm,
                        required_depth_mm=required_depth_mm, references=references, full=full)
    return run_marker_size_study(opts, camera_file=camera_file, out_dir=out, force=force, progress=progress)


STUDY_COLUMNS = (("candidate", "candidate", 1), ("fits", "fits", 1), ("points", "points", 1),
                 ("max depth p0 m", "max_depth_p0_mm", 1e-3), ("max depth p45 m", "max_depth_p45_mm", 1e-3),
                 ("occluded ok", "occlusion_rate", 1), ("mean depth err mm", "mean_depth_err_mm", 1),
                 ("mean pitch err °", "mean_pitch_err_deg", 1))


def study_rows(result) -> list[list]:
    """The study table as cells (depths in m)."""
    rows = []
    for rec in result.table.to_dict(orient="records"):
        rows.append([rec.get(key) * scale if isinstance(rec.get(key), float) and scale != 1 else rec.get(key)
                     for _, key, scale in STUDY_COLUMNS])
    return rows


def study_outputs(out: Path) -> list[Path]:
    """The files ``study marker-size`` writes into ``out``."""
    from workbench.study.marker_size import OUT_FILES
    return [out / name for name in OUT_FILES]


# ---- live view -------------------------------------------------------------------------
def live_request(camera: str, marker: str, source: str, track: bool, realtime: bool):
    """What ``workbench live --camera CAM --marker LAYOUT --source S [--realtime] [--no-track]`` asks for."""
    from workbench.live.process import LiveRequest
    return LiveRequest(camera, marker, source, track=track, realtime=realtime)


def open_live(request, on_message):
    """The processor and source of a live view (``workbench.live.process.open_live``), no recorder."""
    from dataclasses import replace

    from workbench.live.process import open_live as open_parts
    processor, source, _ = open_parts(replace(request, record=None, config=None), on_message)
    return processor, source


def run_live(source, processor, on_frame, stop):
    """``workbench live`` until ``stop`` is set or the source ends: a LiveSummary."""
    from workbench.live.process import run_live as run
    return run(source, processor, on_frame, stop=stop)


def live_history():
    from workbench.live.process import LiveHistory
    return LiveHistory()


def session_recorder(session: Path, camera: str, marker: str, on_message):
    """A recorder of labelled configurations into ``session`` (created with the camera and marker if new)."""
    from workbench.live.record import SessionRecorder
    return SessionRecorder(session, camera_file=camera, marker_file=marker, on_message=on_message)


def config_request(label: str, depth_mm: str, pitch_deg: str, frames: str):
    """``--config LABEL --true-depth-mm D --true-pitch-deg P --frames N`` from the form's text."""
    from workbench.errors import UserError
    from workbench.live.record import ConfigRequest
    try:
        return ConfigRequest(label.strip(), float(depth_mm), float(pitch_deg), int(frames or 10))
    except ValueError:
        raise UserError("labelled capture: give the configuration label, the measured depth (mm), pitch (deg) "
                        "and the number of frames as numbers")


def live_text(frame, history) -> str:
    """The figures of the Live tab: what was found, the pose with its sigmas, rate and latency."""
    d = frame.to_json()
    fps = history.frames_per_s
    lines = [f"frame {d['frame']} ({d['time_s']:.2f} s): {frame.track.event}, {d['n_points']} points, "
             f"{'-' if fps != fps else f'{fps:.1f}'} frames/s, latency {d['latency_ms']:.0f} ms"]
    if d["ok"]:
        s = d["sigma"]
        lines.append(f"depth {d['depth_mm']:.1f} ± {s['depth_mm']:.1f} mm   pitch {d['pitch_deg']:.2f} ± "
                     f"{s['pitch_deg']:.2f}°")
        lines.append(f"roll {d['roll_deg']:.2f} ± {s['roll_deg']:.2f}°   yaw {d['yaw_deg']:.2f} ± {s['yaw_deg']:.2f}°"
                     f"   rms {d['rms_px']:.3f} px" + ("   (ambiguous)" if d["ambiguous"] else ""))
    else:
        lines.append(f"no pose: {d['error'] or 'no marker found'}")
    return "\n".join(lines)
