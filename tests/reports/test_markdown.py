"""reports.markdown: the verdicts as a Markdown table, from verdicts.json only."""

from __future__ import annotations

import json

import pytest

from reports.markdown import verdicts_table
from reports.validation import SchemaError


def test_one_row_per_requirement_with_status_and_provenance(results_dir):
    doc = json.loads((results_dir / "verdicts.json").read_text())
    table = verdicts_table(doc)
    rows = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| ID")]
    assert [r.split(" | ")[0][2:] for r in rows] == [r["id"] for r in doc["requirements"]]
    assert "| **fail** |" in table and "exit code 1" in table and "seed 1234" in table


def test_a_pipe_in_a_measured_text_does_not_break_the_table(results_dir):
    doc = json.loads((results_dir / "verdicts.json").read_text())
    doc["requirements"][0]["measured"] = "a | b"
    assert "a \\| b" in verdicts_table(doc)


def test_invalid_verdicts_are_refused():
    with pytest.raises(SchemaError):
        verdicts_table({"suite_version": "x"})


def test_the_brief_table_shortens_long_measured_texts_at_a_separator(results_dir):
    from reports.markdown import BRIEF_MEASURED_CHARS

    doc = json.loads((results_dir / "verdicts.json").read_text())
    doc["requirements"][0]["measured"] = "; ".join(f"task{i}: figure {i} within its bound" for i in range(40))
    table = verdicts_table(doc, brief=True)
    row = next(line for line in table.splitlines() if line.startswith(f"| {doc['requirements'][0]['id']} |"))
    cell = row.split(" | ")[2]
    assert cell.endswith(" …") and len(cell) <= BRIEF_MEASURED_CHARS + 2 and cell[:-2].endswith("bound")
    assert table.splitlines()[2] == "| ID | requirement | measured | verdict |"
    rows = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| ID")]
    assert len(rows) == len(doc["requirements"])
