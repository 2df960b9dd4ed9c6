"""The marker-size study's plot (matplotlib, Agg) and PDF section (reportlab)."""

from __future__ import annotations

import io
import math

from reportlab.lib import colors
from reportlab.lib.pagesizes import A4, landscape
from reportlab.lib.units import cm
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Spacer

from workbench import __version__
from workbench.reports.acceptance import _styles, _table
from workbench.reports.figures import COLOURS, new_figure, png_bytes

MARKERS = {"caltag": "o", "apriltag": "s", "charuco": "^"}


def study_figure_png(result) -> bytes:
    """Left: maximum detectable depth (pitch 0 solid, 45 deg dashed) against
    marker size per family; right: mean depth error within the required depth."""
    t = result.table
    fig, (ax_r, ax_a) = new_figure(3.6, 2)
    for i, (family, g) in enumerate(t.groupby("family", sort=False)):
        g = g.sort_values("size_mm")
        colour, marker = COLOURS[i % len(COLOURS)], MARKERS.get(g["kind"].iloc[0], "o")
        ax_r.plot(g["size_mm"], g["max_depth_p0_mm"] / 1000, marker=marker, color=colour, label=family)
        ax_r.plot(g["size_mm"], g["max_depth_p45_mm"] / 1000, marker=marker, color=colour, linestyle="--",
                  alpha=0.7)
        ax_a.plot(g["size_mm"], g["mean_depth_err_mm"], marker=marker, color=colour, label=family)
    req = result.options["required_depth_mm"] / 1000
    ax_r.axhline(req, color="red", linewidth=1, linestyle=":")
    ax_r.text(0.01, req, f" required {req:g} m", color="red", fontsize=7, va="bottom",
              transform=ax_r.get_yaxis_transform())
    width = result.options["manipulator_width_mm"]
    for ax in (ax_r, ax_a):
        ax.axvline(width, color="grey", linewidth=1, linestyle=":")
        ax.set_xlabel("marker outer size (mm)", fontsize=9)
    ax_r.set_ylabel("max detectable depth (m)\nsolid: pitch 0°, dashed: pitch 45°", fontsize=8)
    ax_a.set_ylabel(f"mean |depth error| within {req:g} m (mm)", fontsize=8)
    ax_a.set_yscale("log")
    ax_r.legend(fontsize=6.5, loc="upper left")
    return png_bytes(fig)


def _f(v, digits=1, scale=1.0):
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v * scale:.{digits}f}"


def study_pdf(result, png: bytes) -> bytes:
    st = _styles()
    t = result.table
    o = result.options
    header = ["candidate", "plate mm", "fits", "points", "dot/cell mm", "max depth 0° m (model)", "max depth 45° m",
              "occluded posed right %", "mean |depth err| mm", "max mm", "predicted σ mm", "mean |pitch err| °",
              "max °", "predicted σ °"]
    rows = [header]
    extra = []
    for i, r in enumerate(t.itertuples(), start=1):
        more0 = "+" if r.beyond_tested_p0 else ""
        more45 = "+" if r.beyond_tested_p45 else ""
        model = f" ({_f(r.pred_max_depth_mm, 1, 1e-3)})" if math.isfinite(r.pred_max_depth_mm) else ""
        rows.append([r.candidate, _f(r.plate_mm, 0), "yes" if r.fits else "no", str(r.points), _f(r.feature_mm, 2),
                     _f(r.max_depth_p0_mm, 0, 1e-3) + more0 + model, _f(r.max_depth_p45_mm, 0, 1e-3) + more45,
                     _f(r.occlusion_rate, 0, 100), _f(r.mean_depth_err_mm, 1), _f(r.max_depth_err_mm, 1),
                     _f(r.pred_sigma_depth_mm, 1), _f(r.mean_pitch_err_deg, 2), _f(r.max_pitch_err_deg, 2),
                     _f(r.pred_sigma_pitch_deg, 2)])
        if r.candidate == result.recommended:
            extra.append(("BACKGROUND", (0, i), (-1, i), colors.HexColor("#d8f0dc")))
    img = Image(io.BytesIO(png))
    img.drawWidth, img.drawHeight = 22 * cm, img.imageHeight * 22 * cm / img.imageWidth
    depths = o["depths_mm"]
    story = [Paragraph("Marker-size study", st["h1"]),
             Paragraph(f"Camera: {o['camera']} (fx {o['fx_px']:.1f} px). Range sweep: true depths "
                       f"{', '.join(f'{d / 1000:g}' for d in depths)} m at "
                       f"pitch 0° and 45°, {o['frames_per_point']} frame(s) per point, the detector benchmark's noise; "
                       f"occlusion test: a disc of 0.2 × size over one outer corner at "
                       f"{o['occlusion_depth_mm'] / 1000:g} m. CALTag through the workbench detector, AprilTag 36h11 "
                       f"and ChArUco through cv2.aruco; the same pose core for all. Max depth rule: {o['rule']}. "
                       "A '+' means no tested depth failed.", st["body"]), Spacer(1, 0.2 * cm),
             _table(rows, [3.9 * cm, 1.2 * cm, 0.9 * cm, 1.1 * cm, 1.4 * cm, 2.3 * cm] + [1.65 * cm] * 8, font_size=6.5,
                    extra=extra),
             Spacer(1, 0.3 * cm), Paragraph(f"<b>Recommendation</b> (required depth {o['required_depth_mm'] / 1000:g} m, "
                                           f"manipulator {o['manipulator_width_mm']:g} mm): {result.recommendation}.",
                                           st["body"]),
             Paragraph("Measured decoding limit: " + (
                 f"{result.px_per_dot_limit:.2f} px per code dot (median over CALTag candidates of fx · dot / "
                 f"last detected depth; range {result.px_per_dot_range[0]:.2f}–{result.px_per_dot_range[1]:.2f})"
                 if math.isfinite(result.px_per_dot_limit) else "not measured: no CALTag range ended inside the sweep")
                 + f". Decode model of `marker fit` and the '(model)' ranges: {o.get('min_px_per_dot_model', 1.5):g} px "
                 "per dot. Predicted σ: the pose error budget at the required depth, pitch 0 (corners 0.05 px, the "
                 "camera's calibration covariance, a 0.5 mm ruler on the 100 mm scale bar)"
                 + (f"; {o['camera_note']}" if o.get("camera_note") else "") + ".",
                 st["body"]), Spacer(1, 0.2 * cm), img]
    buf = io.BytesIO()
    SimpleDocTemplate(buf, pagesize=landscape(A4), leftMargin=1.5 * cm, rightMargin=1.5 * cm, topMargin=1.5 * cm,
                      bottomMargin=1.5 * cm, title="Marker-size study", author=f"workbench {__version__}").build(story)
    return buf.getvalue()
