import numpy as np

from tsgrasp.eval.metrics import (
    average_precision,
    average_precision_from_curve,
    coverage_counts,
    coverage_upper_bound,
    pr_counts,
    precision_recall,
    thresholds,
)


def test_pr_counts_by_hand():
    conf = np.array([0.9, 0.8, 0.3, 0.1])
    label = np.array([1, 0, 1, 0], bool)
    c = pr_counts(conf, label, np.array([0.0, 0.5, 0.85, 0.95]))
    np.testing.assert_array_equal(c, [[4, 2, 2], [2, 1, 2], [1, 1, 2], [0, 0, 2]])
    p, r = precision_recall(c)
    np.testing.assert_allclose(p[:3], [0.5, 0.5, 1.0])
    np.testing.assert_allclose(r, [1.0, 0.5, 0.5, 0.0])
    assert np.isnan(p[3])


def test_perfect_predictor_has_precision_one_and_ap_one():
    rng = np.random.default_rng(0)
    label = rng.random(500) < 0.1
    conf = label.astype(float)
    assert average_precision(conf, label) == 1.0
    p, r = precision_recall(pr_counts(conf, label, thresholds()))
    assert np.nanmin(p[:-1]) == 1.0
    assert abs(average_precision_from_curve(p, r) - 1.0) < 1e-9


def test_constant_predictor_gives_the_base_rate():
    rng = np.random.default_rng(1)
    label = rng.random(1000) < 0.2
    conf = np.full(1000, 0.5)
    p, _ = precision_recall(pr_counts(conf, label, np.array([0.1])))
    assert abs(p[0] - label.mean()) < 1e-12
    assert abs(average_precision(conf + 0, label) - label.mean()) < 0.05


def test_coverage_and_its_bound():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    contacts = np.array([[[0.001, 0, 0], [1.0, 0.004, 0]], [[5.0, 5, 5], [0, 1.002, 0]]])
    conf = np.array([0.9, 0.2, 0.6])
    c = coverage_counts(points, conf, contacts, np.array([0.1, 0.5, 0.95]))
    np.testing.assert_array_equal(c, [[3, 4], [2, 4], [0, 4]])
    # a perfect predictor reaches the bound: every contact with an observed point nearby
    assert coverage_upper_bound(points, contacts) == (3, 4)
