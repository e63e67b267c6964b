import zlib

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tsgrasp.sparse import SparseTensor, apply_kernel_map, conv, conv_transpose, index, kmap

from . import oracle
from .helpers import random_coords, random_tensor, random_weight, sort_rows

# (D, kind, kernel, stride)
CASES = [
    *[(3, "sub", k, 1) for k in (1, 2, 3, 5)],
    *[(4, "sub", k, 1) for k in (1, 3)],
    *[(D, kind, k, 2) for D in (3, 4) for kind in ("strided", "transposed", "transposed-free") for k in (2, 3)],
    (3, "strided", 3, 3),
    (3, "transposed-free", 3, 3),
]


def _case_id(case):
    return "D{}-{}-k{}s{}".format(*case)


def run_case(rng, D, kind, k, s, c_in, c_out, batch, empty=False):
    """Engine result and oracle result, both as (coords, feats) sorted by row."""
    extent = 5 if D == 4 else 7
    x = random_tensor(rng, D, c_in, batch, extent)
    if empty:
        x = SparseTensor(x.coords[:0], x.feats[:0])
    W = random_weight(rng, k, D, c_in, c_out)
    if kind == "sub":
        y = conv(x, W, k)
        return (x.coords, y.feats), (x.coords, oracle.submanifold(x.coords, x.feats, W, k))
    if kind == "strided":
        y = conv(x, W, k, stride=s)
        return sort_rows(y.coords, y.feats), oracle.strided(x.coords, x.feats, W, k, s)
    # transposed: fine target x; coarse input either from a strided conv of x or built independently
    if kind == "transposed":
        coarse = conv(x.replace(x.feats[:, :1]), random_weight(rng, k, D, 1, c_in), k, stride=s)
    else:
        sites = oracle.strided_sites(x.coords, s)
        keep = torch.from_numpy(rng.random(len(sites)) < 0.8)  # also coarse sites with no fine child missing
        sites = sites[keep]
        coarse = SparseTensor(sites, torch.from_numpy(rng.normal(size=(len(sites), c_in))), stride=s)
    y = conv_transpose(coarse, W, k, s, target=x)
    want = oracle.transposed(coarse.coords, coarse.feats, W, k, s, x.coords)
    return (x.coords, y.feats), (x.coords, want)


@pytest.mark.parametrize("batch", [1, 2])
@pytest.mark.parametrize(("c_in", "c_out"), [(1, 3), (3, 2)])
@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_conv_matches_dense_oracle(case, c_in, c_out, batch):
    rng = np.random.default_rng(zlib.crc32(repr((case, c_in, batch)).encode()))
    (coords, got), (want_coords, want) = run_case(rng, *case, c_in, c_out, batch)
    torch.testing.assert_close((coords, got), (want_coords, want))


@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_conv_empty_input(case):
    rng = np.random.default_rng(1)
    (coords, got), (want_coords, want) = run_case(rng, *case, 2, 3, 1, empty=True)
    torch.testing.assert_close((coords, got), (want_coords, want))


@pytest.mark.parametrize("backend", ["hash", "sort"])
@pytest.mark.parametrize("case", [(4, "sub", 3, 1), (4, "strided", 3, 2), (4, "transposed-free", 2, 2)], ids=_case_id)
def test_large_box_backends_match_oracle(case, backend, monkeypatch):
    monkeypatch.setattr(index, "TABLE_MAX_CELLS", 0)
    monkeypatch.setattr(index, "LARGE_BOX_BACKEND", backend)
    rng = np.random.default_rng(2)
    (coords, got), (want_coords, want) = run_case(rng, *case, 2, 3, 2)
    torch.testing.assert_close((coords, got), (want_coords, want))


def test_maps_are_cached_and_shared():
    rng = np.random.default_rng(3)
    x = random_tensor(rng, 4, 2)
    W3, W2 = random_weight(rng, 3, 4, 2, 2), random_weight(rng, 2, 4, 2, 2)
    y = conv(x, W3, 3)
    assert y.cache is x.cache and len(x.cache.maps) == 1
    conv(y, W3, 3)
    assert len(x.cache.maps) == 1
    down = conv(x, W2, 2, stride=2)
    assert down.cache is conv(y, W2, 2, stride=2).cache
    up = conv_transpose(down, W2, 2, 2, target=x)
    assert up.cache is x.cache and len(x.cache.maps) == 2  # the transpose reused the strided map


