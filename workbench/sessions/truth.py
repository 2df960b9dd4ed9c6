"""``ground_truth.csv``: which frames show which configuration, and its true pose.

One line per configuration (or per image), comment lines start with ``#``::

    config,frames,true_depth_mm,true_pitch_deg,true_roll_deg,true_yaw_deg
    d1963_p0,0-4,1963,0,0,0
    d2471_p0,5-9;12,2471,0,,

Columns: ``config`` (label), and ``frames`` (0-based indices and inclusive ranges ``a-b``
separated by ``;``) **or** ``image`` (an image name or an ``fnmatch`` pattern such as
``d1963_*.png``); ``true_depth_mm`` and ``true_pitch_deg`` (required); optional
``true_roll_deg``, ``true_yaw_deg``, ``true_x_mm``, ``true_y_mm`` (empty = unknown).
Angles use the session's reference orientation (workbench.pose.angles); depth is z of the
board centre in the camera frame; x/y the board centre in the camera frame, mm.
"""

from __future__ import annotations

import csv
import fnmatch
import math
from dataclasses import dataclass, fields
from pathlib import Path

from workbench.errors import UserError

REQUIRED = ("true_depth_mm", "true_pitch_deg")
OPTIONAL = ("true_roll_deg", "true_yaw_deg", "true_x_mm", "true_y_mm")
TRUTH_COLUMNS = ("config", "frames", "image") + REQUIRED + OPTIONAL
#: plausibility bounds: a true value beyond them is a typo (1 km, one turn), not a measurement
MAX_LENGTH_MM = 1e6
MAX_ANGLE_DEG = 360.0


