"""The whole analysis of one session folder (session.toml, ground_truth.csv,
results.csv), as one :class:`Analysis` that reports and the CLI present."""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from workbench import __version__
from workbench.analysis.acceptance import (INCOMPLETE, Criterion, Thresholds, evaluate_acceptance, in_range_frames,
                                           load_thresholds, thresholds_from_mapping, verdict)
from workbench.analysis.budget import ErrorBudget, error_budget
from workbench.analysis.configs import config_table
from workbench.analysis.maxdepth import MaxDepth, max_detectable_depth
from workbench.analysis.pose_errors import ERROR_QUANTITIES, frame_errors
from workbench.analysis.run_status import RunStatus, run_status
from workbench.errors import UserError
from workbench.sessions.config import SESSION_FILE, SessionConfig, load_session_config
from workbench.sessions.fingerprint import sha_file
from workbench.sessions.instruments import UNDECLARED, Instruments
from workbench.sessions.results import read_results_csv

INFO_KEYS = ("name", "site", "machine", "operator", "created", "notes")


def read_session_info(session_dir: str | Path) -> dict:
    """Title-page facts of a session from its ``session.toml`` (read by the one reader,
    :func:`workbench.sessions.config.load_session_config`): name, site, machine, operator, created,
    notes, camera / marker / ground-truth files (resolved against the folder) and the
    ``[acceptance]`` table as written (``{}`` when absent)."""
    session_dir = Path(session_dir)
    if not session_dir.is_dir():
        raise UserError(f"{session_dir}: no such session folder; create one with `workbench session new`")
    cfg = load_session_config(session_dir)
    info: dict[str, Any] = {k: str(getattr(cfg, k) or "") for k in INFO_KEYS}
    info["name"] = info["name"] or session_dir.name
    info["camera"] = str(cfg.camera_path.resolve()) if cfg.camera else ""
    info["marker"] = str(cfg.marker_path.resolve()) if cfg.marker else ""
    info["ground_truth"] = str(cfg.truth_path.resolve())
    info["thresholds"] = dict(cfg.acceptance)
    info["session_dir"] = str(session_dir.resolve())
    return info


def session_thresholds(cfg: SessionConfig) -> Thresholds:
    """The acceptance thresholds of a session: the defaults, then its ``[acceptance]`` table
    (names or their aliases; an unknown name is an error naming the file)."""
    return thresholds_from_mapping(dict(cfg.acceptance), str(cfg.folder / SESSION_FILE))