# ---- gradients ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case",
    [
        (3, "sub", 3, 1),
        (4, "sub", 3, 1),
        (4, "strided", 2, 2),
        (3, "strided", 3, 2),
        (4, "transposed", 2, 2),
        (3, "transposed-free", 3, 2),
    ],
    ids=_case_id,
)
def test_gradcheck(case):
    D, kind, k, s = case
    rng = np.random.default_rng(4)
    x = random_tensor(rng, D, 2, extent=3, density=0.5)
    W = random_weight(rng, k, D, 2, 2).requires_grad_()
    feats = x.feats.clone().requires_grad_()
    if kind == "sub":
        fn = lambda f, w: conv(x.replace(f), w, k).feats  # noqa: E731
    elif kind == "strided":
        fn = lambda f, w: conv(x.replace(f), w, k, stride=s).feats  # noqa: E731
    else:
        sites = oracle.strided_sites(x.coords, s)
        coarse = SparseTensor(sites, torch.from_numpy(rng.normal(size=(len(sites), 2))), stride=s)
        feats = coarse.feats.clone().requires_grad_()
        fn = lambda f, w: conv_transpose(coarse.replace(f), w, k, s, target=x).feats  # noqa: E731
    assert torch.autograd.gradcheck(fn, (feats, W), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("kind", ["sub", "strided"])
def test_gradcheck_single_channel_input(kind):
    """The 1-channel forward (the stem's voxel counts) takes the im2col path; its gradients must match."""
    rng = np.random.default_rng(6)
    x = random_tensor(rng, 4, 1, extent=3, density=0.5)
    k, s = (3, 1) if kind == "sub" else (2, 2)
    W = random_weight(rng, k, 4, 1, 2).requires_grad_()
    feats = x.feats.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda f, w: conv(x.replace(f), w, k, stride=s).feats, (feats, W), eps=1e-6)


# ---- properties --------------------------------------------------------------------------------------------

seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=8, deadline=None)
@given(seeds, st.sampled_from([(4, 3, 1), (4, 2, 2), (3, 3, 2)]))
def test_output_independent_of_row_order(seed, dks):
    D, k, s = dks
    rng = np.random.default_rng(seed)
    x = random_tensor(rng, D, 2, batch=2, extent=5)
    W = random_weight(rng, k, D, 2, 3)
    perm = torch.from_numpy(rng.permutation(len(x)))
    xp = SparseTensor(x.coords[perm], x.feats[perm])
    y, yp = conv(x, W, k, stride=s), conv(xp, W, k, stride=s)
    if s == 1:
        torch.testing.assert_close(yp.feats, y.feats[perm])
    else:
        torch.testing.assert_close(sort_rows(yp.coords, yp.feats), sort_rows(y.coords, y.feats))
        up, upp = conv_transpose(y, W.transpose(1, 2), k, s, x), conv_transpose(yp, W.transpose(1, 2), k, s, xp)
        torch.testing.assert_close(upp.feats, up.feats[perm])


@settings(max_examples=8, deadline=None)
@given(seeds, st.sampled_from([(4, 3, 1), (4, 2, 2), (3, 3, 2)]))
def test_batches_never_interact(seed, dks):
    D, k, s = dks
    rng = np.random.default_rng(seed)
    a = random_tensor(rng, D, 2, batch=1, extent=5)
    b = random_tensor(rng, D, 2, batch=1, extent=5)
    other = random_coords(rng, D, 1, extent=5)
    b_coords, other = b.coords.clone(), other.clone()
    b_coords[:, 0] = other[:, 0] = 1
    W = random_weight(rng, k, D, 2, 3)
    pair1 = SparseTensor(torch.cat([a.coords, b_coords]), torch.cat([a.feats, b.feats]))
    pair2 = SparseTensor(torch.cat([a.coords, other]), torch.cat([a.feats, torch.ones(len(other), 2).double()]))
    y1, y2 = conv(pair1, W, k, stride=s), conv(pair2, W, k, stride=s)
    alone = conv(a, W, k, stride=s)
    for y in (y1, y2):
        mine = y.coords[:, 0] == 0
        torch.testing.assert_close((y.coords[mine], y.feats[mine]), (alone.coords, alone.feats))


@settings(max_examples=8, deadline=None)
@given(seeds, st.sampled_from([(4, 3, 1), (4, 2, 2), (4, 3, 2), (3, 3, 2)]), st.lists(st.integers(-4, 4), min_size=4))
def test_shift_by_stride_multiple_shifts_output(seed, dks, shift):
    D, k, s = dks
    rng = np.random.default_rng(seed)
    x = random_tensor(rng, D, 2, batch=2, extent=5)
    W = random_weight(rng, k, D, 2, 3)
    m = torch.tensor([0, *shift[:D]])
    xs = SparseTensor(x.coords + s * m, x.feats)
    y, ys = conv(x, W, k, stride=s), conv(xs, W, k, stride=s)
    # as sets of (site, features): the row order is parity-major, which an odd coarse shift permutes
    torch.testing.assert_close(sort_rows(ys.coords, ys.feats), sort_rows(y.coords + m, y.feats))


