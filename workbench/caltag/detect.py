"""The CALTag detector: saddle points of a CALTag layout (checker or rotated) in one image.

CALTag is Atcheson, Heide & Heidrich 2010 (docs/references.md): a checkerboard whose squares
carry a 4 x 4 dot code with a CRC, so that every saddle point is identified even when the board
is partly hidden. This detector follows the original's structure (binarise, find the squares,
read the codes, refine the saddles with Lucchese & Mitra's fit) and adds a joint board match and
point-by-point grid growth, which read boards whose single codes fail their CRC.

Conventions: image positions are OpenCV pixels ((0, 0) = centre of the
top-left pixel, x right, y down); grid ``(row, col)`` is the original's (row 0
= bottom edge of the printed grid, col 0 = its left edge); board positions are
board-frame mm (x = col * square_mm, y = row * square_mm).

Pipeline (:func:`detect`; docs/detector.md has the details and figures):

1. grey float image once; 8-bit contrast-stretched copy for binarisation;
2. at 1/2 and full resolution (scaled with the frame size, :func:`search_scales`) a local-mean
   binarisation gives convex quads (:mod:`workbench.caltag.quads`); for the rotated layout
   (the original's layout 2) the dark octagons, turned into their marker cells;
3. quads sharing corners grow into lattices; their corners are refined to
   sub-pixel saddles (:mod:`workbench.caltag.saddle`) and the lattice grows
   point by point through the saddle test (:mod:`workbench.caltag.grid`);
   if nothing could be placed, single quads with four saddle corners seed it;
4. the code dots of every cell are sampled through the cell's homography and
   the whole lattice is placed on the board jointly - all markers, four
   rotations, mirror images, all offsets - accepting only unambiguous placements
   (:mod:`workbench.caltag.boardmatch`);
5. a robust homography (RANSAC; OpenCV 5.1's USAC_MAGSAC fails on grid-like
   points) of the placed points predicts every missing grid point (local
   homographies under strong distortion); each prediction is refined and kept
   only if it passes the saddle test - the fit is a saddle, it stayed near the
   prediction, and its four quadrants have the layout's colours - which is
   what survives occlusion and border cuts.

Tunables are the module constants below and :class:`DetectOptions`, each with its unit and
reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from workbench.caltag import grid
from workbench.caltag.boardmatch import Placement, match_board, sample_cells
from workbench.caltag.layout import Layout
from workbench.caltag.quads import (Lattice, Quads, find_quads, grow_lattices, local_mean, merge_quads,
                                    octagon_cells, to_uint8)
from workbench.imageio import LazyGrey, to_grey
from workbench.caltag.saddle import (REFINERS, SaddleFit, refine_cornersubpix, refine_quadratic_local, sample,
                                     smooth_sigma_px)
from workbench.errors import UserError

#: A scale whose image is smaller than this (px, either side) is not searched; a smaller image
#: is refused (no marker fits).
MIN_SEARCH_PX = 16
MIN_IMAGE_PX = MIN_SEARCH_PX
#: 8-bit grey frames of more pixels than this are converted to float only where they are read
#: (:class:`~workbench.imageio.LazyGrey`): at 4000 x 3000 the whole float copy cost ~6 ms,
#: 20-25 ms with the page faults of a fresh 48 MB buffer per frame.
LAZY_GREY_PX = 4_000_000
#: Frames whose long side exceeds ``reference_px`` by less than this factor are searched at the
#: plain ``scales``; larger ones at ``scales`` times their size ratio (same physical range),
#: rounded down to a whole number from 2 on.
HIGHRES_FACTOR = 1.5
#: Finer scales are skipped once accepted placements cover this fraction of the grid points
#: (the grid growth recovers the rest).
STOP_COVERAGE = 0.8
#: A saddle fit may move at most this many squares from its start (docs/detector.md, step 6).
MAX_SHIFT_SQUARES = 0.3
#: Smallest saddle-fit half-window (px): a 5 x 5 patch still determines the six coefficients.
MIN_WINDOW_PX = 2
#: A first-pass fit window keeps this many px inside the image edge (room for the point's own
#: movement); see :func:`refine_points`.
EDGE_ROOM_PX = 1
#: The final fit's pre-smoothing stays this many Gaussian sigmas inside the image edge: the blur
#: folds the image back there (BORDER_REFLECT_101), which pulls a saddle fit off the saddle.
EDGE_BLUR_SIGMAS = 2.0
#: Contrast a single-quad seed is judged against: this fraction of the image's grey range
#: (no board contrast is known yet).
SEED_CONTRAST = 0.4
#: A single quad is refined as a seed only if at least this many of its corners show the
#: checker around them before refinement (benchmarks/bench_detect_range.py: 4 lost frames at
#: 14 m, 45 deg).
SEED_CORNERS_SHOWN = 3
#: ... and only if its side is at least this many px at the scale it was found at: below, its corners are a pixel or more
#: off before refinement (a 6 x 8 board with 8 px squares was lost in bench_detect_fp's control).
SEED_PRETEST_MIN_PX = 14.0
#: The single-quad rescue runs only if one of its candidate quads (either colour) shows the
#: checker around at least this many of its unrefined corners (the 14.5 m, 45 deg range frame's
#: quads: 2, their unrefined corners a pixel off; 13 of the speed benchmark's 24 marker-free
#: frames: none) ...
RESCUE_GATE_CORNERS = 2
#: ... by a margin of this fraction of the binarisation offset (2.5 grey levels): most of a
#: marker-free frame's two-corner quads show it by 0.2-1.2 levels (noise), that board's by 6.
RESCUE_GATE_OFFSETS = 0.25
#: At most this many single-quad seeds (the best by their weakest corner) are grown.
MAX_SEEDS = 12
#: A lattice whose corners all lie within this many squares of an already completed one is
#: part of it (growth reached it) and is skipped.
SAME_POINT_SQUARES = 0.25
#: Lattice homography inlier threshold: this many squares, at least LATTICE_RANSAC_MIN_PX.
LATTICE_RANSAC_SQUARES, LATTICE_RANSAC_MIN_PX = 0.1, 2.0
#: Weak placements (one exact code each) agree when their points fit one homography within
#: this many squares.
WEAK_AGREE_SQUARES = 0.1
#: Two placements agree when their points lie within this many squares of each other's
#: homography (or within PLACEMENT_AGREE_PX of shared points when no homography is defined).
PLACEMENT_AGREE_SQUARES, PLACEMENT_AGREE_PX = 0.25, 3.0
#: RANSAC threshold of the merged placements' homography (px): generous, it only checks them.
MERGE_RANSAC_PX = 3.0
#: Inliers of the final board homography: within this many squares, at least 1 px.
INLIER_SQUARES = 0.05


@dataclass(frozen=True)
class DetectOptions:
    """Detector settings (defaults are the benchmarked ones).

    ``scales``: downsampling factors at which quads are searched (1 = full
    resolution), coarse first, for a frame of ``reference_px`` on its long side (larger frames:
    the factors times the size ratio, so a 4000 x 3000 frame finds the board at the range a
    1280 x 960 one does, with the saddles still refined at full resolution): once placements
    cover :data:`STOP_COVERAGE` of the grid the finer scales are skipped; ``block_px``/``offset``: local-mean window (px at that scale)
    and grey-level margin of the binarisation; ``refiner``: ``quadratic`` or
    ``cornersubpix``; ``window_frac``: saddle-fit half-window as a fraction of
    the local square size (clipped to ``[2, max_window_px]`` px);
    ``min_quality``: saddle test - weakest light/dark quadrant difference as a
    fraction of the board's contrast; ``max_error_rate``/``z_chance``: joint
    board-match acceptance (see :func:`workbench.caltag.boardmatch.match_board`);
    ``joint``: accept lattices by the joint dot match (False: only by two
    exact code reads, as the original); ``grow``: predict and test the grid
    points not seen on a quad; ``mirrored``: also read boards seen mirrored (webcams and
    phone apps that mirror the picture; the detection then says ``mirrored``); ``round_retry``:
    when the finest scale placed no board, search its squares once more separated by a round
    erosion - boards turned ~35-55 deg in the image plane with squares under ~16 px, which the
    square erosion leaves joined (docs/detector.md). Off by default: it costs every frame without
    a board two more full-resolution passes and the single-quad rescue (marker-free frames ~1.9x the CPU).
    """

    scales: tuple[float, ...] = (2, 1)
    reference_px: int = 1280
    block_px: int = 31
    offset: int = 10
    refiner: str = "quadratic"
    window_frac: float = 0.12
    max_window_px: int = 10
    min_quality: float = 0.3
    max_error_rate: float = 0.3
    z_chance: float = 6.0
    joint: bool = True
    grow: bool = True
    mirrored: bool = True
    round_retry: bool = False

    def __post_init__(self):
        if self.refiner not in REFINERS:
            raise UserError(f"refiner must be one of {', '.join(REFINERS)} (got {self.refiner!r})")


@dataclass
class Detection:
    """Saddle points found in one image (see module doc for conventions).

    ``rows``/``cols`` (N,) int grid indices, ``image_px`` (N, 2) px,
    ``board_mm`` (N, 2) mm, ``quality`` (N,) in [0, 1] (weakest quadrant
    contrast relative to the board's); ``ids`` marker IDs read exactly (CRC
    equivalent); ``rotation`` quarter turns (counter-clockwise, image y up) of
    the board's +x axis from the image's +x axis, or None; ``homography`` 3x3
    board mm -> px or None; ``n_inliers`` points within the homography's
    threshold; ``residual_px`` RMS distance of those points to it.
    """

    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cols: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    board_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    quality: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ids: list[int] = field(default_factory=list)
    rotation: int | None = None
    homography: np.ndarray | None = None
    n_inliers: int = 0
    residual_px: float = float("nan")
    mirrored: bool = False

    @property
    def ok(self) -> bool:
        return len(self.rows) >= 4

    def __len__(self) -> int:
        return len(self.rows)

    def to_json(self, image_path: str) -> dict:
        """The issue's JSON object for one image."""
        points = [{"row": int(r), "col": int(c), "x": float(p[0]), "y": float(p[1]),
                   "x_mm": float(m[0]), "y_mm": float(m[1]), "quality": round(float(q), 4)}
                  for r, c, p, m, q in zip(self.rows, self.cols, self.image_px, self.board_mm, self.quality)]
        return {"image": str(image_path), "ok": self.ok, "points": points, "ids": list(self.ids), "error": None,
                "mirrored": bool(self.mirrored)}


