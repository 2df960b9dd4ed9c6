"""The corner pose's depth bias on small squares, as an allowance in its corners term.

Below ~12 px per square (~13 px on a tilted board) the saddle fits of the board's outer points are pulled inward (the
half-square border bars and the blur enter their fit windows; 0.02 px at 11.6 px squares,
0.11 px at 8.8 px on the detector benchmark's renders), so the corner pose reads the board
slightly too small, i.e. too far: +8 mm at 12.5 m, +65 mm at 16.5 m for the 228 mm marker on the
paper camera (docs/benchmarks.md, "Range a track holds"). The whole-marker refinement, which fits
the pattern rather than the saddles, does not have it (0-3 mm at 16.5 m); a pose that was not
refined (``refine="off"``, the live view, or a refinement that did not converge) carries it as a
relative scale uncertainty of the board centre along its line of sight:

    s      = sqrt(median row step * median column step), px   (the image size of one square)
    sigma_s = SCALE_PER_UNIT * (SMALL_SQUARE_PX / s - 1)       for s < SMALL_SQUARE_PX, else 0
    Sigma  += sigma_s^2 * c c^T  on the translation block       (c: board centre, camera frame)

so depth gets ``sigma_s * depth``. The constants cover the measured bias at about 1 sigma
(allowance / measured relative depth bias, pitch 0: 0.14 / 0.05 % at 11.6 px squares, 0.58 / 0.40 %
at 8.8 px, 1.03 / 0.91 % at 7.0 px, 1.44 / 1.57 % at 5.9 px; pitch 45: 0.08 / 0.05 % at 10 m,
0.40 / 0.15 % at 12.5 m, 0.66 / 0.32 % at 14.5 m).
"""

from __future__ import annotations

import numpy as np

from workbench.pose.estimate import PoseEstimate, propagate_sigma, set_sigma_term

#: Squares smaller than this (px, the geometric mean of the two directions) bias the corner pose.
SMALL_SQUARE_PX = 13.0
#: Relative depth bias per unit of ``SMALL_SQUARE_PX / s - 1`` (fitted, see the module doc).
SCALE_PER_UNIT = 0.012


def square_px(rows, cols, image_px) -> float:
    """Image size of one square (px): the geometric mean of the median distance between points
    one column apart in a row and one row apart in a column. NaN without such neighbours."""
    rows, cols = np.asarray(rows, int), np.asarray(cols, int)
    px = np.asarray(image_px, float).reshape(-1, 2)
    where = {(int(r), int(c)): i for i, (r, c) in enumerate(zip(rows, cols))}
    steps: list[list[float]] = [[], []]
    for (r, c), i in where.items():
        for k, other in enumerate(((r, c + 1), (r + 1, c))):
            j = where.get(other)
            if j is not None:
                steps[k].append(float(np.hypot(*(px[j] - px[i]))))
    if not steps[0] or not steps[1]:
        return float("nan")
    return float(np.sqrt(np.median(steps[0]) * np.median(steps[1])))


def scale_sigma(square: float) -> float:
    """Relative 1-sigma scale (depth) allowance of a corner pose whose squares are ``square`` px."""
    if not np.isfinite(square) or square >= SMALL_SQUARE_PX:
        return 0.0
    return SCALE_PER_UNIT * (SMALL_SQUARE_PX / max(square, 1.0) - 1.0)


def add_small_square_allowance(pose: PoseEstimate, square: float, centre3, R_ref) -> float:
    """Add the allowance for squares of ``square`` px to ``pose``'s corners term (sigmas, total,
    ``cov6``) in place; returns the relative scale sigma added (0: none)."""
    rel = scale_sigma(square)
    if rel <= 0 or not pose.ok:
        return 0.0
    c = np.asarray(pose.centre_cam_mm, float)
    add = np.zeros((6, 6))
    add[3:, 3:] = rel ** 2 * np.outer(c, c)
    x = np.concatenate([pose.rvec, pose.t_mm])
    extra = propagate_sigma(x, add, np.asarray(centre3, float), R_ref)
    corner = pose.sigma_terms["corners"]
    set_sigma_term(pose, "corners", {k: float(np.hypot(corner[k], extra[k])) for k in corner})
    if "corners" in pose.cov6_terms:
        pose.cov6_terms["corners"] = pose.cov6_terms["corners"] + add
    pose.cov6 = pose.cov6 + add
    return rel
