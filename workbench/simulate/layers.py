"""Several printed sheets in one frame, nearest in front: markers on a machine's links.

:func:`workbench.simulate.scene.render_scene` renders one sheet per call. A rig is many
sheets - link plates and the markers on them - each with its own pose, hiding one another
as the links move. :func:`render_sheets` renders each sheet alone with the same exact
adaptive super-sampling (:func:`workbench.simulate.sampling.sheet_layer`), then composites
them per pixel in depth order: at every pixel the sheets are sorted by the camera-frame
depth of their plane along the pixel's centre ray and painted far to near. That is exact for
sheets that do not cross within a pixel (parallel link plates never do); where two planes
cross inside a pixel the order is that of the pixel centre.

The truth of every sheet's points (``points_mm``) is as :class:`~workbench.simulate.scene.Render`'s:
OpenCV pixels, and ``visible`` only when in view, facing the camera and not within 2 px of
a nearer sheet or an image-frame occluder. Background, lighting and sensor are the scene
renderer's (:mod:`workbench.simulate.sensor`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.camera import CameraModel
from workbench.errors import UserError
from workbench.simulate.options import SceneOptions
from workbench.simulate.rays import grid_rays
from workbench.simulate.sampling import SheetLayer, paint_image_occluders, sheet_layer
from workbench.simulate.scene import _true_points
from workbench.simulate.sensor import apply_sensor, clutter_image, lighting_field
from workbench.simulate.sheets import PrintedSheet

_STRIP_ROWS = 64  # rows composited at once (bounds memory: sheets x strip x width)


@dataclass(frozen=True)
class Sheet:
    """A printed sheet in the scene, ``X_cam = R X_sheet + t`` (mm), and the sheet-frame
    points ``points_mm`` (N, 2) whose image truth is wanted (e.g. a marker's saddle points)."""

    printed: PrintedSheet
    R: np.ndarray
    t: np.ndarray
    points_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass
class LayeredRender:
    """A rendered frame of several sheets and the truth of each sheet's points.

    ``image`` H x W (uint8 or uint16); per sheet, in the order given: ``points_px`` (N, 2)
    OpenCV pixels (NaN behind the camera), ``visible`` (N,) and ``hidden`` (N,): within
    2 px of a nearer sheet or an image-frame occluder; ``front`` (H, W) int16: the sheet
    seen at each pixel centre (covering at least half the pixel), -1 for the background.
    """

    image: np.ndarray
    points_px: list[np.ndarray]
    visible: list[np.ndarray]
    hidden: list[np.ndarray]
    front: np.ndarray
    camera: CameraModel
    options: SceneOptions


def render_sheets(sheets: list[Sheet], camera: CameraModel, options: SceneOptions = SceneOptions(),
                  seed: int = 0) -> LayeredRender:
    """Render ``sheets`` seen by ``camera``, nearest in front, through the scene renderer's
    background, lighting and sensor (``options``; occluders in the image frame only).
    Deterministic for a ``seed``."""
    if any(o.frame != "image" for o in options.occluders):
        raise UserError("several sheets: give occluders in the image frame (a board-frame occluder "
                        "belongs to one sheet; add it as a sheet of its own)")
    rng = np.random.default_rng(seed)
    w, h = int(camera.width), int(camera.height)
    img = clutter_image(rng, w, h, options.distractors) if options.clutter else \
        np.full((h, w), options.background, dtype=np.float32)
    layers: list[SheetLayer | None] = [sheet_layer(s.printed, camera, np.asarray(s.R, float), np.asarray(s.t, float).ravel(), options)
              for s in sheets]
    depths = [None if lay is None else _plane_depth(camera, s, lay.box) for s, lay in zip(sheets, layers)]
    hidden_frac = _composite(img, layers, depths)
    cover = np.zeros((h, w), dtype=np.float32)
    paint_image_occluders(img, cover, list(options.occluders), int(options.supersample))
    front = _front_sheet(layers, depths, hidden_frac, (h, w))
    if options.lighting > 0:
        img *= lighting_field(rng, w, h, options.lighting)
    pts_px, visible, hidden = [], [], []
    for s, lay, hid in zip(sheets, layers, hidden_frac):
        c = cover.copy()
        if lay is not None and hid is not None:
            j0, i0, j1, i1 = lay.box
            c[i0:i1, j0:j1] = np.maximum(c[i0:i1, j0:j1], hid * (lay.known > 0))
        p3 = np.column_stack([np.asarray(s.points_mm, float).reshape(-1, 2), np.zeros(len(s.points_mm))])
        px, vis, occ = _true_points(p3, camera, np.asarray(s.R, float), np.asarray(s.t, float).ravel(), c,
                                    options)
        pts_px.append(px)
        visible.append(vis)
        hidden.append(occ)
    return LayeredRender(apply_sensor(img, rng, options), pts_px, visible, hidden, front, camera, options)


def _plane_depth(camera: CameraModel, sheet: Sheet, box) -> np.ndarray:
    """Camera-frame depth (mm) of the sheet's plane along the centre ray of every pixel of
    ``box``; inf where the ray misses the plane in front of the camera."""
    j0, i0, j1, i1 = box
    xn, yn = grid_rays(camera, np.arange(j0, j1, dtype=float), np.arange(i0, i1, dtype=float))
    R, t = np.asarray(sheet.R, float), np.asarray(sheet.t, float).ravel()
    n = R[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(n @ t) / (n[0] * xn + n[1] * yn + n[2])  # the ray (xn, yn, 1) z meets n.X = n.t
    return np.where(np.isfinite(z) & (z > 0), z, np.inf).astype(np.float32)


def _composite(img: np.ndarray, layers: list[SheetLayer | None], depths) -> list[np.ndarray | None]:
    """Paint the layers over ``img`` far to near, per pixel; return per layer (over its box)
    the share of each pixel hidden by nearer layers."""
    live = {k: lay for k, lay in enumerate(layers) if lay is not None}
    own = {k: np.zeros(lay.value.shape, np.float32) for k, lay in live.items()}
    if not live:
        return [None] * len(layers)
    boxes = np.array([lay.box for lay in live.values()])
    x0, y0 = boxes[:, 0].min(), boxes[:, 1].min()
    x1, y1 = boxes[:, 2].max(), boxes[:, 3].max()
    for r0 in range(y0, y1, _STRIP_ROWS):
        r1 = min(r0 + _STRIP_ROWS, y1)
        here = [k for k, lay in live.items() if lay.box[1] < r1 and lay.box[3] > r0]
        if not here:
            continue
        shape = (len(here), r1 - r0, x1 - x0)
        value, known = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
        depth = np.full(shape, np.inf, np.float32)
        for m, k in enumerate(here):
            sl, ol = _overlap(live[k].box, r0, r1, x0)
            value[m][ol], known[m][ol], depth[m][ol] = live[k].value[sl], live[k].known[sl], depths[k][sl]
        order = np.argsort(depth, axis=0, kind="stable")  # near first
        kv = np.take_along_axis(known, order, axis=0)
        vv = np.take_along_axis(value, order, axis=0)
        through = np.cumprod(np.concatenate([np.ones_like(kv[:1]), 1.0 - kv[:-1]]), axis=0)  # light past nearer
        strip = img[r0:r1, x0:x1]
        strip[...] = (through * vv).sum(axis=0) + through[-1] * (1.0 - kv[-1]) * strip
        seen = np.empty_like(through)
        np.put_along_axis(seen, order, through, axis=0)
        for m, k in enumerate(here):
            sl, ol = _overlap(live[k].box, r0, r1, x0)
            own[k][sl] = 1.0 - seen[m][ol]
    return [own.get(k) for k in range(len(layers))]


def _overlap(box, r0: int, r1: int, x0: int):
    """Slices of a layer's own arrays and of a strip (rows r0..r1, columns from x0) where they meet."""
    j0, i0, j1, i1 = box
    a, b = max(i0, r0), min(i1, r1)
    own = (slice(a - i0, b - i0), slice(0, j1 - j0))
    strip = (slice(a - r0, b - r0), slice(j0 - x0, j1 - x0))
    return own, strip


def _front_sheet(layers, depths, hidden_frac, shape) -> np.ndarray:
    """Index of the sheet seen at each pixel (covering >= half of it, after nearer sheets)."""
    front = np.full(shape, -1, np.int16)
    for k, lay in enumerate(layers):
        if lay is None:
            continue
        j0, i0, j1, i1 = lay.box
        mine = lay.known * (1.0 - hidden_frac[k]) >= 0.5
        front[i0:i1, j0:j1][mine] = k
    return front


def plate_sheet(width_mm: float, height_mm: float, grey: float, origin_mm=(0.0, 0.0)) -> PrintedSheet:
    """A plain rectangular plate (a stylised steel link) of ``grey`` (0 ink .. 1 paper), its
    sheet frame's x along the width from ``origin_mm``: box ``(x0, y0, x0 + w, y0 + h)``."""
    if not (width_mm > 0 and height_mm > 0 and 0.0 <= grey <= 1.0):
        raise UserError(f"a plate needs a positive size and grey in 0..1 (got {width_mm} x {height_mm}, {grey})")
    x0, y0 = (float(v) for v in origin_mm)
    return PrintedSheet((x0, y0, x0 + float(width_mm), y0 + float(height_mm)),
                        lambda x, y: np.full(np.shape(x), float(grey)),
                        lambda x, y: [np.zeros(np.shape(x), np.int8)])
