"""An output folder replaced as one set: a run never leaves it stale, mixed or half written.

A run writes into a fresh hidden folder beside ``OUT`` and, when it has written everything,
puts that folder in ``OUT``'s place; a run that fails or is interrupted leaves ``OUT`` as it
was. Names beside ``OUT`` (same parent, so every rename stays on one file system):

    OUT/                    the last complete run
    .OUT.tmp-<hex>/         a run in progress (locked with flock while its process lives)
    .OUT.old-<hex>/         the previous OUT, for the moment of the swap

The swap renames ``OUT`` to ``.OUT.old-<hex>``, the temporary folder to ``OUT``, then deletes
the old one. Each rename is atomic; a kill between the two leaves no ``OUT`` and the old set in
``.OUT.old-<hex>``, which the next run into ``OUT`` puts back before anything else. A kill at
any other moment leaves ``OUT`` either the old set or the new one, and a hidden folder that
the next run deletes.

Entries named in ``keep`` (the stage cache ``stages/``) are carried into the new folder at the
start, as hard links (a copy where links are not possible): the run reads and extends them
there, so a failed run does not touch ``OUT``'s own. A stale temporary folder of a killed run
gives its kept entries to the next run (laid over ``OUT``'s) before it is deleted, so finished
cache entries survive a kill. The files in ``keep`` must only ever be replaced by rename
(:mod:`mirascene.formats.atomic`), never rewritten in place, since the old folder shares them.

Two runs into the same ``OUT`` at the same moment are not supported.
"""

from __future__ import annotations

import os
import re
import shutil
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["recover", "replacing"]

MARKERS = ("poses.json", "report.json", "stages")
"""Entries of which one marks a folder as a reconstruction (that a run may replace)."""


@contextmanager
def replacing(out: str | os.PathLike, keep: Iterable[str] = ("stages",)) -> Iterator[Path]:
    """A fresh folder beside ``out`` to write into; on leaving the block without an exception
    it replaces ``out`` (see the module docstring), else it is deleted and ``out`` is left as it
    was. Yields the folder's path.

    Raises:
        ValueError: naming ``out``, when it is a file, the current folder (or holds it), or a
            non-empty folder that is no reconstruction (none of :data:`MARKERS`): a run never
            deletes a folder it did not write.
    """
    out = _target(out)
    keep = tuple(keep)
    out.parent.mkdir(parents=True, exist_ok=True)
    stale = recover(out)
    tmp = _hidden(out, "tmp")
    os.mkdir(tmp)
    lock = _lock(tmp)
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        for name in keep:  # OUT's cache, then what a killed run added to it
            for src in (out / name, *(s / name for s in stale)):
                if src.is_dir():
                    _link_tree(src, tmp / name)
        for s in stale:
            shutil.rmtree(s, ignore_errors=True)
        yield tmp
        _swap(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if lock is not None:
            os.close(lock)


def recover(out: str | os.PathLike) -> list[Path]:
    """Undo what a killed run left beside ``out``: put back the previous set when ``out`` is
    missing and a ``.old`` folder holds it, delete the other ``.old`` folders; returns the
    stale temporary folders (not locked by a live process), newest last, for the caller to
    take their kept entries and delete them."""
    out = Path(out)
    if not out.parent.is_dir():
        return []
    found = {"tmp": [], "old": []}
    pattern = re.compile(rf"^\.{re.escape(out.name)}\.(tmp|old)-[0-9a-f]{{32}}$")
    for p in out.parent.iterdir():
        match = pattern.match(p.name)
        if match and p.is_dir() and not p.is_symlink():
            found[match.group(1)].append(p)
    olds = sorted(found["old"], key=_mtime)
    if olds and not os.path.lexists(out):
        os.replace(olds.pop(), out)  # killed between the two renames of a swap
    for p in olds:
        shutil.rmtree(p, ignore_errors=True)
    return sorted((p for p in found["tmp"] if not _in_use(p)), key=_mtime)


def _target(out: str | os.PathLike) -> Path:
    out = Path(out).resolve()
    if out.parent == out:
        raise ValueError(f"{out}: cannot replace a file system root")
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    cwd = Path.cwd().resolve()
    if cwd == out or out in cwd.parents:
        raise ValueError(f"{out}: is (or holds) the current folder; give another output folder")
    if out.is_dir():
        visible = [p.name for p in out.iterdir() if not p.name.startswith(".")]
        if visible and not any(m in visible for m in MARKERS):
            raise ValueError(
                f"{out}: not a reconstruction folder (no {', '.join(MARKERS)}); "
                "refusing to replace it, give a new or empty folder"
            )
    return out


def _swap(tmp: Path, out: Path) -> None:
    if not os.path.lexists(out):
        os.replace(tmp, out)
        return
    old = _hidden(out, "old")
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        if not os.path.lexists(out):
            os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _link_tree(src: Path, dst: Path) -> None:
    """Every file under ``src`` linked (else copied) to the same place under ``dst``, over
    what is there; hidden ``*.tmp`` files of interrupted writes are left out."""
    for root, dirs, files in os.walk(src):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        here = dst / Path(root).relative_to(src)
        here.mkdir(parents=True, exist_ok=True)
        for name in files:
            if name.startswith(".") and name.endswith(".tmp"):
                continue
            target = here / name
            if os.path.lexists(target):
                target.unlink()
            try:
                os.link(Path(root) / name, target, follow_symlinks=False)
            except OSError:
                shutil.copy2(Path(root) / name, target, follow_symlinks=False)


def _hidden(out: Path, kind: str) -> Path:
    return out.parent / f".{out.name}.{kind}-{uuid.uuid4().hex}"


def _lock(path: Path) -> int | None:
    """An exclusive flock on the folder, held by the returned descriptor (None where the
    platform or file system has none)."""
    try:
        import fcntl
    except ImportError:
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _in_use(path: Path) -> bool:
    """Whether a live process holds the folder's lock."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)
    return False


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return 0.0


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
