"""The one calibration verdict: GOOD | MARGINAL | REDO with its reasons, the poorly
determined parameters with their fixes, and which images to add.

Rules (every threshold a named constant below; docs/calibration.md lists them):

* **REDO** -- the camera file must not be trusted: reprojection RMS > 1 px, a focal
  length the views do not determine (sigma > 2 % of it, or more than 20 image widths:
  nearly fronto-parallel views), every view tilted < 10 degrees, the target points
  reaching < 25 % of the image, or a projection uncertainty > 1 px at the image centre.
* **MARGINAL** -- usable with care, and the reasons say what to improve: RMS > 0.5 px,
  halves of the views disagreeing by > 1 px where the views saw the target, no
  cross-validation (fewer than 6 views), projection uncertainty > 1 px in a corner,
  coverage < 70 % or an unreached image corner, fewer than 10 views, no view tilted
  20 degrees or more, or a poorly determined parameter.
* **GOOD** -- none of the above.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

REDO_RMS_PX = 1.0
REDO_FOCAL_SIGMA = 0.02  # relative
REDO_FOCAL_WIDTHS = 20.0
REDO_TILT_DEG = 10.0
REDO_COVERAGE = 0.25
REDO_CENTRE_UNCERTAINTY_PX = 1.0
MARGINAL_RMS_PX = 0.5
MARGINAL_CROSS_PX = 1.0
MARGINAL_CORNER_UNCERTAINTY_PX = 1.0
MARGINAL_COVERAGE = 0.7
MARGINAL_VIEWS = 10
MARGINAL_TILT_DEG = 20.0
#: a parameter is poorly determined when its sigma exceeds this share of its magnitude
#: (distortion), or (fx, fy, cx, cy) 1 % of the image width
POOR_RELATIVE_SIGMA = 0.5
POOR_PIXEL_SIGMA_WIDTHS = 0.01
#: ... and only when one sigma of it moves some pixel of the image by more than this
POOR_EFFECT_PX = 0.1

GOOD, MARGINAL, REDO = "GOOD", "MARGINAL", "REDO"
_CORNERS = ("top-left", "top-right", "bottom-left", "bottom-right")


@dataclass(frozen=True)
class Verdict:
    """``level`` is GOOD, MARGINAL or REDO; ``reasons`` say why in plain words."""

    level: str
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class PoorParameter:
    """A parameter whose sigma is comparable to its value, and the fix."""

    name: str
    value: float
    sigma: float
    fix: str

    def text(self) -> str:
        return f"{self.name} = {self.value:.4g} ± {self.sigma:.2g} is poorly determined: {self.fix}"


def _fix_for(name: str, fisheye: bool) -> str:
    if name == "k3":
        return "pass --fix-k3 (hold it at 0), or add views with the target in the image corners"
    if name in ("k4", "k5", "k6"):
        return ("add views with the target in the image corners" if fisheye
                else "drop --rational, or add views with the target in the image corners")
    if name in ("p1", "p2"):
        return "pass --zero-tangent, or add tilted views near the borders"
    if name in ("cx", "cy"):
        return "pass --fix-principal-point, or add views tilted 30-45 degrees"
    if name in ("fx", "fy", "f"):
        return "add views tilted 30-45 degrees at different distances"
    return "add views in the image corners and tilted views"


def _influence_px(result) -> dict[str, float]:
    """Per intrinsic, the largest pixel shift over the image per unit change (|d q / d p|)."""
    from workbench.calibration.diagnostics import _grid_pixels
    cam = result.camera
    _, _, px = _grid_pixels(cam.size)
    rays, valid = cam.unproject(px)
    if not valid.any():
        return {}
    _, _, J = cam.project_jacobians(rays[valid], np.zeros(3), np.zeros(3))
    mag = np.hypot(J[0::2], J[1::2]).max(axis=0)
    return dict(zip(cam.param_names(), mag.tolist()))


def poorly_determined(result) -> list[PoorParameter]:
    """Every free parameter whose sigma is comparable to its value (distortion: sigma over
    half its magnitude, and one sigma moving some pixel by more than 0.1 px) or large in
    pixels (fx fy cx cy), e.g. ``k3 = -4.2 ± 3.4``, with the fix."""
    values = result.camera.params()
    width = result.camera.width
    influence = _influence_px(result)
    out = []
    for name, sigma in result.std.items():
        v = values.get(name, 0.0)
        if name in ("fx", "fy", "cx", "cy"):
            poor = sigma > POOR_PIXEL_SIGMA_WIDTHS * width
        else:
            poor = sigma > POOR_RELATIVE_SIGMA * abs(v) and sigma * influence.get(name, np.inf) > POOR_EFFECT_PX
        if poor:
            out.append(PoorParameter(name, v, sigma, _fix_for(name, result.camera.is_fisheye)))
    return out


def _focal_reason(result) -> str | None:
    cam = result.camera
    rel = max(result.std.get("fx", 0.0) / cam.fx, result.std.get("fy", 0.0) / cam.fy)
    if not np.isfinite(rel) or max(cam.fx, cam.fy) > REDO_FOCAL_WIDTHS * max(cam.width, cam.height):
        return (f"the views do not determine the focal length (fx = {cam.fx:.6g} px for a {cam.width} px wide "
                "image): they are nearly fronto-parallel; take views tilted 30-45 degrees")
    if rel > REDO_FOCAL_SIGMA:
        return (f"the focal length is uncertain by {rel:.1%} (1 sigma): take views tilted 30-45 degrees at "
                "different distances")
    return None


def judge(result) -> Verdict:
    """The verdict of a :class:`workbench.calibration.CalibrationResult` (rules in the module doc)."""
    redo, marginal = _redo_reasons(result), _marginal_reasons(result)
    if redo:
        return Verdict(REDO, tuple(redo + marginal))
    if marginal:
        return Verdict(MARGINAL, tuple(marginal))
    cv = result.cross_validation
    return Verdict(GOOD, (f"RMS {result.fit.rms_px:.3f} px over {len(result.views)} views, coverage "
                          f"{result.coverage['fraction']:.0%}, halves agree within {cv['max_px']:.2f} px, "
                          f"projection uncertainty {result.uncertainty['centre_px']:.2f} px at the centre and "
                          f"{result.uncertainty['corners_px']:.2f} px in the corners",))


def _redo_reasons(r) -> list[str]:
    out = []
    if not r.fit.rms_px <= REDO_RMS_PX:
        out.append(f"reprojection RMS {r.fit.rms_px:.2f} px exceeds {REDO_RMS_PX} px: blur, a bent target or a "
                   "wrong target spec")
    focal = _focal_reason(r)
    if focal:
        out.append(focal)
    if r.tilt_deg.size and r.tilt_deg.max() < REDO_TILT_DEG:
        out.append(f"every view is frontal (largest tilt {r.tilt_deg.max():.0f} degrees): the focal length and "
                   "distortion cannot be separated")
    if r.coverage["fraction"] < REDO_COVERAGE:
        out.append(f"the target reached only {r.coverage['fraction']:.0%} of the image")
    centre = r.uncertainty.get("centre_px", np.nan)
    if np.isfinite(centre) and centre > REDO_CENTRE_UNCERTAINTY_PX:
        out.append(f"projection uncertainty {centre:.2f} px (1 sigma) even at the image centre")
    return out


def _marginal_reasons(r) -> list[str]:
    out = []
    if REDO_RMS_PX >= r.fit.rms_px > MARGINAL_RMS_PX:
        out.append(f"reprojection RMS {r.fit.rms_px:.2f} px is above {MARGINAL_RMS_PX} px")
    cv = r.cross_validation
    if cv is None:
        out.append("fewer than 6 views: the result cannot be cross-validated")
    elif not np.isfinite(cv["max_px"]):
        out.append("the two halves of the views share no observed part of the image: no cross-validation")
    elif not cv["max_px"] <= MARGINAL_CROSS_PX:
        out.append(f"two halves of the views disagree by up to {cv['max_px']:.2f} px where the target was seen")
    corners = r.uncertainty.get("corners_px", np.nan)
    if np.isfinite(corners) and corners > MARGINAL_CORNER_UNCERTAINTY_PX:
        out.append(f"projection uncertainty reaches {corners:.2f} px (1 sigma) in the image corners")
    if r.coverage["fraction"] < MARGINAL_COVERAGE:
        out.append(f"the target reached {r.coverage['fraction']:.0%} of the image (aim for 70 % or more)")
    missed = [k for k in _CORNERS if r.coverage["regions"][k] == 0]
    if missed:
        out.append("no target point in the " + ", ".join(missed) + " corner(s)")
    if len(r.views) < MARGINAL_VIEWS:
        out.append(f"only {len(r.views)} views (take 15-30)")
    if r.tilt_deg.size and REDO_TILT_DEG <= r.tilt_deg.max() < MARGINAL_TILT_DEG:
        out.append(f"no view is tilted {MARGINAL_TILT_DEG:.0f} degrees or more")
    out += [p.text() for p in poorly_determined(r)]
    return out


# ---- which images to add -----------------------------------------------------------
_ZONES = (("top-left", 0, 0), ("top", 0, 1), ("top-right", 0, 2), ("left", 1, 0), ("centre", 1, 1),
          ("right", 1, 2), ("bottom-left", 2, 0), ("bottom", 2, 1), ("bottom-right", 2, 2))


def _zone_scores(r) -> dict[str, tuple[float, float]]:
    """Per 3 x 3 zone of the image: (share of coverage cells reached, mean uncertainty px)."""
    hit = r.coverage["counts"] > 0
    unc = r.uncertainty["map_px"]
    out = {}
    for name, i, j in _ZONES:
        hr, hc = hit.shape
        cells = hit[i * hr // 3:(i + 1) * hr // 3 or None, j * hc // 3:(j + 1) * hc // 3 or None]
        ur, uc = unc.shape
        u = unc[i * ur // 3:(i + 1) * ur // 3, j * uc // 3:(j + 1) * uc // 3]
        out[name] = (float(cells.mean()) if cells.size else 0.0,
                     float(np.nanmean(u)) if np.any(np.isfinite(u)) else float("nan"))
    return out


def next_views(r) -> list[str]:
    """Where in the image and at what tilt the next views should be taken, in words,
    from the coverage and uncertainty maps and the views' tilts."""
    zones = _zone_scores(r)
    median_u = np.nanmedian([u for _, u in zones.values()])
    weak = [n for n, (c, u) in zones.items() if c < 0.5 or (np.isfinite(u) and u > max(1.5 * median_u, 0.3))]
    weak.sort(key=lambda n: (zones[n][0], -np.nan_to_num(zones[n][1])))
    out = []
    if weak:
        parts = [f"{n} ({zones[n][0]:.0%} covered, uncertainty {zones[n][1]:.2f} px)" for n in weak[:4]]
        out.append("Add 2-3 views with the target in each of: " + "; ".join(parts) + ".")
    missed = [k for k in _CORNERS if r.coverage["regions"][k] == 0 and k not in weak[:4]]
    if missed:
        out.append("Reach the image corner(s) " + ", ".join(missed) + " too: hold the target so that its "
                   "edge is in the corner (a CALTag board may be cut by the border).")
    tilts = r.tilt_deg
    if tilts.size:
        about_x, about_y = _tilt_axes(r)
        if about_y < 25:
            out.append(f"Tilt the target 30-45 degrees left and right (about the vertical axis): the largest such "
                       f"tilt is {about_y:.0f} degrees.")
        if about_x < 25:
            out.append(f"Tilt the target 30-45 degrees up and down (about the horizontal axis): the largest such "
                       f"tilt is {about_x:.0f} degrees.")
    if not out:
        out.append("No gap: the views already cover the image and the tilts a calibration needs.")
    return out


def _tilt_axes(r) -> tuple[float, float]:
    """The largest tilt (deg) of the target's normal away from the optical axis in the
    camera's y-z plane (about the horizontal axis) and x-z plane (about the vertical)."""
    ax, ay = [0.0], [0.0]
    for rv in r.fit.rvecs:
        n = cv2.Rodrigues(rv)[0][:, 2]
        n = n if n[2] < 0 else -n
        ax.append(np.degrees(np.arctan2(abs(n[1]), abs(n[2]))))
        ay.append(np.degrees(np.arctan2(abs(n[0]), abs(n[2]))))
    return float(max(ax)), float(max(ay))
