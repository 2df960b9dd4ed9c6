"""The camera model (pinhole with OpenCV's distortion, or Kannala-Brandt fisheye) and its files.

Pixel convention: OpenCV's, (0, 0) is the centre of the top-left pixel.
MATLAB reports 1-based principal points; :func:`from_values` with
``one_based=True`` subtracts 1 px.

Files are OpenCV FileStorage YAML (readable with ``cv2.FileStorage``), with
the field names of OpenCV's calibration sample: ``image_width``,
``image_height``, ``camera_matrix``, ``distortion_coefficients``,
``avg_reprojection_error`` plus workbench's extras (per-view errors, flags,
standard deviations, the full intrinsics covariance, target, date, version).

The intrinsics covariance (``intrinsics_covariance``, P x P, px and unitless
distortion, in the order named by ``intrinsics_covariance_names``, e.g.
``fx fy cx cy k1 k2 p1 p2 k3``) is the marginal covariance of the intrinsics
from the calibration with the board poses eliminated (Schur complement). A
camera without it (e.g. from ``camera from-values``) has ``covariance=None``:
its calibration uncertainty is unknown, and consumers must say so.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from workbench import __version__, lens
from workbench.errors import UserError
from workbench.fileio import write_text_atomic

DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
FISHEYE_DIST_NAMES = ("k1", "k2", "k3", "k4")
LENS_MODELS = ("pinhole", "fisheye")
PINHOLE_DIST_SIZES = (4, 5, 8, 12, 14)
#: ``distortion_model`` values read from files, and the lens model each means.
#: A file without the key (older workbench, OpenCV's sample) is pinhole.
FILE_MODELS = {"plumb_bob": "pinhole", "rational": "pinhole", "rational_polynomial": "pinhole",
               "pinhole": "pinhole", "fisheye": "fisheye", "equidistant": "fisheye",
               "kannala_brandt": "fisheye"}
#: Bounds that catch nonsense values before they reach OpenCV (int32 sizes, overflows).
MAX_SIZE_PX = 100_000
MAX_FOCAL_PX = 1e7


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera: image size (px), camera matrix K (px), the lens
    ``model`` (``pinhole``: OpenCV's, coefficients k1 k2 p1 p2 k3 [k4 k5 k6 ...];
    ``fisheye``: OpenCV's Kannala-Brandt ``cv2.fisheye``, k1 k2 k3 k4) and its
    distortion coefficients.

    This class is the one place that projects and unprojects: :meth:`project`,
    :meth:`project_jacobians`, :meth:`rays` / :meth:`normalize` (converged for any
    distortion the model allows) and :meth:`pnp_inputs` for OpenCV's PnP solvers.
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    rms_px: float | None = None
    per_view_rms_px: np.ndarray | None = field(default=None, repr=False)
    flags: int = 0
    std: dict[str, float] = field(default_factory=dict, repr=False)  # sigma per parameter name
    target: str = ""
    date: str = ""
    version: str = __version__
    extra: dict[str, object] = field(default_factory=dict, repr=False)  # more scalars/strings/arrays
    covariance: np.ndarray | None = field(default=None, repr=False)  # P x P over covariance_names
    covariance_names: tuple[str, ...] = ()
    model: str = "pinhole"

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, dtype=float))
        object.__setattr__(self, "dist", np.asarray(self.dist, dtype=float).ravel())
        if self.covariance is not None:
            object.__setattr__(self, "covariance", np.asarray(self.covariance, dtype=float))
        object.__setattr__(self, "covariance_names", tuple(self.covariance_names))
        validate_camera(self)

    fx = property(lambda self: float(self.K[0, 0]))
    fy = property(lambda self: float(self.K[1, 1]))
    cx = property(lambda self: float(self.K[0, 2]))
    cy = property(lambda self: float(self.K[1, 2]))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` px, OpenCV's order."""
        return (self.width, self.height)

    @property
    def is_fisheye(self) -> bool:
        return self.model == "fisheye"

    def dist_names(self) -> tuple[str, ...]:
        """Names of the distortion coefficients in file order."""
        if self.is_fisheye:
            return FISHEYE_DIST_NAMES
        return DIST_NAMES[:self.dist.size] + tuple(f"d{i}" for i in range(len(DIST_NAMES), self.dist.size))

    def params(self) -> dict[str, float]:
        """Named intrinsics: fx fy cx cy and the distortion coefficients."""
        out = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}
        out.update({n: float(v) for n, v in zip(self.dist_names(), self.dist)})
        return out

    def param_names(self) -> tuple[str, ...]:
        """Names of :meth:`params` in order: ``fx fy cx cy k1 k2 p1 p2 k3 ...`` (pinhole) or
        ``fx fy cx cy k1 k2 k3 k4`` (fisheye); the column order of :meth:`project_jacobians`."""
        return ("fx", "fy", "cx", "cy") + self.dist_names()

    def describe_model(self) -> str:
        """The lens model in words, e.g. ``fisheye (Kannala-Brandt k1-k4)``."""
        if self.is_fisheye:
            return "fisheye (Kannala-Brandt, k1 k2 k3 k4)"
        n = self.dist.size
        return {4: "pinhole (k1 k2 p1 p2)", 5: "pinhole (plumb bob: k1 k2 p1 p2 k3)",
                8: "pinhole (rational: k1-k6, p1 p2)"}.get(n, f"pinhole ({n} coefficients)")

    def file_model_name(self) -> str:
        """The ``distortion_model`` written to camera files."""
        if self.is_fisheye:
            return "fisheye"
        return "rational" if self.dist.size >= 8 else "plumb_bob"

    # ---- projection ---------------------------------------------------------------
    def project(self, points_board, R=None, t=None) -> np.ndarray:
        """Pixel positions ``(N, 2)`` of 3-D points under ``X_cam = R X + t`` (mm; identity by default)."""
        pts = np.asarray(points_board, dtype=float).reshape(-1, 3)
        R = np.eye(3) if R is None else np.asarray(R, dtype=float).reshape(3, 3)
        tvec = np.zeros(3) if t is None else np.asarray(t, dtype=float).ravel()
        if self.is_fisheye:
            xy = lens.fisheye_distort(pts @ R.T + tvec, self.dist)
            return xy * [self.fx, self.fy] + [self.cx, self.cy]
        rvec, _ = cv2.Rodrigues(R)
        px, _ = cv2.projectPoints(pts, rvec, tvec.reshape(3, 1), self.K, self.dist)
        return px.reshape(-1, 2)

    def project_jacobians(self, points_board, rvec, tvec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels ``(N, 2)`` of 3-D points under the pose (``rvec`` Rodrigues, ``tvec`` mm), with
        the Jacobians of the stacked pixels ``(2N,)`` (u0 v0 u1 v1 ...) with respect to the pose
        ``(2N, 6)`` (rvec then tvec) and to the intrinsics ``(2N, P)`` in :meth:`param_names` order."""
        pts = np.asarray(points_board, dtype=float).reshape(-1, 3)
        if not self.is_fisheye:
            px, jac = cv2.projectPoints(pts, np.asarray(rvec, float).reshape(3, 1),
                                        np.asarray(tvec, float).reshape(3, 1), self.K, self.dist)
            n = len(self.param_names())
            return px.reshape(-1, 2), jac[:, :6], jac[:, 6:6 + n]
        R, dRX = lens.rodrigues_jacobian_points(rvec, pts)
        Xc = pts @ R.T + np.asarray(tvec, float).ravel()
        xy, J, Jk = lens.fisheye_distort(Xc, self.dist, need_jac=True)
        f = np.array([self.fx, self.fy])
        Jx = J * f[None, :, None]                      # d px / d X_cam
        J_pose = np.concatenate([np.einsum("nij,njk->nik", Jx, dRX), Jx], axis=2).reshape(-1, 6)
        n = len(pts)
        J_intr = np.zeros((n, 2, 8))
        J_intr[:, 0, 0], J_intr[:, 1, 1] = xy[:, 0], xy[:, 1]
        J_intr[:, 0, 2], J_intr[:, 1, 3] = 1.0, 1.0
        J_intr[:, :, 4:] = Jk * f[None, :, None]
        return xy * f + [self.cx, self.cy], J_pose, J_intr.reshape(-1, 8)

    # ---- unprojection -------------------------------------------------------------
    @cached_property
    def _theta_max(self) -> float:
        return lens.fisheye_theta_max(self.dist)

    def unproject(self, pixels) -> tuple[np.ndarray, np.ndarray]:
        """Unit rays ``(N, 3)`` (camera frame) through pixel positions ``(N, 2)`` and a
        validity mask ``(N,)``; invalid pixels (beyond the model's fold, non-finite)
        have NaN rays. Converged: re-projecting a valid ray lands within 1e-6 px."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        xd = (px - [self.cx, self.cy]) / [self.fx, self.fy]
        if self.is_fisheye:
            return lens.fisheye_undistort(xd, self.dist, self._theta_max)
        # a non-zero skew K[0, 1] is not produced by calibrate; honour it anyway
        xd[:, 0] -= self.K[0, 1] / self.fx * xd[:, 1]
        xn, valid = lens.pinhole_undistort(xd, self.dist)
        rays = np.column_stack([xn, np.ones(len(xn))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True), valid

    def rays(self, pixels) -> np.ndarray:
        """Unit rays ``(N, 3)`` through pixel positions (NaN where invalid); see :meth:`unproject`."""
        return self.unproject(pixels)[0]

    def normalize(self, pixels) -> np.ndarray:
        """Undistorted normalised image coordinates ``(x/z, y/z)`` ``(N, 2)`` of pixel
        positions (converged; NaN where invalid or 90 degrees or more off axis)."""
        r = self.rays(pixels)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.where(r[:, 2] > 1e-12, r[:, 2], np.nan)
            return r[:, :2] / z[:, None]

    def pnp_inputs(self, image_px) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(image points, K, dist)`` for OpenCV's ``solvePnP`` family: the pixels as they are
        for a pinhole camera; for a fisheye, the converged normalised coordinates with K = I."""
        px = np.asarray(image_px, float).reshape(-1, 1, 2)
        if not self.is_fisheye:
            return px, self.K, self.dist
        return self.normalize(px).reshape(-1, 1, 2), np.eye(3), None

    def intrinsics_covariance(self) -> np.ndarray | None:
        """The covariance over :meth:`param_names` (zeros for parameters the file does not
        cover, e.g. ones held fixed in calibration), or None when the camera has none."""
        if self.covariance is None:
            return None
        names = self.param_names()
        out = np.zeros((len(names), len(names)))
        idx = [(names.index(n), i) for i, n in enumerate(self.covariance_names) if n in names]
        for a, i in idx:
            for b, j in idx:
                out[a, b] = self.covariance[i, j]
        return out

    def with_(self, **changes) -> "CameraModel":
        return replace(self, **changes)


def validate_camera(cam: CameraModel, source: str = "camera") -> None:
    """Raise :class:`UserError` (naming ``source`` and the key) unless the model is usable."""
    if cam.model not in LENS_MODELS:
        raise UserError(f"{source}: distortion_model {cam.model!r} is not supported; use pinhole (plumb_bob, "
                        "rational) or fisheye (Kannala-Brandt), or recalibrate with `workbench calibrate --model`")
    if cam.K.shape != (3, 3):
        raise UserError(f"{source}: camera_matrix must be 3 x 3 (got {cam.K.shape[0]} x "
                        f"{cam.K.shape[1] if cam.K.ndim > 1 else 1})")
    if not np.all(np.isfinite(cam.K)) or cam.K[0, 0] <= 0 or cam.K[1, 1] <= 0 or cam.K[2, 2] != 1 \
            or np.any(cam.K[1:, 0]) or cam.K[2, 1] != 0:
        raise UserError(f"{source}: camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with positive "
                        "finite fx, fy")
    if max(cam.K[0, 0], cam.K[1, 1]) > MAX_FOCAL_PX:
        raise UserError(f"{source}: camera_matrix focal length {max(cam.K[0, 0], cam.K[1, 1]):.4g} px is beyond "
                        f"{MAX_FOCAL_PX:.0e} px: not a real camera; check the file")
    sizes = (4,) if cam.is_fisheye else PINHOLE_DIST_SIZES
    if cam.dist.size not in sizes or not np.all(np.isfinite(cam.dist)) or np.any(np.abs(cam.dist) > 1e6):
        want = "4 (k1 k2 k3 k4, fisheye)" if cam.is_fisheye else "4, 5, 8, 12 or 14"
        raise UserError(f"{source}: distortion_coefficients must hold {want} finite values "
                        f"(got {cam.dist.size})")
    for key, value in (("image_width", cam.width), ("image_height", cam.height)):
        if not isinstance(value, (int, np.integer)) or not 0 < int(value) <= MAX_SIZE_PX:
            raise UserError(f"{source}: {key} must be a whole number of pixels, 1 to {MAX_SIZE_PX} (got {value!r})")
    if np.any(np.abs(cam.K[:2, 2]) > 10 * max(cam.width, cam.height)):
        raise UserError(f"{source}: camera_matrix principal point ({cam.cx:.6g}, {cam.cy:.6g}) is far outside "
                        f"the {cam.width} x {cam.height} image; check the file")
    if cam.covariance is not None:
        n = len(cam.covariance_names)
        c = cam.covariance
        if c.shape != (n, n) or not np.all(np.isfinite(c)) or np.any(np.diag(c) < 0):
            raise UserError(f"{source}: intrinsics_covariance must be a finite {n} x {n} matrix with "
                            "non-negative diagonal matching intrinsics_covariance_names; recalibrate")


def check_text(value: str, what: str) -> str:
    """``value`` if it can be written to a camera file (UTF-8, no control characters),
    else :class:`UserError` naming ``what`` (OpenCV's writer crashes on invalid UTF-8)."""
    text = str(value)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError(f"{what}: the text is not valid UTF-8 (e.g. a latin-1 byte); give plain UTF-8 text") \
            from None
    if any(ord(ch) < 32 for ch in text):
        raise UserError(f"{what}: the text holds control characters (newline, tab ...); give one plain line")
    return text


def from_values(fx: float, fy: float, cx: float, cy: float, width: int, height: int, *,
                k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0, k4=None, k5=None, k6=None,
                one_based: bool = False, target: str = "from values", model: str = "pinhole") -> CameraModel:
    """A camera from plain numbers; ``one_based`` converts MATLAB's principal point (−1 px).
    ``model="fisheye"`` takes k1 k2 k3 k4 (Kannala-Brandt); p1, p2 must then be 0."""
    for name, size in (("--width", width), ("--height", height)):
        if not 0 < size <= MAX_SIZE_PX or int(size) != size:  # in this order: NaN and 10**30 fail the first
            raise UserError(f"{name} must be a whole number of pixels, 1 to {MAX_SIZE_PX} (got {size})")
    for name, focal in (("--fx", fx), ("--fy", fy)):
        if not 0 < focal <= MAX_FOCAL_PX:
            raise UserError(f"{name} must be a positive focal length in pixels, at most {MAX_FOCAL_PX:.0e} "
                            f"(got {focal})")
    for name, value in (("--cx", cx), ("--cy", cy), ("--k1", k1), ("--k2", k2), ("--p1", p1), ("--p2", p2),
                        ("--k3", k3), ("--k4", k4), ("--k5", k5), ("--k6", k6)):
        if value is not None and not np.isfinite(value):
            raise UserError(f"{name} must be a finite number (got {value})")
    if model not in LENS_MODELS:
        raise UserError(f"--model must be one of {', '.join(LENS_MODELS)} (got {model!r})")
    target = check_text(target, "--target")
    shift = 1.0 if one_based else 0.0
    K = np.array([[fx, 0.0, cx - shift], [0.0, fy, cy - shift], [0.0, 0.0, 1.0]])
    if model == "fisheye":
        if p1 or p2 or k5 or k6:
            raise UserError("a fisheye camera has k1 k2 k3 k4 only: drop --p1 --p2 --k5 --k6")
        dist = [k1, k2, k3, k4 or 0.0]
    else:
        dist = [k1, k2, p1, p2, k3]
        if any(v is not None for v in (k4, k5, k6)):
            dist += [k4 or 0.0, k5 or 0.0, k6 or 0.0]
    return CameraModel(int(width), int(height), K, np.array(dist), target=target,
                       date=_dt.date.today().isoformat(), model=model)


def paper_camera() -> CameraModel:
    """The camera of Zhao, Hu & Tian (2021), Table 1, converted to OpenCV's 0-based pixels."""
    return from_values(3172.2, 3144.8, 590.0959, 485.6238, 1280, 960, k1=0.0353, k2=-0.7045,
                       k3=-0.7541, p1=-0.0015, p2=-0.0043, one_based=True,
                       target="Zhao, Hu & Tian 2021, Table 1 (MATLAB, 1-based principal point)")


# ---- files ----------------------------------------------------------------------
def save_camera(cam: CameraModel, path: str | Path, force: bool = False) -> Path:
    """Write an OpenCV FileStorage YAML camera file, atomically."""
    texts: dict[str, str] = {"target": cam.target or "", "calibration_date": cam.date or "",
                             "workbench_version": cam.version or __version__}
    texts.update({k: str(v) for k, v in cam.extra.items() if isinstance(v, str)})
    for key, value in texts.items():
        check_text(value, f"{path}: {key}")
    # FileStorage reports no write error (a full disk leaves an empty file): build the text in
    # memory and write it through the one atomic writer
    fs = cv2.FileStorage("camera.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.write("image_width", int(cam.width))
    fs.write("image_height", int(cam.height))
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", cam.dist.reshape(1, -1))
    fs.write("distortion_model", cam.file_model_name())
    fs.write("avg_reprojection_error", float(cam.rms_px) if cam.rms_px is not None else -1.0)
    if cam.per_view_rms_px is not None and len(cam.per_view_rms_px):
        fs.write("per_view_reprojection_errors", np.asarray(cam.per_view_rms_px, float).reshape(-1, 1))
    fs.write("calibration_flags", int(cam.flags))
    if cam.std:
        names = list(cam.std)
        fs.write("std_names", " ".join(names))
        fs.write("std_values", np.array([cam.std[n] for n in names], float).reshape(1, -1))
    for key, value in texts.items():
        if key not in cam.extra:
            fs.write(key, value)
    if cam.covariance is not None:
        fs.write("intrinsics_covariance_names", " ".join(cam.covariance_names))
        fs.write("intrinsics_covariance", np.asarray(cam.covariance, float))
    for key, item in cam.extra.items():
        if isinstance(item, str):
            fs.write(key, item)
        elif isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            fs.write(key, int(item))
        elif isinstance(item, (float, np.floating)):
            fs.write(key, float(item))
        else:
            fs.write(key, np.asarray(item, float))
    return write_text_atomic(path, fs.releaseAndGetString(), force)


_KNOWN_KEYS = ("image_width", "image_height", "camera_matrix", "distortion_coefficients", "distortion_model",
               "avg_reprojection_error", "per_view_reprojection_errors", "calibration_flags", "std_names",
               "std_values", "target", "calibration_date", "workbench_version", "intrinsics_covariance",
               "intrinsics_covariance_names")


def _read_node(node):
    if node.empty() or node.isNone():
        return None
    if node.isString():
        return node.string()
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isMap():
        return _opencv_matrix(node)
    return None


class _FileReader:
    """Typed reads of one FileStorage with errors that name the file and the key."""

    def __init__(self, fs, path: Path):
        self.fs, self.path = fs, path

    def fail(self, key: str, why: str) -> UserError:
        return UserError(f"{self.path}: {key}: {why}; fix the file or make a new one with `workbench calibrate` "
                         "or `workbench camera from-values`")

    def node(self, key: str):
        try:
            return self.fs.getNode(key)
        except (cv2.error, SystemError):
            raise self.fail(key, "cannot be read") from None

    def value(self, key: str):
        try:
            return _read_node(self.node(key))
        except (cv2.error, SystemError, UnicodeDecodeError, ValueError):
            raise self.fail(key, "is not a readable value") from None

    def matrix(self, key: str, required: bool = False) -> np.ndarray | None:
        node = self.node(key)
        if node.empty() or node.isNone():
            if required:
                raise self.fail(key, "is missing (an !!opencv-matrix is needed)")
            return None
        try:
            mat = _opencv_matrix(node)
        except (cv2.error, SystemError, UnicodeDecodeError):
            mat = None
        if mat is None:
            raise self.fail(key, "is not an !!opencv-matrix with rows, cols, dt and data")
        mat = np.asarray(mat, float)
        if not np.all(np.isfinite(mat)):
            raise self.fail(key, "holds a non-finite number")
        return mat

    def required_matrix(self, key: str) -> np.ndarray:
        mat = self.matrix(key, required=True)
        assert mat is not None
        return mat

    def required_integer(self, key: str) -> int:
        value = self.integer(key, required=True)
        assert value is not None
        return value

    def integer(self, key: str, required: bool = False) -> int | None:
        node = self.node(key)
        if node.empty() or node.isNone():
            if required:
                raise self.fail(key, "is missing (a whole number is needed)")
            return None
        if not node.isInt():
            raise self.fail(key, "must be a whole number")
        value = node.real()
        if not abs(value) <= 2 ** 31:
            raise self.fail(key, "is out of range")
        return int(value)

    def real(self, key: str) -> float | None:
        node = self.node(key)
        if node.empty() or node.isNone():
            return None
        if not (node.isInt() or node.isReal()):
            raise self.fail(key, "must be a number")
        return float(node.real())

    def text(self, key: str) -> str:
        node = self.node(key)
        if node.empty() or node.isNone():
            return ""
        if not node.isString():
            raise self.fail(key, "must be a text string")
        try:
            return node.string()
        except (cv2.error, SystemError, UnicodeDecodeError):
            raise self.fail(key, "is not UTF-8 text") from None


MAX_MATRIX_ITEMS = 10_000  # far above any camera file's matrix (a covariance is at most 18 x 18)


def _opencv_matrix(node) -> np.ndarray | None:
    """An ``!!opencv-matrix`` node as a 2-D float array, read element by element; None unless it is
    a map of whole ``rows`` and ``cols``, a one-channel ``dt`` and ``rows x cols`` numbers of ``data``.
    A map without ``dt`` is a ROS ``camera_info`` matrix (rows, cols, data; what
    :func:`ros_camera_info_text` writes) and reads the same way.

    Not ``FileNode.mat()``: on a matrix whose data count does not match rows x cols (a damaged
    file) it writes past its buffer and corrupts the heap (OpenCV 5.1; the process aborts later,
    found by benchmarks/bench_fuzz.py)."""
    if not node.isMap():
        return None
    rows, cols, dt, data = (node.getNode(k) for k in ("rows", "cols", "dt", "data"))
    if not (rows.isInt() and cols.isInt() and (dt.isString() or dt.empty()) and data.isSeq()):
        return None
    n_rows, n_cols, n_items = int(rows.real()), int(cols.real()), data.size()
    if not dt.empty() and dt.string().strip() not in ("d", "f", "i", "1d", "1f", "1i"):
        return None
    if not (0 <= n_rows <= MAX_MATRIX_ITEMS and 0 <= n_cols <= MAX_MATRIX_ITEMS and n_rows * n_cols == n_items
            and n_items <= MAX_MATRIX_ITEMS):
        return None
    items = [data.at(i) for i in range(n_items)]
    if not all(item.isInt() or item.isReal() for item in items):
        return None
    return np.array([item.real() for item in items], float).reshape(n_rows, n_cols)


def _check_utf8(path: Path, data: bytes) -> None:
    """One line naming the key whose text is not UTF-8 (e.g. latin-1); binary data (a NUL byte, as
    in every image file) is named as such, never quoted into the message."""
    if b"\0" in data[:4096]:
        raise UserError(f"{path}: not a camera file (binary data, e.g. an image); give the OpenCV YAML camera "
                        "file from `workbench calibrate` or `workbench camera from-values`")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n")
        text = data.split(b"\n")[line].decode("utf-8", "replace")
        key = text.split(":", 1)[0].strip() or "?"
        raise UserError(f"{path}: {key} (line {line + 1}): not UTF-8 text (byte 0x{data[exc.start]:02x}); "
                        "save the file as UTF-8") from None


def load_camera(path: str | Path) -> CameraModel:
    """Read a camera file written by :func:`save_camera` (or OpenCV's sample).

    A file without ``distortion_model`` (older workbench, OpenCV's sample) is a
    pinhole camera; a model this code does not implement is refused, never read
    as another. Any damage gives :class:`UserError` naming the file and the key."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, not a camera file; give the camera .yaml (e.g. {path}/camera.yaml)")
    if not path.is_file():
        raise UserError(f"{path}: no such camera file; make one with `workbench calibrate` or "
                        "`workbench camera from-values`")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read the camera file ({exc.strerror})") from None
    _check_utf8(path, data)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        opened = fs.isOpened()
    except (cv2.error, SystemError):  # OpenCV 5 wraps its parse error in SystemError
        opened = False
    if not opened:
        raise UserError(f"{path}: not an OpenCV FileStorage YAML camera file (damaged or truncated?); make one "
                        "with `workbench calibrate` or `workbench camera from-values`")
    try:
        return _camera_from_storage(_FileReader(fs, path))
    finally:
        fs.release()


def _camera_from_storage(rd: _FileReader) -> CameraModel:
    K = rd.required_matrix("camera_matrix")
    if K.shape != (3, 3):
        raise rd.fail("camera_matrix", f"must be 3 x 3 (got {K.shape[0]} x {K.shape[1]})")
    dist = rd.required_matrix("distortion_coefficients")
    if 1 not in dist.shape:
        raise rd.fail("distortion_coefficients", f"must be one row or column (got {dist.shape[0]} x {dist.shape[1]})")
    width, height = rd.required_integer("image_width"), rd.required_integer("image_height")
    name = rd.text("distortion_model").strip().lower()
    if name and name not in FILE_MODELS:
        raise rd.fail("distortion_model", f"{name!r} is not a model workbench implements (plumb_bob, rational, "
                      "fisheye); recalibrate with `workbench calibrate --model pinhole|fisheye`")
    model = FILE_MODELS.get(name, "pinhole")
    rms = rd.real("avg_reprojection_error")
    per_view = rd.matrix("per_view_reprojection_errors")
    std = {}
    names, values = rd.text("std_names"), rd.matrix("std_values")
    if names and values is not None:
        if values.size != len(names.split()):
            raise rd.fail("std_values", f"has {values.size} values for {len(names.split())} std_names")
        std = dict(zip(names.split(), values.ravel().tolist()))
    cov = rd.matrix("intrinsics_covariance")
    cov_names = rd.text("intrinsics_covariance_names").split()
    extra = {}
    for key in rd.fs.root().keys():
        if key not in _KNOWN_KEYS:
            value = rd.value(key)
            if value is not None:
                extra[key] = value
    cov, std = _legacy_design_effect_shrunk(cov, std, extra)
    try:
        return CameraModel(
            width, height, K, dist.ravel(), rms_px=(rms if rms is not None and rms >= 0 else None),
            per_view_rms_px=None if per_view is None else per_view.ravel(),
            flags=rd.integer("calibration_flags") or 0, std=std, target=rd.text("target"),
            date=rd.text("calibration_date"), version=rd.text("workbench_version"), extra=extra,
            covariance=cov, covariance_names=tuple(cov_names), model=model)
    except UserError as exc:
        raise UserError(str(exc).replace("camera:", f"{rd.path}:", 1)) from None


def _legacy_design_effect_shrunk(cov: np.ndarray | None, std: dict, extra: dict) -> tuple[np.ndarray | None, dict]:
    """``(covariance, std)`` of a file written before the design effect was shrunk (2026-12-24:
    ``covariance_design_effect`` held the measured ``c`` and no ``design_effect`` key was written),
    rescaled to today's rule so that an old file with ``c < 1`` is not read as more certain than
    a new calibration of the same views would be (:func:`workbench.calibration.diagnostics.
    shrunk_design_effect`); ``extra`` is updated to the new keys. Other files are returned as read."""
    c, views = extra.get("covariance_design_effect"), extra.get("views_used")
    if "design_effect" in extra or not isinstance(c, float) or not isinstance(views, (int, float)) or not 0 < c < 1:
        return cov, std
    from workbench.calibration.diagnostics import shrunk_design_effect

    k = shrunk_design_effect(c, int(views))
    extra.update(design_effect=c, covariance_design_effect=k)
    factor = k / c
    return (None if cov is None else cov * factor), {n: v * factor ** 0.5 for n, v in std.items()}


# ---- ROS --------------------------------------------------------------------------
_YAML_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*")
_YAML_RESERVED = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def yaml_string(text: str) -> str:
    """``text`` as a YAML scalar: plain when that is unambiguous, else double-quoted
    with JSON's escapes (a JSON string is a valid YAML double-quoted scalar)."""
    text = check_text(text, "camera name")
    if _YAML_PLAIN.fullmatch(text) and text.lower() not in _YAML_RESERVED:
        return text
    return json.dumps(text, ensure_ascii=False)


def _ros_matrix(name: str, values: np.ndarray, rows: int, cols: int) -> str:
    data = ", ".join(f"{float(v):.10g}" for v in np.asarray(values, float).ravel())
    return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"


def ros_camera_info_text(cam: CameraModel, camera_name: str = "camera") -> str:
    """The camera as a ROS ``camera_info`` YAML (camera_calibration_parsers format).

    Monocular camera: identity rectification, projection matrix ``[K | 0]``.
    5 pinhole coefficients are ``plumb_bob``, 8 ``rational_polynomial``, a fisheye
    ``equidistant`` (ROS's name for the Kannala-Brandt model, D = k1 k2 k3 k4); ROS
    knows no other lengths, so thin-prism / tilt terms raise :class:`UserError`."""
    if cam.is_fisheye:
        dist, model = cam.dist, "equidistant"
    elif cam.dist.size not in (4, 5, 8):
        raise UserError(f"camera has {cam.dist.size} distortion coefficients; ROS camera_info takes "
                        "5 (plumb_bob) or 8 (rational_polynomial): recalibrate without thin-prism terms")
    else:
        dist = np.concatenate([cam.dist, np.zeros(5 - cam.dist.size)]) if cam.dist.size == 4 else cam.dist
        model = "rational_polynomial" if dist.size == 8 else "plumb_bob"
    P = np.hstack([cam.K, np.zeros((3, 1))])
    return (f"image_width: {int(cam.width)}\nimage_height: {int(cam.height)}\n"
            f"camera_name: {yaml_string(camera_name)}\n"
            + _ros_matrix("camera_matrix", cam.K, 3, 3)
            + f"distortion_model: {model}\n"
            + _ros_matrix("distortion_coefficients", dist, 1, dist.size)
            + _ros_matrix("rectification_matrix", np.eye(3), 3, 3)
            + _ros_matrix("projection_matrix", P, 3, 4))


def export_ros(cam: CameraModel, path: str | Path, camera_name: str = "camera", force: bool = False) -> Path:
    """Write :func:`ros_camera_info_text` to ``path`` atomically."""
    return write_text_atomic(path, ros_camera_info_text(cam, camera_name), force)
