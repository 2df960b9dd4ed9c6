"""The rig file (TOML, ``"type" = "workbench-rig"``, format 1): read, validate, write.

Layout paths are relative to the rig file. The format is in docs/formats.md and docs/rig.md;
every error names the file, the table and the key, and says what to write instead. Writing
is atomic and refuses to overwrite without ``force``.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np

from workbench.caltag.matfile import load_marker
from workbench.caltag.multi import check_layouts
from workbench.errors import UserError
from workbench.fileio import write_text_atomic
from workbench.rig.model import CameraMount, Joint, Mount, Rig, RigCalibration, RigMarker, Tip
from workbench.rig.transforms import rotation, rotation_vector

RIG_FORMAT = 1
RIG_TYPE = "workbench-rig"
#: Marker, link and joint names: they name columns and calibration parameters ("boom.mount.rx").
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")


class _Reader:
    """Typed access to one table of the file, with errors that say where."""

    def __init__(self, path: Path, where: str, table: dict):
        self.path, self.where, self.table = path, where, table

    def error(self, key: str, why: str) -> UserError:
        return UserError(f"{self.path}: {self.where} {key} {why}")

    def string(self, key: str, default: str | None = None) -> str:
        v = self.table.get(key, default)
        if not isinstance(v, str) or not v.strip():
            raise self.error(key, "must be a non-empty quoted string")
        return v.strip()

    def name(self, key: str) -> str:
        v = self.string(key)
        if not NAME_PATTERN.match(v):
            raise self.error(key, f"= {v!r}: use letters, digits, _ and - only, starting with a letter")
        return v

    def number(self, key: str, default: float = math.nan, positive: bool = False) -> float:
        v = self.table.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (key in self.table and not math.isfinite(v)):
            raise self.error(key, "must be a finite number")
        if positive and key in self.table and v < 0:
            raise self.error(key, "must be >= 0")
        return float(v)

    def vector(self, key: str, n: int = 3) -> np.ndarray:
        if key not in self.table:
            raise self.error(key, f"is missing; give {n} numbers, e.g. {key} = [0.0, 0.0, 0.0]")
        return self.optional_vector(key, n)  # type: ignore[return-value]

    def optional_vector(self, key: str, n: int = 3) -> np.ndarray | None:
        if key not in self.table:
            return None
        v = self.table[key]
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                             and math.isfinite(x) for x in v)):
            raise self.error(key, f"must be a list of {n} finite numbers")
        return np.array(v, float)


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file (layout files are loaded and checked for clashing IDs)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such rig file; create one with `workbench rig new`")
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: invalid TOML ({exc}); fix that line")
    if data.get("type") != RIG_TYPE or data.get("format") != RIG_FORMAT:
        raise UserError(f"{path}: not a workbench rig file (type = \"{RIG_TYPE}\", format = {RIG_FORMAT}); "
                        "create one with `workbench rig new`")
    top = _Reader(path, "", data)
    markers = tuple(_marker(path, i, t) for i, t in enumerate(_tables(path, data, "marker")))
    joints = tuple(_joint(path, i, t) for i, t in enumerate(_tables(path, data, "joint", required=False)))
    tip = _tip(path, data["tip"]) if "tip" in data else None
    calibration = _calibration(path, data["calibration"]) if "calibration" in data else None
    camera = _camera(path, data["camera"]) if "camera" in data else None
    rig = Rig(top.string("name", path.stem), markers, joints, tip, calibration, path.parent, camera)
    _check_structure(path, rig)
    return with_reference_mount(rig)


def with_reference_mount(rig: Rig) -> Rig:
    """The rig with its reference marker (the first on the root link) mounted: when the file
    gives it no mount, the machine frame is that marker's board frame (identity, exact)."""
    on_root = rig.markers_on(rig.root)
    if not on_root or on_root[0].mount is not None:
        return rig
    return rig.with_mounts({on_root[0].name: Mount(np.eye(3), np.zeros(3), 0.0, 0.0)})


