import pytest
import torch

from tsgrasp.train import presets
from tsgrasp.train.tasks import build_task, drop_older_frames, without_frames
from tsgrasp.train.trainer import TrainConfig, resolve_preset

from .test_trainer import tiny_preset


def window(B: int = 2, T: int = 3, P: int = 400, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    points = torch.rand((B, T, P, 3), generator=g) * 0.2 + torch.tensor([0.0, 0.0, 0.5])
    return {"points": points, "point_valid": torch.ones((B, T, P), dtype=torch.bool)}


def test_the_newest_frame_is_never_dropped_and_older_ones_at_the_rate():
    torch.manual_seed(0)
    keep = drop_older_frames((4000, 4), 0.3, torch.device("cpu"))
    assert keep[:, -1].all()
    assert abs(float((~keep[:, :-1]).float().mean()) - 0.3) < 0.02


def test_outputs_of_kept_frames_are_the_net_on_the_kept_frames_alone():
    """Oracle: the window with the dropped frame's points removed, through ``forward_points`` with the kept
    frames' own time indices; every frame kept gives the plain forward."""
    p = tiny_preset(frames=3)
    torch.manual_seed(0)
    task = build_task(p.model, p.loss).eval()
    batch = window()
    B, T, P, _ = batch["points"].shape
    with torch.no_grad():
        full = task.outputs(batch, torch.ones((B, T), dtype=torch.bool))
        plain = task.outputs(batch)
        keep = torch.tensor([[False, True, True], [True, False, True]])
        kept = task.outputs(batch, keep)
        for b in range(B):
            frames = keep[b].nonzero()[:, 0]
            pts = batch["points"][b, frames].reshape(-1, 3)
            t = frames.repeat_interleave(P)
            alone = task.net.forward_points(pts, torch.zeros_like(t), t)
            for k in ("logit", "width"):
                got = kept[k][b, frames].reshape(len(pts), *kept[k].shape[3:])
                torch.testing.assert_close(got, alone[k], atol=1e-5, rtol=1e-5)
                assert (kept[k][b, ~keep[b]] == 0).all()
    for k in plain:
        torch.testing.assert_close(full[k], plain[k], atol=1e-5, rtol=1e-5)


def test_a_dropped_frame_gets_no_loss(data_dir, monkeypatch):
    """With a frame dropped, its labels do not change the training loss; a kept frame's do."""
    from tsgrasp.data.dataset import GraspDataset, collate
    from tsgrasp.train import tasks

    p = tiny_preset(frames=2)
    torch.manual_seed(0)
    task = build_task(p.model, p.loss)
    task.frame_dropout = 0.5
    monkeypatch.setattr(tasks, "drop_older_frames", lambda shape, rate, device: torch.tensor([[False, True]]))
    batch = collate([GraspDataset(data_dir, "train", p.data)[0]])
    target = without_frames(batch, torch.tensor([[False, True]]))
    assert not target["point_valid"][0, 0].any() and batch["point_valid"][0, 0].any()  # the batch is left as it was

    def loss_with_labels_flipped(frame: int | None) -> float:
        torch.manual_seed(1)  # the same batch-norm batch and the same draws in every call
        b = dict(batch, labels=batch["labels"].clone())
        if frame is not None:
            b["labels"][0, frame] = ~b["labels"][0, frame].bool()
        return float(task(b)["bce"].detach())

    base = loss_with_labels_flipped(None)
    assert loss_with_labels_flipped(0) == base
    assert loss_with_labels_flipped(1) != base


def test_frame_dropout_is_validated_and_reaches_only_multi_frame_4d_presets(monkeypatch):
    with pytest.raises(ValueError, match="frame_dropout must be in"):
        TrainConfig(preset="tsgrasp-4-cpu", frame_dropout=1.0)
    with pytest.raises(ValueError, match="frame_dropout must be in"):
        TrainConfig(preset="tsgrasp-4-cpu", frame_dropout=-0.1)
    resolve_preset(TrainConfig(preset="tsgrasp-4-cpu", frame_dropout=0.5))
    for preset in ("tsgrasp-1-cpu", "tsgrasp-4-coarse-cpu", "cgn-cpu"):
        with pytest.raises(ValueError, match="frame_dropout: only a multi-frame 4-D"):
            resolve_preset(TrainConfig(preset=preset, frame_dropout=0.5))
    monkeypatch.setitem(presets.PRESETS, "tiny", tiny_preset)
    resolve_preset(TrainConfig(preset="tiny", frame_dropout=0.5))
