"""The peer of bench_calibrate's end-to-end figure: detection + cv2.calibrateCamera, nothing else.

    python benchmarks/calibrate_minimal.py IMAGE...
"""

import sys

import cv2
import numpy as np


def main() -> int:
    obj = np.array([((2 * j + i % 2) * 20.0, i * 20.0, 0.0) for i in range(11) for j in range(4)], np.float32)
    objs, imgs, size = [], [], None
    for path in sys.argv[1:]:
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        size = gray.shape[::-1]
        ok, px = cv2.findCirclesGrid(gray, (4, 11), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
        if ok:
            objs.append(obj)
            imgs.append(px)
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    print(rms, K[0, 0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
