"""The site-acceptance report: one PDF (reportlab) a client signs, and beside
it ``acceptance.json`` (the report's summary, ``type = "workbench-acceptance-summary"``; not the
session's ``summary.json`` run record), ``configurations.csv`` and every figure as PNG.

Pages: 1 summary (verdict, headline figures with limits and margins, where the
required depth came from, camera / marker / calibration verdict, ambiguous
frames, what to do next, sign-off); 2 acceptance criteria; 3 accuracy by
configuration (paper Fig. 8 and 10); 4 working range (depth error against depth,
detection rate); 5 measured error against predicted sigma; 6 camera
calibration (quality and parameters); 7 appendix (per-configuration table).
Every page has "page x of y" and, for a simulated session, a SIMULATED DATA
watermark; a report on an incomplete or stale run (:attr:`Analysis.incomplete`)
says INCOMPLETE on its first page and in a banner across the top of every page.

Nothing is written until everything is built; then every file is written into
a temporary folder beside the report and renamed into place only when all are
complete (:func:`workbench.fileio.write_files_atomic`: a full disk leaves
nothing behind), and none is overwritten without ``force``.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import cm
from reportlab.platypus import (Image, KeepTogether, PageBreak, Paragraph, SimpleDocTemplate, Spacer, Table,
                                TableStyle)

from workbench import __version__
from workbench.analysis import Analysis, analyse_session
from workbench.calibration import verdict as cv
from workbench.analysis.advice import (ambiguous_text, camera_quality, is_synthetic, next_steps, threshold_source,
                                       working_range_text)
from workbench.analysis.configs import group_label
from workbench.reports.figures import max_depth_caption
from workbench.camera import CameraModel, load_camera
from workbench.errors import UserError
from workbench.analysis.run_status import report_staleness
from workbench.fileio import write_files_atomic
from workbench.jsonio import dumps
from workbench.parallel import ProgressCallback
from workbench.reports import figures

HEADINGS = ("Site-acceptance report", "2 Acceptance criteria", "3 Accuracy by configuration",
            "4 Working range", "5 Measured error against predicted uncertainty", "6 Camera calibration",
            "7 Appendix: configurations")
FIGURES = ("fig-pitch-error-boxes", "fig-depth-error-boxes", "fig-depth-error-vs-depth", "fig-detection-rate",
           "fig-sigma")
WATERMARK = "SIMULATED DATA"
PASS_GREEN, FAIL_RED = colors.HexColor("#1a7f37"), colors.HexColor("#c62828")
INCOMPLETE_AMBER = colors.HexColor("#b26a00")
VERDICT_COLOURS = {"PASS": PASS_GREEN, "FAIL": FAIL_RED, "INCOMPLETE": INCOMPLETE_AMBER}


@dataclass(frozen=True)
class ReportFiles:
    """Paths written by :func:`build_acceptance_report`."""

    pdf: Path
    acceptance_json: Path
    configurations_csv: Path
    figures: dict

    @property
    def figures_pattern(self) -> str:
        """The figures as one shell pattern, ``DIR/fig-*.png`` or ``DIR/STEM-fig-*.png``."""
        key, path = next(iter(self.figures.items()))  # keys are the FIGURES names, "fig-..."
        return str(path.with_name(path.name.removesuffix(f"{key}.png") + "fig-*.png"))

    def to_dict(self) -> dict:
        return {"pdf": str(self.pdf), "acceptance_json": str(self.acceptance_json),
                "configurations_csv": str(self.configurations_csv),
                "figures": {k: str(v) for k, v in self.figures.items()}}


def default_report_path(session_dir: str | Path) -> Path:
    """``SESSION/report/acceptance.pdf`` (its own folder: the run's summary.json stays untouched)."""
    return Path(session_dir) / "report" / "acceptance.pdf"


def output_paths(pdf: str | Path) -> ReportFiles:
    """The files of a report whose PDF is ``pdf``, all beside it. The default
    ``acceptance.pdf`` has ``acceptance.json``, ``configurations.csv`` and ``fig-*.png``; any
    other name prefixes them with its stem (``yard-1.pdf``: ``yard-1.json``,
    ``yard-1-configurations.csv``, ``yard-1-fig-*.png``), so two reports in one folder never
    share (or overwrite) a summary."""
    pdf = Path(pdf)
    if pdf.stem == "acceptance":
        return ReportFiles(pdf, pdf.parent / "acceptance.json", pdf.parent / "configurations.csv",
                           {name: pdf.parent / f"{name}.png" for name in FIGURES})
    stem = pdf.parent / pdf.stem
    return ReportFiles(pdf, Path(f"{stem}.json"), Path(f"{stem}-configurations.csv"),
                       {name: Path(f"{stem}-{name}.png") for name in FIGURES})


# ---- helpers -----------------------------------------------------------------------
def _fmt(value, digits: int = 2, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}{(' ' + unit) if unit else ''}"


def _styles():
    base = getSampleStyleSheet()
    return {"title": ParagraphStyle("t", parent=base["Title"], fontSize=22, leading=26),
            "h1": ParagraphStyle("h1", parent=base["Heading1"], fontSize=15, spaceBefore=4),
            "h2": ParagraphStyle("h2", parent=base["Heading2"], fontSize=11),
            "body": ParagraphStyle("b", parent=base["BodyText"], fontSize=9.5, leading=12.5),
            "small": ParagraphStyle("s", parent=base["BodyText"], fontSize=8, leading=10),
            "cell": ParagraphStyle("c", parent=base["BodyText"], fontSize=7.5, leading=9)}


def _table(rows, widths=None, font_size=8.5, header=True, extra=()):
    t = Table(rows, colWidths=widths, repeatRows=1 if header else 0, hAlign="LEFT")
    style = [("FONTSIZE", (0, 0), (-1, -1), font_size), ("GRID", (0, 0), (-1, -1), 0.4, colors.grey),
             ("VALIGN", (0, 0), (-1, -1), "MIDDLE"), ("TOPPADDING", (0, 0), (-1, -1), 2),
             ("BOTTOMPADDING", (0, 0), (-1, -1), 2)]
    if header:
        style += [("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#e8e8e8")),
                  ("FONTNAME", (0, 0), (-1, 0), "Helvetica-Bold")]
    t.setStyle(TableStyle(style + list(extra)))
    return t


