import math

import numpy as np
import pytest
import torch

from tsgrasp.model.point_ops import (
    ball_query,
    ball_query_multi,
    farthest_point_sample,
    gather_points,
    group,
    interpolate,
)

# ---------------------------------------------------------------------------------------------- naive oracles


def naive_fps(pts: np.ndarray, n: int, start: int = 0) -> list[int]:
    """Textbook FPS on one cloud (N, 3): python loops, ties to the lowest index."""
    chosen = [start]
    mind = [math.inf] * len(pts)
    while len(chosen) < n:
        c = pts[chosen[-1]]
        for j, p in enumerate(pts):
            mind[j] = min(mind[j], float(((p - c) ** 2).sum()))
        best, best_j = -1.0, -1
        for j in range(len(pts)):
            if j not in chosen and mind[j] > best:
                best, best_j = mind[j], j
        chosen.append(best_j)
    return chosen


def naive_ball(pts: np.ndarray, centre: np.ndarray, radius: float, k: int) -> list[int]:
    """First k in-radius indices in index order, padded with the first; the nearest point if none."""
    d2 = ((pts - centre) ** 2).sum(-1)
    found = [j for j in range(len(pts)) if d2[j] < radius * radius][:k]
    if not found:
        found = [int(d2.argmin())]
    return found + [found[0]] * (k - len(found))


def min_pairwise(p: torch.Tensor) -> float:
    d = torch.cdist(p, p)
    d.fill_diagonal_(math.inf)
    return float(d.min())


# ------------------------------------------------------------------------------------------------------- FPS


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fps_matches_naive_loop_and_is_distinct(seed):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(3, 60, 3, generator=g, dtype=torch.float64)
    idx = farthest_point_sample(xyz, 25)
    assert idx.shape == (3, 25) and idx.dtype == torch.long
    for b in range(3):
        assert len(set(idx[b].tolist())) == 25
        assert idx[b].tolist() == naive_fps(xyz[b].numpy(), 25, start=0)


def test_fps_generator_start_matches_naive_loop():
    xyz = torch.rand(2, 40, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    idx = farthest_point_sample(xyz, 15, generator=torch.Generator().manual_seed(7))
    starts = torch.randint(40, (2,), generator=torch.Generator().manual_seed(7))
    assert idx[:, 0].tolist() == starts.tolist()
    for b in range(2):
        assert idx[b].tolist() == naive_fps(xyz[b].numpy(), 15, start=int(starts[b]))
    again = farthest_point_sample(xyz, 15, generator=torch.Generator().manual_seed(7))
    assert torch.equal(idx, again)


def test_fps_is_better_spread_than_a_random_subset():
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(1, 2000, 3, generator=g)
    fps = gather_points(xyz, farthest_point_sample(xyz, 128))[0]
    rand = xyz[0, torch.randperm(2000, generator=g)[:128]]
    assert min_pairwise(fps) >= 2 * min_pairwise(rand)


def test_fps_pads_cyclically_when_asking_for_more_than_n():
    xyz = torch.rand(2, 5, 3, generator=torch.Generator().manual_seed(0))
    idx = farthest_point_sample(xyz, 12)
    assert idx.shape == (2, 12)
    for b in range(2):
        assert sorted(idx[b, :5].tolist()) == list(range(5))
        assert idx[b].tolist() == [idx[b, j % 5].item() for j in range(12)]


def test_fps_indices_distinct_even_for_coincident_points():
    xyz = torch.zeros(1, 10, 3)
    xyz[0, 5:] = 1.0  # two clusters of 5 identical points
    idx = farthest_point_sample(xyz, 10)[0].tolist()
    assert sorted(idx) == list(range(10))
    assert idx[:2] == [0, 5]


def test_fps_rejects_bad_input():
    with pytest.raises(ValueError, match=r"expected shape \(B, N, 3\)"):
        farthest_point_sample(torch.rand(10, 3), 4)
    with pytest.raises(ValueError, match="positive"):
        farthest_point_sample(torch.rand(1, 10, 3), 0)


# ------------------------------------------------------------------------------------------------ ball query


@pytest.mark.parametrize("chunk_size", [None, 1, 7])
def test_ball_query_matches_naive_and_stays_within_radius(chunk_size):
    g = torch.Generator().manual_seed(1)
    xyz = torch.rand(2, 300, 3, generator=g, dtype=torch.float64)
    centres = gather_points(xyz, farthest_point_sample(xyz, 20))
    radius, k = 0.2, 16
    idx = ball_query(xyz, centres, radius, k, chunk_size=chunk_size)
    assert idx.shape == (2, 20, k) and idx.dtype == torch.long
    d = (gather_points(xyz, idx) - centres[:, :, None]).norm(dim=-1)
    assert bool((d < radius).all())
    for b in range(2):
        for s in range(20):
            assert idx[b, s].tolist() == naive_ball(xyz[b].numpy(), centres[b, s].numpy(), radius, k)


def test_ball_query_pads_with_first_found_and_falls_back_to_nearest():
    xyz = torch.tensor([[[0.0, 0, 0], [5.0, 0, 0], [0.05, 0, 0], [0.3, 0, 0], [0.02, 0, 0]]])
    centres = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]])
    idx = ball_query(xyz, centres, radius=0.1, n_samples=5)
    assert idx[0, 0].tolist() == [0, 2, 4, 0, 0]  # three within 0.1 m, in index order, padded with the first
    assert idx[0, 1].tolist() == [3] * 5  # nothing within 0.1 m: the nearest point (x = 0.3) everywhere


