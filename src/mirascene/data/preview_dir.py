"""``mira-scene data preview``: a contact sheet of what a data directory holds."""

from __future__ import annotations

import os
from pathlib import Path

from mirascene.data.preview import contact_sheet
from mirascene.data.shards import load_sample, read_index
from mirascene.formats.cases import find_cases, read_case


def preview_directory(root: str | os.PathLike, out: str | os.PathLike, count: int = 8) -> int:
    """Write a contact sheet of the first ``count`` views of ``root`` to ``out``.

    ``root`` may be a scene data directory (its ``cases/`` are shown with their ground-truth
    CCM), a folder of case folders, or an object data directory (its samples are shown in
    crop space). Returns the number of rows drawn.
    """
    root = Path(root)
    case_dir = root / "cases" if (root / "cases").is_dir() else root
    cases = find_cases(case_dir) if case_dir.is_dir() else []
    if cases:
        rows = [read_case(c) for c in cases[:count]]
        labels = [c.name for c in cases[:count]]
    else:
        entries = read_index(root)[:count]
        if not entries:
            raise ValueError(f"{root}: the data directory holds no samples")
        rows = [load_sample(root, e) for e in entries]
        labels = [f"{e['id']} {e['family']}" for e in entries]
    contact_sheet(rows, out, labels=labels)
    return len(rows)


__all__ = ["preview_directory"]
