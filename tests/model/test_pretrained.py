import re

import pytest
import torch

import tsgrasp
from tsgrasp.data.dataset import DatasetConfig, GraspDataset, poses_of
from tsgrasp.eval.methods import Method
from tsgrasp.geometry import check_rigid
from tsgrasp.model.pretrained import WEIGHTS_DIR, available, load_pretrained, summary

SHIPPED = ("tsgrasp-4", "tsgrasp-4-coarse", "tsgrasp-1", "contact-graspnet", "tsgrasp-4-noisy", "tsgrasp-1-noisy",
           "contact-graspnet-noisy", "tsgrasp-4-sparse", "tsgrasp-1-sparse", "contact-graspnet-sparse")


def test_all_shipped_models_are_there():
    assert set(SHIPPED) <= set(available())


@pytest.mark.parametrize("name", SHIPPED)
def test_load_pretrained_runs_on_a_generated_example(name, tiny_dataset):
    model = tsgrasp.load_pretrained(name)
    assert not model.training
    ds = GraspDataset(tiny_dataset.out, split=None, cfg=DatasetConfig(frames=2, points_per_frame=3000))
    ex = ds[0]
    window = [ex["points"][t][ex["point_valid"][t]] for t in range(2)]
    pred = Method(name, model).predict(window, torch.Generator().manual_seed(0), poses_of(ex)[-2:])
    conf = pred.grasp_conf  # one per prediction point: every newest-frame point, or CGN's sampled ones
    assert conf.shape == (len(pred.positions),) and 0 < len(conf) <= len(window[-1])
    assert torch.isfinite(conf).all() and ((conf >= 0) & (conf <= 1)).all()
    check_rigid(pred.poses.double().numpy())
    assert (pred.positions[:, 2] > 0).all()  # camera frame: in front of the camera


def test_unknown_model_is_named():
    with pytest.raises(ValueError, match="no shipped model 'nope'"):
        tsgrasp.load_pretrained("nope")


def test_model_cards_state_validation_ap():
    from tsgrasp.model.pretrained import WEIGHTS_DIR

    for name in SHIPPED:
        card = (WEIGHTS_DIR / f"{name}.md").read_text()
        assert "validation AP" in card and "wall time" in card
        size = (WEIGHTS_DIR / f"{name}.safetensors").stat().st_size
        assert size <= 25 * 2**20


def copy_shipped(tmp_path, name="tsgrasp-1"):
    import shutil

    from tsgrasp.model.pretrained import WEIGHTS_DIR

    for suffix in (".json", ".safetensors"):
        shutil.copy(WEIGHTS_DIR / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    return tmp_path / f"{name}.json"


def edit_record(path, change) -> None:
    import json

    meta = json.loads(path.read_text())
    change(meta)
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m: m["model_config"].update(frame=4), r"tsgrasp-1.json: model_config: TSGraspConfig: unknown keys"),
        (lambda m: m["model_config"]["unet"].update(widthz=[8]), r"UNetConfig: unknown keys \['widthz'\]"),
        (lambda m: m.update(model_type="PointNet"), r"tsgrasp-1.json: model_type 'PointNet' is not one of"),
        (lambda m: m.pop("model_config"), r"tsgrasp-1.json: expected a model record .*missing keys"),
        (lambda m: m["model_config"]["unet"].update(init_dim=99), r"tsgrasp-1.safetensors: does not match"),
        (lambda m: m.update(views={"median_range_m": [2.5, 1.5]}), r"tsgrasp-1.json: views.median_range_m: expected"),
        (lambda m: m.update(views={"median_range_m": "far"}), r"tsgrasp-1.json: views.median_range_m: expected"),
    ],
)
def test_wrong_model_records_name_the_file(tmp_path, change, message):
    edit_record(copy_shipped(tmp_path), change)
    with pytest.raises(ValueError, match=message):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)


def test_truncated_weights_name_the_file(tmp_path):
    weights = copy_shipped(tmp_path).with_suffix(".safetensors")
    weights.write_bytes(weights.read_bytes()[:1000])
    with pytest.raises(ValueError, match=r"tsgrasp-1.safetensors: expected a complete safetensors file"):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)
    with pytest.raises(ValueError, match="resolves outside"):
        tsgrasp.load_pretrained("../tsgrasp-1", weights_dir=tmp_path / "sub")


def test_a_shipped_temperature_divides_the_confidence_logits(tmp_path):
    path = copy_shipped(tmp_path)
    edit_record(path, lambda m: m.pop("calibration", None))
    plain = tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)
    edit_record(path, lambda m: m.update(calibration={"temperature": 2.0}))
    scaled = tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)
    assert plain.heads.temperature == 1.0 and scaled.heads.temperature == 2.0
    feats = torch.randn(64, plain.heads.cfg.in_dim)
    torch.testing.assert_close(scaled.heads(feats)["logit"], plain.heads(feats)["logit"] / 2)
    edit_record(path, lambda m: m.update(calibration={"temperature": -1}))
    with pytest.raises(ValueError, match=r"tsgrasp-1.json: calibration.temperature must be a number in"):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)


def test_export_names_a_missing_checkpoint(tmp_path):
    from tsgrasp.model.pretrained import export_pretrained

    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"no checkpoint step-0000600 in .*run"):
        export_pretrained(tmp_path / "run", "x", "", {}, tmp_path / "w", checkpoint="step-0000600")
    with pytest.raises(ValueError, match=r"no checkpoint in .*run"):
        export_pretrained(tmp_path / "run", "x", "", {}, tmp_path / "w")