# ---- CUDA ----------------------------------------------------------------------------------------------------


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("case", [(4, "sub", 3, 1), (4, "strided", 2, 2), (4, "strided", 3, 2)], ids=_case_id)
def test_cuda_matches_cpu(case):
    D, kind, k, s = case
    rng = np.random.default_rng(5)
    x = random_tensor(rng, D, 3, batch=2, extent=6)
    W = random_weight(rng, k, D, 3, 4)
    y = conv(x, W, k, stride=s)
    xc = x.to("cuda")
    Wc = W.cuda().requires_grad_()
    yc = conv(xc, Wc, k, stride=s)
    torch.testing.assert_close((yc.coords.cpu(), yc.feats.cpu()), (y.coords, y.feats))
    yc.feats.square().sum().backward()
    Wg = W.clone().requires_grad_()
    conv(x, Wg, k, stride=s).feats.square().sum().backward()
    torch.testing.assert_close(Wc.grad.cpu(), Wg.grad)


@pytest.mark.parametrize("kind", ["sub", "transposed"])
def test_restricted_map_computes_the_selected_outputs_from_their_support(kind):
    rng = np.random.default_rng(5)
    x = random_tensor(rng, 4, 3, batch=2, extent=5)
    if kind == "sub":
        km, feats, W = kmap.submanifold_map(x.cache, 3), x.feats, random_weight(rng, 3, 4, 3, 2)
    else:
        coarse = conv(x, random_weight(rng, 2, 4, 3, 3), 2, stride=2)
        km, feats = kmap.strided_map(x.cache, coarse.cache, 2, 2).transposed(), coarse.feats
        W = random_weight(rng, 2, 4, 3, 2)
    full = apply_kernel_map(feats, W, km)
    out_rows = torch.from_numpy(np.flatnonzero(rng.random(km.n_out) < 0.3))
    sub, in_rows = km.restricted(out_rows)
    pairs_read = km.in_idx[torch.isin(km.out_idx.long(), out_rows)].long()
    if km.identity is not None:
        pairs_read = torch.cat([pairs_read, out_rows])
    assert torch.equal(in_rows, torch.unique(pairs_read))  # exactly the inputs those outputs read
    torch.testing.assert_close(apply_kernel_map(feats[in_rows], W, sub), full[out_rows])


def parity_major(x: SparseTensor) -> SparseTensor:
    """``x`` with its rows in the order voxelize and downsample emit (index.unique_rows)."""
    rows, inverse = index.unique_rows(x.coords)
    feats = torch.empty_like(x.feats)
    feats[inverse] = x.feats
    return SparseTensor(rows, feats, x.stride)


@pytest.mark.parametrize("D", [3, 4])
def test_parity_major_rows_give_sequential_down_and_up_maps(D):
    rng = np.random.default_rng(7)
    x = parity_major(random_tensor(rng, D, 3, batch=2, extent=6))
    W_down, W_up = random_weight(rng, 2, D, 3, 4), random_weight(rng, 2, D, 4, 2)
    down = conv(x, W_down, 2, stride=2)
    km = kmap.strided_map(x.cache, down.cache, 2, 2)
    assert km.in_sequential and km.transposed().out_sequential
    torch.testing.assert_close(sort_rows(down.coords, down.feats), oracle.strided(x.coords, x.feats, W_down, 2, 2))
    up = conv_transpose(down, W_up, 2, 2, target=x)
    torch.testing.assert_close(up.feats, oracle.transposed(down.coords, down.feats, W_up, 2, 2, x.coords))
    feats, W = x.feats.clone().requires_grad_(), W_down.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda f, w: conv(x.replace(f), w, 2, stride=2).feats, (feats, W), eps=1e-6)
    c, Wu = down.feats.clone().requires_grad_(), W_up.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda f, w: conv_transpose(down.replace(f), w, 2, 2, x).feats, (c, Wu), eps=1e-6)


# ---- bf16 ----------------------------------------------------------------------------------------------------

BF16_EPS = 2.0**-8  # one bf16 ulp, relatively (8 significant bits)
BF16_TOL = 3 * BF16_EPS
"""Operands rounded to nearest (ε/2 each) and a bf16 matmul result within one ulp (measured: oneDNN's AMX
kernel's bf16 outputs are off by up to ε, not ε/2), relative to ``Σ |feats| |W|``."""


