"""The one image reader, the one image writer and the one grey conversion of the package.

Every image file workbench reads goes through :func:`read_image`: the bytes are read with
:func:`numpy.fromfile` and decoded with :func:`cv2.imdecode`, so any file name the operating
system accepts works (OpenCV's own ``imread`` crashes on some non-UTF-8 names), and a missing,
empty or undecodable file is one :class:`~workbench.errors.UserError` naming the file and the fix.

Policy: ``mode="grey"`` gives a 2-D array at the file's bit depth (uint8, or uint16 for 16-bit
PNG/TIFF), colour converted with OpenCV's BGR weights; ``mode="stored"`` gives the file as stored
(grey or BGR/BGRA, 8- or 16-bit). :func:`to_grey` turns any of these (or a float frame) into
float32 grey in [0, 1], the form the detector and the refiner compute on.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from workbench.errors import UserError
from workbench.fileio import write_bytes_atomic

ImageMode = Literal["grey", "stored"]

#: Formats OpenCV decodes that we name in messages.
READABLE = "PNG, JPEG, TIFF or BMP"

_FLAGS = {"grey": cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH, "stored": cv2.IMREAD_UNCHANGED}


def read_image(path: str | os.PathLike, mode: ImageMode = "grey", *,
               fix: str = "check the path") -> np.ndarray:
    """The image file at ``path`` as a numpy array (see the module policy for ``mode``).

    ``fix`` ends the message of a missing file (e.g. "fix the session's images glob").
    Raises :class:`UserError` when the file is missing, empty or not an image.
    """
    shown = _shown(path)
    p = Path(os.fsdecode(path))
    if p.is_dir():
        raise UserError(f"{shown}: is a folder, not an image; give the images in it (e.g. {shown.rstrip('/')}/*.png)")
    if not p.is_file():
        raise UserError(f"{shown}: no such image file; {fix}")
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except OSError as exc:
        raise UserError(f"{shown}: cannot read the file ({exc.strerror or exc}); check its permissions")
    try:
        img = cv2.imdecode(data, _FLAGS[mode]) if data.size else None
    except cv2.error:  # e.g. a header claiming more pixels than OpenCV's limit (CV_IO_MAX_IMAGE_PIXELS)
        raise UserError(f"{shown}: not a readable image (its header claims a size OpenCV refuses to decode); "
                        f"give a {READABLE} file") from None
    if img is None or img.size == 0:
        raise UserError(f"{shown}: not a readable image (empty, cut short or not an image file); "
                        f"copy it again from the camera if it was cut short, else give a {READABLE} file")
    return img


def write_image(path: str | os.PathLike, image: np.ndarray, force: bool = False) -> Path:
    """Write ``image`` (format from the suffix of ``path``: .png, .tif, .jpg, .bmp) atomically.

    The image is encoded in memory and written through :func:`~workbench.fileio.write_bytes_atomic`:
    ``cv2.imwrite`` reports a full disk only by a libpng message on stderr and may leave a
    truncated file; here a failed write is one :class:`UserError` naming the file, and nothing.
    """
    suffix = Path(os.fsdecode(path)).suffix
    try:
        ok, buf = cv2.imencode(suffix, image)
    except cv2.error:  # imencode raises on an unknown suffix
        ok, buf = False, None
    if not ok or buf is None:
        raise UserError(f"{_shown(path)}: OpenCV cannot write '{suffix}' images of this kind; use .png or .tif")
    return write_bytes_atomic(path, buf.tobytes(), force)


def to_grey(image: np.ndarray) -> np.ndarray:
    """Float32 grey image in [0, 1] from grey or colour (BGR/BGRA), 8- or 16-bit, bool or float.

    Float input is taken as already in [0, 1] and only cast. Raises ``ValueError`` for shapes
    that are not an image (callers turn it into a message naming their input).
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim == 3:
        if img.shape[2] not in (3, 4):
            raise ValueError(f"image with {img.shape[2]} channels; expected grey, BGR or BGRA")
        if img.dtype == np.float64:
            img = img.astype(np.float32)
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D grey or 3-D colour (got shape {img.shape})")
    if img.dtype in (np.uint8, np.uint16):
        # one pass that casts and scales in float32 (the same values as a cast then an in-place
        # multiply, 2x faster)
        return np.multiply(img, np.float32(1.0 / (255.0 if img.dtype == np.uint8 else 65535.0)), dtype=np.float32)
    return img.astype(np.float32)


def grey8(image: np.ndarray) -> np.ndarray:
    """An 8-bit grey copy of a frame (colour converted, 16-bit scaled by 1/257, float by 255)."""
    img = np.asarray(image)
    if img.ndim == 2 and img.dtype == np.uint8:
        return img
    return np.round(np.clip(to_grey(img), 0.0, 1.0) * 255.0).astype(np.uint8)


