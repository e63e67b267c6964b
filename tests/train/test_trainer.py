import csv
import json
import os
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from tsgrasp.train import presets
from tsgrasp.train.trainer import TrainConfig, resumed_wall_s, train

from ..conftest import tiny_config

TINY_UNET = presets.UNetConfig(widths=(8, 8, 8, 8, 8, 8, 8, 8), init_dim=8, out_dim=16, stem_kernel=3)


def tiny_preset(frames: int = 2) -> presets.Preset:
    model = presets.TSGraspConfig(frames=frames, unet=TINY_UNET, heads=presets.HeadConfig(in_dim=16, hidden=16))
    data = presets.DatasetConfig(frames=frames, points_per_frame=1500)
    return presets.Preset("tiny", model, data, batch_size=1, lr=3e-3, epochs=50)


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(presets.PRESETS, "tiny", tiny_preset)
    return "tiny"


def test_training_reduces_the_loss_on_a_batch(data_dir, tiny):
    from tsgrasp.data.dataset import GraspDataset, collate
    from tsgrasp.train.tasks import build_task

    p = tiny_preset()
    torch.manual_seed(0)
    task = build_task(p.model, p.loss)
    batch = collate([GraspDataset(data_dir, "train", p.data)[i] for i in range(2)])
    opt = torch.optim.Adam(task.parameters(), lr=3e-3)
    first = None
    for _ in range(12):
        loss = task(batch)["total"]
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    task.eval()
    with torch.no_grad():
        assert float(task(batch)["total"]) < first


def test_run_writes_logs_checkpoints_and_config(tmp_path, data_dir, tiny):
    cfg = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=4, checkpoint_every=2,
                      log_every=1, val_examples=0)
    summary = train(cfg)
    assert summary["steps"] == 4
    run = tmp_path / "run"
    assert json.loads((run / "config.json").read_text())["preset"]["name"] == "tiny"
    assert (run / "train.csv").read_text().count("\n") == 5
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["step"] == 4
    with pytest.raises(ValueError, match="--resume"):
        train(cfg)


def assert_identical_resume(tmp_path, base: TrainConfig, stop: int) -> None:
    """A run of ``base.max_steps`` steps equals one interrupted after ``stop`` steps and resumed."""
    train(replace(base, out=tmp_path / "straight"))
    train(replace(base, out=tmp_path / "split", max_steps=stop))
    train(replace(base, out=tmp_path / "split", resume=True))
    last = f"checkpoints/step-{base.max_steps:07d}.safetensors"
    a, b = load_file(str(tmp_path / "straight" / last)), load_file(str(tmp_path / "split" / last))
    params = [k for k in a if k.startswith("model.")]
    assert params and all(torch.equal(a[k], b[k]) for k in params)


def test_resume_takes_the_identical_next_step(tmp_path, data_dir, tiny):
    base = TrainConfig(data=data_dir, preset=tiny, max_steps=3, checkpoint_every=2, val_examples=0, log_every=1)
    assert_identical_resume(tmp_path, base, stop=2)


def test_a_resumed_run_counts_the_wall_time_of_every_session(tmp_path, data_dir, tiny):
    """Model cards quote a run's training budget: a resumed run once recorded only its last session."""
    base = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", checkpoint_every=1, val_examples=0)
    first = train(replace(base, max_steps=2))
    second = train(replace(base, max_steps=3, resume=True))
    assert second["session_wall_s"] > 0
    assert second["wall_s"] == pytest.approx(first["wall_s"] + second["session_wall_s"])
    meta = json.loads((tmp_path / "run" / "checkpoints" / "step-0000003.json").read_text())
    assert meta["wall_s"] == meta["extra"]["wall_s"] == second["wall_s"]


def test_resumed_wall_time_of_checkpoints_older_than_the_field():
    assert resumed_wall_s({"wall_s": 7.0, "extra": {"wall_s": 3.0}}) == 7.0
    assert resumed_wall_s({"extra": {"wall_s": 3.0}}) == 3.0  # the final save of an old session
    assert resumed_wall_s({"extra": {}}) == 0.0  # an old periodic checkpoint: unknown, counted as none


