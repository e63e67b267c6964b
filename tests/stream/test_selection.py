"""The support-plane check of the selection against the simulator's own table test and a hand pointing down."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from tsgrasp.geometry import PandaGripper, invert
from tsgrasp.geometry.plane import plane_from_height
from tsgrasp.stream.selection import SelectionConfig, reaches_below, select_grasps

GRIPPER = PandaGripper()


def random_camera(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3) + [0, 0, 0.6]
    return T


def below(poses_cam, widths, T_world_cam, cfg):
    return reaches_below(poses_cam, widths, plane_from_height(T_world_cam, cfg.support_z), cfg, GRIPPER)


def test_a_hand_pointing_down_reaches_below_exactly_when_its_finger_tips_do():
    rng = np.random.default_rng(0)
    T_world_cam = random_camera(rng)
    heights = np.linspace(0.05, 0.15, 41)  # grasp origin above the table top at z = 0
    T_world_grasp = np.tile(np.eye(4), (len(heights), 1, 1))
    T_world_grasp[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (+z of the hand) = -z of the world
    T_world_grasp[:, :3, 3] = np.c_[rng.uniform(-0.2, 0.2, (len(heights), 2)), heights]
    poses_cam = invert(T_world_cam) @ T_world_grasp
    for margin in (0.0, 0.004):
        cfg = SelectionConfig(support_z=0.0, collision_margin=margin)
        got = below(poses_cam, np.full(len(heights), 0.03), T_world_cam, cfg)
        np.testing.assert_array_equal(got, heights < GRIPPER.finger_tip_z + margin)
        assert got.any() and not got.all()
    raised = SelectionConfig(support_z=0.02)
    np.testing.assert_array_equal(below(poses_cam, np.full(len(heights), 0.03), T_world_cam, raised),
                                  heights < GRIPPER.finger_tip_z + 0.02)


def test_reaches_below_agrees_with_the_simulators_table_test():
    """The open hand at random poses near the table: the selection's corner test against MuJoCo's penetration
    test of the same boxes (``GraspSimulator``, table top at z = 0), away from its 1 mm tolerance."""
    from tsgrasp.sim import GraspSimulator

    rng = np.random.default_rng(1)
    sim = GraspSimulator([])
    T_world_cam = random_camera(rng)
    T_world_grasp = np.tile(np.eye(4), (120, 1, 1))
    T_world_grasp[:, :3, :3] = Rotation.random(120, random_state=2).as_matrix()
    T_world_grasp[:, :3, 3] = np.c_[rng.uniform(-0.3, 0.3, (120, 2)), rng.uniform(0.0, 0.15, 120)]
    poses_cam = invert(T_world_cam) @ T_world_grasp
    cfg = SelectionConfig(support_z=0.0)
    got = below(poses_cam, np.zeros(120), T_world_cam, cfg)
    clear = below(poses_cam, np.zeros(120), T_world_cam, SelectionConfig(support_z=-0.002))
    deep = below(poses_cam, np.zeros(120), T_world_cam, SelectionConfig(support_z=0.002))
    want = []
    for T in T_world_grasp:
        sim.place_hand(T, GRIPPER.max_width / 2)
        want.append(sim.hand_penetrates(np.array([sim.table_geom])))
    want = np.array(want)
    decided = clear == deep  # more than 2 mm from the table top either way
    assert decided.sum() > 100 and 0.2 < got[decided].mean() < 0.8
    np.testing.assert_array_equal(got[decided], want[decided])


def test_select_grasps_drops_hands_below_the_support_and_needs_the_camera_pose():
    rng = np.random.default_rng(3)
    T_world_cam = random_camera(rng)
    T_world_grasp = np.tile(np.eye(4), (50, 1, 1))
    T_world_grasp[:, :3, :3] = np.diag([1.0, -1.0, -1.0])
    T_world_grasp[:, :3, 3] = np.c_[rng.uniform(-0.2, 0.2, (50, 2)), rng.uniform(0.05, 0.15, 50)]
    poses = torch.from_numpy(invert(T_world_cam) @ T_world_grasp).float()
    conf, widths = torch.rand(50, generator=torch.Generator().manual_seed(0)), torch.full((50,), 0.03)
    cfg = SelectionConfig(threshold=0.0, collision_check=False, support_z=0.0)
    idx = select_grasps(poses[:, :3, 3], conf, poses, widths, None, cfg, T_world_cam=T_world_cam)
    keep = T_world_grasp[:, 2, 3] >= GRIPPER.finger_tip_z
    assert set(idx.tolist()) == set(np.flatnonzero(keep).tolist())
    assert torch.all(conf[idx][:-1] >= conf[idx][1:])
    with pytest.raises(ValueError, match="needs T_world_cam"):
        select_grasps(poses[:, :3, 3], conf, poses, widths, None, cfg)
    with pytest.raises(ValueError, match="support_z must be a finite height"):
        SelectionConfig(support_z=float("nan"))


def test_a_fitted_support_drops_what_the_known_table_height_drops_without_the_camera_pose():
    rng = np.random.default_rng(4)
    T_world_cam = np.array([[1.0, 0, 0, 0.1], [0, -1, 0, 0.05], [0, 0, -1, 0.7], [0, 0, 0, 1]])  # looking down
    table = np.c_[rng.uniform(-0.4, 0.4, (8000, 2)), rng.normal(0, 0.0005, 8000)]
    cloud = torch.from_numpy(invert(T_world_cam)[:3, :3] @ table.T + invert(T_world_cam)[:3, 3:]).T.float()
    T_world_grasp = np.tile(np.eye(4), (200, 1, 1))
    T_world_grasp[:, :3, :3] = np.diag([1.0, -1.0, -1.0])
    heights = rng.uniform(0.05, 0.15, 200)
    heights = heights[np.abs(heights - GRIPPER.finger_tip_z) > 0.001]  # away from the fit's last millimetre
    T_world_grasp = T_world_grasp[: len(heights)]
    T_world_grasp[:, :3, 3] = np.c_[rng.uniform(-0.2, 0.2, (len(heights), 2)), heights]
    poses = torch.from_numpy(invert(T_world_cam) @ T_world_grasp).float()
    n = len(heights)
    conf, widths = torch.rand(n, generator=torch.Generator().manual_seed(0)), torch.full((n,), 0.03)
    known = SelectionConfig(threshold=0.0, collision_check=False, support_z=0.0)
    fitted = SelectionConfig(threshold=0.0, collision_check=False)  # fit_support is the default
    want = select_grasps(poses[:, :3, 3], conf, poses, widths, cloud, known, T_world_cam=T_world_cam)
    got = select_grasps(poses[:, :3, 3], conf, poses, widths, cloud, fitted)
    assert 0 < len(want) < len(heights)
    assert got.tolist() == want.tolist()
    unchecked = SelectionConfig(threshold=0.0, collision_check=False, fit_support=False)
    assert len(select_grasps(poses[:, :3, 3], conf, poses, widths, cloud, unchecked)) == len(heights)
    nothing_fitted = select_grasps(poses[:, :3, 3], conf, poses, widths, cloud[:2], fitted)
    assert len(nothing_fitted) == len(select_grasps(poses[:, :3, 3], conf, poses, widths, cloud[:2], unchecked))
    # a known height is used instead of the fit: a height that drops every hand wins over the fitted table
    high = SelectionConfig(threshold=0.0, collision_check=False, support_z=1.0)
    assert len(select_grasps(poses[:, :3, 3], conf, poses, widths, cloud, high, T_world_cam=T_world_cam)) == 0


def test_the_physics_ranking_fits_the_table_by_default_and_uses_the_known_one_when_given():
    from tsgrasp.eval.methods import RANKING
    from tsgrasp.eval.physics import PhysicsEvalConfig, physics_ranking

    default = physics_ranking(PhysicsEvalConfig())
    assert default.fit_support and default.support_z is None and default.collision_check
    assert physics_ranking(PhysicsEvalConfig(table_check=True)).support_z == 0.0
    off = physics_ranking(PhysicsEvalConfig(collision_check=False, fit_table=False))
    assert not (off.collision_check or off.fit_support or RANKING.collision_check or RANKING.fit_support)


def test_leaving_points_below_the_support_out_of_the_hand_check_is_exact():
    """With the support known, the hand check skips the points below it; the selection must equal the table
    check followed by the hand check against every point."""
    from tsgrasp.stream.selection import collides, select_on_support

    rng = np.random.default_rng(5)
    T_world_cam = np.array([[1.0, 0, 0, 0.0], [0, -1, 0, 0.0], [0, 0, -1, 0.6], [0, 0, 0, 1]])  # looking down
    table = np.c_[rng.uniform(-0.15, 0.15, (20000, 2)), rng.normal(0, 0.0015, 20000)]  # noisy depth
    box = np.c_[rng.uniform(-0.03, 0.03, (3000, 2)), rng.uniform(0.0, 0.08, 3000)]
    cloud_world = np.concatenate([table, box])
    cloud = torch.from_numpy((cloud_world - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]).float()
    n = 400
    T_world_grasp = np.tile(np.eye(4), (n, 1, 1))
    yaw = rng.uniform(0, np.pi, n)
    T_world_grasp[:, :3, :3] = [np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("z", a).as_matrix() for a in yaw]
    # finger tips from 3 mm into the table to 6 mm above it, among the noisy table points
    tip_height = rng.uniform(-0.003, 0.006, n)
    T_world_grasp[:, :3, 3] = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), GRIPPER.finger_tip_z + tip_height]
    poses = torch.from_numpy(invert(T_world_cam) @ T_world_grasp).float()
    conf, widths = torch.rand(n, generator=torch.Generator().manual_seed(1)), torch.full((n,), 0.04)
    cfg = SelectionConfig(threshold=0.0, top_k=None, max_grasps=n, fit_support=False)
    plane = plane_from_height(T_world_cam, 0.0)
    got = select_on_support(poses[:, :3, 3], conf, poses, widths, cloud, cfg, plane, GRIPPER)

    def reference(points):
        keep = ~reaches_below(poses.numpy(), widths.numpy(), plane, cfg, GRIPPER)
        keep[keep] = ~collides(poses.numpy()[keep], widths.numpy()[keep], points, cfg, GRIPPER)
        idx = torch.from_numpy(np.flatnonzero(keep))
        return idx[conf[idx].argsort(descending=True)]

    want = reference(cloud.numpy())
    assert 0 < len(want) < n and got.tolist() == want.tolist()
    # the test can tell: leaving out the points within 5 mm above the table as well changes the result
    h = cloud.numpy() @ plane[:3] + plane[3]
    assert reference(cloud.numpy()[h >= 0.005]).tolist() != want.tolist()