def _tables(path: Path, data: dict, key: str, required: bool = True) -> list[dict]:
    v = data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        raise UserError(f"{path}: {key} must be an array of tables [[{key}]]")
    if required and not v:
        raise UserError(f"{path}: no [[{key}]] tables; add one per {key}")
    return v


def _marker(path: Path, i: int, table: dict) -> RigMarker:
    r = _Reader(path, f"[[marker]] {i + 1}", table)
    name = r.name("name")
    r.where = f"[[marker]] {name!r}"
    layout_file = r.string("layout")
    layout_path = Path(layout_file) if Path(layout_file).is_absolute() else path.parent / layout_file
    try:
        layout = load_marker(layout_path)
    except UserError as exc:
        raise UserError(f"{path}: [[marker]] {name!r} layout: {exc}")
    rvec_deg, t = r.optional_vector("rotation_deg"), r.optional_vector("t_mm")
    if (rvec_deg is None) != (t is None):
        raise r.error("rotation_deg and t_mm", "go together: give both (the mount) or neither")
    mount = None
    if rvec_deg is not None and t is not None:
        mount = Mount(rotation(np.radians(rvec_deg)), t, r.number("sigma_deg", positive=True),
                      r.number("sigma_mm", positive=True))
    return RigMarker(name, r.name("link"), layout, layout_file, mount)


def _joint(path: Path, i: int, table: dict) -> Joint:
    r = _Reader(path, f"[[joint]] {i + 1}", table)
    name = r.name("name")
    r.where = f"[[joint]] {name!r}"
    axis = r.vector("axis")
    if not np.linalg.norm(axis) > 1e-9:
        raise r.error("axis", "must not be zero; give the hinge direction in the parent link frame")
    rng = r.optional_vector("range_deg", 2)
    if rng is not None and not rng[0] < rng[1]:
        raise r.error("range_deg", "must be [min, max] with min < max")
    parent, child = r.name("parent"), r.name("child")
    if parent == child:
        raise r.error("child", "must differ from parent")
    return Joint(name, parent, child, r.vector("point_mm"), axis / np.linalg.norm(axis),
                 None if rng is None else (float(rng[0]), float(rng[1])))


def _tip(path: Path, table) -> Tip:
    if not isinstance(table, dict):
        raise UserError(f"{path}: tip must be a table [tip] with link and point_mm")
    r = _Reader(path, "[tip]", table)
    return Tip(r.string("link"), r.vector("point_mm"))


def _camera(path: Path, table) -> CameraMount:
    """``[camera]``: the camera fixed on a link (``link``) with its mount ``rotation_deg``,
    ``t_mm`` (``X_link = R X_cam + t``) and the mount's stated ``sigma_deg`` / ``sigma_mm``
    (default 0: exact; they enter the tip's sigma); no mount: the camera frame is the machine frame."""
    if not isinstance(table, dict):
        raise UserError(f"{path}: camera must be a table [camera] with link, rotation_deg and t_mm")
    r = _Reader(path, "[camera]", table)
    rvec_deg, t = r.optional_vector("rotation_deg"), r.optional_vector("t_mm")
    if (rvec_deg is None) != (t is None):
        raise r.error("rotation_deg and t_mm", "go together: give both (the camera's mount) or neither")
    R = np.eye(3) if rvec_deg is None else rotation(np.radians(rvec_deg))
    return CameraMount(r.name("link"), Mount(R, np.zeros(3) if t is None else t, r.number("sigma_deg", 0.0, True),
                                             r.number("sigma_mm", 0.0, True)))


#: The [camera] table's optional mount sigmas, shown commented when the file states none (default 0).
CAMERA_SIGMA_TEMPLATE = ["# sigma_deg = 0.3   # optional 1-sigma of the measured mount (deg per axis, mm per coordinate);",
                         "# sigma_mm = 8.0    #   default 0, not stated. They enter the tip's sigma, not the joint angles'"]


