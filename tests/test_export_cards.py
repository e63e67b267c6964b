"""scripts/export_shipped.py keeps a card's hand-written sections when the same weights are re-exported."""

import importlib.util
from pathlib import Path

import pytest

from tsgrasp.model.pretrained import WEIGHTS_DIR


@pytest.fixture(scope="module")
def export_shipped():
    path = Path(__file__).resolve().parents[1] / "scripts" / "export_shipped.py"
    spec = importlib.util.spec_from_file_location("export_shipped", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_carried_sections_are_the_hand_written_tail(export_shipped):
    card = "# m\n\n| | |\n|---|---|\n| a | 1 |\n\nGenerated text.\n\n## Later\n\nrow\n\n## More\n\nx\n"
    assert export_shipped.carried_sections(card) == "\n## Later\n\nrow\n\n## More\n\nx\n"
    assert export_shipped.carried_sections("# m\n\nno sections\n") == ""


def test_the_shipped_cards_generated_part_has_no_second_level_heading(export_shipped):
    """What the carry-over relies on: ``card()`` writes no ``## `` line, so every one in a shipped card was
    added by hand (the deciding set's physics) and survives a same-weights re-export."""
    text = (WEIGHTS_DIR / "tsgrasp-4.md").read_text()
    carried = export_shipped.carried_sections(text)
    assert carried.startswith("\n## Physics on the deciding set")
    generated = text[: len(text) - len(carried) + 1]
    assert not any(line.startswith("## ") for line in generated.splitlines())
