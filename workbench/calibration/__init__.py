"""Zhang calibration (``cv2.calibrateCameraExtended``) with diagnostics.

``calibrate_images(paths, target, options)`` does both steps below;
``detect_views(paths, target)`` finds a target in images (both cores);
``calibrate_views(views, image_size, options)`` calibrates, drops outlier
views, and measures parameter sigmas, cross-validation, projection
uncertainty and coverage, with plain-words recommendations.
"""

from workbench.calibration.core import (CalibrationResult, calibrate_images, calibrate_views, detect_views,
                                        recommendations)
from workbench.calibration.fit import CalibrationOptions, View, fit_views, outlier_mask

__all__ = ["CalibrationOptions", "CalibrationResult", "View", "calibrate_images", "calibrate_views", "detect_views",
           "fit_views", "outlier_mask", "recommendations"]
