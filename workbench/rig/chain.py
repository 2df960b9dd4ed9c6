"""The kinematic fit: link poses and joint angles from the saddle points of all seen markers.

Model (docs/rig.md): a marker point ``X`` (board mm) on link L is seen at
``project(T_cam_base · H_1(θ_1) ··· H_k(θ_k) · M_m · X)``: the pose of the base link in the
camera, the hinges from the base to L, and the marker's mount. One frame's unknowns are the
base pose of every group of seen links joined by hinges (see :func:`groups`) and the angle of
every hinge between two seen links; a joint with an unseen link on either side is a gap, not
a guess. The fit is Levenberg-Marquardt on the re-projection error of every point of every
marker at once (the paper's Eq. 3 over the whole chain), so the hinge constraint also steadies
each marker's out-of-plane tilt.

Uncertainty of the angles (and of the tip), three terms, all linearised at the solution:

* image noise: ``s² (JᵀJ)⁻¹``, ``s²`` the residual variance per coordinate (floored at
  :data:`workbench.pose.estimate.SIGMA_FLOOR_PX`²);
* the camera's intrinsics (the calibration covariance): shared by every marker of the frame,
  so it enters through one Jacobian of all points at once - correlated between markers;
* the rig calibration (mounts and hinges, :class:`RigParameters`): its covariance from
  :mod:`workbench.rig.calibrate`.

The same model, with the mounts and hinges free and over many frames, is the mount
calibration (:mod:`workbench.rig.calibrate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from workbench.camera import CameraModel
from workbench.pose.estimate import SIGMA_FLOOR_PX
from workbench.rig.model import Joint, Rig
from workbench.rig.transforms import (from_vector, invert, perpendicular_basis, rotation, to_vector, transform,
                                      twist_angle)

#: A marker enters the fit with at least this many points.
MIN_MARKER_POINTS = 6


@dataclass(frozen=True)
class MarkerPoints:
    """The detected points of one rig marker in one frame: board mm ``(N, 3)`` and pixels ``(N, 2)``;
    ``T_cam_marker`` the marker's own pose (start of the fit) or None."""

    marker: str
    board_mm: np.ndarray
    image_px: np.ndarray
    T_cam_marker: np.ndarray | None = None


@dataclass(frozen=True)
class Group:
    """Seen links joined by hinges whose both links are seen: ``base`` (nearest the root),
    ``links`` (parents first) and the ``joints`` fitted inside it."""

    base: str
    links: tuple[str, ...]
    joints: tuple[str, ...]
    camera: bool = False  # the base carries the camera (rig.camera): its pose is the camera mount, not fitted


def groups(rig: Rig, seen_links) -> list[Group]:
    """Split the seen links into groups (see :class:`Group`), in the rig's link order. A camera
    fixed on a link (``rig.camera``) sees that link always: its group's base pose is known."""
    seen = set(seen_links)
    if rig.camera is not None:
        seen.add(rig.camera.link)
    out: list[list] = []
    where: dict[str, int] = {}
    for link in rig.links():
        if link not in seen:
            continue
        j = rig.joint_to(link)
        if j is not None and j.parent in where:
            g = out[where[j.parent]]
            g[1].append(link)
            g[2].append(j.name)
            where[link] = where[j.parent]
        else:
            where[link] = len(out)
            out.append([link, [link], []])
    on_camera = rig.camera.link if rig.camera is not None else None
    return [Group(b, tuple(ls), tuple(js), b == on_camera) for b, ls, js in out]


