import numpy as np
import pytest
import trimesh

from tsgrasp.data.objects import make_procedural
from tsgrasp.data.poses import compute_stable_poses, solid_angles


def resting_height(mesh, T):
    return (mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2]


def test_a_box_rests_on_its_faces_most_likely_on_the_largest():
    box = trimesh.creation.box(extents=[0.03, 0.15, 0.2])
    poses, probs = compute_stable_poses(box)
    assert len(poses) == 6 and probs.sum() == pytest.approx(1.0)
    # the two 0.15 x 0.2 faces (normal along x) are the likeliest, then 0.03 x 0.2, then 0.03 x 0.15
    down = np.array([np.abs(np.linalg.inv(T[:3, :3]) @ [0, 0, -1]).argmax() for T in poses])
    assert down.tolist() == [0, 0, 1, 1, 2, 2]
    for T in poses:
        assert resting_height(box, T).min() == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(T[:2, 3], 0, atol=1e-12)  # the centre of mass is over the origin


def test_a_cube_lands_on_each_face_alike():
    _, probs = compute_stable_poses(trimesh.creation.box(extents=[0.1, 0.1, 0.1]))
    np.testing.assert_allclose(probs, 1 / 6, atol=1e-9)


def test_an_obtuse_prism_never_rests_on_its_short_slanted_face():
    """The centre of mass projects beyond the short side of this obtuse triangle: the prism tips over."""
    tri = np.array([[0, 0], [0.2, 0], [0.25, 0.03]])
    prism = trimesh.creation.extrude_polygon(trimesh.path.polygons.Polygon(tri), 0.05)
    poses, probs = compute_stable_poses(prism, min_prob=0.0)
    down = np.array([np.linalg.inv(T[:3, :3]) @ [0, 0, -1] for T in poses])
    slanted = np.array([0.03, -0.05, 0]) / np.hypot(0.03, 0.05)  # outward normal of the short side
    assert not np.isclose(down, slanted, atol=1e-6).all(axis=1).any()
    assert len(poses) == 4 and probs.sum() == pytest.approx(1.0)  # two long sides and the two caps


def test_solid_angles_cover_the_sphere():
    hull = trimesh.creation.icosphere(subdivisions=2)
    assert solid_angles(hull.triangles, np.zeros(3)).sum() == pytest.approx(4 * np.pi)


def test_flat_meshes_are_refused():
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    with pytest.raises(ValueError, match=r"expected a solid object \(at least 4 vertices not in one plane\)"):
        compute_stable_poses(flat)


def test_hulls_trimesh_leaves_open_are_handled():
    """trimesh's convex hull of some superquadrics had open edges (its vertex merging); qhull's never has."""
    _, mesh = make_procedural(149, 0)
    assert not mesh.convex_hull.is_watertight
    poses, probs = compute_stable_poses(mesh)
    assert len(poses) > 0 and probs.sum() == pytest.approx(1.0)
    assert all(resting_height(mesh, T).min() == pytest.approx(0.0, abs=1e-9) for T in poses)


@pytest.mark.parametrize("index", [1, 2, 7])  # bowl, box, mug
def test_agrees_with_trimeshs_topple_graph(index):
    _, mesh = make_procedural(index, 0)
    ours, p = compute_stable_poses(mesh)
    theirs, q = trimesh.poses.compute_stable_poses(mesh.convex_hull, n_samples=1)
    q = q[q > 0.005] / q[q > 0.005].sum()
    np.testing.assert_allclose(np.sort(p), np.sort(q), atol=1e-3)