def _image(png: bytes, width_cm: float = 17.0) -> Image:
    img = Image(io.BytesIO(png))
    scale = width_cm * cm / img.imageWidth
    img.drawWidth, img.drawHeight = width_cm * cm, img.imageHeight * scale
    return img


# ---- parts -------------------------------------------------------------------------
def _load_marker(path: str):
    if not path:
        return None, "not named in session.toml"
    try:
        from workbench.caltag.matfile import load_marker
        layout = load_marker(path)
    except (UserError, OSError, ValueError) as exc:
        return None, f"{Path(path).name} could not be read ({str(exc).split(': ')[-1]})"
    return layout, (f"CALTag {layout.rows} x {layout.cols}, {layout.kind} layout, square {layout.square_mm:g} mm, "
                    f"printed {layout.width_mm:.0f} x {layout.height_mm:.0f} mm ({Path(path).name})")


def _m(depth_mm: float) -> str:
    return "–" if not np.isfinite(depth_mm) else f"{depth_mm / 1000:.1f} m"


def _criterion_cells(c) -> tuple[str, str, str]:
    """(measured, required, margin) of a criterion in the report's units: ranges in m."""
    if c.unit == "mm" and c.name.startswith("max detectable depth"):
        measured = _m(c.measured)
        return measured, f"≥ {c.threshold / 1000:g} m", (_signed(c.margin / 1000, 1, "m")
                                                         if np.isfinite(c.margin) else "–")
    unit = "°" if c.unit == "deg" else f" {c.unit}"
    digits = 2 if c.unit == "deg" else 1
    cmp = "≤" if c.comparison == "<=" else "≥"
    return (_fmt(c.measured, digits) + unit if np.isfinite(c.measured) else "–", f"{cmp} {c.threshold:g}{unit}",
            _signed(c.margin, digits, unit.strip()) if np.isfinite(c.margin) else "–")


def _signed(value: float, digits: int, unit: str) -> str:
    return f"{value:+.{digits}f}{'' if unit == '°' else ' '}{unit}".rstrip()