# ---- the calibrated quantities as a parameter vector ------------------------------------
class RigParameters:
    """Small corrections ``g`` to a rig's mounts and hinges, by name (docs/rig.md):

    * ``<marker>.mount.r{x,y,z}``: rotation vector (rad) applied in the link frame,
      ``R = exp(r) R0``; ``<marker>.mount.t{x,y,z}``: translation (mm), ``t = t0 + d``;
    * ``<joint>.axis.{a,b}``: tilt of the axis along two fixed perpendiculars (rad),
      ``u = normalise(u0 + a e1 + b e2)``; ``<joint>.point.{a,b}``: shift of the axis point
      along them (mm). ``e1, e2`` follow from ``u0`` (:func:`workbench.rig.transforms.perpendicular_basis`).
    """

    def __init__(self, rig: Rig, markers: list[str], joints: list[str]):
        self.rig, self.markers, self.joints = rig, list(markers), list(joints)
        self.names = tuple([f"{m}.mount.{k}" for m in self.markers for k in ("rx", "ry", "rz", "tx", "ty", "tz")]
                           + [f"{j}.{k}" for j in self.joints for k in ("axis.a", "axis.b", "point.a", "point.b")])

    def __len__(self) -> int:
        return len(self.names)

    def mounts(self, g) -> dict[str, np.ndarray]:
        """``T_link_board`` of every marker (the free ones corrected by ``g``)."""
        g = np.asarray(g, float)
        out = {m.name: m.mount.T for m in self.rig.markers if m.mount is not None}
        for i, name in enumerate(self.markers):
            d = g[6 * i:6 * i + 6]
            M = out[name]
            out[name] = transform(rotation(d[:3]) @ M[:3, :3], M[:3, 3] + d[3:])
        return out

    def joint_models(self, g) -> dict[str, Joint]:
        """Every joint (the free ones corrected by ``g``)."""
        g = np.asarray(g, float)
        out = {j.name: j for j in self.rig.joints}
        base = 6 * len(self.markers)
        for i, name in enumerate(self.joints):
            a, b, c, d = g[base + 4 * i:base + 4 * i + 4]
            j = out[name]
            e1, e2 = perpendicular_basis(j.axis)
            axis = j.axis + a * e1 + b * e2
            out[name] = Joint(j.name, j.parent, j.child, j.point_mm + c * e1 + d * e2, axis / np.linalg.norm(axis),
                              j.range_deg)
        return out


def fixed_parameters(rig: Rig) -> RigParameters:
    """No free parameter: the rig as it is."""
    return RigParameters(rig, [], [])


def calibration_parameters(rig: Rig) -> tuple[RigParameters, np.ndarray] | None:
    """The parameters of the rig's stored calibration and their covariance, or None."""
    c = rig.calibration
    if c is None or not c.names:
        return None
    markers = list(dict.fromkeys(n.split(".mount.")[0] for n in c.names if ".mount." in n))
    joints = list(dict.fromkeys(n.rsplit(".", 2)[0] for n in c.names if ".mount." not in n))
    params = RigParameters(rig, markers, joints)
    if params.names != tuple(c.names):
        return None
    return params, np.asarray(c.covariance, float)


#: Uncertainty assumed for what an uncalibrated rig file does not state: a mount measured by
#: tape and protractor (deg, mm) and a hinge taken from drawings (axis deg, point mm).
DEFAULT_MOUNT_SIGMA = (2.0, 10.0)
DRAWN_HINGE_SIGMA = (3.0, 50.0)


def reference_marker(rig: Rig) -> str | None:
    """The first marker on the root link: its mount defines the machine frame (None when there
    is none, e.g. a camera on the root link, whose mount defines the frame instead)."""
    on_root = rig.markers_on(rig.root)
    return on_root[0].name if on_root else None


def prior_parameters(rig: Rig) -> tuple[RigParameters, np.ndarray]:
    """The uncertainty of an uncalibrated rig as parameters and a diagonal covariance: each
    mount's stated sigmas (else :data:`DEFAULT_MOUNT_SIGMA`; exact when both are 0; the
    reference marker defines the frame) and :data:`DRAWN_HINGE_SIGMA` for every hinge."""
    ref = reference_marker(rig)
    markers, var = [], []
    for m in rig.markers:
        if m.name == ref or m.mount is None or (m.mount.sigma_deg == 0 and m.mount.sigma_mm == 0):
            continue
        sd = m.mount.sigma_deg if math.isfinite(m.mount.sigma_deg) else DEFAULT_MOUNT_SIGMA[0]
        sm = m.mount.sigma_mm if math.isfinite(m.mount.sigma_mm) else DEFAULT_MOUNT_SIGMA[1]
        markers.append(m.name)
        var += [math.radians(sd) ** 2] * 3 + [sm ** 2] * 3
    for _ in rig.joints:
        var += [math.radians(DRAWN_HINGE_SIGMA[0]) ** 2] * 2 + [DRAWN_HINGE_SIGMA[1] ** 2] * 2
    return RigParameters(rig, markers, [j.name for j in rig.joints]), np.diag(var)


