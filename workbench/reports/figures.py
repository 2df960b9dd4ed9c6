"""Matplotlib figures of the acceptance report (Agg canvas, no pyplot state).

Every figure is sized for an A4 page at 1:1 (17 cm wide), with axis labels
carrying units: depths in m, errors in mm and degrees. Axes are scaled to the
data; acceptance limits are annotated lines.
"""

from __future__ import annotations

import io
import textwrap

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


def _max_depth_of(max_depths, pitch: float):
    return next((m for m in max_depths if m.pitch_group_deg == pitch or
                 (not np.isfinite(pitch) and not np.isfinite(m.pitch_group_deg))), None)


def max_depth_caption(m) -> str:
    """The maximum-depth finding of one pitch group with its rule, in words (m)."""
    from workbench.analysis.advice import max_depth_words
    return f"{group_label(m.pitch_group_deg)}: " + max_depth_words(m.depth_mm, m.beyond_tested, m.reason,
                                                                  m.first_failing_depth_mm)


def _unit(unit: str) -> str:
    return unit if unit == "°" else f" {unit}"


def _limit_line(ax, threshold: float | None, unit: str, top: float) -> None:
    """The acceptance limit as an annotated dashed line, or a note at the top when it
    lies above the data (the axis stays scaled to the errors)."""
    if threshold is None:
        return
    if threshold <= top:
        ax.axhline(threshold, color="red", linestyle="--", linewidth=1)
        ax.text(0.99, threshold, f"limit {threshold:g}{_unit(unit)}", color="red", fontsize=7, ha="right",
                va="bottom", transform=ax.get_yaxis_transform())
    else:
        ax.text(0.99, 0.97, f"limit {threshold:g}{_unit(unit)} (above the scale: all errors below it)",
                color="red", fontsize=7, ha="right", va="top", transform=ax.transAxes)


def error_boxes(frames: pd.DataFrame, configs: pd.DataFrame, err_col: str, label: str, unit: str,
                threshold: float | None = None, working_depth_mm: float | None = None) -> Figure:
    """Box plots of one absolute error: by depth configuration (boxes side by side per
    pitch group, the paper's Fig. 8 / Fig. 10) and by pitch configuration split into
    depth bands (within / beyond the working depth). The axis is scaled to the errors;
    the limit is an annotated line (or a note when it is above them); configurations
    beyond the working depth are shaded, those with no detection marked, n above each box."""
    det = _detected(frames).assign(_config=lambda d: config_labels(d))
    groups, all_groups = range_groups(configs), pitch_groups(configs)
    depths = sorted(configs[configs["pitch_group_deg"].isin(groups)]["depth_mm"].dropna().round().unique())
    fig, (ax_d, ax_p) = new_figure(6.4, 1, 2, height_ratios=[1.25, 1])
    width = 0.8 / max(len(groups), 1)
    values = det[err_col].astype(float).dropna()
    top = float(values.quantile(0.995) * 1.25) if len(values) else 1.0
    top = max(top, 1e-6)
    for gi, pitch in enumerate(groups):
        cfg = configs[_pitch_mask(configs["pitch_group_deg"], pitch)]
        colour = COLOURS[gi % len(COLOURS)]
        data, pos = [], []
        for _, c in cfg.iterrows():
            if not np.isfinite(c["depth_mm"]) or round(c["depth_mm"]) not in depths:
                continue
            x = depths.index(round(c["depth_mm"])) + (gi - (len(groups) - 1) / 2) * width
            v = det.loc[det["_config"] == c["config"], err_col].dropna().to_numpy()
            if len(v):
                data.append(v)
                pos.append(x)
                ax_d.text(x, min(float(np.max(v)), top) , f"{len(v)}", fontsize=5, ha="center", va="bottom",
                          color="0.3")
            else:
                ax_d.plot(x, 0, marker="x", color=colour, markersize=6)
                ax_d.text(x, 0.04 * top, "no\ndet.", fontsize=5, ha="center", va="bottom", color=colour)
        if data:
            bp = ax_d.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False,
                              flierprops={"markersize": 2.5}, medianprops={"color": "black"})
            for box in bp["boxes"]:
                box.set(facecolor=colour, alpha=0.55)
        ax_d.plot([], [], "s", color=colour, alpha=0.55, label=group_label(pitch))
    if working_depth_mm is not None:
        beyond = [i for i, d in enumerate(depths) if d > working_depth_mm * (1 + 1e-9)]
        if beyond:
            ax_d.axvspan(beyond[0] - 0.5, len(depths) - 0.5, color="0.85", zorder=0,
                         label=f"beyond the working depth ({working_depth_mm / 1000:g} m)")
    ax_d.set_xlim(-0.6, len(depths) - 0.4)
    digits = 1 if len({f"{d / 1000:.1f}" for d in depths}) == len(depths) else 2  # 1.96 and 2.00 differ
    ax_d.set_xticks(range(len(depths)), [f"{d / 1000:.{digits}f}" for d in depths], rotation=60,
                    fontsize=8 if len(depths) <= 16 else 6)
    ax_d.set_xlabel("depth configuration: true depth (m); n = frames with a pose above each box", fontsize=8)
    ax_d.set_ylabel(f"|{label} error| ({unit})", fontsize=9)
    ax_d.legend(fontsize=6.5, loc="upper left")
    # by pitch configuration, split by depth band
    cfg_pitch = det["_config"].map(configs.set_index("config")["pitch_group_deg"])
    cfg_depth = det["_config"].map(configs.set_index("config")["depth_mm"])
    bands = [("all depths", np.ones(len(det), bool))] if working_depth_mm is None else [
        (f"≤ {working_depth_mm / 1000:g} m", (cfg_depth <= working_depth_mm * (1 + 1e-9)).to_numpy()),
        (f"> {working_depth_mm / 1000:g} m", (cfg_depth > working_depth_mm * (1 + 1e-9)).to_numpy())]
    data, pos, names = [], [], []
    for pi, pitch in enumerate(all_groups):
        for bi, (band, mask) in enumerate(bands):
            v = det.loc[_pitch_mask(cfg_pitch, pitch).to_numpy() & mask, err_col].dropna().to_numpy()
            if len(v):
                x = pi * (len(bands) + 1) + bi
                data.append(v)
                pos.append(x)
                names.append(f"{group_label(pitch).replace('pitch ', '')}\n{band}")
                ax_p.text(x, min(float(np.max(v)), top), f"{len(v)}", fontsize=5, ha="center", va="bottom",
                          color="0.3")
    if data:
        ax_p.boxplot(data, positions=pos, patch_artist=True, flierprops={"markersize": 2.5},
                     medianprops={"color": "black"}, manage_ticks=False)
        ax_p.set_xticks(pos, [n.replace("\n", " ") for n in names], fontsize=6, rotation=60 if len(names) > 6 else 0)
    ax_p.set_xlabel("pitch configuration: true pitch, by depth band", fontsize=8)
    ax_p.set_ylabel(f"|{label} error| ({unit})", fontsize=9)
    for ax in (ax_d, ax_p):
        ax.set_ylim(0, top)
        _limit_line(ax, threshold, unit, top)
    return fig