def _verdict_cell(passed: bool, st):
    colour = "#1a7f37" if passed else "#c62828"
    return Paragraph(f'<font color="{colour}"><b>{"PASS" if passed else "FAIL"}</b></font>', st["cell"])


def _headline_rows(a: Analysis, st) -> list:
    """Headline figures: every criterion with its limit and margin, plus the error
    figures in the working range that are not criteria (shown without a limit)."""
    rows = [["figure", "measured", "limit", "margin", "result"]]
    for c in a.criteria:
        measured, required, margin = _criterion_cells(c)
        name = c.name
        m = next((m for m in a.max_depths if name == f"max detectable depth, {group_label(m.pitch_group_deg)}"), None)
        if m is not None and m.beyond_tested:
            measured = f"≥ {measured} (deepest tested)"
        rows.append([Paragraph(name, st["cell"]), Paragraph(measured, st["cell"]), required, margin,
                     _verdict_cell(c.passed, st)])
    err = a.summary()["errors_in_range"]
    shown = {c.name for c in a.criteria}
    for key, label, unit in (("pitch_deg", "pitch", "°"), ("depth_mm", "depth", " mm")):
        for stat in ("mean", "max"):
            name = f"{stat} |{label} error|"
            if name in shown:
                continue
            v = err[key][stat]
            rows.append([Paragraph(name, st["cell"]), (_fmt(v, 2 if unit == "°" else 1) + unit) if v is not None
                         else "–", "–", "–", "info"])
    ok_in_range = err["depth_mm"]["n"]
    rows.append([Paragraph("frames used (with a pose, in the working range)", st["cell"]),
                 f"{ok_in_range} of {len(a.frames)}", "–", "–", "info"])
    return rows


def _summary_page(a: Analysis, st, ctx: "ReportContext") -> list:
    info = a.info
    colour = VERDICT_COLOURS[a.verdict]
    verdict_style = ParagraphStyle("v", parent=st["title"], fontSize=30, leading=34, textColor=colour,
                                   alignment=0)
    n_pass = sum(c.passed for c in a.criteria)
    out = [Paragraph(HEADINGS[0], st["title"]),
           Paragraph(f"{info.get('name', '')} — {info.get('site', '') or 'site not named'}, "
                     f"{info.get('machine', '') or 'machine not named'}; session of {info.get('created', '') or '–'}, "
                     f"report of {a.created}", st["body"]), Spacer(1, 0.25 * cm),
           Paragraph(f"Overall result: {a.verdict}", verdict_style),
           *([Paragraph(f"<b>{a.incomplete_note()}</b>", st["body"])] if a.incomplete else []),
           Paragraph(f"{n_pass} of {len(a.criteria)} acceptance criteria met. Accuracy figures use the "
                     f"{working_range_text(a.thresholds.required_depth_mm)}.", st["body"]), Spacer(1, 0.2 * cm)]
    out.append(_table(_headline_rows(a, st), [6.6 * cm, 3.6 * cm, 2.4 * cm, 2.4 * cm, 2.0 * cm], font_size=8))
    req = a.thresholds.required_depth_mm
    if req is not None:
        out.append(Paragraph(f"Required working depth {req / 1000:g} m: from {ctx.required_from}.", st["small"]))
    out.append(Spacer(1, 0.2 * cm))
    rows = [["Camera", ctx.camera_text], ["Calibration", ctx.calibration_text], ["Marker", ctx.marker_text],
            ["Frames", f"{len(a.frames)} in {len(a.configs)} configurations, "
                       f"{int((a.frames['ok'].astype(int) == 1).sum())} with a pose"],
            ["Ambiguous frames", ambiguous_text(int(a.frames["ambiguous"].fillna(0).astype(int).sum())
                                                if "ambiguous" in a.frames else 0,
                                                flagged_in="in the frame results delivered with the run")],
            ["Operator", info.get("operator", "") or "–"], ["workbench", __version__]]
    out.append(_table([[k, Paragraph(str(v), st["cell"])] for k, v in rows], [3.2 * cm, 13.8 * cm], font_size=8,
                      header=False))
    if ctx.next_steps:
        out += [Paragraph("What to do next" if not a.passed else "Worth doing", st["h2"])]
        out += [Paragraph(f"• {step}", st["small"]) for step in ctx.next_steps]
    out += [Spacer(1, 0.3 * cm), _signoff(st), PageBreak()]
    return out


