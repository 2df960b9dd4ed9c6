"""The end-to-end demo (what ``make demo`` runs), as one library function.

Default marker PDF -> the paper's camera -> simulated paper-2021 session ->
run (detection + pose on every frame) -> site-acceptance report, all into
one folder (default ``reports/demo``)::

    OUT/marker/caltag-4x4-228mm.pdf, .json   the printable default marker
    OUT/camera.yaml                          the paper's camera (Table 1)
    OUT/paper-2021/                          the session: session.toml, frames/, ground_truth.csv,
                                             results.csv, points.csv, summary.json
    OUT/paper-2021/report/acceptance.pdf     the report, with acceptance.json,
                                             configurations.csv and fig-*.png beside it
    OUT/demo.json                            paths and headline figures

The CLI and the TUI call :func:`run_demo` and only present its result.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from workbench.camera import paper_camera, save_camera
from workbench.errors import UserError
from workbench.fileio import check_overwrite
from workbench.jsonio import jsonable, write_json
from workbench.parallel import ProgressCallback

DEFAULT_FRAMES_PER_CONFIG = 3
#: The demo's yard calibrates the camera from this many simulated views first (issue 11): its numbers
#: are what a real yard would see, not what a perfect camera gives. 0: pose with the true camera.
DEFAULT_CALIBRATE_VIEWS = 10
DEMO_FILE = "demo.json"
SESSION_DIR = "paper-2021"  # the session folder inside OUT; its name is the session's name


@dataclass
class DemoResult:
    """Paths written and the headline figures (mm, deg; NaN when not measured)."""

    out_dir: str
    marker_pdf: str
    marker_json: str
    camera_file: str
    session_dir: str
    results_csv: str
    report_pdf: str
    report_summary: str
    frames: int
    frames_per_config: int
    max_depth_0_mm: float
    max_depth_0_beyond_tested: bool
    max_depth_45_mm: float
    max_depth_45_beyond_tested: bool
    mean_pitch_error_deg: float
    max_pitch_error_deg: float
    mean_depth_error_mm: float
    max_depth_error_mm: float
    overall: str
    seconds: float
    stage_seconds: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return jsonable(asdict(self))

    def headline_text(self) -> str:
        def depth(v, beyond):
            return "–" if not math.isfinite(v) else f"{v / 1000:.2f} m" + (" (or more)" if beyond else "")
        return "\n".join([
            f"marker:   {self.marker_pdf}", f"camera:   {self.camera_file}", f"session:  {self.session_dir}",
            f"results:  {self.results_csv}", f"report:   {self.report_pdf}", f"summary:  {self.report_summary}",
            f"max detectable depth: pitch 0 deg {depth(self.max_depth_0_mm, self.max_depth_0_beyond_tested)}, "
            f"pitch 45 deg {depth(self.max_depth_45_mm, self.max_depth_45_beyond_tested)}",
            f"pitch error (working range): mean {self.mean_pitch_error_deg:.2f} deg, max {self.max_pitch_error_deg:.2f} deg",
            f"depth error (working range): mean {self.mean_depth_error_mm:.1f} mm, max {self.max_depth_error_mm:.1f} mm",
            f"acceptance: {self.overall}   ({self.frames} frames, {self.frames_per_config} per configuration, "
            f"{self.seconds:.0f} s)"])


class _Stages:
    """One progress(done, total) over several stages of known size."""

    def __init__(self, sizes: dict[str, int], progress: ProgressCallback | None):
        self.sizes, self.progress = sizes, progress
        self.total = sum(sizes.values())
        self.offset = 0
        self.times: dict[str, float] = {}

    def run(self, name: str, func: Callable[[ProgressCallback], object]):
        start = time.monotonic()
        base = self.offset

        def cb(done: int, total: int) -> None:
            if self.progress:
                frac = done / total if total else 1.0
                self.progress(base + round(frac * self.sizes[name]), self.total)

        out = func(cb)
        self.offset += self.sizes[name]
        cb(1, 1)
        self.times[name] = round(time.monotonic() - start, 1)
        return out


def run_demo(out_dir: str | Path = "reports/demo", *, frames_per_config: int | None = None, force: bool = False,
             workers: int | None = None, progress: ProgressCallback | None = None,
             log: Callable[[str], None] | None = None, cancel: threading.Event | None = None,
             spec=None, calibrate_views: int = DEFAULT_CALIBRATE_VIEWS) -> DemoResult:
    """Run the whole pipeline into ``out_dir``; refuses to replace an earlier
    demo without ``force``. ``spec`` (a :class:`workbench.simulate.presets.SessionSpec`)
    replaces the paper-2021 preset, e.g. the small ``smoke`` preset in tests. The session is posed
    with a camera calibrated from ``calibrate_views`` simulated yard views (0: the true camera)."""
    from workbench.printing import DEFAULT_MARKER, write_marker
    from workbench.reports.acceptance import write_session_report
    from workbench.sessions.run import run_session
    from workbench.simulate.presets import preset
    from workbench.simulate.session import simulate_session

    out = Path(out_dir)
    _check_out_dir(out)
    check_overwrite(out / DEMO_FILE, force)
    if (out / SESSION_DIR).exists() and not force:
        raise UserError(f"{out / SESSION_DIR} already exists; pass --force to replace the demo in {out}")
    fpc = DEFAULT_FRAMES_PER_CONFIG if frames_per_config is None else int(frames_per_config)
    if fpc < 1:
        raise UserError(f"--frames-per-config must be at least 1 (got {fpc})")
    say = log or (lambda _msg: None)
    layout = DEFAULT_MARKER.layout()
    spec = replace(spec or preset("paper-2021"), layout=layout, camera=paper_camera())
    n_frames = fpc * len(spec.configs)
    stages = _Stages({"marker": 1, "simulate": n_frames, "run": 2 * n_frames, "report": max(4, n_frames // 10)},
                     progress)
    start = time.monotonic()

    say(f"1/4 default marker {DEFAULT_MARKER.name} -> {out / 'marker'}")
    pdf, js, _ = stages.run("marker", lambda cb: write_marker(layout, out / "marker" / DEFAULT_MARKER.name,
                                                              DEFAULT_MARKER.page, force=True))
    camera_file = save_camera(spec.camera, out / "camera.yaml", force=True)
    say(f"2/4 simulating {spec.name}: {len(spec.configs)} configurations x {fpc} frames -> {out / SESSION_DIR}")
    if calibrate_views:
        say(f"   the yard first: calibrating the camera from {calibrate_views} simulated views of the marker")
    session = stages.run("simulate", lambda cb: simulate_session(spec, out / SESSION_DIR, frames_per_config=fpc,
                                                                 force=True, workers=workers, progress=cb,
                                                                 calibrate_views=calibrate_views))
    say("3/4 running detection + pose on every frame")
    run = stages.run("run", lambda cb: run_session(session, workers=workers, force=True, progress=cb,
                                                   cancel=cancel))
    if run.cancelled:
        raise UserError(f"{session}: demo cancelled after {run.n_done} of {run.n_frames} frames; "
                        "rerun `workbench demo --force`")
    say("4/4 writing the acceptance report")
    analysis, files = stages.run("report", lambda cb: write_session_report(session, force=True, progress=cb))
    result = _result(out, pdf, js, camera_file, session, run.results_path, files, analysis, fpc,
                     time.monotonic() - start, stages.times)
    write_json(out / DEMO_FILE, result.to_dict(), force=True, indent=2)
    return result


def _check_out_dir(out: Path) -> None:
    """Raise :class:`UserError` if ``out`` or its nearest existing ancestor is not a folder."""
    for path in (out, *out.parents):
        if path.exists():
            if not path.is_dir():
                raise UserError(f"{path} is a file, not a folder; pass a folder to --out (e.g. reports/demo)")
            return


def _result(out, pdf, js, camera_file, session, results_csv, files, analysis, fpc, seconds, times) -> DemoResult:
    rng = analysis.summary()["errors_in_range"]
    m0, m45 = analysis.max_depth(0.0), analysis.max_depth(45.0)

    def val(d, key):
        v = d.get(key)
        return float("nan") if v is None else float(v)

    return DemoResult(
        out_dir=str(out), marker_pdf=str(pdf), marker_json=str(js), camera_file=str(camera_file),
        session_dir=str(session), results_csv=str(results_csv), report_pdf=str(files.pdf),
        report_summary=str(files.acceptance_json), frames=len(analysis.frames), frames_per_config=fpc,
        max_depth_0_mm=m0.depth_mm if m0 else float("nan"), max_depth_0_beyond_tested=bool(m0 and m0.beyond_tested),
        max_depth_45_mm=m45.depth_mm if m45 else float("nan"),
        max_depth_45_beyond_tested=bool(m45 and m45.beyond_tested),
        mean_pitch_error_deg=val(rng["pitch_deg"], "mean"), max_pitch_error_deg=val(rng["pitch_deg"], "max"),
        mean_depth_error_mm=val(rng["depth_mm"], "mean"), max_depth_error_mm=val(rng["depth_mm"], "max"),
        overall=analysis.verdict, seconds=round(seconds, 1), stage_seconds=times)
