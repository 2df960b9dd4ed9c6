"""Candidate checker cells (quads) and the lattices they form.

Pixel convention: OpenCV's ((0, 0) = centre of the top-left pixel).

A *quad* is a dark or light blob whose outline is a convex quadrilateral: a
black or white square of the checker. Its corners are ordered so that, with
``c0`` as origin, ``c0 -> c1`` is the lattice's +a axis and ``c0 -> c3`` its +b
axis with a negative image-space cross product, i.e. the same handedness as
board x (columns) and board y (rows, up the page) seen from the front. Quads
that share corners grow into a *lattice*: cells ``(a, b)`` with integer
lattice corners, known up to a quarter turn and an offset from the board's
own (rows, cols) - :mod:`workbench.caltag.boardmatch` finds those.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from workbench.imageio import LazyGrey


@dataclass(frozen=True)
class Quads:
    """``N`` candidate cells: ``corners_px`` ``(N, 4, 2)`` ordered as in the
    module doc, ``dark`` ``(N,)`` True for a black square."""

    corners_px: np.ndarray
    dark: np.ndarray

    def __len__(self) -> int:
        return len(self.dark)

    @property
    def centres_px(self) -> np.ndarray:
        return self.corners_px.mean(axis=1)

    @property
    def sizes_px(self) -> np.ndarray:
        """Side of a square of the same area, px."""
        c = self.corners_px
        x, y = c[..., 0], c[..., 1]
        area = 0.5 * np.abs((x * y[:, _NEXT] - x[:, _NEXT] * y).sum(axis=1))
        return np.sqrt(area)


@dataclass(frozen=True)
class Lattice:
    """Cells grown from quads: ``cells`` ``(M, 2)`` int lattice (a, b) of each
    cell's lower corner, ``dark`` ``(M,)``, and lattice points ``points``
    ``(P, 2)`` int with their image positions ``points_px`` ``(P, 2)``."""

    cells: np.ndarray
    dark: np.ndarray
    points: np.ndarray
    points_px: np.ndarray
    cell_px: float  # median cell side, px

    def point_index(self) -> dict[tuple[int, int], int]:
        return {(int(a), int(b)): i for i, (a, b) in enumerate(self.points)}


def to_uint8(grey: np.ndarray | LazyGrey, original: np.ndarray | None = None) -> np.ndarray:
    """Contrast-stretched 8-bit copy (16-bit files often use only 10-12 bits);
    an 8-bit ``original`` that already spans most of the range is used as is. The range is
    read on every second pixel: on an 1/8 size copy a small marker on a plain surface averaged
    away, and the stretch of the surface's narrow range amplified the noise past the
    binarisation offset."""
    eight_bit = original if original is not None and original.dtype == np.uint8 and original.ndim == 2 else None
    if isinstance(grey, LazyGrey):
        eight_bit = grey.frame
    # the 8-bit frame has the same levels (to_grey divides by 255), 4x less to read
    src = eight_bit if eight_bit is not None else grey
    assert not isinstance(src, LazyGrey)  # a LazyGrey always has its 8-bit frame
    small = src[::2, ::2] if min(grey.shape) > 64 else src
    lo, hi, _, _ = cv2.minMaxLoc(small)
    if eight_bit is not None:
        lo, hi = lo / 255.0, hi / 255.0
        if hi - lo > 0.6:
            return eight_bit
    if hi - lo < 1e-6:
        return np.zeros(grey.shape, np.uint8)
    full = grey.region(0, grey.shape[0], 0, grey.shape[1]) if isinstance(grey, LazyGrey) else grey
    return cv2.convertScaleAbs(full, alpha=255.0 / (hi - lo), beta=-255.0 * lo / (hi - lo))


def local_mean(grey8: np.ndarray, block_px: int) -> np.ndarray:
    """The ``block_px`` box mean the binarisation compares against (computed once per scale)."""
    return cv2.blur(grey8, (block_px, block_px))


def find_quads(grey8: np.ndarray, *, block_px: int = 31, offset: int = 10, scale: float = 1.0,
               min_side_px: float = 5.0, dark: bool = True, light: bool = True,
               mean: np.ndarray | None = None, separate: bool = True, round_erosion: bool = False) -> Quads:
    """Dark and light convex quadrilaterals of an 8-bit image.

    Binarisation is local: a pixel is dark below, light above its
    ``block_px`` box mean by ``offset`` grey levels (uneven light shifts the
    mean, not the test; ``mean`` may be passed in when it is already known);
    ``dark``/``light`` select the polarities searched. Each mask is closed and
    eroded by one pixel so that squares touching at a corner come apart.
    ``scale`` multiplies the corners (for images downsampled by ``1/scale``).
    ``separate=False`` skips the closing and erosion: the rotated layout's octagons never touch
    each other, and at cells under ~25 px their thin dark ring would not survive the erosion.
    ``round_erosion``: erode with the 5 x 5 disc instead of the square. The square reaches 2 px
    along the axes but 2.8 px along the diagonals, so squares touching along an axis - a board
    turned ~35-55 deg in the image plane, squares under ~16 px - stay joined; the disc separates
    them but keeps diagonal contacts (the upright board) joined more often (see
    :func:`workbench.caltag.detect.search_lattices`, which runs it only as a second try).
    """
    if mean is None:
        mean = local_mean(grey8, block_px)
    corners, polarity = [], []
    for is_dark, wanted in ((True, dark), (False, light)):
        if not wanted:
            continue
        if is_dark:
            mask = cv2.compare(grey8, cv2.subtract(mean, offset), cv2.CMP_LT)  # type: ignore[call-overload]
        else:
            mask = cv2.compare(grey8, cv2.add(mean, offset), cv2.CMP_GT)  # type: ignore[call-overload]
        if separate:
            # closing fills code dots of 1-2 px that would otherwise cut the thin
            # border ring of a small square; the erosion then separates the squares
            # (a 3 x 3 closing then a 3 x 3 erosion is a 3 x 3 dilation then a 5 x 5 erosion:
            # the same mask in one pass less)
            mask = cv2.erode(cv2.dilate(mask, _KERNEL), _DISC_5 if round_erosion else _KERNEL_5)
        q = _quads_of_mask(mask, min_side_px)
        corners.append(q)
        polarity.append(np.full(len(q), is_dark))
    c = np.concatenate(corners) if corners else np.zeros((0, 4, 2))
    # erosion moved every edge in by ~1 px: push the corners back out
    centre = c.mean(axis=1, keepdims=True)
    rad = c - centre
    norm = np.linalg.norm(rad, axis=2, keepdims=True)
    c = centre + rad * (1 + (ERODE_PUSH_PX if separate else 0.0) / np.maximum(norm, 1e-6))
    return Quads((c + 0.5) * scale - 0.5, np.concatenate(polarity) if polarity else np.zeros(0, bool))


_KERNEL = np.ones((3, 3), np.uint8)
_KERNEL_5 = np.ones((5, 5), np.uint8)
_DISC_5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
#: How far the corners are pushed back out after the 3 x 3 erosion (px at the search scale):
#: the erosion moves a straight edge by 1 px, a corner by up to sqrt(2).
ERODE_PUSH_PX = 1.4
#: approxPolyDP tolerance as a fraction of the outline's length: loose enough for 5 px squares.
APPROX_FRAC = 0.06
#: A quad must fill this fraction of its blob (a blob with a dent is not a square).
MIN_FILL = 0.7
#: Shortest side over longest side: squares seen at up to ~70 deg stay above it.
MIN_SIDE_RATIO = 0.3
#: At most this many quads per mask (a 6 x 8 board has 48 + 28 border squares; clutter rarely
#: gives more than a few hundred). Bounds the work per frame on noise images.
MAX_QUADS = 600


def _outer_blobs(mask: np.ndarray, min_area: float, max_area: float) -> tuple[list[np.ndarray], list[float]]:
    """Outer outlines of the mask's blobs whose area lies in [min_area, max_area], and their areas.

    ``RETR_LIST`` is half the cost of a hierarchy; outer outlines are told from holes
    by their orientation (negative signed area). Outlines of fewer than four points (specks
    of one or two pixels, half of a clutter mask's) are dropped before any area is computed.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    area = cv2.contourArea
    found = [(c, -a) for c in contours if len(c) >= 4 for a in (area(c, True),) if min_area <= -a <= max_area]
    return [c for c, _ in found], [a for _, a in found]


def _quads_of_mask(mask: np.ndarray, min_side_px: float) -> np.ndarray:
    out = []
    blobs, areas = _outer_blobs(mask, min_side_px ** 2, mask.shape[0] * mask.shape[1] / 4)
    approx_poly, arc_length, convex, area_of = cv2.approxPolyDP, cv2.arcLength, cv2.isContourConvex, cv2.contourArea
    for cnt, area in zip(blobs, areas):
        approx = approx_poly(cnt, APPROX_FRAC * arc_length(cnt, True), True)
        if len(approx) == 4 and convex(approx) and area_of(approx) >= MIN_FILL * area:
            out.append(approx)
    if not out:
        return np.zeros((0, 4, 2))
    q = np.stack(out).reshape(-1, 4, 2).astype(np.float64)
    sides = np.hypot(*(q - q[:, _NEXT]).transpose(2, 0, 1))
    q = q[sides.min(axis=1) >= MIN_SIDE_RATIO * sides.max(axis=1)]
    if not len(q):
        return np.zeros((0, 4, 2))
    if len(q) > MAX_QUADS:  # bound the work on noise and heavy clutter: keep the largest
        d1, d2 = q[:, 2] - q[:, 0], q[:, 3] - q[:, 1]
        q = q[np.argsort(-np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))[:MAX_QUADS]]
    # order: cross((c1 - c0), (c3 - c0)) < 0
    e1, e3 = q[:, 1] - q[:, 0], q[:, 3] - q[:, 0]
    cross = e1[:, 0] * e3[:, 1] - e1[:, 1] * e3[:, 0]
    q[cross > 0] = q[cross > 0][:, ::-1]
    return q


