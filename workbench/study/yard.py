"""A yard calibration by simulation: render a calibration set through the true camera, find the
board with the workbench detector and calibrate, as a yard user would with N photos.

Used to validate the error budget (benchmarks/bench_budget.py, tests/test_budget_renders.py)
and by ``simulate session --calibrate-views N`` so that a simulated session is posed with an
*estimated* camera, whose calibration covariance is the camera term of every sigma.
Views: :func:`workbench.simulate.calibration_set.plan_views` (the ``simulate calibration-set``
plan: the board centre visits the image centre, borders and corners, some views cut by the image
edge, tilted 15-45 degrees); view ``i`` is rendered with noise seed ``noise_seed * 1000 + i``
(poses from ``seed``), in memory.
"""

from __future__ import annotations

from dataclasses import dataclass

from workbench.calibration.core import CalibrationResult, calibrate_views
from workbench.calibration.fit import MIN_POINTS_PER_VIEW, CalibrationOptions, View
from workbench.camera import CameraModel
from workbench.caltag.layout import Layout
from workbench.errors import UserError
from workbench.parallel import ProgressCallback, imap_ordered
from workbench.simulate.calibration_set import PlannedView, plan_views
from workbench.simulate.options import SceneOptions
from workbench.simulate.scene import render_scene
from workbench.targets.spec import Target


@dataclass(frozen=True)
class _ViewJob:
    index: int
    layout: Layout
    camera: CameraModel
    view: PlannedView
    options: SceneOptions
    seed: int


def _render_and_find(job: _ViewJob) -> View | None:
    render = render_scene(job.layout, job.camera, job.view.R, job.view.t, job.options, job.seed)
    found = Target(f"caltag:yard-board-{job.index}", "caltag", layout=job.layout).find(render.image)
    if found is None or len(found) < MIN_POINTS_PER_VIEW:
        return None
    return View(f"yard_{job.index:03d}.png", found.image_px, found.object_mm, found.ids)


def calibrate_yard(true_camera: CameraModel, layout: Layout, n_views: int, seed: int = 0, *,
                   noise_seed: int | None = None, options: SceneOptions | None = None,
                   calibration: CalibrationOptions | None = None, workers: int | None = None,
                   progress: ProgressCallback | None = None) -> CalibrationResult:
    """Render ``n_views`` yard views of ``layout`` through ``true_camera``, find the board in each
    with the CALTag detector and calibrate (default options, outlier views dropped as
    ``workbench calibrate`` does). Poses from ``seed``, image noise from ``noise_seed`` (default
    ``seed``): the same views with fresh noise are a Monte Carlo over calibrations. The result's
    camera carries the calibration covariance."""
    if not 3 <= int(n_views) <= 500:
        raise UserError(f"--calibrate-views must be 3 to 500 (got {n_views}); a good session has 15-30")
    views = plan_views(true_camera, layout, n_views, seed)
    opts = options or SceneOptions()
    base = (seed if noise_seed is None else noise_seed) * 1000
    jobs = [_ViewJob(i, layout, true_camera, v, opts, base + i) for i, v in enumerate(views)]
    found = list(imap_ordered(_render_and_find, jobs, workers=workers, progress=progress))
    usable = [v for v in found if v is not None]
    missing = [f"yard_{i:03d}.png" for i, v in enumerate(found) if v is None]
    return calibrate_views(usable, true_camera.size, calibration, target=f"simulated yard board "
                           f"{layout.rows}x{layout.cols} {layout.square_mm:g} mm", missing=missing)