def _signoff(st) -> Table:
    rows = [["", "name", "signature", "date"], ["Prepared by", "", "", ""], ["Checked by", "", "", ""],
            ["Accepted by (client)", "", "", ""]]
    t = _table(rows, [3.6 * cm, 5.0 * cm, 5.0 * cm, 3.4 * cm], font_size=8)
    t.setStyle(TableStyle([("ROWBACKGROUNDS", (0, 1), (-1, -1), [colors.white]),
                           ("TOPPADDING", (0, 1), (-1, -1), 9), ("BOTTOMPADDING", (0, 1), (-1, -1), 9)]))
    return t


def _criteria_part(a: Analysis, st) -> list:
    rows = [["criterion", "measured", "required", "margin", "result"]]
    for c in a.criteria:
        measured, required, margin = _criterion_cells(c)
        rows.append([Paragraph(c.name, st["cell"]), measured, required, margin, _verdict_cell(c.passed, st)])
    out = [Paragraph(HEADINGS[1], st["h1"]), _table(rows, [6 * cm, 3 * cm, 3 * cm, 3 * cm, 2 * cm]),
           Spacer(1, 0.3 * cm),
           Paragraph(f"Accuracy criteria use the detected frames of the "
                     f"{working_range_text(a.thresholds.required_depth_mm)}. Margin = limit − measured for ≤ "
                     "rows and measured − limit for ≥ rows; a negative margin fails.", st["body"]),
           Paragraph("Notes", st["h2"])]
    for c in a.criteria:
        if c.note:
            out.append(Paragraph(f"<b>{c.name}</b>: {c.note}", st["small"]))
    out.append(Paragraph("Maximum detectable depth", st["h2"]))
    out += [Paragraph(max_depth_caption(m), st["body"]) for m in a.max_depths]
    out += [Spacer(1, 0.2 * cm), Paragraph(f"Rule: walking each pitch group from near to far, the range ends at "
                                            f"the first configuration that fails {a.thresholds.rule().describe()}; "
                                            "the maximum detectable depth is the configuration before it.",
                                            st["small"]), PageBreak()]
    return out


def _camera_part(camera: CameraModel | None, ctx: "ReportContext", st) -> list:
    out = [Paragraph(HEADINGS[5], st["h1"])]
    if camera is None:
        return out + [Paragraph(f"No calibration summary: {ctx.camera_text}", st["body"]), PageBreak()]
    q = camera_quality(camera)
    rows = [["quality figure", "value", "good when"],
            ["re-projection RMS", _fmt(q.rms_px, 3, "px") if q.rms_px is not None else "not recorded",
             f"≤ {cv.MARGINAL_RMS_PX:g} px"],
            ["image coverage of the views", f"{q.coverage:.0%}" if q.coverage is not None else "not recorded",
             f"≥ {cv.MARGINAL_COVERAGE:.0%}"],
            ["cross-validation (two halves)", _fmt(q.cross_validation_max_px, 2, "px")
             if q.cross_validation_max_px is not None else "not recorded", f"≤ {cv.MARGINAL_CROSS_PX:g} px"],
            ["views used", str(q.views_used) if q.views_used is not None else "not recorded",
             f"≥ {cv.MARGINAL_VIEWS}"]]
    out += [Paragraph(f"{ctx.camera_text}; {camera.width} x {camera.height} px, lens model "
                      f"{camera.describe_model()}. Verdict: <b>{q.verdict}</b>"
                      + (f" — {'; '.join(q.reasons)}" if q.reasons else "") + ".", st["body"]), Spacer(1, 0.2 * cm),
            _table(rows, [6 * cm, 4 * cm, 4 * cm]), Spacer(1, 0.3 * cm)]
    rows = [["parameter", "value", "± 1σ", "unit"]]
    for name, value in camera.params().items():
        sigma = camera.std.get(name)
        unit = "px" if name in ("fx", "fy", "cx", "cy") else "–"
        rows.append([name, f"{value:.6g}", f"{sigma:.3g}" if sigma is not None else "not recorded", unit])
    out += [_table(rows, [3 * cm, 4 * cm, 4 * cm, 2 * cm]), Spacer(1, 0.2 * cm),
            Paragraph("Principal point in OpenCV's 0-based pixel convention ((0, 0) = centre of the "
                      "top-left pixel); distortion coefficients in OpenCV's order for the lens model.", st["small"]),
            PageBreak()]
    return out


