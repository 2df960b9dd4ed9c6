"""Is a session's ``results.csv`` complete and current? The check behind the INCOMPLETE verdict.

A report may only say PASS on results that cover every frame of the session and were computed
from the session's current inputs. :func:`run_status` compares the run record (the session's
``summary.json``, :mod:`workbench.sessions.summary`) with ``results.csv`` and with the inputs
as they are now (frames, camera file, marker file, pose options, ground truth; fingerprints of
:mod:`workbench.sessions.fingerprint`), and lists what is missing or changed.
:func:`report_staleness` does the same for a report written earlier.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from workbench.errors import UserError
from workbench.sessions.fingerprint import (frame_fingerprints, frames_fingerprint, setup_fingerprint, sha_file,
                                            truth_fingerprint)

RUN_RECORD = "summary.json"


@dataclass(frozen=True)
class RunStatus:
    """``complete``: every frame of the session has a row; ``stale``: why the rows no longer match
    the inputs (empty when they do); ``missing_configs``: configurations with unprocessed frames."""

    complete: bool
    n_frames: int
    n_processed: int
    missing_configs: tuple[str, ...] = ()
    stale: tuple[str, ...] = ()

    @property
    def final(self) -> bool:
        """True when a verdict on these results may be final (PASS or FAIL)."""
        return self.complete and not self.stale

    def describe(self) -> str:
        """One line on what keeps the results from being final ('' when they are)."""
        parts = list(self.stale)
        if not self.complete:
            missing = self.n_frames - self.n_processed
            part = f"{self.n_processed} of {self.n_frames} frames processed ({missing} missing)"
            if self.missing_configs:
                shown = ", ".join(self.missing_configs[:12])
                more = f" and {len(self.missing_configs) - 12} more" if len(self.missing_configs) > 12 else ""
                part += f"; configurations not complete: {shown}{more}"
            parts.insert(0, part)
        return "; ".join(parts)

    def to_dict(self) -> dict:
        return {"complete": self.complete, "final": self.final, "n_frames": self.n_frames,
                "n_processed": self.n_processed, "missing_configs": list(self.missing_configs),
                "stale": list(self.stale)}


def read_run_record(session_dir: Path) -> dict | None:
    """The session's ``summary.json`` as a dict, or None when it is missing or unreadable."""
    try:
        data = json.loads((Path(session_dir) / RUN_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):  # RecursionError: nested too deep
        return None
    return data if isinstance(data, dict) and data.get("type") == "workbench-session-summary" else None


def run_status(session_dir: str | Path, results: pd.DataFrame) -> RunStatus:
    """The :class:`RunStatus` of ``results`` (the session's ``results.csv``, already read)."""
    folder = Path(session_dir)
    n_done = len(results)
    record = read_run_record(folder)
    rerun = f"rerun `workbench run {folder}`"
    if record is None:
        return RunStatus(False, n_done, n_done, stale=(f"{folder / RUN_RECORD} is missing or unreadable, so the "
                                                         f"run did not finish; {rerun}",))
    stale = []
    if record.get("results_sha256") != sha_file(folder / "results.csv"):
        stale.append(f"{folder / RUN_RECORD} does not describe this results.csv (a run was interrupted or "
                     f"results.csv was edited); {rerun}")
    inputs = record.get("inputs") or {}
    if not inputs:  # results made without frames (workbench.analysis.synthetic): nothing more to compare
        n_frames = int(record.get("n_frames") or n_done)
        complete = bool(record.get("complete")) and n_done >= n_frames
        return RunStatus(complete, n_frames, n_done, stale=tuple(stale))
    from workbench.sessions.session import load_session

    session = load_session(folder, check_size=False)
    stale += _changed_inputs(session, inputs, rerun)
    missing_configs, n_frames = _missing(session, results)
    complete = bool(record.get("complete")) and not missing_configs and n_done >= n_frames
    return RunStatus(complete, n_frames, min(n_done, n_frames), missing_configs, tuple(stale))


def _changed_inputs(session, inputs: dict, rerun: str) -> list[str]:
    out = []
    recorded = inputs.get("setup") or {}
    # tracking is the run's choice, not an input: compare with what the run used
    changed = setup_fingerprint(session, track=bool(recorded.get("track"))).changed(recorded)
    if changed:
        out.append(f"{', '.join(changed)} changed since the run; {rerun}")
    frames = inputs.get("frames") or {}
    now = frames_fingerprint(session.frames.names, frame_fingerprints(session.frames))
    if frames.get("sha256") != now:
        out.append(f"the frames changed since the run; {rerun}")
    truth = inputs.get("ground_truth") or {}
    if truth.get("sha256") != truth_fingerprint(session.config.truth_path):
        out.append(f"{session.config.truth_path.name} changed since the run; {rerun} (no --force needed)")
    return out


def _missing(session, results: pd.DataFrame) -> tuple[tuple[str, ...], int]:
    done = {int(f) for f in results["frame"]}
    missing = [i for i in range(len(session.frames)) if i not in done]
    labels = []
    for i in missing:
        t = session.truth.get(i)
        if t is not None and t.config not in labels:
            labels.append(t.config)
    return tuple(labels), len(session.frames)


def report_staleness(report_record: str | Path, session_dir: str | Path) -> str:
    """Why a report written earlier (its ``acceptance.json``) no longer matches the session's
    results ('' when it still does, or when the file is not a workbench report record)."""
    try:
        data = json.loads(Path(report_record).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):  # RecursionError: nested too deep
        return ""
    if not isinstance(data, dict) or data.get("type") != "workbench-acceptance-summary":
        return ""
    results = Path(session_dir) / "results.csv"
    was = (data.get("run") or {}).get("results_sha256")
    if not results.is_file():
        return "the session has no results.csv any more (its frames were replaced)"
    try:
        now = sha_file(results)
    except UserError:
        return "the session's results.csv cannot be read"
    return "" if was == now else "the session's results changed since it was written"