def uncertain_parameters(rig: Rig) -> tuple[RigParameters, np.ndarray]:
    """The rig's calibration (parameters and covariance) when it has one, else its priors."""
    return calibration_parameters(rig) or prior_parameters(rig)


# ---- one frame's model --------------------------------------------------------------------
class FrameModel:
    """The unknowns of one frame (a base pose per group, then the fitted angles) and its residuals."""

    def __init__(self, rig: Rig, observed: list[MarkerPoints]):
        self.rig = rig
        self.observed = observed
        link_of = {m.name: m.link for m in rig.markers}
        self.link_of = [link_of[o.marker] for o in observed]
        self.groups = groups(rig, self.link_of)
        self.posed = [g for g in self.groups if not g.camera]  # groups whose base pose is an unknown
        self.joints = [j for g in self.groups for j in g.joints]
        self.n_pose = 6 * len(self.posed)  # the angles follow the base poses in the unknowns
        self.n = self.n_pose + len(self.joints)
        self._joint_name = {j.child: j.name for j in rig.joints}

    def link_poses(self, x, joints: dict[str, Joint]) -> dict[str, np.ndarray]:
        """``T_cam_link`` of every seen link for unknowns ``x``."""
        out = {}
        angles = dict(zip(self.joints, x[self.n_pose:]))
        for g in self.groups:
            if g.camera:
                out[g.base] = self.rig.camera.T_cam_link  # type: ignore[union-attr]
            else:
                k = self.posed.index(g)
                out[g.base] = from_vector(x[6 * k:6 * k + 6])
            for link in g.links[1:]:
                j = joints[self._joint_name[link]]
                out[link] = out[j.parent] @ j.transform(angles[j.name])
        return out

    def marker_poses(self, x, mounts, joints) -> list[np.ndarray]:
        poses = self.link_poses(x, joints)
        return [poses[link] @ mounts[o.marker] for link, o in zip(self.link_of, self.observed)]

    def residuals(self, x, mounts, joints, camera: CameraModel) -> np.ndarray:
        """Stacked pixel residuals (u0 v0 u1 v1 ...) of every observed point."""
        out = []
        for T, o in zip(self.marker_poses(x, mounts, joints), self.observed):
            out.append((camera.project(o.board_mm, T[:3, :3], T[:3, 3]) - o.image_px).ravel())
        return np.concatenate(out) if out else np.zeros(0)

    def intrinsics_jacobian(self, x, mounts, joints, camera: CameraModel) -> np.ndarray:
        """``(2N, P)`` Jacobian of the residuals with respect to the camera intrinsics."""
        out = []
        for T, o in zip(self.marker_poses(x, mounts, joints), self.observed):
            v = to_vector(T)
            out.append(camera.project_jacobians(o.board_mm, v[:3], v[3:])[2])
        return np.vstack(out)

    def start(self, mounts, joints) -> np.ndarray | None:
        """Unknowns from the markers' own poses: each seen link placed by its best-seen marker,
        each angle the twist of the relative rotation about its hinge. None without poses."""
        link_T: dict[str, tuple[int, np.ndarray]] = {}
        for link, o in zip(self.link_of, self.observed):
            if o.T_cam_marker is None:
                continue
            if link not in link_T or len(o.board_mm) > link_T[link][0]:
                link_T[link] = (len(o.board_mm), o.T_cam_marker @ invert(mounts[o.marker]))
        if self.rig.camera is not None:
            link_T[self.rig.camera.link] = (0, self.rig.camera.T_cam_link)
        if any(g.base not in link_T for g in self.posed):
            return None
        x = np.zeros(self.n)
        for k, g in enumerate(self.posed):
            x[6 * k:6 * k + 6] = to_vector(link_T[g.base][1])
        for i, name in enumerate(self.joints):
            j = joints[name]
            if j.parent in link_T and j.child in link_T:
                R_pc = link_T[j.parent][1][:3, :3].T @ link_T[j.child][1][:3, :3]
                x[self.n_pose + i] = twist_angle(R_pc, j.axis)
        return x