#: Corner index of each corner's successor (``np.roll(..., -1)`` along the corners, as an index).
_NEXT = np.array([1, 2, 3, 0])


#: The octagon outline's corners lie short of the diamond's tips (cut at 3.5 of 4 units):
#: scaling the found quad by this about its centre puts them back on the cell edges' midpoints.
OCTAGON_TIP_SCALE = 1.15


def octagon_cells(quads: Quads) -> Quads:
    """Rotated layout (the original's layout 2): the dark octagons as their marker cells.

    An octagon is a diamond whose tips are the midpoints ``m_i`` of its cell's edges, so the
    cell's corners - the bow-tie saddles - are ``m_i + m_(i+1) - centre``; the corner order
    (and so the handedness) of the quad is kept. Light quads are dropped.
    """
    c = quads.corners_px[quads.dark]
    centre = c.mean(axis=1, keepdims=True)
    tips = centre + OCTAGON_TIP_SCALE * (c - centre)
    corners = tips + np.roll(tips, -1, axis=1) - centre
    return Quads(corners, np.ones(len(c), bool))


def merge_quads(quads: list[Quads]) -> Quads:
    """Concatenate quads of several binarisations, dropping near-duplicates
    (same polarity, centre within 1/4 of the size)."""
    corners = np.concatenate([q.corners_px for q in quads]) if quads else np.zeros((0, 4, 2))
    dark = np.concatenate([q.dark for q in quads]) if quads else np.zeros(0, bool)
    if len(dark) < 2:
        return Quads(corners, dark)
    q = Quads(corners, dark)
    centres, sizes = q.centres_px, q.sizes_px
    tree = cKDTree(centres)
    keep = np.ones(len(dark), bool)
    for i, j in sorted(tree.query_pairs(r=float(np.max(sizes)) * DUPLICATE_SIDES)):
        if keep[i] and keep[j] and dark[i] == dark[j] and \
                np.hypot(*(centres[i] - centres[j])) < DUPLICATE_SIDES * min(sizes[i], sizes[j]):
            keep[j] = False
    return Quads(corners[keep], dark[keep])