def _budget_part(a: Analysis, st) -> list:
    """The error budget (workbench.analysis.budget): each term's RMS 1-sigma per third of the depths,
    the dominant term, what would shrink it and why a term is unknown."""
    from workbench.analysis.budget import REMEDY, TERMS, UNKNOWN_REASON

    b = a.budget
    if b is None or not b.rows:
        return []
    if "corners" in b.unknown_terms:
        return [Paragraph("Error budget", st["h2"]), Paragraph(f"Not available: {UNKNOWN_REASON['corners']}.",
                                                               st["body"])]
    rows = [["depths", "quantity", "corners", "camera", "print", "reference", "total", "dominant"]]
    for r in b.rows:
        rows.append([f"{r.band} ({r.depth_mm / 1000:.1f} m)", f"{r.quantity}, {r.unit}"]
                    + [_fmt(r.sigma[t], 3) if math.isfinite(r.sigma[t]) else "unknown" for t in TERMS]
                    + [_fmt(r.total, 3), r.dominant])
    out = [Paragraph("Error budget", st["h2"]),
           Paragraph("Each pose's uncertainty is the sum of independent terms: corners (image noise of the "
                     "marker's points), camera (the calibration's uncertainty), print (the printed marker's "
                     "measured scale and flatness) and, for this comparison, the reference instruments (session.toml "
                     "[truth]). RMS 1-σ over the detected frames of each third of the tested depths; the camera and "
                     "print terms are the same in every frame, so more frames do not shrink them.", st["body"]),
           _table(rows, [2.6 * cm, 2.2 * cm] + [1.7 * cm] * 5 + [1.8 * cm], font_size=7.5)]
    for t in dict.fromkeys(r.dominant for r in b.rows if r.dominant):
        out.append(Paragraph(f"Where <b>{t}</b> dominates, it shrinks with {REMEDY[t]}.", st["small"]))
    for t in b.unknown_terms:
        out.append(Paragraph(f"<b>{t} term unknown</b>: {UNKNOWN_REASON[t]}.", st["small"]))
    return out


APPENDIX_COLUMNS = (("config", "config", None), ("depth m", "depth_mm", 1e-3), ("pitch °", "pitch_deg", 1),
                    ("n", "frames", None), ("det. %", "detection_rate", 100),
                    ("pitch err mean °", "err_pitch_deg_mean", 1), ("med. °", "err_pitch_deg_median", 1),
                    ("max °", "err_pitch_deg_max", 1), ("depth err mean mm", "err_depth_mm_mean", 1),
                    ("med. mm", "err_depth_mm_median", 1), ("max mm", "err_depth_mm_max", 1),
                    ("≤3σ pitch %", "within_3sigma_pitch", 100), ("≤3σ depth %", "within_3sigma_depth", 100))


def _appendix(a: Analysis, st) -> list:
    head = ParagraphStyle("hd", parent=st["cell"], fontSize=6.5, leading=7.5)
    name = ParagraphStyle("nm", parent=st["cell"], fontSize=6.5, leading=7.5)
    header = [Paragraph(f"<b>{h}</b>", head) for h, _, _ in APPENDIX_COLUMNS]
    rows = [header]
    for _, c in a.configs.iterrows():
        row = []
        for _, col, scale in APPENDIX_COLUMNS:
            v = c[col]
            if col == "config":
                row.append(Paragraph(str(v), name))
            else:
                row.append(str(v) if scale is None else _fmt(float(v) * scale, 0 if scale == 100 else
                                                                (1 if col == "depth_mm" else 2)))
        rows.append(row)
    widths = [3.0 * cm, 1.15 * cm, 1.15 * cm, 0.7 * cm] + [1.2 * cm] * (len(APPENDIX_COLUMNS) - 4)
    return [Paragraph(HEADINGS[6], st["h1"]), _table(rows, widths, font_size=7), Spacer(1, 0.3 * cm),
            Paragraph("Errors are the paper's Eq. 4/5 absolute errors |true − estimate| over the frames with a "
                      "pose; ≤3σ = share of frames whose error is within 3 times the predicted uncertainty.",
                      st["small"])]


