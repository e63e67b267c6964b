"""Sparse convolution as gather → matmul → scatter-add over a :class:`~tsgrasp.sparse.kmap.KernelMap`.

For each kernel offset ``k`` with pairs ``(in_idx, out_idx)``: ``out[out_idx] += feats[in_idx] @ W[k]``; the
identity offset of a submanifold map is one dense ``feats @ W[centre]``. Weights are ``(K, C_in, C_out)``
with ``K = kernel_size**D`` in the order of :func:`~tsgrasp.sparse.kmap.kernel_offsets`.

Gradients come from a custom ``autograd.Function`` whose backward is the same loop over the transposed map
(``grad_in = conv(grad_out, W^T)``; for odd submanifold maps the map itself with reversed offsets) plus
``grad_W[k] = feats[in_idx]^T @ grad_out[out_idx]``. It keeps no gathered features alive between forward
and backward (autograd through ``index_select`` would store one ``(pairs, C_in)`` copy per layer).

Scatter: ``index_add_`` of the products measured 2-3x slower on CPU than adding them with one CSR
sparse-dense product per group of offsets (:meth:`KernelMap.scatter_plan`); maps whose outputs each get
exactly one pair (transposes of non-overlapping strided maps) gather the products back into output order
with the map's inverse permutation (faster than scattering them with ``index_copy_``).

Precision: products are computed in the dtype :func:`compute_dtype` picks (the ``torch.autocast`` dtype where
autocast is on, so a bf16 autocast region reaches these convolutions, else the input's), and summed over
offsets in fp32 when that dtype is bf16/fp16 (:func:`accumulate_dtype`): a 3^4 submanifold output adds up
to 81 products, and bf16's 8-bit mantissa would lose the small ones. The result comes back in the input's
dtype, so fp32 activations stay fp32 between layers (batch norm, residual sums) and only the gathers and
matmuls run in bf16. Gradients follow the same rule. MKL's CSR product has no bf16 kernel: bf16 products
are converted to fp32 before it.

Scratch: on CPU the gathered rows and the products live in per-thread buffers reused by every call
(:func:`~tsgrasp.sparse.scratch.scratch`).
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from .implicit import implicit_conv, implicit_weight_grad
from .kmap import KernelMap, downsample, strided_map, submanifold_map
from .scratch import scratch
from .tensor import SparseTensor

log = logging.getLogger(__name__)


def gather(feats: Tensor, idx: Tensor, slot: str) -> Tensor:
    """``feats[idx]`` written into scratch ``slot``."""
    return torch.index_select(feats, 0, idx, out=scratch(slot, idx.shape[0], feats.shape[1], feats))


GATHER_BYTES = 1 << 19
"""Size of the gathered block multiplied at once on CPU: small enough to stay in L2 between the gather and
the matmul (benchmark transposed conv: 5.4 ms for gather + mm in 512 kB blocks vs 6.2 ms in one block)."""


def gather_mm(feats: Tensor, idx: Tensor, weight: Tensor, out: Tensor) -> None:
    """``out = feats[idx] @ weight``, gathering ``feats`` block by block."""
    n = idx.shape[0]
    step = n if feats.device.type != "cpu" else max(256, GATHER_BYTES // max(1, feats.shape[1] * feats.element_size()))
    if n <= step:  # one block: no slicing (a push runs thousands of these on small maps)
        torch.mm(torch.index_select(feats, 0, idx, out=scratch("gathered", n, feats.shape[1], feats)), weight, out=out)
        return
    buf = scratch("gathered", step, feats.shape[1], feats)
    for s in range(0, n, step):
        rows = idx[s : s + step]
        torch.mm(torch.index_select(feats, 0, rows, out=buf[: rows.shape[0]]), weight, out=out[s : s + step])


LOW_PRECISION = (torch.bfloat16, torch.float16)


def accumulate_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype products of ``dtype`` are summed in: fp32 for bf16/fp16, else ``dtype`` itself."""
    return torch.float32 if dtype in LOW_PRECISION else dtype


