"""Random sparse inputs for the engine tests."""

from __future__ import annotations

import numpy as np
import torch

from tsgrasp.sparse import SparseTensor


def random_coords(rng: np.random.Generator, D: int, batch: int = 1, extent: int = 6, density: float = 0.3):
    """Unique rows ``[b, x, y, z(, t)]`` in a box of side ``extent`` (possibly negative), lexicographically sorted."""
    rows = []
    for b in range(batch):
        occupied = rng.random((extent,) * D) < density
        occupied.flat[rng.integers(occupied.size)] = True
        sites = np.argwhere(occupied) + rng.integers(-3, 3, size=D)
        rows.append(np.concatenate([np.full((len(sites), 1), b), sites], 1))
    return torch.from_numpy(np.concatenate(rows)).long()


def random_tensor(
    rng: np.random.Generator, D: int, channels: int, batch: int = 1, extent: int = 6, dtype=torch.float64, **kw
) -> SparseTensor:
    coords = random_coords(rng, D, batch, extent, **kw)
    feats = torch.from_numpy(rng.normal(size=(len(coords), channels))).to(dtype)
    return SparseTensor(coords, feats)


def random_weight(rng: np.random.Generator, kernel_size: int, D: int, c_in: int, c_out: int, dtype=torch.float64):
    return torch.from_numpy(rng.normal(size=(kernel_size**D, c_in, c_out))).to(dtype)


def sort_rows(coords: torch.Tensor, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows in lexicographic order (to compare results independently of row order)."""
    order = np.lexsort(coords.numpy().T[::-1]) if len(coords) else np.zeros(0, dtype=np.int64)
    order = torch.from_numpy(order)
    return coords[order], feats[order]
