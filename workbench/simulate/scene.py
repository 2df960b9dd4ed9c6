"""The scene renderer: a CALTag layout seen by a camera, with known truth.

Model (every step in this order; see docs/simulation.md):

1. Geometry. Each image sample (``supersample`` x ``supersample`` per pixel
   inside the box covering the marker sheet and board-frame occluders) is
   turned into a ray by exact undistortion of the camera model, the ray meets
   the board plane ``X_cam = R X_board + t`` and the printed pattern is read
   there with :func:`workbench.caltag.raster.pattern_intensity`. A pixel's
   n x n samples follow :func:`sample_pattern` (one per stratum, all x and y
   positions distinct) from its top-left corner at ``(j - 0.5, i - 0.5)``
   (OpenCV pixels: (0, 0) is the centre of the top-left pixel). Pixels that
   provably hold no edge are read once (exact adaptive super-sampling, see
   :func:`_render_sheet`).
2. Radiance. Ink and paper map to ``paper_black`` / ``paper_white``; outside
   the printed sheet the background (plain grey or clutter) shows; occluders
   paint their ``colour`` on top; a smooth multiplicative lighting field
   (amplitude ``lighting``) covers the whole scene.
3. Camera. Gaussian optical blur (sigma ``blur_px``), additive Gaussian
   sensor noise (std ``noise`` of full scale), quantisation to 8 or 16 bit,
   then JPEG at ``jpeg_quality`` (8-bit only).

Rays come from a cached grid of exactly undistorted pixel positions (every
``_NODE_STEP_PX`` px, OpenCV's iterative undistortion run to convergence)
interpolated bilinearly, which keeps rendering and ``camera.project`` of the
true points within ~1e-4 px for ordinary lenses (checked in tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np

from workbench.camera import CameraModel, paper_camera
from workbench.caltag.layout import BOWTIE_LEG_UNITS, UNITS_PER_SQUARE, Layout
from workbench.caltag.raster import pattern_intensity
from workbench.errors import UserError
from workbench.pose.angles import pose_looking_at_centre

_NODE_STEP_PX = 4
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-14)
OCCLUDER_KINDS = ("polygon", "disc", "bar")
OCCLUDER_FRAMES = ("board", "image")


# ---- options ---------------------------------------------------------------------
@dataclass(frozen=True)
class Occluder:
    """A shape hiding part of the scene, painted in grey ``colour`` (0..1).

    ``frame = "board"``: coordinates are board-frame mm on the board plane (it
    moves with the marker); ``frame = "image"``: OpenCV pixels. ``points`` are
    the polygon vertices ``(K, 2)``, a disc's centre ``(1, 2)`` or a bar's two
    end points ``(2, 2)``; ``size`` is the disc radius or bar width (same unit).
    Use the constructors :meth:`polygon`, :meth:`disc` and :meth:`bar`.
    """

    kind: str
    points: tuple
    size: float = 0.0
    frame: str = "board"
    colour: float = 0.3

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=float).reshape(-1, 2)
        need = {"polygon": 3, "disc": 1, "bar": 2}
        if self.kind not in OCCLUDER_KINDS or self.frame not in OCCLUDER_FRAMES:
            raise UserError(f"occluder: kind must be one of {OCCLUDER_KINDS} and frame one of "
                            f"{OCCLUDER_FRAMES} (got {self.kind!r}, {self.frame!r})")
        if len(pts) < need[self.kind] or (self.kind != "polygon" and len(pts) != need[self.kind]):
            raise UserError(f"occluder: a {self.kind} needs {need[self.kind]} point(s) (got {len(pts)})")
        if not 0.0 <= self.colour <= 1.0:
            raise UserError(f"occluder: colour is a grey level 0..1 (got {self.colour})")
        if self.kind != "polygon" and not self.size > 0:
            raise UserError(f"occluder: a {self.kind} needs a positive size (radius or width)")
        object.__setattr__(self, "points", tuple(map(tuple, pts.tolist())))

    @classmethod
    def polygon(cls, vertices, frame: str = "board", colour: float = 0.3) -> "Occluder":
        return cls("polygon", tuple(map(tuple, np.asarray(vertices, float).reshape(-1, 2))), 0.0, frame, colour)

    @classmethod
    def disc(cls, centre, radius: float, frame: str = "board", colour: float = 0.3) -> "Occluder":
        return cls("disc", (tuple(np.asarray(centre, float).ravel()),), float(radius), frame, colour)

    @classmethod
    def bar(cls, start, end, width: float, frame: str = "board", colour: float = 0.3) -> "Occluder":
        pts = (tuple(np.asarray(start, float).ravel()), tuple(np.asarray(end, float).ravel()))
        return cls("bar", pts, float(width), frame, colour)

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` in the occluder's own frame."""
        pts = np.asarray(self.points)
        pad = self.size if self.kind == "disc" else self.size / 2
        return (pts[:, 0].min() - pad, pts[:, 1].min() - pad, pts[:, 0].max() + pad, pts[:, 1].max() + pad)

    def boundary_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance from the points ``(x, y)`` to the shape's outline (its frame's unit)."""
        pts = np.asarray(self.points)
        if self.kind == "disc":
            return np.abs(np.hypot(x - pts[0, 0], y - pts[0, 1]) - self.size)
        if self.kind == "bar":
            return np.abs(_segment_distance(x, y, pts[0], pts[1]) - self.size / 2)
        return np.min([_segment_distance(x, y, a, b) for a, b in zip(pts, np.roll(pts, -1, axis=0))], axis=0)

    def box_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance from ``(x, y)`` to the shape's bounding box (0 inside): a lower
        bound of the distance to the shape, cheap to compute."""
        x0, y0, x1, y1 = self.bounds()
        return np.hypot(np.maximum(np.maximum(x0 - x, x - x1), 0.0), np.maximum(np.maximum(y0 - y, y - y1), 0.0))

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of the points ``(x, y)`` (this occluder's frame) inside the shape."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        x0, y0, x1, y1 = self.bounds()
        near = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        out = np.zeros(x.shape, dtype=bool)
        out[near] = self._contains(x[near], y[near])
        return out

    def _contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        pts = np.asarray(self.points)
        if self.kind == "disc":
            return (x - pts[0, 0]) ** 2 + (y - pts[0, 1]) ** 2 <= self.size ** 2
        if self.kind == "bar":
            return _segment_distance(x, y, pts[0], pts[1]) <= self.size / 2
        inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
        for (xa, ya), (xb, yb) in zip(pts, np.roll(pts, -1, axis=0)):  # even-odd rule
            crosses = (ya > y) != (yb > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
            inside ^= crosses & (x < x_cross)
        return inside


def _segment_distance(x, y, a, b) -> np.ndarray:
    """Distance from points ``(x, y)`` to the segment ``a``-``b``."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    u = np.clip(((x - a[0]) * dx + (y - a[1]) * dy) / max(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
    return np.hypot(x - a[0] - u * dx, y - a[1] - u * dy)


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is rendered. Grey levels are fractions of full scale (0..1).

    supersample: samples per pixel side inside the marker box (anti-aliasing).
    blur_px: Gaussian optical blur sigma, px (0 = none).
    noise: additive Gaussian sensor noise std, fraction of full scale.
    paper_black / paper_white: radiance of printed ink / paper (before lighting).
    lighting: amplitude of the smooth multiplicative lighting field (0 = even).
    clutter: textured background with edges (False: plain ``background`` grey).
    occluders: :class:`Occluder` shapes painted over the scene.
    jpeg_quality: None or 1..100 (8-bit output only; 16-bit is never JPEG).
    bit_depth: 8 (uint8) or 16 (uint16).
    distractors: with clutter, add hard negatives: checkerboard patches and
        black squares with random 4 x 4 dot codes (false-positive tests).
    sheet_margin_mm: white paper around the printed pattern (None: half a square).
    edge_margin_px: points closer than this to the image border are not visible.
    background: grey of the plain background when ``clutter`` is off.
    """

    supersample: int = 4
    blur_px: float = 0.6
    noise: float = 0.012
    paper_black: float = 0.08
    paper_white: float = 0.85
    lighting: float = 0.15
    clutter: bool = True
    occluders: tuple = ()
    jpeg_quality: int | None = 90
    bit_depth: int = 8
    distractors: bool = False
    sheet_margin_mm: float | None = None
    edge_margin_px: float = 3.0
    background: float = 0.45

    def __post_init__(self):
        object.__setattr__(self, "occluders", tuple(self.occluders))
        if int(self.supersample) != self.supersample or self.supersample < 1:
            raise UserError(f"--supersample must be a whole number >= 1 (got {self.supersample})")
        if not (self.blur_px >= 0 and self.noise >= 0 and self.lighting >= 0):
            raise UserError("--blur-px, --noise and lighting must be >= 0")
        if self.jpeg_quality is not None and not 1 <= int(self.jpeg_quality) <= 100:
            raise UserError(f"--jpeg-quality must be 1..100 or none (got {self.jpeg_quality})")
        if not 0.0 <= self.paper_black < self.paper_white <= 1.0 or not 0.0 <= self.background <= 1.0:
            raise UserError(f"grey levels must satisfy 0 <= paper_black < paper_white <= 1 and background in "
                            f"0..1 (got {self.paper_black}, {self.paper_white}, {self.background})")
        if (self.sheet_margin_mm is not None and self.sheet_margin_mm < 0) or self.edge_margin_px < 0:
            raise UserError("sheet_margin_mm and edge_margin_px must be >= 0")
        if self.bit_depth not in (8, 16):
            raise UserError(f"bit depth must be 8 or 16 (got {self.bit_depth})")
        if not all(isinstance(o, Occluder) for o in self.occluders):
            raise UserError("occluders must be Occluder shapes (Occluder.polygon / disc / bar)")

    def with_(self, **changes) -> "SceneOptions":
        return replace(self, **changes)


#: The detector benchmark's noise: blur 0.6 px, noise 1.2 %, JPEG 90, clutter, lighting 0.15;
#: 8 x 8 samples, because at 4 x 4 the sampling alone moves refined saddles by ~0.03 px RMS.
BENCHMARK_OPTIONS = SceneOptions(supersample=8)
#: Exact geometry for truth checks: no blur, noise, lighting, clutter or JPEG.
NOISELESS_OPTIONS = SceneOptions(blur_px=0.0, noise=0.0, lighting=0.0, clutter=False, jpeg_quality=None)


@dataclass
class Render:
    """A rendered frame and its truth.

    image: H x W grey, uint8 (or uint16 with bit_depth 16).
    points_px: (N, 2) true OpenCV pixel positions of every saddle point in
        ``layout.grid_indices()`` order (NaN when behind the camera).
    rows, cols: (N,) grid indices; visible: (N,) in front of the camera, facing
        it, inside the image by ``edge_margin_px`` and not within 2 px of an occluder.
    occluded: (N,) covered (or nearly) by an occluder. R, t: the pose (mm).
    """

    image: np.ndarray
    points_px: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    visible: np.ndarray
    R: np.ndarray
    t: np.ndarray
    camera: CameraModel
    options: SceneOptions
    occluded: np.ndarray = field(default=None, repr=False)


# ---- rays ------------------------------------------------------------------------
@lru_cache(maxsize=8)
def _node_grid(K_bytes: bytes, dist_bytes: bytes, width: int, height: int) -> np.ndarray:
    """Normalised undistorted coordinates ``(ny, nx, 2)`` at pixel nodes
    ``-0.5 - 2g + i g``, ``i = 0..``, covering the image plus two nodes each side.
    Nodes sit on pixel corners, so that bilinear interpolation inside any pixel
    is the node grid's own interpolation."""
    K = np.frombuffer(K_bytes).reshape(3, 3)
    dist = np.frombuffer(dist_bytes)
    g = _NODE_STEP_PX
    xs = np.arange(-2 * g, width + 2 * g + 1, g, dtype=float) - 0.5
    ys = np.arange(-2 * g, height + 2 * g + 1, g, dtype=float) - 0.5
    px = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 1, 2)
    n = cv2.undistortPoints(px, K, dist, criteria=_UNDISTORT_CRITERIA)
    out = n.reshape(len(ys), len(xs), 2)
    out.setflags(write=False)
    return out


def camera_nodes(camera: CameraModel) -> np.ndarray:
    """The camera's node grid (see :func:`_node_grid`), cached per camera."""
    return _node_grid(camera.K.tobytes(), camera.dist.tobytes(), int(camera.width), int(camera.height))


def _node_cell(px, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Index of the node cell holding pixel coordinates ``px`` (clipped to the grid of
    ``n_nodes`` nodes) and the fraction of the way across it."""
    f = (np.asarray(px, float) + 0.5 + 2 * _NODE_STEP_PX) / _NODE_STEP_PX
    i = np.clip(np.floor(f).astype(np.intp), 0, n_nodes - 2)
    return i, f - i


def normalized_rays(camera: CameraModel, x_px, y_px) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates ``(xn, yn)`` of the rays through the
    pixel positions ``(x_px, y_px)`` (arrays of one shape, OpenCV pixels), by
    bilinear interpolation of the exactly undistorted node grid. Positions must
    lie within 2 nodes of the image."""
    nodes = camera_nodes(camera)
    ix, wx = _node_cell(x_px, nodes.shape[1])
    iy, wy = _node_cell(y_px, nodes.shape[0])
    flat = nodes.reshape(-1, 2)
    k = iy * nodes.shape[1] + ix
    out = []
    for ch in (0, 1):
        v = flat[:, ch]
        top = v[k] + wx * (v[k + 1] - v[k])
        bottom = v[k + nodes.shape[1]] + wx * (v[k + nodes.shape[1] + 1] - v[k + nodes.shape[1]])
        out.append(top + wy * (bottom - top))
    return out[0], out[1]


def grid_rays(camera: CameraModel, x_px, y_px) -> tuple[np.ndarray, np.ndarray]:
    """:func:`normalized_rays` on the grid ``x_px`` (1-D, columns) x ``y_px`` (1-D,
    rows): arrays ``(len(y_px), len(x_px))``, computed separably (x first)."""
    nodes = camera_nodes(camera)
    ix, wx = _node_cell(x_px, nodes.shape[1])
    iy, wy = _node_cell(y_px, nodes.shape[0])
    wx, wy = wx[None, :, None], wy[:, None, None]
    along_x = nodes[:, ix] + wx * (nodes[:, ix + 1] - nodes[:, ix])
    out = along_x[iy] + wy * (along_x[iy + 1] - along_x[iy])
    return out[..., 0], out[..., 1]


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


# ---- scene parts -----------------------------------------------------------------
@dataclass(frozen=True)
class PrintedSheet:
    """What is printed on the board plane: the sheet's box ``(x0, y0, x1, y1)`` mm,
    its grey ``intensity(x_mm, y_mm)`` (0 ink .. 1 paper) and ``cell_keys(x_mm, y_mm)``:
    integer cell indices of line families on whose cells the print is constant
    (for exact adaptive super-sampling)."""

    box_mm: tuple
    intensity: object
    cell_keys: object


def caltag_sheet(layout: Layout, options: SceneOptions) -> PrintedSheet:
    """The CALTag pattern with its layout's grey levels, on paper of ``sheet_margin_mm``."""
    margin = layout.square_mm / 2 if options.sheet_margin_mm is None else float(options.sheet_margin_mm)
    x0, y0, x1, y1 = layout.extent_mm()
    lo, hi = layout.black_level, layout.white_level
    return PrintedSheet((x0 - margin, y0 - margin, x1 + margin, y1 + margin),
                        lambda x, y: lo + (hi - lo) * pattern_intensity(layout, x, y),
                        lambda x, y: _cell_keys(layout, x, y))


def texture_sheet(texture, extent_mm, margin_mm: float = 0.0) -> PrintedSheet:
    """A raster image printed over ``extent_mm = (x0, y0, x1, y1)`` (board mm) with
    ``margin_mm`` of paper around it. ``texture`` is 2-D grey (uint8 or 0..1 float),
    row 0 at the top (y = y1), column 0 at the left (x = x0); every texel is a
    uniform square of ink (nearest lookup: exact for board images such as
    ``cv2.aruco.CharucoBoard.generateImage``)."""
    tex = np.asarray(texture)
    if tex.ndim != 2 or min(tex.shape) < 1:
        raise UserError("texture: a 2-D grey image is needed (convert colour images to grey first)")
    tex = tex.astype(float) / 255.0 if tex.dtype == np.uint8 else tex.astype(float)
    x0, y0, x1, y1 = (float(v) for v in extent_mm)
    if not (x1 > x0 and y1 > y0):
        raise UserError(f"texture extent must have x1 > x0 and y1 > y0 (got {extent_mm})")
    rows, cols = tex.shape
    sx, sy = cols / (x1 - x0), rows / (y1 - y0)

    def intensity(x, y):
        j = np.floor((x - x0) * sx).astype(np.intp)
        i = np.floor((y1 - y) * sy).astype(np.intp)
        inside = (j >= 0) & (j < cols) & (i >= 0) & (i < rows)
        return np.where(inside, tex[np.clip(i, 0, rows - 1), np.clip(j, 0, cols - 1)], 1.0)

    def keys(x, y):
        return [np.floor((x - x0) * sx), np.floor((y1 - y) * sy)]
    m = float(margin_mm)
    return PrintedSheet((x0 - m, y0 - m, x1 + m, y1 + m), intensity, keys)


def _marker_box(camera: CameraModel, R, t, regions) -> tuple[int, int, int, int] | None:
    """Pixel box ``(x0, y0, x1, y1)`` (inclusive-exclusive) covering every node
    whose ray hits one of the board-frame ``regions`` (x0, y0, x1, y1 mm), padded."""
    nodes = camera_nodes(camera)
    bx, by, front = rays_to_board(R, t, nodes[..., 0], nodes[..., 1])
    hit = np.zeros(front.shape, dtype=bool)
    for x0, y0, x1, y1 in regions:
        hit |= front & (bx >= x0) & (bx <= x1) & (by >= y0) & (by <= y1)
    g = _NODE_STEP_PX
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


def _distractors(canvas: np.ndarray, rng: np.random.Generator) -> None:
    """Hard negatives drawn in place: checkerboard patches and CALTag-like black
    squares with random dot codes, each under a random affine map."""
    h, w = canvas.shape
    for _ in range(int(rng.integers(2, 6))):
        cells = int(rng.integers(3, 9))
        side = rng.uniform(10, 60)
        a = rng.uniform(0, np.pi)
        shear = rng.uniform(0.6, 1.0)
        A = side * np.array([[np.cos(a), -np.sin(a) * shear], [np.sin(a), np.cos(a) * shear]])
        origin = rng.uniform(0, 1, 2) * (w, h)
        code_like = rng.random() < 0.5
        for i in range(cells):
            for j in range(cells):
                dark = (i + j) % 2 == 1 if not code_like else True
                quad = origin + (np.array([[j, i], [j + 1, i], [j + 1, i + 1], [j, i + 1]]) @ A.T)
                if code_like and (i + j) % 2:
                    continue
                cv2.fillPoly(canvas, [np.round(quad * 16).astype(np.int32)], 20 if dark else 235, cv2.LINE_AA, 4)
                if code_like:  # a 4 x 4 code of random dots in the middle half of the cell
                    for k in np.flatnonzero(rng.random(16) < 0.5):
                        u, v = 2 + k % 4, 2 + k // 4
                        dot = origin + (np.array([[j + u / 8, i + v / 8], [j + (u + 1) / 8, i + v / 8],
                                                  [j + (u + 1) / 8, i + (v + 1) / 8], [j + u / 8, i + (v + 1) / 8]]) @ A.T)
                        cv2.fillPoly(canvas, [np.round(dot * 16).astype(np.int32)], 235, cv2.LINE_AA, 4)


def _clutter(rng: np.random.Generator, width: int, height: int, distractors: bool = False) -> np.ndarray:
    """A textured background with edges: smooth shading, fine texture, shapes, text."""
    low = rng.standard_normal((height // 64 + 3, width // 64 + 3)).astype(np.float32)
    low = cv2.resize(low, (width, height), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(_gaussian_noise(rng, (height, width), 1.0), (0, 0), 1.2)
    img = np.clip(rng.uniform(0.3, 0.6) + 0.08 * low + 0.08 * fine, 0, 1)
    canvas = np.round(img * 255).astype(np.uint8)
    size = np.array([width, height])
    for _ in range(int(rng.integers(18, 36))):
        grey = int(rng.integers(10, 245))
        kind = rng.integers(0, 5)
        c = rng.uniform(0, 1, 2) * size
        if kind == 0:  # rotated rectangle
            rect = (tuple(c), tuple(rng.uniform(10, 0.3 * width, 2)), float(rng.uniform(0, 180)))
            cv2.fillPoly(canvas, [np.round(cv2.boxPoints(rect) * 16).astype(np.int32)], grey, cv2.LINE_AA, 4)
        elif kind == 1:  # line
            d = rng.uniform(-0.4, 0.4, 2) * size
            p0, p1 = np.round((c - d) * 16).astype(int), np.round((c + d) * 16).astype(int)
            cv2.line(canvas, tuple(map(int, p0)), tuple(map(int, p1)), grey, int(rng.integers(1, 8)), cv2.LINE_AA, 4)
        elif kind == 2:  # disc or ring
            cv2.circle(canvas, tuple(int(v) for v in np.round(c * 16)), int(rng.uniform(5, 120) * 16), grey,
                       -1 if rng.random() < 0.6 else int(rng.integers(1, 6)), cv2.LINE_AA, 4)
        elif kind == 3:  # irregular polygon
            pts = c + rng.uniform(-80, 80, (int(rng.integers(3, 7)), 2))
            cv2.fillPoly(canvas, [np.round(pts * 16).astype(np.int32)], grey, cv2.LINE_AA, 4)
        else:  # text
            text = "".join(rng.choice(list("ABCDEFGHKMNPRSTUVWXYZ0123456789 -"), int(rng.integers(3, 12))))
            cv2.putText(canvas, text, (int(c[0]), int(c[1])), cv2.FONT_HERSHEY_SIMPLEX,
                        float(rng.uniform(0.4, 2.5)), grey, int(rng.integers(1, 4)), cv2.LINE_AA)
    if distractors:
        _distractors(canvas, rng)
    return canvas.astype(np.float32) / 255.0


def _gaussian_noise(rng: np.random.Generator, shape, std: float) -> np.ndarray:
    """float32 Gaussian noise; OpenCV's generator (about 8x numpy's speed), seeded from ``rng``."""
    out = np.empty(shape, dtype=np.float32)
    cv2.setRNGSeed(int(rng.integers(1, 2 ** 31 - 1)))
    cv2.randn(out, 0.0, float(std))
    return out


def _lighting_field(rng: np.random.Generator, width: int, height: int, amplitude: float) -> np.ndarray:
    """``1 + amplitude * g`` with g a smooth field in about [-1, 1]: a ramp in a
    random direction plus a soft blob (both separable in x and y)."""
    theta = rng.uniform(0, 2 * np.pi)
    scale = 0.5 * float(np.hypot(width, height))
    x = (np.arange(width, dtype=np.float32) - width / 2) / scale
    y = (np.arange(height, dtype=np.float32) - height / 2) / scale
    bx, by = (float(v) for v in rng.uniform(-0.6, 0.6, 2))
    a = float(amplitude)
    row_x = (1 - 0.3 * a) + (a * 0.7 * float(np.cos(theta))) * x  # constant and ramp terms
    row_y = (a * 0.7 * float(np.sin(theta))) * y
    blob_x = np.exp(-(x - bx) ** 2 / 0.3) * (a * 0.6)
    blob_y = np.exp(-(y - by) ** 2 / 0.3)
    return (row_x[None, :] + row_y[:, None]) + blob_x[None, :] * blob_y[:, None]


def _paint_image_occluders(img: np.ndarray, cover: np.ndarray, occluders, n: int) -> None:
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


_CHUNK_SAMPLES = 1 << 20  # samples per batch: bounds memory, keeps arrays in cache
_BACKGROUND = -1.0  # label of samples that show the background
_ADAPTIVE = True  # super-sample only pixels that may hold an edge (tests compare with False)
_QUADTREE = True  # refine mixed pixels by quadtree (n a power of 2) rather than n x n at once
_QUADTREE_FROM = 8  # n from which the quadtree pays off (measured)


def _render_sheet(img: np.ndarray, cover: np.ndarray, printed: PrintedSheet, camera: CameraModel, R, t,
                  options: SceneOptions) -> None:
    """Composite the printed sheet (and board-frame occluders) into ``img`` in place.

    Adaptive super-sampling, exact: the printed pattern is constant inside the
    cells of a few families of parallel lines (:func:`_cell_keys`). A pixel
    whose four corners fall in the same cell of every family and on the same
    side of the sheet's edges, and whose corner is farther from every occluder
    outline than the pixel is wide, sees one colour, read at a corner (so does
    a pixel wholly under an occluder); every other pixel gets the n x n
    :func:`sample_pattern` samples, from n = 8 through :func:`_refine_pixels`."""
    sheet = printed.box_mm
    board_occ = [o for o in options.occluders if o.frame == "board"]
    box = _marker_box(camera, R, t, [sheet] + [o.bounds() for o in board_occ])
    if box is None:
        return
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
    img[i0:i1, j0:j1] = value + (1.0 - known) * img[i0:i1, j0:j1]
    if board_occ:
        cover[i0:i1, j0:j1] = np.maximum(cover[i0:i1, j0:j1], occ_frac)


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


def _cell_keys(layout: Layout, bx: np.ndarray, by: np.ndarray) -> list[np.ndarray]:
    """Integer cell indices, one array per family of parallel lines, such that
    the pattern is constant on each intersection of cells (all are convex).

    Checker: square edges and code dots lie on the dot grid (half-dot grid
    when the code is offset by half a dot, e.g. 9-bit codes). Rotated (in dot
    units): cell edges, bow-tie legs and the bow-ties' nearest-point switch on
    multiples of 4; the octagons' cut tips at 8k +- 0.5; octagon edges and code
    dots on the dot (or half-dot) grid of both diagonals; the bow-ties'
    hypotenuses at x + y = 8k +- leg."""
    lo = (UNITS_PER_SQUARE - layout.spec.side) / 2
    k = 1.0 if lo == int(lo) else 2.0
    ux, uy = bx / layout.dot_mm, by / layout.dot_mm
    if layout.kind == "checker":
        return [np.floor(k * ux), np.floor(k * uy)]
    d, e = ux + uy, uy - ux
    eighth = lambda v: np.floor(v / UNITS_PER_SQUARE)  # noqa: E731
    return [np.floor(ux / 4), np.floor(uy / 4), eighth(ux - 0.5), eighth(ux + 0.5), eighth(uy - 0.5),
            eighth(uy + 0.5), np.floor(k * d), np.floor(k * e), eighth(d - BOWTIE_LEG_UNITS),
            eighth(d + BOWTIE_LEG_UNITS)]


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


def _true_points(pts3: np.ndarray, camera: CameraModel, R, t, cover: np.ndarray, options: SceneOptions):
    """``(points_px, visible, occluded)`` of board points ``(N, 3)`` mm.

    A point whose projection does not undistort back to its own ray (beyond the
    lens model's fold, far off-axis) has no image position: NaN, not visible."""
    cam = pts3 @ R.T + t
    z = cam[:, 2]
    px = camera.project(pts3, R, t)
    px[z <= 0] = np.nan
    g = _NODE_STEP_PX
    with np.errstate(invalid="ignore", divide="ignore"):
        on_grid = (z > 0) & (px[:, 0] > -2 * g) & (px[:, 0] < camera.width + 2 * g) \
            & (px[:, 1] > -2 * g) & (px[:, 1] < camera.height + 2 * g)
        if on_grid.any():
            xn, yn = normalized_rays(camera, px[on_grid, 0], px[on_grid, 1])
            miss = np.hypot(xn - cam[on_grid, 0] / z[on_grid], yn - cam[on_grid, 1] / z[on_grid])
            folded = np.flatnonzero(on_grid)[miss * max(camera.fx, camera.fy) > 0.01]
            px[folded] = np.nan
    facing = float(R[:, 2] @ t) < 0
    m = options.edge_margin_px
    with np.errstate(invalid="ignore"):
        inside = (px[:, 0] >= m) & (px[:, 0] <= camera.width - 1 - m) & (px[:, 1] >= m) & (px[:, 1] <= camera.height - 1 - m)
    near = cv2.dilate((cover > 1e-3).astype(np.uint8), np.ones((5, 5), np.uint8))  # within 2 px
    occluded = np.zeros(len(px), dtype=bool)
    ij = np.round(px[inside]).astype(int)
    occluded[np.flatnonzero(inside)] = near[ij[:, 1], ij[:, 0]] > 0
    visible = (z > 0) & facing & inside & ~occluded
    return px, visible, occluded


def _sensor(img: np.ndarray, rng: np.random.Generator, options: SceneOptions) -> np.ndarray:
    if options.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(options.blur_px), borderType=cv2.BORDER_REFLECT)
    if options.noise > 0:
        img = img + _gaussian_noise(rng, img.shape, options.noise)
    img = np.maximum(img, np.float32(0.0))
    if options.bit_depth == 16:
        return np.round(np.minimum(img, np.float32(1.0)) * 65535.0).astype(np.uint16)
    out = cv2.convertScaleAbs(img, alpha=255.0)  # rounds and saturates at 255
    if options.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)])
        out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out


# ---- public ----------------------------------------------------------------------
def _render(printed: PrintedSheet | None, points_3d: np.ndarray, camera, R, t, options: SceneOptions, seed: int):
    """The whole pipeline for one printed sheet (or none) and its truth points."""
    camera = camera or paper_camera()
    if R is None or t is None:
        raise UserError("rendering needs a pose R, t (see workbench.pose.angles.pose_looking_at_centre)")
    R = np.asarray(R, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).ravel()
    rng = np.random.default_rng(seed)
    w, h = int(camera.width), int(camera.height)
    if options.clutter:
        img = _clutter(rng, w, h, options.distractors)
    else:
        img = np.full((h, w), options.background, dtype=np.float32)
    cover = np.zeros((h, w), dtype=np.float32)
    if printed is not None:
        _render_sheet(img, cover, printed, camera, R, t, options)
    _paint_image_occluders(img, cover, [o for o in options.occluders if o.frame == "image"],
                           int(options.supersample))
    if options.lighting > 0:
        img *= _lighting_field(rng, w, h, options.lighting)
    points_px, visible, occluded = _true_points(points_3d, camera, R, t, cover, options)
    image = _sensor(img, rng, options)
    return image, points_px, visible, occluded, camera, R, t


def render_scene(layout: Layout | None, camera: CameraModel | None = None, R=None, t=None,
                 options: SceneOptions = SceneOptions(), seed: int = 0) -> Render:
    """Render ``layout`` under pose ``X_cam = R X_board + t`` (mm) seen by ``camera``
    (default: :func:`workbench.camera.paper_camera`). Deterministic for a ``seed``.
    ``layout=None`` renders the scene without a marker (see :func:`render_background`)."""
    if layout is None:
        printed, pts3, rows, cols = None, np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int)
    else:
        printed, pts3 = caltag_sheet(layout, options), layout.points_3d_mm()
        rows, cols = layout.grid_indices()
    image, px, visible, occluded, camera, R, t = _render(printed, pts3, camera, R, t, options, seed)
    return Render(image, px, rows, cols, visible, R, t, camera, options, occluded)


