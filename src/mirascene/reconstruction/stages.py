"""Stage results kept in a folder, so that a rerun skips what is already done.

::

    STAGES/manifest.json            {"version", "objects": {"000": {stage: {"key", "file"}}}}
    STAGES/object_000/crop.npz      arrays of one stage's result (+ "_meta", a JSON string)
    STAGES/object_000/crop.json     or a result without arrays: None, or a failure message

Each per-object stage result is stored under a *key*: a SHA-256 over the keys of the stages it
reads and the inputs and settings of its own (see :func:`stage_keys`). A stage whose key matches
the manifest, and whose file reads back with that key inside, is loaded instead of computed;
anything else (a changed input, a missing, truncated or corrupt file) is a miss and is computed
again. ``force`` names stages to recompute together with every stage after them.

Every file is written atomically (:mod:`mirascene.formats.atomic`), the manifest after each
stored result, so that what is finished survives a kill (the ``predict`` stage yields its
objects one by one).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import shutil
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from mirascene import __version__
from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.geometry.types import (
    Correspondences,
    CropBox,
    ObjectCrop,
    ResidualStats,
    Sim3,
    SimilarityFit,
)
from mirascene.physics.types import Adjustment
from mirascene.reconstruction.types import ObjectPrediction

STAGES = ("crop", "predict", "paste", "correspond", "align", "mesh", "physics")
"""The cached per-object stages, in data-flow order (``assemble`` is not cached: it is cheap)."""
FORMAT = 1
"""Version of the cache layout and of the keys; bumping it invalidates every cached result."""
_MISS = object()


def digest(*parts) -> str:
    """SHA-256 (hex) over ``parts``: strings, bytes, numbers, None, NumPy arrays (dtype, shape
    and bytes) and dataclass configs (their fields as sorted JSON). Lists and tuples recurse."""
    h = hashlib.sha256()

    def feed(tag: str, data: bytes) -> None:
        h.update(f"{tag}{len(data)}:".encode())
        h.update(data)

    def add(part) -> None:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            feed("a", f"{a.dtype.str}{a.shape}".encode())
            feed("b", a.tobytes())
        elif dataclasses.is_dataclass(part) and not isinstance(part, type):
            text = json.dumps(dataclasses.asdict(part), sort_keys=True)
            feed("d", f"{type(part).__name__}{text}".encode())
        elif isinstance(part, (list, tuple)):
            feed("l", str(len(part)).encode())
            for p in part:
                add(p)
        elif isinstance(part, bytes):
            feed("y", part)
        elif part is None or isinstance(part, (str, int, float, bool)):
            feed("s", repr(part).encode())
        else:
            raise TypeError(f"cannot hash a {type(part).__name__}")

    for part in parts:
        add(part)
    return h.hexdigest()


def stage_keys(scene, config, fingerprint: str) -> dict[str, list[str]]:
    """The key of every stage of every object of ``scene`` (a ``SceneInput``) under ``config``
    (a ``ReconstructionConfig``) and a predictor with this ``fingerprint``."""
    image = digest(np.asarray(scene.image))
    d = scene.depth
    depth = digest(np.asarray(d.depth), np.asarray(d.valid, bool), d.camera.intrinsics)
    masks = [digest(np.asarray(m, bool)) for m in scene.masks]
    own = (FORMAT, __version__, config.ccm_resolution, config.box_factor)
    crop = [digest("crop", own, image, m) for m in masks]
    predict = [digest("predict", c, depth, fingerprint) for c in crop]  # a model reads it
    paste = [digest("paste", p, m) for p, m in zip(predict, masks)]
    correspond = [digest("correspond", p, depth, config.correspondence) for p in paste]
    coupled = tuple(correspond) if config.solver == "joint" else ()  # the joint fit couples all
    align = [digest("align", c, config.solver, config.align, coupled) for c in correspond]
    mesh = [digest("mesh", p, a, image, depth) for p, a in zip(predict, align)]  # colours
    floor_mask = getattr(scene, "floor_mask", None)  # physics couples all objects
    floor_mask = None if floor_mask is None else digest(np.asarray(floor_mask, bool))
    scene_physics = digest(
        "physics", mesh, depth, masks, floor_mask, getattr(config, "physics", None)
    )
    physics = [digest(scene_physics, k) for k in range(len(masks))]
    return dict(zip(STAGES, (crop, predict, paste, correspond, align, mesh, physics)))


def downstream(force: Iterable[str]) -> frozenset[str]:
    """``force`` and every stage after the earliest of them (each stage reads all before it)."""
    force = set(force)
    unknown = force - set(STAGES)
    if unknown:
        raise ValueError(f"unknown stage(s) {sorted(unknown)}; stages are {', '.join(STAGES)}")
    first = min((STAGES.index(s) for s in force), default=len(STAGES))
    return frozenset(STAGES[first:])


class StageCache:
    """Runs the stages of one scene whose keys are ``keys`` (from :func:`stage_keys`), loading
    what ``root`` already holds; ``root`` None keeps nothing (every stage is computed).

    :attr:`report` gives, per stage run, its seconds and which objects were computed and which
    were loaded.
    """

    def __init__(
        self, root: str | os.PathLike | None, keys: dict[str, list[str]], force: Iterable[str] = ()
    ):
        self.root = None if root is None else Path(root)
        self.keys = keys
        self.force = downstream(force)
        self.report: dict[str, dict] = {}
        self.objects = self._read_manifest()
        count = len(keys[STAGES[0]])
        gone = [n for n in self.objects if int(n) >= count]  # objects whose mask is gone
        for name in gone:
            del self.objects[name]
            shutil.rmtree(self.root / f"object_{name}", ignore_errors=True)
        if gone:
            self._write_manifest()

    def __call__(self, stage: str, compute: Callable[[list[int]], Iterable]) -> list:
        """Results of ``stage`` for every object: loaded where cached, else
        ``compute(indices)`` (an iterable in the order of ``indices``).

        Each computed result is stored, and the manifest rewritten, as soon as ``compute``
        yields it: with a lazy ``compute`` (a generator) an error or a kill after object ``k``
        keeps the results before it, and a rerun computes only the ones missing."""
        t0 = time.perf_counter()
        keys = self.keys[stage]
        results = [self._load(stage, k, key) for k, key in enumerate(keys)]
        todo = [k for k, r in enumerate(results) if r is _MISS]
        if todo:
            for k, value in zip(todo, compute(todo), strict=True):
                results[k] = value
                self._store(stage, k, keys[k], value)
                self._write_manifest()
        cached = [k for k in range(len(keys)) if k not in todo]
        seconds = time.perf_counter() - t0
        self.report[stage] = {"seconds": seconds, "computed": todo, "cached": cached}
        return results

    def _load(self, stage: str, k: int, key: str):
        entry = self.objects.get(f"{k:03d}", {}).get(stage)
        if self.root is None or stage in self.force or not isinstance(entry, dict):
            return _MISS
        if entry.get("key") != key or entry.get("file") not in _files(k, stage):
            return _MISS
        try:
            stored, value = decode((self.root / entry["file"]).read_bytes())
        except Exception:  # a truncated or corrupt file is a miss, never a crash
            return _MISS
        return value if stored == key else _MISS

    def _store(self, stage: str, k: int, key: str, value) -> None:
        if self.root is None:
            return
        suffix, data = encode(key, value)
        npz, js = _files(k, stage)
        name = npz if suffix == ".npz" else js
        write_bytes_atomic(self.root / name, data)
        (self.root / (js if name == npz else npz)).unlink(missing_ok=True)
        self.objects.setdefault(f"{k:03d}", {})[stage] = {"key": key, "file": name}

    def _read_manifest(self) -> dict:
        if self.root is None:
            return {}
        try:
            record = json.loads((self.root / "manifest.json").read_text(encoding="utf-8"))
            objects = record["objects"] if record.get("version") == FORMAT else {}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return {}
        if not isinstance(objects, dict):
            return {}
        return {n: v for n, v in objects.items() if n.isdigit() and isinstance(v, dict)}

    def _write_manifest(self) -> None:
        if self.root is not None:
            record = {
                "version": FORMAT,
                "stages": STAGES,
                "objects": dict(sorted(self.objects.items())),
            }
            write_text_atomic(self.root / "manifest.json", json.dumps(record, indent=1))


def _files(k: int, stage: str) -> tuple[str, str]:
    return f"object_{k:03d}/{stage}.npz", f"object_{k:03d}/{stage}.json"


# --- serialisation of the stage hand-offs ------------------------------------------------------


def encode(key: str, value) -> tuple[str, bytes]:
    """``(suffix, bytes)`` of one stage result: ``.json`` for None or a failure (an exception,
    kept as its message), else ``.npz`` with the arrays and a ``_meta`` JSON string."""
    if value is None or isinstance(value, Exception):
        record = {"key": key, "type": "none" if value is None else "error"}
        if value is not None:
            record["message"] = str(value)
        return ".json", json.dumps(record).encode("utf-8")
    arrays, meta = _to_arrays(value)
    buf = io.BytesIO()
    np.savez_compressed(buf, _meta=np.array(json.dumps({"key": key} | meta)), **arrays)
    return ".npz", buf.getvalue()


def decode(data: bytes) -> tuple[str, object]:
    """``(key, value)`` back from :func:`encode`'s bytes; raises on anything malformed."""
    if data[:1] == b"{":
        record = json.loads(data.decode("utf-8"))
        if record["type"] == "none":
            return record["key"], None
        return record["key"], ValueError(str(record["message"]))
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {name: z[name] for name in z.files}
    meta = json.loads(str(arrays.pop("_meta")))
    return meta["key"], _from_arrays(meta, arrays)


