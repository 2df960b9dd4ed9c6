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
from pathlib import Path

from workbench.errors import UserError

REQUIRED = ("true_depth_mm", "true_pitch_deg")
OPTIONAL = ("true_roll_deg", "true_yaw_deg", "true_x_mm", "true_y_mm")
TRUTH_COLUMNS = ("config", "frames", "image") + REQUIRED + OPTIONAL


def _parse_frames(text: str, where: str) -> list[int]:
    out = []
    for part in text.replace(" ", "").split(";"):
        if not part:
            continue
        try:
            if "-" in part:
                a, b = (int(v) for v in part.split("-", 1))
                if b < a or a < 0:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                if int(part) < 0:
                    raise ValueError
                out.append(int(part))
        except ValueError:
            raise UserError(f"{where}: frames {text!r} must be 0-based indices or ranges like 0-4;7")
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
        raise UserError(f"{where}: {col} = {text!r} is not a number")
    if not math.isfinite(v):
        raise UserError(f"{where}: {col} = {text!r} must be a finite number")
    return v


def load_ground_truth(path: str | Path, frame_names: list[str]) -> dict[int, dict]:
    """Frame index -> ``{"config": label, "true_...": value}`` for every frame the file names.

    ``frame_names`` are the session's frame names in order (image names, or ``video#i``).
    Missing columns, non-numeric or NaN values, labels that match no frame, frames beyond the
    source or named twice are :class:`UserError` s naming the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise UserError(f"{path}: no such ground-truth file; write one (see docs/sessions.md) or remove "
                        "ground_truth from session.toml")
    numbered = [(i, ln) for i, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise UserError(f"{path}: empty; needs a header line config,frames,true_depth_mm,true_pitch_deg")
    reader = csv.reader([ln for _, ln in numbered])
    header = [h.strip() for h in next(reader)]
    hline = numbered[0][0]
    missing = [c for c in ("config",) + REQUIRED if c not in header]
    if missing or not ({"frames", "image"} & set(header)):
        need = missing + ([] if {"frames", "image"} & set(header) else ["frames or image"])
        raise UserError(f"{path} line {hline}: missing column(s) {', '.join(need)}")
    unknown = [c for c in header if c not in TRUTH_COLUMNS]
    if unknown:
        raise UserError(f"{path} line {hline}: unknown column(s) {', '.join(unknown)}; "
                        f"allowed: {', '.join(TRUTH_COLUMNS)}")
    index_of = {n: i for i, n in enumerate(frame_names)}
    out: dict[int, dict] = {}
    for (lineno, _), values in zip(numbered[1:], reader):
        where = f"{path} line {lineno}"
        if len(values) != len(header):
            raise UserError(f"{where}: {len(values)} fields, the header has {len(header)}")
        rec = dict(zip(header, (v.strip() for v in values)))
        label = rec["config"]
        if not label:
            raise UserError(f"{where}: config label is empty")
        frames = []
        if rec.get("frames"):
            frames = _parse_frames(rec["frames"], where)
            beyond = [f for f in frames if f >= len(frame_names)]
            if beyond:
                raise UserError(f"{where}: frame {beyond[0]} does not exist (the source has "
                                f"{len(frame_names)} frames)")
        if rec.get("image"):
            frames += [index_of[n] for n in frame_names if fnmatch.fnmatchcase(n, rec["image"])]
        if not frames:
            raise UserError(f"{where}: configuration {label!r} matches no frame of the session")
        truth = {"config": label}
        for col in REQUIRED + OPTIONAL:
            truth[col] = _number(rec.get(col, ""), col, where, col in REQUIRED)
        for f in frames:
            if f in out:
                raise UserError(f"{where}: frame {f} ({frame_names[f]}) is already in configuration "
                                f"{out[f]['config']!r}")
            out[f] = truth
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


def put_truth_row(path: str | Path, config: str, frames: str, values: dict[str, float]) -> Path:
    """Give configuration ``config`` the ``frames`` (e.g. ``"12-21"``) and true ``values``
    (``true_*`` keys; NaN = not measured) in the ground-truth file at ``path``: its line is
    replaced, or appended (the file is made from :data:`TEMPLATE` when missing). Every other line -
    comments, other configurations, image patterns - stays as written. Atomic."""
    from workbench.fileio import write_text_atomic

    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.is_file() else TEMPLATE
    lines = text.splitlines()
    data = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    header = [h.strip() for h in next(csv.reader([lines[data[0]]]))]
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
