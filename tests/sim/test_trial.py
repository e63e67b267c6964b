import numpy as np
import pytest
import trimesh

from tsgrasp.geometry import grasp_rotation
from tsgrasp.sim import GraspSimulator, SimConfig, SimObject, TrialJob, decompose, run_jobs
from tsgrasp.sim.parts import load_parts, object_parts, parts_path

pytest.importorskip("mujoco")

BOX = (0.04, 0.08, 0.12)  # narrow side 4 cm along x


def grasp(centre, baseline, approach) -> np.ndarray:
    """Grasp pose whose finger pads are centred on ``centre``."""
    a = np.asarray(approach, float)
    T = np.eye(4)
    T[:3, :3] = grasp_rotation(np.asarray([baseline], float), a[None])[0]
    T[:3, 3] = np.asarray(centre, float) - SimConfig().gripper.depth * a
    return T


def box_on_table(offset=(0.0, 0.0, 0.0)) -> SimObject:
    """The box resting on the table; its mesh is shifted by ``offset`` in its own frame, the body by -offset."""
    mesh = trimesh.creation.box(extents=BOX).apply_translation(offset)
    T = np.eye(4)
    T[:3, 3] = np.array([0.0, 0.0, BOX[2] / 2]) - np.asarray(offset)
    return SimObject("box", decompose(mesh), T)


@pytest.fixture(scope="module")
def sim() -> GraspSimulator:
    return GraspSimulator([box_on_table()])


def test_box_grasped_across_its_narrow_side_is_held(sim):
    top_down = sim.trial(grasp([0, 0, 0.08], [1, 0, 0], [0, 0, -1]))
    side = sim.trial(grasp([0, 0, 0.06], [1, 0, 0], [0, 1, 0]))
    assert top_down.success and top_down.outcome == "held" and top_down.held_object == 0
    assert side.success
    assert top_down.opening == pytest.approx(BOX[0], abs=0.004)  # fingers stopped by the box, not closed


def test_the_same_grasp_5cm_above_the_box_fails(sim):
    res = sim.trial(grasp([0, 0, BOX[2] + 0.05], [1, 0, 0], [0, 0, -1]))
    assert not res.success and res.outcome == "missed"
    assert res.opening < 0.002  # closed on nothing


def test_a_grasp_through_the_table_is_rejected_without_simulating(sim):
    res = sim.trial(grasp([0.3, 0.0, -0.01], [1, 0, 0], [0, 0, -1]))
    assert not res.success and res.outcome == "table_collision"


def test_a_start_pose_inside_another_object_is_rejected():
    # a second box stacked on the first fills the space the hand starts in, 5-10 cm above the grasp
    T_top = np.eye(4)
    T_top[2, 3] = BOX[2] + 0.05
    stacked = GraspSimulator([box_on_table(), SimObject("lid", decompose(trimesh.creation.box(extents=[0.2, 0.2, 0.1])),
                                                        T_top)])
    res = stacked.trial(grasp([0, 0, 0.08], [1, 0, 0], [0, 0, -1]))
    assert not res.success and res.outcome == "start_collision"


def test_the_mesh_frame_is_the_body_frame():
    # the same box, its vertices shifted in its own frame and the body shifted back: same world geometry
    shifted = GraspSimulator([box_on_table(offset=(0.1, -0.05, 0.02))])
    assert shifted.trial(grasp([0, 0, 0.08], [1, 0, 0], [0, 0, -1])).success
    assert not shifted.trial(grasp([0.1, -0.05, 0.08], [1, 0, 0], [0, 0, -1])).success


def test_a_trial_is_deterministic_for_a_seed(sim):
    T = grasp([0.005, 0.01, 0.07], [1, 0, 0], [0, 0.3, -1] / np.linalg.norm([0, 0.3, -1]))
    a = sim.trial(T, seed=3, index=1)
    poses_a = sim.object_poses()
    b = sim.trial(T, seed=3, index=1)
    np.testing.assert_array_equal(poses_a, sim.object_poses())
    assert a == b


def test_run_jobs_gives_the_same_results_with_workers():
    grasps = np.stack([grasp([0, 0, 0.08], [1, 0, 0], [0, 0, -1]), grasp([0, 0, 0.17], [1, 0, 0], [0, 0, -1])])
    jobs = [TrialJob([box_on_table()], grasps, seed=1), TrialJob([box_on_table()], grasps[::-1], seed=1)]
    serial = run_jobs(jobs, workers=1)
    assert [r.success for r in serial[0]] == [True, False]
    assert run_jobs(jobs, workers=2) == serial


def test_a_mug_is_split_into_convex_parts_and_cached(tmp_path):
    mug = trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.08)
    h5 = tmp_path / "mug_0_00001.h5"
    parts = object_parts(h5, mug)
    assert len(parts) > 1  # a single hull would fill the mug's cavity
    assert parts_path(h5).exists()
    cached = load_parts(parts_path(h5))
    assert len(cached) == len(parts)
    np.testing.assert_allclose(np.concatenate(cached), np.concatenate(parts), atol=1e-6)
    inside = np.array([[0.0, 0.0, 0.0]])  # the cavity's centre lies in no part's hull
    assert not any(trimesh.convex.convex_hull(p).contains(inside)[0] for p in parts)


def test_stored_convex_pieces_are_used_instead_of_coacd(tmp_path, monkeypatch):
    import h5py

    from tsgrasp.data.library import write_convex_parts
    from tsgrasp.sim import parts as parts_module

    boxes = [trimesh.creation.box(extents=[0.1, 0.02, 0.02]),
             trimesh.creation.box(extents=[0.02, 0.1, 0.02]).apply_translation([0.04, 0.04, 0.0])]
    ell = trimesh.boolean.union(boxes)  # an L: concave, so decompose() would run CoACD
    h5 = tmp_path / "urdf_000.h5"
    with h5py.File(h5, "w") as f:
        write_convex_parts(f, [b.vertices for b in boxes])
    monkeypatch.setattr(parts_module, "decompose", lambda *a: pytest.fail("CoACD ran despite stored parts"))
    parts = object_parts(h5, ell)
    assert len(parts) == 2
    for got, box in zip(parts, boxes, strict=True):
        np.testing.assert_allclose(np.sort(got, axis=0), np.sort(box.vertices, axis=0), atol=1e-6)
    assert parts_path(h5).exists()


def test_a_crash_inside_coacd_costs_one_decomposition_not_the_process(caplog):
    from tsgrasp.sim.parts import DecompositionConfig, run_coacd_isolated

    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    # os.abort() is what CoACD's failed C++ assertion does to its process
    assert run_coacd_isolated(box.vertices, box.faces, DecompositionConfig(), code="import os; os.abort()") == []
    assert "CoACD crashed" in caplog.text


def test_a_corrupt_parts_file_names_itself(tmp_path):
    bad = tmp_path / "x.parts.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="x.parts.npz"):
        load_parts(bad)