def bf16_bound(case, x, W, coarse=None):
    """``Σ |feats| |W|`` at each output, what the rounding errors of the products are relative to."""
    D, kind, k, s = case
    if kind == "sub":
        return oracle.submanifold(x.coords, x.feats.abs(), W.abs(), k)
    if kind == "strided":
        return oracle.strided(x.coords, x.feats.abs(), W.abs(), k, s)[1]
    return oracle.transposed(coarse.coords, coarse.feats.abs(), W.abs(), k, s, x.coords)


@pytest.mark.parametrize("c_in", [1, 3])
@pytest.mark.parametrize("case", [(4, "sub", 3, 1), (3, "sub", 3, 1), (4, "strided", 2, 2), (3, "strided", 3, 2),
                                  (4, "transposed", 2, 2), (3, "transposed", 3, 2)], ids=_case_id)
def test_bf16_autocast_conv_matches_the_oracle_within_bf16_rounding(case, c_in):
    D, kind, k, s = case
    rng = np.random.default_rng(zlib.crc32(repr((case, c_in)).encode()))
    x = random_tensor(rng, D, c_in, batch=2, extent=5, dtype=torch.float32)
    W = random_weight(rng, k, D, c_in, 4, dtype=torch.float32)
    coarse = None
    if kind == "transposed":
        sites = oracle.strided_sites(x.coords, s)
        coarse = SparseTensor(sites, torch.from_numpy(rng.normal(size=(len(sites), c_in))).float(), stride=s)
    def run():
        if kind == "sub":
            return conv(x, W, k).feats
        if kind == "strided":
            return sort_rows(*(lambda y: (y.coords, y.feats))(conv(x, W, k, stride=s)))[1]
        return conv_transpose(coarse, W, k, s, target=x).feats
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = run()
    fp32 = run()
    x64, W64 = SparseTensor(x.coords, x.feats.double()), W.double()
    c64 = None if coarse is None else SparseTensor(coarse.coords, coarse.feats.double(), stride=s)
    want = {"sub": lambda: oracle.submanifold(x.coords, x64.feats, W64, k),
            "strided": lambda: oracle.strided(x.coords, x64.feats, W64, k, s)[1],
            "transposed": lambda: oracle.transposed(c64.coords, c64.feats, W64, k, s, x.coords)}[kind]()
    assert got.dtype == torch.float32  # fp32 in, fp32 out: only the products are bf16
    err = (got.double() - want).abs()
    assert bool((err <= BF16_TOL * bf16_bound(case, x64, W64, c64) + 1e-6).all())
    assert float((got - fp32).abs().max()) > 0  # the bf16 path really ran


@pytest.mark.parametrize("case", [(4, "sub", 3, 1), (4, "strided", 2, 2), (4, "transposed", 2, 2)], ids=_case_id)
def test_bf16_autocast_gradients_match_fp32_within_bf16_rounding(case):
    D, kind, k, s = case
    rng = np.random.default_rng(11)
    x = random_tensor(rng, D, 3, batch=2, extent=5, dtype=torch.float32)
    if kind == "transposed":
        sites = oracle.strided_sites(x.coords, s)
        src = SparseTensor(sites, torch.from_numpy(rng.normal(size=(len(sites), 3))).float(), stride=s)
    else:
        src = x
    W0 = random_weight(rng, k, D, 3, 4, dtype=torch.float32)
    probe = torch.from_numpy(rng.normal(size=(len(x) if kind != "strided" else len(oracle.strided_sites(x.coords, s)),
                                              4))).float()

    def grads(bf16: bool):
        f, W = src.feats.clone().requires_grad_(), W0.clone().requires_grad_()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            if kind == "transposed":
                y = conv_transpose(src.replace(f), W, k, s, target=x).feats
            else:
                y = conv(src.replace(f), W, k, stride=s).feats
        (y * probe).sum().backward()
        return f.grad, W.grad

    (gf, gw), (rf, rw) = grads(True), grads(False)
    assert gf.dtype == gw.dtype == torch.float32  # fp32 master weights get fp32 gradients
    for got, ref in ((gf, rf), (gw, rw)):
        rel = float((got - ref).norm() / ref.norm())
        assert 0 < rel < 4 * BF16_EPS


