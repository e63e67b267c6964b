"""Point-level grasp metrics (paper IV): precision–recall, average precision, success–coverage.

All curves sum counts over frames before dividing (micro average), as the paper's evaluation does.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def thresholds(n: int = 1000) -> np.ndarray:
    """``n`` evenly spaced thresholds in [0, 1], plus exactly 0.5 (the README's threshold is read there)."""
    return np.unique(np.r_[np.linspace(0.0, 1.0, n), 0.5])


def labels_at(points: np.ndarray, gt_contacts: np.ndarray, radius: float = 0.005) -> np.ndarray:
    """Eq. 12 at arbitrary points ``(P, 3)``: within ``radius`` of a finite GT contact. Returns ``(P,)`` bool."""
    gt = np.asarray(gt_contacts, dtype=np.float64).reshape(-1, 3)
    gt = gt[np.isfinite(gt).all(1)]
    if len(gt) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    dist, _ = cKDTree(gt).query(np.asarray(points, dtype=np.float64).reshape(-1, 3), distance_upper_bound=radius)
    return dist < radius


def pr_counts(conf: np.ndarray, label: np.ndarray, ths: np.ndarray) -> np.ndarray:
    """Counts ``(len(ths), 4)``: predicted positives, correct positives, actual positives and points scored, for
    ``conf > th`` (the last two do not depend on ``th``; the points let :func:`matched_ap` know the base rate).

    Computed by sorting once, so 1 000 thresholds cost one ``searchsorted``.
    """
    conf = np.asarray(conf, dtype=np.float64).reshape(-1)
    label = np.asarray(label, dtype=bool).reshape(-1)
    order = np.argsort(conf)
    c_sorted, l_sorted = conf[order], label[order]
    # number of points with conf > th = n - (index of first conf > th)
    first = np.searchsorted(c_sorted, ths, side="right")
    correct_suffix = np.concatenate([np.cumsum(l_sorted[::-1])[::-1], [0]])
    n_pred = len(conf) - first
    n_correct = correct_suffix[first]
    return np.stack([n_pred, n_correct, np.full_like(n_pred, label.sum()), np.full_like(n_pred, len(conf))], axis=1)


def precision_recall(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall per threshold from summed ``pr_counts`` (precision is NaN with no prediction)."""
    n_pred, n_correct, n_pos = counts[:, 0].astype(float), counts[:, 1].astype(float), counts[:, 2].astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(n_pred > 0, n_correct / n_pred, np.nan)
        recall = np.where(n_pos > 0, n_correct / n_pos, np.nan)
    return precision, recall


def average_precision(conf: np.ndarray, label: np.ndarray) -> float:
    """AP = Σ (R_k − R_{k−1}) · P_k over the ranking by confidence (exact, no thresholds; NaN without positives)."""
    conf = np.asarray(conf, dtype=np.float64).reshape(-1)
    label = np.asarray(label, dtype=bool).reshape(-1)
    if label.sum() == 0:
        return float("nan")
    order = np.argsort(-conf, kind="stable")
    hits = label[order]
    tp = np.cumsum(hits)
    precision = tp / np.arange(1, len(hits) + 1)
    return float((precision * hits).sum() / label.sum())


def average_precision_from_curve(precision: np.ndarray, recall: np.ndarray) -> float:
    """Area under a thresholded PR curve (step rule, recall increasing)."""
    ok = np.isfinite(precision) & np.isfinite(recall)
    p, r = precision[ok][::-1], recall[ok][::-1]
    if len(r) == 0:
        return float("nan")
    r = np.concatenate([[0.0], r])
    return float(np.sum(np.diff(r) * p))


def precision_at_rate(precision: np.ndarray, own_rate: float, reference_rate: float) -> np.ndarray:
    """Precision at the same recall and false-positive rate had the scored points held positives at
    ``reference_rate`` instead of ``own_rate`` (the "calibrated precision" of Siblini et al., 2020): the odds of
    a positive among the predictions scale with the odds of the base rate. NaN (no prediction) stays NaN."""
    odds = (reference_rate / (1 - reference_rate)) / (own_rate / (1 - own_rate))
    p = np.asarray(precision, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0, 1.0 / (1.0 + (1.0 / p - 1.0) / odds), p)


def matched_ap(counts: np.ndarray, reference_rate: float) -> float:
    """AP of summed ``pr_counts`` ``(T, 4)`` with precision rescaled to ``reference_rate`` positives
    (:func:`precision_at_rate`). Methods scored at different points (Contact-GraspNet at its own ~1 k, the dense
    ones at every point) see different shares of positives, and AP grows with that share even for the same
    ranking quality; at one reference rate their APs compare rankings only."""
    counts = np.asarray(counts)
    if counts.ndim != 2 or counts.shape[1] < 4:
        raise ValueError(f"matched_ap needs pr_counts with a points column, shape (T, 4); got {counts.shape} "
                         "(counts written before that column existed: re-run the evaluation)")
    if counts[0, 3] == 0 or counts[0, 2] == 0:
        return float("nan")
    precision, recall = precision_recall(counts)
    own = counts[0, 2] / counts[0, 3]
    return average_precision_from_curve(precision_at_rate(precision, own, reference_rate), recall)


def coverage_counts(points: np.ndarray, conf: np.ndarray, gt_contacts: np.ndarray, ths: np.ndarray,
                    radius: float = 0.005) -> np.ndarray:
    """GT contacts covered per threshold ``(len(ths), 2)``: covered, total.

    A contact is covered at ``th`` when some point with ``conf > th`` lies within ``radius`` of it, i.e. when
    the most confident point near it exceeds ``th``: one KD-tree query per contact answers all thresholds.
    """
    gt = np.asarray(gt_contacts).reshape(-1, 3)
    gt = gt[np.isfinite(gt).all(1)]
    out = np.zeros((len(ths), 2), dtype=np.int64)
    out[:, 1] = len(gt)
    if len(gt) == 0 or len(points) == 0:
        return out
    tree = cKDTree(np.asarray(points).reshape(-1, 3))
    near = tree.query_ball_point(gt, r=radius)
    conf = np.asarray(conf).reshape(-1)
    best = np.array([conf[n].max() if n else -np.inf for n in near])
    out[:, 0] = (best[None, :] > ths[:, None]).sum(1)
    return out


def coverage_upper_bound(points: np.ndarray, gt_contacts: np.ndarray, radius: float = 0.005) -> tuple[int, int]:
    """Contacts with any observed point within ``radius`` (what a perfect predictor could cover), and total."""
    c = coverage_counts(points, np.ones(len(np.asarray(points).reshape(-1, 3))), gt_contacts, np.array([0.5]), radius)
    return int(c[0, 0]), int(c[0, 1])


def calibration_counts(conf: np.ndarray, label: np.ndarray, n_bins: int = 10) -> np.ndarray:
    """Per confidence bin ``(n_bins, 3)``: points, summed confidence, positives (summed over frames later)."""
    conf = np.asarray(conf, dtype=np.float64).reshape(-1)
    label = np.asarray(label, dtype=np.float64).reshape(-1)
    b = np.minimum((conf * n_bins).astype(np.int64), n_bins - 1)
    out = np.zeros((n_bins, 3))
    np.add.at(out, b, np.stack([np.ones_like(conf), conf, label], axis=1))
    return out


def expected_calibration_error(counts: np.ndarray) -> float:
    """ECE = Σ_b (n_b / N) · |positive rate_b − mean confidence_b| from ``calibration_counts``."""
    n = counts[:, 0]
    if n.sum() == 0:
        return float("nan")
    used = n > 0
    gap = np.abs(counts[used, 2] / n[used] - counts[used, 1] / n[used])
    return float((n[used] * gap).sum() / n.sum())


def frame_weights(n_frames: int, n_boot: int, seed: int) -> np.ndarray:
    """``(n_boot, n_frames)``: how often each test frame is drawn in each bootstrap resample."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(n_frames, np.full(n_frames, 1.0 / n_frames), size=n_boot)


def pooled_ap(counts: np.ndarray) -> float:
    """The AP of per-frame ``pr_counts`` ``(F, T, 3)`` summed over the frames (the report's micro average)."""
    return average_precision_from_curve(*precision_recall(counts.sum(0)))


def resampled_ap(counts: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(B,)``: the AP of each resample ``weights`` ``(B, F)`` of per-frame ``pr_counts`` ``(F, T, 3)``."""
    summed = np.einsum("bf,ftk->btk", weights, counts.astype(np.float64))
    return np.array([average_precision_from_curve(*precision_recall(c)) for c in summed])


def resampled_matched_ap(counts: np.ndarray, weights: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(B,)``: :func:`matched_ap` of each resample ``weights`` ``(B, F)`` of per-frame ``pr_counts`` ``(F, T, 4)``
    at the positive rate of the same resample of the reference method's counts ``reference`` ``(F, T, 4)``."""
    summed = np.einsum("bf,ftk->btk", weights, counts.astype(np.float64))
    ref = np.einsum("bf,fk->bk", weights, reference[:, 0, 2:4].astype(np.float64))
    return np.array([matched_ap(c, pos / n) for c, (pos, n) in zip(summed, ref, strict=True)])


def interval(x: np.ndarray) -> list[float]:
    """The 95 % percentile interval of the finite samples ``x``."""
    x = x[np.isfinite(x)]
    return [float(v) for v in np.percentile(x, [2.5, 97.5])] if len(x) else [float("nan")] * 2


def bootstrap_ap(frame_counts: dict[str, np.ndarray], n_boot: int = 1000, seed: int = 0,
                 reference: str | None = None) -> dict:
    """95 % intervals of every method's AP and of every pair's AP ratio, by resampling test frames; with a
    ``reference`` method (and counts with a points column) also of :func:`matched_ap` at the positive rate of
    the reference's scored points, and of its ratios (``matched_ap_ci95``, ``matched_ratio_ci95``). The rate is
    the resample's own, so a method scored at the reference's points keeps its plain AP in every resample.

    ``frame_counts[name]`` is ``(F, T, 4)`` (``(F, T, 3)`` in reports older than the points column, which
    give no matched intervals): one frame's ``pr_counts`` per row, the same frames for every
    method. Each resample draws F frames with replacement once for all methods (paired), so a ratio's
    interval reflects how the methods differ on the same scenes, not each one's own spread. Frames, not
    objects, are resampled: a test set that repeats a few objects gets intervals that are too narrow.
    """
    names = list(frame_counts)
    n_frames = len(next(iter(frame_counts.values()))) if names else 0
    if n_frames == 0:
        return {"n_boot": 0, "frames": 0, "ap_ci95": {}, "ratio_ci95": {}}
    weights = frame_weights(n_frames, n_boot, seed)
    aps = {name: resampled_ap(frame_counts[name], weights) for name in names}
    out = {"n_boot": n_boot, "frames": n_frames, **ratio_intervals(aps, "ap_ci95", "ratio_ci95")}
    if reference is not None and all(c.shape[-1] >= 4 for c in frame_counts.values()):
        ref = frame_counts[reference]
        matched = {name: resampled_matched_ap(frame_counts[name], weights, ref) for name in names}
        out.update(ratio_intervals(matched, "matched_ap_ci95", "matched_ratio_ci95"))
    return out


def reference_method(frame_counts: dict[str, np.ndarray], n_points: int) -> str | None:
    """The first method scored at all ``n_points`` test points (a dense one), whose share of positives is the
    test set's: the reference of :func:`bootstrap_ap`'s matched APs; None without one or without a points column."""
    dense = [k for k, c in frame_counts.items() if c.shape[-1] >= 4 and c[:, 0, 3].sum() == n_points]
    return dense[0] if dense else None


def ratio_intervals(aps: dict[str, np.ndarray], single: str, ratio: str) -> dict:
    """``{single: {name: interval}, ratio: {"a/b": interval}}`` of resampled APs ``aps[name]`` ``(B,)``."""
    names = list(aps)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = {f"{a}/{b}": interval(aps[a] / aps[b]) for a in names for b in names if a != b}
    return {single: {n: interval(aps[n]) for n in names}, ratio: ratios}


def bootstrap_ap_lost(clean: dict[str, np.ndarray], noisy: dict[str, np.ndarray], n_boot: int = 1000,
                      seed: int = 0) -> dict:
    """The share of AP each method loses to a noisy sensor, ``1 - AP_noisy / AP_clean``, with 95 % intervals.

    ``clean`` and ``noisy`` hold per-frame ``pr_counts`` ``(F, T, 3)`` of the same test frames seen through
    two sensor models (two ``tsgrasp evaluate`` runs, ``frame_counts.npz``). One resample of frames serves
    both sensors and every method, so ``diff_ci95["a-b"]`` (a's lost share minus b's) is paired: below zero
    means a loses less. Raises ``ValueError`` when the two runs do not hold the same frames.
    """
    names = [n for n in clean if n in noisy]
    if not names:
        raise ValueError(f"no method in both runs: clean has {sorted(clean)}, noisy has {sorted(noisy)}")
    n_frames = {len(clean[n]) for n in names} | {len(noisy[n]) for n in names}
    if len(n_frames) != 1:
        raise ValueError(f"the two runs must score the same test frames; got frame counts {sorted(n_frames)}")
    weights = frame_weights(n_frames.pop(), n_boot, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        lost = {n: 1.0 - resampled_ap(noisy[n], weights) / resampled_ap(clean[n], weights) for n in names}
    point = {n: 1.0 - pooled_ap(noisy[n]) / pooled_ap(clean[n]) for n in names}
    return {"n_boot": n_boot, "lost": point, "lost_ci95": {n: interval(lost[n]) for n in names},
            "diff_ci95": {f"{a}-{b}": interval(lost[a] - lost[b]) for a in names for b in names if a != b}}
