"""Rays of the camera's pixels: a cached grid of the camera model's converged rays at
pixel corners (every ``NODE_STEP_PX`` px; :meth:`CameraModel.unproject`, pinhole or
fisheye), interpolated bilinearly, and where rays meet the board plane.

Pixels are OpenCV's: (0, 0) is the centre of the top-left pixel; nodes sit on pixel
corners (``-0.5 + k``), so bilinear interpolation inside a pixel is the grid's own.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from workbench.camera import CameraModel


NODE_STEP_PX = 4


@lru_cache(maxsize=8)
def _node_rays(K_bytes: bytes, dist_bytes: bytes, width: int, height: int, model: str) -> np.ndarray:
    """Rays ``(ny, nx, 3)`` at pixel nodes ``-0.5 - 2g + i g``, ``i = 0..``, covering the
    image plus two nodes each side, from the camera model's converged unprojection
    (NaN where it has none). Pinhole: ``(xn, yn, 1)``; fisheye: unit vectors, which
    interpolate smoothly up to and beyond 90 degrees off axis. Nodes sit on pixel
    corners, so that bilinear interpolation inside any pixel is the grid's own."""
    camera = CameraModel(width, height, np.frombuffer(K_bytes).reshape(3, 3), np.frombuffer(dist_bytes),
                         model=model)
    g = NODE_STEP_PX
    xs = np.arange(-2 * g, width + 2 * g + 1, g, dtype=float) - 0.5
    ys = np.arange(-2 * g, height + 2 * g + 1, g, dtype=float) - 0.5
    px = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    if camera.is_fisheye:
        rays = camera.rays(px)
    else:
        rays = np.column_stack([camera.normalize(px), np.ones(len(px))])
    out = rays.reshape(len(ys), len(xs), 3)
    out.setflags(write=False)
    return out


def camera_node_rays(camera: CameraModel) -> np.ndarray:
    """The camera's node rays (see :func:`_node_rays`), cached per camera."""
    return _node_rays(camera.K.tobytes(), camera.dist.tobytes(), int(camera.width), int(camera.height),
                      camera.model)


def _divide(x, y, z) -> tuple[np.ndarray, np.ndarray]:
    """``(x / z, y / z)``, NaN where the ray is not in front of the image plane."""
    with np.errstate(invalid="ignore", divide="ignore"):
        zs = np.where(z > 1e-12, z, np.nan)
        return x / zs, y / zs


def camera_nodes(camera: CameraModel) -> np.ndarray:
    """Normalised undistorted coordinates ``(ny, nx, 2)`` of the node rays (NaN at or
    beyond 90 degrees off axis)."""
    r = camera_node_rays(camera)
    xn, yn = _divide(r[..., 0], r[..., 1], r[..., 2])
    return np.stack([xn, yn], axis=-1)


def _node_cell(px, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Index of the node cell holding pixel coordinates ``px`` (clipped to the grid of
    ``n_nodes`` nodes) and the fraction of the way across it."""
    f = (np.asarray(px, float) + 0.5 + 2 * NODE_STEP_PX) / NODE_STEP_PX
    i = np.clip(np.floor(f).astype(np.intp), 0, n_nodes - 2)
    return i, f - i


def normalized_rays(camera: CameraModel, x_px, y_px) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates ``(xn, yn)`` of the rays through the
    pixel positions ``(x_px, y_px)`` (arrays of one shape, OpenCV pixels), by
    bilinear interpolation of the node rays (then divided by their z). Positions
    must lie within 2 nodes of the image."""
    nodes = camera_node_rays(camera)
    ix, wx = _node_cell(x_px, nodes.shape[1])
    iy, wy = _node_cell(y_px, nodes.shape[0])
    flat = nodes.reshape(-1, 3)
    k = iy * nodes.shape[1] + ix
    out = []
    for ch in (0, 1, 2):
        v = flat[:, ch]
        top = v[k] + wx * (v[k + 1] - v[k])
        bottom = v[k + nodes.shape[1]] + wx * (v[k + nodes.shape[1] + 1] - v[k + nodes.shape[1]])
        out.append(top + wy * (bottom - top))
    return _divide(*out)


def grid_rays(camera: CameraModel, x_px, y_px) -> tuple[np.ndarray, np.ndarray]:
    """:func:`normalized_rays` on the grid ``x_px`` (1-D, columns) x ``y_px`` (1-D,
    rows): arrays ``(len(y_px), len(x_px))``, computed separably (x first)."""
    nodes = camera_node_rays(camera)
    ix, wx = _node_cell(x_px, nodes.shape[1])
    iy, wy = _node_cell(y_px, nodes.shape[0])
    wx, wy = wx[None, :, None], wy[:, None, None]
    along_x = nodes[:, ix] + wx * (nodes[:, ix + 1] - nodes[:, ix])
    out = along_x[iy] + wy * (along_x[iy + 1] - along_x[iy])
    return _divide(out[..., 0], out[..., 1], out[..., 2])


def rays_to_board(R: np.ndarray, t: np.ndarray, xn: np.ndarray, yn: np.ndarray):
    """Board-frame ``(x_mm, y_mm, in_front)`` where normalised rays meet the board plane."""
    H_inv = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t]))
    a = H_inv[0, 0] * xn + H_inv[0, 1] * yn + H_inv[0, 2]
    b = H_inv[1, 0] * xn + H_inv[1, 1] * yn + H_inv[1, 2]
    c = H_inv[2, 0] * xn + H_inv[2, 1] * yn + H_inv[2, 2]
    in_front = c > 1e-12  # c = 1 / z_cam of the hit point
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(in_front, 1.0 / np.where(in_front, c, 1.0), np.nan)
    return a * inv, b * inv, in_front