def _calibration(path: Path, table) -> RigCalibration:
    if not isinstance(table, dict):
        raise UserError(f"{path}: calibration must be a table [calibration]")
    r = _Reader(path, "[calibration]", table)
    names = table.get("names", [])
    cov = np.asarray(table.get("covariance", []), float)
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)) or \
            cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)):
        raise r.error("covariance", "must be a square matrix over names (rerun `workbench rig calibrate`)")
    missing = table.get("joints_not_calibrated", [])
    if not (isinstance(missing, list) and all(isinstance(n, str) for n in missing)):
        raise r.error("joints_not_calibrated", "must be a list of joint names (rerun `workbench rig calibrate`)")
    return RigCalibration(str(table.get("session", "")), str(table.get("date", "")),
                          int(r.number("n_frames", 0)), r.number("rms_px"), tuple(names), cov,
                          str(table.get("angle_source", "")), tuple(missing))


def _check_structure(path: Path, rig: Rig) -> None:
    """Unique names, a tree of links with one root, markers on known links, distinct IDs."""
    for kind, names in (("marker", [m.name for m in rig.markers]), ("joint", [j.name for j in rig.joints])):
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise UserError(f"{path}: [[{kind}]] name {dup[0]!r} is used twice; names must be unique")
    children = [j.child for j in rig.joints]
    twice = sorted({c for c in children if children.count(c) > 1})
    if twice:
        raise UserError(f"{path}: link {twice[0]!r} is the child of two joints; each link hangs from one hinge")
    roots = sorted({j.parent for j in rig.joints} - set(children))
    if rig.joints and len(roots) != 1:
        raise UserError(f"{path}: the joints must form one chain or tree from one root link (found roots "
                        f"{', '.join(roots) or 'none: a loop'})")
    mentioned = {j.parent for j in rig.joints} | set(children)
    links = set(rig.links()) if rig.joints else {rig.markers[0].link}
    if rig.joints and links != mentioned:
        raise UserError(f"{path}: the joints hold a loop; each link hangs from one hinge, down from the root")
    for m in rig.markers:
        if m.link not in links:
            raise UserError(f"{path}: [[marker]] {m.name!r} is on link {m.link!r}, which no joint connects; "
                            f"links are {', '.join(sorted(links))}")
    if rig.camera is not None:
        _check_camera(path, rig)
    unknown = [n for n in (rig.calibration.joints_not_calibrated if rig.calibration else ())
               if n not in {j.name for j in rig.joints}]
    if unknown:
        raise UserError(f"{path}: [calibration] joints_not_calibrated names {unknown[0]!r}, which is not a "
                        f"[[joint]] of the rig; rerun `workbench rig calibrate`")
    if rig.tip is not None and rig.tip.link not in links:
        raise UserError(f"{path}: [tip] link {rig.tip.link!r} is not a link of the rig")
    try:
        check_layouts(rig.layouts, [m.name for m in rig.markers])
    except UserError as exc:
        raise UserError(f"{path}: {exc}")


def _check_camera(path: Path, rig: Rig) -> None:
    """A camera on the machine sits on the root link and is then the frame's reference: no
    marker on that link (its mount would be a second, conflicting definition)."""
    cam = rig.camera
    assert cam is not None
    if cam.link != rig.root:
        raise UserError(f"{path}: [camera] link {cam.link!r} must be the root link {rig.root!r} (a camera on the "
                        "cab); a camera on a moving link is not supported")
    on_root = rig.markers_on(cam.link)
    if on_root:
        raise UserError(f"{path}: [[marker]] {on_root[0].name!r} is on link {cam.link!r}, which carries the camera; "
                        "the camera's mount defines the machine frame there - remove that marker (or the [camera] "
                        "table for a camera off the machine)")


# ---- writing ------------------------------------------------------------------------------
def _num(v: float) -> str:
    if not math.isfinite(v):
        raise ValueError("the rig file holds finite numbers only")
    return repr(float(v))


def _vec(v) -> str:
    return "[" + ", ".join(_num(x) for x in np.ravel(v)) + "]"