def render_texture(texture, extent_mm, camera: CameraModel | None = None, R=None, t=None,
                   options: SceneOptions = SceneOptions(), seed: int = 0, points_mm=None,
                   margin_mm: float | None = None) -> Render:
    """Render any printed raster (another target: ChArUco, AprilTag, a chessboard)
    through the same pipeline; see :func:`texture_sheet` for ``texture`` and
    ``extent_mm``. ``points_mm`` (N, 2) board points give ``points_px`` /
    ``visible`` (``rows`` = their index, ``cols`` = 0). ``margin_mm``: paper
    around the texture (default ``options.sheet_margin_mm`` or 0)."""
    margin = margin_mm if margin_mm is not None else (options.sheet_margin_mm or 0.0)
    pts = np.zeros((0, 2)) if points_mm is None else np.asarray(points_mm, float).reshape(-1, 2)
    pts3 = np.column_stack([pts, np.zeros(len(pts))])
    image, px, visible, occluded, camera, R, t = _render(texture_sheet(texture, extent_mm, margin), pts3,
                                                         camera, R, t, options, seed)
    return Render(image, px, np.arange(len(pts)), np.zeros(len(pts), int), visible, R, t, camera, options,
                  occluded)


def render_background(camera: CameraModel | None = None, options: SceneOptions = SceneOptions(),
                      seed: int = 0) -> Render:
    """A scene without any marker (clutter, occluders, lighting, sensor as in
    ``options``): the negatives of false-positive tests. No points."""
    return render_scene(None, camera, np.eye(3), np.array([0.0, 0.0, 1000.0]), options, seed)