def detect(image: np.ndarray, layout: Layout, options: DetectOptions | None = None) -> Detection:
    """Detect the CALTag ``layout`` (checker or rotated) in ``image`` (grey or BGR, 8/16-bit or float).

    Returns an empty :class:`Detection` when the marker is not found; raises
    :class:`UserError` for an image too small to hold one (< :data:`MIN_IMAGE_PX` a side) or of
    a shape that is no image. The work per frame is bounded whatever the image holds: the quad
    search runs on about 1.2 MP (at most ~2.8 MP) per scale (larger frames are searched at scales relative to
    :attr:`DetectOptions.reference_px`), at most :data:`~workbench.caltag.quads.MAX_QUADS` quads per pass.
    """
    opts = options or DetectOptions()
    grey, grey8 = search_images(image)
    placements = _placements(grey, grey8, layout, opts)
    if not placements:
        return Detection()
    return _grid_points(grey, layout, placements, opts)


def search_images(image: np.ndarray) -> tuple[np.ndarray | LazyGrey, np.ndarray]:
    """``(grey, grey8)``: the float grey image the search measures on and its contrast-stretched
    8-bit copy it binarises; :class:`UserError` for an image too small or of no image shape.
    An 8-bit grey frame above :data:`LAZY_GREY_PX` gets a :class:`~workbench.imageio.LazyGrey`
    (the same values, converted only where the detector reads them)."""
    img = np.asarray(image)
    try:
        grey = LazyGrey(img) if img.ndim == 2 and img.dtype == np.uint8 and img.size > LAZY_GREY_PX else to_grey(img)
    except ValueError as exc:
        raise UserError(f"not an image: {exc}") from None
    if min(grey.shape) < MIN_IMAGE_PX:
        raise UserError(f"the image is {grey.shape[1]} x {grey.shape[0]} px, too small to hold a marker "
                        f"(at least {MIN_IMAGE_PX} px a side); give the camera's full frame")
    return grey, to_uint8(grey, img)