# ---- assembly ----------------------------------------------------------------------
@dataclass(frozen=True)
class ReportContext:
    """What the pages say beyond the analysis: the camera, marker and calibration in
    words, where the required depth came from, the next steps, and page marks."""

    camera_text: str
    calibration_text: str
    marker_text: str
    required_from: str
    next_steps: tuple[str, ...]
    watermark: str = ""


def _load_camera(path: str) -> tuple[CameraModel | None, str]:
    if not path:
        return None, "not named in session.toml"
    try:
        cam = load_camera(path)
    except UserError as exc:
        return None, f"{Path(path).name} could not be read ({str(exc).split(': ')[-1]})"
    return cam, (f"{Path(path).name}: {cam.width} x {cam.height} px, fx {cam.fx:.1f} px"
                 + (f", calibrated {cam.date}" if cam.date else ""))


def report_context(a: Analysis, camera: CameraModel | None, camera_text: str, required_from: str) -> ReportContext:
    layout, marker_text = _load_marker(a.info.get("marker", ""))
    if camera is None:
        calibration = "no camera file"
    else:
        q = camera_quality(camera)
        calibration = (f"{q.verdict}" + (f": RMS {q.rms_px:.3f} px" if q.rms_px is not None else "")
                       + (f", coverage {q.coverage:.0%}" if q.coverage is not None else "")
                       + (f" ({'; '.join(q.reasons)})" if q.reasons else ""))
    return ReportContext(camera_text, calibration, marker_text, required_from,
                         tuple(next_steps(a, camera, layout)), WATERMARK if is_synthetic(a.info) else "")


def render_figures(a: Analysis) -> dict[str, bytes]:
    """Every figure of the report as PNG bytes, by name (see :data:`FIGURES`)."""
    th = a.thresholds
    made = {
        "fig-pitch-error-boxes": figures.error_boxes(a.frames, a.configs, "err_pitch_deg", "pitch", "°",
                                                     th.max_pitch_error_deg, th.required_depth_mm),
        "fig-depth-error-boxes": figures.error_boxes(a.frames, a.configs, "err_depth_mm", "depth", "mm",
                                                     th.max_depth_error_mm, th.required_depth_mm),
        "fig-depth-error-vs-depth": figures.depth_error_vs_depth(a.frames, a.configs, a.max_depths,
                                                                 th.max_depth_error_mm),
        "fig-detection-rate": figures.detection_rate(a.configs, a.max_depths, th.min_detection_rate),
        "fig-sigma": figures.sigma_honesty(a.frames),
    }
    return {name: figures.png_bytes(fig) for name, fig in made.items()}


def _draw_incomplete_banner(canvas, text: str) -> None:
    """An amber band across the top of the page with ``text`` (cut to fit one line)."""
    width = A4[0] - 4 * cm
    canvas.setFillColor(INCOMPLETE_AMBER)
    canvas.rect(2 * cm, A4[1] - 0.8 * cm, width, 0.5 * cm, stroke=0, fill=1)  # above the watermark line
    canvas.setFillColor(colors.white)
    canvas.setFont("Helvetica-Bold", 7.5)
    while text and canvas.stringWidth(text, "Helvetica-Bold", 7.5) > width - 0.4 * cm:
        text = text[:-2]
    canvas.drawString(2.2 * cm, A4[1] - 0.62 * cm, text)