def _to_arrays(value) -> tuple[dict, dict]:
    if isinstance(value, ObjectCrop):
        return {"image": value.image, "mask": value.mask}, {
            "type": "crop",
            "box": value.box.to_dict(),
        }
    if isinstance(value, ObjectPrediction):
        arrays = {"occupancy": value.occupancy, "ccm": value.ccm, "ccm_valid": value.ccm_valid}
        if value.mesh is not None:
            arrays |= {f"mesh_{n}": a for n, a in _mesh_arrays(value.mesh).items()}
        meta = {"type": "prediction", "mesh": value.mesh is not None}
        if value.pose is not None:  # a baseline's decoded pose
            arrays |= {
                "pose_rotation": value.pose.rotation,
                "pose_translation": value.pose.translation,
            }
            meta["pose_scale"] = value.pose.scale
        return arrays, meta
    if isinstance(value, Correspondences):
        arrays = {"pixels": value.pixels, "canonical": value.canonical, "camera": value.camera}
        tau = None if value.edge_threshold is None else float(value.edge_threshold)
        meta = {"candidates": int(value.candidates), "edge_threshold": tau}
        return arrays, {"type": "correspondences"} | meta
    if isinstance(value, SimilarityFit):
        t = value.transform
        arrays = {"rotation": t.rotation, "translation": t.translation, "inliers": value.inliers}
        residuals = {n: float(v) for n, v in dataclasses.asdict(value.residuals).items()}
        meta = {"scale": t.scale, "inlier_ratio": float(value.inlier_ratio)}
        meta |= {"threshold": float(value.threshold), "iterations": int(value.iterations)}
        meta |= {"refinements": int(value.refinements), "residuals": residuals}
        meta |= {"hit_iteration_cap": bool(value.hit_iteration_cap)}
        return arrays, {"type": "fit", "status": value.status, "method": value.method} | meta
    if isinstance(value, Adjustment):
        return value.to_record()
    if isinstance(value, tuple) and len(value) == 2:  # a pasted CCM and its validity
        return {"values": value[0], "valid": value[1]}, {"type": "pasted"}
    if hasattr(value, "vertices") and hasattr(value, "faces"):
        return _mesh_arrays(value), {"type": "mesh"}
    raise TypeError(f"no stage serialisation for a {type(value).__name__}")


