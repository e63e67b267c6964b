import json

import pytest
import torch

from tsgrasp.train.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint


def parts():
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.ones(1, 3)).sum().backward()
    opt.step()
    return model, opt, torch.optim.lr_scheduler.ExponentialLR(opt, 0.9)


def test_round_trip(tmp_path):
    model, opt, sched = parts()
    save_checkpoint(tmp_path, 7, 1, model, opt, sched)
    assert latest_checkpoint(tmp_path) == "step-0000007"
    other, opt2, sched2 = parts()
    with torch.no_grad():
        other.weight.zero_()
    stale = tmp_path / "checkpoints" / ".step-0000009.safetensors.tmp99999.safetensors"  # a save killed mid-write
    stale.write_bytes(b"partial")
    meta = load_checkpoint(tmp_path, other, opt2, sched2)
    assert meta["step"] == 7 and torch.equal(other.weight, model.weight)
    assert not stale.exists()


@pytest.mark.parametrize("name, message", [("../../elsewhere", "resolves outside"),
                                           ("/tmp/elsewhere", "resolves outside|absolute"),
                                           (3, "expected a checkpoint name")])
def test_a_pointer_outside_the_run_is_refused(tmp_path, name, message):
    """latest.json is data: naming ../../elsewhere must not make resume read another run's files."""
    model, opt, sched = parts()
    save_checkpoint(tmp_path / "other", 5, 0, model, opt, sched)
    save_checkpoint(tmp_path / "run", 1, 0, model, opt, sched)
    (tmp_path / "run" / "checkpoints" / "latest.json").write_text(json.dumps({"name": name, "step": 5}))
    with pytest.raises(ValueError, match=message) as err:
        latest_checkpoint(tmp_path / "run")
    assert "latest.json" in str(err.value)
    with pytest.raises(ValueError, match=message):
        load_checkpoint(tmp_path / "run", model, opt, sched)


def test_broken_checkpoint_files_are_named(tmp_path):
    model, opt, sched = parts()
    path = save_checkpoint(tmp_path, 3, 0, model, opt, sched)
    pointer = tmp_path / "checkpoints" / "latest.json"
    pointer.write_text("{trunc")
    with pytest.raises(ValueError, match=r"latest.json: expected a checkpoint pointer .* does not parse"):
        latest_checkpoint(tmp_path)
    pointer.write_text(json.dumps({"step": 3}))
    with pytest.raises(ValueError, match=r"latest.json: expected a checkpoint pointer.*missing keys \['name'\]"):
        latest_checkpoint(tmp_path)
    pointer.write_text(json.dumps({"name": "step-0000003", "step": 3}))
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"step-0000003.safetensors: expected a complete safetensors file"):
        load_checkpoint(tmp_path, model, opt, sched)