def test_a_record_s_training_views_reach_the_model(tmp_path):
    path = copy_shipped(tmp_path)
    edit_record(path, lambda m: m.pop("views", None))
    assert tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path).training_views is None
    edit_record(path, lambda m: m.update(views={"median_range_m": [1.4, 2.6], "examples": 64}))
    assert tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path).training_views == (1.4, 2.6)


def test_a_record_s_training_spacing_reaches_the_model_and_a_bad_one_is_named(tmp_path):
    path = copy_shipped(tmp_path)
    edit_record(path, lambda m: m.update(views={"median_range_m": [1.4, 2.6], "examples": 64}))
    assert tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path).training_spacing is None  # older records
    edit_record(path, lambda m: m["views"].update(angular_spacing_rad=[0.0036, 0.0052]))
    assert tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path).training_spacing == (0.0036, 0.0052)
    edit_record(path, lambda m: m["views"].update(angular_spacing_rad=[0.005, 0.001]))
    with pytest.raises(ValueError, match=r"views.angular_spacing_rad: expected \[lo, hi\] radians"):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)


def test_a_weights_dir_that_is_missing_or_holds_no_models_says_so(tmp_path):
    with pytest.raises(ValueError, match="does not exist or is not a directory"):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path / "nope")
    (tmp_path / "checkpoints").mkdir()  # a training run's directory
    with pytest.raises(ValueError, match="holds no model 'tsgrasp-1'.*export it with scripts/export_shipped.py"):
        tsgrasp.load_pretrained("tsgrasp-1", weights_dir=tmp_path)
    copy_shipped(tmp_path)
    with pytest.raises(ValueError, match=r"holds no model 'tsgrasp-4'.*available: \['tsgrasp-1'\]"):
        tsgrasp.load_pretrained("tsgrasp-4", weights_dir=tmp_path)


def test_shipped_tsgrasp_4_runs_without_time_taps_and_the_noisy_one_with_them():
    """reports/time-taps/dropped: the clean model's taps were dropped (validation AP unchanged), the noisy-trained
    model's kept (it loses 15 % of its underwater AP without them); a re-export must keep both choices."""
    from tsgrasp.sparse import Conv, kernel_offsets

    clean, noisy = tsgrasp.load_pretrained("tsgrasp-4"), tsgrasp.load_pretrained("tsgrasp-4-noisy")
    assert clean.cfg.unet.time_taps is False and noisy.cfg.unet.time_taps is True
    stem = clean.backbone.stem.conv
    assert isinstance(stem, Conv) and not stem.time_taps
    assert (stem.weight.detach()[kernel_offsets(stem.kernel_size, 4)[:, 3] != 0] == 0).all()
    # the record the taps were dropped from, or (trained on without them since) the stage it started from
    record = clean.pretrained_record
    derived = record.get("derived") or next(s["derived"] for s in record["lineage"][::-1] if "derived" in s)
    assert derived["change"] == "without_time_taps"


def test_the_width_read_out_can_be_chosen_at_load():
    from tsgrasp.model.heads import width_bin_values

    shipped = load_pretrained("tsgrasp-1")
    assert (shipped.heads.cfg.width_decode, shipped.heads.cfg.width_quantile) == ("quantile", 0.8)
    mode = load_pretrained("tsgrasp-1", width_decode="upper")
    wide = load_pretrained("tsgrasp-1", width_quantile=0.95)
    assert (wide.heads.cfg.width_decode, wide.heads.cfg.width_quantile) == ("quantile", 0.95)
    feats = torch.randn(300, shipped.heads.cfg.in_dim, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = {k: m.heads(feats) for k, m in (("q8", shipped), ("mode", mode), ("q95", wide))}
    assert torch.equal(out["mode"]["width"], width_bin_values("upper")[out["mode"]["width_logits"].argmax(-1)])
    assert (out["q95"]["width"] >= out["q8"]["width"]).all()  # a higher quantile never opens less
    assert (out["q95"]["width"] > out["mode"]["width"]).any()
    assert mode.cfg.heads == mode.heads.cfg and wide.cfg.heads == wide.heads.cfg  # a record written from it agrees
    with pytest.raises(ValueError, match="width_decode"):
        load_pretrained("tsgrasp-1", width_decode="mean")


def test_the_training_workspace_is_read_from_the_record_alone():
    from tsgrasp.model.pretrained import load_pretrained, training_workspace

    for name in ("tsgrasp-1", "contact-graspnet-noisy"):
        assert training_workspace(name) == tuple(load_pretrained(name).training_data["workspace"])
    with pytest.raises(ValueError):
        training_workspace("../etc/passwd")


@pytest.mark.parametrize("name", available())
def test_a_records_summary_agrees_with_its_card(name):
    card = (WEIGHTS_DIR / f"{name}.md").read_text()
    budget = re.search(r"total training budget \| ([\d.]+) min", card)
    s = summary(name)
    assert budget is not None and s["minutes"] == pytest.approx(float(budget.group(1)), abs=0.06)
    assert s["mb"] <= 25  # issue 13: weight files of at most 25 MB
    assert s["depth"] == ("noisy mix" if name.endswith("-noisy") else "clean")
    assert s["points_per_frame"] == (3000 if name.endswith("-sparse") else 12000)
    want = {"contact-graspnet": "PointNet++", "tsgrasp-1": "3-D U-Net", "tsgrasp-4": "4-D U-Net",
            "tsgrasp-4-coarse": "coarse fusion"}
    assert s["network"] == want[re.sub(r"-(noisy|sparse)$", "", name)]
    assert s["frames"] == (4 if name.startswith("tsgrasp-4") else 1)
