"""Exact adaptive super-sampling of a printed sheet (and occluders) into the image.

The printed pattern is constant inside the cells of a few families of parallel lines
(:attr:`PrintedSheet.cell_keys`); pixels that provably hold no edge are read once,
the others get the n x n :func:`sample_pattern` samples (by quadtree from n = 8).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workbench.camera import CameraModel
from workbench.simulate.options import SceneOptions
from workbench.simulate.rays import NODE_STEP_PX, camera_nodes, grid_rays, normalized_rays, rays_to_board
from workbench.simulate.sheets import PrintedSheet


_CHUNK_SAMPLES = 1 << 20  # samples per batch: bounds memory, keeps arrays in cache


_BACKGROUND = -1.0  # label of samples that show the background


_ADAPTIVE = True  # super-sample only pixels that may hold an edge (tests compare with False)


_QUADTREE = True  # refine mixed pixels by quadtree (n a power of 2) rather than n x n at once


_QUADTREE_FROM = 8  # n from which the quadtree pays off (measured)


def marker_box(camera: CameraModel, R, t, regions) -> tuple[int, int, int, int] | None:
    """Pixel box ``(x0, y0, x1, y1)`` (inclusive-exclusive) covering every node
    whose ray hits one of the board-frame ``regions`` (x0, y0, x1, y1 mm), padded."""
    nodes = camera_nodes(camera)
    bx, by, front = rays_to_board(R, t, nodes[..., 0], nodes[..., 1])
    hit = np.zeros(front.shape, dtype=bool)
    for x0, y0, x1, y1 in regions:
        hit |= front & (bx >= x0) & (bx <= x1) & (by >= y0) & (by <= y1)
    g = NODE_STEP_PX
    if not hit.any():
        # A sheet smaller than a node cell: take its projected corners, if their rays
        # are among the image's (projectPoints folds far off-axis points back in).
        pts = np.array([(x, y, 0.0) for x0, y0, x1, y1 in regions for x in (x0, x1) for y in (y0, y1)])
        cam_pts = pts @ R.T + t
        if np.any(cam_pts[:, 2] <= 0):
            return None
        flat = nodes.reshape(-1, 2)
        ray = cam_pts[:, :2] / cam_pts[:, 2:]
        if np.any(ray < flat.min(axis=0)) or np.any(ray > flat.max(axis=0)):
            return None
        px = camera.project(pts, R, t)
        xs, ys = px[:, 0], px[:, 1]
    else:
        iy, ix = np.nonzero(hit)
        xs, ys = ix * g - 2 * g - 0.5, iy * g - 2 * g - 0.5
    pad = 2 * g
    x0 = int(max(0, np.floor(xs.min() - pad)))
    y0 = int(max(0, np.floor(ys.min() - pad)))
    x1 = int(min(camera.width, np.ceil(xs.max() + pad) + 1))
    y1 = int(min(camera.height, np.ceil(ys.max() + pad) + 1))
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


@dataclass(frozen=True)
class SheetLayer:
    """One printed sheet rendered alone: over the pixel ``box`` (x0, y0, x1, y1), inclusive-
    exclusive, ``value`` the radiance it contributes, ``known`` the share of each pixel it
    covers (0..1) and ``occluded`` the share covered by a board-frame occluder. Compositing
    over a scene ``img`` is ``value + (1 - known) * img`` inside the box."""

    box: tuple[int, int, int, int]
    value: np.ndarray
    known: np.ndarray
    occluded: np.ndarray

    def composite(self, img: np.ndarray) -> None:
        """Paint the layer over ``img`` in place."""
        j0, i0, j1, i1 = self.box
        img[i0:i1, j0:j1] = self.value + (1.0 - self.known) * img[i0:i1, j0:j1]


def render_sheet(img: np.ndarray, cover: np.ndarray, printed: PrintedSheet, camera: CameraModel, R, t,
                  options: SceneOptions) -> None:
    """Composite the printed sheet (and board-frame occluders) into ``img`` in place, and
    their occluder coverage into ``cover`` (see :func:`sheet_layer`)."""
    layer = sheet_layer(printed, camera, R, t, options)
    if layer is None:
        return
    layer.composite(img)
    if any(o.frame == "board" for o in options.occluders):
        j0, i0, j1, i1 = layer.box
        cover[i0:i1, j0:j1] = np.maximum(cover[i0:i1, j0:j1], layer.occluded)


def sheet_layer(printed: PrintedSheet, camera: CameraModel, R, t, options: SceneOptions) -> SheetLayer | None:
    """The printed sheet (and board-frame occluders) as a :class:`SheetLayer`, or None when
    it covers no pixel.

    Adaptive super-sampling, exact: the printed pattern is constant inside the
    cells of a few families of parallel lines (:func:`_cell_keys`). A pixel
    whose four corners fall in the same cell of every family and on the same
    side of the sheet's edges, and whose corner is farther from every occluder
    outline than the pixel is wide, sees one colour, read at a corner (so does
    a pixel wholly under an occluder); every other pixel gets the n x n
    :func:`sample_pattern` samples, from n = 8 through :func:`_refine_pixels`."""
    sheet = printed.box_mm
    board_occ = [o for o in options.occluders if o.frame == "board"]
    box = marker_box(camera, R, t, [sheet] + [o.bounds() for o in board_occ])
    if box is None:
        return None
    j0, i0, j1, i1 = box
    n = int(options.supersample)
    scene = lambda xn, yn: _scene_at_rays(printed, R, t, options, board_occ, xn, yn)  # noqa: E731
    if _ADAPTIVE and n > 1:
        cxn, cyn = grid_rays(camera, np.arange(j0, j1 + 1) - 0.5, np.arange(i0, i1 + 1) - 0.5)
        label, occ, bx, by, front = scene(cxn, cyn)
        mixed = _may_hold_edge(printed, board_occ, bx, by, front, occ)
        ref = label[:-1, :-1]
        value = np.where(ref == _BACKGROUND, 0.0, ref)
        known = (ref != _BACKGROUND).astype(float)
        occ_frac = occ[:-1, :-1].astype(float)
        rays = lambda py, px: _rays_from_corners(cxn, cyn, py, px, n)  # noqa: E731
    else:
        mixed = np.ones((i1 - i0, j1 - j0), dtype=bool)
        value, known, occ_frac = (np.zeros(mixed.shape) for _ in range(3))
        rays = lambda py, px: _rays_of_samples(camera, py + i0, px + j0, n)  # noqa: E731
    iy, ix = np.nonzero(mixed)
    per = max(1, _CHUNK_SAMPLES // (n * n))
    quadtree = _QUADTREE and _ADAPTIVE and n >= _QUADTREE_FROM and n & (n - 1) == 0
    for k0 in range(0, len(iy), per):
        py, px = iy[k0:k0 + per], ix[k0:k0 + per]
        if quadtree:
            edge = lambda bx, by, front: _cells_mixed(printed, board_occ, bx, by, front)  # noqa: E731
            parts = _refine_pixels(scene, edge, R, t, cxn, cyn, py, px, n)
            value[py, px], known[py, px], occ_frac[py, px] = parts
            continue
        label, occ = scene(*rays(py, px))[:2]
        value[py, px] = np.where(label == _BACKGROUND, 0.0, label).mean(axis=1)
        known[py, px] = (label != _BACKGROUND).mean(axis=1)
        occ_frac[py, px] = occ.mean(axis=1)
    return SheetLayer(box, value, known, occ_frac)


@lru_cache(maxsize=16)
def sample_pattern(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The n x n sample positions ``(u, v)`` of the flat super-sampling path, as
    fractions 0..1 from a pixel's top-left corner (right, down): correlated
    multi-jittered (Kensler 2013) with fixed permutations and no jitter. Each of
    the n x n strata holds one sample and all n^2 x (and y) positions differ, so
    near axis-aligned edges are resolved to 1/n^2 px instead of 1/n."""
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    return _stratum_sample(n, i.ravel(), j.ravel())


