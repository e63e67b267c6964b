import numpy as np
import pytest
import torch

from tsgrasp.sparse import apply_kernel_map, conv, implicit, kmap
from tsgrasp.sparse.conv import weight_grad

from .helpers import random_tensor, random_weight


def maps(rng):
    """A submanifold map, a strided map, a transposed map and a restricted submanifold map of one tensor."""
    x = random_tensor(rng, 4, 3, batch=2, extent=5)
    coarse = conv(x, random_weight(rng, 2, 4, 3, 3), 2, stride=2)
    sub = kmap.submanifold_map(x.cache, 3)
    rows = torch.from_numpy(np.flatnonzero(rng.random(len(x)) < 0.4))
    return {
        "sub": (sub, x.feats),
        "strided-k3": (kmap.build_strided_map(x.cache, coarse.cache, 3, 2), x.feats),
        "transposed-k3": (kmap.build_strided_map(x.cache, coarse.cache, 3, 2).transposed(), coarse.feats),
        "restricted": (sub.restricted(rows)[0], x.feats[sub.restricted(rows)[1]]),
    }


@pytest.mark.parametrize("block", [4, 1024])
@pytest.mark.parametrize("name", ["sub", "strided-k3", "transposed-k3", "restricted"])
def test_implicit_conv_and_weight_grad_equal_the_offset_by_offset_path(name, block, monkeypatch):
    monkeypatch.setattr(implicit, "BLOCK_ROWS", block)  # small blocks leave offsets out of some blocks
    rng = np.random.default_rng(3)
    km, feats = maps(rng)[name]
    W = random_weight(rng, 3, 4, 3, 5)
    torch.testing.assert_close(implicit.implicit_conv(feats, W, km), apply_kernel_map(feats, W, km))
    grad_out = torch.from_numpy(rng.normal(size=(km.n_out, 5)))
    got = implicit.implicit_weight_grad(feats.float(), grad_out.float(), km)
    torch.testing.assert_close(got, weight_grad(feats, grad_out, km, W.shape).float(), rtol=1e-4, atol=1e-4)
    if block == 4 and name == "sub":
        assert any(o is not None for o in implicit.neighbour_table(km).offsets)  # pruning was exercised


def test_neighbour_table_lists_each_pair_once_and_pads_the_rest():
    rng = np.random.default_rng(4)
    km, _ = maps(rng)["sub"]
    table = implicit.neighbour_table(km)
    assert table is implicit.neighbour_table(km)  # built once per map
    rows = table.rows
    assert rows.shape == (km.volume, km.n_out)
    assert int((rows != km.n_in).sum()) == km.n_pairs
    k = 0 if km.bounds[1] > 0 else int(np.flatnonzero(np.diff(km.bounds))[0])
    seg = slice(km.bounds[k], km.bounds[k + 1])
    assert torch.equal(rows[k][km.out_idx[seg].long()], km.in_idx[seg])
