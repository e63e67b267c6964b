import numpy as np
import pytest
import torch

from tsgrasp.sparse import (
    BatchNorm,
    Conv,
    ConvTranspose,
    Dropout,
    ReLU,
    SparseTensor,
    cat,
    check_unique,
    global_pool,
    index,
    kernel_offsets,
    kmap,
)

from .helpers import random_tensor


def test_construction_validates_shapes_and_dtypes():
    c = torch.zeros(3, 5, dtype=torch.long)
    with pytest.raises(ValueError, match=r"coords: expected dtype torch.int64"):
        SparseTensor(c.int(), torch.zeros(3, 2))
    with pytest.raises(ValueError, match=r"coords: expected shape \(N, 4\)"):
        SparseTensor(torch.zeros(3, 3, dtype=torch.long), torch.zeros(3, 2))
    with pytest.raises(ValueError, match="feats: expected 3 rows"):
        SparseTensor(c, torch.zeros(4, 2))
    with pytest.raises(ValueError, match="feats: expected a floating"):
        SparseTensor(c, torch.zeros(3, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="duplicates"):
        check_unique(SparseTensor(c, torch.zeros(3, 2)))


def test_replace_shares_cache_and_dense_round_trip():
    x = random_tensor(np.random.default_rng(0), 4, 3, batch=2)
    y = x.replace(x.feats * 2)
    assert y.cache is x.cache and y.coords is x.coords
    dense, origin = x.to_dense()
    assert dense.shape[:2] == (2, 3)
    back = SparseTensor.from_dense(dense, origin)
    order = torch.from_numpy(np.lexsort(x.coords.numpy().T[::-1]))
    torch.testing.assert_close((back.coords, back.feats), (x.coords[order], x.feats[order]))


def test_kernel_offset_order_and_even_anchor():
    assert kernel_offsets(3, 2).tolist() == [
        [-1, -1],
        [-1, 0],
        [-1, 1],
        [0, -1],
        [0, 0],
        [0, 1],
        [1, -1],
        [1, 0],
        [1, 1],
    ]
    assert kernel_offsets(2, 2).tolist() == [[0, 0], [0, 1], [1, 0], [1, 1]]


def test_key_overflow_raises():
    c = torch.tensor([[0, 0, 0, 0, 0], [0, 2**20, 2**20, 2**20, 2**5]])
    with pytest.raises(ValueError, match="more than the 63 of an int64 key"):
        index.KeyLayout.fit(c)


def test_backends_build_identical_maps():
    x = random_tensor(np.random.default_rng(1), 4, 1, batch=2, extent=7)
    maps = [kmap.build_submanifold_map(x.cache, 3, backend) for backend in ("table", "sort", "table", "hash")]
    assert bool((index._scratch_table(1000, torch.int32, torch.device("cpu")) == -1).all())  # reset after use
    for m in maps[1:]:
        assert torch.equal(maps[0].in_idx, m.in_idx)
        assert torch.equal(maps[0].out_idx, m.out_idx)
        assert maps[0].bounds == m.bounds


def test_hash_table_finds_every_key_through_collisions():
    rng = np.random.default_rng(0)
    keys = torch.from_numpy(rng.choice(1 << 40, 3000, replace=False))
    # runs of consecutive keys (like time steps of one voxel) plus shifted copies force long probe chains
    keys = torch.unique(torch.cat([keys, keys[:500] + 1, keys[:500] + 2, torch.arange(700) * 4096]))
    table = index.HashTable(keys)
    queries = torch.cat([keys, keys + 3, torch.from_numpy(rng.integers(0, 1 << 41, 5000))])
    got = table.find(queries, table.hash(queries))
    row_of = {int(k): i for i, k in enumerate(keys)}
    want = torch.tensor([row_of.get(int(q), -1) for q in queries], dtype=got.dtype)
    assert torch.equal(got, want)


def test_modules_chain_as_unet_step():
    torch.manual_seed(0)
    x = random_tensor(np.random.default_rng(2), 4, 4, batch=2, extent=6, dtype=torch.float32)
    enc = torch.nn.Sequential(Conv(4, 8, 3), BatchNorm(8), ReLU(), Dropout(0.1))
    down, up = Conv(8, 16, 2, stride=2), ConvTranspose(16, 8, 2, stride=2)
    skip = enc(x)
    coarse = down(skip)
    assert coarse.stride == 2 and len(coarse) < len(x)
    out = cat(up(coarse, skip), skip)
    assert out.feats.shape == (len(x), 16) and out.cache is x.cache
    pooled = global_pool(out, "max")
    assert pooled.shape == (2, 16)
    (out.feats.sum() + pooled.sum()).backward()
    assert down.weight.grad is not None and enc[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="same coordinates"):
        cat(skip, coarse)
    with pytest.raises(ValueError, match="expected D=4 with 8 channels"):
        down(x)


def test_global_pool_mean_and_max():
    coords = torch.tensor([[0, 0, 0, 0], [0, 1, 0, 0], [2, 0, 0, 0]])
    x = SparseTensor(coords, torch.tensor([[1.0], [3.0], [-2.0]]))
    torch.testing.assert_close(global_pool(x), torch.tensor([[2.0], [0.0], [-2.0]]))
    torch.testing.assert_close(global_pool(x, "max"), torch.tensor([[3.0], [0.0], [-2.0]]))


def test_init_scales():
    conv = Conv(32, 64, 3, D=4)
    assert conv.weight.shape == (81, 32, 64)
    assert conv.weight.std().item() == pytest.approx((2 / (81 * 64)) ** 0.5, rel=0.05)
    up = ConvTranspose(64, 32, 2, stride=2, D=4)
    assert up.weight.std().item() == pytest.approx((2 / 64) ** 0.5, rel=0.05)