@dataclass
class Analysis:
    """Everything the report shows. ``frames``: results with Eq. 4/5 errors;
    ``configs``: :func:`config_table`; ``max_depths``: per pitch group."""

    info: dict
    frames: pd.DataFrame
    configs: pd.DataFrame
    max_depths: list[MaxDepth]
    thresholds: Thresholds
    criteria: list[Criterion]
    results_csv: str = ""
    created: str = field(default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    status: RunStatus | None = None   # None: a results table without a session (nothing to check)
    results_sha256: str = ""
    instruments: Instruments = UNDECLARED   # session.toml [truth]
    budget: ErrorBudget | None = None       # the error budget per depth band (workbench.analysis.budget)

    @property
    def verdict(self) -> str:
        """PASS, FAIL or INCOMPLETE (:func:`workbench.analysis.acceptance.verdict`)."""
        return verdict(self.criteria, self.status is None or self.status.final)

    @property
    def passed(self) -> bool:
        return self.verdict == "PASS"

    @property
    def incomplete(self) -> bool:
        return self.verdict == INCOMPLETE

    def incomplete_note(self) -> str:
        """The line every page of an INCOMPLETE report carries ('' when final)."""
        if not self.incomplete or self.status is None:
            return ""
        return f"INCOMPLETE — not a final result: {self.status.describe()}"

    def max_depth(self, pitch_group_deg: float) -> MaxDepth | None:
        return next((m for m in self.max_depths if m.pitch_group_deg == pitch_group_deg), None)

    def in_range(self) -> pd.DataFrame:
        return in_range_frames(self.frames, self.configs, self.max_depths, self.thresholds)

    def summary(self) -> dict:
        """The content of ``summary.json`` (docs/reports.md lists the fields)."""
        ok = self.frames[self.frames["ok"].astype(int) == 1]
        rng = self.in_range()
        return {
            "format": 1, "type": "workbench-acceptance-summary", "workbench_version": __version__,
            "created": self.created, "session": {k: v for k, v in self.info.items() if k != "thresholds"},
            "results_csv": self.results_csv, "overall": self.verdict,
            "run": {**(self.status.to_dict() if self.status else {}), "results_sha256": self.results_sha256,
                    "note": self.incomplete_note()},
            "frames": int(len(self.frames)), "detected": int(len(ok)),
            "detection_rate": float(len(ok) / len(self.frames)), "configurations": int(len(self.configs)),
            "errors_all_detected": _error_stats(ok), "errors_in_range": _error_stats(rng),
            "by_depth": _group_rows(self.frames, "depth"), "by_pitch": _group_rows(self.frames, "pitch"),
            "max_detectable_depth": [m.to_dict() for m in self.max_depths],
            "max_depth_rule": self.thresholds.rule().describe(),
            "thresholds": self.thresholds.to_dict(), "criteria": [c.to_dict() for c in self.criteria],
            "instruments": self.instruments.to_dict(),
            "error_budget": self.budget.to_dict() if self.budget is not None else None,
        }


GROUP_FIELDS = ("config", "depth_mm", "pitch_deg", "frames", "detected", "detection_rate",
                "err_pitch_deg_mean", "err_pitch_deg_median", "err_pitch_deg_max", "err_pitch_deg_std",
                "err_depth_mm_mean", "err_depth_mm_median", "err_depth_mm_max", "err_depth_mm_std")


def _group_rows(frames: pd.DataFrame, by: str) -> list[dict]:
    """Per depth group or per pitch group: counts and pitch/depth error statistics."""
    table = config_table(frames, by=by)[list(GROUP_FIELDS)].rename(columns={"config": "group"})
    return [{k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
            for row in table.to_dict(orient="records")]


def _error_stats(frames: pd.DataFrame) -> dict:
    out = {}
    for q, (_, _, err, _, unit) in ERROR_QUANTITIES.items():
        v = frames[err].astype(float).dropna()
        out[f"{q}_{unit}"] = {"n": int(len(v)), "mean": float(v.mean()) if len(v) else None,
                              "median": float(v.median()) if len(v) else None,
                              "max": float(v.max()) if len(v) else None,
                              "std": float(v.std(ddof=1)) if len(v) > 1 else None}
    return out


def analyse_frames(results: pd.DataFrame, thresholds: Thresholds = Thresholds(), info: dict | None = None,
                   results_csv: str = "", source: str = "results", instruments: Instruments = UNDECLARED) -> Analysis:
    """Analyse a results DataFrame (``workbench.sessions.results`` schema); ``instruments``: the
    reference's uncertainty (session.toml ``[truth]``) for the error budget and the margins."""
    truth = results[["true_depth_mm", "true_pitch_deg"]].astype(float)
    if not truth.notna().any().any():
        raise UserError(f"{source}: no ground truth (true_depth_mm / true_pitch_deg are empty); add "
                        "ground_truth.csv to the session and rerun `workbench run SESSION`")
    frames = frame_errors(results)
    configs = config_table(frames)
    max_depths = max_detectable_depth(configs, thresholds.rule())
    criteria = evaluate_acceptance(frames, configs, max_depths, thresholds, instruments)
    return Analysis(info or {}, frames, configs, max_depths, thresholds, criteria, results_csv,
                    instruments=instruments, budget=error_budget(frames, instruments))


def analyse_session(session_dir: str | Path, thresholds_path: str | Path | None = None,
                    overrides: dict | None = None, allow_incomplete: bool = False) -> Analysis:
    """Analyse a session folder that has been run. Thresholds: defaults, then
    ``[acceptance]`` of session.toml, then ``thresholds_path`` (if given), then
    ``overrides`` (a mapping of threshold names, e.g. from a form).

    The results must be complete and current (:func:`~workbench.analysis.run_status.run_status`);
    otherwise a UserError starting with INCOMPLETE lists the missing configurations or the changed
    inputs, unless ``allow_incomplete``: then the analysis' verdict is INCOMPLETE (never PASS).
    """
    session_dir = Path(session_dir)
    info = read_session_info(session_dir)
    cfg = load_session_config(session_dir)
    thresholds = session_thresholds(cfg)
    if thresholds_path is not None:
        thresholds = load_thresholds(thresholds_path, thresholds)
    if overrides:
        thresholds = thresholds_from_mapping(dict(overrides), "thresholds", thresholds)
    results_csv = session_dir / "results.csv"
    results = read_results_csv(results_csv)
    has_truth = results[["true_depth_mm", "true_pitch_deg"]].astype(float).notna().any().any()
    if not has_truth and not Path(info["ground_truth"]).is_file():
        raise UserError(f"{session_dir}: no {info['ground_truth']} and results.csv holds no truth; add it "
                        "(columns config, frames or image, true_depth_mm, true_pitch_deg; docs/sessions.md) "
                        f"and rerun `workbench run {session_dir}`")
    status = run_status(session_dir, results)
    if not status.final and not allow_incomplete:
        raise UserError(f"INCOMPLETE: {session_dir}: {status.describe()}; finish the run with `workbench run "
                        f"{session_dir}`, or pass --allow-incomplete for a report marked INCOMPLETE on every page")
    a = analyse_frames(results, thresholds, info, str(results_csv.resolve()), str(results_csv), cfg.truth)
    a.status, a.results_sha256 = status, sha_file(results_csv)
    return a
