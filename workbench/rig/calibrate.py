"""Mount calibration: every marker's mount on its link and every hinge, from a short session
in which the machine moves its joints.

One least-squares problem over all frames (``scipy.optimize.least_squares``, sparse Jacobian):
the unknowns are the corrections :class:`~workbench.rig.chain.RigParameters` to the mounts and
hinges, plus each frame's own base poses and joint angles (:class:`~workbench.rig.chain.FrameModel`);
the residuals are every marker point's re-projection error (px, over the pixel sigma) plus
priors, each over its own sigma:

* the measured mounts of the rig file (``sigma_deg``, ``sigma_mm``), when given;
* the drawn hinges (:data:`HINGE_PRIOR_DEG`, :data:`HINGE_PRIOR_MM`: weak, they only steady a
  hinge seen through a narrow range of angles);
* true joint angles of frames (the machine's inclinometers, ``ground_truth.csv``), when given,
  with ``angle_sigma_deg``.

The first marker on the root link is held fixed: its mount defines the machine frame. So is a
marker whose measured sigmas are both 0. A joint's zero angle is only as good as what fixes it
- true angles, or a measured mount on its child link - and the calibration refuses a joint
that nothing fixes. The covariance of the corrections (the Gauss-Newton inverse at the
solution, scaled by the residual chi-square per degree of freedom when above 1) is kept in the
rig file and enters every later joint-angle sigma (:func:`workbench.rig.chain.fit_frame`).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

import numpy as np

from workbench.camera import CameraModel
from workbench.errors import UserError
from workbench.pose.estimate import SIGMA_FLOOR_PX
from workbench.rig.chain import FrameModel, MarkerPoints, RigParameters, fit_frame, prior_parameters, reference_marker
from workbench.rig.model import Mount, Rig, RigCalibration
from workbench.rig.transforms import invert, rotation_vector

#: Weak priors on the drawn hinges: axis direction (deg) and point (mm), 1-sigma.
HINGE_PRIOR_DEG = 3.0
HINGE_PRIOR_MM = 50.0
#: A hinge is calibrated from at least this many frames spanning this many degrees.
MIN_JOINT_FRAMES = 5
MIN_JOINT_SPAN_DEG = 10.0
#: Residuals beyond this many sigmas are down-weighted (Huber loss).
ROBUST_SIGMAS = 4.0
#: Pixel sigma of the first pass (the second uses the first's residuals).
START_SIGMA_PX = 0.1


@dataclass(frozen=True)
class ParameterEstimate:
    """One calibrated parameter: its name, correction (rad or mm) and 1-sigma."""

    name: str
    correction: float
    sigma: float


@dataclass
class CalibrationResult:
    """The calibrated rig and how the calibration went."""

    rig: Rig
    n_frames: int
    n_points: int
    rms_px: float
    parameters: list[ParameterEstimate]
    joint_frames: dict[str, int]
    joint_span_deg: dict[str, float]
    fixed: list[str]
    angle_source: str

    @property
    def calibration(self) -> RigCalibration:
        """The calibration written into :attr:`rig` (always set by :func:`calibrate_rig`)."""
        assert self.rig.calibration is not None
        return self.rig.calibration


def calibrate_rig(rig: Rig, frames: list[list[MarkerPoints]], camera: CameraModel,
                  truth_deg: dict[int, dict[str, float]] | None = None, *, angle_sigma_deg: float = 0.05,
                  session: str = "") -> CalibrationResult:
    """Calibrate ``rig``'s mounts and hinges from ``frames`` (per frame, the seen markers'
    points and own poses), optionally with true joint angles ``truth_deg`` (frame index ->
    joint -> deg). Raises :class:`UserError` when the frames cannot fix what is asked, or fix
    nothing at all (no joint seen in :data:`MIN_JOINT_FRAMES` frames over :data:`MIN_JOINT_SPAN_DEG`,
    no free mount); joints too little seen are listed in the calibration's ``joints_not_calibrated``."""
    truth_deg = truth_deg or {}
    rig = _with_start_mounts(rig, frames, truth_deg)
    models = [FrameModel(rig, obs) for obs in frames]
    fixed = _fixed_markers(rig)
    joint_frames, span = _joint_coverage(rig, models, frames)
    free_joints = [j.name for j in rig.joints if joint_frames[j.name] >= MIN_JOINT_FRAMES and
                   span[j.name] >= MIN_JOINT_SPAN_DEG]
    free_markers = [m.name for m in rig.markers if m.name not in fixed and
                    rig.joint_name_to(m.link) in [None, *free_joints]]
    _check_zero_fixed(rig, free_joints, truth_deg, models)
    params = RigParameters(rig, free_markers, free_joints)
    if not len(params):
        raise UserError(_nothing_to_calibrate(rig, session, joint_frames, span))
    problem = _Problem(rig, models, params, camera, truth_deg, angle_sigma_deg)
    x = problem.start()
    sigma_px = START_SIGMA_PX
    for _ in range(2):  # the pixel sigma is re-estimated from the residuals once
        x, S = problem.solve(x, sigma_px)
        sigma_px = max(problem.pixel_rms(x), SIGMA_FLOOR_PX)
    x, S = problem.solve(x, sigma_px, iterations=1)
    cov_g = problem.covariance(x, S, sigma_px)
    g = x[:len(params)]
    return _result(rig, params, g, cov_g, problem, x, joint_frames, span, fixed, session, truth_deg)


