"""Why the camera term over-covers frontal yaw: the propagation separated from the covariance.

For ``--calibrations`` yard calibrations of ``--views`` views (``calibrate_yard``, seeds as
bench_budget.py's Monte Carlo: 7000 + k at 10 views, 100 N + k otherwise), the yaw of exact
projections (true camera) posed with the estimated camera, at the Monte Carlo's cases; per case:

* ``actual``: std over calibrations of the yaw bias (the Monte Carlo's numerator);
* ``linear``: std of ``g . dtheta`` with ``dtheta`` = estimated - true intrinsics and ``g`` = d yaw /
  d intrinsics through the re-solved pose (the code's ``camera_covariance`` sensitivity): equal to
  ``actual`` when the propagation's Jacobian and linearisation are right;
* ``by group``: the actual yaw bias when only cx, only fx fy cy, or only the distortion is moved
  to its estimate (the pose re-solved), std over calibrations;
* ``sigma``: RMS over calibrations of the predicted camera-term sigma: the full covariance (as
  the code), its diagonal only, and the K (fx fy cx cy) and distortion blocks alone;
* ``per-view``: the same with the per-view heteroscedastic covariance ``S^-1 (sum_v s_v^2 A_v) S^-1``
  (``s_v^2`` view v's own residual variance, ``A_v`` its pose-reduced normal matrix; the white
  covariance if every view had the pooled ``sigma^2``) scaled by the same k: does the noise differing
  between views explain a direction-dependent design effect?
* ``emp``: ``sqrt(g C g^T)`` with C the empirical covariance of ``dtheta`` over the calibrations and
  g the mean sensitivity, against ``sqrt(g Sigma g^T)`` with the mean predicted Sigma; and the
  z-score std of each intrinsic (error / its sigma) and the Mahalanobis mean ``dtheta^T Sigma^-1
  dtheta / P`` (1 for an honest covariance).

    nice .venv/bin/python benchmarks/bench_yaw_camera_term.py [--views 10] [--calibrations 30]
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
from workbench.camera import CameraModel, paper_camera  # noqa: E402
from workbench.pose.angles import pose_looking_at_centre  # noqa: E402
from workbench.pose.estimate import derived_jacobian, estimate_pose, parameter_sensitivity  # noqa: E402
from workbench.simulate.options import BENCHMARK_OPTIONS  # noqa: E402
from workbench.study.yard import calibrate_yard  # noqa: E402

CASES = [(d, p) for d in (2000.0, 4500.0, 7500.0) for p in (0.0, 30.0) if (d, p) != (7500.0, 0.0)]
GROUPS = {"cx": ("cx",), "fx fy cy": ("fx", "fy", "cy"), "distortion": ("k1", "k2", "p1", "p2", "k3")}
YAW = 2    # row of derived_jacobian: roll, pitch, yaw


def _with_params(cam: CameraModel, values: dict) -> CameraModel:
    """``cam`` with some named intrinsics replaced."""
    K = cam.K.copy()
    for i, (r, c) in enumerate(((0, 0), (1, 1), (0, 2), (1, 2))):
        name = ("fx", "fy", "cx", "cy")[i]
        if name in values:
            K[r, c] = values[name]
    names = cam.dist_names()
    dist = np.array([values.get(n, v) for n, v in zip(names, cam.dist)])
    return cam.with_(K=K, dist=dist)


def _yaw(cam: CameraModel, px: np.ndarray):
    layout = bb.LAYOUT
    return estimate_pose(layout.points_mm(), px, cam, centre_mm=layout.centre_mm())


def per_view_covariance(cal) -> np.ndarray:
    """Full-parameter covariance ``k S^-1 (sum_v s_v^2 A_v) S^-1`` (heteroscedastic by view), P x P."""
    M, _ = dg._free_to_full(cal.fit, cal.options)
    cam = cal.fit.camera
    S = np.zeros((M.shape[1], M.shape[1]))
    meat = np.zeros_like(S)
    for v, r, t in zip(cal.fit.views, cal.fit.rvecs, cal.fit.tvecs):
        px, Jv, Ja = cam.project_jacobians(v.object_mm, r, t)
        Ji = Ja @ M
        Q = Ji - Jv @ np.linalg.solve(Jv.T @ Jv, Jv.T @ Ji)
        res = (v.image_px - px).ravel()
        A = Q.T @ Q
        S += A
        meat += float(res @ res) / max(res.size - 6 - M.shape[1] / len(cal.fit.views), 1.0) * A
    Si = np.linalg.pinv(S)
    k = dg.shrunk_design_effect(cal.design_effect, len(cal.fit.views))
    return M @ (k * Si @ meat @ Si) @ M.T


def one_calibration(truth: CameraModel, est: CameraModel) -> dict:
    """Per case: actual yaw bias, g (d yaw / d theta), the bias per parameter group."""
    names = est.param_names()
    theta_t = np.array([truth.params()[n] for n in names])
    theta_e = np.array([est.params()[n] for n in names])
    obj = bb.LAYOUT.points_3d_mm()
    centre3 = np.array([*bb.LAYOUT.centre_mm(), 0.0])
    out = {"dtheta": theta_e - theta_t, "Sigma": est.intrinsics_covariance(), "cases": []}
    for depth, pitch in CASES:
        R, t = pose_looking_at_centre(bb.LAYOUT.centre_mm(), depth, 0.0, pitch, 0.0)
        px = truth.project(obj, R, t)
        p = _yaw(est, px)
        x = np.concatenate([p.rvec, p.t_mm])
        A = parameter_sensitivity(x, obj, est, est.project_jacobians(obj, x[:3], x[3:])[2])
        g = derived_jacobian(x, centre3)[YAW] @ A
        yaw0 = _yaw(truth, px).yaw_deg          # the truth's own yaw in this convention (0 up to solver tolerance)
        groups = {}
        for gname, members in GROUPS.items():
            moved = _with_params(truth, {n: est.params()[n] for n in members if n in names})
            groups[gname] = _yaw(moved, px).yaw_deg - yaw0
        out["cases"].append({"bias": p.yaw_deg - yaw0, "g": g, "sigma_code": p.sigma_terms["camera"]["yaw_deg"],
                             "groups": groups})
    return out


def _block_sigma(g, S, idx) -> float:
    gi = g[idx]
    return float(np.sqrt(max(gi @ S[np.ix_(idx, idx)] @ gi, 0.0)))


def report(rows: list[dict], names: tuple[str, ...]) -> None:
    P = len(names)
    D = np.array([r["dtheta"] for r in rows])
    S = np.array([r["Sigma"] for r in rows])
    free = [i for i in range(P) if np.mean(S[:, i, i]) > 0]
    sd = np.sqrt(np.array([[s[i, i] for i in free] for s in S]))
    z = D[:, free] / sd
    print("  intrinsic z-score std (error / own sigma): "
          + "  ".join(f"{names[i]} {np.std(z[:, j]):.2f}" for j, i in enumerate(free)))
    sdv = np.sqrt(np.array([[r["Sigma_view"][i, i] for i in free] for r in rows]))
    print("  the same with the per-view covariance:          "
          + "  ".join(f"{names[i]} {np.std(D[:, i] / sdv[:, j]):.2f}" for j, i in enumerate(free)))
    maha = [d[free] @ np.linalg.solve(s[np.ix_(free, free)], d[free]) / len(free) for d, s in zip(D, S)]
    print(f"  Mahalanobis dtheta^T Sigma^-1 dtheta / {len(free)}: mean {np.mean(maha):.2f} (1 = honest)")
    K_idx = [i for i in free if names[i] in ("fx", "fy", "cx", "cy")]
    d_idx = [i for i in free if i not in K_idx]
    cx = [names.index("cx")]
    C_emp = np.cov(D.T)
    S_mean = S.mean(axis=0)
    print(f"  {'case':<14} {'actual':>7} {'linear':>7} {'lin/act':>7} | {'by group: cx':>12} {'fx fy cy':>8} "
          f"{'dist':>7} | {'sigma full':>10} {'code':>6} {'diag':>6} {'cx':>6} {'K':>6} {'dist':>6} | "
          f"{'act/full':>8} {'own z':>6} {'with c':>6} {'per-view':>8} | {'emp':>6} {'Sig':>6}")
    for c, (depth, pitch) in enumerate(CASES):
        b = np.array([r["cases"][c]["bias"] for r in rows])
        G = np.array([r["cases"][c]["g"] for r in rows])
        lin = np.einsum("ij,ij->i", G, D)
        full = np.array([_block_sigma(g, s, free) for g, s in zip(G, S)])
        code = np.array([r["cases"][c]["sigma_code"] for r in rows])
        diag = np.array([np.sqrt(sum(g[i] ** 2 * s[i, i] for i in free)) for g, s in zip(G, S)])
        cxs = np.array([_block_sigma(g, s, cx) for g, s in zip(G, S)])
        Ks = np.array([_block_sigma(g, s, K_idx) for g, s in zip(G, S)])
        ds = np.array([_block_sigma(g, s, d_idx) for g, s in zip(G, S)])
        pv = np.array([_block_sigma(g, r["Sigma_view"], free) for g, r in zip(G, rows)])
        full_c = full * np.sqrt([r["c_over_k"] for r in rows])
        grp = {k: np.std([r["cases"][c]["groups"][k] for r in rows]) for k in GROUPS}
        rms = lambda v: float(np.sqrt(np.mean(v ** 2)))  # noqa: E731
        gm = G.mean(axis=0)
        emp, sig = np.sqrt(gm[free] @ C_emp[np.ix_(free, free)] @ gm[free]), np.sqrt(gm[free] @ S_mean[np.ix_(free, free)] @ gm[free])
        print(f"  {depth / 1000:g} m pitch {pitch:<3g} {np.std(b):7.4f} {np.std(lin):7.4f} {np.std(lin) / np.std(b):7.2f} | "
              f"{grp['cx']:12.4f} {grp['fx fy cy']:8.4f} {grp['distortion']:7.4f} | {rms(full):10.4f} {rms(code):6.4f} "
              f"{rms(diag):6.4f} {rms(cxs):6.4f} {rms(Ks):6.4f} {rms(ds):6.4f} | {np.std(b) / rms(full):8.2f} "
              f"{np.std(b / full):6.2f} {np.std(b) / rms(full_c):6.2f} {np.std(b) / rms(pv):8.2f} | {emp:6.4f} {sig:6.4f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--calibrations", type=int, default=30)
    ap.add_argument("--seed-base", type=int, default=None, help="first yard seed (default: as bench_budget.py)")
    args = ap.parse_args()
    print(f"# bench_yaw_camera_term {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    t0 = time.monotonic()
    truth = paper_camera()
    base = args.seed_base if args.seed_base is not None else 7000 if args.views == 10 else 100 * args.views
    rows, names = [], ()
    for k in range(args.calibrations):
        cal = calibrate_yard(truth, bb.LAYOUT, args.views, seed=base + k, options=BENCHMARK_OPTIONS, workers=1)
        names = cal.camera.param_names()
        row = one_calibration(truth, cal.camera)
        row["Sigma_view"] = per_view_covariance(cal)
        row["c_over_k"] = cal.design_effect / dg.shrunk_design_effect(cal.design_effect, len(cal.fit.views))
        rows.append(row)
    print(f"{args.views} views, {args.calibrations} calibrations (seeds {base}-{base + args.calibrations - 1}); "
          "yaw in deg")
    report(rows, names)
    print(f"total {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
