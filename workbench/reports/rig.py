"""The rig report: joint-angle and tip accuracy of a rig session, as a PDF with its figures.

Parts: the verdict against the session's joint thresholds (``[acceptance] joint_deg``,
``tip_mm``), joint-angle error box plots per joint and per distance, the bucket-tip position
error, the working range of every joint (measured and the rig file's), sigma honesty (error
against the predicted sigma) and the gaps (frames where a joint had no angle, and why).
Input: a rig session that has been run (results.csv, summary.json; docs/rig.md).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import cm
from reportlab.platypus import Image, KeepTogether, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from workbench import __version__
from workbench.errors import UserError
from workbench.fileio import check_overwrite, write_files_atomic
from workbench.parallel import ProgressCallback
from workbench.reports.figures import COLOURS, new_figure, png_bytes
from workbench.rig.model import Rig
from workbench.sessions.rig_run import RESULTS_FILE, SUMMARY_FILE, load_rig_session, read_results

FIGURES = ("fig-joint-errors", "fig-joint-distance", "fig-tip-error", "fig-joint-sigma")


@dataclass(frozen=True)
class RigReportFiles:
    """The report PDF and its figures (PNG) beside it."""

    pdf: Path
    figures: dict[str, Path]


def report_files(pdf: str | Path) -> RigReportFiles:
    """The default ``rig.pdf`` has ``fig-*.png`` beside it; another name prefixes them with its
    stem (``boom.pdf``: ``boom-fig-*.png``), so two reports in one folder keep their own figures."""
    pdf = Path(pdf)
    prefix = "" if pdf.stem == "rig" else f"{pdf.stem}-"
    return RigReportFiles(pdf, {n: pdf.with_name(f"{prefix}{n}.png") for n in FIGURES})


# ---- figures ---------------------------------------------------------------------------------
def _errors(df: pd.DataFrame, joint: str) -> np.ndarray:
    e = pd.to_numeric(df[f"err_{joint}_deg"], errors="coerce").to_numpy(float)
    return e[np.isfinite(e)]


def joint_error_boxes(df: pd.DataFrame, joints: list[str], threshold: float) -> Figure:
    """Box plot of the absolute joint-angle error of every joint (frames with truth)."""
    fig, (ax,) = new_figure(3.0)
    data = [_errors(df, j) for j in joints]
    shown = [(j, d) for j, d in zip(joints, data) if d.size]
    if shown:
        ax.boxplot([d for _, d in shown], tick_labels=[f"{j}\n(n={d.size})" for j, d in shown], patch_artist=True,
                   flierprops={"markersize": 2.5}, medianprops={"color": "black"},
                   boxprops={"facecolor": COLOURS[0], "alpha": 0.5})
    ax.axhline(threshold, color="red", linestyle="--", linewidth=1, label=f"limit {threshold:g}°")
    ax.set_ylabel("|joint-angle error|, deg", fontsize=8)
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    return fig


def joint_distance_boxes(df: pd.DataFrame, joints: list[str], threshold: float) -> Figure:
    """Joint-angle error per distance (1 m bins of the joint's child marker), one colour per joint."""
    fig, (ax,) = new_figure(3.2)
    bins = sorted({float(np.round(v / 1000.0)) for j in joints
                   for v in pd.to_numeric(df[f"depth_{j}_mm"], errors="coerce").dropna()})
    width = 0.8 / max(len(joints), 1)
    for k, j in enumerate(joints):
        depth = pd.to_numeric(df[f"depth_{j}_mm"], errors="coerce").to_numpy(float)
        err = pd.to_numeric(df[f"err_{j}_deg"], errors="coerce").to_numpy(float)
        ok = np.isfinite(depth) & np.isfinite(err)
        data, pos = [], []
        for i, b in enumerate(bins):
            sel = ok & (np.round(depth / 1000.0) == b)
            if sel.any():
                data.append(err[sel])
                pos.append(i + (k - (len(joints) - 1) / 2) * width)
        if data:
            bp = ax.boxplot(data, positions=pos, widths=0.9 * width, patch_artist=True, manage_ticks=False,
                            flierprops={"markersize": 2}, medianprops={"color": "black"})
            for box in bp["boxes"]:
                box.set(facecolor=COLOURS[k % len(COLOURS)], alpha=0.55)
        ax.plot([], [], "s", color=COLOURS[k % len(COLOURS)], alpha=0.55, label=j)
    ax.set_xticks(range(len(bins)), [f"{b:g} m" for b in bins])
    ax.axhline(threshold, color="red", linestyle="--", linewidth=1)
    ax.set_xlabel("distance of the joint's child marker from the camera", fontsize=8)
    ax.set_ylabel("|joint-angle error|, deg", fontsize=8)
    ax.set_yscale("log")
    ax.legend(fontsize=7, ncols=len(joints))
    return fig


def tip_error_figure(df: pd.DataFrame, threshold: float) -> Figure:
    """The tip position error per frame (left) and its distribution (right)."""
    fig, (ax_f, ax_b) = new_figure(2.8, 2, width_ratios=[3, 1])
    e = pd.to_numeric(df["err_tip_mm"], errors="coerce").to_numpy(float)
    frames = df["frame"].to_numpy(int)
    ok = np.isfinite(e)
    ax_f.plot(frames[ok], e[ok], "o", markersize=3, color=COLOURS[1])
    ax_f.axhline(threshold, color="red", linestyle="--", linewidth=1)
    ax_f.set_xlabel("frame", fontsize=8)
    ax_f.set_ylabel("tip position error, mm", fontsize=8)
    if ok.any():
        ax_b.boxplot([e[ok]], tick_labels=[f"n={ok.sum()}"], medianprops={"color": "black"})
    ax_b.axhline(threshold, color="red", linestyle="--", linewidth=1)
    return fig


def sigma_figure(df: pd.DataFrame, joints: list[str]) -> Figure:
    """|error| against the predicted 1-sigma per joint, with the 3-sigma line."""
    fig, (ax,) = new_figure(3.0)
    top = 0.0
    for k, j in enumerate(joints):
        s = pd.to_numeric(df[f"sigma_{j}_deg"], errors="coerce").to_numpy(float)
        e = pd.to_numeric(df[f"err_{j}_deg"], errors="coerce").to_numpy(float)
        ok = np.isfinite(s) & np.isfinite(e) & (s > 0)
        if ok.any():
            ax.scatter(s[ok], e[ok], s=8, color=COLOURS[k % len(COLOURS)], label=j, alpha=0.7)
            top = max(top, float(s[ok].max()))
    if top > 0:
        x = np.array([0.0, top * 1.1])
        ax.plot(x, 3 * x, "r--", linewidth=1, label="3σ")
    ax.set_xlabel("predicted σ, deg", fontsize=8)
    ax.set_ylabel("|error|, deg", fontsize=8)
    ax.legend(fontsize=7)
    return fig


def render_figures(df: pd.DataFrame, joints: list[str], thresholds: dict) -> dict[str, bytes]:
    th_j, th_t = float(thresholds.get("joint_deg", math.nan)), float(thresholds.get("tip_mm", math.nan))
    return {"fig-joint-errors": png_bytes(joint_error_boxes(df, joints, th_j)),
            "fig-joint-distance": png_bytes(joint_distance_boxes(df, joints, th_j)),
            "fig-tip-error": png_bytes(tip_error_figure(df, th_t)),
            "fig-joint-sigma": png_bytes(sigma_figure(df, joints))}


# ---- the PDF ---------------------------------------------------------------------------------
def _num(v, digits: int = 3, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}f}{(' ' + unit) if unit else ''}"