class _Problem:
    """The calibration's unknowns ``[g, frame 1, frame 2, ...]``, residuals and solver.

    Levenberg-Marquardt on the normal equations, the frames eliminated by their Schur
    complement (each frame's unknowns touch only its own points): one step costs a few small
    solves per frame. Per-frame Jacobians are forward differences of that frame alone.
    Residuals beyond :data:`ROBUST_SIGMAS` sigmas get Huber weights.
    """

    def __init__(self, rig, models, params, camera, truth_deg, angle_sigma_deg):
        self.rig, self.models, self.params, self.camera = rig, models, params, camera
        self.angle_sigma = math.radians(angle_sigma_deg)
        self.n_g = len(params)
        self.offsets = np.cumsum([self.n_g] + [m.n for m in models])
        self.prior_scale = self._prior_scales()
        self.truth = [[(i, math.radians(truth_deg[k][name])) for i, name in enumerate(m.joints)
                       if math.isfinite(truth_deg.get(k, {}).get(name, math.nan))] for k, m in enumerate(models)]
        self.g_steps = np.array([1e-6 if ".r" in n or ".axis" in n else 1e-4 for n in params.names])

    def _prior_scales(self) -> np.ndarray:
        """1 / sigma of every parameter's prior (0: no prior)."""
        out = []
        for name in self.params.markers:
            mount = self.rig.marker(name).mount
            sd, sm = mount.sigma_deg, mount.sigma_mm
            out += [1 / math.radians(sd) if sd > 0 else 0.0] * 3 + [1 / sm if sm > 0 else 0.0] * 3
        for _ in self.params.joints:
            out += [1 / math.radians(HINGE_PRIOR_DEG)] * 2 + [1 / HINGE_PRIOR_MM] * 2
        return np.array(out)

    def frame(self, x, k) -> np.ndarray:
        return x[self.offsets[k]:self.offsets[k + 1]]

    def start(self) -> np.ndarray:
        g0 = np.zeros(self.n_g)
        mounts, joints = self.params.mounts(g0), self.params.joint_models(g0)
        parts = [g0]
        for k, m in enumerate(self.models):
            x = m.start(mounts, joints)
            if x is None:
                raise UserError(f"frame {k}: a seen marker has no pose to start the calibration from")
            parts.append(x)
        return np.concatenate(parts)

    def _frame_residuals(self, k, xf, mounts, joints) -> np.ndarray:
        return self.models[k].residuals(xf, mounts, joints, self.camera)

    def pixel_rms(self, x) -> float:
        g = x[:self.n_g]
        mounts, joints = self.params.mounts(g), self.params.joint_models(g)
        r = np.concatenate([self._frame_residuals(k, self.frame(x, k), mounts, joints)
                            for k in range(len(self.models))])
        return float(np.sqrt(np.mean(r ** 2)))

    def cost(self, x, sigma_px) -> float:
        g = x[:self.n_g]
        mounts, joints = self.params.mounts(g), self.params.joint_models(g)
        c = float(np.sum((g * self.prior_scale) ** 2))
        for k in range(len(self.models)):
            r = self._frame_residuals(k, self.frame(x, k), mounts, joints) / sigma_px
            c += float(np.sum(_huber(r)))
            xf = self.frame(x, k)
            c += sum(((xf[self.models[k].n_pose + i] - v) / self.angle_sigma) ** 2 for i, v in self.truth[k])
        return c

    def _normal_equations(self, x, sigma_px):
        """Per frame ``(C_f, B_f, b_f)`` and the global ``(A, b_g)`` (robustly weighted)."""
        g = x[:self.n_g]
        mounts, joints = self.params.mounts(g), self.params.joint_models(g)
        moved = [(self.params.mounts(g + d), self.params.joint_models(g + d))
                 for d in np.diag(self.g_steps)]
        A = np.diag(self.prior_scale ** 2)
        b_g = self.prior_scale ** 2 * g
        frames = []
        for k, m in enumerate(self.models):
            xf = self.frame(x, k)
            r0 = self._frame_residuals(k, xf, mounts, joints)
            steps = np.where(np.arange(m.n) % 6 < 3, 1e-6, 1e-3)
            steps[m.n_pose:] = 1e-6
            Jx = np.column_stack([(self._frame_residuals(k, xf + d, mounts, joints) - r0) / h
                                  for d, h in zip(np.diag(steps), steps)]) / sigma_px if m.n else np.zeros((0, 0))
            Jg = np.column_stack([(self._frame_residuals(k, xf, *mv) - r0) / h
                                  for mv, h in zip(moved, self.g_steps)]) / sigma_px if self.n_g else \
                np.zeros((len(r0), 0))
            r = r0 / sigma_px
            w = _huber_weights(r)
            C = Jx.T @ (w[:, None] * Jx)
            B = Jg.T @ (w[:, None] * Jx)
            b_f = Jx.T @ (w * r)
            for i, v in self.truth[k]:
                j = m.n_pose + i
                C[j, j] += 1 / self.angle_sigma ** 2
                b_f[j] += (xf[j] - v) / self.angle_sigma ** 2
            A += Jg.T @ (w[:, None] * Jg)
            b_g += Jg.T @ (w * r)
            frames.append((C, B, b_f))
        return A, b_g, frames

    def solve(self, x, sigma_px, iterations: int = 30):
        """Levenberg-Marquardt from ``x``; returns the solution and the (undamped) Schur
        complement of the last linearisation (the inverse of the covariance of ``g``)."""
        lam = 1e-3
        cost = self.cost(x, sigma_px)
        S = np.zeros((self.n_g, self.n_g))
        for _ in range(iterations):
            A, b_g, frames = self._normal_equations(x, sigma_px)
            S = _schur(A, frames, 0.0)[0]
            for _ in range(10):
                dx = _step(A, b_g, frames, lam, self.offsets)
                trial = x + dx
                c = self.cost(trial, sigma_px)
                if c < cost:
                    break
                lam *= 10
            else:
                return x, S
            done = cost - c < 1e-10 * max(cost, 1.0)
            x, cost, lam = trial, c, max(lam / 10, 1e-9)
            if done:
                break
        return x, S

    def covariance(self, x, S, sigma_px) -> np.ndarray:
        """Covariance of ``g``: inverse of the Schur complement, scaled by chi-square/dof when > 1."""
        dof = max(sum(2 * sum(len(o.board_mm) for o in m.observed) for m in self.models) - len(x), 1)
        scale = max(self.cost(x, sigma_px) / dof, 1.0)
        return np.linalg.pinv(S) * scale


