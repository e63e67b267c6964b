"""Benchmark of ``tsgrasp.sparse`` against spconv (CPU, forward) on a 4-frame synthetic tabletop.

Input: 4 frames x ~45 000 surface points (a 1 m x 1 m table plus boxes and spheres, each frame seen from a
slightly different viewpoint), voxelized at 0.005 m into ``[b, x, y, z, t]``. Times are medians of
``--reps`` runs after one warm-up. "cold" rebuilds every map (a fresh coordinate cache / a fresh spconv
tensor), "warm" reuses cached maps (as every layer after the first on a level does). "U-Net level" chains
a cold 3^4 conv, the k2s2 down, a cold 3^4 64->64 conv on the coarse sites and the transposed conv back up;
"2 convs per map" runs each 3^4 conv twice on its map, as the network's BasicBlocks do (spconv reuses its
pairs through the same indice_key).
Peak memory is the rise of resident memory during one call (sampled every ~0.2 ms after ``malloc_trim``; the
per-thread scratch buffers of ``tsgrasp.sparse.conv`` persist between calls and are not counted). spconv's backward
does not run on a CPU-only PyTorch (traveller59/spconv#366), so it is timed forward only.

Run: ``python benchmarks/sparse_conv.py`` (about a minute on 2 cores); ``--threads 2`` adds a column for
spconv at 1 thread; ``--device cuda`` times ours on a GPU.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import math
import os
import statistics
import threading
import time
import warnings
from collections.abc import Callable

import numpy as np
import torch

from tsgrasp import sparse as sp
from tsgrasp.sparse import index, kmap

try:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import spconv
        import spconv.pytorch as spc
except ImportError:  # optional extra "bench"
    spc = None


# ---- input ----------------------------------------------------------------------------------------------------


def tabletop_frames(n_frames: int = 4, points_per_frame: int = 45_000, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Points ``(M, 3)`` and frame indices ``(M,)`` of a table with boxes and spheres, one view per frame."""
    rng = np.random.default_rng(seed)
    boxes = [(-0.2, 0.15, 0.12, 0.08, 0.15), (0.25, -0.1, 0.1, 0.1, 0.08), (0.05, -0.3, 0.2, 0.06, 0.05)]
    spheres = [(0.2, 0.25, 0.06), (-0.25, -0.2, 0.08), (0.0, 0.05, 0.05)]
    points, frames = [], []
    for f in range(n_frames):
        view = rng.normal(size=2)
        view /= np.linalg.norm(view)  # horizontal direction the camera looks along in this frame
        per = points_per_frame // 3 // (len(boxes) + len(spheres))
        parts = []
        for cx, cy, sx, sy, h in boxes:  # top and the two faces that look at the camera
            n = per // 3
            parts.append(np.c_[cx + rng.uniform(-sx, sx, n), cy + rng.uniform(-sy, sy, n), np.full(n, h)])
            parts.append(
                np.c_[np.full(n, cx - math.copysign(sx, view[0])), cy + rng.uniform(-sy, sy, n), rng.uniform(0, h, n)]
            )
            parts.append(
                np.c_[cx + rng.uniform(-sx, sx, n), np.full(n, cy - math.copysign(sy, view[1])), rng.uniform(0, h, n)]
            )
        for cx, cy, r in spheres:  # the visible upper half
            d = rng.normal(size=(2 * per, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            d[:, 2] = np.abs(d[:, 2])
            d = d[d[:, :2] @ -view > -0.3][:per]
            parts.append(np.array([cx, cy, r]) + r * d)
        n_plane = points_per_frame - sum(len(p) for p in parts)
        parts.append(np.c_[rng.uniform(-0.5, 0.5, (n_plane, 2)), np.zeros(n_plane)])
        p = np.concatenate(parts)
        a = rng.normal(scale=0.01)  # small viewpoint / registration difference between frames
        R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        p = p @ R.T + rng.normal(scale=0.002, size=3) + rng.normal(scale=0.001, size=p.shape)
        points.append(p)
        frames.append(np.full(len(p), f))
    return torch.from_numpy(np.concatenate(points)).float(), torch.from_numpy(np.concatenate(frames))


# ---- measurement -----------------------------------------------------------------------------------------------


def sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def median_ms(fn: Callable[[], object], reps: int, device: str = "cpu") -> float:
    fn()
    sync(device)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_mb(fn: Callable[[], object], device: str = "cpu") -> float:
    """Peak memory rise (MB) during one call: CUDA allocator peak, or sampled resident memory on CPU."""
    gc.collect()
    if device == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        fn()
        torch.cuda.synchronize()
        return (torch.cuda.max_memory_allocated() - base) / 2**20
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:
        pass
    base, peak, done = _rss(), [0], threading.Event()

    def sample() -> None:
        while not done.is_set():
            peak[0] = max(peak[0], _rss())
            time.sleep(2e-4)

    thread = threading.Thread(target=sample)
    thread.start()
    try:
        fn()
    finally:
        done.set()
        thread.join()
    return max(0, max(peak[0], _rss()) - base) / 2**20


# ---- spconv ----------------------------------------------------------------------------------------------------


def spconv_input(x: sp.SparseTensor, feats: torch.Tensor):
    """A maker of fresh spconv tensors on ``x``'s sites and the origin it subtracted (a multiple of 4, so the
    stride-2 blocks of both engines coincide)."""
    lo = torch.div(x.coords[:, 1:].amin(0), 4, rounding_mode="floor") * 4
    idx = torch.cat([x.coords[:, :1], x.coords[:, 1:] - lo], 1).int()
    shape = (idx[:, 1:].amax(0) + 1).tolist()
    return lambda: spc.SparseConvTensor(feats, idx, shape, x.batch_size()), lo


def to_spconv_weight(W: torch.Tensor, k: int, D: int) -> torch.Tensor:
    """Ours ``(K, C_in, C_out)`` (offsets lexicographic, x slowest) -> spconv ``(C_out, k, .., k, C_in)``."""
    return W.reshape(*(k,) * D, W.shape[1], W.shape[2]).permute(D + 1, *range(D), D).contiguous()


def row_order(coords: torch.Tensor) -> torch.Tensor:
    return torch.from_numpy(np.lexsort(coords.cpu().numpy().T[::-1]).copy())


def compare_with_spconv(x, xs, f32, f64, W_sub, W_down, W_up, make, lo, layers) -> str:
    """Run the three layers in both engines with the same weights; max |difference| / max |value| of each."""
    sp_sub, sp_down, sp_up = layers
    st = make()
    coarse = sp.conv(xs, W_down, 2, stride=2)
    down_sp = sp_down(st)
    sp_coarse_coords = down_sp.indices.long()
    sp_coarse_coords[:, 1:] += torch.div(lo, 2, rounding_mode="floor")
    o_ours, o_sp = row_order(coarse.coords), row_order(sp_coarse_coords)
    if not torch.equal(coarse.coords[o_ours], sp_coarse_coords[o_sp]):
        return "stride-2 sites differ"
    c64 = torch.empty_like(f64)
    c64[o_sp] = f64[o_ours]  # the same features on the same sites, in spconv's row order
    up_ours = sp.conv_transpose(coarse.replace(f64), W_up, 2, 2, target=xs).feats
    up_sp = sp_up(down_sp.replace_feature(c64)).features

    def rel(a, b):
        return f"{float((a - b).abs().max() / a.abs().max()):.1e}"

    return ", ".join(
        [
            "subm " + rel(sp.conv(xs, W_sub, 3).feats, sp_sub(st).features),
            "k2s2 " + rel(coarse.feats[o_ours], down_sp.features[o_sp]),
            "transposed " + rel(up_ours, up_sp),
        ]
    )


# ---- main ------------------------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=9)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--points", type=int, default=45_000, help="points per frame")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (default 1: spconv's CPU kernels race and give wrong sums with more, and on a "
        "shared machine multi-threaded timings swing several-fold)",
    )
    args = parser.parse_args()
    dev, reps = args.device, args.reps
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    points, frame = tabletop_frames(args.frames, args.points)
    points, frame = points.to(dev), frame.to(dev)
    x = sp.voxelize(points, frame=frame)
    n = len(x)
    f32 = torch.randn(n, 32, device=dev)
    W_sub = torch.randn(81, 32, 32, device=dev) / 30
    W_down = torch.randn(16, 32, 64, device=dev) / 20
    W_up = torch.randn(16, 64, 32, device=dev) / 20
    fresh = lambda: sp.SparseTensor(x.coords, f32)  # noqa: E731 - new coordinate cache, no maps
    xs = fresh()
    sub_map = kmap.submanifold_map(xs.cache, 3)
    coarse = sp.conv(xs, W_down, 2, stride=2)
    f64 = torch.randn(len(coarse), 64, device=dev)
    lay = index.CoordIndex(x.coords, 1).layout

    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), device {dev}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs, "
        f"spconv {spconv.__version__ if spc else 'not installed'}"
    )
    print(
        f"input: {len(points)} points in {args.frames} frames -> {n} voxels (4-D), {len(coarse)} at stride 2; "
        f"3^4 map: {sub_map.n_pairs / n:.1f} pairs/voxel; grid {lay.widths[1:]} = {lay.volume / 1e6:.1f}M cells"
    )

    rows: list[tuple] = []

    def row(name: str, ours_ms: float) -> None:
        rows.append((name, ours_ms, None, None, None, None))

    # map construction
    row("voxelize (floor, unique, counts)", median_ms(lambda: sp.voxelize(points, frame=frame), reps, dev))
    for backend in ("table", "hash", "sort"):
        ms = median_ms(lambda b=backend: kmap.build_submanifold_map(fresh().cache, 3, b), reps, dev)
        row(f"kmap 3^4 submanifold, {backend}", ms)
    row("  + scatter plan (CSR, once per map)", median_ms(lambda: kmap._scatter_plan(sub_map), reps, dev))
    row("kmap k2s2 (downsample + map)", median_ms(lambda: sp.conv(fresh(), W_down, 2, stride=2), reps, dev))

    def k3s2_map():
        c = fresh().cache
        child, _ = kmap.downsample(c, 2)
        return kmap.build_strided_map(c, child, 3, 2)

    row("kmap k3s2 (downsample + look-ups)", median_ms(k3s2_map, reps, dev))

    # our layers: forward (no grad) and forward + backward
    fg, cg = f32.clone().requires_grad_(), f64.clone().requires_grad_()
    Ws, Wd, Wu = (w.clone().requires_grad_() for w in (W_sub, W_down, W_up))

    def no_grad(fn: Callable[[], object]) -> Callable[[], object]:
        def run() -> object:
            with torch.no_grad():
                return fn()

        return run

    def loss_backward(y: sp.SparseTensor) -> None:
        y.feats.square().sum().backward()

    W_mid = torch.randn(81, 64, 64, device=dev) / 40

    def level(x0: sp.SparseTensor, twice: bool) -> sp.SparseTensor:
        """One U-Net level, every map built: subm, down, subm on the coarse sites, up onto the fine sites; with
        ``twice`` each subm is two convs on one map, as in a BasicBlock."""
        y = sp.conv(x0, W_sub, 3)
        y = sp.conv(y, W_sub, 3) if twice else y
        c = sp.conv(sp.conv(y, W_down, 2, 2), W_mid, 3)
        c = sp.conv(c, W_mid, 3) if twice else c
        return sp.conv_transpose(c, W_up, 2, 2, y)

    specs = [
        ("U-Net level (1 conv per map), cold", no_grad(lambda: level(fresh(), False)), "level"),
        ("U-Net level (2 convs per map), cold", no_grad(lambda: level(fresh(), True)), "level2"),
        ("subm 3^4 32->32 fwd, cold (maps built)", no_grad(lambda: sp.conv(fresh(), W_sub, 3)), "sub cold"),
        ("subm 3^4 32->32 fwd, warm (maps cached)", no_grad(lambda: sp.conv(xs, W_sub, 3)), "sub warm"),
        ("k2s2 32->64 fwd, cold", no_grad(lambda: sp.conv(fresh(), W_down, 2, stride=2)), "down cold"),
        ("k2s2 32->64 fwd, warm", no_grad(lambda: sp.conv(xs, W_down, 2, stride=2)), None),
        (
            "k2s2 transposed 64->32 fwd (map cached)",
            no_grad(lambda: sp.conv_transpose(coarse.replace(f64), W_up, 2, 2, xs)),
            "up",
        ),
        ("subm 3^4 32->32 fwd+bwd, warm", lambda: loss_backward(sp.conv(xs.replace(fg), Ws, 3)), None),
        ("k2s2 32->64 fwd+bwd, warm", lambda: loss_backward(sp.conv(xs.replace(fg), Wd, 2, 2)), None),
        (
            "k2s2 transposed 64->32 fwd+bwd",
            lambda: loss_backward(sp.conv_transpose(coarse.replace(cg), Wu, 2, 2, xs)),
            None,
        ),
    ]
    ours = {name: (median_ms(fn, reps, dev), peak_mb(fn, dev)) for name, fn, _ in specs}

    # spconv, same layers and weights, forward only: at our thread count, then at 1 thread (switching thread
    # counts back and forth measured to slow later multi-threaded runs several-fold, so 1 thread comes last)
    threads = torch.get_num_threads()
    theirs: dict[str, list] = {}
    if spc is not None and dev == "cpu":
        make, lo = spconv_input(x, f32)
        sp_sub = spc.SubMConv4d(32, 32, 3, bias=False, indice_key="subm")
        sp_down = spc.SparseConv4d(32, 64, 2, 2, bias=False, indice_key="down")
        sp_up = spc.SparseInverseConv4d(64, 32, 2, indice_key="down", bias=False)
        sp_mid = spc.SubMConv4d(64, 64, 3, bias=False, indice_key="mid")
        for m, W, k in ((sp_sub, W_sub, 3), (sp_down, W_down, 2), (sp_up, W_up, 2), (sp_mid, W_mid, 3)):
            m.weight.data.copy_(to_spconv_weight(W, k, 4))
        with torch.no_grad():
            st_warm = make()
            sp_coarse = sp_down(make())
            sp_coarse = sp_coarse.replace_feature(torch.randn(sp_coarse.features.shape[0], 64))
            sp_fns = {
                "sub cold": lambda: sp_sub(make()),
                "sub warm": lambda: sp_sub(st_warm),
                "down cold": lambda: sp_down(make()),
                "up": lambda: sp_up(sp_coarse),
                "level": lambda: sp_up(sp_mid(sp_down(sp_sub(make())))),
                "level2": lambda: sp_up(sp_mid(sp_mid(sp_down(sp_sub(sp_sub(make())))))),
            }
            for t in sorted({threads, 1}, reverse=True):
                torch.set_num_threads(t)
                for attempt in range(3):  # spconv's CPU kernels race with > 1 thread (traveller59/spconv#679)
                    check = compare_with_spconv(
                        x, xs, f32, f64, W_sub, W_down, W_up, make, lo, (sp_sub, sp_down, sp_up)
                    )
                    print(f"ours vs spconv ({t} thread(s), run {attempt}), max |diff| / max |value|: {check}")
                for key, fn in sp_fns.items():
                    theirs.setdefault(key, []).append(median_ms(fn, reps))
                    if t == threads:
                        theirs[key].append(peak_mb(fn))
        torch.set_num_threads(threads)
    for name, _, key in specs:
        ms, mb = ours[name]
        sp_ms, sp_mb, sp_ms1 = (theirs[key] + [None] * 3)[:3] if key in theirs else (None, None, None)
        if threads == 1 and key in theirs:
            sp_ms1 = sp_ms
        rows.append((name, ms, sp_ms, sp_ms1, mb, sp_mb))
    print_table(rows, threads)


def print_table(rows: list, threads: int) -> None:
    """Markdown table; the spconv 1-thread columns only when the main columns ran on more threads."""
    extra = threads > 1
    cols = ["operation".ljust(42), "ours ms", f"spconv {threads}T ms", "ours/spconv"]
    cols += ["spconv 1T ms", "ours/spconv 1T"] if extra else []
    cols += ["ours MB", "spconv MB"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("-" * (len(c) + 2) for c in cols) + "|")
    for name, ours, sp_ms, sp_ms1, mb, sp_mb in rows:
        values = [ours, sp_ms, ours / sp_ms if sp_ms else None]
        values += [sp_ms1, ours / sp_ms1 if sp_ms1 else None] if extra else []
        values += [mb, sp_mb]
        specs = [".1f", ".1f", ".2f"] + ([".1f", ".2f"] if extra else []) + [".0f", ".0f"]
        cells = [name.ljust(len(cols[0]))]
        for v, spec, c in zip(values, specs, cols[1:], strict=True):
            cells.append(format(v, spec).rjust(len(c)) if v is not None else "-".rjust(len(c)))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
