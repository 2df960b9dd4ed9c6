%YAML 1.2
---
image_width: 1280
image_height: 960
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3172.1999999999998, 0., 589.09590000000003, 0.,
       3144.8000000000002, 484.62380000000002, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.035299999999999998, -0.70450000000000002, -0.0015, -0.0043,
       -0.75409999999999999 ]
distortion_model: plumb_bob
avg_reprojection_error: -1.
calibration_flags: 0
target: "Zhao, Hu & Tian 2021, Table 1 (MATLAB Camera Calibrator, 1-based principal point converted)"
calibration_date: "2026-12-14"
workbench_version: "0.1.0"