def test_two_process_gloo_run(tmp_path, data_dir):
    """torchrun with 2 CPU processes (gloo) trains a few steps and rank 0 writes the checkpoint."""
    script = tmp_path / "ddp.py"
    script.write_text(
        "import os\n"
        "import sys\n"
        "from pathlib import Path\n"
        "from tsgrasp.train import presets\n"
        "from tests.train.test_trainer import tiny_preset\n"
        "from tsgrasp.train.trainer import TrainConfig, train\n"
        "presets.PRESETS['tiny'] = tiny_preset\n"
        "s = train(TrainConfig(data=Path(sys.argv[1]), preset='tiny', out=Path(sys.argv[2]), max_steps=2,\n"
        "                      val_examples=0, device='cpu'))\n"
        # one file per rank: two processes printing to one pipe interleave their characters
        "Path(sys.argv[2]).mkdir(parents=True, exist_ok=True)\n"
        "Path(sys.argv[2], 'rank' + os.environ['RANK']).write_text(f\"WORLD {s['world_size']} STEPS {s['steps']}\")\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).parents[2])}
    with socket.socket() as sock:  # a free port: a fixed one fails while an earlier run's socket lingers
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_addr=127.0.0.1",
           f"--master_port={port}", str(script), str(data_dir), str(tmp_path / "ddp")]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert [(tmp_path / "ddp" / f"rank{r}").read_text() for r in (0, 1)] == ["WORLD 2 STEPS 2"] * 2
    assert (tmp_path / "ddp" / "checkpoints" / "step-0000002.safetensors").exists()


def test_cgn_training_steps_reduce_the_loss(data_dir):
    from tests.model.test_cgn import tiny_cgn
    from tsgrasp.data.dataset import DatasetConfig, GraspDataset, collate
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.tasks import build_task

    cfg = tiny_cgn().cfg
    torch.manual_seed(0)
    task = build_task(cfg, LossConfig(bce_top_fraction=0.25))
    ds = GraspDataset(data_dir, "train", DatasetConfig(frames=1, points_per_frame=1500))
    batch = collate([ds[i] for i in range(2)])
    opt = torch.optim.Adam(task.parameters(), lr=3e-3)
    losses = []
    for _ in range(10):
        torch.manual_seed(1)  # same resampling every step: the loss is compared on one fixed input
        loss = task(batch)["total"]
        losses.append(float(loss.detach()))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert min(losses[-3:]) < losses[0]


def test_a_broken_val_split_stops_training_instead_of_dropping_validation(tmp_path, data_dir, tiny, monkeypatch):
    from tsgrasp.train import trainer

    real = trainer.GraspDataset

    def dataset(root, split, cfg):
        if split == "val":
            raise ValueError("val shard unreadable")
        return real(root, split, cfg)

    monkeypatch.setattr(trainer, "GraspDataset", dataset)
    with pytest.raises(ValueError, match="val shard unreadable"):
        train(TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=1))
    assert not (tmp_path / "run").exists()  # a refused run leaves no config.json that looks like a run


def test_a_run_from_a_model_records_its_lineage_and_a_refused_init_leaves_no_run(tmp_path, data_dir, tiny):
    from tsgrasp.model.pretrained import export_pretrained

    base = TrainConfig(data=data_dir, preset=tiny, max_steps=1, val_examples=0)
    train(replace(base, out=tmp_path / "first"))
    weights = tmp_path / "weights"
    export_pretrained(tmp_path / "first", "base", "card", {"training": {"wall_s": 5.0}}, weights_dir=weights)
    with pytest.raises(ValueError, match="no-such-model"):
        train(replace(base, out=tmp_path / "bad", init_from="no-such-model", init_weights_dir=weights))
    assert not (tmp_path / "bad").exists()
    train(replace(base, out=tmp_path / "run", init_from="base", init_weights_dir=weights))
    rec = json.loads((tmp_path / "run" / "init_record.json").read_text())
    assert rec["init_from"] == "base" and rec["lineage"][-1]["training"] == {"wall_s": 5.0}


def test_an_empty_val_split_is_announced(tmp_path, data_dir, tiny, caplog):
    import logging

    with caplog.at_level(logging.WARNING):
        train(TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=1))
    assert "has no validation examples" in caplog.text and "--val-examples 0" in caplog.text


def test_resume_with_fresh_orbits_takes_the_identical_next_step(tmp_path, data_dir, monkeypatch):
    """Fresh trajectories were drawn from an unseeded generator: a resumed run rendered other views."""
    def fresh() -> presets.Preset:
        p = tiny_preset()
        return replace(p, data=replace(p.data, fresh_trajectories=True), epochs=3)

    monkeypatch.setitem(presets.PRESETS, "fresh", fresh)
    base = TrainConfig(data=data_dir, preset="fresh", max_steps=6, checkpoint_every=100, val_examples=0)
    train(replace(base, out=tmp_path / "straight"))
    train(replace(base, out=tmp_path / "split", max_steps=5))  # into the second epoch (4 steps per epoch)
    train(replace(base, out=tmp_path / "split", resume=True))
    a = load_file(str(tmp_path / "straight/checkpoints/step-0000006.safetensors"))
    b = load_file(str(tmp_path / "split/checkpoints/step-0000006.safetensors"))
    params = [k for k in a if k.startswith("model.")]
    assert params and all(torch.equal(a[k], b[k]) for k in params)


