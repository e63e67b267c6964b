import numpy as np
import torch
from scipy.spatial import cKDTree

from tsgrasp.eval.methods import Prediction
from tsgrasp.eval.scoring import selected_widths, width_summary


def _prediction(positions, widths, selected):
    n = len(positions)
    return Prediction(torch.as_tensor(positions, dtype=torch.float32), torch.linspace(1, 0, n),
                      torch.eye(4).repeat(n, 1, 1), torch.as_tensor(widths, dtype=torch.float32),
                      selected=torch.as_tensor(selected))


def test_selected_widths_keep_positive_points_only_and_match_sparse_points_by_nearest():
    newest = np.array([[0, 0, 0.5], [0.1, 0, 0.5], [0.2, 0, 0.5], [0.3, 0, 0.5]])
    labels = np.array([True, False, True, True])
    gt = np.array([0.010, 0.020, 0.030, 0.040])
    dense = _prediction(newest, [0.012, 0.5, 0.025, 0.05], [2, 1, 0])
    w = selected_widths(dense, labels, gt, None)
    np.testing.assert_allclose(w, [[0.025, 0.012], [0.030, 0.010]], rtol=1e-6)
    # a sparse method's points sit near (not on) the newest points; point 3 is never selected
    sparse = _prediction(newest[[3, 0, 1]] + 1e-4, [0.03, 0.011, 0.0], [0, 1, 2])
    w = selected_widths(sparse, labels, gt, cKDTree(newest))
    np.testing.assert_allclose(w, [[0.03, 0.011], [0.04, 0.010]], rtol=1e-6)


def test_width_summary_counts_openings_narrower_than_the_object():
    s = width_summary([np.array([[0.004, 0.008, 0.02], [0.0078, 0.0078, 0.01]])])
    assert s["n"] == 3 and np.isclose(s["narrower_share"], 1 / 3)
    assert np.isclose(s["median_abs_error_mm"], 3.8) and np.isclose(s["median_gt_mm"], 7.8)
    assert width_summary([]) == {"n": 0}


def test_a_sensor_model_changes_the_test_frames_and_not_the_labels(test_set):
    import pytest

    from tsgrasp.eval.evaluate import EvaluateConfig, dataset_for

    clean = dataset_for(EvaluateConfig(data=test_set, points_per_frame=1500, workspace=None))[0]
    noisy = dataset_for(EvaluateConfig(data=test_set, points_per_frame=1500, workspace=None,
                                       sensor="underwater-stereo"))[0]
    assert not torch.allclose(clean["points"], noisy["points"])
    np.testing.assert_array_equal(clean["contacts"].numpy(), noisy["contacts"].numpy())
    with pytest.raises(ValueError, match="scenes protocol"):
        EvaluateConfig(protocol="clutter", sensor="underwater-stereo")