def depth_error_vs_depth(frames: pd.DataFrame, configs: pd.DataFrame, max_depths,
                         threshold: float | None = None) -> Figure:
    """Signed depth error (estimate - truth, mm) against true depth (m) per range-test
    pitch group, with the maximum detectable depth drawn and its rule written under
    each panel: the errors stay readable (an estimate-vs-truth plot over 0-16 m hides them)."""
    groups = range_groups(configs)
    fig, axes = new_figure(3.6, max(len(groups), 1), sharey=True)
    det = _detected(frames).assign(_config=lambda d: config_labels(d))
    pg = det["_config"].map(configs.set_index("config")["pitch_group_deg"])
    signed = (det["depth_mm"].astype(float) - det["true_depth_mm"].astype(float))
    span = float(signed.abs().quantile(0.995) * 1.3) if signed.notna().any() else 1.0
    span = max(span, 1e-6)
    for ax, pitch, colour in zip(axes, groups, COLOURS):
        sel = _pitch_mask(pg, pitch)
        ax.axhline(0, color="grey", linewidth=0.8)
        ax.plot(det.loc[sel, "true_depth_mm"] / 1000, signed[sel], "o", markersize=2.5, color=colour, alpha=0.7,
                label="frames")
        m = _max_depth_of(max_depths, pitch)
        if m is not None and np.isfinite(m.depth_mm):
            ax.axvline(m.depth_mm / 1000, color="red", linestyle="--", linewidth=1)
            text = (f"at least {m.depth_mm / 1000:.1f} m" if m.beyond_tested
                    else f"max detectable {m.depth_mm / 1000:.1f} m")
            ax.text(m.depth_mm / 1000, 0.03, " " + text, rotation=90, color="red", fontsize=7, ha="right",
                    va="bottom", transform=ax.get_xaxis_transform())
        if m is not None and not m.beyond_tested and np.isfinite(m.first_failing_depth_mm):
            ax.axvspan(m.first_failing_depth_mm / 1000, ax.get_xlim()[1], color="0.88", zorder=0,
                       label="beyond the range")
            ax.text(0.02, 0.97, textwrap.fill(f"range ends: {m.first_failing_depth_mm / 1000:.1f} m failed "
                                              f"({m.ended_by}): {m.reason}", 40),
                    fontsize=6, color="red", ha="left", va="top", transform=ax.transAxes,
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
        if threshold is not None and threshold <= span:
            for sign in (1, -1):
                ax.axhline(sign * threshold, color="red", linewidth=0.8, linestyle=":")
        ax.set_title(group_label(pitch), fontsize=9)
        ax.set_xlabel("true depth (m)", fontsize=9)
        ax.set_ylim(-span, span)
        ax.set_xlim(left=0)
    axes[0].set_ylabel("depth error, estimate − truth (mm)", fontsize=9)
    axes[0].legend(fontsize=7, loc="lower left")
    return fig


def detection_rate(configs: pd.DataFrame, max_depths, min_rate: float) -> Figure:
    """Detection rate (%) versus true depth per pitch group, each group's maximum
    detectable depth marked on its curve."""
    fig, (ax,) = new_figure(3.0)
    for pitch, colour in zip(range_groups(configs), COLOURS):
        c = configs[_pitch_mask(configs["pitch_group_deg"], pitch)].sort_values("depth_mm")
        ax.plot(c["depth_mm"] / 1000, 100 * c["detection_rate"], "o-", color=colour, markersize=4,
                label=group_label(pitch))
        m = _max_depth_of(max_depths, pitch)
        if m is not None and np.isfinite(m.depth_mm):
            ax.axvline(m.depth_mm / 1000, color=colour, linestyle="--", linewidth=0.9)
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
