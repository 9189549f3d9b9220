"""docs/training.md shows the presets' provenance tables exactly as the presets' data holds them."""

from __future__ import annotations

from pathlib import Path

from a2j.training.presets import DOC_GROUPS, provenance_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "training.md"


def test_training_doc_tables_equal_the_preset_data() -> None:
    text = DOC.read_text(encoding="utf-8")
    for i, group in enumerate(DOC_GROUPS):
        begin, end = f"<!-- presets:{i} begin -->\n", f"<!-- presets:{i} end -->"
        assert begin in text and end in text, f"markers of table {i} missing"
        shown = text[text.index(begin) + len(begin):text.index(end)]
        assert shown == provenance_markdown(list(group)), f"docs/training.md table {i} is stale: regenerate it"