def render_at(layout: Layout, depth_mm: float, *, roll_deg: float = 0.0, pitch_deg: float = 0.0,
              yaw_deg: float = 0.0, offset_mm=(0.0, 0.0), camera: CameraModel | None = None,
              options: SceneOptions = SceneOptions(), seed: int = 0) -> Render:
    """:func:`render_scene` with the board centre at ``depth_mm`` on the optical
    axis (plus ``offset_mm``) and the given Euler angles (workbench.pose.angles)."""
    if not depth_mm > 0:
        raise UserError(f"--depth-mm must be a positive distance in front of the camera (got {depth_mm})")
    R, t = pose_looking_at_centre(layout.centre_mm(), depth_mm, roll_deg, pitch_deg, yaw_deg, offset_mm)
    return render_scene(layout, camera, R, t, options, seed)


def clutter_image(rng: np.random.Generator, width: int, height: int, distractors: bool = False) -> np.ndarray:
    """The clutter background ``(height, width)`` float32 in [0, 1] (as in :func:`render_scene`)."""
    return _clutter(rng, width, height, distractors)


def lighting_field(rng: np.random.Generator, width: int, height: int, amplitude: float) -> np.ndarray:
    """The multiplicative lighting field ``(height, width)``, within ``1 +- amplitude``."""
    return _lighting_field(rng, width, height, amplitude)


