"""Plain-text reports: the Markdown tables printed by the demo, the benchmarks and the
evaluation command."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

Column = tuple[str, str, str]
"""``(key, title, format)``: the row field, its column title and a ``str.format`` spec."""


def markdown_table(rows: Sequence[Mapping], columns: Sequence[Column]) -> str:
    """A Markdown table with padded columns, one line per row (the head alone for no rows)."""
    head = [title for _, title, _ in columns]
    body = [[fmt.format(r[key]) for key, _, fmt in columns] for r in rows]
    widths = [max([len(h), *(len(b[i]) for b in body)]) for i, h in enumerate(head)]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(head), sep, *(line(b) for b in body)])


__all__ = ["Column", "markdown_table"]


def csv_number(value) -> str:
    """A CSV cell: ``repr(float(value))``, empty for None, NaN or infinity."""
    return "" if value is None or not math.isfinite(value) else repr(float(value))


def strict_json(obj):
    """``obj`` with non-finite floats as None (strict JSON) and tuples as lists."""
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
