"""Random occluders that hide a chosen fraction of a printed pattern.

All shapes are board-frame :class:`workbench.simulate.scene.Occluder` s (mm on
the board plane). Coverage is the fraction of the printed extent
(``layout.extent_mm()``) inside any occluder, measured on a dense grid.
"""

from __future__ import annotations

import numpy as np

from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.simulate.scene import Occluder

_GRID = 128  # coverage grid points per side


def pattern_coverage(layout: Layout, occluders) -> float:
    """Fraction (0..1) of the printed extent covered by the board-frame occluders."""
    x0, y0, x1, y1 = layout.extent_mm()
    xs = x0 + (np.arange(_GRID) + 0.5) / _GRID * (x1 - x0)
    ys = y0 + (np.arange(_GRID) + 0.5) / _GRID * (y1 - y0)
    gx, gy = np.meshgrid(xs, ys)
    covered = np.zeros(gx.shape, dtype=bool)
    for occ in occluders:
        if occ.frame == "board":
            covered |= occ.contains(gx, gy)
    return float(covered.mean())


def _check_fraction(fraction: float) -> None:
    if not 0.0 < fraction < 0.95:
        raise UserError(f"--occlude-fraction (the occluded share of the pattern) must be between 0 and 0.95 (got {fraction})")


def _solve_scale(make, layout: Layout, fraction: float, hi: float) -> list[Occluder]:
    """Bisect the scale of ``make(scale)`` until it covers ``fraction``."""
    lo = 0.0
    for _ in range(18):
        mid = (lo + hi) / 2
        if pattern_coverage(layout, make(mid)) < fraction:
            lo = mid
        else:
            hi = mid
    return make(hi)


def random_blobs(layout: Layout, fraction: float, seed: int = 0, count: int | None = None,
                 colour: float | None = None) -> list[Occluder]:
    """2-5 irregular blobs (star-shaped polygons) at random places, scaled together
    so that they cover ``fraction`` of the printed extent (within ~0.5 %)."""
    _check_fraction(fraction)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = layout.extent_mm()
    k = int(count or rng.integers(2, 6))
    centres = np.column_stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)])
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    radii = rng.uniform(0.6, 1.0, (k, 24))
    radii = (radii + np.roll(radii, 1, axis=1) + np.roll(radii, -1, axis=1)) / 3  # smooth outline
    greys = rng.uniform(0.1, 0.7, k) if colour is None else np.full(k, colour)
    size = max(x1 - x0, y1 - y0)

    def make(scale):
        return [Occluder.polygon(c + scale * np.column_stack([r * np.cos(angles), r * np.sin(angles)]),
                                 colour=float(g)) for c, r, g in zip(centres, radii, greys)]
    return _solve_scale(make, layout, fraction, 2 * size)


def random_bar(layout: Layout, fraction: float, seed: int = 0, colour: float | None = None) -> list[Occluder]:
    """One straight bar (a boom, a pole) across the pattern at a random angle near
    the centre, its width chosen so that it covers ``fraction`` of the printed extent."""
    _check_fraction(fraction)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = layout.extent_mm()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2]) + rng.uniform(-0.2, 0.2, 2) * (x1 - x0, y1 - y0)
    a = rng.uniform(0, np.pi)
    half = 0.8 * np.hypot(x1 - x0, y1 - y0) * np.array([np.cos(a), np.sin(a)])  # just past the extent
    grey = float(rng.uniform(0.1, 0.7) if colour is None else colour)

    def make(width):
        return [Occluder.bar(centre - half, centre + half, max(width, 1e-6), colour=grey)]
    return _solve_scale(make, layout, fraction, 2 * np.hypot(x1 - x0, y1 - y0))