_NEIGHBOURS = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
#: A quad whose nearest other quad is farther than this many of its sides has no neighbour cell.
LONE_QUAD_SIDES = 1.6
#: A neighbour quad's centre is looked for within this many sides of the predicted centre.
NEIGHBOUR_SEARCH_SIDES = 0.4
#: Two quads of one polarity whose centres are closer than this many sides are one square.
DUPLICATE_SIDES = 0.25
_UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def _project(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.column_stack([pts, np.ones(len(pts))]) @ H.T
    return p[:, :2] / p[:, 2:3]


_NEIGHBOUR_CORNERS = np.concatenate([_UNIT + d for d in _NEIGHBOURS])  # (32, 2)
#: The four cyclic corner orders of a quad.
_SHIFTS = np.array([np.roll(np.arange(4), -k) for k in range(4)])


def grow_lattices(quads: Quads, *, min_cells: int = 2, corner_tol: float = 0.35,
                  alternate: bool = True) -> list[Lattice]:
    """Group quads into lattices by region growing.

    From a seed cell, the homography of each cell's four corners predicts
    its eight neighbours; a quad of the right polarity (opposite across an
    edge, same across a corner) whose corners all lie within ``corner_tol``
    of a cell side from the predicted ones joins, in whichever of its four
    corner orders fits. Lattices with fewer than ``min_cells`` cells are dropped.
    ``alternate=False``: every neighbour has the same polarity (the rotated layout's octagons).
    """
    n = len(quads)
    if n < min_cells:
        return []
    corners = quads.corners_px
    centres, sizes = quads.centres_px, quads.sizes_px
    tree = cKDTree(centres)
    # a quad without another within 1.6 sides cannot have a neighbour cell
    near, _ = tree.query(centres, k=2)
    used = near[:, 1] > LONE_QUAD_SIDES * sizes
    shifted = corners[:, _SHIFTS]  # (n, 4 shifts, 4, 2)
    want_flip = np.array([alternate and not (da and db) for da, db in _NEIGHBOURS])
    lattices = []
    for seed in np.argsort(-sizes):
        if used[seed]:
            continue
        used[seed] = True
        cells = {(0, 0): (seed, corners[seed])}
        queue = deque([(0, 0)])
        while queue:
            a, b = queue.popleft()
            qi, cc = cells[(a, b)]
            H = cv2.getPerspectiveTransform(_UNIT.astype(np.float32), cc.astype(np.float32)).astype(np.float64)
            pred_all = _project(H, _NEIGHBOUR_CORNERS).reshape(8, 4, 2)
            size = sizes[qi]
            hits = tree.query_ball_point(pred_all.mean(axis=1), NEIGHBOUR_SEARCH_SIDES * size)
            for k, (da, db) in enumerate(_NEIGHBOURS):
                key = (a + da, b + db)
                if key in cells or not hits[k]:
                    continue
                want_dark = quads.dark[qi] != want_flip[k]
                cand = [j for j in hits[k] if not used[j] and quads.dark[j] == want_dark]
                if not cand:
                    continue
                err = np.hypot(*(shifted[cand] - pred_all[k][None, None]).transpose(3, 0, 1, 2)).max(axis=2)
                j, s = np.unravel_index(np.argmin(err), err.shape)
                if err[j, s] < corner_tol * size:
                    used[cand[j]] = True
                    cells[key] = (cand[j], shifted[cand[j], s])
                    queue.append(key)
        if len(cells) >= min_cells:
            lattices.append(_lattice_from_cells(cells, quads, sizes))
    return lattices


def _lattice_from_cells(cells: dict, quads: Quads, sizes: np.ndarray) -> Lattice:
    """The lattice of grown ``cells``: each lattice point at the mean of the cell corners on it."""
    ckeys = sorted(cells)
    cell_ab = np.array(list(cells), dtype=int)                                # (M, 2), grow order
    corner_ab = (cell_ab[:, None, :] + _UNIT.astype(int)[None]).reshape(-1, 2)  # (4M, 2)
    corner_px = np.stack([cc for _qi, cc in cells.values()]).reshape(-1, 2)
    pts, inverse = np.unique(corner_ab, axis=0, return_inverse=True)          # sorted as (a, b) tuples
    inverse = inverse.ravel()
    total = np.zeros((len(pts), 2))
    np.add.at(total, inverse, corner_px)  # in grow order, as a mean of the listed corners adds them
    pts_px = total / np.bincount(inverse, minlength=len(pts))[:, None]
    return Lattice(np.array(ckeys, dtype=int), np.array([quads.dark[cells[k][0]] for k in ckeys]),
                   pts, pts_px, float(np.median([sizes[cells[k][0]] for k in ckeys])))
