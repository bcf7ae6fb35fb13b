"""The torch ``Dataset`` over generated samples, with the targets of all three layouts.

Each item is a dict of tensors: the full view and mask, the crop (image, mask), the CCM target
and its validity, the crop's point map, the occupancy, the camera, the ground-truth Sim(3) and
the two baseline targets computed from it (paper, Appendix "Details of Layout
Representations"): ``raw_pose`` = ``(s, q_w, q_x, q_y, q_z, t_x, t_y, t_z)`` and ``coord_cube``
= the scene-space positions ``s R x + t`` of the centres ``x`` of the ``G^3`` canonical grid.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from mirascene.data.shards import load_sample, read_index, read_manifest
from mirascene.data.types import ObjectSample
from mirascene.geometry.transforms import matrix_to_quaternion
from mirascene.geometry.voxels import voxel_centers


def raw_pose_target(sample: ObjectSample) -> np.ndarray:
    """``(8,)`` ``[s, q (w, x, y, z) with w >= 0, t]`` of the ground-truth pose."""
    p = sample.pose
    return np.concatenate([[p.scale], matrix_to_quaternion(p.rotation), p.translation])


def coord_cube_target(sample: ObjectSample, resolution: int = 32) -> np.ndarray:
    """``(G^3, 3)`` scene-space positions ``s R x + t`` of the canonical grid centres."""
    return sample.pose.apply(voxel_centers(resolution).reshape(-1, 3))


class SampleDataset(Dataset):
    """Samples of a data directory written by ``mira-scene data objects|scenes``.

    Args:
        root: the data directory.
        families: keep only these asset families (e.g. held-out validation families).
        exclude_families: drop these families (e.g. held out of training).
        coord_cube_resolution: ``G`` of the Coord Cube target; default: the data config's.

    Raises:
        ValueError: a family filter naming a family the data directory does not hold.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        families: Sequence[str] | None = None,
        exclude_families: Sequence[str] = (),
        coord_cube_resolution: int | None = None,
    ) -> None:
        self.root = root
        manifest = read_manifest(root)
        known = set(manifest.get("families", ()))
        asked = sorted(set(families or ()) | set(exclude_families))
        unknown = [f for f in asked if known and f not in known]
        if unknown:
            raise ValueError(f"{root}: no family {unknown} in this data (has {sorted(known)})")
        if coord_cube_resolution is None:
            coord_cube_resolution = int(manifest.get("config", {}).get("coord_cube_resolution", 32))
        entries = read_index(root)
        if families is not None:
            entries = [e for e in entries if e["family"] in set(families)]
        self.entries = [e for e in entries if e["family"] not in set(exclude_families)]
        self.coord_cube_resolution = coord_cube_resolution

    def __len__(self) -> int:
        return len(self.entries)

    def sample(self, i: int) -> ObjectSample:
        """The :class:`~mirascene.data.types.ObjectSample` behind item ``i``."""
        return load_sample(self.root, self.entries[i])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        s = self.sample(i)

        def chw(a: np.ndarray, scale: float = 1.0) -> torch.Tensor:
            t = torch.from_numpy(np.ascontiguousarray(a)).float()
            t = t.permute(2, 0, 1) if t.ndim == 3 else t[None]
            return t / scale if scale != 1.0 else t

        return {
            "image": chw(s.image, 255.0),
            "mask": chw(s.mask),
            "crop_image": chw(s.crop_image, 255.0),
            "crop_mask": chw(s.crop_mask),
            "ccm": chw(s.crop_ccm),
            "ccm_valid": chw(s.crop_ccm_valid).bool(),
            "crop_pcm": chw(s.crop_pcm),
            "occupancy": torch.from_numpy(s.occupancy)[None].float(),
            "scale": torch.tensor(s.pose.scale, dtype=torch.float32),
            "rotation": torch.from_numpy(s.pose.rotation).float(),
            "translation": torch.from_numpy(s.pose.translation).float(),
            "raw_pose": torch.from_numpy(raw_pose_target(s)).float(),
            "coord_cube": torch.from_numpy(
                coord_cube_target(s, self.coord_cube_resolution)
            ).float(),
            "intrinsics": torch.from_numpy(s.camera.intrinsics).float(),
            "occlusion": torch.tensor(s.occlusion, dtype=torch.float32),
        }


__all__ = ["SampleDataset", "coord_cube_target", "raw_pose_target"]