def search_scales(shape: tuple[int, ...], opts: DetectOptions) -> tuple[float, ...]:
    """The downsampling factors of the quad search for a frame of ``shape`` (see DetectOptions)."""
    ratio = max(shape[:2]) / opts.reference_px
    if ratio < HIGHRES_FACTOR:
        return tuple(opts.scales)
    if ratio >= 2:
        ratio = float(math.floor(ratio))  # INTER_AREA by a whole factor is 3x cheaper (4000 px: 3)
    return tuple(float(s) * ratio for s in opts.scales)


def unmirror(image: np.ndarray) -> np.ndarray:
    """The image flipped left-right: what a camera that mirrors its picture really saw
    (pixel ``(x, y)`` moves to ``(width - 1 - x, y)``)."""
    return cv2.flip(np.asarray(image), 1)


MIRRORED_FIX = ("turn off mirroring in the camera or app, or pass --unmirror "
                "(flips the image before detection)")


# ---- candidate placements -------------------------------------------------------
def _window_px(square_px, opts: DetectOptions) -> np.ndarray:
    return np.clip(np.round(np.asarray(square_px, float) * opts.window_frac), MIN_WINDOW_PX,
                   opts.max_window_px).astype(int)


#: Distance (px) from the image edge a clean fit of half-window ``h`` needs (index ``h``), see
#: :func:`edge_window_px`; increasing, so searchsorted inverts it.
_EDGE_REACH = np.array([h + EDGE_BLUR_SIGMAS * smooth_sigma_px(h) for h in range(64)])


def _placements(grey, grey8, layout: Layout, opts: DetectOptions) -> list[Placement]:
    board = _OneBoard(grey, layout, opts)
    search_lattices(grey, grey8, opts, layout.kind, board)
    return board.result()


class LatticeTarget(Protocol):
    """What :func:`search_lattices` feeds: the boards being looked for (one layout here, every
    marker of a rig in :mod:`workbench.caltag.multi`)."""

    def place(self, lattices: list[Lattice]) -> None: ...   # complete, match, keep the placements

    def has_strong(self) -> bool: ...  # every board sought has an accepted placement

    def covered(self) -> bool: ...     # ... covering enough of it that finer scales are not needed

    def rescue(self, quads: Quads, seed_scale: float) -> None: ...  # single-quad seeds, boards still missing


