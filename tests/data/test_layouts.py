"""Bins and piles: fixtures, MuJoCo settling, grasps filtered against the bin."""

import numpy as np
import pytest

from tsgrasp.data.grasps import GraspSamplerConfig, gripper_collides, sample_object_grasps
from tsgrasp.data.layouts import Bin, BinConfig, PileConfig, bin_layout, hull_points, pile_layout
from tsgrasp.data.mix import compose_scene, draw
from tsgrasp.data.objects import make_procedural
from tsgrasp.data.poses import compute_stable_poses
from tsgrasp.data.scenes import LibraryObject, SceneConfig, scene_grasps, scene_mesh
from tsgrasp.geometry import PandaGripper, transform_points


@pytest.fixture(scope="module")
def library():
    out = []
    for i in (0, 2, 5, 7, 10):  # bottle, box, cylinder, mug, can
        oid, mesh = make_procedural(i, 4)
        grasps = sample_object_grasps(mesh, np.random.default_rng(i), GraspSamplerConfig(n_candidates=300))
        out.append(LibraryObject(oid, mesh, grasps, *compute_stable_poses(mesh)))
    return out


def lowest_points(objects, poses):
    return np.array([transform_points(T, o.mesh.vertices)[:, 2].min() for o, T in zip(objects, poses, strict=True)])


def test_a_bin_is_a_floor_and_four_walls_around_a_clear_inside():
    T = np.eye(4)
    T[:2, 3] = 0.05, -0.02
    box = Bin(np.array([0.3, 0.2, 0.1]), 0.01, T)
    mesh = box.mesh()
    np.testing.assert_allclose(mesh.bounds, [[-0.11, -0.13, 0.0], [0.21, 0.09, 0.1]], atol=1e-12)
    assert box.floor_z == pytest.approx(0.01)
    inside = np.array([[0.05, -0.02, 0.05], [0.05 + 0.14, -0.02 + 0.09, 0.09]])
    assert not mesh.contains(inside).any()
    assert mesh.contains(np.array([[0.05, -0.02, 0.005], [0.05 + 0.155, -0.02, 0.05]])).all()  # floor, wall


def test_piles_settle_on_the_table_without_sinking(library):
    objects, poses = pile_layout(library, np.random.default_rng(0), PileConfig(objects_range=(5, 5)))
    assert len(objects) >= 4
    low = lowest_points(objects, poses)
    assert (low > -0.004).all()  # resting on the table (hull contact, soft constraints: a few mm at most)
    assert (poses[:, 2, 3] < 0.25).all()  # nothing left hanging in the air where it was dropped
    again, poses_again = pile_layout(library, np.random.default_rng(0), PileConfig(objects_range=(5, 5)))
    np.testing.assert_array_equal(poses, poses_again)  # deterministic per seed


def test_bin_objects_land_inside_the_bin(library):
    objects, poses, box = bin_layout(library, np.random.default_rng(1), BinConfig(objects_range=(4, 4)), PileConfig())
    local = transform_points(np.linalg.inv(box.T_world_bin), poses[:, :3, 3])
    inside = (np.abs(local[:, :2]) < box.inner[:2] / 2).all(axis=1)
    assert inside.mean() >= 0.75 and (local[inside, 2] > box.wall - 0.004).all()


def test_bin_scene_grasps_keep_clear_of_the_walls(library):
    gripper = PandaGripper()
    scene = compose_scene("bin", library, np.random.default_rng(2), SceneConfig(), BinConfig(), PileConfig())
    assert scene.scene_type == "bin" and scene.bin is not None and len(scene.grasps) > 0
    walls = scene.bin.mesh().sample(40000, seed=3)  # denser than the generator's samples
    assert gripper_collides(scene.grasps, walls, gripper, margin=-0.002).mean() < 0.01
    # without the bin in the collision test, some grasps would pass through its walls
    by_id = {o.object_id: o for o in library}
    placed = [by_id[i] for i in scene.object_ids]
    unfiltered, _, _ = scene_grasps(placed, list(scene.T_world_objs), np.random.default_rng(5), SceneConfig(), gripper)
    assert gripper_collides(unfiltered, walls, gripper, margin=-0.002).mean() > 0.05
    assert len(scene_mesh(scene).vertices) > sum(len(m.vertices) for m in scene.meshes)  # the bin is rendered


def test_hull_points_keep_the_extremes():
    _, mesh = make_procedural(8, 0)  # a sphere: hundreds of hull vertices
    pts = hull_points(mesh, 24)
    assert len(pts) == 24
    assert np.linalg.norm(pts, axis=1).min() > 0.9 * np.linalg.norm(mesh.vertices, axis=1).max()


def test_draw_uses_no_randomness_for_a_single_choice():
    rng = np.random.default_rng(0)
    assert draw({"table": 1.0}, rng) == "table"
    assert rng.random() == np.random.default_rng(0).random()
    picks = [draw({"a": 0.25, "b": 0.75}, rng) for _ in range(400)]
    assert 0.15 < picks.count("a") / 400 < 0.35


def test_unknown_scene_types_are_refused(library):
    with pytest.raises(ValueError, match=r"scene type must be one of \('table', 'bin', 'pile'\), got 'shelf'"):
        compose_scene("shelf", library, np.random.default_rng(0), SceneConfig(), BinConfig(), PileConfig())
