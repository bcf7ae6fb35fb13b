"""What ``mira-scene view`` shows, read from a reconstruction folder or a case folder.

A reconstruction folder (:mod:`mirascene.reconstruction.outputs`) gives the posed meshes
(``scene.glb``), each object's status, pose and inliers (``poses.json``), the scene point map
(``pcm.npy``) coloured by the image (``input.png``), the camera (``camera.json``), and per
object its CCM (``ccm/NNN.npy`` where ``ccm/NNN_valid.png``, else on its mask's valid points).
``poses.json`` may carry a ``"floor"`` entry ``{"plane": [a, b, c, d]}``, the plane
``a x + b y + c z + d = 0`` in the camera frame; without one there is no floor. A case folder
(:mod:`mirascene.formats.cases`) gives its ground truth (``gt/scene_camera.glb``), its image,
camera and depth. Everything is in the OpenGL camera frame of docs/conventions.md.

The folders are read with :mod:`mirascene.formats`, numpy and trimesh only.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirascene.formats.cases import read_case
from mirascene.formats.glb import SceneObject, read_scene_glb
from mirascene.formats.images import read_image, read_mask
from mirascene.geometry.types import PinholeCamera
from mirascene.vis.colors import ccm_to_rgb

__all__ = ["ViewObject", "ViewScene", "is_case", "load_view"]


@dataclass(frozen=True, eq=False)
class ViewObject:
    """One object of the view: its entry of ``poses.json`` and, when placed, its mesh."""

    name: str
    """``object_NNN``."""
    status: str
    message: str
    inliers: int | None
    inlier_ratio: float | None
    matrix: np.ndarray | None
    """``(4, 4)`` canonical-to-camera similarity (None: no fit)."""
    mesh: SceneObject | None
    """The placed mesh (None: the object failed)."""
    ccm_points: np.ndarray
    """``(M, 3)`` float32 camera-frame points of the object's pixels with a valid CCM."""
    ccm_colors: np.ndarray
    """``(M, 3)`` uint8 CCM colours ``clip(xyz + 0.5, 0, 1)`` of those points."""


@dataclass(frozen=True, eq=False)
class ViewScene:
    """Everything the viewer draws (any part may be missing: None / empty)."""

    title: str
    camera: PinholeCamera | None
    image: np.ndarray | None
    """``(H, W, 3)`` uint8 input image."""
    pcm: np.ndarray | None
    """``(H, W, 3)`` float32 point map, 0 where invalid."""
    object_pixels: np.ndarray | None
    """``(H, W)`` bool: pixels of some object (their points are drawn apart from the rest)."""
    objects: tuple[ViewObject, ...]
    gt: tuple[SceneObject, ...]
    """Ground-truth objects of the case (empty: none)."""
    floor: np.ndarray | None
    """``(4,)`` plane ``(a, b, c, d)`` with ``|(a, b, c)| = 1``, or None."""