def _styles() -> dict[str, ParagraphStyle]:
    base = getSampleStyleSheet()
    return {"title": ParagraphStyle("rt", parent=base["Title"], fontSize=20, leading=24),
            "h1": ParagraphStyle("rh1", parent=base["Heading1"], fontSize=14, spaceBefore=6),
            "body": ParagraphStyle("rb", parent=base["BodyText"], fontSize=9.5, leading=12.5)}


def _grid(rows, widths=None, extra=()) -> Table:
    t = Table(rows, colWidths=widths, repeatRows=1, hAlign="LEFT")
    t.setStyle(TableStyle([("FONTSIZE", (0, 0), (-1, -1), 8.5), ("GRID", (0, 0), (-1, -1), 0.4, colors.grey),
                           ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#e8e8e8")),
                           ("FONTNAME", (0, 0), (-1, 0), "Helvetica-Bold")] + list(extra)))
    return t


def _picture(png: bytes, width_cm: float = 17.0) -> Image:
    img = Image(io.BytesIO(png))
    img.drawHeight = img.imageHeight * width_cm * cm / img.imageWidth
    img.drawWidth = width_cm * cm
    return img


def _verdict_rows(summary: dict, joints: list[str]) -> tuple[list, list]:
    acc = summary.get("acceptance") or {}
    th = acc.get("thresholds", {})
    rows = [["quantity", "n", "mean error", "max error", "limit", "within 3σ", "result"]]
    marks = []
    for j in joints:
        s = summary["joints"][j]
        ok = None if not s["n_truth"] else s["error_deg_max"] <= th.get("joint_deg", math.inf)
        rows.append([f"{j} angle", s["n_truth"], _num(s["error_deg_mean"], unit="°"), _num(s["error_deg_max"], unit="°"),
                     _num(th.get("joint_deg"), 2, "°"), _num(s["within_3sigma"], 2), _mark(ok)])
        marks.append(ok)
    t = summary["tip"]
    ok = None if not t["n"] else t["error_mm_max"] <= th.get("tip_mm", math.inf)
    rows.append(["tip position", t["n"], _num(t["error_mm_mean"], 1, "mm"), _num(t["error_mm_max"], 1, "mm"),
                 _num(th.get("tip_mm"), 1, "mm"), "–", _mark(ok)])
    marks.append(ok)
    return rows, marks


