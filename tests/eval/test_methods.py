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


def test_evaluate_config_names_a_bad_precision():
    with pytest.raises(ValueError, match="EvaluateConfig.precision: expected one of"):
        EvaluateConfig(precision="fp16")
