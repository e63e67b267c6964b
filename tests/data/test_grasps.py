import h5py
import numpy as np
import pytest
import trimesh

from tsgrasp.data.grasps import (
    GraspSamplerConfig,
    ObjectGrasps,
    gripper_collides,
    read_acronym,
    sample_object_grasps,
    write_acronym,
)
from tsgrasp.data.objects import make_procedural
from tsgrasp.geometry import PandaGripper, check_rigid


@pytest.fixture(scope="module")
def labelled():
    _, mesh = make_procedural(2, 0)  # a box
    return mesh, sample_object_grasps(mesh, np.random.default_rng(0), GraspSamplerConfig(n_candidates=400))


def test_contacts_lie_on_the_surface(labelled):
    mesh, grasps = labelled
    pos = grasps.positives
    assert len(pos.transforms) > 20
    _, dist, _ = trimesh.proximity.closest_point(mesh, pos.contacts.reshape(-1, 3))
    assert dist.max() < 1e-6


def test_positives_are_rigid_collision_free_and_fit(labelled):
    mesh, grasps = labelled
    pos = grasps.positives
    check_rigid(pos.transforms)
    surface, _ = trimesh.sample.sample_surface_even(mesh, 6000, seed=5)
    assert not gripper_collides(pos.transforms, surface, PandaGripper(), 0.0).any()
    assert (pos.widths <= 0.08).all()
    # contacts sit on the finger-closing line: both on the grasp's x axis through the pad centre
    local = np.einsum("mji,mkj->mki", pos.transforms[:, :3, :3], pos.contacts - pos.transforms[:, None, :3, 3])
    np.testing.assert_allclose(local[..., 1:], np.broadcast_to([0, 0.1034], local[..., 1:].shape), atol=1e-6)


def test_failures_are_kept(labelled):
    _, grasps = labelled
    assert 0 < grasps.success.sum() < len(grasps.success)


def test_h5_round_trip(tmp_path, labelled):
    _, grasps = labelled
    path = tmp_path / "obj.h5"
    write_acronym(path, grasps, "meshes/Box/abc.obj", scale=0.5)
    back, mesh_file, scale = read_acronym(path)
    assert (mesh_file, scale) == ("meshes/Box/abc.obj", 0.5)
    np.testing.assert_array_equal(back.success, grasps.success)
    np.testing.assert_allclose(back.transforms, grasps.transforms)
    np.testing.assert_allclose(back.contacts, grasps.contacts, rtol=1e-6)
    assert not list(tmp_path.glob("*.tmp*"))


def test_reads_real_acronym_layout_and_computes_contacts(tmp_path):
    """A file shaped like the released ACRONYM data: no contact points, bytes mesh path, int qualities."""
    mesh = trimesh.creation.box(extents=[0.04, 0.2, 0.2])
    T = np.eye(4)
    T[:3, 3] = [0, 0, -0.1034]  # pads centred on the box, closing along x across its 4 cm
    path = tmp_path / "Box_deadbeef_0.01.h5"
    with h5py.File(path, "w") as f:
        f["object/file"] = np.bytes_("meshes/Box/deadbeef.obj")
        f["object/scale"] = 0.01
        f["grasps/transforms"] = np.stack([T, T])
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1, 0])
    with pytest.raises(ValueError, match="contact_points"):
        read_acronym(path)
    grasps, mesh_file, scale = read_acronym(path, mesh)
    assert mesh_file == "meshes/Box/deadbeef.obj" and scale == 0.01
    np.testing.assert_allclose(grasps.contacts[0], [[-0.02, 0, 0], [0.02, 0, 0]], atol=1e-6)
    assert grasps.positives.transforms.shape == (1, 4, 4)


def test_not_an_acronym_file(tmp_path):
    path = tmp_path / "x.h5"
    with h5py.File(path, "w") as f:
        f["foo"] = 1
    with pytest.raises(ValueError, match="missing dataset 'grasps/transforms'"):
        read_acronym(path)


def test_object_grasps_shape_check():
    with pytest.raises(ValueError, match="expected transforms"):
        ObjectGrasps(np.zeros((2, 4, 4)), np.zeros(3, bool), np.zeros((2, 2, 3)))


def test_gripper_collides_equals_a_box_by_box_check_of_every_grasp():
    """The chunked, spatially ordered and prefiltered test against the plain one-grasp reference."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    gripper = PandaGripper()
    cloud = np.c_[rng.uniform(-0.3, 0.3, (2000, 2)), rng.uniform(-0.05, 0.05, 2000)]
    T = np.tile(np.eye(4), (300, 1, 1))
    T[:, :3, :3] = Rotation.random(300, random_state=4).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.5, 0.5, (300, 3)) * [1, 1, 0.4]
    for margin, width in ((0.0, 0.04), (0.003, None)):
        got = gripper_collides(T, cloud, gripper, margin, width, chunk=32)
        w = gripper.max_width if width is None else width
        want = [gripper.points_in_collision(t, w, cloud, margin).any() for t in T]
        np.testing.assert_array_equal(got, want)
        assert 0.05 < got.mean() < 0.95


def test_gripper_collides_screening_a_large_cloud_is_exact():
    """A cloud big enough to be screened on every 8th point: grasps that only a few points hit (which the
    screen misses) must still be found by the full test, and the result equal the one-grasp reference."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    gripper = PandaGripper()
    table = np.c_[rng.uniform(-0.3, 0.3, (6000, 2)), rng.uniform(-0.01, 0.0, 6000)]
    specks = rng.uniform(-0.3, 0.3, (40, 3)) * [1, 1, 0.5] + [0, 0, 0.15]
    cloud = np.concatenate([table, specks])
    T = np.tile(np.eye(4), (400, 1, 1))
    T[:, :3, :3] = Rotation.random(400, random_state=6).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.3, 0.3, (400, 3)) * [1, 1, 0.6] + [0, 0, 0.1]
    hits = np.array([gripper.points_in_collision(t, gripper.max_width, cloud).sum() for t in T])
    assert ((hits > 0) & (hits < 8)).sum() >= 5, "the case under test: grasps the screen alone would miss"
    got = gripper_collides(T, cloud, gripper, 0.0)
    np.testing.assert_array_equal(got, hits > 0)
    np.testing.assert_array_equal(got, gripper_collides(T, cloud, gripper, 0.0, screen=1))