def rig_verdict(summary: dict) -> str:
    """The report's verdict of a rig session's summary.json: ``INCOMPLETE`` when not every frame
    was processed (never PASS on part of a session), else ``PASS`` / ``FAIL`` against its
    thresholds, or ``NO TRUTH`` when nothing could be judged."""
    if not summary.get("complete"):
        return "INCOMPLETE"
    passed = (summary.get("acceptance") or {}).get("passed")
    return "NO TRUTH" if passed is None else ("PASS" if passed else "FAIL")


def _mark(ok) -> str:
    return "no truth" if ok is None else ("PASS" if ok else "FAIL")


def _range_rows(summary: dict, rig: Rig) -> list:
    rows = [["joint", "frames with angle", "gaps", "measured min", "measured max", "rig file range"]]
    for j in rig.joints:
        s = summary["joints"][j.name]
        lo, hi = s["range_deg"]
        rows.append([j.name, s["n"], s["n_gap"], _num(lo, 1, "°"), _num(hi, 1, "°"),
                     "–" if j.range_deg is None else f"{j.range_deg[0]:g}° … {j.range_deg[1]:g}°"])
    return rows


def _gap_rows(df: pd.DataFrame, rig: Rig) -> list:
    rows: list[list] = [["joint", "reason", "frames"]]
    for j in rig.joints:
        counts = df[f"gap_{j.name}"].astype(str).replace("nan", "")
        for reason, n in counts[counts != ""].value_counts().items():
            rows.append([j.name, Paragraph(str(reason), ParagraphStyle("g", fontSize=7.5, leading=9)), int(n)])
    return rows if len(rows) > 1 else rows + [["–", "no gaps", 0]]


def build_pdf(summary: dict, df: pd.DataFrame, rig: Rig, pngs: dict[str, bytes]) -> bytes:
    """The rig report PDF as bytes."""
    st = _styles()
    joints = [j.name for j in rig.joints]
    rows, _ = _verdict_rows(summary, joints)
    overall = rig_verdict(summary)
    colour = {"PASS": colors.HexColor("#2e7d32"), "FAIL": colors.HexColor("#c62828")}.get(overall, colors.grey)
    cal = rig.calibration
    cal_text = (f"calibrated from {cal.n_frames} frames of session {cal.session!r} on {cal.date} "
                f"(RMS {cal.rms_px:.3f} px; zero angles from {cal.angle_source})"
                + (f"; joint(s) NOT calibrated (too few frames in that session: drawn hinge, its prior σ): "
                   f"{', '.join(cal.joints_not_calibrated)}" if cal.joints_not_calibrated else "") if cal else
                "NOT calibrated: mounts and hinges as measured; sigmas include their stated uncertainty")
    incomplete = "" if summary.get("complete") else " — INCOMPLETE RUN: not every frame was processed"
    if rig.camera is not None:
        m = rig.camera.mount
        stated = (f"its σ includes the mount's stated {m.sigma_deg:g}° and {m.sigma_mm:g} mm"
                  if m.sigma_deg > 0 or m.sigma_mm > 0 else "its σ leaves out the mount's error (none stated)")
        incomplete += (f" The camera is fixed on link {rig.camera.link}: its measured mount defines the machine "
                       f"frame; the tip is reported in that frame and {stated}.")
    story = [Paragraph(f"Rig accuracy report — {summary.get('session', '')}", st["title"]),
             Paragraph(f"Site: {summary.get('site') or '–'}; machine: {summary.get('machine') or '–'}; rig "
                       f"{rig.name!r} ({len(rig.markers)} markers, {len(rig.joints)} joints); {cal_text}.{incomplete}",
                       st["body"]), Spacer(1, 6),
             _grid([[f"Verdict: {overall}"]], [17 * cm], [("BACKGROUND", (0, 0), (-1, -1), colour),
                                                          ("TEXTCOLOR", (0, 0), (-1, -1), colors.white),
                                                          ("FONTSIZE", (0, 0), (-1, -1), 14)]),
             Spacer(1, 6), _grid(rows), Spacer(1, 4),
             Paragraph(f"{summary.get('n_processed', 0)} of {summary.get('n_frames', 0)} frames processed; errors "
                       "are |true − estimate| of frames with true joint angles. A joint without a seen marker on "
                       "both its links is a gap, never a guess.", st["body"]),
             Paragraph("Joint-angle error", st["h1"]), _picture(pngs["fig-joint-errors"]),
             KeepTogether([Paragraph("Joint-angle error by distance", st["h1"]), _picture(pngs["fig-joint-distance"])]),
             KeepTogether([Paragraph("Tip position error", st["h1"]), _picture(pngs["fig-tip-error"])]),
             KeepTogether([Paragraph("Working range", st["h1"]), _grid(_range_rows(summary, rig))]),
             KeepTogether([Paragraph("Are the sigmas honest?", st["h1"]),
                           Paragraph("Each frame's error against its predicted σ (image noise, camera intrinsics "
                                     "and rig calibration). About 99.7 % of the points should lie below the red "
                                     "line if σ is honest.", st["body"]), _picture(pngs["fig-joint-sigma"], 15)]),
             KeepTogether([Paragraph("Gaps", st["h1"]), _grid(_gap_rows(df, rig), [2.5 * cm, 11.5 * cm, 2 * cm])])]

    def footer(canvas, doc):
        canvas.saveState()
        canvas.setFont("Helvetica", 7.5)
        canvas.drawString(2 * cm, 1.2 * cm, f"workbench {__version__} — rig report — {summary.get('session', '')}")
        canvas.drawRightString(A4[0] - 2 * cm, 1.2 * cm, f"page {doc.page}")
        canvas.restoreState()

    buf = io.BytesIO()
    SimpleDocTemplate(buf, pagesize=A4, leftMargin=2 * cm, rightMargin=2 * cm, topMargin=1.8 * cm,
                      bottomMargin=1.8 * cm, title=f"Rig accuracy report — {summary.get('session', '')}",
                      author=f"workbench {__version__}").build(story, onFirstPage=footer, onLaterPages=footer)
    return buf.getvalue()


