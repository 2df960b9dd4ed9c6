"""The scene around the marker and the camera's sensor: clutter backgrounds (with
hard-negative distractors), the smooth lighting field, blur, noise, quantisation, JPEG.
"""

from __future__ import annotations

import cv2
import numpy as np

from workbench.simulate.options import SceneOptions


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


def clutter_image(rng: np.random.Generator, width: int, height: int, distractors: bool = False) -> np.ndarray:
    """A textured background with edges: smooth shading, fine texture, shapes, text."""
    coarse = rng.standard_normal((height // 64 + 3, width // 64 + 3)).astype(np.float32)
    low = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(gaussian_noise(rng, (height, width), 1.0), (0, 0), 1.2)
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


def gaussian_noise(rng: np.random.Generator, shape, std: float) -> np.ndarray:
    """float32 Gaussian noise; OpenCV's generator (about 8x numpy's speed), seeded from ``rng``."""
    out = np.empty(shape, dtype=np.float32)
    cv2.setRNGSeed(int(rng.integers(1, 2 ** 31 - 1)))
    cv2.randn(out, np.zeros(1), np.full(1, float(std)))
    return out


def lighting_field(rng: np.random.Generator, width: int, height: int, amplitude: float) -> np.ndarray:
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


def motion_blur(img: np.ndarray, shift_px) -> np.ndarray:
    """Linear motion blur: the mean of ``img`` (float32) over a straight path of ``shift_px``
    ``(dx, dy)`` px centred on each pixel - what a sensor integrates while the image moves at
    constant speed during the exposure. Paths shorter than 0.1 px return ``img`` unchanged."""
    dx, dy = (float(v) for v in shift_px)
    length = float(np.hypot(dx, dy))
    if length < 0.1:
        return img
    half = int(np.ceil(length / 2)) + 1
    kernel = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    steps = max(2, int(np.ceil(8 * length)))
    for s in np.linspace(-0.5, 0.5, steps):  # bilinear splat of points evenly along the path
        x, y = half + s * dx, half + s * dy
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        kernel[y0, x0] += (1 - fx) * (1 - fy)
        kernel[y0, x0 + 1] += fx * (1 - fy)
        kernel[y0 + 1, x0] += (1 - fx) * fy
        kernel[y0 + 1, x0 + 1] += fx * fy
    kernel /= kernel.sum()
    return cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)


def apply_sensor(img: np.ndarray, rng: np.random.Generator, options: SceneOptions) -> np.ndarray:
    """Blur (optical, then motion), noise, quantisation and JPEG of ``options`` applied to a
    radiance image in [0, 1]; returns uint8 (or uint16 with ``bit_depth`` 16)."""
    img = np.asarray(img, dtype=np.float32)
    if options.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(options.blur_px), borderType=cv2.BORDER_REFLECT)
    img = motion_blur(img, options.motion_px)
    if options.noise > 0:
        img = img + gaussian_noise(rng, img.shape, options.noise)
    img = np.maximum(img, np.float32(0.0))
    if options.bit_depth == 16:
        return np.round(np.minimum(img, np.float32(1.0)) * 65535.0).astype(np.uint16)
    out = cv2.convertScaleAbs(img, alpha=255.0)  # rounds and saturates at 255
    if options.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(options.jpeg_quality)])
        decoded = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if ok else None
        if decoded is None:
            raise RuntimeError("OpenCV could not JPEG-encode the rendered frame")
        out = decoded
    return out
