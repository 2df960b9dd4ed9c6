"""Several CALTag layouts in one image, from one search (the markers of a rig).

:func:`workbench.caltag.detect.detect` finds one layout. A rig carries several markers (one
per link, each with its own code-set offset, so no ID appears on two of them); searching the
image once per layout would repeat the expensive stages - binarisation, quads, lattices,
their saddle refinement and growth, the sampling of the code dots - for every marker. Here
they run once: every lattice is completed and its dots sampled once, then matched against
every layout (:func:`workbench.caltag.boardmatch.match_board`, cheap) and given to the
layout that places it unambiguously. Only the last stage, growing each placed board to all
its grid points, is per marker. The search itself is the detector's
(:func:`workbench.caltag.detect.search_lattices`: scales, polarities, the single-quad rescue)
with its stopping rules taken over all layouts: finer scales are searched until every layout is
covered; lattices lying on boards already placed are not completed again.

A lattice accepted by two layouts (impossible with distinct code sets, but not assumed) is
given to neither: a marker is never assigned to the wrong link by a near tie.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from workbench.caltag import detect as _det
from workbench.caltag.codes import grid_to_code
from workbench.caltag.boardmatch import CellBits, Placement, match_board, sample_cells
from workbench.caltag.detect import Detection, DetectOptions
from workbench.caltag.layout import Layout
from workbench.caltag.quads import Lattice, Quads
from workbench.errors import UserError

#: A lattice goes to the best layout only if the runner-up layout's dot errors exceed its own by
#: this share of the dots (else it is ambiguous and goes to none).
LAYOUT_MARGIN = 0.08


def check_layouts(layouts: Sequence[Layout], names: Sequence[str] | None = None) -> None:
    """Raise :class:`UserError` unless the layouts can be told apart in one image: one kind,
    one code size and no marker ID on two layouts. ``names`` label them in the message."""
    names = list(names) if names is not None else [f"layout {i + 1}" for i in range(len(layouts))]
    if not layouts:
        raise UserError("no marker layouts given; a rig needs at least one marker")
    kinds = {lay.kind for lay in layouts}
    if len(kinds) > 1:
        raise UserError(f"markers {', '.join(names)} mix layout kinds ({', '.join(sorted(kinds))}); "
                        "make every marker of a rig with the same --layout")
    seen: dict[int, str] = {}
    for name, lay in zip(names, layouts):
        for i in np.unique(lay.ids).tolist():
            if i in seen and seen[i] != name:
                free = max(lay.offset + lay.rows * lay.cols for lay in layouts)
                raise UserError(f"markers {seen[i]} and {name} both carry marker ID {i}; give each its own "
                                f"code-set offset (workbench marker create --offset N; N = {free} is free)")
            seen[i] = name


def detect_markers(image: np.ndarray, layouts: Sequence[Layout],
                   options: DetectOptions | None = None, known_px: np.ndarray | None = None) -> list[Detection]:
    """Detect every layout of ``layouts`` in ``image`` in one search; one :class:`Detection` per
    layout, in order (empty when that marker is not found). Conventions and errors as
    :func:`workbench.caltag.detect.detect` (OpenCV pixels, board-frame mm). ``known_px``
    (N, 2) px: saddle points of other markers already known in this image (a tracker's, which
    searches only its lost layouts): lattices lying on them are skipped like boards placed by
    this search, so they are neither completed again nor given to one of ``layouts``."""
    opts = options or DetectOptions()
    layouts = list(layouts)
    check_layouts(layouts)
    grey, grey8 = _det.search_images(image)
    boards = _Boards(grey, layouts, opts, known_px)
    _det.search_lattices(grey, grey8, opts, layouts[0].kind, boards)
    return [_det._grid_points(grey, lay, pl, opts) if pl else Detection()
            for lay, pl in zip(layouts, boards.result())]


class _Boards:
    """The :class:`workbench.caltag.detect.LatticeTarget` of several layouts at once."""

    def __init__(self, grey, layouts: list[Layout], opts: DetectOptions, known_px: np.ndarray | None = None):
        self.grey, self.layouts, self.opts = grey, layouts, opts
        self.known_px = np.zeros((0, 2)) if known_px is None else np.asarray(known_px, float).reshape(-1, 2)
        self.found: list[list[Placement]] = [[] for _ in layouts]
        # growth stops at a board's size: the largest layout's bounds every lattice
        self.growth = max(layouts, key=lambda lay: (max(lay.rows, lay.cols), min(lay.rows, lay.cols)))

    def has_strong(self) -> bool:
        return all(_has_strong(f) for f in self.found)

    def covered(self) -> bool:
        return all(_covered(f) >= _det.STOP_COVERAGE * lay.n_points for f, lay in zip(self.found, self.layouts))

    def place(self, lattices: list[Lattice]) -> None:
        self._place(lattices, range(len(self.layouts)))

    def rescue(self, quads: Quads, seed_scale: float) -> None:
        missing = [k for k, f in enumerate(self.found) if not _has_strong(f)]
        seeds = _det._single_seeds(self.grey, _off_placed(quads, self._placed_px()), self.opts, seed_scale)
        self._place(seeds, missing)

    def result(self) -> list[list[Placement]]:
        out = []
        for f, lay in zip(self.found, self.layouts):
            strong = [p for p in f if not p.weak] or _det._agreeing_weak(f, lay)
            out.append(sorted(strong, key=lambda p: p.errors - p.n_dots))
        return out

    def _placed_px(self) -> np.ndarray:
        """Image points of every accepted placement so far (any layout) and of the known boards."""
        pts = [self.known_px] + [p.points_px for f in self.found for p in f if not p.weak]
        return np.concatenate(pts)

    def _place(self, lattices: list[Lattice], candidates) -> None:
        """Complete each lattice once, sample its dots once, match it against the ``candidates``
        layouts and keep its placement for the one layout that places it unambiguously. A
        lattice lying wholly on one completed in this pass or on a board placed in an earlier
        one (a finer scale finds the same boards again) is skipped."""
        done_px = self._placed_px()
        candidates = list(candidates)
        for lat in lattices:
            if len(done_px):
                d = np.min(np.hypot(*(lat.points_px[:, None, :] - done_px[None, :, :]).transpose(2, 0, 1)), axis=1)
                if np.all(d < _det.SAME_POINT_SQUARES * lat.cell_px):
                    continue
            completed = _det._complete_lattice(self.grey, lat, self.growth, self.opts)
            if completed is None:
                continue
            done_px = np.concatenate([done_px, completed.points_px])
            best = self._match(completed, candidates)
            if best is not None:
                self.found[best[0]].append(best[1])

    def _match(self, lat: Lattice, candidates: list[int]) -> tuple[int, Placement] | None:
        bits: dict[int, CellBits] = {}
        placed = []
        for k in _by_exact_reads(lat, self.layouts, candidates, self.grey, bits):
            p = match_board(lat, bits[self.layouts[k].spec.side], self.layouts[k],
                            max_error_rate=self.opts.max_error_rate, z_chance=self.opts.z_chance,
                            joint=self.opts.joint, mirrored=self.opts.mirrored)
            if p is not None and len(p.rows):
                placed.append((p.errors / p.n_dots, k, p))
                if len(p.exact_ids) >= 2 and len(placed) == 1:
                    break  # two exact codes of this layout: no other layout's code reads exactly
        placed.sort(key=lambda e: e[0])
        if not placed or (len(placed) > 1 and placed[1][0] - placed[0][0] < LAYOUT_MARGIN):
            return None  # nothing, or two markers read this lattice about equally well: trust neither
        return placed[0][1], placed[0][2]


def _covered(placements: list[Placement]) -> int:
    return len({(int(r), int(c)) for p in placements if not p.weak for r, c in zip(p.rows, p.cols)})


def _has_strong(placements: list[Placement]) -> bool:
    return any(not p.weak for p in placements)


def _off_placed(quads: Quads, placed_px: np.ndarray) -> Quads:
    """The quads not lying on a board already placed (their seeds would only find it again)."""
    if not len(quads) or not len(placed_px):
        return quads
    d = np.min(np.hypot(*(quads.centres_px[:, None, :] - placed_px[None, :, :]).transpose(2, 0, 1)), axis=1)
    keep = d > quads.sizes_px
    return Quads(quads.corners_px[keep], quads.dark[keep])


def _by_exact_reads(lat: Lattice, layouts: list[Layout], candidates: list[int], grey,
                    bits: dict[int, CellBits]) -> list[int]:
    """The candidate layouts, those with the most cells read exactly as one of their codes (in
    any rotation) first; fills ``bits`` (sampled dots per code size) on the way. Codes of
    distinct IDs differ in every rotation, so a cell read exactly belongs to one layout only."""
    reads = {}
    for k in candidates:
        side = layouts[k].spec.side
        if side not in bits:
            bits[side] = sample_cells(grey, lat, side, layouts[k].kind)
        hard = (bits[side].soft > 0).astype(np.uint8)
        words = np.stack([grid_to_code(np.rot90(hard, q, axes=(1, 2))) for q in range(4)], axis=1)
        reads[k] = int(np.isin(words, np.asarray(layouts[k].codes, np.int64).ravel()).any(axis=1).sum())
    return sorted(candidates, key=lambda k: -reads[k])
