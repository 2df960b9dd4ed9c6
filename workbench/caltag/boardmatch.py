"""Reading the codes of a lattice of cells and placing it on the board.

A :class:`~workbench.caltag.quads.Lattice` knows its cells only up to a
quarter turn ``q``, an integer offset and - in a mirrored image - a reflection: lattice point
``(a, b)`` is board saddle ``(col, row) = rot_q(a, b) + (ox, oy)`` (mirrored: ``rot_q(-a, b)``),
with ``rot_q`` ``q`` counter-clockwise quarter turns. :func:`match_board` scores *every*
placement at once against the layout's known bit grids - all markers, four rotations, both
handednesses, every offset - from the code dots sampled in all cells (soft bits: a confident wrong
dot costs 1, an unsure one 1/2). A placement is accepted only when it is far
better than the runner-up and far better than chance, so a lattice whose single
codes fail their CRC (dots of 1.4 px at long range) is still read, while
clutter and plain checkerboards are not. Exact single-code reads (the
original CALTag's CRC test) are counted too and reported as decoded IDs.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from workbench.caltag.layout import UNITS_PER_SQUARE, Layout
from workbench.caltag.quads import Lattice
from workbench.caltag.saddle import sample

_UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], np.float32)


@dataclass(frozen=True)
class CellBits:
    """Sampled code dots of ``M`` cells, in lattice orientation (``[i, j]``,
    ``i`` from the cell's top = +b side, ``j`` from its -a side): ``soft``
    ``(M, n, n)`` in [-1, 1] (+1 = surely white), ``contrast`` ``(M,)`` in
    grey levels."""

    soft: np.ndarray
    contrast: np.ndarray


@dataclass(frozen=True)
class Placement:
    """Accepted placement of a lattice on the board."""

    rotation: int            # q: quarter turns lattice -> board
    offset: tuple[int, int]  # (ox, oy) in squares
    errors: float            # soft dot errors of this placement
    runner_up: float         # ... of the best other placement
    n_dots: int
    exact_ids: list[int]     # markers whose 16 dots all read right
    rows: np.ndarray         # grid (row, col) of the lattice points on the board
    cols: np.ndarray
    points_px: np.ndarray
    weak: bool = False       # one exact code only: needs a second, independent one
    mirrored: bool = False   # the image shows the board mirrored


def _cell_homographies(lattice: Lattice) -> np.ndarray:
    index = lattice.point_index()
    Hs = np.empty((len(lattice.cells), 3, 3))
    for m, (a, b) in enumerate(lattice.cells):
        quad = np.array([lattice.points_px[index[(a + ua, b + ub)]] for ua, ub in ((0, 0), (1, 0), (1, 1), (0, 1))],
                        np.float32)
        Hs[m] = cv2.getPerspectiveTransform(_UNIT, quad)
    return Hs


def _apply(Hs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``(M, K, 2)`` images of ``(K, 2)`` cell-unit points under ``M`` homographies."""
    p = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)
    q = np.einsum("mij,kj->mki", Hs, p)
    return q[..., :2] / q[..., 2:3]


def _dot_units(side: int, kind: str = "checker") -> np.ndarray:
    """Cell-unit (0..1) centres of the code dots ``[i, j]`` (``i`` from the top of the printed
    grid, ``j`` from its left), row-major. Checker: the code is centred in the cell. Rotated:
    it is drawn in the octagon's diamond frame (``a`` along its bottom-right edge, ``b`` along
    its bottom-left edge, 0..8 units), i.e. turned 45 degrees."""
    lo = (UNITS_PER_SQUARE - side) / 2
    i, j = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    u = lo + j + 0.5
    v = lo + (side - 1 - i) + 0.5
    if kind == "rotated":  # diamond (a, b) = (u, v) -> cell units: a = dx + dy + 4, b = dy - dx + 4
        half = UNITS_PER_SQUARE / 2
        u, v = half + (u - v) / 2, (u + v) / 2
    return np.column_stack([u.ravel(), v.ravel()]) / UNITS_PER_SQUARE


def mirror_grid(soft: np.ndarray, kind: str) -> np.ndarray:
    """Dot grids ``(M, n, n)`` as the printed code would be sampled in a mirror image (the cell
    flipped along its ``a`` axis): checker, the dot columns reverse; rotated, the diamond's
    ``a`` and ``b`` axes swap (an anti-transpose)."""
    if kind == "rotated":
        return soft[:, ::-1, ::-1].transpose(0, 2, 1)
    return soft[:, :, ::-1]


