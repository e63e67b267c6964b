"""Versions of the packages a result depends on, recorded beside data sets and reports.

Generated data are byte-identical for one seed only under the same packages (ray casting, mesh booleans, MuJoCo
settling, HDF5 writing), so ``meta.json`` and every evaluation's provenance name them; two data sets whose content
hashes differ can then be told apart by what made them.
"""

from __future__ import annotations

import platform
from importlib import metadata

MADE_WITH = (("numpy", "numpy"), ("scipy", "scipy"), ("torch", "torch"), ("trimesh", "trimesh"),
             ("embreex", "embreex"), ("manifold3d", "manifold3d"), ("mujoco", "mujoco"), ("coacd", "coacd"),
             ("h5py", "h5py"), ("PIL", "pillow"), ("shapely", "shapely"), ("rtree", "rtree"))
"""(module, distribution) of the packages that shape generated data and evaluation results."""


def installed_version(module: str, dist: str) -> str:
    """The distribution's version, "installed" where it has none, "missing" where ``module`` does not import."""
    try:
        __import__(module)
    except ImportError:
        return "missing"
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "installed"


def made_with() -> dict[str, str]:
    """``{distribution: version}`` of :data:`MADE_WITH`, and the Python version."""
    return {"python": platform.python_version(), **{dist: installed_version(mod, dist) for mod, dist in MADE_WITH}}


def version_changes(before: dict[str, str], now: dict[str, str]) -> list[str]:
    """``"name a -> b"`` for each package whose version differs between two :func:`made_with` records."""
    return [f"{k} {before.get(k, '?')} -> {now.get(k, '?')}" for k in sorted(before.keys() | now.keys())
            if before.get(k) != now.get(k)]
