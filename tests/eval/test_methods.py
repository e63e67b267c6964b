import pytest
import torch

from tsgrasp.eval.evaluate import EvaluateConfig, load_methods


def test_methods_run_in_the_evaluation_precision():
    torch.manual_seed(0)
    window = [torch.rand(3000, 3) * torch.tensor([0.4, 0.4, 0.1]) + torch.tensor([-0.2, -0.2, 1.0]) for _ in range(4)]
    names = ("tsgrasp-4", "contact-graspnet")
    fp32, bf16 = load_methods(names, precision="fp32"), load_methods(names, precision="bf16")
    assert [m.dtype for m in bf16] == [torch.bfloat16] * 2 and [m.dtype for m in fp32] == [torch.float32] * 2
    for a, b in zip(fp32, bf16, strict=True):
        pa = a.predict(window, torch.Generator().manual_seed(1))
        pb = b.predict(window, torch.Generator().manual_seed(1))
        assert torch.equal(pa.positions, pb.positions)
        assert 0 < float((pa.grasp_conf - pb.grasp_conf).abs().max()) < 0.02


def test_a_still_method_sees_its_newest_frame_in_every_slot_of_the_window():
    torch.manual_seed(0)
    window = [torch.rand(3000, 3) * torch.tensor([0.4, 0.4, 0.1]) + torch.tensor([-0.2, -0.2, 1.0]) for _ in range(4)]
    plain, still = load_methods(("tsgrasp-4", "tsgrasp-4@still"))
    assert still.name == "tsgrasp-4@still" and still.still and not plain.still
    moving, held, repeated = plain.predict(window), still.predict(window), plain.predict([window[-1]] * 4)
    assert torch.equal(held.positions, window[-1]) and torch.equal(held.grasp_conf, repeated.grasp_conf)
    assert float((held.grasp_conf - moving.grasp_conf).abs().max()) > 1e-3  # the older frames do change it
    for one_frame in ("tsgrasp-1@still", "contact-graspnet@still"):
        with pytest.raises(ValueError, match=f"methods: {one_frame}: @still repeats the newest frame"):
            load_methods((one_frame,))


def test_a_newest_k_method_sees_only_the_newest_k_frames_in_the_last_slots():
    torch.manual_seed(0)
    window = [torch.rand(3000, 3) * torch.tensor([0.4, 0.4, 0.1]) + torch.tensor([-0.2, -0.2, 1.0]) for _ in range(4)]
    plain, two = load_methods(("tsgrasp-4", "tsgrasp-4@newest2"))
    assert two.newest == 2 and not two.still and plain.newest is None
    short, full, direct = two.predict(window), plain.predict(window), plain.predict(window[-2:])
    assert torch.equal(short.positions, window[-1]) and torch.equal(short.grasp_conf, direct.grasp_conf)
    assert float((short.grasp_conf - full.grasp_conf).abs().max()) > 1e-3  # the two oldest frames do change it
    padded = load_methods(("tsgrasp-4@pad2",))[0]
    assert padded.newest == 2 and padded.pad
    by_hand = plain.predict([window[-2]] * 3 + [window[-1]])  # the oldest of the two in every empty slot
    assert torch.equal(padded.predict(window).grasp_conf, by_hand.grasp_conf)
    for bad, why in (("tsgrasp-4@newest4", "keeps fewer frames than the model's window, which holds 4"),
                     ("tsgrasp-4@pad4", "@pad4 keeps fewer frames"), ("tsgrasp-4@pad0", "expected @padK"),
                     ("tsgrasp-1@newest1", "which holds 1"), ("tsgrasp-4@newest0", "expected @newestK"),
                     ("tsgrasp-4@newestx", "expected @newestK")):
        with pytest.raises(ValueError, match=f"methods: {bad}: .*{why}"):
            load_methods((bad,))


def test_evaluate_config_names_a_bad_precision():
    with pytest.raises(ValueError, match="EvaluateConfig.precision: expected one of"):
        EvaluateConfig(precision="fp16")


RANKED = "tsgrasp-4"
"""The shipped model whose ranking the physics-ranking tests check."""


def observed_box_on_table() -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame points of a 6 cm box on a table 1 m below a downward camera: the box's top face and the table
    around its footprint (a cloud filled through the box's volume leaves no hand free of points)."""
    table = torch.rand(6000, 2) * 0.4 - 0.2
    table = table[(table.abs() > 0.03).any(1)]
    box = torch.cat([torch.rand(3000, 2) * 0.06 - 0.03, torch.full((3000, 1), 0.94)], 1)
    return torch.cat([table, torch.ones(len(table), 1)], 1), box


def test_the_physics_ranking_with_the_hand_check_ranks_only_hands_free_of_the_cloud():

    from tsgrasp.eval.physics import PhysicsEvalConfig, physics_ranking
    from tsgrasp.stream.selection import collides

    torch.manual_seed(0)
    # a table at 1 m in front of the camera with a box on it, as a camera sees them: the shipped TSGrasp-4 puts some
    # hands into the table (the 395-minute TSGrasp-1 finds no hand there that both checks keep: it is not confident
    # anywhere on this flat synthetic box, max 0.18)
    table, box = observed_box_on_table()
    window = [torch.cat([table, box])]
    (method,) = load_methods((RANKED,))
    ranking = physics_ranking(PhysicsEvalConfig(collision_check=True))
    assert ranking.collision_check and ranking.collision_opening == "max" and ranking.threshold == 0.0
    plain, checked = method.predict(window), method.predict(window, selection=ranking)
    cloud = window[-1].numpy()

    def hits(pred):
        sel = pred.selected.numpy()
        return collides(pred.poses[sel].numpy(), pred.widths[sel].numpy(), cloud, ranking)

    assert len(checked.selected) and not hits(checked).any()
    assert hits(plain).any()  # without the check some ranked hands sweep through the table or the box


def test_the_physics_ranking_with_the_table_check_ranks_only_hands_above_the_table():
    import numpy as np

    from tsgrasp.eval.physics import PhysicsEvalConfig, physics_ranking
    from tsgrasp.geometry.plane import plane_from_height
    from tsgrasp.stream.selection import reaches_below

    assert physics_ranking(PhysicsEvalConfig()).support_z is None
    ranking = physics_ranking(PhysicsEvalConfig(table_check=True))
    assert ranking.support_z == 0.0 and ranking.collision_check
    torch.manual_seed(0)
    # the camera 1 m above the table top (world z = 0), looking straight down
    T_world_cam = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]])
    table, box = observed_box_on_table()
    window = [torch.cat([table, box])]
    (method,) = load_methods((RANKED,))
    plain = method.predict(window)
    checked = method.predict(window, selection=ranking, T_world_cam=T_world_cam)

    def below(pred):
        sel = pred.selected.numpy()
        return reaches_below(pred.poses[sel].numpy(), pred.widths[sel].numpy(), plane_from_height(T_world_cam, 0.0),
                             ranking)

    assert len(checked.selected) and not below(checked).any()
    assert below(plain).any()  # unchecked, some ranked hands reach into the table