# Threshold references, cell units: the border ring inside the cell (the cell's own colour) and
# points of the other colour next to it. Checker: 1 unit inside / outside the square's edges.
# Rotated: inside the octagon outside its code, and 1-1.5 units in from the cell's corners -
# white at the two corners without a bow-tie, black in the bow-ties at the other two. Which
# pair is white depends on the lattice's quarter turn, so both are sampled and the brighter
# taken (the octagon cells are all dark).
def _corner_pair(corners) -> np.ndarray:
    inward = np.array([(1.0, 1.0), (1.5, 0.6), (0.6, 1.5)])
    return np.concatenate([np.asarray(c, float) + inward * np.sign(np.array([4.0, 4.0]) - c) for c in corners])


_RINGS = {
    "checker": (np.array([(1, 1), (4, 1), (7, 1), (7, 4), (7, 7), (4, 7), (1, 7), (1, 4)], float),
                [np.array([(-1, 2), (-1, 6), (9, 2), (9, 6), (2, -1), (6, -1), (2, 9), (6, 9)], float)]),
    "rotated": (np.array([(3.25, 1.75), (4.75, 1.75), (6.25, 3.25), (6.25, 4.75), (4.75, 6.25),
                          (3.25, 6.25), (1.75, 4.75), (1.75, 3.25)], float),
                [_corner_pair([(0, 8), (8, 0)]), _corner_pair([(0, 0), (8, 8)])]),
}


def sample_cells(grey: np.ndarray, lattice: Lattice, side: int, kind: str = "checker") -> CellBits:
    """Soft code dots of every cell of ``lattice`` (float grey image in [0, 1]).

    Each cell's threshold is midway between its own border ring and points of the other
    colour next to it (checker: the neighbours' rings, 1 unit outside its edges; rotated: the
    cell's white corners): the layout guarantees those are the two colours, so uneven light
    cancels.
    """
    own_units, other_groups = _RINGS[kind]
    Hs = _cell_homographies(lattice)
    dots = _apply(Hs, _dot_units(side, kind))
    own = _apply(Hs, own_units / UNITS_PER_SQUARE)
    v_dots = sample(grey, dots[..., 0], dots[..., 1])
    v_own = np.median(sample(grey, own[..., 0], own[..., 1]), axis=1)
    v_other = np.max([np.median(sample(grey, o[..., 0], o[..., 1]), axis=1)
                      for o in (_apply(Hs, g / UNITS_PER_SQUARE) for g in other_groups)], axis=0)
    thr = 0.5 * (v_own + v_other)
    half = np.maximum(0.5 * np.abs(v_own - v_other), 1e-3)
    # the sign of (other - own) says which way is white for this cell
    sign = np.where(v_own < v_other, 1.0, -1.0)
    white_is_high = np.where(lattice.dark, 1.0, -1.0) * sign  # +1 when the cell's colour was read right
    # small dots are blurred to a fraction of the full contrast: half of it is already sure
    soft = np.clip((v_dots - thr[:, None]) / (0.5 * half[:, None]), -1, 1)
    soft = soft * np.where(white_is_high > 0, 1.0, 0.0)[:, None]  # a cell of the wrong colour says nothing
    return CellBits(soft.reshape(-1, side, side).astype(np.float64), np.abs(v_own - v_other))


