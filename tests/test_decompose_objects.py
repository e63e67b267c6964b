"""scripts/decompose_objects.py: parallel decomposition caches the same parts as one process, and resumes."""

import shutil

import numpy as np
import pytest

from tsgrasp.sim.parts import PARTS_SUFFIX, load_parts, parts_path


@pytest.fixture(scope="module")
def decompose_objects(load_script):
    return load_script("decompose_objects")


def test_workers_cache_the_parts_one_process_makes_and_skip_what_is_cached(decompose_objects, tiny_dataset,
                                                                           tmp_path):
    from tsgrasp.data.library import load_library_object
    from tsgrasp.sim.parts import DecompositionConfig, is_nearly_convex

    # objects simulated as their hulls: the pool and the cache are what is tested, not CoACD (seconds an object)
    ratio = DecompositionConfig().convex_ratio
    files = [f for f in sorted((tiny_dataset.out / "objects").glob("*.h5"))
             if is_nearly_convex(load_library_object(f).mesh, ratio)][:3]
    assert len(files) >= 2
    one, two = tmp_path / "one", tmp_path / "two"
    for d in (one, two):
        d.mkdir()
        for f in files:
            for sibling in f.parent.glob(f.stem + ".*"):  # the object file and its mesh, not cached parts
                if not sibling.name.endswith(PARTS_SUFFIX):  # (another test may have made them)
                    shutil.copy(sibling, d / sibling.name)
    made_one = decompose_objects.decompose_all(sorted(one.glob("*.h5")), workers=1)
    made_two = decompose_objects.decompose_all(sorted(two.glob("*.h5")), workers=2)
    assert made_one == made_two > 0
    for f in files:
        a, b = load_parts(parts_path(one / f.name)), load_parts(parts_path(two / f.name))
        assert len(a) == len(b) and all(np.allclose(x, y) for x, y in zip(a, b, strict=True))
    assert decompose_objects.decompose_all(sorted(two.glob("*.h5")), workers=2) == 0  # all cached: nothing made