def _huber(r, k: float = ROBUST_SIGMAS) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, a * a, 2 * k * a - k * k)


def _huber_weights(r, k: float = ROBUST_SIGMAS) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _schur(A, frames, lam):
    """``S = A - sum B C^-1 B^T`` (with damping ``lam`` on the diagonals) and the factors."""
    S = A + lam * np.diag(np.diag(A))
    inv = []
    for C, B, _ in frames:
        Cd = C + lam * np.diag(np.diag(C)) if C.size else C
        Ci = np.linalg.inv(Cd) if C.size else C
        inv.append(Ci)
        if C.size:
            S = S - B @ Ci @ B.T
    return S, inv


def _step(A, b_g, frames, lam, offsets) -> np.ndarray:
    S, inv = _schur(A, frames, lam)
    rhs = b_g - sum(B @ Ci @ b for (_, B, b), Ci in zip(frames, inv) if Ci.size)
    dg = -np.linalg.solve(S, rhs) if len(b_g) else np.zeros(0)
    parts = [dg]
    for (_, B, b), Ci in zip(frames, inv):
        parts.append(-Ci @ (b + B.T @ dg) if Ci.size else np.zeros(0))
    return np.concatenate(parts)


def _fixed_markers(rig: Rig) -> list[str]:
    """The reference marker (first on the root link) and markers measured exactly."""
    ref = reference_marker(rig)
    fixed = [ref] if ref else []
    fixed += [m.name for m in rig.markers if m.mount is not None and m.mount.sigma_deg == 0 and
              m.mount.sigma_mm == 0 and m.name not in fixed]
    return fixed


