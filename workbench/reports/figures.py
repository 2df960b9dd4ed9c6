"""Matplotlib figures of the acceptance report (Agg canvas, no pyplot state).

Every figure is sized for an A4 page at 1:1 (17 cm wide), with axis labels
carrying units and configurations named by their true depth in metres.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from workbench.analysis.configs import config_labels, group_label, pitch_groups

WIDTH_IN = 6.7
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def new_figure(height_in: float = 3.4, ncols: int = 1, nrows: int = 1, **kw) -> tuple[Figure, list]:
    fig = Figure(figsize=(WIDTH_IN, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw).ravel()
    for ax in axes:
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3, linewidth=0.5)
    return fig, list(axes)


def png_bytes(fig: Figure, dpi: int = 200) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _detected(frames: pd.DataFrame) -> pd.DataFrame:
    return frames[frames["ok"].astype(int) == 1]


def _pitch_mask(series: pd.Series, pitch: float) -> pd.Series:
    return series.isna() if not np.isfinite(pitch) else series == pitch


def range_groups(configs: pd.DataFrame, min_depths: int = 3) -> list[float]:
    """Pitch groups tested at ``min_depths`` or more depths (the range tests)."""
    out = [p for p in pitch_groups(configs) if np.isfinite(p) and
           configs.loc[configs["pitch_group_deg"] == p, "depth_mm"].round().nunique() >= min_depths]
    return out or [p for p in pitch_groups(configs) if np.isfinite(p)][:1]


def error_boxes(frames: pd.DataFrame, configs: pd.DataFrame, err_col: str, label: str, unit: str,
                threshold: float | None = None) -> Figure:
    """Box plots of one absolute error grouped by depth configuration (left or
    top, boxes side by side per pitch group) and by pitch configuration —
    the paper's Fig. 8 (pitch) and Fig. 10 (depth)."""
    det = _detected(frames).assign(_config=lambda d: config_labels(d))
    groups, all_groups = range_groups(configs), pitch_groups(configs)
    depths = sorted(configs[configs["pitch_group_deg"].isin(groups)]["depth_mm"].dropna().round().unique())
    if len(all_groups) <= 3:
        ratio = [max(len(depths) * len(groups), 3), max(1.6 * len(all_groups), 2.5)]
        fig, (ax_d, ax_p) = new_figure(3.6, 2, width_ratios=ratio)
    else:  # a pitch sweep: its own row, so the pitch labels have room
        fig, (ax_d, ax_p) = new_figure(5.6, 1, 2)
    width = 0.8 / max(len(groups), 1)
    for gi, pitch in enumerate(groups):
        cfg = configs[_pitch_mask(configs["pitch_group_deg"], pitch)]
        data, pos = [], []
        for _, c in cfg.iterrows():
            v = det.loc[det["_config"] == c["config"], err_col].dropna().to_numpy()
            if len(v) and np.isfinite(c["depth_mm"]):
                data.append(v)
                pos.append(depths.index(round(c["depth_mm"])) + (gi - (len(groups) - 1) / 2) * width)
        if data:
            bp = ax_d.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False,
                              flierprops={"markersize": 2.5}, medianprops={"color": "black"})
            for box in bp["boxes"]:
                box.set(facecolor=COLOURS[gi % len(COLOURS)], alpha=0.55)
            ax_d.plot([], [], "s", color=COLOURS[gi % len(COLOURS)], alpha=0.55, label=group_label(pitch))
    ax_d.set_xticks(range(len(depths)), [f"{d / 1000:.2f}" for d in depths], rotation=60,
                    fontsize=8 if len(depths) <= 16 else 6)
    ax_d.set_xlabel("depth configuration: true depth (m)", fontsize=9)
    ax_d.set_ylabel(f"absolute {label} error ({unit})", fontsize=9)
    ax_d.legend(fontsize=7, loc="upper left")
    by_pitch = [(group_label(p), det.loc[_pitch_mask(det["_config"].map(
        configs.set_index("config")["pitch_group_deg"]), p), err_col].dropna().to_numpy()) for p in all_groups]
    by_pitch = [(n, v) for n, v in by_pitch if len(v)]
    if by_pitch:
        ax_p.boxplot([v for _, v in by_pitch], patch_artist=True, flierprops={"markersize": 2.5},
                     medianprops={"color": "black"})
        ax_p.set_xticks(range(1, len(by_pitch) + 1), [n.replace("pitch ", "") for n, _ in by_pitch])
    ax_p.set_xlabel("pitch configuration: true pitch", fontsize=9)
    if len(all_groups) > 3:
        ax_p.set_ylabel(f"absolute {label} error ({unit})", fontsize=9)
    for ax in (ax_d, ax_p):
        if threshold is not None:
            ax.axhline(threshold, color="red", linestyle="--", linewidth=1)
        ax.set_ylim(bottom=0)
    if threshold is not None:
        ax_p.text(0.98, threshold, f"limit {threshold:g} {unit}", color="red", fontsize=7, ha="right",
                  va="bottom", transform=ax_p.get_yaxis_transform())
    return fig


