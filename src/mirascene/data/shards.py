"""On-disk format of generated samples: one ``.npz`` per sample and a JSON-lines index per shard.

Layout of a data directory::

    DIR/dataset.json                  {"format": "mirascene-samples/1", "kind", "seed", ...}
    DIR/samples/<id>.npz              one ObjectSample (arrays below), written atomically
    DIR/index/<i>-of-<n>.jsonl        one line per sample written by shard i of n
    DIR/cases/<view>/                 scene views only: benchmark case folders (docs/conventions.md)

Sample arrays (``R`` the CCM resolution, ``N`` the occupancy resolution): ``image (H, W, 3)
uint8``, ``mask (H, W) bool``, ``crop_image (R, R, 3) uint8``, ``crop_mask (R, R) bool``,
``crop_ccm (R, R, 3) float32``, ``crop_ccm_valid (R, R) bool``, ``crop_pcm (R, R, 3) float32``,
``occupancy`` (bits of the ``(N, N, N)`` grid, ``np.packbits`` order), ``scale ()``,
``rotation (3, 3)``, ``translation (3,)``, ``intrinsics (3, 3)``, and ``meta`` (a JSON string:
crop box, image size, asset, family, occlusion, view, index). Bytes are deterministic: the zip
entries carry a fixed timestamp, so the same seed gives the same files.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from mirascene.data.types import ObjectSample
from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.geometry.types import CropBox, PinholeCamera, Sim3

FORMAT = "mirascene-samples/1"
_EPOCH = (1980, 1, 1, 0, 0, 0)


def sample_arrays(sample: ObjectSample) -> dict[str, np.ndarray]:
    """The arrays stored for ``sample`` (see the module docstring)."""
    meta = {
        "box": sample.box.to_dict(),
        "width": sample.camera.width,
        "height": sample.camera.height,
        "occupancy_resolution": int(sample.occupancy.shape[0]),
        "asset": sample.asset,
        "family": sample.family,
        "occlusion": sample.occlusion,
        "view": sample.view,
        "index": sample.index,
    }
    return {
        "image": sample.image,
        "mask": sample.mask,
        "crop_image": sample.crop_image,
        "crop_mask": sample.crop_mask,
        "crop_ccm": sample.crop_ccm.astype(np.float32),
        "crop_ccm_valid": sample.crop_ccm_valid,
        "crop_pcm": sample.crop_pcm.astype(np.float32),
        "occupancy": np.packbits(sample.occupancy.reshape(-1)),
        "scale": np.float64(sample.pose.scale),
        "rotation": sample.pose.rotation,
        "translation": sample.pose.translation,
        "intrinsics": sample.camera.intrinsics,
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    }


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed ``.npz`` with fixed entry timestamps (byte-for-byte reproducible)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            arr = io.BytesIO()
            np.lib.format.write_array(arr, np.asanyarray(value), allow_pickle=False)
            zf.writestr(info, arr.getvalue())
    return buf.getvalue()


def write_sample(root: str | os.PathLike, sample_id: str, sample: ObjectSample) -> dict:
    """Write one sample atomically; returns its index entry."""
    rel = f"samples/{sample_id}.npz"
    write_bytes_atomic(Path(root) / rel, npz_bytes(sample_arrays(sample)))
    return {
        "id": sample_id,
        "file": rel,
        "view": sample.view,
        "index": sample.index,
        "asset": sample.asset,
        "family": sample.family,
        "occlusion": round(sample.occlusion, 6),
        "pixels": int(sample.mask.sum()),
    }


def load_sample(root: str | os.PathLike, entry: dict) -> ObjectSample:
    """Read one sample back; a missing or corrupt file, or an entry naming a file outside
    ``root``, raises ``ValueError`` naming it."""
    problem = entry_file_problem(root, entry.get("file"))
    if problem:
        raise ValueError(f"{Path(root)}: index entry {entry.get('id')!r} {problem}")
    path = Path(root) / str(entry["file"])
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        meta = json.loads(str(a["meta"]))
        n = int(meta["occupancy_resolution"])
        occ = np.unpackbits(a["occupancy"], count=n**3).astype(bool).reshape(n, n, n)
        return ObjectSample(
            image=a["image"],
            mask=a["mask"],
            box=CropBox.from_dict(meta["box"]),
            crop_image=a["crop_image"],
            crop_mask=a["crop_mask"],
            crop_ccm=a["crop_ccm"],
            crop_ccm_valid=a["crop_ccm_valid"],
            crop_pcm=a["crop_pcm"],
            occupancy=occ,
            pose=Sim3(float(a["scale"]), a["rotation"], a["translation"]),
            camera=PinholeCamera(a["intrinsics"], int(meta["width"]), int(meta["height"])),
            asset=meta["asset"],
            family=meta["family"],
            occlusion=float(meta["occlusion"]),
            view=meta["view"],
            index=int(meta["index"]),
        )
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a readable mirascene sample ({err})") from err


def write_index(root: str | os.PathLike, entries: list[dict], shard: int, shards: int) -> Path:
    """The shard's index, written atomically once all its samples are on disk."""
    path = Path(root) / "index" / f"{shard:05d}-of-{shards:05d}.jsonl"
    write_text_atomic(path, "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries))
    return path


def write_manifest(root: str | os.PathLike, manifest: dict) -> None:
    write_text_atomic(
        Path(root) / "dataset.json",
        json.dumps({"format": FORMAT, **manifest}, indent=2, sort_keys=True),
    )


def read_manifest(root: str | os.PathLike) -> dict:
    path = Path(root) / "dataset.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a mirascene data directory ({err})") from err
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{path}: unknown format {manifest.get('format')!r}, expected {FORMAT}")
    return manifest