def compute_dtype(feats: Tensor) -> torch.dtype:
    """The dtype a convolution of ``feats`` multiplies in: the autocast dtype when autocast is enabled for
    ``feats``' device and ``feats`` is fp32 (autocast leaves fp64 alone, as it does for ``torch.mm``), else
    ``feats.dtype``."""
    device = feats.device.type
    if feats.dtype == torch.float32 and torch.is_autocast_enabled(device):
        return torch.get_autocast_dtype(device)
    return feats.dtype


def apply_kernel_map(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """``out (n_out, C_out)`` with ``out[o] = Σ_k Σ_{(i, o) in map k} feats[i] @ weight[k]`` (no autograd).

    ``feats`` and ``weight`` share one dtype, the products' dtype; ``out`` is in :func:`accumulate_dtype` of it.
    Per group of offsets (:meth:`KernelMap.scatter_plan`): gather ``feats[in_k]``, multiply by ``W[k]`` into
    one buffer, then add the buffer into ``out`` with one CSR product (module docstring).
    """
    c_out, acc = weight.shape[2], accumulate_dtype(feats.dtype)
    b, w = kmap.bounds, weight.unbind(0)  # one call for the K views, not K selects
    if kmap.out_once:  # a permutation of the products: no accumulation, gather them into output order
        sequential = kmap.out_sequential  # products already in output order: write them in place
        products = feats.new_empty((kmap.n_out, c_out)) if sequential else scratch("products", kmap.n_out, c_out, feats)
        for k, (idx, rows) in enumerate(zip(kmap.in_views(), products.split(kmap.counts), strict=True)):
            if len(idx):
                gather_mm(feats, idx, w[k], rows)
        return (products if sequential else products.index_select(0, kmap.out_order())).to(acc)
    if feats.shape[1] == 1 and kmap.n_out * kmap.volume <= IM2COL_MAX_ELEMS:
        return im2col_conv(feats, weight, kmap).to(acc)
    if uses_implicit(feats, kmap):
        return implicit_conv(feats, weight, kmap).to(acc)
    if kmap.identity is not None:
        out = (feats @ w[kmap.identity]).to(acc)
    else:
        out = feats.new_zeros((kmap.n_out, c_out), dtype=acc)
    views = None if kmap.in_sequential else kmap.in_views()
    for g in kmap.scatter_plan():
        products = scratch("products", g.stop - g.start, c_out, feats)
        for k, rows in zip(range(g.k0, g.k1), products.split(kmap.counts[g.k0 : g.k1]), strict=True):
            if not len(rows):
                continue
            if views is None:  # offset k reads a contiguous run of input rows
                torch.mm(feats[b[k] : b[k + 1]], w[k], out=rows)
            else:
                gather_mm(feats, views[k], w[k], rows)
        if products.dtype != acc:  # no low-precision CSR kernel, and the sum must not round to 8 bits
            products = scratch("products_acc", products.shape[0], c_out, out).copy_(products)
        out.addmm_(g.matrix(kmap.n_out, acc), products)
    return out


def uses_implicit(feats: Tensor, kmap: KernelMap) -> bool:
    """Low-precision products of a map that accumulates (not a permutation, not a contiguous read) go through
    :mod:`.implicit`, which sums them inside one product per block instead of converting them for a scatter."""
    if feats.dtype not in LOW_PRECISION or kmap.out_once or kmap.in_sequential:
        return False
    return kmap.bounds[-1] > 0  # a map of the identity alone (1 x 1 convolutions) is one plain product


IM2COL_MAX_ELEMS = 1 << 25
"""Largest ``(n_out, K)`` neighbour matrix :func:`im2col_conv` builds (128 MB of float32)."""


def im2col_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """Single-channel input (the voxel counts entering the stem): scatter each output's neighbours into a
    dense neighbour matrix and multiply once by ``weight (K, 1, C_out)``. A per-offset matmul with an inner
    dimension of 1 is all overhead, and the map's scatter plan is not needed (the TSGrasp-4 stem on a
    155k-voxel window: 48 ms with plan and per-offset products, 10 ms here). The matrix is stored
    ``(K', n_out)`` so each offset scatters into one contiguous row (twice as fast as columns of
    ``(n_out, K')``); K' counts only the offsets that read something."""
    b, values = kmap.bounds, feats[:, 0]
    # a 4-D kernel without time taps reads 27 of its 81 offsets (kernel 3): rows of zeros would triple the product
    used = [k for k in range(kmap.volume) if b[k] < b[k + 1] or k == kmap.identity]
    cols = feats.new_zeros((len(used), kmap.n_out))
    for row, k in enumerate(used):
        if k == kmap.identity:
            cols[row] = values
        else:
            rows = slice(b[k], b[k + 1])
            cols[row].index_copy_(0, kmap.out_idx[rows].long(), values.index_select(0, kmap.in_idx[rows]))
    return cols.t() @ weight[used, 0, :]


def weight_grad(feats: Tensor, grad_out: Tensor, kmap: KernelMap, shape: torch.Size) -> Tensor:
    """``grad_W[k] = feats[in_k]^T @ grad_out[out_k]`` for every offset, in :func:`accumulate_dtype`."""
    if uses_implicit(feats, kmap):
        return implicit_weight_grad(feats, grad_out, kmap)
    grad = feats.new_zeros(shape, dtype=accumulate_dtype(feats.dtype))
    if kmap.identity is not None:
        grad[kmap.identity] = feats.T @ grad_out
    b = kmap.bounds
    for k in range(kmap.volume):
        if b[k] == b[k + 1]:
            continue
        rows = slice(b[k], b[k + 1])
        gathered = feats[rows] if kmap.in_sequential else gather(feats, kmap.in_idx[rows], "gathered")
        gathered_grad = gather(grad_out, kmap.out_idx[rows], "products")
        if grad.dtype == feats.dtype:
            torch.mm(gathered.T, gathered_grad, out=grad[k])
        else:  # the matmul sums its pairs in fp32 internally; only its (C_in, C_out) result is rounded
            grad[k] = gathered.T @ gathered_grad
    return grad


def input_grad(grad_out: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """``grad_in = conv(grad_out, W^T)`` over the transposed map (for symmetric maps: the same map with the
    offsets reversed, which reuses its scatter plan)."""
    if kmap.symmetric:
        return apply_kernel_map(grad_out, weight.flip(0).transpose(1, 2), kmap)
    return apply_kernel_map(grad_out, weight.transpose(1, 2), kmap.transposed())


class _KernelMapConv(torch.autograd.Function):
    @staticmethod
    def forward(ctx, feats: Tensor, weight: Tensor, kmap: KernelMap, dtype: torch.dtype) -> Tensor:  # type: ignore[override]
        # the low-precision copies are what backward needs: saving them halves the memory kept per layer
        f, w = feats.to(dtype), weight.to(dtype)
        ctx.save_for_backward(f, w)
        ctx.kmap, ctx.dtypes = kmap, (feats.dtype, weight.dtype)
        return apply_kernel_map(f, w, kmap).to(feats.dtype)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: Tensor) -> tuple[Tensor | None, Tensor | None, None, None]:  # type: ignore[override]
        feats, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        feats_dtype, weight_dtype = ctx.dtypes
        grad_out = grad_out.to(feats.dtype).contiguous()
        grad_feats = grad_weight = None
        if ctx.needs_input_grad[0]:
            grad_feats = input_grad(grad_out, weight, kmap).to(feats_dtype)
        if ctx.needs_input_grad[1]:
            grad_weight = weight_grad(feats, grad_out, kmap, weight.shape).to(weight_dtype)
        return grad_feats, grad_weight, None, None


def sparse_conv(feats: Tensor, weight: Tensor, kmap: KernelMap) -> Tensor:
    """Differentiable convolution of ``feats (n_in, C_in)`` by ``weight (K, C_in, C_out)`` over ``kmap``.

    Products in :func:`compute_dtype` (bf16 inside a bf16 autocast region), sums in fp32 for bf16/fp16, the
    result and the gradients in the dtypes of ``feats`` and ``weight``. ``weight`` must have ``feats``' dtype
    unless the products are low precision (then an fp32 master weight is cast per call).
    """
    if weight.ndim != 3 or weight.shape[0] != kmap.volume or weight.shape[1] != feats.shape[1]:
        want = f"({kmap.volume}, {feats.shape[1]}, C_out)"
        raise ValueError(f"weight: expected shape {want}, got {tuple(weight.shape)}")
    if feats.shape[0] != kmap.n_in:
        raise ValueError(f"feats: expected {kmap.n_in} rows (kernel map inputs), got {feats.shape[0]}")
    dtype = compute_dtype(feats)
    if weight.dtype != feats.dtype and (dtype not in LOW_PRECISION or not weight.is_floating_point()):
        raise ValueError(f"weight: expected dtype {feats.dtype} (feats), got {weight.dtype}")
    if not (torch.is_grad_enabled() and (feats.requires_grad or weight.requires_grad)):
        # nothing to differentiate (inference): the forward alone, without recording an autograd node per layer
        return apply_kernel_map(feats.to(dtype), weight.to(dtype), kmap).to(feats.dtype)
    return _KernelMapConv.apply(feats, weight, kmap, dtype)


def _check_kernel(x: SparseTensor, weight: Tensor, kernel_size: int) -> None:
    K = kernel_size**x.D
    if weight.ndim != 3 or weight.shape[:2] != (K, x.feats.shape[1]):
        want = f"({K}, {x.feats.shape[1]}, C_out)"
        got = tuple(weight.shape)
        raise ValueError(f"weight: expected shape {want} for kernel {kernel_size} in D={x.D}, got {got}")


def conv(
    x: SparseTensor, weight: Tensor, kernel_size: int, stride: int = 1, bias: Tensor | None = None,
    time_taps: bool = True,
) -> SparseTensor:
    """Sparse convolution of ``x`` by ``weight (kernel_size**D, C_in, C_out)``.

    ``stride == 1``: submanifold (output on ``x``'s sites, sharing its cache). ``stride > 1``: output on
    ``unique(floor(c / stride))`` at tensor stride ``x.stride * stride``, reading ``stride·o + d``.
    ``time_taps=False`` (submanifold, 4-D): read only offsets with ``d_t = 0`` (each site's own frame).
    """
    _check_kernel(x, weight, kernel_size)
    if stride < 1:
        raise ValueError(f"stride: expected >= 1, got {stride}")
    if not time_taps and stride != 1:
        raise ValueError(f"time_taps=False: expected a submanifold (stride 1) convolution, got stride {stride}")
    if stride == 1:
        out = sparse_conv(x.feats, weight, submanifold_map(x.cache, kernel_size, time_taps))
        y = x.replace(out)
    else:
        coarse, _ = downsample(x.cache, stride)
        out = sparse_conv(x.feats, weight, strided_map(x.cache, coarse, kernel_size, stride))
        y = SparseTensor(coarse.coords, out, coarse.stride, coarse)
    return y if bias is None else y.replace(y.feats + bias)


def conv_transpose(
    x: SparseTensor,
    weight: Tensor,
    kernel_size: int,
    stride: int,
    target: SparseTensor,
    bias: Tensor | None = None,
) -> SparseTensor:
    """Transposed convolution of coarse ``x`` onto the sites of the finer ``target`` (a U-Net skip tensor).

    Uses the strided map ``target → x`` with inputs and outputs swapped, so fine site ``f`` receives
    ``x[o] @ W[k]`` for every ``f = stride·o + d_k``. Requires ``target.stride * stride == x.stride``.
    """
    _check_kernel(x, weight, kernel_size)
    if target.stride * stride != x.stride:
        raise ValueError(
            f"target: expected tensor stride {x.stride} / {stride} (x.stride / stride), got {target.stride}"
        )
    if target.D != x.D:
        raise ValueError(f"target: expected D={x.D}, got D={target.D}")
    kmap = strided_map(target.cache, x.cache, kernel_size, stride).transposed()
    y = target.replace(sparse_conv(x.feats, weight, kmap))
    return y if bias is None else y.replace(y.feats + bias)