def _check_fresh(session, summary: dict, folder: Path) -> None:
    """Refuse results made from other inputs than the session's files now hold (or edited since)."""
    from workbench.sessions.fingerprint import sha_file, truth_fingerprint
    from workbench.sessions.rig_run import setup_fingerprint

    fp = summary.get("fingerprints") or {}
    changed = []
    if fp.get("results_sha256") != sha_file(folder / RESULTS_FILE):
        changed.append("results.csv")
    recorded = fp.get("setup")
    recorded = recorded if isinstance(recorded, dict) else {}
    # tracking is the run's choice (run --no-track), not an input: compare with what the run used
    if fp.get("setup_sha256") != setup_fingerprint(session, track=bool(recorded.get("track"))):
        changed.append("the camera, rig or layout files or the pose options")
    if fp.get("truth_sha256") != truth_fingerprint(session.config.truth_path):
        changed.append("the ground truth")
    if changed:
        raise UserError(f"{folder}: the results are stale ({', '.join(changed)} changed since the run); "
                        f"rerun `workbench run {folder}` first")


def write_rig_report(session_dir: str | Path, out_pdf: str | Path | None = None, force: bool = False,
                     progress: ProgressCallback | None = None) -> tuple[dict, RigReportFiles]:
    """Write the rig report of a run rig session (default ``SESSION/report/rig.pdf``) and its
    figures beside it; refuses to overwrite without ``force``. Returns (summary, files)."""
    session = load_rig_session(session_dir)
    folder = session.folder
    summary_path = folder / SUMMARY_FILE
    if not (folder / RESULTS_FILE).is_file() or not summary_path.is_file():
        raise UserError(f"{folder}: not run yet (no results.csv / summary.json); run `workbench run {folder}` first")
    files = report_files(Path(out_pdf) if out_pdf else folder / "report" / "rig.pdf")
    if files.pdf.suffix.lower() != ".pdf":
        raise UserError(f"{files.pdf}: the report must be a .pdf file; pass --out NAME.pdf")
    for p in (files.pdf, *files.figures.values()):
        check_overwrite(p, force)
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    if summary.get("type") != "workbench-rig-session-summary":
        raise UserError(f"{summary_path}: not a rig session summary; rerun `workbench run {folder} --force`")
    _check_fresh(session, summary, folder)
    df = read_results(folder / RESULTS_FILE, session.rig)
    if progress:
        progress(0, 2)
    thresholds = (summary.get("acceptance") or {}).get("thresholds", {})
    pngs = render_figures(df, [j.name for j in session.rig.joints], thresholds)
    pdf = build_pdf(summary, df, session.rig, pngs)
    if progress:
        progress(1, 2)
    contents = {files.figures[name]: png for name, png in pngs.items()}
    contents[files.pdf] = pdf  # last: a PDF is only ever there with its figures beside it
    write_files_atomic(contents)
    if progress:
        progress(2, 2)
    return summary, files