def depth_estimate(frames: pd.DataFrame, configs: pd.DataFrame, max_depths) -> Figure:
    """Estimated versus true depth per pitch group, maximum detectable depth
    marked (the paper's Fig. 6)."""
    groups = range_groups(configs)
    fig, axes = new_figure(3.4, max(len(groups), 1), sharey=True)
    det = _detected(frames).assign(_config=lambda d: config_labels(d))
    pg = det["_config"].map(configs.set_index("config")["pitch_group_deg"])
    lim = max(float(frames["true_depth_mm"].max()), float(det["depth_mm"].max() if len(det) else 0)) / 1000
    for ax, pitch, colour in zip(axes, groups, COLOURS):
        d = det[_pitch_mask(pg, pitch)]
        ax.plot([0, lim * 1.05], [0, lim * 1.05], color="grey", linewidth=0.8, label="estimate = truth")
        ax.plot(d["true_depth_mm"] / 1000, d["depth_mm"] / 1000, "o", markersize=3, color=colour,
                alpha=0.7, label="frames")
        m = next((m for m in max_depths if m.pitch_group_deg == pitch or
                  (not np.isfinite(pitch) and not np.isfinite(m.pitch_group_deg))), None)
        if m is not None and np.isfinite(m.depth_mm):
            ax.axvline(m.depth_mm / 1000, color="red", linestyle="--", linewidth=1)
            text = f"max detectable {m.depth_mm / 1000:.2f} m" + (" (or more)" if m.beyond_tested else "")
            ax.text(m.depth_mm / 1000, 0.03, text, rotation=90, color="red", fontsize=7, ha="right",
                    va="bottom", transform=ax.get_xaxis_transform())
        ax.set_title(group_label(pitch), fontsize=9)
        ax.set_xlabel("true depth (m)", fontsize=9)
        ax.set_xlim(0, lim * 1.05)
        ax.set_ylim(0, lim * 1.05)
    axes[0].set_ylabel("estimated depth (m)", fontsize=9)
    axes[0].legend(fontsize=7, loc="upper left")
    return fig


def detection_rate(configs: pd.DataFrame, max_depths, min_rate: float) -> Figure:
    """Detection rate (%) versus true depth per pitch group."""
    fig, (ax,) = new_figure(3.0)
    for pitch, colour in zip(range_groups(configs), COLOURS):
        c = configs[_pitch_mask(configs["pitch_group_deg"], pitch)].sort_values("depth_mm")
        ax.plot(c["depth_mm"] / 1000, 100 * c["detection_rate"], "o-", color=colour, markersize=4,
                label=group_label(pitch))
    ax.axhline(100 * min_rate, color="red", linestyle="--", linewidth=1)
    ax.text(0.01, 100 * min_rate, f" required {min_rate:.0%}", color="red", fontsize=7, va="bottom",
            transform=ax.get_yaxis_transform())
    ax.set_ylim(-3, 105)
    ax.set_xlabel("true depth (m)", fontsize=9)
    ax.set_ylabel("frames with a pose (%)", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    return fig


def sigma_honesty(frames: pd.DataFrame) -> Figure:
    """Measured absolute error against predicted 1-sigma, pitch and depth;
    an honest uncertainty puts ~99.7 % of the points under the 3-sigma line."""
    fig, axes = new_figure(3.3, 2)
    det = _detected(frames)
    for ax, (err, sig, name, unit) in zip(axes, (("err_pitch_deg", "sigma_pitch_deg", "pitch", "deg"),
                                                 ("err_depth_mm", "sigma_depth_mm", "depth", "mm"))):
        d = det[[err, sig]].astype(float).dropna()
        if len(d):
            top = float(max(d[sig].max() * 3.2, 1e-6))
            ax.plot(d[sig], d[err], "o", markersize=2.5, alpha=0.6, color=COLOURS[0], label="frames")
            ax.plot([0, top / 3.2], [0, top / 3.2], color="grey", linewidth=0.8, label="error = σ")
            ax.plot([0, top / 3.2], [0, top], color="red", linestyle="--", linewidth=1, label="error = 3σ")
            share = float((d[err] <= 3 * d[sig]).mean())
            ax.set_title(f"{name}: {share:.1%} within 3σ", fontsize=9)
            ax.legend(fontsize=7, loc="upper left")
        else:
            ax.set_title(f"{name}: no predicted σ in results", fontsize=9)
        ax.set_xlabel(f"predicted σ of {name} ({unit})", fontsize=9)
        ax.set_ylabel(f"measured |{name} error| ({unit})", fontsize=9)
    return fig