def search_lattices(grey, grey8, opts: DetectOptions, kind: str, target: LatticeTarget) -> None:
    """The quad search in ``grey8`` (``grey``: the float image the pre-tests sample): scales
    coarse to fine, dark then light squares, lattices fed to ``target`` until it is covered
    (with ``opts.round_retry``, a finest scale that placed no board is searched once more with
    a round erosion); then, if a board is still missing, single full-resolution quads as seeds.
    The rescue runs only when one of those quads shows the checker around two of its corners
    (:func:`_checker_around`): a seed must show it at all four (docs/detector.md, fifth round)."""
    full_res: list[Quads] = []
    scales = search_scales(grey8.shape, opts)
    seed_scale = 1.0
    finest_img = grey8 if scales[-1] == 1 else \
        cv2.resize(grey8, None, fx=1 / scales[-1], fy=1 / scales[-1], interpolation=cv2.INTER_AREA)
    for s in scales:
        finest = s == scales[-1]
        # coarser scales come from the finest one: one pass over a large frame, not one per scale
        small = finest_img if finest else cv2.resize(finest_img, None, fx=scales[-1] / s, fy=scales[-1] / s,
                                                      interpolation=cv2.INTER_AREA)
        if min(small.shape) < MIN_SEARCH_PX:
            continue
        s = grey8.shape[1] / small.shape[1]  # the exact factor of the rounded size
        mean = local_mean(small, opts.block_px)  # one box mean per scale, shared by both polarities
        # dark squares alone usually seed the lattices; light ones are searched only when they
        # did not place a board (half the cost on most frames), and at a coarse scale only when
        # the dark ones formed a lattice at all. The rotated layout's octagons are dark; the
        # white between them forms no quads.
        polarities = [(True, False)] if kind == "rotated" else [(True, False), (False, True)]
        dark_lattices = 0
        for dark, light in polarities:
            if not dark and target.has_strong():
                break
            if not dark and not finest and not dark_lattices:
                # a coarse scale whose dark squares formed no lattice holds no board of its size
                # (far and marker-free frames): the finer scale searches both polarities anyway
                break
            quads = find_quads(small, block_px=opts.block_px, offset=opts.offset, scale=s, dark=dark,
                               light=light, mean=mean, separate=kind == "checker")
            if kind == "rotated":
                lattices = grow_lattices(octagon_cells(quads), alternate=False)
            else:
                lattices = grow_lattices(quads)
                if dark:
                    dark_lattices = len(lattices)
                if finest:
                    full_res.append(quads)
                    seed_scale = s
            target.place(lattices)
        if finest and kind == "checker" and opts.round_retry:
            full_res += _round_retry(small, s, mean, opts, target)
        if target.covered():  # the grid growth recovers the rest
            break
    if not target.has_strong() and full_res:
        # long range: squares that never paired up as quads may still seed a board alone - if
        # one of them shows the checker at all (most marker-free frames: none does); the round
        # retry's boards (turned ~45 deg) keep the rescue as benchmarked (bench_detect_turned.py)
        quads = merge_quads(full_res)
        if opts.round_retry or _checker_around(grey, quads, RESCUE_GATE_CORNERS,
                                               RESCUE_GATE_OFFSETS * opts.offset / 255.0).any():
            target.rescue(quads, seed_scale)


def _round_retry(small, s: float, mean, opts: DetectOptions, target: LatticeTarget) -> list[Quads]:
    """Search the finest scale once more, dark then light squares, separated by the round
    erosion, while no board is placed: squares touching along an image axis (a board turned
    ~45 deg in the image plane) stay joined through the square erosion. Returns the quads
    found, which also seed the single-quad rescue."""
    found: list[Quads] = []
    for dark in (True, False):
        if target.has_strong():
            break
        quads = find_quads(small, block_px=opts.block_px, offset=opts.offset, scale=s, dark=dark,
                           light=not dark, mean=mean, round_erosion=True)
        target.place(grow_lattices(quads))
        found.append(quads)
    return found


class _OneBoard:
    """The :class:`LatticeTarget` of one layout."""

    def __init__(self, grey, layout: Layout, opts: DetectOptions):
        self.grey, self.layout, self.opts = grey, layout, opts
        self.found: list[Placement] = []

    def place(self, lattices: list[Lattice]) -> None:
        self.found += _place_lattices(self.grey, lattices, self.layout, self.opts)

    def has_strong(self) -> bool:
        return any(not p.weak for p in self.found)

    def covered(self) -> bool:
        covered = {(int(r), int(c)) for p in self.found for r, c in zip(p.rows, p.cols) if not p.weak}
        return len(covered) >= STOP_COVERAGE * self.layout.n_points

    def rescue(self, quads: Quads, seed_scale: float) -> None:
        self.place(_single_seeds(self.grey, quads, self.opts, seed_scale))

    def result(self) -> list[Placement]:
        strong = [p for p in self.found if not p.weak]
        if not strong:
            strong = _agreeing_weak(self.found, self.layout)
        strong.sort(key=lambda p: p.errors - p.n_dots)  # most well-read dots first
        return strong