def _from_arrays(meta: dict, a: dict):
    kind = meta["type"]
    if kind == "crop":
        return ObjectCrop(a["image"], a["mask"], CropBox.from_dict(meta["box"]))
    if kind == "prediction":
        mesh = None
        if meta["mesh"]:
            mesh = plain_mesh(a["mesh_vertices"], a["mesh_faces"], a.get("mesh_colors"))
        pose = None
        if meta.get("pose_scale") is not None:
            pose = Sim3(meta["pose_scale"], a["pose_rotation"], a["pose_translation"])
        return ObjectPrediction(a["occupancy"], a["ccm"], a["ccm_valid"], mesh, pose)
    if kind == "correspondences":
        c = a["pixels"], a["canonical"], a["camera"]
        return Correspondences(*c, int(meta["candidates"]), meta["edge_threshold"])
    if kind == "fit":
        return SimilarityFit(
            transform=Sim3(meta["scale"], a["rotation"], a["translation"]),
            inliers=a["inliers"],
            inlier_ratio=meta["inlier_ratio"],
            residuals=ResidualStats(**meta["residuals"]),
            threshold=meta["threshold"],
            iterations=int(meta["iterations"]),
            refinements=int(meta["refinements"]),
            status=meta["status"],
            method=meta["method"],
            hit_iteration_cap=bool(meta.get("hit_iteration_cap", False)),
        )
    if kind == "adjustment":
        return Adjustment.from_record(meta, a)
    if kind == "pasted":
        return a["values"], a["valid"]
    if kind == "mesh":
        return plain_mesh(a["vertices"], a["faces"], a.get("colors"))
    raise ValueError(f"unknown stage result type {kind!r}")


def _mesh_arrays(mesh) -> dict:
    arrays = {"vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces)}
    if getattr(mesh.visual, "kind", None) == "vertex":
        arrays["colors"] = np.asarray(mesh.visual.vertex_colors)
    return arrays


def plain_mesh(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None):
    """A ``trimesh.Trimesh`` of exactly these arrays (no merging), with vertex colours if any."""
    import trimesh

    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


__all__ = [
    "FORMAT",
    "STAGES",
    "StageCache",
    "decode",
    "digest",
    "downstream",
    "encode",
    "stage_keys",
]
