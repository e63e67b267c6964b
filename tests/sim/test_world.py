"""MJCF text of the physics judge's scenes."""

import numpy as np

from tsgrasp.sim.world import fmt


def test_denormals_are_written_as_zero():
    # CoACD's float32 parts hold denormals such as 1.6e-43, which MuJoCo 3.x's XML parser refuses
    parts = np.array([1.57e-43, -2e-40, 0.1, -0.0123456789, 1e-9], dtype=np.float32)
    text = fmt(parts)
    assert text.split() == ["0", "0", "0.1", "-0.01234568", "1e-09"]
    assert "e-4" not in text