def _place_lattices(grey, lattices, layout: Layout, opts: DetectOptions) -> list[Placement]:
    """Complete and place each lattice; a lattice whose corners all lie on an
    already completed one is skipped (growth made it part of that one)."""
    out, done_px = [], np.zeros((0, 2))
    for lat in lattices:
        if len(done_px):
            d = np.min(np.hypot(*(lat.points_px[:, None, :] - done_px[None, :, :]).transpose(2, 0, 1)), axis=1)
            if np.all(d < SAME_POINT_SQUARES * lat.cell_px):
                continue
        lat = _complete_lattice(grey, lat, layout, opts)
        if lat is None:
            continue
        done_px = np.concatenate([done_px, lat.points_px])
        placed = match_board(lat, sample_cells(grey, lat, layout.spec.side, layout.kind), layout,
                             max_error_rate=opts.max_error_rate, z_chance=opts.z_chance, joint=opts.joint,
                             mirrored=opts.mirrored)
        if placed is not None and len(placed.rows):
            out.append(placed)
    return out


_UNIT_XY = np.array([(0, 0), (1, 0), (1, 1), (0, 1)])


def _single_seeds(grey, quads: Quads, opts: DetectOptions, search_scale: float = 1.0,
                  limit: int = MAX_SEEDS) -> list[Lattice]:
    """One-cell lattices from the quads whose four corners all refine to
    saddles with the checker's colours around them (the best ``limit``)."""
    if len(quads):
        # small quads are cheap to refine and their unrefined corners too rough to pre-test
        keep = (quads.sizes_px / search_scale < SEED_PRETEST_MIN_PX) | _checker_around(grey, quads)
        quads = Quads(quads.corners_px[keep], quads.dark[keep])
    if not len(quads):
        return []
    n = len(quads)
    sizes = quads.sizes_px
    ref = refine_points(grey, quads.corners_px.reshape(-1, 2), np.repeat(sizes, 4), opts)
    px = ref.points_px.reshape(n, 4, 2)
    Hs = np.array([cv2.getPerspectiveTransform(_UNIT_XY.astype(np.float32), c.astype(np.float32)) for c in px])
    keys = np.tile(_UNIT_XY, (n, 1))
    dark_cell = np.repeat(quads.dark, 4)
    quality, _ = grid.quadrant_quality(
        grey, keys, px.reshape(-1, 2), np.repeat(Hs, 4, axis=0),
        lambda x, y, _k: (((x + y) % 2) == 0) == dark_cell[:, None], SEED_CONTRAST * _image_range(grey))
    worst = np.where(ref.ok, quality, -np.inf).reshape(n, 4).min(axis=1)
    best = [i for i in np.argsort(-worst)[:limit] if worst[i] >= opts.min_quality]
    return [Lattice(np.zeros((1, 2), int), quads.dark[i:i + 1], _UNIT_XY.copy(), px[i], float(sizes[i])) for i in best]


