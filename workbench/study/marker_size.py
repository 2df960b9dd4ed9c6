"""The marker-size study (the paper's future work): range and accuracy of
candidate markers under the same camera, noise and occlusion test.

For every candidate: a range sweep (true depths x pitch 0 and 45 deg, the
real detector and pose core on rendered frames) gives the maximum
detectable depth per pitch by the report's rule
(:func:`workbench.analysis.max_detectable_depth`) and the mean/max pitch
and depth error inside the required depth; an occlusion test (a disc over
one outer corner, at ``occlusion_depth_mm``) gives the share of frames still
posed correctly (depth error within the rule's tolerance, pitch within 10 deg). The recommendation: among candidates no wider than the manipulator,
with both pitch limits at or beyond the required depth and surviving the
occlusion test, the one with the lowest mean depth error (then pitch error).
The measured pixels-per-dot limit is fx x dot / (last detected depth) of the
CALTag candidates whose range ended inside the sweep.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from workbench import defaults
from workbench.analysis import MaxDepthRule, config_table, frame_errors, max_detectable_depth
from workbench.camera import CameraModel, load_camera, paper_camera
from workbench.errors import UserError
from workbench.fileio import check_overwrite, write_bytes_atomic, write_text_atomic
from workbench.parallel import ProgressCallback, imap_ordered
from workbench.jsonio import write_json
from workbench.pose.budget_notes import camera_term_note
from workbench.sessions.results import RESULT_COLUMNS, results_frame
from workbench.simulate.options import BENCHMARK_OPTIONS, SceneOptions
from workbench.study.candidates import StudyCandidate, candidates
from workbench.study.frames import FrameJob, run_frame
from workbench.study.predict import (GRID_SIZES, MIN_PX_PER_DOT, assumed_print, decode_depth_mm, fits_one_sheet,
                                     predict_accuracy)

STUDY_RULE = MaxDepthRule(min_detection_rate=0.5, tolerance_mm=150.0)
PITCHES_DEG = (0.0, 45.0)
OUT_FILES = ("marker-size.csv", "marker-size-frames.csv", "marker-size.json", "marker-size.png", "marker-size.pdf")


@dataclass(frozen=True)
class StudyOptions:
    """What to simulate. Default: depths 2..16 m in 2 m steps, 1 frame per
    point, 2 occlusion frames (a few minutes on 2 cores); ``full``: 1 m
    steps and 3 frames."""

    sizes_mm: tuple = (150.0, 228.0, 300.0)
    grids: tuple = tuple((n, n) for n in GRID_SIZES)   # the grids `marker fit` proposes
    manipulator_width_mm: float = 300.0
    required_depth_mm: float = defaults.REQUIRED_DEPTH_MM
    references: bool = True
    full: bool = False
    frames: int | None = None
    occlusion_depth_mm: float = 4000.0
    min_occlusion_rate: float = 0.5
    seed: int = 0
    options: SceneOptions = BENCHMARK_OPTIONS
    depths: tuple = ()  # explicit sweep depths, mm (overrides the default and ``full``)
    page: str | None = None  # with a sheet, a CALTag's cut plate must also fit on one sheet of it

    def __post_init__(self) -> None:
        for option, value in (("--required-depth-mm", self.required_depth_mm),
                              ("--manipulator-width-mm", self.manipulator_width_mm)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserError(f"{option} must be a positive length in mm (got {value})")
        if self.frames is not None and not (isinstance(self.frames, int) and self.frames >= 1):
            raise UserError(f"--frames must be a whole number >= 1 (got {self.frames})")

    def depths_mm(self) -> list[float]:
        if self.depths:
            return sorted(float(d) for d in self.depths)
        step = 1000 if self.full else 2000
        return [float(d) for d in range(2000, 16001, step)]

    def frames_per_point(self) -> int:
        return int(self.frames or (3 if self.full else 1))


@dataclass
class StudyResult:
    """Per-candidate table, per-frame rows, recommendation and files written."""

    table: pd.DataFrame
    frames: pd.DataFrame
    recommended: str
    recommendation: str
    px_per_dot_limit: float
    px_per_dot_range: tuple
    options: dict
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        rows = self.table.replace({np.nan: None}).to_dict(orient="records")
        return {"recommended": self.recommended, "recommendation": self.recommendation,
                "px_per_dot_limit": _none(self.px_per_dot_limit), "px_per_dot_range": [_none(v) for v in self.px_per_dot_range],
                "candidates": rows, "options": self.options, "files": self.files}

    def recommendation_text(self) -> str:
        limit = "not measured (no CALTag range ended inside the sweep)" if not math.isfinite(self.px_per_dot_limit) \
            else f"{self.px_per_dot_limit:.2f} px per dot (range {self.px_per_dot_range[0]:.2f}-{self.px_per_dot_range[1]:.2f})"
        limit += f"; decode model of `marker fit` and the predicted ranges: {MIN_PX_PER_DOT:g} px per dot"
        if self.options.get("camera_note"):
            limit += f"\nnote: {self.options['camera_note']}"
        return f"recommended: {self.recommendation}\nmeasured decoding limit: {limit}"

    def table_text(self) -> str:
        cols = ["candidate", "plate_mm", "fits", "points", "max_depth_p0_mm", "pred_max_depth_mm", "max_depth_p45_mm",
                "occlusion_rate", "mean_depth_err_mm", "max_depth_err_mm", "pred_sigma_depth_mm", "mean_pitch_err_deg",
                "max_pitch_err_deg", "pred_sigma_pitch_deg"]
        return self.table[cols].to_string(index=False, float_format=lambda v: f"{v:.1f}")


def _none(v):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


def _jobs(cands: list[StudyCandidate], camera: CameraModel, opts: StudyOptions) -> list[FrameJob]:
    jobs, n = [], opts.frames_per_point()
    for ci, c in enumerate(cands):
        for p in PITCHES_DEG:
            for d in opts.depths_mm():
                jobs += [FrameJob(c, camera, opts.options, d, p, False, opts.seed + 100000 * ci + int(d) + int(p) * 7 + k,
                                  "range") for k in range(n)]
        jobs += [FrameJob(c, camera, opts.options, opts.occlusion_depth_mm, 0.0, True,
                          opts.seed + 100000 * ci + 50000 + k, "occlusion") for k in range(max(2, n))]
    return jobs


OCCLUSION_MAX_PITCH_ERR_DEG = 10.0


def _correct_rate(occ: pd.DataFrame) -> float:
    """Share of occluded frames posed *correctly*: depth error within the
    rule's tolerance and pitch error within 10 deg (a quad closed over the
    occluder gives a pose, but a wrong one)."""
    if not len(occ):
        return float("nan")
    occ = occ.reindex(columns=sorted(set(occ.columns) | {"depth_mm", "pitch_deg"}))
    ok = occ["ok"].fillna(0).astype(int) == 1
    depth_err = (occ["depth_mm"].astype(float) - occ["true_depth_mm"]).abs()
    pitch_err = (occ["pitch_deg"].astype(float) - occ["true_pitch_deg"]).abs()
    good = ok & (depth_err <= STUDY_RULE.tolerance_mm) & (pitch_err <= OCCLUSION_MAX_PITCH_ERR_DEG)
    return float(good.mean())


def _candidate_row(c: StudyCandidate, rows: pd.DataFrame, camera: CameraModel, opts: StudyOptions) -> dict:
    rng = rows[rows["test"] == "range"]
    occ = rows[rows["test"] == "occlusion"]
    records = [{k: v for k, v in r.items() if not (isinstance(v, float) and math.isnan(v))}
               for r in rng.drop(columns=["candidate", "test"]).to_dict(orient="records")]
    frames = frame_errors(results_frame(records))
    md = {m.pitch_group_deg: m for m in max_detectable_depth(config_table(frames), STUDY_RULE)}
    ok = frames[(frames["ok"] == 1) & (frames["true_depth_mm"] <= opts.required_depth_mm)]
    out = {"candidate": c.name, "family": c.family, "kind": c.kind, "size_mm": c.size_mm, "rows": c.rows,
           "cols": c.cols, "points": c.n_points, "feature_mm": c.feature_mm, "plate_mm": c.plate_mm,
           "fits": _fits(c, opts),
           "occlusion_posed_rate": float(occ["ok"].mean()) if len(occ) else np.nan,
           "occlusion_rate": _correct_rate(occ),
           "mean_depth_err_mm": ok["err_depth_mm"].mean(), "max_depth_err_mm": ok["err_depth_mm"].max(),
           "mean_pitch_err_deg": ok["err_pitch_deg"].mean(), "max_pitch_err_deg": ok["err_pitch_deg"].max(),
           "frames_in_required_depth": int(len(ok))}
    for p in PITCHES_DEG:
        m = md.get(p)
        key = f"p{p:.0f}"
        out[f"max_depth_{key}_mm"] = m.depth_mm if m else np.nan
        out[f"beyond_tested_{key}"] = bool(m and m.beyond_tested)
        out[f"ended_by_{key}"] = m.ended_by if m else ""
        out[f"first_failing_{key}_mm"] = m.first_failing_depth_mm if m else np.nan
    d0 = out["max_depth_p0_mm"]
    out["px_per_dot_at_limit"] = (camera.fx * c.feature_mm / d0 if c.kind == "caltag" and np.isfinite(d0)
                                  and not out["beyond_tested_p0"] else np.nan)
    out.update(_predicted(c, camera, opts))
    return out


def _fits(c: StudyCandidate, opts: StudyOptions) -> bool:
    """The cut plate fits the manipulator (and, for CALTag with a sheet chosen, one sheet)."""
    ok = c.plate_mm <= opts.manipulator_width_mm + 1e-9
    return bool(ok and (opts.page is None or c.kind != "caltag" or fits_one_sheet(c.layout(), opts.page)))


def _predicted(c: StudyCandidate, camera: CameraModel, opts: StudyOptions) -> dict:
    """The shared model's prediction (workbench.study.predict, as `marker fit`): CALTag decode range
    and the error budget at the required depth, pitch 0."""
    pred = predict_accuracy(camera, c.points_mm(), c.centre_mm(), opts.required_depth_mm,
                            printed=assumed_print(c.extent_mm(), c.centre_mm()))
    return {"pred_max_depth_mm": decode_depth_mm(camera, c.feature_mm) if c.kind == "caltag" else np.nan,
            "pred_sigma_depth_mm": pred.sigma["depth_mm"], "pred_sigma_pitch_deg": pred.sigma["pitch_deg"],
            "pred_sigma_rotation_deg": pred.sigma["rotation_deg"], "pred_dominant_depth": pred.dominant["depth_mm"],
            "pred_unknown_terms": " ".join(pred.unknown_terms)}



def _recommend(table: pd.DataFrame, opts: StudyOptions) -> tuple[str, str]:
    depth = table[["max_depth_p0_mm", "max_depth_p45_mm"]].min(axis=1)
    good = table[table["fits"] & (depth >= opts.required_depth_mm) &
                 (table["occlusion_rate"] >= opts.min_occlusion_rate)]
    if good.empty:
        fits = table[table["fits"]]
        if fits.empty:
            return "", f"no candidate fits the {opts.manipulator_width_mm:g} mm manipulator"
        best = fits.assign(_d=depth).sort_values("_d", ascending=False).iloc[0]
        return "", (f"no candidate reaches {opts.required_depth_mm / 1000:g} m at pitch 0 and 45 deg and survives "
                    f"the occlusion test; the longest range that fits is {best['candidate']} "
                    f"({min(best['max_depth_p0_mm'], best['max_depth_p45_mm']) / 1000:.1f} m)")
    best = good.sort_values(["mean_depth_err_mm", "mean_pitch_err_deg"]).iloc[0]
    return str(best["candidate"]), (
        f"{best['candidate']}: reaches {best['max_depth_p0_mm'] / 1000:.0f} m (pitch 0) and "
        f"{best['max_depth_p45_mm'] / 1000:.0f} m (pitch 45){' or more' if best['beyond_tested_p45'] else ''}, mean depth error {best['mean_depth_err_mm']:.1f} mm "
        f"and mean pitch error {best['mean_pitch_err_deg']:.2f} deg within {opts.required_depth_mm / 1000:g} m, "
        f"{best['occlusion_rate']:.0%} of occluded frames posed correctly")


def run_marker_size_study(opts: StudyOptions = StudyOptions(), camera_file: str | Path | None = None,
                          out_dir: str | Path | None = "reports/marker-size", force: bool = False,
                          workers: int | None = None, progress: ProgressCallback | None = None) -> StudyResult:
    """Simulate every candidate, write table, frames, JSON, plot and PDF into ``out_dir``
    (``None``: write nothing)."""
    if out_dir is not None:
        for name in OUT_FILES:
            check_overwrite(Path(out_dir) / name, force)
    if opts.manipulator_width_mm <= 0 or opts.required_depth_mm <= 0:
        raise UserError("--manipulator-width-mm and --required-depth-mm must be positive")
    camera = load_camera(camera_file) if camera_file else paper_camera()
    cands = candidates(opts.sizes_mm, opts.grids, opts.references)
    jobs = _jobs(cands, camera, opts)
    rows = list(imap_ordered(run_frame, jobs, workers=workers, progress=progress))
    for i, r in enumerate(rows):
        r["frame"] = i
    frames = pd.DataFrame(rows).reindex(columns=["frame", "candidate", "test"] + [
        c for c in RESULT_COLUMNS if c != "frame"])
    table = pd.DataFrame([_candidate_row(c, frames[frames["candidate"] == c.name], camera, opts) for c in cands])
    recommended, text = _recommend(table, opts)
    ppd = table["px_per_dot_at_limit"].dropna()
    result = StudyResult(table, frames, recommended, text, float(ppd.median()) if len(ppd) else float("nan"),
                         (float(ppd.min()), float(ppd.max())) if len(ppd) else (float("nan"), float("nan")),
                         {**{k: v for k, v in asdict(opts).items() if k != "options"},
                          "depths_mm": opts.depths_mm(), "frames_per_point": opts.frames_per_point(),
                          "camera": str(camera_file or "paper camera (Zhao, Hu & Tian 2021)"),
                          "fx_px": camera.fx, "rule": STUDY_RULE.describe(),
                          "min_px_per_dot_model": MIN_PX_PER_DOT,
                          "camera_note": camera_term_note(camera, str(camera_file or "the paper camera")) or ""})
    if out_dir is not None:
        _write(result, Path(out_dir), force)
    return result


def _write(result: StudyResult, out: Path, force: bool) -> None:
    from workbench.study.report import study_figure_png, study_pdf

    png = study_figure_png(result)
    pdf = study_pdf(result, png)
    files = {"table_csv": out / "marker-size.csv", "frames_csv": out / "marker-size-frames.csv",
             "json": out / "marker-size.json", "plot_png": out / "marker-size.png", "pdf": out / "marker-size.pdf"}
    result.files = {k: str(v) for k, v in files.items()}
    write_text_atomic(files["table_csv"], result.table.to_csv(index=False, float_format="%.6g"), force)
    write_text_atomic(files["frames_csv"], result.frames.to_csv(index=False, float_format="%.6g"), force)
    write_bytes_atomic(files["plot_png"], png, force)
    write_bytes_atomic(files["pdf"], pdf, force)
    write_json(files["json"], result.to_dict(), force, indent=2)

