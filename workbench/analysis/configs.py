"""Statistics per configuration (a ``config`` label of ground_truth.csv, e.g.
one depth at one pitch), and the pitch groups the range test is split into."""

from __future__ import annotations

import numpy as np
import pandas as pd

from workbench.analysis.pose_errors import ERROR_QUANTITIES

STATS = ("mean", "median", "max", "std")


def config_labels(frames: pd.DataFrame) -> pd.Series:
    """The configuration of each frame: its ``config`` label, or (when empty)
    one made from its true depth and pitch, e.g. ``d1963_p45``."""
    label = frames["config"].astype(str).str.strip()
    depth = frames["true_depth_mm"].astype(float)
    pitch = frames["true_pitch_deg"].astype(float)
    made = [f"d{d:.0f}_p{p:g}" if np.isfinite(d) and np.isfinite(p) else
            (f"d{d:.0f}" if np.isfinite(d) else "all") for d, p in zip(depth, pitch)]
    return label.where(label != "", pd.Series(made, index=frames.index))


def _stats(values: pd.Series, prefix: str) -> dict:
    v = values.dropna().astype(float)
    if v.empty:
        return {f"{prefix}_{s}": np.nan for s in STATS}
    return {f"{prefix}_mean": v.mean(), f"{prefix}_median": v.median(), f"{prefix}_max": v.max(),
            f"{prefix}_std": v.std(ddof=1) if len(v) > 1 else 0.0}


def group_keys(frames: pd.DataFrame, by: str | None = None, pitch_step_deg: float = 1.0) -> pd.Series:
    """The group of each frame: its configuration (``by=None``), its true depth
    rounded to the mm (``"depth"``, e.g. ``d4000``), its pitch group
    (``"pitch"``, e.g. ``p45``) or the value of any other column."""
    if by is None or by == "config":
        return config_labels(frames)
    if by == "depth":
        d = frames["true_depth_mm"].astype(float)
        return pd.Series([f"d{v:.0f}" if np.isfinite(v) else "d?" for v in d], index=frames.index)
    if by == "pitch":
        p = frames["true_pitch_deg"].astype(float)
        return pd.Series([f"p{_group(v, pitch_step_deg):g}" if np.isfinite(v) else "p?" for v in p],
                         index=frames.index)
    if by not in frames.columns:
        raise KeyError(f"no column {by!r} to group by")
    return frames[by].astype(str)


def config_table(frames: pd.DataFrame, pitch_step_deg: float = 1.0, by: str | None = None) -> pd.DataFrame:
    """One row per configuration (or per group, see :func:`group_keys`),
    sorted by pitch group then true depth.

    ``frames`` is the output of :func:`workbench.analysis.frame_errors`.
    Columns: ``config``, ``depth_mm`` and ``pitch_deg`` (median truth over the
    configuration's frames), ``pitch_group_deg`` (pitch rounded to
    ``pitch_step_deg``), ``frames``, ``detected``, ``detection_rate`` (0..1),
    then for every error ``err_<q>_<unit>_{mean,median,max,std}`` over the
    detected frames, ``sigma_<q>_<unit>_mean`` (mean predicted 1-sigma) and
    ``within_3sigma_<q>`` (share of detected frames with error <= 3 sigma).
    """
    labels = group_keys(frames, by, pitch_step_deg)
    rows = []
    for label, g in frames.groupby(labels, sort=False):
        ok = g[g["ok"].astype(int) == 1]
        depth = float(g["true_depth_mm"].astype(float).median())
        pitch = float(g["true_pitch_deg"].astype(float).median())
        row = {"config": label, "depth_mm": depth, "pitch_deg": pitch,
               "pitch_group_deg": _group(pitch, pitch_step_deg),
               "frames": len(g), "detected": len(ok), "detection_rate": len(ok) / len(g)}
        for q, (_, _, err, sigma, _) in ERROR_QUANTITIES.items():
            row.update(_stats(ok[err], err))
            s = ok[sigma].astype(float)
            row[f"{sigma}_mean"] = s.mean() if s.notna().any() else np.nan
            both = ok[err].notna() & s.notna()
            row[f"within_3sigma_{q}"] = ((ok[err][both] <= 3 * s[both]).mean() if both.any() else np.nan)
        row.update(_stats(ok["err_rot_deg"], "err_rot_deg"))
        rows.append(row)
    table = pd.DataFrame(rows)
    return table.sort_values(["pitch_group_deg", "depth_mm", "config"], na_position="last",
                             kind="stable").reset_index(drop=True)


def _group(pitch_deg: float, step_deg: float) -> float:
    if not np.isfinite(pitch_deg):
        return np.nan
    return float(np.round(pitch_deg / step_deg) * step_deg) + 0.0  # +0.0 turns -0.0 into 0.0


def pitch_groups(configs: pd.DataFrame) -> list[float]:
    """The pitch groups present (deg), ascending; NaN (no true pitch) last."""
    g = configs["pitch_group_deg"].astype(float)
    out = sorted(float(v) for v in g.dropna().unique())
    return out + ([np.nan] if g.isna().any() else [])


def group_label(pitch_group_deg: float) -> str:
    """Human label of a pitch group, e.g. ``pitch 45°``."""
    return "all frames" if not np.isfinite(pitch_group_deg) else f"pitch {pitch_group_deg:g}°"
