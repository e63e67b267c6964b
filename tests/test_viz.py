"""The demo figure's choice of points around the drawn grasps."""

import numpy as np

from tsgrasp.viz import around_grasps


def test_every_drawn_grasp_keeps_the_points_around_it_and_far_points_go():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.1], [0.02, 0.01, 0.1], [-0.5, 0.4, 0.05]])  # one grasp far from the others
    points = rng.uniform(-2, 2, (20000, 3))
    near = around_grasps(points, centres, margin=0.1)
    for c in centres:  # the points within the margin of each grasp are all kept
        close = np.abs(points[:, :2] - c[:2]).max(1) < 0.1
        assert close.any() and near[close].all()
    assert not near[np.abs(points[:, :2]).max(1) > 0.7].any()
