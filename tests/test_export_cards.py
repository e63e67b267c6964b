"""scripts/export_shipped.py keeps a card's hand-written sections when the same weights are re-exported."""

import dataclasses

import pytest

from tsgrasp.model.pretrained import WEIGHTS_DIR


@pytest.fixture(scope="module")
def export_shipped(load_script):
    return load_script("export_shipped")


def test_carried_sections_are_the_hand_written_tail(export_shipped):
    card = "# m\n\n| | |\n|---|---|\n| a | 1 |\n\nGenerated text.\n\n## Later\n\nrow\n\n## More\n\nx\n"
    assert export_shipped.carried_sections(card) == "\n## Later\n\nrow\n\n## More\n\nx\n"
    assert export_shipped.carried_sections("# m\n\nno sections\n") == ""


def test_report_labels_are_the_shortest_distinct_trailing_paths(export_shipped):
    from pathlib import Path

    many, large, noisy = Path("r/c8/many/clean"), Path("r/c8/large/clean"), Path("r/c8/large/underwater")
    assert export_shipped.report_labels([many, large]) == {many: "many/clean", large: "large/clean"}
    assert export_shipped.report_labels([large, noisy]) == {large: "clean", noisy: "underwater"}
    assert export_shipped.report_labels([many]) == {many: "clean"}


def test_the_shipped_cards_generated_part_has_no_second_level_heading(export_shipped):
    """What the carry-over relies on: ``card()`` writes no ``## `` line, so every one in a shipped card was
    added by hand (evaluations after the export) and survives a same-weights re-export."""
    text = (WEIGHTS_DIR / "tsgrasp-4.md").read_text()
    carried = export_shipped.carried_sections(text)
    assert carried.startswith("\n## Time taps")
    generated = text[: len(text) - len(carried) + 1]
    assert not any(line.startswith("## ") for line in generated.splitlines())


def test_add_views_measures_the_training_frames_and_keeps_the_card_s_sections(export_shipped, tmp_path,
                                                                                 tiny_dataset):
    import json
    import shutil

    for ext in ("json", "safetensors", "md"):
        shutil.copy(WEIGHTS_DIR / f"tsgrasp-1.{ext}", tmp_path / f"tsgrasp-1.{ext}")
    before = (tmp_path / "tsgrasp-1.md").read_text()
    cards = []
    for _ in range(2):  # a second run replaces the paragraph instead of adding another
        export_shipped.add_views("tsgrasp-1", tiny_dataset.out, tmp_path)
        cards.append((tmp_path / "tsgrasp-1.md").read_text())
    assert cards[0] == cards[1]  # nor a blank line
    views = json.loads((tmp_path / "tsgrasp-1.json").read_text())["views"]
    lo, hi = views["median_range_m"]
    d_lo, d_hi = tiny_dataset.orbit.distance_range
    assert 0.5 * d_lo < lo <= hi < 1.5 * d_hi and views["data"] == tiny_dataset.out.name
    card = (tmp_path / "tsgrasp-1.md").read_text()
    assert card.count("Training views: ") == 1
    assert export_shipped.carried_sections(card) == export_shipped.carried_sections(before)
    assert card.index("Training views: ") < card.index("\n## ")
    assert "Training frames held 12000 points each inside the workspace box" in card
    lo, hi = views["angular_spacing_rad"]
    assert 0 < lo <= hi and f"{lo * 1e3:.1f}-{hi * 1e3:.1f} mrad apart" in card
    assert "\n\n\n" not in card[card.index("Training views: ") - 3 :]
    assert (tmp_path / "tsgrasp-1.safetensors").read_bytes() == (WEIGHTS_DIR / "tsgrasp-1.safetensors").read_bytes()


def test_the_card_states_the_loss_and_marks_hard_negative_bce(export_shipped):
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.presets import get_preset

    paper = export_shipped.loss_text(dataclasses.asdict(get_preset("tsgrasp-1-paper").loss))
    cpu = export_shipped.loss_text(dataclasses.asdict(get_preset("tsgrasp-1-cpu").loss))
    tuned = export_shipped.loss_text(dataclasses.asdict(LossConfig(bce_top_fraction=0.25, adds_weight=3.0)))
    assert paper == "BCE 1.0 + ADD-S 10.0 + width 1.0"
    assert cpu == "BCE 1.0 (hardest 25% of terms) + ADD-S 10.0 + width 1.0"
    assert tuned == "BCE 1.0 (hardest 25% of terms) + ADD-S 3.0 + width 1.0"
    assert export_shipped.loss_text({}) == "the preset's"  # a run record without a loss entry


def test_drop_time_taps_rewrites_a_record_and_its_card_s_test_rows(export_shipped, tmp_path):
    import json
    import shutil

    from tsgrasp.model.pretrained import load_pretrained

    src, out, report = tmp_path / "src", tmp_path / "out", tmp_path / "report"
    src.mkdir()
    for ext in ("safetensors", "md"):
        shutil.copy(WEIGHTS_DIR / f"tsgrasp-4.{ext}", src / f"tsgrasp-4.{ext}")
    record = json.loads((WEIGHTS_DIR / "tsgrasp-4.json").read_text())
    record["model_config"]["unet"]["time_taps"] = True  # the record as it was before its taps were dropped
    (src / "tsgrasp-4.json").write_text(json.dumps(record))
    report.mkdir()
    scores = {"ap": 0.123, "ece": 0.0042, "physics": {"success@1": 0.77}, "width": {}}
    (report / "metrics.json").write_text(json.dumps({"methods": {"t4-notime": scores}}))
    export_shipped.drop_time_taps("tsgrasp-4", src, out, [report], "t4-notime", "Dropped for speed.")
    net = load_pretrained("tsgrasp-4", weights_dir=out)
    assert net.cfg.unet.time_taps is False and net.backbone.stem.conv.time_taps is False
    before = load_pretrained("tsgrasp-4", weights_dir=src)
    assert net.heads.temperature == before.heads.temperature
    card = (out / "tsgrasp-4.md").read_text()
    assert "| test AP (`tsgrasp evaluate`, " + str(report) + ") | 0.123 |" in card
    assert "| physics success@1 | 0.77 |" in card and card.count("| test AP") == 1
    assert "## Time taps dropped\n\nDropped for speed." in card and "| stage 1 |" in card
    saved = json.loads((out / "tsgrasp-4.json").read_text())
    assert saved["derived"]["change"] == "without_time_taps" and saved["lineage"] == record["lineage"]
    from tsgrasp.sparse import Conv, kernel_offsets

    dropped = [m for m in net.modules() if isinstance(m, Conv) and not m.time_taps]
    assert len(dropped) == 17  # the stem and both convs of the 8 blocks
    for m in dropped:
        assert (m.weight.detach()[kernel_offsets(m.kernel_size, 4)[:, 3] != 0] == 0).all()
    with pytest.raises(ValueError, match="already has no time taps"):
        export_shipped.drop_time_taps("tsgrasp-4", out, tmp_path / "again", [report], None, "")
