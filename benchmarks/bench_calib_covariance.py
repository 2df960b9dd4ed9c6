"""Which calibration covariance is honest on yard renders: white-noise, cluster-robust (CR2
sandwich, views as clusters), the white shape scaled by the design effect c, the per-direction
larger of white and sandwich, c floored at 1, and c below 1 shrunk towards 1 as if the white value
were worth 3, 6 or 10 views (``calibrate`` writes the 3-view one, ``dg.shrunk_design_effect``).

Per view count, ``--calibrations`` yard calibrations (``workbench.study.yard.calibrate_yard``, the
paper camera, the 228 mm marker, the detector benchmark's noise; seeds as bench_budget.py: 7000+k
for 10 views, 100*N+k otherwise) are each given the four covariances; printed: the design effect
c, the fx z-score std (error / sigma) and, as bench_budget.py's Monte Carlo, the std of the pose bias
of exact projections posed with each camera over calibrations / RMS camera-term sigma ("std") and
the std of each calibration's own z-score ("z"), min-max over the five cases (the frontal 7.5 m
case left out). Honest = both within 25 % of 1.

``--setup wide`` repeats it on a second camera and marker (:data:`SETUPS`): a 1920 x 1080 camera
of 1400 px focal length with a wide lens's barrel distortion (k1 -0.31) and a 5 x 5 marker of
60 mm squares (300 mm), its cases at depths where the marker is as many pixels wide as the
paper's 228 mm one at 2, 4.5 and 7.5 m.

    nice .venv/bin/python benchmarks/bench_calib_covariance.py [--views 6 10 20] [--calibrations 50] [--setup wide]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import datetime as dt  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_budget as bb  # noqa: E402

from workbench.calibration import diagnostics as dg  # noqa: E402
from workbench.calibration.fit import CalibrationOptions  # noqa: E402
from dataclasses import dataclass  # noqa: E402

from workbench.camera import CameraModel, from_values, paper_camera  # noqa: E402
from workbench.caltag.layout import Layout, create_layout  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.study.yard import calibrate_yard  # noqa: E402

#: views' worth of weight the white value c = 1 is given against a design effect below 1, per shrunk rule
PRIOR_VIEWS = (3.0, 6.0, 10.0)
RULES = ("white", "cluster (CR2)", "design effect x white", "max(white, CR2)", "max(c, 1) x white",
         *(f"c<1 shrunk, {v:g} views" for v in PRIOR_VIEWS))


@dataclass(frozen=True)
class Setup:
    """A true camera, the marker (also the yard board) and the Monte Carlo's depths."""

    camera: CameraModel
    layout: Layout
    depths_mm: tuple[float, ...]


def _wide_setup() -> Setup:
    cam = from_values(1400.0, 1400.0, 955.3, 541.7, 1920, 1080, k1=-0.31, k2=0.11, p1=0.0006, p2=-0.0004,
                      k3=-0.018, target="bench_calib_covariance wide setup")
    layout = create_layout(5, 5, 60.0)
    # the marker as many pixels wide as the paper's 228 mm one at 2, 4.5, 7.5 m (362, 161, 96 px)
    paper_px = [228.0 * paper_camera().fx / d for d in bb.MC_DEPTHS_MM]
    return Setup(cam, layout, tuple(round(300.0 * cam.fx / w / 100) * 100.0 for w in paper_px))


SETUPS = {"paper": lambda: Setup(paper_camera(), bb.LAYOUT, bb.MC_DEPTHS_MM), "wide": _wide_setup}


def covariances(b: dg.NormalBlocks) -> dict[str, np.ndarray]:
    """The four candidate free-parameter covariances of one calibration."""
    W, Z = dg.white_covariance(b), dg.cluster_covariance(b)
    L = np.linalg.cholesky(W)
    Li = np.linalg.inv(L)
    lam, V = np.linalg.eigh(Li @ Z @ Li.T)
    c, n_views = b.design_effect, len(b.B)
    out = {"white": W, "cluster (CR2)": Z, "design effect x white": c * W,
           "max(white, CR2)": L @ (V @ np.diag(np.maximum(lam, 1.0)) @ V.T) @ L.T, "max(c, 1) x white": max(c, 1.0) * W}
    for v in PRIOR_VIEWS:
        out[f"c<1 shrunk, {v:g} views"] = dg.shrunk_design_effect(c, n_views, v) * W
    return out


def run(n_views: int, calibrations: int, setup: Setup) -> None:
    truth = setup.camera
    options = CalibrationOptions()
    biases: dict[str, list] = {r: [] for r in RULES}
    fx_z: dict[str, list] = {r: [] for r in RULES}
    design = []
    base = 7000 if n_views == 10 else 100 * n_views
    for k in range(calibrations):
        cal = calibrate_yard(truth, setup.layout, n_views, seed=base + k, options=BENCHMARK_OPTIONS, workers=1)
        b = dg.normal_blocks(cal.fit, options)
        design.append(b.design_effect)
        M, names = dg._free_to_full(cal.fit, options)
        for rule, cov in covariances(b).items():
            full = M @ cov @ M.T
            posed = cal.camera.with_(covariance=full, covariance_names=tuple(names))
            biases[rule].append(bb._exact_points_bias(posed, truth, setup.layout, setup.depths_mm))
            fx_z[rule].append((cal.camera.fx - truth.fx) / np.sqrt(full[0, 0]))
    cases = bb.case_names(setup.depths_mm)
    keep = [i for i, c in enumerate(cases) if c != cases[-2]]   # the far frontal case: planar ambiguity
    print(f"{n_views} views, {calibrations} calibrations: design effect median {np.median(design):.2f} "
          f"({min(design):.2f}-{max(design):.2f})")
    for rule in RULES:
        spread = bb._spread(biases[rule])
        cells = "  ".join(f"{q}: std {min(v['std'][i] for i in keep):.2f}-{max(v['std'][i] for i in keep):.2f} "
                          f"z {min(v['z'][i] for i in keep):.2f}-{max(v['z'][i] for i in keep):.2f}"
                          for q, v in spread.items())
        print(f"  {rule:<24} fx z std {np.std(fx_z[rule]):.2f} | {cells}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, nargs="+", default=[6, 10, 20])
    ap.add_argument("--calibrations", type=int, default=50)
    ap.add_argument("--setup", choices=tuple(SETUPS), default="paper", help="true camera and marker")
    args = ap.parse_args()
    print(f"# bench_calib_covariance {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    t0 = time.monotonic()
    setup = SETUPS[args.setup]()
    print(f"setup {args.setup}: {setup.camera.width}x{setup.camera.height} px, fx {setup.camera.fx:g} px, marker "
          f"{setup.layout.rows}x{setup.layout.cols} x {setup.layout.square_mm:g} mm; cases "
          + ", ".join(bb.case_names(setup.depths_mm)), flush=True)
    for n in args.views:
        run(n, args.calibrations, setup)
    print(f"total {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