def test_bf16_mixed_precision_trains_fp32_master_weights(data_dir, tiny):
    from tsgrasp.data.dataset import GraspDataset, collate
    from tsgrasp.train.tasks import build_task

    p = tiny_preset()
    batch = collate([GraspDataset(data_dir, "train", p.data)[i] for i in range(2)])
    torch.manual_seed(0)
    task = build_task(p.model, p.loss)
    torch.manual_seed(1)
    fp32_loss = float(task(batch)["total"].detach())  # same weights and dropout masks as the first bf16 step
    task.dtype = torch.bfloat16
    opt = torch.optim.Adam(task.parameters(), lr=3e-3)
    first = None
    for step in range(12):
        torch.manual_seed(1 + step)
        loss = task(batch)["total"]
        assert loss.dtype == torch.float32  # losses are computed outside the autocast region
        if first is None:
            first = float(loss.detach())
            assert abs(first - fp32_loss) < 0.05 * abs(fp32_loss)
        opt.zero_grad()
        loss.backward()
        assert all(q.dtype == torch.float32 and (q.grad is None or q.grad.dtype == torch.float32)
                   for q in task.parameters())
        opt.step()
    task.eval()
    with torch.no_grad():
        assert float(task(batch)["total"]) < first


def test_train_config_precision(tmp_path, data_dir, tiny):
    with pytest.raises(ValueError, match="TrainConfig.precision: expected one of"):
        TrainConfig(data=data_dir, preset=tiny, precision="fp16")
    cfg = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=2, val_examples=0, precision="bf16")
    assert train(cfg)["steps"] == 2
    weights = load_file(str(tmp_path / "run" / "checkpoints" / "step-0000002.safetensors"))
    assert {w.dtype for w in weights.values() if w.is_floating_point()} == {torch.float32}


def test_warmup_ramps_the_learning_rate_then_hands_back_to_the_schedule(tmp_path, data_dir, tiny):
    cfg = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=5, log_every=1, val_examples=0,
                      lr=1e-3, warmup_steps=4)
    train(cfg)
    with open(tmp_path / "run" / "train.csv") as f:
        lrs = [float(row["lr"]) for row in csv.DictReader(f)]
    assert lrs[:4] == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3])
    # step 5 is the schedule's own rate: the full rate, or its first per-epoch decay where an epoch has ended
    decay = presets.get_preset(tiny).lr_decay
    assert lrs[4] == pytest.approx(1e-3) or lrs[4] == pytest.approx(1e-3 * decay)


def test_warmup_is_part_of_an_identical_resume(tmp_path, data_dir, tiny):
    base = TrainConfig(data=data_dir, preset=tiny, max_steps=3, checkpoint_every=1, val_examples=0, warmup_steps=3)
    assert_identical_resume(tmp_path, base, stop=1)


def test_warmup_steps_must_not_be_negative(data_dir, tiny):
    with pytest.raises(ValueError, match="warmup_steps"):
        TrainConfig(data=data_dir, preset=tiny, warmup_steps=-1)


def test_loss_overrides_reach_the_preset_and_bad_values_are_refused():
    from tsgrasp.train.trainer import resolve_preset

    base = resolve_preset(TrainConfig(preset="tsgrasp-1-cpu"))
    tuned = resolve_preset(TrainConfig(preset="tsgrasp-1-cpu", bce_top_fraction=1.0, adds_weight=3.0))
    assert (base.loss.bce_top_fraction, base.loss.adds_weight) == (0.25, 10.0)  # the CPU presets' hard BCE
    assert (tuned.loss.bce_top_fraction, tuned.loss.adds_weight) == (1.0, 3.0)
    assert tuned.loss.width_weight == base.loss.width_weight and tuned.model == base.model
    with pytest.raises(ValueError, match="bce_top_fraction"):
        resolve_preset(TrainConfig(preset="tsgrasp-1-cpu", bce_top_fraction=1.5))
    with pytest.raises(ValueError, match="adds_weight"):
        resolve_preset(TrainConfig(preset="tsgrasp-1-cpu", adds_weight=-1.0))