@lru_cache(maxsize=16)
def _cmj_permutations(n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    return rng.permutation(n), rng.permutation(n)


def _stratum_sample(n: int, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The :func:`sample_pattern` sample of stratum ``(i, j)`` (column, row of the n x n strata)."""
    perm_x, perm_y = _cmj_permutations(n)
    return (i + (perm_x[j] + 0.5) / n) / n, (j + (perm_y[i] + 0.5) / n) / n


def _rays_from_corners(cxn, cyn, py, px, n: int):
    """Rays ``(k, n*n)`` of the :func:`sample_pattern` samples of pixels ``(py, px)``
    (indices into the corner grids ``cxn``, ``cyn``): bilinear in the four corner
    rays, which is the node grid's own interpolation because nodes lie on pixel corners."""
    u, v = sample_pattern(n)
    wx, wy = u[None, :], v[None, :]
    out = []
    for c in (cxn, cyn):
        top = c[py, px][:, None] * (1 - wx) + c[py, px + 1][:, None] * wx
        bottom = c[py + 1, px][:, None] * (1 - wx) + c[py + 1, px + 1][:, None] * wx
        out.append(top * (1 - wy) + bottom * wy)
    return out


def _rays_of_samples(camera: CameraModel, rows, cols, n: int):
    """Rays ``(k, n*n)`` of the :func:`sample_pattern` samples of pixels ``(rows, cols)``, one by one."""
    u, v = sample_pattern(n)
    return normalized_rays(camera, cols[:, None] - 0.5 + u[None, :], rows[:, None] - 0.5 + v[None, :])


def _pixel_bilinear(cxn, cyn, py, px) -> list[np.ndarray]:
    """Per pixel ``(py, px)``, the coefficients ``(4, K)`` of its rays as
    ``a + b u + c v + d u v`` over fractions ``(u, v)`` (0..1, right and down):
    bilinear in the pixel's corner rays, i.e. the node grid's own interpolation."""
    out = []
    for c in (cxn, cyn):
        c00, c01, c10, c11 = c[py, px], c[py, px + 1], c[py + 1, px], c[py + 1, px + 1]
        out.append(np.stack([c00, c01 - c00, c10 - c00, c11 - c01 - c10 + c00]))
    return out


def _rays_at(coeffs, cells, u, v):
    """Rays at fractions ``(u, v)`` of the pixels ``cells`` (indices into ``coeffs``)."""
    out = []
    for co in coeffs:
        a, b, c, d = (np.take(co[i], cells) for i in range(4))
        out.append(a + u * (b + v * d) + v * c)
    return out


def _refine_pixels(scene, edge, R, t, cxn, cyn, py, px, n: int):
    """Area-weighted ``(value, known, occluded)`` of pixels ``(py, px)``, equal to
    :func:`sample_pattern` super-sampling (n a power of 2) but by quadtree: each cell
    is split in four; a child whose corners ``edge`` proves uniform is read once at
    its centre, the others split on, down to the n x n strata, each read at its sample."""
    k = len(py)
    coeffs = _pixel_bilinear(cxn, cyn, py, px)
    sums = [np.zeros(k) for _ in range(3)]
    cell, u0, v0 = np.arange(k), np.zeros(k), np.zeros(k)
    size = 1.0

    def read(cells, u, v, area):
        label, occ = scene(*_rays_at(coeffs, cells, u, v))[:2]
        seen = label != _BACKGROUND
        for acc, w in zip(sums, (np.where(seen, label, 0.0), seen, occ)):
            acc += np.bincount(cells, weights=w * area, minlength=k)

    while True:
        size /= 2
        cell = np.repeat(cell, 4)
        u0 = np.repeat(u0, 4) + np.tile([0.0, size, 0.0, size], len(u0))
        v0 = np.repeat(v0, 4) + np.tile([0.0, 0.0, size, size], len(v0))
        if size * n <= 1.0 + 1e-9:  # the strata themselves: read each at its pattern sample
            read(cell, *_stratum_sample(n, np.rint(u0 * n).astype(int), np.rint(v0 * n).astype(int)),
                 size * size)
            return sums
        cu = np.stack([u0, u0 + size, u0, u0 + size])
        cv = np.stack([v0, v0, v0 + size, v0 + size])
        xn, yn = _rays_at(coeffs, cell, cu, cv)
        mixed = edge(*rays_to_board(R, t, xn, yn))
        flat = ~mixed
        read(cell[flat], u0[flat] + size / 2, v0[flat] + size / 2, size * size)
        cell, u0, v0 = cell[mixed], u0[mixed], v0[mixed]
        if not len(cell):
            return sums


def _edge_keys(printed: PrintedSheet, board_occ, bx, by, front, limit: float = np.inf):
    """``(keys, occ_dist)``: integer arrays equal at two points of a convex region
    only if no edge of the print or the sheet can lie between them; and each
    point's distance (mm) to the nearest occluder outline (inf without occluders),
    exact up to ``limit`` and a lower bound beyond."""
    safe_x = np.where(front, bx, 0.0)
    safe_y = np.where(front, by, 0.0)
    keys = printed.cell_keys(safe_x, safe_y)
    x0, y0, x1, y1 = printed.box_mm
    keys.append((safe_x >= x0).astype(np.int8) + (safe_x >= x1))
    keys.append((safe_y >= y0).astype(np.int8) + (safe_y >= y1))
    keys.append(front)
    occ_dist = np.full(front.shape, np.inf)
    for occ in board_occ:
        d = occ.box_distance(safe_x, safe_y)
        near = d <= limit  # beyond, the box distance already proves the cell clear
        d[near] = occ.boundary_distance(safe_x[near], safe_y[near])
        occ_dist = np.minimum(occ_dist, d)
    return keys, occ_dist


def _reach(cx, cy) -> np.ndarray:
    """For cells given by corners ``(4, ...)`` (order 00, 01, 10, 11), the largest
    distance from corner 0 to another corner: the cell lies in that ball (convex)."""
    return np.max([np.hypot(cx[k] - cx[0], cy[k] - cy[0]) for k in (1, 2, 3)], axis=0)


def _may_hold_edge(printed: PrintedSheet, board_occ, bx, by, front, covered) -> np.ndarray:
    """``(h, w)`` mask of pixels (between the ``(h+1, w+1)`` corner samples)
    that may hold an edge of the pattern, the sheet or an occluder; ``covered``:
    corners inside a board occluder."""
    corners = lambda a: np.stack([a[:-1, :-1], a[:-1, 1:], a[1:, :-1], a[1:, 1:]])  # noqa: E731
    reach = 1.01 * _reach(corners(np.where(front, bx, 0.0)), corners(np.where(front, by, 0.0))) + 1e-9
    keys, occ_dist = _edge_keys(printed, board_occ, bx, by, front, float(reach.max(initial=0.0)))
    mixed = np.zeros((bx.shape[0] - 1, bx.shape[1] - 1), dtype=bool)
    for k in keys:
        ref = k[:-1, :-1]
        mixed |= (ref != k[1:, :-1]) | (ref != k[:-1, 1:]) | (ref != k[1:, 1:])
    if board_occ:
        clear = occ_dist[:-1, :-1] > reach  # no occluder outline crosses the pixel
        mixed = (mixed & ~(clear & covered[:-1, :-1])) | ~clear  # wholly covered: one colour
    return mixed


def _cells_mixed(printed: PrintedSheet, board_occ, bx, by, front) -> np.ndarray:
    """``(M,)`` mask of cells, given by their ``(4, M)`` corners, that may hold an edge."""
    reach = 1.01 * _reach(np.where(front, bx, 0.0), np.where(front, by, 0.0)) + 1e-9
    keys, occ_dist = _edge_keys(printed, board_occ, bx, by, front, float(reach.max(initial=0.0)))
    mixed = np.zeros(front.shape[1:], dtype=bool)
    for k in keys:
        mixed |= (k[1:] != k[0]).any(axis=0)
    if board_occ:
        clear = occ_dist[0] > reach
        covered = np.zeros(clear.shape, dtype=bool)
        for occ in board_occ:
            covered |= front[0] & occ.contains(bx[0], by[0])
        mixed = (mixed & ~(clear & covered)) | ~clear
    return mixed


def _scene_at_rays(printed: PrintedSheet, R, t, options, board_occ, xn, yn):
    """``(label, occluded, bx, by, front)`` along normalised rays: the radiance
    of the sheet or occluder seen there, or ``_BACKGROUND``; whether a board occluder
    covers it; where the ray meets the board (mm) and whether in front of the camera."""
    bx, by, front = rays_to_board(R, t, xn, yn)
    sheet = printed.box_mm
    on_sheet = front & (bx >= sheet[0]) & (bx < sheet[2]) & (by >= sheet[1]) & (by < sheet[3])
    facing = float(R[:, 2] @ t) < 0  # camera on the printed side of the plane
    grey = printed.intensity(np.where(on_sheet, bx, 0.0), np.where(on_sheet, by, 0.0)) if facing \
        else 1.0  # the blank back of the sheet
    level = options.paper_black + (options.paper_white - options.paper_black) * grey
    label = np.where(on_sheet, level, _BACKGROUND)
    occluded = np.zeros(on_sheet.shape, dtype=bool)
    for occ in board_occ:
        inside = front & occ.contains(bx, by)
        label = np.where(inside, occ.colour, label)
        occluded |= inside
    return label, occluded, bx, by, front


def paint_image_occluders(img: np.ndarray, cover: np.ndarray, occluders, n: int) -> None:
    """Paint image-frame occluders into ``img`` in place. A pixel whose corner is
    farther from the outline than the pixel's diagonal is wholly in or out; the
    others get the n x n :func:`sample_pattern` samples."""
    h, w = img.shape
    u, v = sample_pattern(n)
    for occ in occluders:
        x0, y0, x1, y1 = occ.bounds()
        j0, i0 = max(0, int(np.floor(x0))), max(0, int(np.floor(y0)))
        j1, i1 = min(w, int(np.ceil(x1)) + 1), min(h, int(np.ceil(y1)) + 1)
        if j1 <= j0 or i1 <= i0:
            continue
        cy, cx = np.mgrid[i0:i1, j0:j1] - 0.5  # top-left corner of every pixel
        alpha = occ.contains(cx, cy).astype(np.float32)
        iy, ix = np.nonzero(occ.boundary_distance(cx, cy) <= 1.01 * np.sqrt(2.0))
        per = max(1, _CHUNK_SAMPLES // (n * n))
        for k0 in range(0, len(iy), per):
            py, px = iy[k0:k0 + per], ix[k0:k0 + per]
            inside = occ.contains(cx[py, px][:, None] + u[None, :], cy[py, px][:, None] + v[None, :])
            alpha[py, px] = inside.mean(axis=1)
        region = img[i0:i1, j0:j1]
        region += alpha * (np.float32(occ.colour) - region)
        np.maximum(cover[i0:i1, j0:j1], alpha, out=cover[i0:i1, j0:j1])
