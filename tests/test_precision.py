import pytest
import torch

from tsgrasp import precision


def test_cpu_flags_are_read_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512f amx_bf16\n\nprocessor\t: 1\nflags\t\t: fpu\n")
    assert precision.cpu_flags(info) == {"fpu", "avx2", "avx512f", "amx_bf16"}
    assert precision.cpu_flags(tmp_path / "missing") is None


@pytest.mark.parametrize(("flags", "native"), [({"avx2", "amx_bf16"}, True), ({"avx512_bf16"}, True),
                                               ({"avx2", "avx512f"}, False), (set(), False)])
def test_native_bf16_on_cpu_follows_the_flags(flags, native, monkeypatch):
    monkeypatch.setattr(precision, "cpu_flags", lambda: flags)
    assert precision.native_bf16(torch.device("cpu")) is native


def test_auto_is_fp32_without_native_bf16_and_never_probes(monkeypatch):
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    monkeypatch.setattr(precision, "_faster", {})

    def no_probe(*args):
        raise AssertionError("the probe must not run without native bf16")

    monkeypatch.setattr(precision, "time_convs", no_probe)
    assert precision.resolve_precision("auto", "cpu") == torch.float32


@pytest.mark.parametrize(("bf16_s", "chosen"), [(0.5, torch.bfloat16), (0.7, torch.bfloat16), (0.8, torch.float32),
                                              (0.95, torch.float32), (1.2, torch.float32)])
def test_auto_picks_bf16_only_when_the_probe_measures_it_faster(bf16_s, chosen, monkeypatch):
    monkeypatch.setattr(precision, "native_bf16", lambda device: True)
    monkeypatch.setattr(precision, "_faster", {})
    calls = []

    def probe(*args):
        calls.append(1)
        return {torch.float32: 1.0, torch.bfloat16: bf16_s}

    monkeypatch.setattr(precision, "time_convs", probe)
    assert precision.resolve_precision("auto", "cpu") == chosen
    assert precision.resolve_precision("auto", "cpu") == chosen
    assert len(calls) == 1  # decided once per process


def test_explicit_precisions_and_bad_values(monkeypatch, caplog):
    assert precision.resolve_precision("fp32", "cpu") == torch.float32
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    assert precision.resolve_precision("bf16", "cpu") == torch.bfloat16  # honoured, with a warning
    assert "emulated" in caplog.text
    with pytest.raises(ValueError, match=r"precision: expected one of \('auto', 'fp32', 'bf16'\), got 'fp16'"):
        precision.resolve_precision("fp16", "cpu")


def test_the_probe_times_both_precisions():
    feats, weight, cache = precision.probe_input(torch.device("cpu"))
    assert 10_000 < len(feats) < 40_000
    t = precision.time_convs(feats[:4000], weight, cache.__class__(cache.coords[:4000], 1), reps=1)
    assert set(t) == {torch.float32, torch.bfloat16} and all(0 < v < 60 for v in t.values())


def test_autocast_is_a_no_op_for_fp32():
    a = torch.randn(4, 3)
    with precision.autocast(torch.float32, "cpu"):
        assert (a @ a.T).dtype == torch.float32
    with precision.autocast(torch.bfloat16, "cpu"):
        assert (a @ a.T).dtype == torch.bfloat16


@pytest.mark.parametrize(("bf16_s", "chosen"), [(0.002, torch.bfloat16), (0.02, torch.float32)])
def test_auto_times_a_callers_workload_once_per_key(bf16_s, chosen, monkeypatch, timed_auto):
    import time

    made, runs = [], []

    def make(dtype):
        made.append(dtype)
        seconds = bf16_s if dtype == torch.bfloat16 else 0.01
        return lambda: runs.append(dtype) or time.sleep(seconds)

    workload = precision.Workload("model-a", make)
    assert precision.resolve_precision("auto", "cpu", workload) == chosen
    assert precision.resolve_precision("auto", "cpu", workload) == chosen
    assert made == [torch.float32, torch.bfloat16] and len(runs) == 2 * (workload.reps + 1)  # once per key
    assert set(precision._faster) == {"cpu:model-a"}  # the generic probe never ran
    monkeypatch.setattr(precision, "native_bf16", lambda device: False)
    assert precision.resolve_precision("auto", "cpu", precision.Workload("model-b", make)) == torch.float32
    assert len(made) == 2  # without native bf16 nothing is timed
