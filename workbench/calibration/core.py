"""Calibrate a camera from views of a target, with the diagnostics that say
whether to trust it. Entry points: :func:`detect_views`, :func:`calibrate_views`.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
import threading
from pathlib import Path

import numpy as np

from workbench.calibration import diagnostics as dg
from workbench.calibration.verdict import REDO, PoorParameter, Verdict, judge, next_views, poorly_determined
from workbench.calibration.fit import (MIN_POINTS_PER_VIEW, MIN_VIEWS, CalibrationOptions, Fit, View,
                                       fit_dropping_outliers, full_params)
from workbench.camera import CameraModel
from workbench.errors import UserError
from workbench.parallel import ProgressCallback, imap_ordered
from workbench.targets import Target, find_in_file, parse_target

Z95 = 1.959964


@dataclass
class CalibrationResult:
    """A calibration and its diagnostics. ``std`` / ``ci95`` cover the free
    parameters (px for fx fy cx cy, unitless for distortion), from ``covariance``: the
    white-noise covariance scaled by ``covariance_scale``, the measured ``design_effect`` (the
    views' cluster-robust check, :attr:`workbench.calibration.diagnostics.NormalBlocks.design_effect`)
    moved towards 1 when below it (:func:`workbench.calibration.diagnostics.shrunk_design_effect`);
    ``white_std`` the white-noise sigmas alone (what OpenCV's ``stdDeviationsIntrinsics`` reports)."""

    camera: CameraModel
    fit: Fit
    options: CalibrationOptions
    dropped: list[tuple[str, float]]  # (view name, its RMS px when dropped)
    missing: list[str]  # views in which the target was not found
    residuals_px: list[np.ndarray]
    std: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    covariance: np.ndarray  # full intrinsics, names in ``covariance_names``
    covariance_names: list[str]
    design_effect: float
    covariance_scale: float
    white_std: dict[str, float]
    cross_validation: dict | None
    uncertainty: dict
    coverage: dict
    tilt_deg: np.ndarray
    radial: dict
    recommendations: list[str] = field(default_factory=list)
    duplicates: list[tuple[str, str]] = field(default_factory=list)  # (copy, original) skipped
    verdict: Verdict = Verdict(REDO, ("not judged",))
    poorly_determined: list[PoorParameter] = field(default_factory=list)
    next_views: list[str] = field(default_factory=list)

    @property
    def views(self) -> list[View]:
        return self.fit.views

    def covariance_scale_text(self) -> str:
        """What the sigmas' scaling is, in words (the CLI's text output and the report)."""
        c, k = self.design_effect, self.covariance_scale
        moved = (f"; below 1 it is moved towards 1 as {len(self.views)} views' evidence allows"
                 if k != c else "")
        return (f"sigmas are {np.sqrt(k):.2f}x the white-noise ones: design effect {c:.2f} (1 for independent "
                f"corner errors, above 1 when each view's errors are correlated along the board{moved})")

    def redo_error(self, out: str | Path) -> UserError | None:
        """The error that stops a REDO calibration from writing camera file ``out``
        (None for GOOD and MARGINAL): the one rule of the CLI and the TUI."""
        if self.verdict.level != REDO:
            return None
        return UserError(f"calibration judged REDO ({'; '.join(self.verdict.reasons[:2])}); {out} was not "
                         "written (pass --allow-redo to write it anyway)")

    def summary(self) -> dict:
        """The ``workbench calibrate --json`` object."""
        cv = self.cross_validation
        return {
            "verdict": self.verdict.level,
            "reasons": list(self.verdict.reasons),
            "model": self.camera.model,
            "rms_px": self.fit.rms_px,
            "camera_matrix": self.camera.K.tolist(),
            "dist": self.camera.dist.tolist(),
            "std": dict(self.std),
            "white_noise_std": dict(self.white_std),
            "design_effect": self.design_effect,
            "covariance_scale": self.covariance_scale,
            "views_used": len(self.views),
            "views_dropped": [{"view": n, "rms_px": e} for n, e in self.dropped],
            "duplicates": [{"view": c, "copy_of": o} for c, o in self.duplicates],
            "cross_validation_px": {"max": cv["max_px"] if cv else None, "rms": cv["rms_px"] if cv else None},
            "coverage": self.coverage["fraction"],
            "projection_uncertainty_px": {"centre": self.uncertainty["centre_px"],
                                          "corners": self.uncertainty["corners_px"],
                                          "mean": self.uncertainty["mean_px"], "max": self.uncertainty["max_px"],
                                          "working_distance_mm": self.uncertainty["working_distance_mm"]},
            "poorly_determined": [{"name": p.name, "value": p.value, "sigma": p.sigma, "fix": p.fix}
                                  for p in self.poorly_determined],
            "recommendations": list(self.recommendations),
            "next_views": list(self.next_views),
        }


# ---- detection ------------------------------------------------------------------
def _file_digest(path: str) -> str:
    import hashlib
    try:
        return hashlib.sha1(Path(path).read_bytes()).hexdigest()
    except OSError:
        return path  # unreadable: find_in_file names it


def _same_points(a: View, b: View) -> bool:
    return a.image_px.shape == b.image_px.shape and bool(np.all(a.ids == b.ids)) \
        and float(np.abs(a.image_px - b.image_px).max()) < 1e-6


def detect_views(paths: list[str], target: Target, *, workers: int | None = None,
                 progress: ProgressCallback | None = None, cancel: threading.Event | None = None,
                 duplicates: list[tuple[str, str]] | None = None,
                 ) -> tuple[list[View], list[str], tuple[int, int]]:
    """Find the target in every image (both cores). Returns the views, the paths
    where it was not found (or had fewer than MIN_POINTS_PER_VIEW points) and
    the image size (width, height) px; mixed sizes are a :class:`UserError`,
    and so is ``cancel`` being set (the remaining images are not started).

    A copy of an earlier image (same file content, or the very same detected points)
    is not a new view: it is skipped and, when ``duplicates`` is a list, recorded there
    as ``(copy, original)``. A grid target found in no image is tried the other way
    round, and a match raises "did you mean ROWSxCOLS?"."""
    if not paths:
        raise UserError("no images given; pass the calibration photos, e.g. imgs/*.png")
    seen: dict[str, str] = {}
    unique, dups = [], []
    for p in paths:
        d = _file_digest(str(p))
        if d in seen:
            dups.append((str(p), seen[d]))
        else:
            seen[d] = str(p)
            unique.append(p)
    views: list[View] = []
    missing: list[str] = []
    size = None
    jobs = [(target, str(p)) for p in unique]
    for i, (path, (shape, pts)) in enumerate(zip(unique, imap_ordered(find_in_file, jobs, workers=workers,
                                                                       progress=progress))):
        if cancel is not None and cancel.is_set():
            raise UserError(f"calibration cancelled after {i} of {len(paths)} images; nothing was written")
        if size is None:
            size = shape
        elif shape != size:
            raise UserError(f"{path} is {shape[0]}x{shape[1]} px but {paths[0]} is {size[0]}x{size[1]}; "
                            "calibrate images from one camera at one resolution")
        if pts is None or len(pts) < MIN_POINTS_PER_VIEW:
            missing.append(str(path))
            continue
        view = View(str(path), pts.image_px, pts.object_mm, pts.ids)
        twin = next((v for v in views if _same_points(v, view)), None)
        if twin is not None:
            dups.append((str(path), twin.name))
        else:
            views.append(view)
    if not views:
        _suggest_swapped(target, missing)
    if duplicates is not None:
        duplicates.extend(dups)
    assert size is not None
    return views, missing, size


def _suggest_swapped(target: Target, missing: list[str]) -> None:
    """Raise "did you mean ROWSxCOLS?" when the grid, turned round, is in the images."""
    other = target.swapped()
    if other is None:
        return
    for path in missing[:3]:
        _, pts = find_in_file((other, path))
        if pts is not None:
            raise UserError(f"target {target.spec!r} is in none of the images, but a {other.cols}x{other.rows} grid "
                            f"is in {Path(path).name}: did you mean {other.cols}x{other.rows}? "
                            f"(use --target {other.spec}; sizes are COLSxROWS)")


# ---- calibration ----------------------------------------------------------------
def calibrate_images(paths: list[str], target: Target | str, options: CalibrationOptions | None = None, *,
                     workers: int | None = None, progress: ProgressCallback | None = None,
                     cancel: threading.Event | None = None) -> CalibrationResult:
    """:func:`detect_views` then :func:`calibrate_views`, as ``workbench calibrate``
    does; ``progress(done, total)`` counts the images, then the 4 calibration stages."""
    target = parse_target(target) if isinstance(target, str) else target
    n = len(paths)
    dups: list[tuple[str, str]] = []
    views, missing, size = detect_views(paths, target, workers=workers, cancel=cancel, duplicates=dups,
                                        progress=(lambda d, t: progress(d, n + 4)) if progress else None)
    stage = (lambda d, t: progress(n + d, n + t)) if progress else None
    return calibrate_views(views, size, options, target=target.spec, missing=missing, progress=stage,
                           duplicates=dups)


def calibrate_views(views: list[View], image_size: tuple[int, int], options: CalibrationOptions | None = None,
                    *, target: str = "", missing: list[str] | None = None,
                    progress: ProgressCallback | None = None,
                    duplicates: list[tuple[str, str]] | None = None) -> CalibrationResult:
    """Zhang calibration of ``views`` (image ``(width, height)`` px) with outlier
    views dropped (rule in :mod:`workbench.calibration.fit`) and all diagnostics.
    ``progress(done, total)`` is called after each of its 4 stages."""
    options = options or CalibrationOptions()
    missing = list(missing or [])
    duplicates = list(duplicates or [])
    if len(views) < MIN_VIEWS:
        found = f"only {len(views)} image(s) show the target" + (f" ({len(missing)} without it)" if missing else "")
        if duplicates:
            found += f"; {len(duplicates)} more are copies of these ({Path(duplicates[0][0]).name} = " \
                     f"{Path(duplicates[0][1]).name})"
        raise UserError(f"{found}; calibration needs at least {MIN_VIEWS}: add varied views of the whole target")
    tick = (lambda i: progress(i, 4)) if progress else (lambda i: None)
    tick(0)
    fit, dropped = fit_dropping_outliers(views, image_size, options)
    tick(1)
    blocks = dg.normal_blocks(fit, options)
    cov, names, _ = dg.covariance(fit, options, blocks)
    std, ci95 = _sigmas(fit, options, cov, names)
    white_std, _ = _sigmas(fit, options, dg.covariance(fit, options, blocks, white=True)[0], names)
    design, scale = blocks.design_effect, blocks.covariance_scale
    tick(2)
    cross = dg.cross_validate(fit.views, image_size, options)
    tick(3)
    res = dg.residuals(fit)
    cover = dg.coverage(fit.views, image_size, options.grid_cells)
    camera = _camera(fit, image_size, options, std, target, dropped, cross, cover, cov, names, design, scale)
    result = CalibrationResult(
        camera=camera, fit=fit, options=options, dropped=dropped, missing=missing, residuals_px=res, std=std,
        ci95=ci95, covariance=cov, covariance_names=names, design_effect=design, covariance_scale=scale,
        white_std=white_std,
        cross_validation=cross,
        uncertainty=dg.projection_uncertainty(fit, blocks, image_size, options.working_distance_mm),
        coverage=cover, tilt_deg=dg.tilt_deg(fit), radial=dg.radial_profile(fit, res), duplicates=duplicates)
    result.recommendations = recommendations(result)
    result.poorly_determined = poorly_determined(result)
    result.next_views = next_views(result)
    result.verdict = judge(result)
    result.camera = result.camera.with_(extra={**result.camera.extra, "verdict": result.verdict.level,
                                               "verdict_reasons": "; ".join(result.verdict.reasons)})
    tick(4)
    return result


def _sigmas(fit: Fit, options: CalibrationOptions, cov: np.ndarray, names: list[str]):
    """``(std, ci95)`` dicts over the free parameters."""
    sig = dict(zip(names, np.sqrt(np.clip(np.diag(cov), 0, None))))
    values = full_params(fit.K, fit.dist, fit.model)
    free = set(options.free_names()) | ({"fx", "fy"} if options.fix_aspect_ratio else set())
    std = {n: float(sig[n]) for n in names if n in free}
    ci95 = {n: (values[n] - Z95 * s, values[n] + Z95 * s) for n, s in std.items()}
    return std, ci95


def _camera(fit: Fit, size, options, std, target, dropped, cross, cover, cov, names, design, scale) -> CameraModel:
    extra = {"views_used": len(fit.views),
             "covariance_design_effect": float(scale),
             "design_effect": float(design),
             "view_names": " ".join(Path(v.name).name for v in fit.views),
             "views_dropped": " ".join(Path(n).name for n, _ in dropped),
             "working_distance_mm": float(options.working_distance_mm)}
    if cross:
        extra.update(cross_validation_max_px=cross["max_px"], cross_validation_rms_px=cross["rms_px"])
    extra["coverage"] = cover["fraction"]
    return CameraModel(int(size[0]), int(size[1]), fit.K, fit.dist, model=fit.model, rms_px=fit.rms_px,
                       per_view_rms_px=fit.per_view_rms_px, flags=options.flags(), std=std, target=target,
                       date=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"), extra=extra,
                       covariance=cov, covariance_names=tuple(names))


# ---- advice ---------------------------------------------------------------------
RMS_POOR_PX = 0.5
CROSS_POOR_PX = 1.0
UNCERTAINTY_POOR_PX = 0.5
COVERAGE_POOR = 0.7
REGION_POOR = 0.5
TILT_POOR_DEG = 20.0
FOCAL_SIGMA_POOR = 0.005  # relative
FEW_VIEWS = 10
DESIGN_EFFECT_POOR = 3.0  # sigmas over 1.7x the white-noise ones


def recommendations(r: CalibrationResult) -> list[str]:
    """Plain-words advice for every figure that is poor (empty list: all fine)."""
    return _view_advice(r) + _stability_advice(r) + _coverage_advice(r) + _model_advice(r) + _residual_advice(r)


def _view_advice(r: CalibrationResult) -> list[str]:
    out = [f"View {Path(name).name} was dropped (RMS {e:.2f} px, far above the others): check it for "
           "blur, a mis-detection or a bent target, and retake it." for name, e in r.dropped]
    for copy, original in r.duplicates:
        out.append(f"{Path(copy).name} is a copy of {Path(original).name} and was not used: a copy adds no "
                   "information; take a new view instead.")
    if r.missing:
        out.append(f"{len(r.missing)} image(s) did not show the target: "
                   + ", ".join(Path(m).name for m in r.missing[:8]) + (" ..." if len(r.missing) > 8 else "")
                   + ". Keep the whole target in focus and well lit.")
    if r.fit.rms_px > RMS_POOR_PX:
        out.append(f"Reprojection RMS {r.fit.rms_px:.2f} px is high: check focus, motion blur, "
                   "target flatness and that the target spec matches the print.")
    worst = int(np.argmax(r.fit.per_view_rms_px))
    med = float(np.median(r.fit.per_view_rms_px))
    if r.fit.per_view_rms_px[worst] > max(2 * med, 0.3):
        out.append(f"Remove view {Path(r.views[worst].name).name} (RMS {r.fit.per_view_rms_px[worst]:.2f} px "
                   f"vs a median of {med:.2f} px) and recalibrate.")
    if len(r.views) < FEW_VIEWS:
        out.append(f"Only {len(r.views)} views were used: take 15-30 from different positions and angles.")
    return out


def _stability_advice(r: CalibrationResult) -> list[str]:
    out = []
    cv = r.cross_validation
    if cv is None:
        out.append("Too few views to cross-validate (needs 6): add views to check the result is stable.")
    elif not np.isfinite(cv["max_px"]):
        out.append("The two halves of the views share no observed part of the image, so they cannot be "
                   "compared: spread the views over the whole image.")
    elif not cv["max_px"] <= CROSS_POOR_PX:
        out.append(f"Two halves of the views disagree by up to {cv['max_px']:.2f} px (RMS {cv['rms_px']:.2f} px): "
                   "add more views, especially tilted ones and ones reaching the image borders.")
    if r.tilt_deg.size and r.tilt_deg.max() < TILT_POOR_DEG:
        out.append(f"All views are nearly frontal (max tilt {r.tilt_deg.max():.0f} deg): add views tilted "
                   "30-45 deg left/right and up/down; they fix the focal length.")
    f_rel = max(r.std.get("fx", 0) / r.camera.fx, r.std.get("fy", 0) / r.camera.fy)
    if f_rel > FOCAL_SIGMA_POOR:
        out.append(f"Focal length sigma is {f_rel:.1%}: add tilted views at different distances.")
    if r.uncertainty["max_px"] > UNCERTAINTY_POOR_PX:
        out.append(f"Projection uncertainty reaches {r.uncertainty['max_px']:.2f} px (1 sigma) somewhere in the "
                   "image: add views where the uncertainty map is brightest.")
    return out


def _coverage_advice(r: CalibrationResult) -> list[str]:
    regions = r.coverage["regions"]
    out = [f"Cover the {side} border: only {regions[side]:.0%} of its cells saw a target point."
           for side in ("left", "right", "top", "bottom") if regions[side] < REGION_POOR]
    corners = [k for k in ("top-left", "top-right", "bottom-left", "bottom-right") if regions[k] == 0]
    if corners:
        out.append("No points reached the " + ", ".join(corners) + " corner(s): place the target there too.")
    if r.coverage["fraction"] < COVERAGE_POOR:
        out.append(f"The target points reached only {r.coverage['fraction']:.0%} of the image: "
                   "move it over the whole frame, borders and corners included.")
    return out


def _residual_advice(r: CalibrationResult) -> list[str]:
    c = r.design_effect
    if not c > DESIGN_EFFECT_POOR:
        return []
    return [f"Design effect {c:.1f}: each view's residuals are correlated along the board (blur, a lens the "
            "model does not fit, a target that is not flat, or a corner detector biased on this target's print), "
            f"so sigmas that assume independent points would be {np.sqrt(c):.1f}x too small; the sigmas shown are "
            "already scaled by it. Look for a pattern in the residual plots of the calibration report (--report): refocus or "
            "use a faster shutter, check the target lies flat, try --rational if they grow to the corners, then "
            "recalibrate; sharp views of a flat target that keep it high point to the detector, and the scaled "
            "sigmas stay the honest ones."]


def _model_advice(r: CalibrationResult) -> list[str]:
    prof = r.radial["mean_px"]
    inner, outer = np.nanmean(prof[: len(prof) // 2]), np.nanmean(prof[-2:])
    if not r.options.rational and np.isfinite(outer) and outer > 2 * inner and outer > 0.3:
        return [f"Residuals grow toward the image corners ({outer:.2f} px vs {inner:.2f} px near the centre): "
                "the lens may need the rational model (--rational)."]
    return []
