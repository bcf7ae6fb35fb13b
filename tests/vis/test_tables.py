"""The plain-text helpers shared by the evaluation commands' CSV and JSON files."""

import json
import math

from mirascene.vis.tables import csv_number, markdown_table, strict_json


def test_csv_number_round_trips_and_leaves_non_finite_empty():
    for v in (0.1, 1e-300, -2.5, 3):
        assert float(csv_number(v)) == float(v)
    assert csv_number(None) == csv_number(math.nan) == csv_number(math.inf) == ""


def test_strict_json_is_what_a_strict_parser_reads():
    obj = {"a": (1.0, math.nan), "b": [{"c": -math.inf}], "d": "x"}
    text = json.dumps(strict_json(obj), allow_nan=False)  # raises on any NaN left
    assert json.loads(text) == {"a": [1.0, None], "b": [{"c": None}], "d": "x"}


def test_markdown_table_pads_columns_and_prints_the_head_alone_for_no_rows():
    cols = [("a", "A", "{}"), ("b", "long title", "{:.2f}")]
    text = markdown_table([{"a": "xyz", "b": 1.0}, {"a": "q", "b": 22.5}], cols)
    lines = text.split("\n")
    assert lines[0] == "| A   | long title |"
    assert lines[1] == "|-----|------------|"
    assert lines[2:] == ["| xyz | 1.00       |", "| q   | 22.50      |"]
    assert markdown_table([], cols).split("\n") == ["| A | long title |", "|---|------------|"]