def is_case(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is a case folder (it holds ``input/scene.png``)."""
    return (Path(folder) / "input" / "scene.png").is_file()


def load_view(folder: str | os.PathLike, case: str | os.PathLike | None = None) -> ViewScene:
    """The view of a reconstruction folder (with the ground truth of ``case`` when given), or
    of a case folder's ground truth alone.

    Raises:
        ValueError: naming the file, for a folder that is neither, or an unreadable file.
    """
    folder = Path(folder)
    if is_case(folder):
        if case is not None:
            raise ValueError(f"{folder}: a case folder; --case goes with a reconstruction")
        return _case_view(folder)
    poses_path = folder / "poses.json"
    if not poses_path.is_file():
        raise ValueError(f"{folder}: neither a reconstruction (poses.json) nor a case folder")
    try:
        poses = json.loads(poses_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{poses_path}: unreadable ({err})") from None
    if not isinstance(poses, dict):
        raise ValueError(f"{poses_path}: expected a JSON object of per-object entries")
    pcm = _npy(folder / "pcm.npy") if (folder / "pcm.npy").is_file() else None
    image = read_image(folder / "input.png") if (folder / "input.png").is_file() else None
    size = pcm.shape[:2] if pcm is not None else None
    camera = _camera(folder / "camera.json", pcm)
    placed = {}
    if (folder / "scene.glb").is_file():
        placed = {o.name: o for o in read_scene_glb(folder / "scene.glb")}
    objects, pixels = [], None if size is None else np.zeros(size, bool)
    for name, e in sorted(poses.items()):
        if not name.startswith("object_") or not isinstance(e, dict):
            continue
        pts, cols, mask = _ccm_points(folder, name[7:], pcm)
        if mask is not None and pixels is not None:
            pixels |= mask
        m = e.get("matrix")
        objects.append(
            ViewObject(
                name=name,
                status=str(e.get("status", "?")),
                message=str(e.get("message") or ""),
                inliers=e.get("inliers"),
                inlier_ratio=e.get("inlier_ratio"),
                matrix=None if m is None else np.asarray(m, dtype=np.float64),
                mesh=placed.get(name),
                ccm_points=pts,
                ccm_colors=cols,
            )
        )
    gt = ()
    if case is not None:
        gt_case = read_case(case)
        if gt_case.objects is None:
            raise ValueError(f"{Path(case) / 'gt' / 'scene_camera.glb'}: missing (--case)")
        gt = tuple(gt_case.objects)
    return ViewScene(
        title=f"mira-scene view: {folder.resolve().name}",
        camera=camera,
        image=image,
        pcm=pcm,
        object_pixels=pixels,
        objects=tuple(objects),
        gt=gt,
        floor=_floor(poses_path, poses.get("floor")),
    )


def _case_view(folder: Path) -> ViewScene:
    case = read_case(folder)
    if case.objects is None:
        raise ValueError(f"{folder / 'gt' / 'scene_camera.glb'}: missing (nothing to show)")
    pcm = None
    if case.pcm is not None:
        pcm = np.where(case.valid[..., None], case.pcm, 0.0).astype(np.float32)
    return ViewScene(
        title=f"mira-scene view: case {folder.resolve().name} (ground truth)",
        camera=case.camera,
        image=case.image,
        pcm=pcm,
        object_pixels=case.masks.any(axis=0),
        objects=(),
        gt=tuple(case.objects),
        floor=None,
    )


def _npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from None


def _camera(path: Path, pcm: np.ndarray | None) -> PinholeCamera | None:
    """``camera.json``; for a folder without one, ``fx = fy`` fitted to the point map with
    the principal point at the centre (``u - cx = fx X / d``, least squares)."""
    if path.is_file():
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            return PinholeCamera(
                np.asarray(doc["intrinsics"]), int(doc["width"]), int(doc["height"])
            )
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}: unreadable camera ({err})") from None
    if pcm is None:
        return None
    h, w = pcm.shape[:2]
    d = -pcm[..., 2]
    ok = d > 0
    if ok.sum() < 2:
        return None
    i, j = np.nonzero(ok)
    a = np.concatenate([pcm[i, j, 0] / d[ok], -pcm[i, j, 1] / d[ok]])
    b = np.concatenate([j + 0.5 - w / 2, i + 0.5 - h / 2])
    f = float(a @ b / max(a @ a, 1e-12))
    if not f > 0:
        return None
    return PinholeCamera(np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]), w, h)


def _ccm_points(folder: Path, index: str, pcm: np.ndarray | None):
    """The object's points with a valid CCM and their CCM colours, and its pixel mask."""
    empty = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    path = folder / "ccm" / f"{index}.npy"
    if pcm is None or not path.is_file():
        return (*empty, None)
    ccm = _npy(path)
    if ccm.shape != pcm.shape:
        raise ValueError(f"{path}: CCM is {ccm.shape}, the point map {pcm.shape}")
    valid_png, mask_png = folder / "ccm" / f"{index}_valid.png", folder / "masks" / f"{index}.png"
    if valid_png.is_file():
        valid = read_mask(valid_png, pcm.shape[:2])
    elif mask_png.is_file():
        valid = read_mask(mask_png, pcm.shape[:2])
    else:
        valid = np.isfinite(ccm).all(-1) & (np.abs(ccm).sum(-1) > 0)
    mask = read_mask(mask_png, pcm.shape[:2]) if mask_png.is_file() else valid
    valid = valid & (pcm[..., 2] < 0) & np.isfinite(ccm).all(-1)
    return pcm[valid].astype(np.float32), ccm_to_rgb(ccm[valid]), mask


def _floor(path: Path, entry) -> np.ndarray | None:
    if entry is None:
        return None
    plane = entry.get("plane") if isinstance(entry, dict) else None
    try:
        p = np.asarray(plane, dtype=np.float64).reshape(4)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: floor entry needs a plane [a, b, c, d]") from None
    n = float(np.linalg.norm(p[:3]))
    if not (np.isfinite(p).all() and n > 0):
        raise ValueError(f"{path}: floor plane {p.tolist()} has no finite normal")
    return p / n
