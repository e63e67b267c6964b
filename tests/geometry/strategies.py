"""Hypothesis strategies for rigid transforms and directions."""

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_vectors(draw):
    v = draw(arrays(np.float64, 3, elements=finite))
    n = np.linalg.norm(v)
    if n < 1e-3:
        v, n = np.array([0.0, 0.0, 1.0]), 1.0
    return v / n


@st.composite
def rigid_transforms(draw):
    q = draw(unit_vectors())
    angle = draw(st.floats(-np.pi, np.pi))
    t = draw(arrays(np.float64, 3, elements=st.floats(-3, 3)))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(q * angle).as_matrix()
    T[:3, 3] = t
    return T


@st.composite
def orthogonal_pairs(draw):
    """(baseline b, approach a) unit vectors that are not nearly parallel."""
    b = draw(unit_vectors())
    a = draw(unit_vectors())
    if abs(a @ b) > 0.95:
        a = np.cross(b, [1.0, 0, 0]) if abs(b[0]) < 0.9 else np.cross(b, [0, 1.0, 0])
    return b, a
