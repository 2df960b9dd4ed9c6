"""The corner pose's depth bias on squares under ~13 px is carried by its corners term."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.camera import paper_camera
from workbench.caltag.layout import create_layout
from workbench.pose.angles import pose_looking_at_centre
from workbench.pose.image import pose_from_image
from workbench.pose.small_squares import SCALE_PER_UNIT, SMALL_SQUARE_PX, scale_sigma, square_px
from workbench.simulate.options import BENCHMARK_OPTIONS
from workbench.simulate.scene import render_scene

LAYOUT = create_layout(4, 4, 45.6)


def test_square_size_and_allowance_by_hand():
    rows, cols = np.divmod(np.arange(25), 5)
    px = np.column_stack([100 + 10.0 * cols, 50 + 8.0 * rows])
    assert square_px(rows, cols, px) == pytest.approx(np.sqrt(80.0))
    assert np.isnan(square_px([0, 1], [0, 1], px[:2]))        # no neighbours in a row or a column
    assert scale_sigma(SMALL_SQUARE_PX) == 0.0 and scale_sigma(30.0) == 0.0 and scale_sigma(np.nan) == 0.0
    assert scale_sigma(SMALL_SQUARE_PX / 2) == pytest.approx(SCALE_PER_UNIT)


@pytest.mark.parametrize("depth_mm, small", [(5000.0, False), (16500.0, True)])
def test_far_corner_pose_depth_bias_is_within_its_sigma(depth_mm, small):
    """At 16.5 m (8.8 px squares) the corner pose reads the board ~0.4 % too far, beyond its noise
    sigma; the allowance covers it; a refined pose has no bias and gets no allowance."""
    cam = paper_camera()
    R, t = pose_looking_at_centre(LAYOUT.centre_mm(), depth_mm, 0.0, 0.0, 0.0)
    image = render_scene(LAYOUT, cam, R, t, BENCHMARK_OPTIONS, 3).image
    corner = pose_from_image(image, LAYOUT, cam, refine="off")
    dz = corner.pose.depth_mm - depth_mm
    assert corner.pose.ok and (corner.small_square_sigma > 0) == small
    assert abs(dz) < 2 * corner.pose.sigma["depth_mm"]
    if small:
        assert dz > 0.002 * depth_mm          # the bias this term is for: the board read too far
        noise_only = np.sqrt(corner.pose.sigma["depth_mm"] ** 2 - (corner.small_square_sigma * depth_mm) ** 2)
        assert abs(dz) > 2 * noise_only      # 2-3 x the sigma without the allowance
        refined = pose_from_image(image, LAYOUT, cam, refine="on")
        assert refined.refined and refined.small_square_sigma == 0.0
        assert abs(refined.pose.depth_mm - depth_mm) < 0.25 * abs(dz)
