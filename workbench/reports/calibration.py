"""The calibration diagnostics PDF (reportlab page layout, matplotlib figures, Agg).

Entry point: :func:`build_calibration_report(result, path)` for a
:class:`workbench.calibration.CalibrationResult`. Image axes use OpenCV
pixels ((0, 0) = centre of the top-left pixel, y down).
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
import numpy as np  # noqa: E402
from reportlab.lib import colors  # noqa: E402
from reportlab.lib.pagesizes import A4  # noqa: E402
from reportlab.lib.styles import getSampleStyleSheet  # noqa: E402
from reportlab.lib.units import mm  # noqa: E402
from reportlab.platypus import (Image, PageBreak, Paragraph, SimpleDocTemplate, Spacer, Table,  # noqa: E402
                                TableStyle)

from workbench.errors import UserError  # noqa: E402
from workbench.fileio import atomic_output  # noqa: E402
from workbench.imageio import grey8, read_image  # noqa: E402

FIG_W_MM = 170
N_THUMBS = 4


def _png(fig, width_mm: float = FIG_W_MM) -> Image:
    buf = io.BytesIO()
    fig.tight_layout()  # once, not bbox_inches="tight", which lays the figure out twice (half the PDF's time)
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    buf.seek(0)
    w, h = fig.get_size_inches()
    return Image(buf, width=width_mm * mm, height=width_mm * mm * h / w)


def _image_axes(ax, size, title):
    ax.set_xlim(-0.5, size[0] - 0.5)
    ax.set_ylim(size[1] - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x, px", fontsize=8)
    ax.set_ylabel("y, px", fontsize=8)
    ax.tick_params(labelsize=7)


# ---- figures --------------------------------------------------------------------
def fig_per_view(result):
    names = [Path(v.name).name for v in result.views] + [Path(n).name for n, _ in result.dropped]
    e = np.concatenate([result.fit.per_view_rms_px, [d for _, d in result.dropped]])
    colours = ["tab:blue"] * len(result.views) + ["tab:red"] * len(result.dropped)
    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.bar(range(len(e)), e, color=colours)
    handles = [ax.axhline(result.fit.rms_px, color="k", lw=0.8, ls="--",
                          label=f"overall {result.fit.rms_px:.3f} px")]
    if result.dropped:
        handles.append(Patch(color="tab:red", label="dropped (RMS when dropped)"))
        ax.set_yscale("log")
    ax.set_xticks(range(len(e)))
    ax.set_xticklabels(names, rotation=90, fontsize=6)
    ax.set_ylabel("view RMS, px")
    ax.set_title("Reprojection RMS per view", fontsize=9)
    ax.legend(handles=handles, fontsize=7)
    return fig


def fig_residuals(result, size):
    pts = np.vstack([v.image_px for v in result.views])
    res = np.vstack(result.residuals_px)
    mag = np.linalg.norm(res, axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    scale = 0.05 * max(size) / max(float(np.percentile(mag, 95)), 1e-9)
    axes[0].quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag, angles="xy",
                   scale_units="xy", scale=1, width=0.003, cmap="viridis")
    _image_axes(axes[0], size, f"Residual vectors (x{scale:.0f})")
    nc, nr = 16, max(int(round(16 * size[1] / size[0])), 1)
    c = np.clip((pts[:, 0] + 0.5) / size[0] * nc, 0, nc - 1).astype(int)
    r = np.clip((pts[:, 1] + 0.5) / size[1] * nr, 0, nr - 1).astype(int)
    total, count = np.zeros((nr, nc)), np.zeros((nr, nc))
    np.add.at(total, (r, c), mag)
    np.add.at(count, (r, c), 1)
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    im = axes[1].imshow(mean, extent=(-0.5, size[0] - 0.5, size[1] - 0.5, -0.5), cmap="magma")
    _image_axes(axes[1], size, "Mean residual magnitude, px")
    fig.colorbar(im, ax=axes[1], fraction=0.04)
    return fig


def fig_radial(result):
    pts = np.vstack([v.image_px for v in result.views])
    res = np.vstack(result.residuals_px)
    c = result.camera.K[:2, 2]
    d = pts - c
    radius = np.linalg.norm(d, axis=1)
    radial = np.sum(res * d, axis=1) / np.maximum(radius, 1e-9)
    prof = result.radial
    mids = 0.5 * (prof["edges_px"][1:] + prof["edges_px"][:-1])
    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.scatter(radius, radial, s=2, alpha=0.4, label="radial component")
    ax.plot(mids, prof["mean_px"], "r-o", ms=3, label="mean magnitude per bin")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("distance from principal point, px")
    ax.set_ylabel("residual, px")
    ax.set_title("Residual versus radius (a trend means the lens model is too simple)", fontsize=9)
    ax.legend(fontsize=7)
    return fig


def _map(ax, fig, grid, size, title, cmap="viridis"):
    gx, gy = grid["grid_x"], grid["grid_y"]
    im = ax.imshow(grid["map_px"], extent=(gx[0], gx[-1], gy[-1], gy[0]), cmap=cmap)
    _image_axes(ax, size, title)
    fig.colorbar(im, ax=ax, fraction=0.04)


def fig_maps(result, size):
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    axes = axes.ravel()
    counts = result.coverage["counts"]
    axes[0].imshow(counts > 0, extent=(-0.5, size[0] - 0.5, size[1] - 0.5, -0.5), cmap="Greens",
                        vmin=0, vmax=1.3)
    for v in result.views:
        axes[0].plot(v.image_px[:, 0], v.image_px[:, 1], ".", ms=1, color="k")
    _image_axes(axes[0], size, f"Coverage {result.coverage['fraction']:.0%} of cells")
    cv = result.cross_validation
    if cv is not None:
        _map(axes[1], fig, cv, size, f"Cross-validation difference, px (max {cv['max_px']:.2f})", "inferno")
    else:
        axes[1].text(0.5, 0.5, "too few views to cross-validate", ha="center", transform=axes[1].transAxes)
        axes[1].set_axis_off()
    u = result.uncertainty
    _map(axes[2], fig, u, size, f"Projection uncertainty 1σ at {u['working_distance_mm']:.0f} mm, px "
         f"(max {u['max_px']:.2f})", "plasma")
    axes[3].bar(range(len(result.tilt_deg)), result.tilt_deg, color="tab:gray")
    axes[3].set_title("Target tilt per view (normal vs optical axis), deg", fontsize=9)
    axes[3].set_xlabel("view", fontsize=8)
    axes[3].tick_params(labelsize=7)
    fig.tight_layout()
    return fig


def fig_thumbnails(result, worst: list[int]):
    fig, axes = plt.subplots(1, len(worst), figsize=(3 * len(worst), 2.8), squeeze=False)
    for ax, i in zip(axes[0], worst):
        view, res = result.views[i], result.residuals_px[i]
        try:
            ax.imshow(grey8(read_image(view.name)), cmap="gray", vmin=0, vmax=255)
        except UserError:
            pass  # the view's image is gone: draw the points alone
        proj = view.image_px - res
        ax.plot(view.image_px[:, 0], view.image_px[:, 1], "+", color="lime", ms=4, label="detected")
        ax.plot(proj[:, 0], proj[:, 1], "o", mfc="none", color="red", ms=3, label="reprojected")
        ax.set_title(f"{Path(view.name).name}: {result.fit.per_view_rms_px[i]:.3f} px", fontsize=8)
        ax.set_axis_off()
    axes[0][0].legend(fontsize=6, loc="lower left")
    return fig


# ---- document -------------------------------------------------------------------
def _summary_table(result):
    cam, s = result.camera, result.summary()
    o = result.options
    model = cam.describe_model()
    fixed = [n for n, on in (("aspect ratio", o.fix_aspect_ratio), ("principal point", o.fix_principal_point),
                             ("p1 = p2 = 0", o.zero_tangent), ("k3", o.fix_k3)) if on]
    cv = s["cross_validation_px"]
    rows = [["item", "value"],
            ["target", cam.target or "-"], ["image", f"{cam.width} x {cam.height} px"],
            ["model", model], ["fixed", ", ".join(fixed) or "none"],
            ["initial guess", "camera file" if o.guess is not None else "Zhang (closed form)"],
            ["reprojection RMS", f"{s['rms_px']:.4f} px"],
            ["views used / dropped / no target", f"{s['views_used']} / {len(result.dropped)} / {len(result.missing)}"],
            ["cross-validation (halves)",
             "n/a" if cv["max"] is None else f"max {cv['max']:.3f} px, RMS {cv['rms']:.3f} px"],
            ["coverage", f"{s['coverage']:.0%} of {o.grid_cells[0]} x {o.grid_cells[1]} cells"],
            ["projection uncertainty (1σ)", f"centre {result.uncertainty['centre_px']:.3f} px, corners "
             f"{result.uncertainty['corners_px']:.3f} px at {result.uncertainty['working_distance_mm']:.0f} mm"]]
    rows.append(["design effect (σ² scale)", result.covariance_scale_text().replace("sigmas", "σ")])
    rows.append(["parameter", "value ± σ   (95 % interval)"])
    for name, value in cam.params().items():
        if name in result.std:
            lo, hi = result.ci95[name]
            rows.append([name, f"{value:.6g} ± {result.std[name]:.3g}   ({lo:.6g} .. {hi:.6g})"])
        else:
            rows.append([name, f"{value:.6g}   (fixed)"])
    for name, e in result.dropped:
        rows.append(["dropped view", f"{Path(name).name}: RMS {e:.3f} px"])
    t = Table(rows, colWidths=[55 * mm, 115 * mm])
    t.setStyle(TableStyle([("FONTSIZE", (0, 0), (-1, -1), 8), ("GRID", (0, 0), (-1, -1), 0.3, colors.grey),
                           ("BACKGROUND", (0, 0), (-1, 0), colors.lightgrey),
                           ("BACKGROUND", (0, 11), (-1, 11), colors.lightgrey)]))
    return t


def _esc(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def build_calibration_report(result, path: str | Path, force: bool = False) -> Path:
    """Write the diagnostics PDF for ``result`` to ``path`` (atomic; no overwrite without force)."""
    size = result.camera.size
    styles = getSampleStyleSheet()
    v = result.verdict
    colour = {"GOOD": "#1a7f37", "MARGINAL": "#b08800", "REDO": "#cf222e"}.get(v.level, "#000000")
    story = [Paragraph("Camera calibration diagnostics", styles["Title"]),
             Paragraph(f'Verdict: <font color="{colour}"><b>{v.level}</b></font>', styles["Heading1"])]
    story += [Paragraph("• " + _esc(line), styles["BodyText"]) for line in v.reasons]
    story += [Spacer(1, 3 * mm), _summary_table(result), Spacer(1, 4 * mm),
              Paragraph("Which images to add", styles["Heading2"])]
    story += [Paragraph("• " + _esc(line), styles["BodyText"]) for line in result.next_views]
    story += [Paragraph("Recommendations", styles["Heading2"])]
    advice = result.recommendations or ["No figure is poor: the calibration can be trusted."]
    story += [Paragraph("• " + _esc(line), styles["BodyText"]) for line in advice]
    story += [PageBreak(), Paragraph("Residuals", styles["Heading2"]), _png(fig_per_view(result)),
              _png(fig_residuals(result, size)), _png(fig_radial(result)), PageBreak(),
              Paragraph("Coverage, cross-validation and projection uncertainty", styles["Heading2"]),
              _png(fig_maps(result, size)),
              Paragraph("Cross-validation: the views are split into two disjoint halves (even / odd), each "
                        "calibrated alone; the map is the pixel distance between the two models' projections "
                        "of the same ray after the best-fit rotation (fitted where the views saw the target; "
                        "blank where a half-model does not invert). Projection uncertainty: the covariance of "
                        "the whole solution, intrinsics and board poses (Gauss-Newton), propagated to a point "
                        "at the working distance on each pixel's ray, as mrcal does. It covers "
                        "noise only: a wrong lens model or a bent target shows in the cross-validation and "
                        "residual plots, not here.", styles["BodyText"])]
    worst = list(np.argsort(result.fit.per_view_rms_px)[::-1][:N_THUMBS])
    story += [Spacer(1, 4 * mm), Paragraph("Worst views (detected + and reprojected o)", styles["Heading2"]),
              _png(fig_thumbnails(result, worst))]
    with atomic_output(path, force) as tmp:
        SimpleDocTemplate(str(tmp), pagesize=A4, leftMargin=20 * mm, rightMargin=20 * mm,
                          topMargin=15 * mm, bottomMargin=15 * mm, title="Camera calibration diagnostics").build(story)
    return Path(path)