def _str(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def rig_text(rig: Rig, folder: Path | None = None) -> str:
    """The rig file's text; layout paths relative to ``folder`` (default: the rig's own)."""
    folder = Path(folder) if folder is not None else rig.folder
    lines = ["# workbench rig: markers on the links of a machine; see docs/rig.md",
             "# mounts: X_link = R(rotation_deg) X_board + t_mm (rotation vector, deg); joint axes in the parent "
             "link frame", f"format = {RIG_FORMAT}", f'type = "{RIG_TYPE}"', f"name = {_str(rig.name)}"]
    for m in rig.markers:
        lines += ["", "[[marker]]", f"name = {_str(m.name)}", f"link = {_str(m.link)}",
                  f"layout = {_str(_relative(rig.folder, m.layout_file, folder))}"]
        if m.mount is not None:
            lines += [f"rotation_deg = {_vec(np.degrees(rotation_vector(m.mount.R)))}",
                      f"t_mm = {_vec(m.mount.t_mm)}"]
            lines += [f"{k} = {_num(v)}" for k, v in (("sigma_deg", m.mount.sigma_deg),
                                                      ("sigma_mm", m.mount.sigma_mm)) if math.isfinite(v)]
    for j in rig.joints:
        lines += ["", "[[joint]]", f"name = {_str(j.name)}", f"parent = {_str(j.parent)}",
                  f"child = {_str(j.child)}", f"point_mm = {_vec(j.point_mm)}", f"axis = {_vec(j.axis)}"]
        if j.range_deg is not None:
            lines.append(f"range_deg = {_vec(j.range_deg)}")
    if rig.camera is not None:
        cam = rig.camera
        lines += ["", "# the camera fixed on the root link: X_link = R(rotation_deg) X_cam + t_mm; it defines the "
                  "machine frame", "[camera]", f"link = {_str(cam.link)}",
                  f"rotation_deg = {_vec(np.degrees(rotation_vector(cam.mount.R)))}", f"t_mm = {_vec(cam.mount.t_mm)}"]
        stated = [f"{k} = {_num(v)}" for k, v in (("sigma_deg", cam.mount.sigma_deg), ("sigma_mm", cam.mount.sigma_mm))
                  if math.isfinite(v) and v > 0]
        lines += stated or CAMERA_SIGMA_TEMPLATE
    if rig.tip is not None:
        lines += ["", "[tip]", f"link = {_str(rig.tip.link)}", f"point_mm = {_vec(rig.tip.point_mm)}"]
    c = rig.calibration
    if c is not None:
        lines += ["", "# written by `workbench rig calibrate`: covariance of the calibrated parameters "
                  "(rad and mm; names in docs/rig.md)", "[calibration]", f"session = {_str(c.session)}",
                  f"date = {_str(c.date)}", f"n_frames = {int(c.n_frames)}", f"rms_px = {_num(c.rms_px)}",
                  f"angle_source = {_str(c.angle_source)}",
                  *([f"joints_not_calibrated = [{', '.join(_str(n) for n in c.joints_not_calibrated)}]  "
                     "# too few frames: drawn hinge, prior sigma"] if c.joints_not_calibrated else []),
                  "names = [" + ", ".join(_str(n) for n in c.names) + "]",
                  "covariance = [" + ",\n  ".join(_vec(row) for row in np.asarray(c.covariance)) + "]"]
    return "\n".join(lines) + "\n"


def _relative(old_folder: Path, layout_file: str, new_folder: Path) -> str:
    p = Path(layout_file)
    if p.is_absolute():
        return str(p)
    target = (Path(old_folder) / p).resolve()
    return Path(os.path.relpath(target, Path(new_folder).resolve())).as_posix()


def save_rig(rig: Rig, path: str | Path, force: bool = False) -> Path:
    """Write ``rig`` to ``path`` atomically (layout paths made relative to its folder);
    refuses to overwrite an existing file without ``force``."""
    path = Path(path)
    return write_text_atomic(path, rig_text(rig, path.parent), force)
