import numpy as np
import pytest

from tsgrasp.eval.metrics import (
    average_precision,
    average_precision_from_curve,
    coverage_counts,
    coverage_upper_bound,
    matched_ap,
    pr_counts,
    precision_at_rate,
    precision_recall,
    thresholds,
)


def test_pr_counts_by_hand():
    conf = np.array([0.9, 0.8, 0.3, 0.1])
    label = np.array([1, 0, 1, 0], bool)
    c = pr_counts(conf, label, np.array([0.0, 0.5, 0.85, 0.95]))
    np.testing.assert_array_equal(c, [[4, 2, 2, 4], [2, 1, 2, 4], [1, 1, 2, 4], [0, 0, 2, 4]])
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


def frames_of(rng, n_frames: int, quality: float, ths: np.ndarray) -> np.ndarray:
    """Per-frame pr_counts of a detector whose confidence is ``quality * label + noise``."""
    out = []
    for _ in range(n_frames):
        label = rng.random(400) < 0.05
        conf = 1 / (1 + np.exp(-(quality * label + rng.normal(size=400))))
        out.append(pr_counts(conf, label, ths))
    return np.stack(out)


def test_bootstrap_ap_intervals_are_paired_and_separate_real_differences():
    from tsgrasp.eval.metrics import bootstrap_ap

    rng = np.random.default_rng(0)
    ths = thresholds(200)
    good, poor = frames_of(rng, 60, 3.0, ths), frames_of(rng, 60, 0.5, ths)
    res = bootstrap_ap({"good": good, "poor": poor, "same": good.copy()}, n_boot=300, seed=1)
    assert res["frames"] == 60 and res["n_boot"] == 300
    assert res["ratio_ci95"]["good/same"] == [1.0, 1.0]  # paired: identical methods never differ
    lo, hi = res["ratio_ci95"]["good/poor"]
    assert 1.0 < lo < hi
    for name, counts in (("good", good), ("poor", poor)):
        ap = average_precision_from_curve(*precision_recall(counts.sum(0)))
        lo, hi = res["ap_ci95"][name]
        assert lo < ap < hi
    assert bootstrap_ap({"good": good, "poor": poor}, n_boot=300, seed=1)["ap_ci95"]["good"] == res["ap_ci95"]["good"]
    assert bootstrap_ap({})["frames"] == 0


def test_bootstrap_ap_lost_is_paired_across_sensors_and_orders_real_losses():
    from tsgrasp.eval.metrics import bootstrap_ap_lost

    rng = np.random.default_rng(2)
    ths = thresholds(200)
    clean = {"robust": frames_of(rng, 80, 3.0, ths), "fragile": frames_of(rng, 80, 3.0, ths)}
    noisy = {"robust": clean["robust"].copy(), "fragile": frames_of(rng, 80, 0.3, ths)}
    res = bootstrap_ap_lost(clean, noisy, n_boot=300, seed=3)
    assert res["lost"]["robust"] == 0.0 and res["lost_ci95"]["robust"] == [0.0, 0.0]  # same frames: no loss
    lo, hi = res["lost_ci95"]["fragile"]
    assert 0.0 < lo < res["lost"]["fragile"] < hi < 1.0
    lo, hi = res["diff_ci95"]["robust-fragile"]
    assert lo < hi < 0.0  # the robust method loses less, resolved
    with pytest.raises(ValueError, match="same test frames"):
        bootstrap_ap_lost(clean, {"robust": clean["robust"][:50]})
    with pytest.raises(ValueError, match="no method in both"):
        bootstrap_ap_lost(clean, {"other": clean["robust"]})


def scored(rng, n: int, rate: float, quality: float, ths: np.ndarray) -> np.ndarray:
    """``pr_counts`` of ``n`` points with positives at ``rate`` and confidence ``quality * label + noise``."""
    label = rng.random(n) < rate
    conf = 1 / (1 + np.exp(-(quality * label + rng.normal(size=n))))
    return pr_counts(conf, label, ths)


def test_matched_ap_removes_the_base_rate_but_keeps_the_ranking():
    rng = np.random.default_rng(4)
    ths = thresholds(400)
    # one ranking quality, two shares of positives: plain AP differs, AP at one rate does not
    dense, rich = scored(rng, 400_000, 0.02, 2.0, ths), scored(rng, 400_000, 0.04, 2.0, ths)
    ap_dense, ap_rich = (average_precision_from_curve(*precision_recall(c)) for c in (dense, rich))
    assert ap_rich > 1.3 * ap_dense
    assert abs(matched_ap(rich, 0.02) / matched_ap(dense, 0.02) - 1) < 0.05
    assert abs(matched_ap(dense, 0.02) - ap_dense) < 0.01  # its own rate: nothing changes
    # a better ranking stays better at any reference rate
    better = scored(rng, 400_000, 0.04, 3.0, ths)
    assert matched_ap(better, 0.02) > 1.2 * matched_ap(rich, 0.02)
    # a constant predictor's precision is the base rate; rescaled, it is the reference rate
    np.testing.assert_allclose(precision_at_rate(np.array([0.04, 0.0, np.nan]), 0.04, 0.02)[:2], [0.02, 0.0])
    assert np.isnan(precision_at_rate(np.array([np.nan]), 0.04, 0.02)[0])
    with pytest.raises(ValueError, match="points column"):
        matched_ap(dense[:, :3], 0.02)


def test_bootstrap_gives_matched_intervals_only_with_a_reference():
    from tsgrasp.eval.metrics import bootstrap_ap

    rng = np.random.default_rng(5)
    ths = thresholds(200)
    dense = np.stack([scored(rng, 2000, 0.02, 2.0, ths) for _ in range(40)])
    rich = np.stack([scored(rng, 2000, 0.06, 2.0, ths) for _ in range(40)])
    plain = bootstrap_ap({"dense": dense, "rich": rich}, n_boot=200, seed=0)
    assert "matched_ratio_ci95" not in plain
    res = bootstrap_ap({"dense": dense, "rich": rich}, n_boot=200, seed=0, reference="dense")
    assert res["ratio_ci95"] == plain["ratio_ci95"]
    # at its own points the reference keeps its plain AP in every resample
    np.testing.assert_allclose(res["matched_ap_ci95"]["dense"], res["ap_ci95"]["dense"], rtol=1e-9)
    assert plain["ratio_ci95"]["rich/dense"][0] > 1.2  # plain AP: the richer points look better
    lo, hi = res["matched_ratio_ci95"]["rich/dense"]
    assert lo < 1.0 < hi  # at one rate the same ranking is no different
    lo, hi = res["matched_ap_ci95"]["rich"]
    summed = dense.sum(0)
    assert lo < matched_ap(rich.sum(0), summed[0, 2] / summed[0, 3]) < hi
