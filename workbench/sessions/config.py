"""``session.toml``: what a session folder holds and how to read and write it.

A session is a folder (docs/sessions.md)::

    SESSION/
      session.toml        # this file: metadata, camera, marker, frame source, thresholds
      ground_truth.csv    # optional: frames -> configuration label and true pose
      camera.yaml         # usually inside the folder (any path relative to it works)
      marker.json
      frames/*.png        # or a video file
      results.csv, summary.json, points.csv   # written by `workbench run`

Paths in the file are relative to the session folder. Read with :mod:`tomllib`; written by
the small writer below (flat tables of strings, numbers and booleans only).
"""

from __future__ import annotations

import datetime as _dt
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from workbench import defaults
from workbench.errors import UserError
from workbench.fileio import write_text_atomic
from workbench.sessions.instruments import Instruments, instruments_from_table, instruments_table

SESSION_FILE = "session.toml"
SESSION_FORMAT = 1

#: The ``[acceptance]`` table of a new session: the paper's figures (workbench.defaults).
DEFAULT_ACCEPTANCE = {"orientation_deg": defaults.MAX_PITCH_ERROR_DEG, "depth_mm": defaults.MAX_DEPTH_ERROR_MM}


@dataclass
class SessionConfig:
    """The content of ``session.toml``; paths as written (relative to ``folder``)."""

    folder: Path
    name: str
    camera: str = "camera.yaml"
    marker: str = "marker.json"
    images: str = ""          # glob relative to the folder, e.g. "frames/*.png"
    video: str = ""           # or a video file relative to the folder
    frame_rate_hz: float = math.nan
    reference_frame: str = ""  # image name or frame index whose pose is the angles' zero; "" = facing camera
    site: str = ""
    machine: str = ""
    operator: str = ""
    created: str = ""
    notes: str = ""
    acceptance: dict = field(default_factory=lambda: dict(DEFAULT_ACCEPTANCE))
    robust: bool = False       # Huber-loss refinement of the corner pose
    refine: str = "auto"       # whole-marker refinement: "auto" (when available), "on", "off"
    ground_truth: str = "ground_truth.csv"
    rig: str = ""              # a rig file: a rig session (docs/rig.md); "" = one marker
    truth: Instruments = field(default_factory=Instruments)   # [truth]: the reference instruments

    def path(self, rel: str) -> Path:
        """A path of the session file resolved against the folder."""
        p = Path(rel)
        return p if p.is_absolute() else self.folder / p

    @property
    def camera_path(self) -> Path:
        return self.path(self.camera)

    @property
    def marker_path(self) -> Path:
        return self.path(self.marker)

    @property
    def truth_path(self) -> Path:
        return self.path(self.ground_truth)

    def to_tables(self) -> dict:
        """The TOML tables of this config (see :func:`dumps_toml`)."""
        top = {"format": SESSION_FORMAT, "name": self.name, "site": self.site, "machine": self.machine,
               "operator": self.operator, "created": self.created, "notes": self.notes,
               "camera": self.camera, "marker": self.marker, "ground_truth": self.ground_truth,
               "reference_frame": self.reference_frame, **({"rig": self.rig} if self.rig else {})}
        frames: dict[str, str | float] = {"images": self.images, "video": self.video}
        if math.isfinite(self.frame_rate_hz):
            frames["frame_rate_hz"] = self.frame_rate_hz
        truth = instruments_table(self.truth)
        return {**top, "frames": frames, "acceptance": dict(self.acceptance),
                "pose": {"robust": self.robust, "refine": self.refine}, **({"truth": truth} if truth else {})}


# ---- TOML writer ----------------------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("TOML here holds finite numbers only")
        return repr(v)
    if isinstance(v, str):
        esc = v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
        return f'"{esc}"'
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(tables: dict) -> str:
    """TOML text of a dict of scalars and one level of sub-tables (dicts of scalars)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in tables.items() if not isinstance(v, dict)]
    for name, table in tables.items():
        if isinstance(table, dict):
            lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def save_session_config(cfg: SessionConfig, force: bool = False) -> Path:
    """Write ``session.toml`` into the session folder (atomic; no overwrite without force)."""
    header = ("# workbench session; paths are relative to this folder; see docs/sessions.md\n")
    return write_text_atomic(cfg.folder / SESSION_FILE, header + dumps_toml(cfg.to_tables()), force)


# ---- reader ---------------------------------------------------------------------------
_STR_KEYS = ("name", "site", "machine", "operator", "created", "notes", "camera", "marker",
             "ground_truth", "reference_frame", "rig")


def _line_of(text: str, key: str) -> int:
    for i, line in enumerate(text.splitlines(), 1):
        if line.strip().startswith(key):
            return i
    return 0


def _positive_number(v) -> bool:
    """A finite number > 0 that is a float's worth (TOML's integers are unbounded: 10**400 is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v)) and v > 0
    except OverflowError:
        return False


def _toml_string(bad, key: str, value) -> str:
    """A string value of session.toml; a file name or pattern never holds NUL (the OS refuses it
    at open), so that is one line here too."""
    if not isinstance(value, str):
        raise bad(key, "must be a quoted string")
    if "\x00" in value:
        raise bad(key, "holds a NUL character (\\u0000); write the plain file name")
    return value


