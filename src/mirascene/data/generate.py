"""Drivers of ``mira-scene data objects|scenes``: seeded, deterministic, splittable generation.

View ``j`` is generated from its own generator ``default_rng([seed, kind, j])``, so a sharded
run (``--shard i/n`` takes the views ``j = i, i + n, ...``) writes exactly the files of an
unsharded one. Samples are written as they are made; each shard's index is written last, so an
interrupted shard leaves no index that points at missing files.
"""

from __future__ import annotations

import json
import os
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from mirascene.assets import AssetLibrary
from mirascene.assets.types import Asset
from mirascene.config import Shard
from mirascene.data.config import DataConfig
from mirascene.data.shards import read_manifest, write_index, write_manifest, write_sample
from mirascene.data.views import (
    View,
    image_uint8,
    object_samples,
    object_view,
    occlusion_rates,
    scene_view,
    zero_filled_pcm,
)
from mirascene.formats.cases import CaseData, write_case
from mirascene.formats.glb import SceneObject
from mirascene.geometry.voxels import voxelize

Kind = Literal["objects", "scenes"]
_KIND_CODE = {"objects": 0, "scenes": 1}


@dataclass(frozen=True)
class GenerationReport:
    """What one shard wrote."""

    views: int
    samples: int
    seconds: float
    index: str


class OccupancyCache:
    """Canonical occupancy of assets by name (LRU; procedural assets rarely repeat, library
    meshes often do)."""

    def __init__(self, resolution: int, size: int = 256) -> None:
        self.resolution, self.size = resolution, size
        self._grids: OrderedDict[str, np.ndarray] = OrderedDict()

    def __call__(self, asset: Asset) -> np.ndarray:
        grid = self._grids.pop(asset.name, None)
        if grid is None:
            grid = voxelize(asset.mesh, self.resolution)
        self._grids[asset.name] = grid
        while len(self._grids) > self.size:
            self._grids.popitem(last=False)
        return grid


def _claim(out: Path, manifest: dict, shard: Shard) -> None:
    """Make ``out`` ready for this shard: refuse a directory that holds a different dataset,
    and drop this shard's old index first, so that an interrupted rerun never leaves an index
    that describes files it did not write."""
    if (out / "dataset.json").exists():
        old = read_manifest(out)
        changed = [k for k, v in manifest.items() if json.loads(json.dumps(v)) != old.get(k)]
        if changed:
            raise ValueError(
                f"{out}: holds a different dataset ({', '.join(changed)} differ); "
                "write to a new --out or remove it"
            )
    (out / "index" / f"{shard.index:05d}-of-{shard.count:05d}.jsonl").unlink(missing_ok=True)


def view_name(kind: Kind, j: int) -> str:
    return f"{'obj' if kind == 'objects' else 'scn'}-{j:07d}"


def make_view(kind: Kind, j: int, library: AssetLibrary, cfg: DataConfig, seed: int) -> View:
    """View ``j`` of a run, from its own generator."""
    rng = np.random.default_rng([seed, _KIND_CODE[kind], j])
    name = view_name(kind, j)
    if kind == "objects":
        return object_view(library.sample(rng), rng, cfg, name)
    lo, hi = cfg.scene_objects
    assets = [library.sample(rng) for _ in range(int(rng.integers(lo, hi + 1)))]
    return scene_view(assets, rng, cfg, name)


def view_case(view: View) -> CaseData:
    """A scene view as a benchmark case folder (docs/conventions.md layout), ground truth
    included: the meshes, poses and camera, and each object's occlusion ``1 - visible /
    amodal`` pixels (``gt/occlusion.json``)."""
    res = view.result
    valid = res.depth > 0
    c2w = np.linalg.inv(view.world_to_camera.matrix)
    objects = [
        SceneObject(f"object_{k:03d}", a.mesh, p)
        for k, (a, p) in enumerate(zip(view.assets, view.poses))
    ]
    return CaseData(
        image=image_uint8(res),
        masks=res.masks,
        depth=res.depth.astype(np.float32),
        pcm=zero_filled_pcm(res),
        valid=valid,
        camera=view.camera,
        objects=objects,
        c2w=c2w,
        occlusion=tuple(occlusion_rates(res.masks, res.amodal)),
    )


def generate(
    kind: Kind,
    out: str | os.PathLike,
    count: int,
    cfg: DataConfig,
    library: AssetLibrary,
    seed: int = 0,
    shard: Shard | None = None,
    preset: str = "custom",
    write_cases: bool = True,
    progress: bool = True,
) -> GenerationReport:
    """Generate views ``shard.items(count)`` of ``kind`` into ``out``; scene views are also
    written as case folders under ``out/cases/`` when ``write_cases``."""
    out, shard = Path(out), shard or Shard()
    t0 = time.perf_counter()
    manifest = {
        "kind": kind,
        "preset": preset,
        "seed": seed,
        "count": count,
        "config": asdict(cfg),
        "families": list(library.families),
        **({"family_weights": library.family_weights} if library.family_weights else {}),
        "pybullet_data": library.pybullet_missing or "present",
    }
    _claim(out, manifest, shard)
    write_manifest(out, manifest)
    occupancy = OccupancyCache(cfg.occupancy_resolution)
    entries, views = [], 0
    items = shard.items(count)
    bar = tqdm(items, desc=f"{kind} {shard}", unit="view", disable=not progress)
    for j in bar:
        view = make_view(kind, j, library, cfg, seed)
        for sample in object_samples(view, cfg, occupancy):
            entries.append(write_sample(out, f"{view.name}-{sample.index:02d}", sample))
        if kind == "scenes" and write_cases and view.assets:
            write_case(out / "cases" / view.name, view_case(view))
        views += 1
        bar.set_postfix(samples=len(entries))
    index = write_index(out, entries, shard.index, shard.count)
    return GenerationReport(views, len(entries), time.perf_counter() - t0, str(index))


__all__ = ["GenerationReport", "OccupancyCache", "generate", "make_view", "view_case", "view_name"]