def _page_marks(name: str, watermark: str, banner: str = ""):
    """A canvas class that draws, on every page once the count is known, the footer
    ("page x of y"), the watermark and the INCOMPLETE ``banner`` (keep it when redesigning)."""
    from reportlab.pdfgen.canvas import Canvas

    class MarkedCanvas(Canvas):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._pages: list[dict] = []

        def showPage(self):
            self._pages.append(dict(self.__dict__))
            self._startPage()

        def save(self):
            total = len(self._pages)
            for state in self._pages:
                self.__dict__.update(state)
                self._mark(total)
                super().showPage()
            super().save()

        def _mark(self, total: int) -> None:
            w, h = A4
            self.saveState()
            if watermark:
                self.setFillColor(colors.Color(0.85, 0.1, 0.1, alpha=0.16))
                self.setFont("Helvetica-Bold", 64)
                self.translate(w / 2, h / 2)
                self.rotate(40)
                self.drawCentredString(0, -22, watermark)
                self.rotate(-40)
                self.translate(-w / 2, -h / 2)
                self.setFillColor(colors.HexColor("#c62828"))
                self.setFont("Helvetica-Bold", 8)
                self.drawCentredString(w / 2, h - 1.1 * cm, f"{watermark}: rendered frames of a simulated "
                                                             "session, not a measurement on site")
            if banner:
                _draw_incomplete_banner(self, banner)
            self.setFillColor(colors.black)
            self.setFont("Helvetica", 7.5)
            self.drawString(2 * cm, 1.2 * cm, f"workbench {__version__} — site-acceptance report — {name}")
            self.drawRightString(w - 2 * cm, 1.2 * cm, f"page {self._pageNumber} of {total}")
            self.restoreState()

    return MarkedCanvas


def build_pdf(a: Analysis, pngs: dict[str, bytes], camera: CameraModel | None, ctx: ReportContext) -> bytes:
    """The report PDF as bytes."""
    st = _styles()
    story = _summary_page(a, st, ctx) + _criteria_part(a, st)
    story += [Paragraph(HEADINGS[2], st["h1"]),
              Paragraph("Absolute pitch error (the paper's Fig. 8) and absolute depth error (Fig. 10) per "
                        "frame: top, by depth configuration (one box per pitch group, n = frames); bottom, by "
                        "pitch configuration within and beyond the working depth. Boxes: quartiles and median; "
                        "whiskers 1.5 IQR; red dashed line: the acceptance limit (or a note when every error is "
                        "far below it); grey: beyond the working depth; x: no detection.", st["body"]),
              KeepTogether([Paragraph("Pitch error", st["h2"]), _image(pngs["fig-pitch-error-boxes"], 15.5)]),
              PageBreak(),
              KeepTogether([Paragraph("Depth error", st["h2"]), _image(pngs["fig-depth-error-boxes"], 15.5)]),
              PageBreak(), Paragraph(HEADINGS[3], st["h1"])]
    story += [Paragraph(max_depth_caption(m), st["body"]) for m in a.max_depths]
    story += [Paragraph("Depth error (estimate − truth) against true depth per pitch group; red dashed line: the "
                        "maximum detectable depth; dotted: ± the depth-error limit; grey: beyond the range.",
                        st["small"]),
              _image(pngs["fig-depth-error-vs-depth"]), Paragraph("Detection rate", st["h2"]),
              _image(pngs["fig-detection-rate"], 15.0), PageBreak(), Paragraph(HEADINGS[4], st["h1"]),
              Paragraph("Each detected frame's absolute error against the 1-σ uncertainty the pose core "
                        "predicted for it. If the uncertainty is honest about 99.7 % of the points lie "
                        "below the red 3σ line; many points above it mean σ is optimistic.", st["body"]),
              _image(pngs["fig-sigma"])] + _budget_part(a, st) + [PageBreak()]
    story += _camera_part(camera, ctx, st) + _appendix(a, st)
    name = a.info.get("name", "")
    buf = io.BytesIO()
    doc = SimpleDocTemplate(buf, pagesize=A4, leftMargin=2 * cm, rightMargin=2 * cm, topMargin=1.6 * cm,
                            bottomMargin=1.8 * cm, title=f"Site-acceptance report — {name}",
                            author=f"workbench {__version__}")
    doc.build(story, canvasmaker=_page_marks(name, ctx.watermark, a.incomplete_note()))
    return buf.getvalue()