def _rot(q: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    for _ in range(q % 4):
        x, y = -y, x
    return x, y


#: Acceptance margin: the runner-up placement must have at least this fraction of the lattice's
#: dots (and at least MIN_MARGIN_DOTS) more errors than the best; below it two placements are
#: too alike to tell (e.g. a lattice that shows only one marker's worth of distinct codes).
MARGIN_FRACTION = 0.08
MIN_MARGIN_DOTS = 3.0


def match_board(lattice: Lattice, bits: CellBits, layout: Layout, *, max_error_rate: float = 0.3,
                z_chance: float = 6.0, joint: bool = True, mirrored: bool = True) -> Placement | None:
    """The best placement of ``lattice`` on ``layout`` if it is unambiguous, else None.

    Cells that fall outside the marker grid cost half their dots (chance);
    cells of the wrong colour cost all of them. Acceptance: errors <=
    ``max_error_rate`` of the dots, a runner-up margin of at least
    :data:`MARGIN_FRACTION` of the dots (and :data:`MIN_MARGIN_DOTS`), and either two exact
    code reads or an error count ``z_chance`` standard deviations below chance (``joint=False``:
    exact code reads only, as the original CALTag). A placement with a single
    exact code read and the other tests passed is returned with ``weak=True``:
    the caller accepts it only together with another weak placement of a
    different marker that agrees with it (a board cut in pieces by an occluder).
    ``mirrored``: also try the mirror images of the placements (a camera or app that
    mirrors the picture); the lattice's handedness then differs from the board's.
    """
    side = layout.spec.side
    nbits = side * side
    board = (layout.code_grids().astype(np.float64) * 2 - 1).reshape(layout.rows * layout.cols, nbits)  # +1 white
    board_dark = _board_dark_cells(layout)
    M = len(lattice.cells)
    n_dots = M * nbits
    per_q = []  # (mirror, q, OX, OY, err (K,), exact (K, M), rc (K, M), cc (K, M))
    for mirror in (False, True) if mirrored else (False,):
        # a mirror image swaps the lattice's a axis: cell (a, b) becomes (-a - 1, b)
        soft_m = mirror_grid(bits.soft, layout.kind) if mirror else bits.soft
        centres = lattice.cells + 0.5
        if mirror:
            centres = centres * [-1, 1]
        for q in range(4):
            soft_q = np.rot90(soft_m, q, axes=(1, 2)).reshape(M, nbits)
            # every cell against every board cell once (M x R*C), then gathered per offset
            agree = soft_q[:, None, :] * board[None, :, :]
            pair_err = np.clip(0.5 - 0.5 * agree, 0, 1).sum(axis=2)
            pair_exact = np.asarray((agree > 0).all(axis=2))
            cx, cy = _rot(q, centres[:, 0], centres[:, 1])
            ca, cb = np.round(cx - 0.5).astype(int), np.round(cy - 0.5).astype(int)
            ox = np.arange(-ca.max(), layout.cols - ca.min())
            oy = np.arange(-cb.max(), layout.rows - cb.min())
            OX2, OY2 = np.meshgrid(ox, oy, indexing="ij")
            OX, OY = OX2.ravel(), OY2.ravel()
            c = ca[None, :] + OX[:, None]  # (K, M)
            r = cb[None, :] + OY[:, None]
            inside = (c >= 0) & (c < layout.cols) & (r >= 0) & (r < layout.rows)
            rc, cc = np.clip(r, 0, layout.rows - 1), np.clip(c, 0, layout.cols - 1)
            cell = np.arange(M)[None, :]
            board_cell = rc * layout.cols + cc  # (K, M)
            colour_ok = board_dark[rc, cc] == lattice.dark[None, :]
            cell_err = np.where(inside, np.where(colour_ok, pair_err[cell, board_cell], nbits), nbits / 2)
            exact = inside & colour_ok & pair_exact[cell, board_cell]
            per_q.append((mirror, q, OX, OY, cell_err.sum(axis=1), exact, rc, cc))
    errs = np.concatenate([err for *_, err, _exact, _rc, _cc in per_q])
    if not len(errs):
        return None
    order = np.argsort(errs)
    e0 = float(errs[order[0]])
    runner = float(errs[order[1]]) if len(errs) > 1 else float(n_dots)
    k = int(order[0])
    for mirror, q, OX, OY, err, exact, rc, cc in per_q:  # noqa: B007  (the block holding k is read after the break)
        if k < len(err):
            break
        k -= len(err)
    offset = (int(OX[k]), int(OY[k]))
    exact, rc, cc = exact[k], rc[k], cc[k]
    chance_limit = n_dots / 2 - z_chance * np.sqrt(n_dots) / 2
    margin_ok = runner - e0 >= max(MIN_MARGIN_DOTS, MARGIN_FRACTION * n_dots)
    exact_count = int(exact.sum())
    strong = exact_count >= 2 or (joint and e0 <= chance_limit)
    if e0 > max_error_rate * n_dots or not margin_ok or not (strong or exact_count == 1):
        return None
    weak = not strong
    px, py = _rot(q, -lattice.points[:, 0] if mirror else lattice.points[:, 0], lattice.points[:, 1])
    cols, rows = px + offset[0], py + offset[1]
    on_board = (cols >= 0) & (cols <= layout.cols) & (rows >= 0) & (rows <= layout.rows)
    ids = sorted(int(layout.ids[r, c]) for r, c, ok in zip(rc, cc, exact) if ok)
    return Placement(q, offset, e0, runner, n_dots, ids, rows[on_board].astype(int), cols[on_board].astype(int),
                     lattice.points_px[on_board], weak, bool(mirror))


def _board_dark_cells(layout: Layout) -> np.ndarray:
    """``(R, C)`` True where the marker cell is dark: the checker's black squares; every cell
    of the rotated layout (its octagon is black)."""
    if layout.kind == "rotated":
        return np.ones((layout.rows, layout.cols), bool)
    return (np.add.outer(np.arange(layout.rows), np.arange(layout.cols)) % 2) == 1