# ---- the fit -------------------------------------------------------------------------------
@dataclass
class ChainFit:
    """The kinematic fit of one frame.

    ``angles_rad`` of the fitted joints, ``cov_angles`` their covariance (rad², fitted-joint
    order ``joints``) as the sum of ``cov_terms`` (``noise``, ``camera``, ``calibration``);
    ``link_poses`` ``T_cam_link`` of the seen links; ``rms_px`` the RMS re-projection error
    over ``n_points`` points; ``tip_mm`` the tip in the root frame with its covariance
    ``cov_tip`` (NaN when a joint of its chain is a gap or the tip's link is not connected
    to the root); ``error`` why the fit failed ('' when ok).
    """

    ok: bool
    joints: list[str] = field(default_factory=list)
    angles_rad: dict[str, float] = field(default_factory=dict)
    cov_angles: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    cov_terms: dict[str, np.ndarray] = field(default_factory=dict)
    link_poses: dict[str, np.ndarray] = field(default_factory=dict)
    rms_px: float = math.nan
    n_points: int = 0
    tip_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cov_tip: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    error: str = ""

    def sigma_deg(self, joint: str) -> float:
        """1-sigma of a fitted joint angle, deg (NaN for a gap)."""
        if joint not in self.joints:
            return math.nan
        i = self.joints.index(joint)
        return float(np.degrees(math.sqrt(max(self.cov_angles[i, i], 0.0))))


def fit_frame(rig: Rig, observed: list[MarkerPoints], camera: CameraModel,
              params: RigParameters | None = None, cov_params: np.ndarray | None = None) -> ChainFit:
    """Fit the chain to one frame's markers (see module doc). ``params``/``cov_params``: the
    rig calibration's parameters and covariance (their uncertainty enters the sigmas)."""
    if not rig.mounted:
        unmounted = [m.name for m in rig.markers if m.mount is None]
        return ChainFit(False, error=f"markers {', '.join(unmounted)} have no mount; run `workbench rig "
                        "calibrate` or give measured mounts in the rig file")
    observed = [o for o in observed if len(o.board_mm) >= MIN_MARKER_POINTS]
    if not observed:
        return ChainFit(False, error="no rig marker seen")
    params = params or fixed_parameters(rig)
    g0 = np.zeros(len(params))
    mounts, joints = params.mounts(g0), params.joint_models(g0)
    model = FrameModel(rig, observed)
    x0 = model.start(mounts, joints)
    if x0 is None:
        return ChainFit(False, error="no marker pose to start from")
    sol = least_squares(lambda x: model.residuals(x, mounts, joints, camera), x0, method="lm", x_scale="jac",
                        max_nfev=200 * (model.n + 1))
    x, r, J = sol.x, sol.fun, sol.jac
    n_pts = r.size // 2
    dof = max(r.size - model.n, 1)
    s2 = max(float(r @ r) / dof, SIGMA_FLOOR_PX ** 2)
    try:
        JtJ_inv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return ChainFit(False, error="the seen markers do not fix the chain (singular fit)")
    sel = slice(model.n_pose, model.n)
    terms = {"noise": s2 * JtJ_inv[sel, sel]}
    D_cam = -JtJ_inv @ J.T @ model.intrinsics_jacobian(x, mounts, joints, camera)
    cov_cam = camera.intrinsics_covariance()
    terms["camera"] = D_cam[sel] @ cov_cam @ D_cam[sel].T if cov_cam is not None else np.zeros_like(terms["noise"])
    D_cal = None
    if len(params) and cov_params is not None:
        J_g = _jacobian_fd(lambda g: _residuals_g(model, x, params, g, camera), g0)
        D_cal = -JtJ_inv @ J.T @ J_g
        terms["calibration"] = D_cal[sel] @ cov_params @ D_cal[sel].T
    angles = dict(zip(model.joints, x[sel]))
    fit = ChainFit(True, list(model.joints), {k: float(v) for k, v in angles.items()},
                   sum(terms.values(), np.zeros_like(terms["noise"])), terms, model.link_poses(x, joints),
                   float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)), n_pts)
    _add_tip(fit, rig, params, cov_params, D_cal, sel, joints)
    return fit


def _residuals_g(model: FrameModel, x, params: RigParameters, g, camera):
    return model.residuals(x, params.mounts(g), params.joint_models(g), camera)


