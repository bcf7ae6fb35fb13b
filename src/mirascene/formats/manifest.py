"""The run id of a reconstruction folder, and the manifest its files are checked against.

::

    OUT/poses.json    every object entry carries "run_id": <id>
    OUT/report.json   "run": {"id": <id>, "files": {"scene.glb": {"bytes", "sha256"}, ...}}

The manifest lists every file the run wrote except ``report.json`` itself (``poses.json``
included), with its size and SHA-256; hidden files and the stage cache ``stages/`` are not
outputs (cache entries carry the keys they were computed under,
:mod:`mirascene.reconstruction.stages`). The
run id is a digest of what the run wrote: SHA-256 over the manifest without ``poses.json`` and
over ``poses.json``'s entries without their run ids. Two runs share an id only when they wrote
the same bytes, so a rerun that writes the same files writes the same ``poses.json`` (reruns
stay byte-identical), while a file of any other run disagrees.

:func:`check_folder` is what ``mira-scene evaluate`` asks before it scores a folder: every
listed file present and unchanged, no file the run did not write, ``report.json`` of the same
run, and the id equal to the digest of the files. A folder whose ``poses.json`` records no run
id (written by hand, or by another tool) is not checked.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

__all__ = [
    "POSES",
    "REPORT",
    "RUN_FIELD",
    "check_folder",
    "file_entry",
    "folder_files",
    "manifest",
    "recorded_run_id",
    "run_id",
]

RUN_FIELD = "run_id"
"""The key of the run id in each ``poses.json`` entry (``report.json``: ``run.id``)."""
POSES, REPORT = "poses.json", "report.json"
CACHE = "stages"
"""The stage cache folder: not an output, not in the manifest."""


def file_entry(path: str | os.PathLike) -> dict:
    """``{"bytes": size, "sha256": hex}`` of one file."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
            size += len(chunk)
    return {"bytes": size, "sha256": h.hexdigest()}


def folder_files(folder: str | os.PathLike) -> list[str]:
    """The output files under ``folder`` as sorted POSIX paths relative to it: every file but
    hidden ones (any part starting with a dot) and those under ``stages/``."""
    folder, found = Path(folder), []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        dirs[:] = [
            d for d in dirs if not d.startswith(".") and not (rel == Path(".") and d == CACHE)
        ]
        found += [(rel / n).as_posix() for n in files if not n.startswith(".")]
    return sorted(found)


def manifest(folder: str | os.PathLike, exclude=(REPORT,)) -> dict[str, dict]:
    """:func:`file_entry` of every output file of ``folder`` but ``exclude``."""
    folder = Path(folder)
    return {rel: file_entry(folder / rel) for rel in folder_files(folder) if rel not in exclude}


def run_id(files: Mapping[str, Mapping], poses: Mapping[str, Mapping]) -> str:
    """The id of a run that wrote ``files`` (a manifest without ``poses.json``) and the
    ``poses.json`` entries ``poses`` (without run ids): 32 hex digits of a SHA-256."""
    doc = {
        "files": {k: [int(v["bytes"]), str(v["sha256"])] for k, v in sorted(files.items())},
        "poses": {k: {f: x for f, x in v.items() if f != RUN_FIELD} for k, v in poses.items()},
    }
    text = json.dumps(doc, sort_keys=True, allow_nan=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


def recorded_run_id(poses_path: str | os.PathLike) -> str | None:
    """The run id that ``poses_path`` records (None: none, or no such file).

    Raises:
        ValueError: naming the file, when it is unreadable, not a JSON object of entries, or
            its entries carry different run ids (or some none).
    """
    path = Path(poses_path)
    if not path.is_file():
        return None
    _, rid = _read_poses(path)
    return rid


def check_folder(folder: str | os.PathLike) -> str | None:
    """Check the files of a reconstruction folder against the run its ``poses.json`` records
    (module docstring); returns the run id, None when no run id is recorded.

    Raises:
        ValueError: naming the first file that disagrees, in one line.
    """
    folder = Path(folder)
    poses_path, report_path = folder / POSES, folder / REPORT
    if not poses_path.is_file():
        return None
    entries, rid = _read_poses(poses_path)
    if rid is None:
        return None
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{report_path}: missing ({poses_path} records run {rid})") from None
    except (OSError, ValueError) as err:
        raise ValueError(f"{report_path}: unreadable ({err})") from None
    run = report.get("run") if isinstance(report, dict) else None
    files = run.get("files") if isinstance(run, dict) else None
    if not isinstance(files, dict) or not all(isinstance(v, dict) for v in files.values()):
        raise ValueError(f"{report_path}: no manifest of run {rid} (run.files)")
    if run.get("id") != rid:
        raise ValueError(f"{report_path}: written by run {run.get('id')}, {POSES} by run {rid}")
    for rel, entry in sorted(files.items()):
        path = folder / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts or rel in (REPORT, ""):
            raise ValueError(f"{report_path}: manifest names {rel!r}, not a file of the folder")
        if not path.is_file():
            raise ValueError(f"{path}: missing (run {rid} wrote it)")
        if file_entry(path) != {"bytes": entry.get("bytes"), "sha256": entry.get("sha256")}:
            raise ValueError(f"{path}: not the file run {rid} wrote (size or SHA-256 differs)")
    for rel in folder_files(folder):
        if rel not in files and rel != REPORT:
            raise ValueError(f"{folder / rel}: not written by run {rid} (report.json omits it)")
    if run_id({k: v for k, v in files.items() if k != POSES}, entries) != rid:
        raise ValueError(f"{poses_path}: run id {rid} is not the digest of the folder's files")
    return rid


def _read_poses(path: Path) -> tuple[dict, str | None]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from None
    if not isinstance(doc, dict) or not all(isinstance(v, dict) for v in doc.values()):
        raise ValueError(f"{path}: expected a JSON object of per-object entries")
    ids = {v.get(RUN_FIELD) for v in doc.values()}
    if len(ids) > 1:
        raise ValueError(f"{path}: entries of different runs ({len(ids)} run ids)")
    rid = next(iter(ids), None)
    if rid is not None and not isinstance(rid, str):
        raise ValueError(f"{path}: run id {rid!r} is not a string")
    return doc, rid
