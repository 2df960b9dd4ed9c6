"""Tracking a CALTag board from frame to frame: predict, refine, test, and keep its identity.

Conventions as :mod:`workbench.caltag.detect`: image positions are OpenCV pixels ((0, 0) = the
centre of the top-left pixel); grid keys ``(x, y)`` = ``(col, row)`` in squares; a homography
maps square units to pixels.

Once the detector has identified the board (every point's ``(row, col)``, from its codes), the
next frame needs no code reading and no quad search:

1. **Predict** the board's homography with a constant-velocity model,
   ``H_next = H_t H_{t-1}^-1 H_t`` (the image motion of the last frame applied once more), and
   every grid point where it will be: last frame's refined point moved by the predicted motion
   (keeps the lens distortion seen there), or the predicted homography for a point not seen.
2. **Refine** the saddles there (:func:`workbench.caltag.detect.refine_points`, the detector's
   own Lucchese-Mitra fit) on a crop around the board only.
3. **Test** each refined point with the detector's saddle test
   (:func:`workbench.caltag.grid.quadrant_quality`: a saddle, near the prediction, the four
   quadrants with the checker's colours given its known ``(row, col)``), against the board
   contrast the track has seen. Points that fail are tried once more from the homography of the
   points that passed.
4. **Keep the identity** while enough points pass; when the saddle test fails on too many
   (fewer than :attr:`TrackOptions.min_kept_fraction` of last frame's points, or fewer than
   :attr:`TrackOptions.min_points`), the zero-velocity prediction is tried, then the frame is
   detected from scratch.
5. **Re-verify the codes**: every :attr:`TrackOptions.verify_every` frames, whenever the track is
   thin, and whenever code dots large enough to read (:attr:`TrackOptions.readable_dot_px`)
   disagree with the identity (:attr:`TrackOptions.max_code_error_rate`), the tracked lattice is
   placed on the board by the detector's joint code match
   (:func:`workbench.caltag.boardmatch.match_board`). A placement other than the tracked identity,
   or unreadable codes where they should read, drops the track and the frame is detected from
   scratch: a wrong identity (a cut to another board, the board turned half-way round) never
   persists. Where the dots are too small to read, the code match is inconclusive and the
   identity is kept by continuity: that is what carries the track beyond the code-reading range.

:class:`MarkerTracker` tracks the several markers of a rig in one image: a :class:`Tracker` per
layout follows its marker (the same five steps), and the layouts not followed in a frame are found
by one search for all of them (:func:`workbench.caltag.multi.detect_markers`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.caltag import grid
from workbench.caltag.boardmatch import match_board, sample_cells
from workbench.caltag.detect import Detection, DetectOptions, detect, refine_points
from workbench.caltag.layout import UNITS_PER_SQUARE, Layout
from workbench.caltag.multi import check_layouts, detect_markers
from workbench.caltag.quads import Lattice
from workbench.imageio import to_grey

#: What happened to a frame (:attr:`TrackFrame.event`).
EVENTS = ("tracked", "verified", "detected", "none")


@dataclass(frozen=True)
class TrackOptions:
    """Tracker settings (defaults are the benchmarked ones, benchmarks/bench_track*.py).

    ``verify_every``: frames between two code re-verifications; ``thin_fraction``: a track holding
    fewer than this fraction of the grid points in view is thin and re-verified at once;
    ``min_kept_fraction`` / ``min_points``: the saddle test must pass on at least this fraction of
    last frame's points and this many points, else the frame is detected from scratch;
    ``readable_dot_px``: code dots at least this wide (px) are read every frame, and the tracked
    identity is re-verified when more than ``max_code_error_rate`` of their soft errors disagree
    with it; ``max_move_squares``: a refined point may end at most this far (squares) from its
    prediction (the detector's growth uses 1/4); ``edge_px``: predictions closer than this to the
    image border are not tried.
    """

    verify_every: int = 30
    thin_fraction: float = 0.6
    min_kept_fraction: float = 0.5
    min_points: int = 6
    readable_dot_px: float = 1.5
    max_code_error_rate: float = 0.35
    max_move_squares: float = 0.25
    edge_px: float = 2.0


@dataclass
class TrackFrame:
    """One frame through the tracker: the points (a :class:`Detection`, empty when none), whether
    they came from the track (``tracked``) or a detection from scratch, and ``event``: ``tracked``,
    ``verified`` (tracked and the codes re-read and confirmed), ``detected`` (from scratch, a new
    track starts) or ``none`` (no board). ``reason``: why a track ended in this frame ('' if not)."""

    detection: Detection
    tracked: bool
    event: str
    reason: str = ""


@dataclass
class _Track:
    keys: np.ndarray          # (N, 2) int (col, row) of the points found last frame
    px: np.ndarray            # (N, 2) their positions
    H: np.ndarray             # square units -> px, last frame
    H_prev: np.ndarray | None  # ... the frame before (None: no velocity yet)
    contrast: float           # the saddle test's reference contrast (grey levels 0..1)
    since_verify: int = 0
    ids: list[int] = field(default_factory=list)


def _board_dark(x, y, *_k):
    """Checker colours of the board itself: square (row y, col x) is black when row + col is odd.
    (Takes the quadrant index of the detector's newer DarkFn signature and ignores it.)"""
    return (x + y) % 2 == 1


class Tracker:
    """Frame-to-frame tracker of one CALTag ``layout`` (checker layouts; others are detected in
    every frame). ``update(image)`` per frame in order; ``reset()`` at a cut in the stream.

    ``detect_options`` are used for the detections from scratch and for the saddle fit (refiner,
    window, saddle-test margin) of the tracked points.
    """

    def __init__(self, layout: Layout, options: TrackOptions | None = None,
                 detect_options: DetectOptions | None = None):
        self.layout = layout
        self.options = options or TrackOptions()
        self.detect_options = detect_options or DetectOptions()
        self._track: _Track | None = None
        self._last_H: np.ndarray | None = None  # last frame's homography, tracked or detected
        rows, cols = layout.grid_indices()
        self._all_keys = np.column_stack([cols, rows]).astype(int)

    @property
    def active(self) -> bool:
        """Whether a board is being tracked (the next frame is predicted, not searched)."""
        return self._track is not None

    def reset(self) -> None:
        """Forget the track (and the motion): the next frame is detected from scratch."""
        self._track = None
        self._last_H = None

    def update(self, image: np.ndarray) -> TrackFrame:
        """Points of the board in ``image`` (grey or colour, any depth; see
        :func:`workbench.caltag.detect.detect`), tracked from the previous frame when possible."""
        out, reason = self.follow(image)
        if out is not None:
            return out
        return self.restart(image, detect(image, self.layout, self.detect_options), reason)

    def follow(self, image: np.ndarray) -> tuple[TrackFrame | None, str]:
        """The board followed from the previous frame (steps 1-5 of the module doc), or
        ``(None, why)`` when there is no track or it ends here (it is then dropped): the caller
        detects the frame from scratch and hands the detection to :meth:`restart`.
        :meth:`update` is ``follow`` then, if needed, ``restart`` with :func:`detect`."""
        if self._track is None or self.layout.kind != "checker":
            return None, ""
        out, reason = self._follow(image)
        if out is not None:
            self._last_H = self._track.H
            return out, ""
        self._track = None
        return None, reason

    def restart(self, image: np.ndarray, det: Detection, reason: str = "") -> TrackFrame:
        """The frame's result from a detection from scratch ``det`` of this layout in ``image``
        (a new track starts from it when it found the board); ``reason``: why the track ended."""
        if not det.ok or det.homography is None:
            self._last_H = None
            return TrackFrame(det, False, "none", reason)
        self._start(image, det)
        return TrackFrame(det, False, "detected", reason)

    # ---- starting -----------------------------------------------------------------
    def _start(self, image, det: Detection) -> None:
        keys = np.column_stack([det.cols, det.rows]).astype(int)
        H = np.asarray(det.homography, float) @ np.diag([self.layout.square_mm, self.layout.square_mm, 1.0])
        roi = _Roi.around(image, det.image_px, pad_px=16)
        _, contrast = grid.quadrant_quality(roi.grey, keys, roi.to_roi(det.image_px), [roi.shift(H)] * len(keys),
                                            _board_dark)
        # the motion since the last frame carries over a re-detection (a wrong one - a cut to
        # another board - fails the constant-velocity prediction, and zero velocity is tried)
        H_prev, self._last_H = self._last_H, H
        if self.layout.kind != "checker" or contrast <= 0:
            return
        self._track = _Track(keys, np.asarray(det.image_px, float), H, H_prev, float(contrast), 0, list(det.ids))

    # ---- following ------------------------------------------------------------------
    def _follow(self, image) -> tuple[TrackFrame | None, str]:
        tr = self._track
        assert tr is not None
        opts = self.options
        predictions = [_predict(tr.H, tr.H_prev)] + ([tr.H] if tr.H_prev is not None else [])
        found = None
        for H_pred in predictions:
            found = self._refine_at(image, tr, H_pred)
            if found is not None:
                break
        if found is None:
            return None, "the saddle test failed on too many points"
        keys, px, quality, H, roi, contrast = found
        tr.since_verify += 1
        in_view = self._in_view(H, image.shape)
        thin = len(keys) < opts.thin_fraction * max(in_view, 1)
        suspicious = self._codes_disagree(roi, keys, px, H)
        verified = False
        if suspicious or thin or tr.since_verify >= opts.verify_every:
            verdict = self._verify(roi, keys, px)
            if verdict is False or (verdict is None and suspicious):
                return None, ("the codes name another placement of the board" if verdict is False
                              else "the codes do not confirm the tracked identity")
            if verdict is not None:
                verified = True
                tr.since_verify = 0
        tr.keys, tr.px, tr.H_prev, tr.H = keys, px, tr.H, H
        if len(keys) >= 0.8 * in_view:  # follow slow changes of light and blur
            tr.contrast = 0.5 * tr.contrast + 0.5 * contrast
        det = self._detection(keys, px, quality, H, tr.ids if verified else [])
        return TrackFrame(det, True, "verified" if verified else "tracked"), ""

    def _refine_at(self, image, tr: _Track, H_pred: np.ndarray):
        """Refine and test the grid predicted by ``H_pred``; None when too few points pass."""
        opts, dopts = self.options, self.detect_options
        keys = self._all_keys
        pred = grid.project(H_pred, keys)
        last = {(int(x), int(y)): p for (x, y), p in zip(tr.keys, tr.px)}
        moved = grid.project(H_pred, tr.keys) - grid.project(tr.H, tr.keys)
        index = {k: i for i, k in enumerate(map(tuple, keys.tolist()))}
        for k, d in zip(map(tuple, tr.keys.tolist()), moved):
            pred[index[k]] = last[k] + d
        h, w = image.shape[:2]
        e = opts.edge_px
        with np.errstate(invalid="ignore"):
            inside = np.all(np.isfinite(pred), axis=1) & (pred[:, 0] >= e) & (pred[:, 0] <= w - 1 - e) & \
                (pred[:, 1] >= e) & (pred[:, 1] <= h - 1 - e)
        need = max(opts.min_points, int(math.ceil(opts.min_kept_fraction * len(tr.keys))))
        if inside.sum() < need:
            return None
        keys, pred = keys[inside], pred[inside]
        sq = grid.square_px(H_pred, keys)
        roi = _Roi.around(image, pred, pad_px=int(np.ceil(0.5 * np.nanmax(sq))) + 2 * dopts.max_window_px + 4)
        ok, px, quality, contrast = self._test(roi, keys, pred, sq, H_pred, tr.contrast)
        if ok.sum() < 4:
            return None
        H = grid.dlt_homography(keys[ok], px[ok]) if ok.sum() >= 4 else None
        if H is None:
            return None
        retry = ~ok
        if retry.any():  # once more from the points that passed
            pred2 = grid.project(H, keys[retry])
            ok2, px2, q2, _ = self._test(roi, keys[retry], pred2, grid.square_px(H, keys[retry]), H, tr.contrast)
            idx = np.flatnonzero(retry)[ok2]
            ok[idx], px[idx], quality[idx] = True, px2[ok2], q2[ok2]
        if ok.sum() < need:
            return None
        keys, px, quality = keys[ok], px[ok], quality[ok]
        H = grid.dlt_homography(keys, px)
        if H is None:
            return None
        return keys, px, quality, H, roi, contrast

    def _test(self, roi: "_Roi", keys, pred, sq, H, contrast_ref: float):
        """Refine ``pred`` and apply the saddle test: ``(ok, px, quality, contrast_now)``."""
        dopts = self.detect_options
        ref = refine_points(roi.grey, roi.to_roi(pred), sq, dopts)
        px = roi.from_roi(ref.points_px)
        q_rel, contrast_now = grid.quadrant_quality(roi.grey, keys, ref.points_px, [roi.shift(H)] * len(keys),
                                                    _board_dark)
        quality = q_rel * max(contrast_now, 1e-3) / max(contrast_ref, 1e-3)
        moved = np.hypot(*(px - pred).T)
        ok = ref.ok & (quality >= dopts.min_quality) & (moved <= self.options.max_move_squares * sq)
        return ok, px, quality, float(contrast_now)

    def _in_view(self, H, shape) -> int:
        p = grid.project(H, self._all_keys)
        h, w = shape[:2]
        e = self.options.edge_px
        with np.errstate(invalid="ignore"):
            return int(np.sum((p[:, 0] >= e) & (p[:, 0] <= w - 1 - e) & (p[:, 1] >= e) & (p[:, 1] <= h - 1 - e)))

    # ---- codes ------------------------------------------------------------------------
    def _lattice(self, keys, px, roi: "_Roi") -> Lattice | None:
        """The tracked points as a lattice in board coordinates (cells with all 4 corners)."""
        have = {(int(x), int(y)): i for i, (x, y) in enumerate(keys)}
        cells = np.array(sorted((x, y) for x, y in have
                                if x < self.layout.cols and y < self.layout.rows
                                and {(x + 1, y), (x, y + 1), (x + 1, y + 1)} <= have.keys()), int).reshape(-1, 2)
        if not len(cells):
            return None
        sq = float(np.median(grid.square_px(grid.dlt_homography(keys, px), keys))) if len(keys) >= 4 else 0.0
        return Lattice(cells, _board_dark(cells[:, 0], cells[:, 1]), np.asarray(keys, int), roi.to_roi(px), sq)

    def _codes_disagree(self, roi: "_Roi", keys, px, H) -> bool:
        """Code dots wide enough to read that disagree with the tracked identity."""
        opts = self.options
        dot_px = float(np.median(grid.square_px(H, keys))) / UNITS_PER_SQUARE
        if dot_px < opts.readable_dot_px:
            return False
        lat = self._lattice(keys, px, roi)
        if lat is None:
            return False
        bits = sample_cells(roi.grey, lat, self.layout.spec.side)
        expected = self.layout.code_grids().astype(float)[lat.cells[:, 1], lat.cells[:, 0]] * 2 - 1
        errors = np.clip(0.5 - 0.5 * bits.soft * expected, 0, 1).sum()
        return bool(errors > opts.max_code_error_rate * bits.soft.size)

    def _verify(self, roi: "_Roi", keys, px) -> bool | None:
        """Place the tracked lattice by its codes: True (the tracked identity), False (another
        placement), None (the codes do not decide: too small, blurred or too few cells)."""
        lat = self._lattice(keys, px, roi)
        if lat is None:
            return None
        d = self.detect_options
        placed = match_board(lat, sample_cells(roi.grey, lat, self.layout.spec.side), self.layout,
                             max_error_rate=d.max_error_rate, z_chance=d.z_chance, joint=d.joint)
        if placed is None or placed.weak:
            return None
        same = placed.rotation == 0 and tuple(placed.offset) == (0, 0) and not getattr(placed, "mirrored", False)
        if same and self._track is not None:
            self._track.ids = list(placed.exact_ids)
        return bool(same)

    # ---- output ---------------------------------------------------------------------
    def _detection(self, keys, px, quality, H, ids) -> Detection:
        layout = self.layout
        cols, rows = keys[:, 0], keys[:, 1]
        order = np.lexsort((cols, rows))
        sq = float(np.median(grid.square_px(H, keys)))
        res = np.hypot(*(grid.project(H, keys) - px).T)
        inl = res <= max(1.0, 0.05 * sq)
        residual = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("nan")
        H_mm = H @ np.diag([1 / layout.square_mm, 1 / layout.square_mm, 1.0])
        return Detection(rows[order], cols[order], px[order], layout.point_mm(rows[order], cols[order]),
                         np.clip(quality[order], 0, 1), list(ids), _rotation(H), H_mm, int(inl.sum()), residual)


class MarkerTracker:
    """Frame-to-frame tracker of several layouts seen in one image (the markers of a rig, one per
    link): one :class:`Tracker` per layout follows its own marker, with every guarantee of the
    one-marker track (codes re-read every :attr:`TrackOptions.verify_every` frames and whenever
    readable dots disagree, the saddle test on every point, a lost track searched from scratch).
    The layouts not followed in a frame - never found, lost, hidden, or failing a test - are
    searched together from scratch in one search (:func:`workbench.caltag.multi.detect_markers`),
    the followed markers' points left out of it (their lattices are not completed again, nor
    given to another layout); a hidden marker is searched again in every frame until it is found.
    Two tracks landing on the same image points (one marker's grid slid onto its neighbour) are
    both ended and their layouts detected in that frame: a track never takes another marker's
    points. ``update(image)`` per frame in order; ``reset()`` at a cut.
    """

    #: two tracks whose points come closer than this (squares of either) are on the same points
    SAME_POINTS_SQUARES = 0.5

    def __init__(self, layouts, options: TrackOptions | None = None,
                 detect_options: DetectOptions | None = None):
        self.layouts = list(layouts)
        check_layouts(self.layouts)
        self.detect_options = detect_options or DetectOptions()
        self.trackers = [Tracker(lay, options, self.detect_options) for lay in self.layouts]

    def reset(self) -> None:
        """Forget every track: the next frame is detected from scratch."""
        for tr in self.trackers:
            tr.reset()

    def update(self, image: np.ndarray) -> list[TrackFrame]:
        """One :class:`TrackFrame` per layout, in order: followed from the previous frame where
        its track holds, else from one detection from scratch of all the others."""
        found = [tr.follow(image) for tr in self.trackers]
        out: list[TrackFrame | None] = [f for f, _ in found]
        reasons = [r for _, r in found]
        for k in self._on_same_points(out):
            self.trackers[k].reset()
            out[k], reasons[k] = None, "its track met another marker's"
        missing = [k for k, f in enumerate(out) if f is None]
        if missing:
            followed = [f.detection.image_px for f in out if f is not None]
            known = np.concatenate(followed) if followed else None
            dets = detect_markers(image, [self.layouts[k] for k in missing], self.detect_options, known_px=known)
            for k, det in zip(missing, dets):
                out[k] = self.trackers[k].restart(image, det, reasons[k])
        return [f for f in out if f is not None]

    def _on_same_points(self, frames: list[TrackFrame | None]) -> set[int]:
        """Indices of followed layouts whose points lie on another followed layout's points."""
        bad: set[int] = set()
        followed = [(k, f.detection) for k, f in enumerate(frames) if f is not None]
        for a, (ka, da) in enumerate(followed):
            for kb, db in followed[a + 1:]:
                sq = min(_square_px(da, self.layouts[ka]), _square_px(db, self.layouts[kb]))
                d = np.hypot(*(da.image_px[:, None, :] - db.image_px[None, :, :]).transpose(2, 0, 1))
                if d.size and float(d.min()) < self.SAME_POINTS_SQUARES * sq:
                    bad |= {ka, kb}
        return bad


def _square_px(det: Detection, layout: Layout) -> float:
    """Median side (px) of a square of ``layout`` in a detection (its homography is board mm -> px)."""
    H = np.asarray(det.homography, float) @ np.diag([layout.square_mm, layout.square_mm, 1.0])
    return float(np.median(grid.square_px(H, np.column_stack([det.cols, det.rows]))))


def detect_frame(image: np.ndarray, layout: Layout, detect_options: DetectOptions | None = None) -> TrackFrame:
    """One frame detected from scratch, as a :class:`TrackFrame` (for tracking turned off)."""
    det = detect(image, layout, detect_options)
    return TrackFrame(det, False, "detected" if det.ok else "none")


def _predict(H: np.ndarray, H_prev: np.ndarray | None) -> np.ndarray:
    """Constant-velocity prediction ``H H_prev^-1 H`` (``H`` itself without a previous frame)."""
    if H_prev is None:
        return H
    try:
        P = H @ np.linalg.solve(H_prev, H)
    except np.linalg.LinAlgError:
        return H
    return P / P[2, 2] if abs(P[2, 2]) > 1e-12 and np.all(np.isfinite(P)) else H


def _rotation(H) -> int:
    """Quarter turns (counter-clockwise, image y up) of the board's +x axis in the image (as
    :class:`Detection` ``rotation``)."""
    d = grid.project(H, [(1, 0)]) - grid.project(H, [(0, 0)])
    return int(round(math.degrees(math.atan2(-d[0, 1], d[0, 0])) / 90.0)) % 4


@dataclass(frozen=True)
class _Roi:
    """A float grey crop of a frame around the board, and the way between its pixels and the frame's."""

    grey: np.ndarray
    x0: int
    y0: int

    @classmethod
    def around(cls, image: np.ndarray, points_px, pad_px: int) -> "_Roi":
        pts = np.asarray(points_px, float).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        h, w = image.shape[:2]
        x0 = int(max(0, math.floor(pts[:, 0].min()) - pad_px))
        y0 = int(max(0, math.floor(pts[:, 1].min()) - pad_px))
        x1 = int(min(w, math.ceil(pts[:, 0].max()) + pad_px + 1))
        y1 = int(min(h, math.ceil(pts[:, 1].max()) + pad_px + 1))
        return cls(to_grey(np.ascontiguousarray(image[y0:y1, x0:x1])), x0, y0)

    def to_roi(self, px) -> np.ndarray:
        return np.asarray(px, float) - [self.x0, self.y0]

    def from_roi(self, px) -> np.ndarray:
        return np.asarray(px, float) + [self.x0, self.y0]

    def shift(self, H) -> np.ndarray:
        """``H`` (squares -> frame px) as squares -> crop px."""
        return np.array([[1.0, 0, -self.x0], [0, 1.0, -self.y0], [0, 0, 1.0]]) @ H


__all__ = ["EVENTS", "MarkerTracker", "TrackFrame", "TrackOptions", "Tracker", "detect_frame"]