def test_bf16_sums_over_offsets_in_fp32():
    """Centre weight 1 and 80 neighbour weights of 2^-9 on all-ones features: bf16 holds every operand and
    product exactly, but a bf16 running sum would stay at 1 (1 + 2^-9 rounds to 1); fp32 gives 1 + 80·2^-9."""
    grid = torch.stack(torch.meshgrid(*[torch.arange(3)] * 4, indexing="ij"), -1).reshape(-1, 4)
    x = SparseTensor(torch.cat([torch.zeros(81, 1, dtype=torch.long), grid], 1), torch.ones(81, 2))
    W = torch.full((81, 2, 1), 2.0**-9)
    W[:, 1] = 0
    W[40] = torch.tensor([[1.0], [0.0]])  # the centre offset of a 3^4 kernel
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = conv(x, W, 3).feats
    centre = int(((x.coords[:, 1:] == 1).all(1)).nonzero())
    assert float(y[centre, 0]) == 1 + 80 * 2.0**-9


def test_bf16_without_autocast_keeps_bf16_activations():
    rng = np.random.default_rng(12)
    x = random_tensor(rng, 4, 3, extent=4, dtype=torch.bfloat16)
    W = random_weight(rng, 3, 4, 3, 2, dtype=torch.float32)  # an fp32 master weight is cast per call
    y = conv(x, W, 3)
    assert y.feats.dtype == torch.bfloat16
    want = oracle.submanifold(x.coords, x.feats.double(), W.bfloat16().double(), 3)
    bound = oracle.submanifold(x.coords, x.feats.double().abs(), W.bfloat16().double().abs(), 3)
    assert bool(((y.feats.double() - want).abs() <= BF16_TOL * bound + 1e-6).all())
    with pytest.raises(ValueError, match="expected dtype torch.float64"):
        conv(random_tensor(rng, 4, 3, extent=4), W, 3)


def zero_time_taps(W: torch.Tensor, k: int) -> torch.Tensor:
    W = W.clone()
    W[kmap.kernel_offsets(k, 4)[:, 3] != 0] = 0
    return W


@pytest.mark.parametrize("backend", ["table", "hash", "sort"])
@pytest.mark.parametrize("c_in", [1, 3])  # 1: the stem's im2col path
@pytest.mark.parametrize("k", [3, 2])
def test_conv_without_time_taps_is_the_conv_with_those_taps_zeroed(k, c_in, backend, monkeypatch):
    if backend != "table":
        monkeypatch.setattr(index, "TABLE_MAX_CELLS", 0)
        monkeypatch.setattr(index, "LARGE_BOX_BACKEND", backend)
    rng = np.random.default_rng(11 + k + c_in)
    x = random_tensor(rng, 4, c_in, batch=2, extent=5, density=0.4)
    W = random_weight(rng, k, 4, c_in, 2)
    got = conv(x, W, k, time_taps=False).feats
    torch.testing.assert_close(got, oracle.submanifold(x.coords, x.feats, zero_time_taps(W, k), k))
    # the taps the map leaves out do reach other frames' sites here, so leaving them out is not vacuous
    assert (conv(x, W, k).feats - got).abs().max() > 1e-3
    km = kmap.submanifold_map(x.cache, k, time_taps=False)
    t = kmap.kernel_offsets(k, 4)[:, 3]
    assert all(km.bounds[j] == km.bounds[j + 1] for j in (t != 0).nonzero()[:, 0].tolist())


def test_conv_without_time_taps_has_no_gradient_on_them():
    rng = np.random.default_rng(12)
    x = random_tensor(rng, 4, 2, extent=3, density=0.5)
    W = random_weight(rng, 3, 4, 2, 2).requires_grad_()
    feats = x.feats.clone().requires_grad_()
    fn = lambda f, w: conv(x.replace(f), w, 3, time_taps=False).feats  # noqa: E731
    assert torch.autograd.gradcheck(fn, (feats, W), eps=1e-6, atol=1e-5)
    fn(feats, W).square().sum().backward()
    taps = kmap.kernel_offsets(3, 4)[:, 3] != 0
    assert W.grad[taps].abs().max() == 0 and W.grad[~taps].abs().max() > 0


def test_time_taps_can_only_be_dropped_from_4d_submanifold_convs():
    rng = np.random.default_rng(13)
    x3, x4 = random_tensor(rng, 3, 2), random_tensor(rng, 4, 2)
    with pytest.raises(ValueError, match="4-D"):
        conv(x3, random_weight(rng, 3, 3, 2, 2), 3, time_taps=False)
    with pytest.raises(ValueError, match="submanifold"):
        conv(x4, random_weight(rng, 2, 4, 2, 2), 2, stride=2, time_taps=False)