def apply_sensor(radiance: np.ndarray, rng: np.random.Generator, options: SceneOptions) -> np.ndarray:
    """Blur, noise, quantisation and JPEG of ``options`` applied to a float32 radiance
    image in [0, 1]; returns uint8 (or uint16). For renderers of other targets."""
    return _sensor(np.asarray(radiance, dtype=np.float32), rng, options)


# ---- truth files -----------------------------------------------------------------
def camera_summary(camera: CameraModel) -> dict:
    """The camera's size, intrinsics (px) and distortion, for truth files."""
    return {"width": int(camera.width), "height": int(camera.height), **camera.params(),
            "distortion_coefficients": camera.dist.tolist(), "target": camera.target}


def truth_dict(render: Render, layout: Layout) -> dict:
    """JSON-ready truth of a render: pose (R, t_mm, Euler angles, depth of the
    grid centre), camera summary, options and every saddle point (row, col, x, y px,
    visible). Pixel positions are OpenCV's; angles follow workbench.pose.angles."""
    from workbench.pose.angles import CONVENTION, euler_from_rotation
    roll, pitch, yaw = (a + 0.0 for a in euler_from_rotation(render.R))  # no "-0.0"
    centre = np.array([*layout.centre_mm(), 0.0])
    opts = render.options
    coord = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (null behind the camera)
    points = [{"row": int(r), "col": int(c), "x": coord(p[0]), "y": coord(p[1]), "visible": bool(v)}
              for r, c, p, v in zip(render.rows, render.cols, render.points_px, render.visible)]
    return {
        "type": "workbench-render-truth",
        "format": 1,
        "pose": {"R": render.R.tolist(), "t_mm": render.t.tolist(), "roll_deg": roll, "pitch_deg": pitch,
                 "yaw_deg": yaw, "depth_mm": float((render.R @ centre + render.t)[2]),
                 "convention": "X_cam = R X_board + t (mm); " + CONVENTION},
        "camera": camera_summary(render.camera),
        "marker": {"kind": layout.kind, "rows": layout.rows, "cols": layout.cols,
                   "square_mm": layout.square_mm},
        "options": {"supersample": opts.supersample, "blur_px": opts.blur_px, "noise": opts.noise,
                    "paper_black": opts.paper_black, "paper_white": opts.paper_white,
                    "lighting": opts.lighting, "clutter": opts.clutter, "jpeg_quality": opts.jpeg_quality,
                    "bit_depth": opts.bit_depth, "occluders": len(opts.occluders)},
        "pixel_convention": "OpenCV: (0, 0) is the centre of the top-left pixel",
        "points": points,
        "n_visible": int(np.count_nonzero(render.visible)),
    }


