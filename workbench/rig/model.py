"""The rig: markers fixed to the links of a machine, hinges between the links, a tip.

Frames and conventions (docs/rig.md):

* Every link has a frame (mm). The **root** link (the one that is no joint's child, e.g. the
  cab) carries the machine's frame. A child link's frame coincides with its parent's when the
  joint angle is 0, so a child link's points are given "as at zero angle" in parent terms.
* A **joint** is a hinge: the line through ``point_mm`` along the unit ``axis``, both in the
  parent link's frame; at angle θ the child's points map into the parent's frame by the
  rotation by θ about that line (right-handed about ``axis``): ``X_parent = H(θ) X_child``.
* A marker's **mount** is the pose of its board frame (workbench's board frame: origin at the
  bottom-left saddle point, z out of the printed face) on its link:
  ``X_link = R X_board + t_mm``.
* The **tip** (e.g. the bucket's cutting edge) is a point on one link; its position is
  reported in the root frame.
* A **camera mount** (optional): the camera fixed on the root link (a camera on the cab, which
  slews with it), the pose of the camera frame on that link, ``X_link = R X_cam + t_mm``. It
  then defines the machine frame, as the reference marker does for a camera on a tripod.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.rig.transforms import hinge, transform


@dataclass(frozen=True)
class Mount:
    """Pose of a marker's board frame on its link (``X_link = R X_board + t_mm``) and the
    1-sigma of each rotation axis (deg) and coordinate (mm) as measured or calibrated
    (NaN: unknown)."""

    R: np.ndarray
    t_mm: np.ndarray
    sigma_deg: float = math.nan
    sigma_mm: float = math.nan

    @property
    def T(self) -> np.ndarray:
        """4 x 4 transform board -> link."""
        return transform(self.R, self.t_mm)


@dataclass(frozen=True)
class RigMarker:
    """One marker of the rig: its name, the link it is fixed to, its layout (and the layout
    file as the rig file names it) and its mount (None: not measured, not calibrated)."""

    name: str
    link: str
    layout: Layout
    layout_file: str
    mount: Mount | None = None


@dataclass(frozen=True)
class Joint:
    """A hinge from ``parent`` to ``child``: a point on the axis and the unit axis, both in the
    parent link frame (mm); ``range_deg`` the working range (min, max) or None."""

    name: str
    parent: str
    child: str
    point_mm: np.ndarray
    axis: np.ndarray
    range_deg: tuple[float, float] | None = None

    def transform(self, angle_rad: float) -> np.ndarray:
        """``T_parent_child`` at ``angle_rad``."""
        return hinge(self.point_mm, self.axis, angle_rad)


@dataclass(frozen=True)
class Tip:
    """A point of interest (mm) on ``link`` (e.g. the bucket's cutting edge)."""

    link: str
    point_mm: np.ndarray


@dataclass(frozen=True)
class CameraMount:
    """The camera fixed on ``link`` (the root): ``mount`` is the pose of the camera frame on it,
    ``X_link = R X_cam + t_mm`` (OpenCV camera frame: x right, y down, z along the view)."""

    link: str
    mount: Mount

    @property
    def T_cam_link(self) -> np.ndarray:
        """4 x 4 transform link -> camera (the inverse of the mount)."""
        R, t = self.mount.R, self.mount.t_mm
        return transform(R.T, -R.T @ t)


@dataclass(frozen=True)
class RigCalibration:
    """What a mount calibration found: the session, when, over how many frames, the RMS
    re-projection error, and the covariance of the calibrated parameters (named, in
    :func:`workbench.rig.chain.parameter_names` order). ``joints_not_calibrated``: joints the
    session saw too little of, kept at their drawn hinge with its prior uncertainty."""

    session: str
    date: str
    n_frames: int
    rms_px: float
    names: tuple[str, ...]
    covariance: np.ndarray = field(repr=False)
    angle_source: str = ""  # where the joint angles' zero came from
    joints_not_calibrated: tuple[str, ...] = ()

    def not_calibrated_note(self) -> str:
        """What a status line adds for :attr:`joints_not_calibrated` ("" when every joint was)."""
        missing = self.joints_not_calibrated
        return f"; joint(s) NOT calibrated (too few frames): {', '.join(missing)}" if missing else ""


@dataclass(frozen=True)
class Rig:
    """A rig (see module doc). ``folder`` resolves the layout files named in the rig file."""

    name: str
    markers: tuple[RigMarker, ...]
    joints: tuple[Joint, ...]
    tip: Tip | None = None
    calibration: RigCalibration | None = None
    folder: Path = Path(".")
    camera: CameraMount | None = None  # the camera fixed on the root link (None: a camera off the machine)

    # ---- structure -------------------------------------------------------------------
    @property
    def root(self) -> str:
        """The link that is no joint's child (the machine frame)."""
        children = {j.child for j in self.joints}
        links = [j.parent for j in self.joints if j.parent not in children] or [m.link for m in self.markers]
        return links[0]

    def links(self) -> list[str]:
        """Every link, root first, each parent before its children."""
        out = [self.root]
        for link in out:
            out += [j.child for j in self.joints if j.parent == link]
        return out

    def joint_to(self, link: str) -> Joint | None:
        """The joint whose child is ``link`` (None for the root)."""
        return next((j for j in self.joints if j.child == link), None)

    def joint(self, name: str) -> Joint:
        return next(j for j in self.joints if j.name == name)

    def chain(self, link: str) -> list[Joint]:
        """The joints from the root to ``link``, root side first."""
        out: list[Joint] = []
        j = self.joint_to(link)
        while j is not None:
            out.insert(0, j)
            j = self.joint_to(j.parent)
        return out

    def joint_name_to(self, link: str) -> str | None:
        """The name of the joint whose child is ``link`` (None for the root)."""
        j = self.joint_to(link)
        return None if j is None else j.name

    def mount_of(self, name: str) -> Mount:
        """The mount of marker ``name``; :class:`UserError` when it has none."""
        mount = self.marker(name).mount
        if mount is None:
            raise UserError(f"marker {name} has no mount; measure it into the rig file or run `workbench rig "
                            "calibrate`")
        return mount

    def markers_on(self, link: str) -> list[RigMarker]:
        return [m for m in self.markers if m.link == link]

    def marker(self, name: str) -> RigMarker:
        return next(m for m in self.markers if m.name == name)

    @property
    def layouts(self) -> list[Layout]:
        return [m.layout for m in self.markers]

    @property
    def mounted(self) -> bool:
        """Whether every marker has a mount (measured or calibrated): joint angles need them."""
        return all(m.mount is not None for m in self.markers)

    # ---- kinematics -------------------------------------------------------------------
    def link_transforms(self, angles_rad: dict[str, float]) -> dict[str, np.ndarray]:
        """``T_root_link`` of every link whose chain has all its angles in ``angles_rad``."""
        out = {self.root: np.eye(4)}
        for link in self.links()[1:]:
            j = self.joint_to(link)
            if j is not None and j.parent in out and j.name in angles_rad and np.isfinite(angles_rad[j.name]):
                out[link] = out[j.parent] @ j.transform(angles_rad[j.name])
        return out

    def tip_position(self, angles_rad: dict[str, float]) -> np.ndarray:
        """The tip in the root frame (mm); NaN when a joint angle of its chain is missing."""
        if self.tip is None:
            return np.full(3, np.nan)
        T = self.link_transforms(angles_rad).get(self.tip.link)
        return np.full(3, np.nan) if T is None else T[:3, :3] @ self.tip.point_mm + T[:3, 3]

    def with_mounts(self, mounts: dict[str, Mount], joints: dict[str, Joint] | None = None,
                    calibration: RigCalibration | None = None) -> "Rig":
        """A copy with some markers' mounts (and joints) replaced and a calibration record."""
        markers = tuple(replace(m, mount=mounts.get(m.name, m.mount)) for m in self.markers)
        js = tuple((joints or {}).get(j.name, j) for j in self.joints)
        return replace(self, markers=markers, joints=js, calibration=calibration or self.calibration)