@dataclass(frozen=True)
class TruthRow:
    """The measured truth of one configuration (deg relative to the reference; mm, camera frame;
    NaN = not measured)."""

    config: str
    true_depth_mm: float
    true_pitch_deg: float
    true_roll_deg: float = math.nan
    true_yaw_deg: float = math.nan
    true_x_mm: float = math.nan
    true_y_mm: float = math.nan

    def values(self) -> dict[str, float]:
        """``{"true_depth_mm": ..., ...}``: the true_* fields by column name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name.startswith("true_")}


TRUE_FIELDS = tuple(f.name for f in fields(TruthRow) if f.name.startswith("true_"))


def check_label(label: str, where: str) -> str:
    """A configuration label names files and figure entries: no path separators or control characters."""
    if not label:
        raise UserError(f"{where}: config label is empty")
    if any(c in label for c in "/\\") or any(ord(c) < 32 for c in label) or label in (".", ".."):
        raise UserError(f"{where}: config label {label!r} may not contain '/', '\\' or control characters")
    return label


def _parse_frames(text: str, where: str, n_frames: int) -> list[int]:
    out: list[int] = []
    for part in text.replace(" ", "").split(";"):
        if not part:
            continue
        try:
            a, b = (int(v) for v in part.split("-", 1)) if "-" in part[1:] else (int(part), int(part))
        except ValueError:
            raise UserError(f"{where}: frames {text!r} must be 0-based indices or ranges like 0-4;7") from None
        if b < a or a < 0:
            raise UserError(f"{where}: frames {text!r} must be 0-based indices or ranges like 0-4;7")
        if b >= n_frames:  # checked before the list is built: 0-999999999 must not take the memory
            raise UserError(f"{where}: frame {max(a, n_frames)} does not exist (the source has "
                            f"{n_frames} frames)")
        out.extend(range(a, b + 1))
    return out


def _number(text: str, col: str, where: str, required: bool) -> float:
    text = (text or "").strip()
    if not text:
        if required:
            raise UserError(f"{where}: {col} is empty; give the measured value")
        return math.nan
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"{where}: {col} = {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UserError(f"{where}: {col} = {text!r} must be a finite number")
    limit = MAX_ANGLE_DEG if col.endswith("_deg") else MAX_LENGTH_MM
    if abs(v) > limit:
        raise UserError(f"{where}: {col} = {text} is beyond +-{limit:g}; give the measured value in "
                        f"{'degrees' if col.endswith('_deg') else 'millimetres'}")
    if col == "true_depth_mm" and v <= 0:
        raise UserError(f"{where}: true_depth_mm = {text} must be positive (the board is in front of the camera)")
    return v


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise UserError(f"{path}: no such ground-truth file; write one (see docs/sessions.md) or remove "
                        "ground_truth from session.toml") from None
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text (byte {exc.start}); save it as UTF-8") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the file ({exc.strerror or exc})") from None


@dataclass(frozen=True)
class TruthLine:
    """One data line of a ground-truth CSV: where it is (``"FILE line N"``, for errors), its
    configuration label, its cells by column and the frames it names."""

    where: str
    label: str
    cells: dict[str, str]
    frames: list[int]

    def number(self, col: str, required: bool = False) -> float:
        """The cell ``col`` as a checked number (NaN when empty and not required)."""
        return _number(self.cells.get(col, ""), col, self.where, required)


def read_truth_lines(path: str | Path, frame_names: list[str], required: tuple[str, ...],
                     allowed: tuple[str, ...]) -> list[TruthLine]:
    """The data lines of a ground-truth CSV (comment lines start with ``#``): the header must hold
    ``config``, ``frames`` or ``image`` and the ``required`` columns and nothing outside
    ``allowed``; every line must name frames of the session (``frames`` ranges or an ``image``
    pattern over ``frame_names``). One-marker and rig sessions (workbench.rig.truth) share it."""
    path = Path(path)
    lines = _read_lines(path)
    numbered = [(i, ln) for i, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise UserError(f"{path}: empty; needs a header line config,frames,{','.join(required) or 'true_...'}")
    try:
        reader = iter(list(csv.reader([ln for _, ln in numbered])))
    except csv.Error as exc:  # e.g. a field beyond csv's size limit
        raise UserError(f"{path}: not a readable CSV table ({exc}); fix the file") from None
    header = [h.strip() for h in next(reader)]
    hline = numbered[0][0]
    missing = [c for c in ("config",) + required if c not in header]
    if missing or not ({"frames", "image"} & set(header)):
        if len(header) == 1 and ";" in header[0]:
            raise UserError(f"{path} line {hline}: columns are separated by ';'; save the table comma-separated "
                            "(CSV with ',', as docs/sessions.md shows)")
        need = missing + ([] if {"frames", "image"} & set(header) else ["frames or image"])
        raise UserError(f"{path} line {hline}: missing column(s) {', '.join(need)}")
    unknown = [c for c in header if c not in allowed]
    if unknown:
        raise UserError(f"{path} line {hline}: unknown column(s) {', '.join(unknown)}; "
                        f"allowed: {', '.join(allowed)}")
    index_of = {n: i for i, n in enumerate(frame_names)}
    out = []
    for (lineno, _), values in zip(numbered[1:], reader):
        where = f"{path} line {lineno}"
        if len(values) != len(header):
            raise UserError(f"{where}: {len(values)} fields, the header has {len(header)}")
        rec = dict(zip(header, (v.strip() for v in values)))
        label = check_label(rec["config"], where)
        frames = _parse_frames(rec["frames"], where, len(frame_names)) if rec.get("frames") else []
        if rec.get("image"):
            frames += [index_of[n] for n in frame_names if fnmatch.fnmatchcase(n, rec["image"])]
        if not frames:
            raise UserError(f"{where}: configuration {label!r} matches no frame of the session")
        out.append(TruthLine(where, label, rec, frames))
    return out


def assign_frames(out: dict, line: TruthLine, truth, frame_names: list[str]) -> None:
    """``out[f] = truth`` for the line's frames; a frame already assigned is a UserError."""
    for f in line.frames:
        if f in out:
            raise UserError(f"{line.where}: frame {f} ({frame_names[f]}) is already in configuration "
                            f"{out[f].config!r}")
        out[f] = truth


def load_ground_truth(path: str | Path, frame_names: list[str]) -> dict[int, TruthRow]:
    """Frame index -> its configuration's :class:`TruthRow` for every frame the file names.

    ``frame_names`` are the session's frame names in order (image names, or ``video#i``).
    Missing columns, non-numeric, NaN or implausible values, labels that match no frame or hold
    path separators, frames beyond the source or named twice are :class:`UserError` s naming the
    file and line.
    """
    out: dict[int, TruthRow] = {}
    for line in read_truth_lines(path, frame_names, REQUIRED, TRUTH_COLUMNS):
        truth = TruthRow(line.label, **{col: line.number(col, col in REQUIRED) for col in REQUIRED + OPTIONAL})
        assign_frames(out, line, truth, frame_names)
    return out


def write_ground_truth(path: str | Path, configs: list[dict], force: bool = False) -> Path:
    """Write ``configs`` (dicts with config, frames, true_* keys) as ``ground_truth.csv``."""
    from workbench.fileio import write_text_atomic

    cols = ["config", "frames"] + list(REQUIRED) + [c for c in OPTIONAL if any(c in r for r in configs)]
    rows = [",".join(cols)]
    for r in configs:
        cells = []
        for c in cols:
            v = r.get(c, "")
            cells.append("" if isinstance(v, float) and math.isnan(v) else (f"{v:.6g}" if isinstance(v, float) else str(v)))
        rows.append(",".join(cells))
    head = "# ground truth: angles deg relative to the reference orientation; depth = z of board centre, mm\n"
    return write_text_atomic(path, head + "\n".join(rows) + "\n", force)


TEMPLATE = ("# ground truth: one line per configuration; frames = 0-based frame indices or ranges (0-4;7)\n"
            "# true_depth_mm: laser rangefinder to the board centre, mm; angles deg relative to the reference\n"
            "# orientation (empty = not measured); written by `workbench capture --config` and the live view\n"
            "config,frames,true_depth_mm,true_pitch_deg,true_roll_deg,true_yaw_deg\n")


def put_truth_row(path: str | Path, row: TruthRow, frames: str) -> Path:
    """Give configuration ``row.config`` the ``frames`` (e.g. ``"12-21"``) and ``row``'s true
    values (NaN = not measured) in the ground-truth file at ``path``: its line is replaced, or
    appended (the file is made from :data:`TEMPLATE` when missing). Every other line - comments,
    other configurations, image patterns - stays as written. Atomic."""
    from workbench.fileio import write_text_atomic

    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.is_file() else TEMPLATE
    lines = text.splitlines()
    data = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    header = [h.strip() for h in next(csv.reader([lines[data[0]]]))]
    config, values = row.config, row.values()
    unknown = [k for k, v in values.items() if k not in header and not (isinstance(v, float) and math.isnan(v))]
    if unknown or "frames" not in header:
        raise UserError(f"{path}: its header has no column {', '.join(unknown or ['frames'])}; add it, then record "
                        "the configuration again")
    cells = {"config": config, "frames": frames,
             **{k: "" if math.isnan(v) else f"{v:.6g}" for k, v in values.items()}}
    line = ",".join(cells.get(h, "") for h in header)
    same = [i for i in data[1:] if next(csv.reader([lines[i]]))[0].strip() == config]
    if same:
        lines[same[0]] = line
    else:
        lines.append(line)
    return write_text_atomic(path, "\n".join(lines) + "\n", force=True)