def _image_range(grey) -> float:
    """Grey range of the image (max - min of an 1/8 size copy, so noise does not count)."""
    src, unit = (grey.frame, 1 / 255.0) if isinstance(grey, LazyGrey) else (grey, 1.0)  # 8-bit: half a level of rounding
    small = src
    if min(grey.shape) > 64 and src.dtype == np.float32 and grey.shape[0] % 8 == 0 and grey.shape[1] % 8 == 0:
        for _ in range(3):  # three 2 x 2 means: the 8 x 8 block means (to float rounding) at half the cost
            small = cv2.resize(small, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    elif min(grey.shape) > 64:
        small = cv2.resize(src, None, fx=0.125, fy=0.125, interpolation=cv2.INTER_AREA)
    lo, hi, _, _ = cv2.minMaxLoc(small)
    return float(hi - lo) * unit


#: Cell-unit positions (own cell, diagonal neighbour, the two edge neighbours) sampled around
#: each unrefined quad corner by the seed pre-test: inside the squares' plain border rings.
_AROUND = np.array([(0.15, 0.15), (-0.15, -0.15), (0.15, -0.15), (-0.15, 0.15)])


def _checker_around(grey, quads: Quads, corners_shown: int = SEED_CORNERS_SHOWN, min_margin: float = 0.0) -> np.ndarray:
    """Quads of which at least ``corners_shown`` (unrefined) corners see the checker around
    them: own and diagonal square of the quad's colour, both darker (dark quads) or brighter
    (light ones) by more than ``min_margin`` (grey in [0, 1]) than the two edge neighbours of
    the other colour. A cheap pre-test that keeps clutter (lone rectangles, text) out of the
    saddle refinement."""
    c = quads.corners_px
    e1 = c[:, [1, 2, 3, 0]] - c  # along the side to the next corner
    e2 = c[:, [3, 0, 1, 2]] - c  # along the side to the previous corner
    pos = c[:, :, None, :] + _AROUND[None, None, :, 0:1] * e1[:, :, None, :] + \
        _AROUND[None, None, :, 1:2] * e2[:, :, None, :]
    v = sample(grey, pos[..., 0], pos[..., 1])  # (n, 4 corners, 4 samples)
    same = np.minimum(v[..., 0], v[..., 1])
    other = np.maximum(v[..., 2], v[..., 3])
    same_hi, other_lo = np.maximum(v[..., 0], v[..., 1]), np.minimum(v[..., 2], v[..., 3])
    margin = np.where(quads.dark[:, None], other_lo - same_hi, same - other)
    # one corner may miss: at long range and steep tilt an unrefined corner is a pixel off
    return (margin > min_margin).sum(axis=1) >= corners_shown


def _agreeing_weak(weak: list[Placement], layout: Layout) -> list[Placement]:
    """Weak placements (one exact code each) of at least two different markers
    whose points fit one homography within 1/10 square."""
    for i, a in enumerate(weak):
        group = [a]
        for b in weak[i + 1:]:
            if b.mirrored != a.mirrored:
                continue
            if set(b.exact_ids) & set().union(*(g.exact_ids for g in group)):
                continue
            keys = np.concatenate([np.column_stack([g.cols, g.rows]) for g in group + [b]])
            px = np.concatenate([g.points_px for g in group + [b]])
            H, _ = grid.fit_homography(keys, px, 1e9)
            if H is not None and np.max(np.hypot(*(grid.project(H, keys) - px).T)) < \
                    WEAK_AGREE_SQUARES * np.median(grid.square_px(H, keys)):
                group.append(b)
        if len(group) >= 2:
            return group
    return []


def _lattice_dark(grey, lat: Lattice, layout: Layout, keys, px, H) -> grid.DarkFn:
    """The quadrant colours of a lattice not yet placed on the board. Checker: from its cells'
    polarity. Rotated: the bow-ties' diagonal is known only up to the lattice's quarter turn
    (or mirror), so the one with the higher median contrast is taken."""
    if layout.kind == "checker":
        return grid.checker_dark((int(lat.cells[0].sum()) + (1 if lat.dark[0] else 0)) % 2)
    contrast = [grid.quadrant_quality(grey, keys, px, [H] * len(keys), grid.bowtie_dark(p))[1] for p in (0, 1)]
    return grid.bowtie_dark(int(np.argmax(contrast)))


def _cell_dark(layout: Layout, lat: Lattice, cells: np.ndarray) -> np.ndarray:
    """Colour of lattice cells: the checker alternates; every rotated-layout cell is an octagon."""
    if layout.kind == "rotated":
        return np.ones(len(cells), bool)
    parity = (int(lat.cells[0].sum()) + (1 if lat.dark[0] else 0)) % 2
    return (cells[:, 0] + cells[:, 1] + parity) % 2 == 1


def _complete_lattice(grey, lat: Lattice, layout: Layout, opts: DetectOptions) -> Lattice | None:
    """Refine a lattice's corners and grow it point by point (saddle test) to
    the cells whose quads were missed - at long range most of them."""
    ref = refine_points(grey, lat.points_px, np.full(len(lat.points), lat.cell_px), opts)
    if ref.ok.sum() < 4:
        return None
    keys, px = lat.points[ref.ok], ref.points_px[ref.ok]
    H, _ = grid.fit_homography(keys, px, max(LATTICE_RANSAC_MIN_PX, LATTICE_RANSAC_SQUARES * lat.cell_px))
    if H is None:
        return None
    dark = _lattice_dark(grey, lat, layout, keys, px, H)
    quality, contrast = grid.quadrant_quality(grey, keys, px, [H] * len(keys), dark)
    good = quality >= opts.min_quality
    if contrast <= 0 or good.sum() < 4:  # not a checker: clutter that happened to form quads
        return None
    pts = grid.GridPoints(keys[good], px[good], quality[good])
    if opts.grow:
        big, small = max(layout.rows, layout.cols), min(layout.rows, layout.cols)

        def allowed(cand, known):
            lo, hi = known.min(axis=0), known.max(axis=0)
            span = np.maximum(hi, cand) - np.minimum(lo, cand)
            return (span.max(axis=1) <= big) & (span.min(axis=1) <= small)

        pts = grid.grow(grey, pts, _refiner(grey, opts), dark, allowed, contrast, min_quality=opts.min_quality,
                        max_move_squares=_max_move(layout))
    have = {tuple(k) for k in pts.keys.tolist()}
    cells = np.array(sorted({(x, y) for x, y in have
                             if {(x + 1, y), (x, y + 1), (x + 1, y + 1)} <= have}), int).reshape(-1, 2)
    if len(cells) < 1:
        return None
    return Lattice(cells, _cell_dark(layout, lat, cells), pts.keys, pts.px, lat.cell_px)


@dataclass(frozen=True)
class _Refined:
    points_px: np.ndarray
    ok: np.ndarray


def _refiner(grey, opts: DetectOptions):
    def refine(px, square_px):
        r = refine_points(grey, px, square_px, opts)
        return r.points_px, r.ok
    return refine


def refine_points(grey, points_px, square_px, opts: DetectOptions) -> _Refined:
    """Refine saddles with windows sized by each point's square size (px).

    Near the image edge a fit is biased unless its window *and* the smoothing of its samples
    stay inside the image (the blur folds the image back at its edge): 1-15 px off at 3-6 px
    from the edge. Such points are refined twice: first with the window the image holds (it
    brings a rough start within reach of a small window), then from there with the window of
    :func:`edge_window_px`, whose result is kept if it still fits at the point it ends on. A
    point with room for less than the smallest clean window is not ``ok``.
    """
    pts = np.asarray(points_px, float).reshape(-1, 2)
    square_px = np.broadcast_to(np.asarray(square_px, float), (len(pts),))
    usable = np.isfinite(square_px) & (square_px > 0) & np.all(np.isfinite(pts), axis=1)
    h, w = grey.shape
    wanted = _window_px(np.where(usable, square_px, 0), opts)
    # first pass: the window shrinks to what the image holds (clamped samples would be worse)
    safe = np.where(usable[:, None], pts, 0.0)
    room = np.floor(np.min(np.column_stack([safe[:, 0], safe[:, 1], w - 1 - safe[:, 0], h - 1 - safe[:, 1]]),
                           axis=1)) - EDGE_ROOM_PX
    windows = np.minimum(wanted, room).astype(int)
    out, ok = _refine_with(grey, pts, square_px, windows, usable & (windows >= MIN_WINDOW_PX), opts, pts)
    # second pass near the edge: the largest window whose smoothed samples are the image's own
    end_room = np.minimum(np.minimum(out[:, 0], out[:, 1]), np.minimum(w - 1 - out[:, 0], h - 1 - out[:, 1]))
    near = ok & (end_room < _EDGE_REACH[np.clip(windows, 0, len(_EDGE_REACH) - 1)])
    if near.any():
        clean = np.minimum(wanted, edge_window_px(out, grey.shape))
        out2, ok2 = _refine_with(grey, out, square_px, clean, near & (clean >= MIN_WINDOW_PX), opts, pts)
        out[near] = out2[near]
        ok[near] = ok2[near] & (clean[near] <= edge_window_px(out2[near], grey.shape))
    return _Refined(out, ok)


def edge_window_px(points_px, shape: tuple[int, ...]) -> np.ndarray:
    """Largest saddle-fit half-window (px) at ``points_px`` in an image of ``shape`` whose
    samples and their pre-smoothing stay inside it: ``h + EDGE_BLUR_SIGMAS * sigma(h)`` at most
    the distance to the nearest edge (``sigma(h)``: :func:`~workbench.caltag.saddle.smooth_sigma_px`)."""
    pts = np.nan_to_num(np.asarray(points_px, float).reshape(-1, 2), nan=-1.0)
    h, w = shape[:2]
    room = np.min(np.column_stack([pts[:, 0], pts[:, 1], w - 1 - pts[:, 0], h - 1 - pts[:, 1]]), axis=1)
    return np.searchsorted(_EDGE_REACH, room, side="right") - 1


def _refine_with(grey, pts, square_px, windows, usable, opts: DetectOptions, start) -> tuple[np.ndarray, np.ndarray]:
    """Refine the ``usable`` points, each with its half-window ``windows``; a fit may move
    at most :data:`MAX_SHIFT_SQUARES` from ``start`` and must end inside the image."""
    h, w = grey.shape
    out, ok = pts.copy(), np.zeros(len(pts), bool)
    for hw in np.unique(windows[usable]):
        sel = usable & (windows == hw)  # a degenerate prediction (no square size) is not refined
        max_shift = MAX_SHIFT_SQUARES * float(np.median(square_px[sel]))
        if opts.refiner == "quadratic":
            fit = refine_quadratic_local(grey, pts[sel], int(hw), max_shift_px=max_shift)
        else:
            fit = _refine_in_crop(grey, pts[sel], int(hw), max_shift)
        q = fit.points_px
        out[sel] = q
        inside = (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
        ok[sel] = fit.ok & inside & (np.hypot(*(q - start[sel]).T) <= max_shift)
    return out, ok


def _refine_in_crop(grey, p, hw: int, max_shift: float):
    """``cornerSubPix`` on the crop that holds the points (it needs a whole image)."""
    h, w = grey.shape
    pad = int(4 * hw + 8)
    x0 = int(max(0, math.floor(np.nanmin(p[:, 0])) - pad))
    y0 = int(max(0, math.floor(np.nanmin(p[:, 1])) - pad))
    x1 = int(min(w, math.ceil(np.nanmax(p[:, 0])) + pad + 1))
    y1 = int(min(h, math.ceil(np.nanmax(p[:, 1])) + pad + 1))
    if x1 <= x0 or y1 <= y0:
        return SaddleFit(p.copy(), np.zeros(len(p), bool), np.zeros(len(p)))
    fit = refine_cornersubpix(grey[y0:y1, x0:x1], p - [x0, y0], hw, max_shift_px=max_shift)
    return SaddleFit(fit.points_px + [x0, y0], fit.ok, fit.det)


# ---- grid points --------------------------------------------------------------
def _on_grid(keys: np.ndarray, px: np.ndarray, tol_squares: float) -> np.ndarray:
    """Points that lie within ``tol_squares`` of where their neighbours put them (a local
    homography of the other points). A rotated-layout fit that slid off its bow-tie to the
    saddle between two octagon tips passes the quadrant test but not this; the growth then
    tries the point again from its prediction."""
    ok = np.ones(len(keys), bool)
    if len(keys) < 5:
        return ok
    for i, (x, y) in enumerate(keys.tolist()):
        others = np.arange(len(keys)) != i
        H = grid.local_homography(keys[others], px[others], x, y)
        if H is None:
            continue
        pred = grid.project(H, [(x, y)])[0]
        ok[i] = np.hypot(*(px[i] - pred)) <= tol_squares * grid.square_px(H, [(x, y)])[0]
    return ok


def _max_move(layout: Layout) -> float:
    return grid.MAX_MOVE_SQUARES if layout.kind == "checker" else grid.MAX_MOVE_SQUARES_BOWTIE


def _board_dark(layout: Layout) -> grid.DarkFn:
    """Quadrant colours on the board: checker square (row y, col x) is black when row + col is
    odd; the rotated layout's bow-ties fill quadrants (+,+) and (-,-) of every grid point."""
    return grid.checker_dark(0) if layout.kind == "checker" else grid.bowtie_dark(0)


def _merge_placements(placements: list[Placement]):
    """Grid points (x = col, y = row) of the best placement plus those of
    others that agree with it under its homography."""
    best = placements[0]
    found = {(int(c), int(r)): p for r, c, p in zip(best.rows, best.cols, best.points_px)}
    ids = set(best.exact_ids)
    for other in placements[1:]:
        if other.mirrored != best.mirrored:
            continue
        keys = np.array(list(found), int)
        H, _ = grid.fit_homography(keys, np.array([found[tuple(k)] for k in keys.tolist()]), 1e9)
        o_keys = np.column_stack([other.cols, other.rows])
        if H is None:
            shared = [(found[(c, r)], p) for r, c, p in zip(other.rows, other.cols, other.points_px) if (c, r) in found]
            agree = len(shared) > 0 and all(np.hypot(*(a - b)) < PLACEMENT_AGREE_PX for a, b in shared)
        else:
            tol = PLACEMENT_AGREE_SQUARES * np.median(grid.square_px(H, o_keys))
            agree = np.median(np.hypot(*(grid.project(H, o_keys) - other.points_px).T)) < tol
        if agree:
            for r, c, p in zip(other.rows, other.cols, other.points_px):
                found.setdefault((int(c), int(r)), p)
            ids |= set(other.exact_ids)
    return found, sorted(ids)


def _grid_points(grey, layout: Layout, placements, opts: DetectOptions) -> Detection:
    found, ids = _merge_placements(placements)
    keys = np.array(sorted(found), int)
    px = np.array([found[k] for k in map(tuple, keys.tolist())])
    H, _ = grid.fit_homography(keys, px, MERGE_RANSAC_PX)
    if H is None:
        return Detection()
    # placement points are refined saddles already (see _complete_lattice)
    board_dark = _board_dark(layout)
    quality, contrast = grid.quadrant_quality(grey, keys, px, [H] * len(keys), board_dark)
    keep = quality >= opts.min_quality
    if layout.kind == "rotated":
        keep &= _on_grid(keys, px, grid.MAX_MOVE_SQUARES_BOWTIE)
    pts = grid.GridPoints(keys[keep], px[keep], quality[keep])
    if opts.grow and len(pts.keys) >= 4:
        def allowed(cand, _known):
            return (cand[:, 0] >= 0) & (cand[:, 0] <= layout.cols) & (cand[:, 1] >= 0) & (cand[:, 1] <= layout.rows)
        all_rows, all_cols = layout.grid_indices()
        pts = grid.grow(grey, pts, _refiner(grey, opts), board_dark, allowed, contrast, max_move_squares=_max_move(layout),
                        min_quality=opts.min_quality, everywhere=np.column_stack([all_cols, all_rows]))
    if len(pts.keys) < 4:
        return Detection()
    sq_px = float(np.median(grid.square_px(H, pts.keys)))
    H, inl = grid.fit_homography(pts.keys, pts.px, max(1.0, INLIER_SQUARES * sq_px))
    residual = float("nan")
    if H is not None and inl.any():
        res = np.hypot(*(grid.project(H, pts.keys[inl]) - pts.px[inl]).T)
        residual = float(np.sqrt(np.mean(res ** 2)))
    cols, rows = pts.keys[:, 0], pts.keys[:, 1]
    order = np.lexsort((cols, rows))
    H_mm = None if H is None else H @ np.diag([1 / layout.square_mm, 1 / layout.square_mm, 1.0])
    return Detection(rows[order], cols[order], pts.px[order], layout.point_mm(rows[order], cols[order]),
                     np.clip(pts.quality[order], 0, 1), ids, _rotation(H), H_mm, int(inl.sum()), residual,
                     placements[0].mirrored)


def _rotation(H) -> int | None:
    """Quarter turns (counter-clockwise, image y up) of the board's +x axis in the image."""
    if H is None:
        return None
    d = grid.project(H, [(1, 0)]) - grid.project(H, [(0, 0)])
    return int(round(math.degrees(math.atan2(-d[0, 1], d[0, 0])) / 90.0)) % 4