def build_acceptance_report(a: Analysis, out_pdf: str | Path, force: bool = False,
                            progress: ProgressCallback | None = None,
                            required_from: str = "the workbench default") -> ReportFiles:
    """Write the PDF and, beside it, acceptance.json, configurations.csv and the figures (all or
    nothing: see the module docstring)."""
    files = output_paths(out_pdf)
    if files.pdf.suffix.lower() != ".pdf":
        raise UserError(f"{files.pdf}: the report must be a .pdf file; pass --out NAME.pdf")
    _check_not_the_session_files(files, a)
    _check_outputs(files, a, force)  # refuse before any work so nothing half-replaced is left
    step = lambda done: progress and progress(done, 4)  # noqa: E731
    step(0)
    camera, camera_text = _load_camera(a.info.get("camera", ""))
    pngs = render_figures(a)
    step(1)
    pdf = build_pdf(a, pngs, camera, report_context(a, camera, camera_text, required_from))
    step(2)
    summary = a.summary()
    summary["files"] = files.to_dict()
    summary["camera"] = ({"file": a.info.get("camera", ""), "rms_px": camera.rms_px, "params": camera.params(),
                          "std": camera.std} if camera is not None else {"file": a.info.get("camera", ""),
                                                                         "error": camera_text})
    contents = {files.figures[name]: png for name, png in pngs.items()}
    contents[files.configurations_csv] = a.configs.to_csv(index=False, float_format="%.6g").encode()
    contents[files.acceptance_json] = (dumps(summary, indent=2) + "\n").encode()
    contents[files.pdf] = pdf  # last: a PDF is only ever there with everything beside it
    step(3)
    write_files_atomic(contents)
    step(4)
    return files


def _check_not_the_session_files(files: ReportFiles, a: Analysis) -> None:
    """UserError if a report file would replace one of the session's own (``--out SESSION/summary.pdf``
    names its summary ``SESSION/summary.json``, the run record; even ``--force`` must not replace it)."""
    session = a.info.get("session_dir", "")
    if not session:
        return
    own = {(Path(session) / name).resolve() for name in ("summary.json", "results.csv", "points.csv", "session.toml")}
    for path in (files.pdf, files.acceptance_json, files.configurations_csv, *files.figures.values()):
        if path.resolve() in own:
            raise UserError(f"{files.pdf}: this report would write {path}, the session's own file; pass --out "
                            f"with another name (default {default_report_path(session)})")


def _check_outputs(files: ReportFiles, a: Analysis, force: bool) -> None:
    """UserError if a report is already there and ``force`` is not given (saying if it is stale)."""
    if force:
        return
    session = a.info.get("session_dir", "")
    for path in (files.pdf, files.acceptance_json, files.configurations_csv, *files.figures.values()):
        if path.exists():
            why = report_staleness(files.acceptance_json, session) if session else ""
            state = f" and is stale ({why})" if why else ""
            raise UserError(f"{path} already exists{state}; pass --force to overwrite it")


def write_session_report(session_dir: str | Path, out_pdf: str | Path | None = None,
                         thresholds: str | Path | None = None, force: bool = False,
                         progress: ProgressCallback | None = None,
                         overrides: dict | None = None,
                         allow_incomplete: bool = False) -> tuple[Analysis, ReportFiles]:
    """Analyse a run session and write its acceptance report (default
    ``SESSION/report/acceptance.pdf``); ``thresholds`` is a TOML/JSON file,
    ``overrides`` a mapping applied after it (see docs/reports.md). An incomplete or stale
    run is refused unless ``allow_incomplete`` (then the report says INCOMPLETE on every page).
    The session is locked while the report is built."""
    from workbench.analysis import read_session_info
    from workbench.sessions.lock import session_lock

    read_session_info(session_dir)  # a folder that is no session gets that message, and no lock file
    with session_lock(session_dir, "report"):
        analysis = analyse_session(session_dir, thresholds, overrides, allow_incomplete=allow_incomplete)
        out = Path(out_pdf) if out_pdf else default_report_path(session_dir)
        source = threshold_source("required_depth_mm", analysis.info.get("thresholds", {}), thresholds, overrides)
        return analysis, build_acceptance_report(analysis, out, force, progress, required_from=source)