def _joint_coverage(rig: Rig, models: list[FrameModel], frames) -> tuple[dict[str, int], dict[str, float]]:
    """Per joint, the frames that fit it and the span (deg) of its starting angles."""
    count = {j.name: 0 for j in rig.joints}
    angles: dict[str, list[float]] = {j.name: [] for j in rig.joints}
    g0 = np.zeros(0)
    params = RigParameters(rig, [], [])
    for m in models:
        x = m.start(params.mounts(g0), params.joint_models(g0))
        for i, name in enumerate(m.joints):
            count[name] += 1
            if x is not None:
                angles[name].append(math.degrees(x[m.n_pose + i]))
    span = {k: (float(np.ptp(v)) if v else 0.0) for k, v in angles.items()}
    return count, span


def _nothing_to_calibrate(rig: Rig, session: str, joint_frames: dict[str, int], span: dict[str, float]) -> str:
    """The refusal of a session too short to calibrate any joint or mount."""
    seen = ", ".join(f"{j.name} {joint_frames[j.name]} frames over {span[j.name]:.0f}°" for j in rig.joints)
    return (f"{session or 'the session'}: too few frames to calibrate any joint ({seen}); a joint needs at least "
            f"{MIN_JOINT_FRAMES} frames spanning {MIN_JOINT_SPAN_DEG:g}°: record a session that moves every joint "
            "through its range (no rig file written)")


def _check_zero_fixed(rig: Rig, free_joints, truth_deg, models) -> None:
    for name in free_joints:
        j = rig.joint(name)
        has_truth = any(math.isfinite(truth_deg.get(k, {}).get(name, math.nan)) and name in m.joints
                        for k, m in enumerate(models))
        measured = any(m.mount is not None and math.isfinite(m.mount.sigma_deg) for m in rig.markers_on(j.child))
        if not (has_truth or measured):
            raise UserError(f"joint {name}: nothing fixes its zero angle; give true {name} angles in the "
                            f"session's ground_truth.csv (column true_{name}_deg) or a measured mount with "
                            f"sigma_deg for a marker on link {j.child} in the rig file")


def _with_start_mounts(rig: Rig, frames: list[list[MarkerPoints]], truth_deg) -> Rig:
    """Give markers without a mount one from the frames: through a mounted marker on the same
    link seen in the same frame, or through true joint angles and a seen root marker (or the
    camera's mount on the root link)."""
    mounts = {}
    for m in rig.markers:
        if m.mount is not None:
            continue
        M = _mount_from_frames(rig, m.name, frames, truth_deg)
        if M is None:
            raise UserError(f"marker {m.name} has no mount in the rig file and no frame gives one; measure it "
                            f"roughly (rotation_deg, t_mm) or add true joint angles to ground_truth.csv")
        mounts[m.name] = Mount(M[:3, :3], M[:3, 3])
    return rig.with_mounts(mounts) if mounts else rig