def test_ball_query_more_samples_than_points_and_multi_scale_agree():
    xyz = torch.rand(1, 6, 3, generator=torch.Generator().manual_seed(2))
    idx = ball_query(xyz, xyz, radius=10.0, n_samples=9)
    assert idx[0, 0].tolist() == [0, 1, 2, 3, 4, 5, 0, 0, 0]
    multi = ball_query_multi(xyz, xyz[:, :3], (0.3, 10.0), (4, 9))
    assert torch.equal(multi[0], ball_query(xyz, xyz[:, :3], 0.3, 4))
    assert torch.equal(multi[1], idx[:, :3])


def test_ball_query_rejects_mismatched_inputs():
    with pytest.raises(ValueError, match="batch size"):
        ball_query(torch.rand(2, 10, 3), torch.rand(1, 3, 3), 0.1, 4)
    with pytest.raises(ValueError, match="positive"):
        ball_query(torch.rand(1, 10, 3), torch.rand(1, 3, 3), 0.0, 4)


def test_group_gives_features_then_relative_xyz():
    xyz = torch.rand(2, 30, 3, generator=torch.Generator().manual_seed(4))
    feats = torch.rand(2, 5, 30)
    centres = xyz[:, :4]
    idx = ball_query(xyz, centres, 0.5, 8)
    out = group(xyz, centres, idx, feats)
    assert out.shape == (2, 8, 4, 8)
    b, s, j = 1, 2, 3
    torch.testing.assert_close(out[b, :5, s, j], feats[b, :, idx[b, s, j]])
    torch.testing.assert_close(out[b, 5:, s, j], xyz[b, idx[b, s, j]] - centres[b, s])
    assert group(xyz, centres, idx).shape == (2, 3, 4, 8)


# ------------------------------------------------------------------------------------- feature propagation


def test_interpolate_returns_source_values_at_coincident_points():
    g = torch.Generator().manual_seed(5)
    src = torch.rand(2, 50, 3, generator=g, dtype=torch.float64)
    feats = torch.randn(2, 4, 50, generator=g, dtype=torch.float64)
    out = interpolate(src[:, 10:20], src, feats)
    # exact up to the d² clamp at 1e-10 (as TF): neighbours ~0.1 m away keep a ~1e-8 relative weight
    torch.testing.assert_close(out, feats[:, :, 10:20], atol=1e-6, rtol=0)


def test_interpolate_reproduces_constant_and_linear_at_symmetric_points():
    g = torch.Generator().manual_seed(6)
    # Equilateral triangles (circumradius 0.1) around random centres: the centre is equidistant from its
    # three vertices, so the 1/d² weights are equal and a linear field is reproduced exactly at the centre.
    centres = torch.rand(1, 8, 3, generator=g, dtype=torch.float64) * 10
    ang = torch.tensor([0.0, 2 * math.pi / 3, 4 * math.pi / 3], dtype=torch.float64)
    tri = 0.1 * torch.stack([ang.cos(), ang.sin(), torch.zeros(3, dtype=torch.float64)], dim=-1)
    src = (centres[:, :, None] + tri).reshape(1, 24, 3)
    a, c = torch.tensor([0.3, -1.2, 2.0], dtype=torch.float64), 0.7
    feats = torch.stack([src[0] @ a + c, torch.full((24,), 4.0, dtype=torch.float64)])[None]  # (1, 2, 24)
    out = interpolate(centres, src, feats)
    torch.testing.assert_close(out[0, 0], centres[0] @ a + c)
    torch.testing.assert_close(out[0, 1], torch.full((8,), 4.0, dtype=torch.float64))


def test_interpolate_uses_inverse_squared_distance_weights():
    src = torch.tensor([[[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0], [9.0, 9, 9]]], dtype=torch.float64)
    feats = torch.tensor([[[1.0, 2.0, 3.0, 100.0]]], dtype=torch.float64)
    out = interpolate(torch.zeros(1, 1, 3, dtype=torch.float64), src, feats)
    w = torch.tensor([1.0, 1 / 4, 1 / 9], dtype=torch.float64)
    torch.testing.assert_close(out[0, 0, 0], (w * torch.tensor([1.0, 2.0, 3.0])).sum() / w.sum())