def read_index(root: str | os.PathLike, partial: bool = False) -> list[dict]:
    """All index entries of a data directory, sorted by id (shards merged).

    Raises:
        ValueError: no index, index files of different shard counts, a missing shard (unless
            ``partial``), a corrupt line or duplicate ids.
    """
    read_manifest(root)
    files = sorted((Path(root) / "index").glob("*.jsonl"))
    if not files:
        raise ValueError(f"{Path(root) / 'index'}: no index files (was generation interrupted?)")
    counts = {_shard_of(f)[1] for f in files}
    if len(counts) != 1:
        raise ValueError(f"{Path(root) / 'index'}: index files of different shard counts {counts}")
    (n_shards,) = counts
    missing = sorted(set(range(n_shards)) - {_shard_of(f)[0] for f in files})
    if missing and not partial:
        raise ValueError(
            f"{Path(root) / 'index'}: shards {missing} of {n_shards} are missing "
            "(still running, or interrupted); pass partial=True to read what is there"
        )
    entries = []
    for f in files:
        for n, line in enumerate(f.read_text().splitlines(), 1):
            try:
                entry = json.loads(line)
                entry["id"], entry["file"]
            except (json.JSONDecodeError, KeyError, TypeError) as err:
                raise ValueError(f"{f}:{n}: corrupt index line ({err!r})") from err
            problem = entry_file_problem(root, entry["file"])
            if problem:
                raise ValueError(f"{f}:{n}: index entry {entry['id']!r} {problem}")
            entries.append(entry)
    ids = [e["id"] for e in entries]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{Path(root) / 'index'}: duplicate sample ids across index files")
    return sorted(entries, key=lambda e: e["id"])


def entry_file_problem(root: str | os.PathLike, rel: object) -> str | None:
    """Why an index entry's ``file`` is not a file of the data directory ``root`` (None: it
    is): not a string, absolute, with ``..``, or reaching outside ``root`` through a link."""
    if not isinstance(rel, str) or not rel:
        return f"has file {rel!r}, not a path"
    if Path(rel).is_absolute() or "\\" in rel or ".." in Path(rel).parts:
        return f"names {rel!r}, outside its data directory (paths are relative, without '..')"
    base = Path(root).resolve()
    if not (base / rel).resolve().is_relative_to(base):
        return f"names {rel!r}, which leads outside its data directory {base}"
    return None


def _shard_of(path: Path) -> tuple[int, int]:
    """``(i, n)`` of an index file named ``<i>-of-<n>.jsonl``."""
    try:
        i, n = path.stem.split("-of-")
        return int(i), int(n)
    except ValueError:
        raise ValueError(f"{path}: not an index file name (<i>-of-<n>.jsonl)") from None


__all__ = [
    "FORMAT",
    "entry_file_problem",
    "load_sample",
    "npz_bytes",
    "read_index",
    "read_manifest",
    "sample_arrays",
    "write_index",
    "write_manifest",
    "write_sample",
]
