import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tsgrasp.sparse import SparseTensor, check_unique, index, slice, voxelize


def test_floor_at_negative_coordinates():
    pts = torch.tensor([[-0.001, 0.001, -0.0051], [0.0049, -0.0049, 0.0101]])
    x = voxelize(pts, voxel_size=0.005)
    rows = {tuple(r) for r in x.coords.tolist()}
    assert rows == {(0, -1, 0, -2), (0, 0, -1, 2)}


def test_counts_and_rows_with_batch_and_frame():
    pts = torch.tensor(
        [[0.001, 0.001, 0.001], [0.002, 0.003, 0.004], [0.001, 0.001, 0.001], [0.006, 0.0, 0.0], [0.001, 0.001, 0.001]]
    )
    batch = torch.tensor([0, 0, 0, 0, 1])
    frame = torch.tensor([0, 0, 1, 0, 0])
    x = voxelize(pts, batch, frame, voxel_size=0.005)
    assert x.D == 4
    got = {tuple(r): c for r, c in zip(x.coords.tolist(), x.feats[:, 0].tolist(), strict=True)}
    assert got == {(0, 0, 0, 0, 0): 2.0, (0, 0, 0, 0, 1): 1.0, (0, 1, 0, 0, 0): 1.0, (1, 0, 0, 0, 0): 1.0}
    assert x.feats.sum() == len(pts)
    check_unique(x)


def test_slice_returns_one_row_per_point():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(500, 3, generator=g) * 0.04 - 0.02
    frame = torch.randint(0, 3, (500,), generator=g)
    x = voxelize(pts, frame=frame)
    per_point = slice(x.replace(x.coords.double()))  # features = the voxel's own coordinates
    assert per_point.shape == (500, 5)
    want = torch.cat([torch.zeros(500, 1), torch.floor(pts / 0.005), frame[:, None].double()], 1)
    torch.testing.assert_close(per_point, want.double())
    counts = slice(x)[:, 0]
    assert all(counts[i] == (per_point == per_point[i]).all(1).sum() for i in range(0, 500, 50))


def test_voxelize_validates_inputs():
    with pytest.raises(ValueError, match=r"points: expected .*\(M, 3\)"):
        voxelize(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="frame"):
        voxelize(torch.zeros(4, 3), frame=torch.zeros(3, dtype=torch.long))
    with pytest.raises(ValueError, match="slice"):
        slice(SparseTensor(torch.zeros(1, 4, dtype=torch.long), torch.zeros(1, 1)))


def test_empty_points():
    x = voxelize(torch.zeros(0, 3), frame=torch.zeros(0, dtype=torch.long))
    assert x.coords.shape == (0, 5) and x.feats.shape == (0, 1)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_voxels_are_unique_and_parity_major(seed):
    rng = np.random.default_rng(seed)
    points = torch.from_numpy(rng.uniform(-0.05, 0.05, (300, 3)))
    x = voxelize(points, frame=torch.from_numpy(rng.integers(0, 4, 300)), voxel_size=0.01)
    assert len({tuple(r) for r in x.coords.tolist()}) == len(x)
    parity = index.parity_code(x.coords).long()
    assert bool((parity[1:] >= parity[:-1]).all())  # grouped by stride-2 offset...
    same = parity[1:] == parity[:-1]
    rows = x.coords.tolist()
    assert all(rows[i] < rows[i + 1] for i in range(len(rows) - 1) if same[i])  # ...lexicographic inside
