import numpy as np

from tsgrasp.data.labels import label_points


def test_hand_made_scene():
    contacts = np.array([[[0, 0, 1.0], [0.04, 0, 1.0]], [[1.0, 1.0, 1.0], [1.0, 1.06, 1.0]]])
    points = np.array([
        [0.0, 0.0, 1.003],  # 3 mm from grasp 0's first contact
        [0.041, 0.0, 1.0],  # 1 mm from grasp 0's second contact
        [1.0, 1.062, 1.0],  # grasp 1
        [0.5, 0.5, 0.5],  # far from everything
        [0.0, 0.0, 1.006],  # 6 mm: outside r = 5 mm
    ])
    lab = label_points(points, contacts, radius=0.005)
    np.testing.assert_array_equal(lab.positive, [True, True, True, False, False])
    np.testing.assert_array_equal(lab.grasp_index[:3], [0, 0, 1])
    np.testing.assert_allclose(lab.width, [0.04, 0.04, 0.06, 0, 0], atol=1e-7)


def test_batched_shape_and_empty_contacts():
    pts = np.zeros((2, 5, 3))
    lab = label_points(pts, np.zeros((0, 2, 3)))
    assert lab.positive.shape == (2, 5) and not lab.positive.any()
    assert (lab.grasp_index == -1).all()
    far = label_points(np.ones((1, 3)), np.zeros((1, 2, 3)))
    assert far.grasp_index[0] == -1 and far.width[0] == 0
