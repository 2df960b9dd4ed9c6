"""Run by /usr/bin/python3 with Debian's python3-mrcal (never a project dependency):
mrcal's projection uncertainty for detections exported by bench_uncertainty.py.

    /usr/bin/python3 benchmarks/mrcal_uncertainty.py IN.json OUT.json

IN.json: lensmodel (LENSMODEL_OPENCV5 ...), imagersize [w, h], spacing_mm, grid [H, W],
seed intrinsics, per view the (H, W, 3) observations (x, y, weight; weight -1 = missing)
and the seed pose rt (rvec, t) board -> camera; query pixels and distance_mm.
OUT.json: mrcal's solved intrinsics, RMS, and sqrt(trace Var q) per query pixel.
"""

import json
import sys

import mrcal
import numpy as np


def main() -> int:
    d = json.load(open(sys.argv[1]))
    obs = np.array(d["observations"], float)
    n = len(obs)
    inputs = dict(
        lensmodel=d["lensmodel"], intrinsics=np.array([d["intrinsics"]], float),
        extrinsics_rt_fromref=np.zeros((0, 6)), points=None, observations_point=None,
        indices_point_camintrinsics_camextrinsics=None, frames_rt_toref=np.array(d["frames_rt"], float), observations_board=obs,
        indices_frame_camintrinsics_camextrinsics=np.array([[i, 0, -1] for i in range(n)], np.int32),
        calobject_warp=np.zeros(2),
        imagersizes=np.array([d["imagersize"]], np.int32), calibration_object_spacing=float(d["spacing_mm"]),
        do_optimize_intrinsics_core=True, do_optimize_intrinsics_distortions=True,
        do_optimize_extrinsics=True, do_optimize_frames=True, do_optimize_calobject_warp=False,
        do_apply_outlier_rejection=False, do_apply_regularization=False)
    stats = mrcal.optimize(**inputs)
    model = mrcal.cameramodel(optimization_inputs=inputs, icam_intrinsics=0)
    q = np.array(d["query_px"], float)
    v = mrcal.unproject(q, *model.intrinsics(), normalize=True)
    p = v * float(d["distance_mm"])
    cov = mrcal.projection_uncertainty(p, model, atinfinity=False, what="covariance")
    sigma = np.sqrt(np.trace(cov, axis1=-2, axis2=-1))
    json.dump({"intrinsics": inputs["intrinsics"][0].tolist(), "rms_px": float(stats["rms_reproj_error__pixels"]),
               "sigma_px": sigma.tolist(), "mrcal": mrcal.__file__}, open(sys.argv[2], "w"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