def test_data_overrides_reach_the_preset_together_and_bad_values_are_refused():
    from tsgrasp.train.trainer import resolve_preset

    base = resolve_preset(TrainConfig(preset="tsgrasp-4-cpu"))
    tuned = resolve_preset(TrainConfig(preset="tsgrasp-4-cpu", points_per_frame=3000, sensor="underwater-stereo"))
    assert base.data.points_per_frame == 12000 and base.data.sensor == "none"
    assert (tuned.data.points_per_frame, tuned.data.sensor) == (3000, "underwater-stereo")
    assert tuned.data.workspace == base.data.workspace and tuned.model == base.model
    with pytest.raises(ValueError, match="points_per_frame"):
        TrainConfig(preset="tsgrasp-4-cpu", points_per_frame=0)
    import tyro

    cfg = tyro.cli(TrainConfig, args=["--preset", "tsgrasp-1-cpu", "--points-per-frame", "1500"])
    assert resolve_preset(cfg).data.points_per_frame == 1500


def test_the_time_taps_override_reaches_a_4d_preset_only():
    from tsgrasp.train.trainer import resolve_preset

    assert resolve_preset(TrainConfig(preset="tsgrasp-4-cpu")).model.unet.time_taps
    tuned = resolve_preset(TrainConfig(preset="tsgrasp-4-cpu", time_taps=False))
    assert not tuned.model.unet.time_taps and tuned.model.unet.D == 4
    for preset in ("tsgrasp-1-cpu", "tsgrasp-4-coarse-cpu", "cgn-cpu"):
        with pytest.raises(ValueError, match="only a 4-D TSGrasp preset"):
            resolve_preset(TrainConfig(preset=preset, time_taps=False))


def test_the_documented_no_time_taps_flag_parses():
    """README and the field's help name ``--no-time-taps``; a ``bool | None`` field had given tyro only
    ``--time-taps {None,True,False}``, so the documented command failed."""
    import tyro

    cfg = tyro.cli(TrainConfig, args=["--preset", "tsgrasp-4-cpu", "--no-time-taps"])
    assert cfg.time_taps is False
    assert tyro.cli(TrainConfig, args=["--preset", "tsgrasp-4-cpu"]).time_taps is True


def test_resume_refuses_a_changed_loss(tmp_path, data_dir, tiny):
    cfg = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / "run", max_steps=1, val_examples=0)
    train(cfg)
    with pytest.raises(ValueError, match="another preset/config \\(differs in: loss;"):
        train(replace(cfg, resume=True, max_steps=2, bce_top_fraction=0.25))


def test_the_time_tap_scale_multiplies_only_the_time_taps_update_in_a_run(tmp_path, data_dir, tiny):
    """One step at scales 1, 2 and 3 from the same start: the time taps move by equal increments, the
    rest of the weights identically."""
    from tsgrasp.train.tasks import build_task
    from tsgrasp.train.updates import time_taps

    p = tiny_preset()
    step1 = {}
    for s in (1.0, 2.0, 3.0):
        cfg = TrainConfig(data=data_dir, preset=tiny, out=tmp_path / f"s{s}", max_steps=1, val_examples=0,
                          time_tap_lr_scale=s)
        train(cfg)
        step1[s] = load_file(str(tmp_path / f"s{s}" / "checkpoints" / "step-0000001.safetensors"))
    task = build_task(p.model, p.loss)
    names = {id(w): n for n, w in task.named_parameters()}
    taps = {f"model.{names[id(w)]}": rows for w, rows in time_taps(task)}
    assert taps
    moved = 0
    for k in (k for k in step1[1.0] if k.startswith("model.")):
        a, b, c = step1[1.0][k], step1[2.0][k], step1[3.0][k]
        if k not in taps:
            assert torch.equal(a, b) and torch.equal(a, c), k
            continue
        rows = taps[k]
        others = torch.ones(a.shape[0], dtype=torch.bool)
        others[rows] = False
        assert torch.equal(a[others], b[others]) and torch.equal(a[others], c[others])
        moved += not torch.equal(a[rows], b[rows])  # levels with one time slice read no other frame
        torch.testing.assert_close(c[rows] - b[rows], b[rows] - a[rows])
    assert moved > 0


def test_an_out_path_that_is_a_file_is_refused_by_train_and_generate(tmp_path, data_dir, tiny):
    from tsgrasp.data.generate import generate

    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(ValueError, match="exists and is a file; expected a run directory"):
        train(TrainConfig(data=data_dir, preset=tiny, out=afile, max_steps=1, val_examples=0))
    with pytest.raises(ValueError, match="exists and is a file; expected a data set directory"):
        next(iter(generate(tiny_config(afile, scenes=4, split_fractions=(1.0, 0.0, 0.0)))))
    assert afile.read_text() == "x"
