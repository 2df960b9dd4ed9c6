"""Projection uncertainty against mrcal 2.x on the same detections (issue 14).

    nice .venv/bin/python benchmarks/bench_uncertainty.py [--install]

For OpenCV's 9x6 chessboard photos and the 25 circles-ximea photos: our detections,
our calibration (pinhole, 5 coefficients, nothing held), our 1-sigma projection
uncertainty (sqrt(trace Var q), intrinsics and board poses, at the median board
distance) over a 40-column image grid; the same detections and seed solved by mrcal
(LENSMODEL_OPENCV5, no regularisation, no outlier rejection, no board warp) in a
separate /usr/bin/python3 process (benchmarks/mrcal_uncertainty.py), and mrcal's
uncertainty at the same points. Prints mean and max of both and their ratio (target:
within 1.5x). ``--install`` runs ``apt-get install -y python3-mrcal`` first.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the reference data helper shared with the tests

from reference_data import reference_dir  # noqa: E402

from workbench.calibration import CalibrationOptions, calibrate_views, detect_views  # noqa: E402
from workbench.calibration.diagnostics import _grid_pixels  # noqa: E402
from workbench.targets import parse_target  # noqa: E402
SETS = (("chessboard-opencv", "chessboard:9x6:25"), ("circles-ximea", "acircles:4x11:20"))


def _grid_observations(target, views) -> tuple[np.ndarray, tuple[int, int]]:
    """mrcal's (V, H, W, 3) board observations; an asymmetric grid sits on a 2 COLS x ROWS grid."""
    W = 2 * target.cols if target.kind == "acircles" else target.cols
    H = target.rows
    obs = np.full((len(views), H, W, 3), -1.0)
    for k, v in enumerate(views):
        i, j = np.divmod(v.ids, target.cols)
        col = 2 * j + i % 2 if target.kind == "acircles" else j
        obs[k, i, col, :2] = v.image_px
        obs[k, i, col, 2] = 1.0
    return obs, (H, W)


def run_set(name: str, spec: str, workdir: Path) -> dict:
    paths = sorted(str(p) for p in reference_dir(name).glob("*.jpg"))
    target = parse_target(spec)
    views, _, size = detect_views(paths, target, workers=2)
    first = calibrate_views(views, size, CalibrationOptions(drop_outliers=False))
    distance = float(np.median(np.linalg.norm(first.fit.tvecs, axis=1)))
    ours = calibrate_views(views, size, CalibrationOptions(drop_outliers=False, working_distance_mm=distance))
    _, _, px = _grid_pixels(size)
    sig = ours.uncertainty["map_px"].ravel()
    keep = np.isfinite(sig)
    obs, _ = _grid_observations(target, ours.views)
    fit = ours.fit
    inp = {"lensmodel": "LENSMODEL_OPENCV5", "imagersize": list(size), "spacing_mm": target.pitch_mm,
           "intrinsics": [fit.K[0, 0], fit.K[1, 1], fit.K[0, 2], fit.K[1, 2], *fit.dist.tolist()],
           "observations": obs.tolist(), "frames_rt": np.hstack([fit.rvecs, fit.tvecs]).tolist(),
           "query_px": px[keep].tolist(), "distance_mm": distance}
    src, dst = workdir / f"{name}.in.json", workdir / f"{name}.out.json"
    src.write_text(json.dumps(inp))
    subprocess.run(["/usr/bin/python3", str(ROOT / "benchmarks" / "mrcal_uncertainty.py"), str(src), str(dst)],
                   check=True)
    m = json.loads(dst.read_text())
    theirs = np.array(m["sigma_px"])
    return {"set": name, "views": len(ours.views), "distance_mm": distance, "rms_ours": fit.rms_px,
            "rms_mrcal": m["rms_px"], "fx_ours": fit.K[0, 0], "fx_mrcal": m["intrinsics"][0],
            "mean_ours": float(sig[keep].mean()), "max_ours": float(sig[keep].max()),
            "mean_mrcal": float(theirs.mean()), "max_mrcal": float(theirs.max())}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--install", action="store_true", help="apt-get install -y python3-mrcal first")
    args = ap.parse_args()
    for name, _ in SETS:
        reference_dir(name)  # before any work: stops naming where it looked
    if args.install:
        subprocess.run(["apt-get", "install", "-y", "-q", "python3-mrcal"], check=True)
    if subprocess.run(["/usr/bin/python3", "-c", "import mrcal"], capture_output=True).returncode:
        print("mrcal not found: apt-get install python3-mrcal (or pass --install)", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:  # noqa: SIM117
        for name, spec in SETS:
            r = run_set(name, spec, Path(tmp))
            print(f"{r['set']}: {r['views']} views, at {r['distance_mm']:.0f} mm; RMS ours {r['rms_ours']:.4f} / "
                  f"mrcal {r['rms_mrcal']:.4f} px; fx ours {r['fx_ours']:.3f} / mrcal {r['fx_mrcal']:.3f}")
            print(f"  1-sigma projection uncertainty: mean ours {r['mean_ours']:.3f} / mrcal {r['mean_mrcal']:.3f} px "
                  f"(x{r['mean_ours'] / r['mean_mrcal']:.2f}); max ours {r['max_ours']:.3f} / mrcal "
                  f"{r['max_mrcal']:.3f} px (x{r['max_ours'] / r['max_mrcal']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