def _jacobian_fd(fn, x0, step: float = 1e-5) -> np.ndarray:
    """Central-difference Jacobian of ``fn`` at ``x0`` (rad and mm: one step suits both)."""
    cols = []
    for k in range(len(x0)):
        d = np.zeros(len(x0))
        d[k] = step
        cols.append((fn(x0 + d) - fn(x0 - d)) / (2 * step))
    return np.column_stack(cols) if cols else np.zeros((0, 0))


def _add_tip(fit: ChainFit, rig: Rig, params: RigParameters, cov_params, D_cal, sel, joints) -> None:
    """The tip position in the root frame and its covariance (all three terms, the calibration
    term through both the angles and the hinges)."""
    if rig.tip is None:
        return
    need = [j.name for j in rig.chain(rig.tip.link)]
    if any(n not in fit.angles_rad for n in need):
        return
    def tip(angles, g):
        r = rig.with_mounts({}, params.joint_models(g))
        return r.tip_position(angles)
    g0 = np.zeros(len(params))
    fit.tip_mm = tip(fit.angles_rad, g0)
    T_theta = np.zeros((3, len(fit.joints)))
    for i, name in enumerate(fit.joints):
        if name in need:
            h = 1e-6
            up, down = dict(fit.angles_rad), dict(fit.angles_rad)
            up[name] += h
            down[name] -= h
            T_theta[:, i] = (tip(up, g0) - tip(down, g0)) / (2 * h)
    cov = T_theta @ (fit.cov_terms["noise"] + fit.cov_terms["camera"]) @ T_theta.T
    if D_cal is not None and cov_params is not None:
        T_g = _jacobian_fd(lambda g: tip(fit.angles_rad, g), g0) if len(params) else np.zeros((3, 0))
        A = T_theta @ D_cal[sel] + T_g
        cov = cov + A @ cov_params @ A.T
    T_link = rig.with_mounts({}, joints).link_transforms(fit.angles_rad)[rig.tip.link]
    fit.cov_tip = cov + camera_mount_tip_covariance(rig, T_link)


def camera_mount_tip_covariance(rig: Rig, T_root_link: np.ndarray) -> np.ndarray:
    """The tip's covariance (mm²) from the stated uncertainty of a camera mount that defines the
    machine frame (``rig.camera``, ``sigma_deg`` per rotation axis, ``sigma_mm`` per coordinate);
    ``T_root_link`` places the tip's link at the frame's angles. A mount error ``(r, d)``
    (``R = exp(r) R0``, ``t = t0 + d``: the camera turned about its own centre and moved) is the
    frame shift ``G = (r, d - r x t0)``; calibration places the hinges and mounts in the shifted
    frame (they follow the images) while the tip point stays as the rig file gives it on its link,
    so the reported tip is ``G T G^-1 x`` for the true ``T x`` and moves by
    ``(J(T x) - R_T J(x)) G`` (:func:`frame_shift_jacobian`). Joint angles do not see it; zero
    without a stated sigma."""
    if rig.camera is None or rig.tip is None:
        return np.zeros((3, 3))
    m = rig.camera.mount
    sd = math.radians(m.sigma_deg) if math.isfinite(m.sigma_deg) else 0.0
    sm = m.sigma_mm if math.isfinite(m.sigma_mm) else 0.0
    x, R_T = rig.tip.point_mm, T_root_link[:3, :3]
    to_frame = np.eye(6)
    to_frame[3:, :3] = -frame_shift_jacobian(m.t_mm)[:, :3]  # d_frame = d - r x t0 = d + skew(t0) r
    J = (frame_shift_jacobian(R_T @ x + T_root_link[:3, 3]) - R_T @ frame_shift_jacobian(x)) @ to_frame
    return J @ np.diag([sd ** 2] * 3 + [sm ** 2] * 3) @ J.T


def frame_shift_jacobian(point_mm) -> np.ndarray:
    """``(3, 6)``: how a point given in a frame moves when the frame is redefined by a small
    rotation vector ``r`` (rad) and translation ``d`` (mm): ``dX = r x X + d``."""
    x, y, z = np.asarray(point_mm, float)
    return np.hstack([-np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]), np.eye(3)])