#: 1/255 as to_grey multiplies 8-bit frames by it (float32).
_SCALE_U8 = np.float32(1.0 / 255.0)


class LazyGrey:
    """The float32 grey image :func:`to_grey` gives of an 8-bit grey frame, converted only
    where it is read (tiles of :attr:`TILE` px, each at most once).

    A 4000 x 3000 frame's float copy is 48 MB, and making it (page faults included) cost more
    than the whole search on its downsampled image; the detector reads full resolution only
    around its candidates. Indexing gives exactly the values of ``to_grey(frame)[key]``: basic
    slices a view of the converted buffer, integer-array indices the gathered values converted;
    :func:`workbench.caltag.saddle.sample` samples a converted crop. ``frame``: 2-D uint8.
    """

    TILE = 64

    def __init__(self, frame: np.ndarray):
        if frame.ndim != 2 or frame.dtype != np.uint8:
            raise ValueError("LazyGrey needs a 2-D uint8 frame")
        self.frame = frame
        self.shape: tuple[int, int] = (int(frame.shape[0]), int(frame.shape[1]))
        self.ndim, self.dtype = 2, np.dtype(np.float32)
        self._buf = np.empty(self.shape, np.float32)  # pages are touched (and cost) only when filled
        t = self.TILE
        self._done = np.zeros((-(-self.shape[0] // t), -(-self.shape[1] // t)), bool)

    def __getitem__(self, key):
        if isinstance(key, tuple) and len(key) == 2 and all(isinstance(k, slice) for k in key):
            ys, xs = (k.indices(n) for k, n in zip(key, self.shape))
            if ys[2] == 1 and xs[2] == 1:
                return self.region(ys[0], ys[1], xs[0], xs[1])[:, :]
            return self.region(0, self.shape[0], 0, self.shape[1])[key]
        return np.multiply(self.frame[key], _SCALE_U8, dtype=np.float32)

    def region(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        """The converted view ``[y0:y1, x0:x1]`` (half-open px ranges, clipped to the frame)."""
        h, w = self.shape
        y0, y1, x0, x1 = max(0, y0), min(h, y1), max(0, x0), min(w, x1)
        if y1 > y0 and x1 > x0:
            t = self.TILE
            ty0, ty1, tx0, tx1 = y0 // t, -(-y1 // t), x0 // t, -(-x1 // t)
            todo = ~self._done[ty0:ty1, tx0:tx1]
            for r in np.flatnonzero(todo.any(axis=1)):
                cols = np.flatnonzero(todo[r])  # one span per tile row, first to last missing tile
                ry, cx0, cx1 = (ty0 + r) * t, (tx0 + cols[0]) * t, (tx0 + cols[-1] + 1) * t
                np.multiply(self.frame[ry:ry + t, cx0:cx1], _SCALE_U8, out=self._buf[ry:ry + t, cx0:cx1],
                            dtype=np.float32)
                self._done[ty0 + r, tx0 + cols[0]:tx0 + cols[-1] + 1] = True
        return self._buf[y0:max(y0, y1), x0:max(x0, x1)]

    def sampled(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The float32 buffer with every pixel that bilinear samples at ``(x, y)`` px read
        converted: remap it with the same maps. Read are the 2 x 2 neighbours ``floor`` and
        ``floor + 1`` (the second even at weight 0, on a whole-pixel position), clamped to the
        frame as BORDER_REPLICATE does, and the frame's edge tiles when a position is not finite."""
        h, w = self.shape
        t = self.TILE
        fx, fy = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
        finite = np.isfinite(fx) & np.isfinite(fy)
        cx, cy = np.floor(np.clip(fx[finite], -1, w)), np.floor(np.clip(fy[finite], -1, h))
        nx = self._done.shape[1]
        ids = np.unique(np.concatenate([(np.clip(py, 0, h - 1).astype(np.int64) // t) * nx +
                                        np.clip(px, 0, w - 1).astype(np.int64) // t
                                        for py in (cy, cy + 1) for px in (cx, cx + 1)]))
        if not finite.all():  # a NaN position reads an edge pixel
            ny = self._done.shape[0]
            edge = np.zeros_like(self._done)
            edge[[0, ny - 1], :] = True
            edge[:, [0, nx - 1]] = True
            ids = np.union1d(ids, np.flatnonzero(edge))
        for i in ids[~self._done.ravel()[ids]]:
            r, c = divmod(int(i), nx)
            np.multiply(self.frame[r * t:(r + 1) * t, c * t:(c + 1) * t], _SCALE_U8,
                        out=self._buf[r * t:(r + 1) * t, c * t:(c + 1) * t], dtype=np.float32)
            self._done[r, c] = True
        return self._buf


def _shown(path: str | os.PathLike) -> str:
    """The path as printable text: undecodable bytes of a file name are shown escaped."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")