def no_session_file(folder: Path) -> UserError:
    """The one-line error for a session folder without its session.toml (or a path that is a file)."""
    if folder.is_file():
        return UserError(f"{folder}: a file, not a session folder; give the folder that holds session.toml "
                         f"(e.g. {folder.parent})")
    hint = "" if folder.is_dir() else " (no such folder)"
    return UserError(f"{folder / SESSION_FILE}: no session file{hint}; create one with `workbench session new "
                     f"{folder}` or `workbench simulate session --out {folder}`")


def load_session_config(folder: str | Path) -> SessionConfig:
    """Read and validate ``FOLDER/session.toml``; errors name the file and line."""
    folder = Path(folder)
    path = folder / SESSION_FILE
    if not path.is_file():
        raise no_session_file(folder)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text (byte {exc.start}); save it as UTF-8") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML ({exc}); fix that line") from None

    def bad(key: str, why: str):
        line = _line_of(text, key)
        where = f" line {line}" if line else ""
        return UserError(f"{path}{where}: {key} {why}")

    fmt = data.get("format", SESSION_FORMAT)
    if isinstance(fmt, bool) or fmt != SESSION_FORMAT:
        raise bad("format", f"= {fmt!r} is not a session format this workbench reads (it reads "
                  f"format = {SESSION_FORMAT}); upgrade workbench or recreate the session")
    cfg = SessionConfig(folder=folder, name=folder.name)
    for key in _STR_KEYS:
        if key in data:
            v = data[key]
            if key == "reference_frame" and isinstance(v, int) and not isinstance(v, bool):
                v = str(v)
            setattr(cfg, key, _toml_string(bad, key, v))
    frames = data.get("frames", {})
    if not isinstance(frames, dict):
        raise bad("frames", "must be a table [frames]")
    for key in ("images", "video"):
        setattr(cfg, key, _toml_string(bad, key, frames.get(key, "")))
    if bool(cfg.images) == bool(cfg.video):
        raise bad("[frames]", "needs exactly one of images = \"frames/*.png\" or video = \"file.avi\"")
    if cfg.images:
        try:
            check_images_pattern(cfg.images)
        except ValueError as exc:
            raise bad("images", str(exc)) from None
    if "frame_rate_hz" in frames:
        v = frames["frame_rate_hz"]
        if not _positive_number(v):
            raise bad("frame_rate_hz", "must be a positive number (frames per second)")
        cfg.frame_rate_hz = float(v)
    acc = data.get("acceptance", {})
    if not isinstance(acc, dict):
        raise bad("acceptance", "must be a table [acceptance]")
    for key, v in acc.items():
        if v is False:  # a criterion turned off
            cfg.acceptance[key] = v
            continue
        if not _positive_number(v):
            raise bad(key, "must be a positive number (or false to turn the criterion off)")
        cfg.acceptance[key] = float(v)
    pose = data.get("pose", {})
    if not isinstance(pose, dict):
        raise bad("pose", "must be a table [pose]")
    if "robust" in pose:
        if not isinstance(pose["robust"], bool):
            raise bad("robust", "must be true or false")
        cfg.robust = pose["robust"]
    if "refine" in pose:
        if pose["refine"] not in ("auto", "on", "off"):
            raise bad("refine", 'must be "auto", "on" or "off"')
        cfg.refine = pose["refine"]
    truth = data.get("truth", {})
    if not isinstance(truth, dict):
        raise bad("truth", "must be a table [truth]")
    cfg.truth = instruments_from_table(truth, bad)
    return cfg


def check_images_pattern(pattern: str) -> str:
    """``pattern`` if it is a glob inside the session folder; ValueError saying why not."""
    p = pattern.replace("\\", "/")
    if p.startswith("/") or (len(p) > 1 and p[1] == ":"):
        raise ValueError(f"= {pattern!r} must be a pattern relative to the session folder, e.g. \"frames/*.png\"")
    if ".." in p.split("/"):
        raise ValueError(f"= {pattern!r} may not leave the session folder ('..'); copy the frames into it")
    return pattern


def _check_text(key: str, value: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError(f"--{key.replace('_', '-')}: not valid UTF-8 text; give plain text") from None
    return value


def new_session_config(folder: str | Path, *, name: str | None = None, camera: str = "camera.yaml",
                       marker: str = "marker.json", images: str = "", video: str = "",
                       **meta) -> SessionConfig:
    """A fresh config with today's date; ``images`` defaults to ``frames/*.png``.

    UserError for an images glob outside the folder, a frame rate that is not a positive number
    and text that is not UTF-8 (a non-UTF-8 command line).
    """
    folder = Path(folder)
    if not images and not video:
        images = "frames/*.png"
    try:
        check_images_pattern(images) if images else None
    except ValueError as exc:
        raise UserError(f"--images {exc}") from None
    rate = meta.get("frame_rate_hz")
    if rate is not None and not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise UserError(f"--frame-rate-hz {rate!r} must be a positive number of frames per second")
    for key in ("name", "camera", "marker", "images", "video"):
        _check_text(key, {"name": name or "", "camera": camera, "marker": marker, "images": images,
                          "video": video}[key])
    for key, value in meta.items():
        if isinstance(value, str):
            _check_text(key, value)
    return SessionConfig(folder=folder, name=name or folder.name, camera=camera, marker=marker,
                         images=images, video=video, created=_dt.datetime.now(_dt.timezone.utc)
                         .strftime("%Y-%m-%dT%H:%M:%SZ"), **meta)