def _mount_from_frames(rig: Rig, name: str, frames, truth_deg) -> np.ndarray | None:
    link = rig.marker(name).link
    best = None
    for k, obs in enumerate(frames):
        seen = {o.marker: o for o in obs if o.T_cam_marker is not None}
        if name not in seen:
            continue
        n = len(seen[name].board_mm)
        T_link_of = None
        for o in seen.values():  # a mounted marker on the same link
            other = rig.marker(o.marker)
            if o.marker != name and other.link == link and other.mount is not None:
                T_link_of = invert(o.T_cam_marker @ invert(rig.mount_of(o.marker).T))
        if T_link_of is None:
            root = [o for o in seen.values() if rig.marker(o.marker).link == rig.root and
                    rig.marker(o.marker).mount is not None]
            angles = {j.name: math.radians(truth_deg.get(k, {}).get(j.name, math.nan)) for j in rig.chain(link)}
            T_root_link = rig.link_transforms(angles).get(link)
            T_cam_root = (root[0].T_cam_marker @ invert(rig.mount_of(root[0].marker).T) if root else
                          rig.camera.T_cam_link if rig.camera is not None else None)
            if T_cam_root is not None and T_root_link is not None:
                T_link_of = invert(T_cam_root @ T_root_link)
        if T_link_of is not None and (best is None or n > best[0]):
            best = (n, T_link_of @ seen[name].T_cam_marker)
    return None if best is None else best[1]


def _result(rig, params: RigParameters, g, cov_g, problem: _Problem, x, joint_frames, span, fixed, session,
            truth_deg) -> CalibrationResult:
    mounts_T, joints = params.mounts(g), params.joint_models(g)
    sd = np.sqrt(np.clip(np.diag(cov_g), 0, None))
    new_mounts = {}
    for i, name in enumerate(params.markers):
        s = sd[6 * i:6 * i + 6]
        M = mounts_T[name]
        new_mounts[name] = Mount(M[:3, :3], M[:3, 3], float(np.degrees(s[:3].max())), float(s[3:].max()))
    out = rig.with_mounts(new_mounts, {j: joints[j] for j in params.joints})
    names, cov = _with_priors(out, params, cov_g)
    n_pts = sum(len(o.board_mm) for m in problem.models for o in m.observed)
    source = ("true joint angles (ground_truth.csv)" if any(truth_deg.values()) else
              "measured mounts of the rig file")
    cal = RigCalibration(session, _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                         sum(1 for m in problem.models if m.n), problem.pixel_rms(x) * math.sqrt(2), names, cov,
                         source, tuple(j.name for j in rig.joints if j.name not in params.joints))
    out = out.with_mounts({}, calibration=cal)
    estimates = [ParameterEstimate(n, float(v), float(s)) for n, v, s in zip(params.names, g, sd)]
    return CalibrationResult(out, cal.n_frames, n_pts, cal.rms_px, estimates, joint_frames, span, fixed, source)


def _with_priors(rig: Rig, params: RigParameters, cov_g: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """The covariance over every uncertain parameter of the rig: the calibrated block, and for
    what the session could not calibrate (a hinge seen in too few frames) its prior."""
    prior, cov = prior_parameters(rig)
    index = {n: i for i, n in enumerate(prior.names)}
    where = np.array([index[n] for n in params.names], int)
    cov = cov.copy()
    if len(where):
        cov[where, :] = 0.0
        cov[:, where] = 0.0
        cov[np.ix_(where, where)] = cov_g
    return prior.names, cov


def check_calibration(rig: Rig, frames: list[list[MarkerPoints]], camera: CameraModel) -> list:
    """Per frame, the chain fit of the (calibrated) rig: for tests and the calibration report."""
    return [fit_frame(rig, obs, camera) for obs in frames]


def rotation_correction_deg(before: Mount, after: Mount) -> float:
    """Angle (deg) between two mounts' rotations."""
    return float(np.degrees(np.linalg.norm(rotation_vector(after.R @ before.R.T))))
