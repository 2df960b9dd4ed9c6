"""How a scene is rendered: :class:`SceneOptions` and the named option sets
(benchmark noise, noiseless truth checks). See docs/simulation.md.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from workbench.errors import UserError
from workbench.simulate.occlusion import Occluder


#: Beyond this blur every marker is a grey smudge (and the kernel would not fit in memory).
MAX_BLUR_PX = 100.0
#: 64 x 64 samples per pixel resolve edges to 1/4096 px, far below any effect we model.
MAX_SUPERSAMPLE = 64


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is rendered. Grey levels are fractions of full scale (0..1).

    supersample: samples per pixel side inside the marker box (anti-aliasing).
    blur_px: Gaussian optical blur sigma, px (0 = none).
    motion_px: linear motion blur, ``(dx, dy)`` px travelled by the image while the shutter is
        open (0, 0 = none; see :func:`workbench.simulate.sensor.motion_blur`).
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
    motion_px: tuple[float, float] = (0.0, 0.0)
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
        object.__setattr__(self, "motion_px", tuple(float(v) for v in self.motion_px))
        if len(self.motion_px) != 2 or not all(abs(v) <= MAX_BLUR_PX for v in self.motion_px):
            raise UserError(f"motion blur must be (dx, dy) px, each at most {MAX_BLUR_PX:g} (got {self.motion_px})")
        if int(self.supersample) != self.supersample or self.supersample < 1:
            raise UserError(f"--supersample must be a whole number >= 1 (got {self.supersample})")
        if not (self.blur_px >= 0 and self.noise >= 0 and self.lighting >= 0):
            raise UserError("--blur-px, --noise and lighting must be >= 0")
        if not (self.blur_px <= MAX_BLUR_PX and self.noise <= 1.0 and self.lighting <= 1.0):
            raise UserError(f"--blur-px must be at most {MAX_BLUR_PX:g} px and --noise and lighting at most 1 "
                            f"(got {self.blur_px:g}, {self.noise:g}, {self.lighting:g})")
        if self.supersample > MAX_SUPERSAMPLE:
            raise UserError(f"--supersample must be at most {MAX_SUPERSAMPLE} (got {self.supersample})")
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