def _truth_json(truth: dict) -> str:
    """JSON with one line per top-level key and per point (readable, diff-friendly)."""
    import json
    dump = lambda v: json.dumps(v, allow_nan=False)  # noqa: E731
    lines = []
    for key, value in truth.items():
        if key == "points":
            body = ",\n".join("  " + dump(p) for p in value)
            lines.append(f' {dump(key)}: [\n{body}\n ]')
        else:
            lines.append(f" {dump(key)}: {dump(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def write_render(render: Render, layout: Layout, image_path, force: bool = False, extra: dict | None = None):
    """Write the image (format from the suffix; PNG keeps it lossless) and its
    truth as ``<image>.json`` beside it, both atomically; returns both paths."""
    from pathlib import Path

    from workbench.fileio import atomic_output, check_overwrite, write_text_atomic
    image_path = Path(image_path)
    json_path = image_path.with_suffix(".json")
    if image_path.suffix.lower() == ".json":
        raise UserError(f"{image_path}: the image needs an image suffix such as .png")
    if not cv2.haveImageWriter(str(image_path)):  # imwrite raises (not returns False) on an unknown suffix
        raise UserError(f"{image_path}: OpenCV cannot write '{image_path.suffix}' images; use .png or .tif")
    check_overwrite(image_path, force)
    check_overwrite(json_path, force)
    with atomic_output(image_path, force) as tmp:
        if not cv2.imwrite(str(tmp), render.image):
            raise UserError(f"{image_path}: OpenCV cannot write this image type; use .png or .tif")
    truth = {"image": image_path.name, **truth_dict(render, layout), **(extra or {})}
    write_text_atomic(json_path, _truth_json(truth), force)
    return image_path, json_path
