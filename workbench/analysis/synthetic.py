"""Synthetic results with a known answer, for tests and worked examples.

Not used by the analysis itself. Errors are drawn from the predicted sigma
(depth sigma grows with depth², pitch sigma with depth), and a limit is
planted per pitch group: beyond it either detection fails or the depth
error jumps, as in the paper's range test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from workbench.sessions.results import results_frame, write_results_csv

PAPER_DEPTHS_MM = tuple(float(d) for d in np.linspace(1963, 7558, 12).round())


def synthetic_results(depths_mm=PAPER_DEPTHS_MM, pitches_deg=(0.0, 45.0), frames_per_config: int = 8,
                      limits_mm: dict | None = None, failure: dict | None = None, seed: int = 0,
                      depth_sigma_per_m2_mm: float = 0.12, pitch_sigma_per_m_deg: float = 0.35) -> pd.DataFrame:
    """A results DataFrame. ``limits_mm[pitch]``: deepest configuration that
    still works; beyond it ``failure[pitch]`` is ``"detection"`` (20 % of
    frames detected) or ``"jump"`` (depth error x 15)."""
    rng = np.random.default_rng(seed)
    limits_mm = limits_mm or {}
    failure = failure or {}
    rows, frame = [], 0
    for pitch in pitches_deg:
        for depth in depths_mm:
            beyond = depth > limits_mm.get(pitch, np.inf)
            mode = failure.get(pitch, "detection")
            z_m = depth / 1000.0
            s_depth = depth_sigma_per_m2_mm * z_m ** 2 * (1 + 0.5 * np.sin(np.radians(pitch)))
            s_pitch = pitch_sigma_per_m_deg * z_m
            for k in range(frames_per_config):
                row = {"frame": frame, "image": f"frame_{frame:05d}.png", "config": f"d{depth:.0f}_p{pitch:g}",
                       "true_depth_mm": depth, "true_pitch_deg": pitch, "true_roll_deg": 0.0,
                       "true_yaw_deg": 0.0, "true_x_mm": 0.0, "true_y_mm": 0.0, "timestamp_s": frame / 10}
                frame += 1
                detected = not (beyond and mode == "detection" and k % 5 != 0)
                if not detected:
                    row.update(ok=0, error="marker not found")
                    rows.append(row)
                    continue
                scale = 15.0 if beyond and mode == "jump" else 1.0
                e = rng.normal(size=6)
                row.update(ok=1, n_points=25, n_ids=16, rms_px=0.2 + 0.05 * z_m,
                           depth_mm=depth + scale * s_depth * e[0], pitch_deg=pitch + s_pitch * e[1],
                           roll_deg=0.3 * e[2], yaw_deg=s_pitch * e[3], x_mm=0.5 * z_m * e[4],
                           y_mm=0.5 * z_m * e[5], sigma_depth_mm=s_depth, sigma_pitch_deg=s_pitch,
                           sigma_roll_deg=0.3, sigma_yaw_deg=s_pitch, sigma_x_mm=0.5 * z_m,
                           sigma_y_mm=0.5 * z_m)
                for q in ("depth_mm", "pitch_deg", "roll_deg", "yaw_deg", "x_mm", "y_mm"):
                    row[f"err_{q}"] = abs(row[f"true_{q}"] - row[q])
                row["err_rot_deg"] = float(np.sqrt(row["err_pitch_deg"] ** 2 + row["err_yaw_deg"] ** 2
                                                   + row["err_roll_deg"] ** 2))
                rows.append(row)
    return results_frame(rows)


SESSION_TOML = """# synthetic session written by workbench.analysis.synthetic
name = "{name}"
site = "Test yard"
machine = "5-ton excavator"
operator = "A. Engineer"
created = "2026-12-14T09:00:00Z"
camera = "{camera}"
marker = "marker.json"
ground_truth = "ground_truth.csv"

[frames]
images = "frames/*.png"
"""


def write_synthetic_session(folder: str | Path, results: pd.DataFrame, camera_file: str = "camera.yaml",
                            thresholds: str = "", with_ground_truth: bool = True) -> Path:
    """A session folder (session.toml, ground_truth.csv, results.csv) around ``results``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = SESSION_TOML.format(name=folder.name, camera=camera_file)
    (folder / "session.toml").write_text(text + ("\n[acceptance]\n" + thresholds if thresholds else ""))
    if with_ground_truth:
        gt = results[["frame", "image", "config", "true_depth_mm", "true_pitch_deg"]]
        gt.to_csv(folder / "ground_truth.csv", index=False)
    write_results_csv(results, folder / "results.csv")
    write_run_record(folder, len(results))
    return folder


def write_run_record(folder: Path, n_frames: int, complete: bool = True) -> Path:
    """The run record (``summary.json``) of results made up without frames: complete (or not) over
    ``n_frames``, with the fingerprint of ``results.csv`` and no inputs to compare."""
    from workbench.jsonio import write_json
    from workbench.sessions.fingerprint import sha_file

    record = {"format": 1, "type": "workbench-session-summary", "complete": bool(complete),
              "n_frames": int(n_frames), "inputs": {}, "results_sha256": sha_file(folder / "results.csv"),
              "note": "synthetic results (workbench.analysis.synthetic): no frames"}
    return write_json(folder / "summary.json", record, force=True)
