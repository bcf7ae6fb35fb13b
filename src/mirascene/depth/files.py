"""Depth from files: depth maps, RGB-D pairs, ready point maps and case folders.

Every loader returns a :class:`DepthMap` (depth ``d > 0`` along -Z, its validity and the camera)
whose PCM follows DESIGN.md: ``X = (u - cx) d / fx``, ``Y = -(v - cy) d / fy``, ``Z = -d``.
Bad input raises ``ValueError`` naming the file and the problem.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirascene.geometry.camera import depth_valid_mask, unproject_depth
from mirascene.types import PinholeCamera


@dataclass(frozen=True, eq=False)
class DepthMap:
    """A depth map with its camera, as every depth source returns it."""

    depth: np.ndarray
    """``(H, W)`` float32 distance along -Z; 0 where invalid."""
    valid: np.ndarray
    """``(H, W)`` bool."""
    camera: PinholeCamera
    source: str
    """Where it came from (a file, a case folder's source name, a model)."""
    metric: bool = True
    """False for relative depth (known up to scale and shift)."""

    @property
    def pcm(self) -> np.ndarray:
        """``(H, W, 3)`` float32 OpenGL camera-frame points; 0 where invalid."""
        pts = unproject_depth(np.where(self.valid, self.depth, np.nan), self.camera.intrinsics)
        return np.where(self.valid[..., None], pts, 0.0).astype(np.float32)


def make_camera(
    width: int,
    height: int,
    fov_deg: float | None = None,
    intrinsics: np.ndarray | str | os.PathLike | None = None,
) -> PinholeCamera:
    """A camera from a horizontal FoV (degrees) or a ``(3, 3)`` intrinsics array / ``.npy`` /
    text file; exactly one of the two must be given."""
    if (fov_deg is None) == (intrinsics is None):
        raise ValueError("give exactly one of a field of view (--fov) and intrinsics")
    if fov_deg is not None:
        if not 0 < fov_deg < 180:
            raise ValueError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        return PinholeCamera.from_fov(np.deg2rad(fov_deg), width, height)
    k = intrinsics
    if isinstance(k, (str, os.PathLike)):
        path = Path(k)
        try:
            k = np.load(path) if path.suffix == ".npy" else np.loadtxt(path)
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: cannot read intrinsics ({err})") from err
        where = f"{path}: "
    else:
        where = ""
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3) or not np.isfinite(k).all():
        raise ValueError(f"{where}intrinsics must be a finite 3 x 3 matrix, got shape {k.shape}")
    try:
        return PinholeCamera(k, width, height)
    except ValueError as err:
        raise ValueError(f"{where}{err}") from err


def load_depth(
    path: str | os.PathLike,
    *,
    fov_deg: float | None = None,
    intrinsics: np.ndarray | str | os.PathLike | None = None,
    scale: float = 1e-3,
    size: tuple[int, int] | None = None,
) -> DepthMap:
    """A depth map from ``.npy`` (float ``(H, W)``, distance along -Z) or a 16-bit PNG (integer
    units times ``scale``; 1e-3 reads millimetres as metres; 0 marks invalid).

    Args:
        size: expected ``(H, W)`` (that of the image); a mismatch is an error.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such depth file")
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: not a readable .npy array ({err})") from err
        if not np.issubdtype(depth.dtype, np.number):
            raise ValueError(f"{path}: depth must be numeric, got dtype {depth.dtype}")
        depth = depth.astype(np.float32)
    elif path.suffix.lower() == ".png":
        depth = _read_png16(path) * np.float32(scale)
    else:
        raise ValueError(f"{path}: unsupported depth format {path.suffix!r} (use .npy or .png)")
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2 or min(depth.shape) < 1:
        raise ValueError(f"{path}: depth must be an (H, W) map, got shape {depth.shape}")
    if size is not None and depth.shape != tuple(size):
        raise ValueError(f"{path}: depth is {depth.shape}, the image is {tuple(size)}")
    valid = depth_valid_mask(depth)
    if not valid.any():
        raise ValueError(f"{path}: no valid depth (all values are NaN, inf or <= 0)")
    h, w = depth.shape
    camera = make_camera(w, h, fov_deg, intrinsics)
    return DepthMap(np.where(valid, depth, 0.0).astype(np.float32), valid, camera, str(path))


def load_rgbd(
    color: str | os.PathLike, depth: str | os.PathLike, **kwargs
) -> tuple[np.ndarray, DepthMap]:
    """An RGB-D pair: the colour image ``(H, W, 3)`` uint8 and its aligned depth (see
    :func:`load_depth` for the keyword arguments)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(color) as im:
            rgb = np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError) as err:
        raise ValueError(f"{color}: not a readable image ({err})") from err
    return rgb, load_depth(depth, size=rgb.shape[:2], **kwargs)


def load_pcm(path: str | os.PathLike, valid: np.ndarray | None = None) -> DepthMap:
    """A ready point map ``(H, W, 3)`` (OpenGL camera frame, ``.npy``): depth is ``-Z`` and the
    intrinsics are recovered by least squares from ``u - cx = fx X / -Z`` and
    ``v - cy = fy (-Y) / -Z`` over the valid pixels (exact for a pinhole point map)."""
    path = Path(path)
    try:
        pcm = np.load(path, allow_pickle=False).astype(np.float64)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable .npy point map ({err})") from err
    if pcm.ndim != 3 or pcm.shape[2] != 3:
        raise ValueError(f"{path}: a point map must be (H, W, 3), got shape {pcm.shape}")
    depth = -pcm[..., 2]
    ok = np.isfinite(pcm).all(-1) & (depth > 0)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    if ok.sum() < 3:
        raise ValueError(f"{path}: fewer than 3 valid points")
    h, w = depth.shape
    rows, cols = np.nonzero(ok)
    u, v = cols + 0.5, rows + 0.5
    x, y = pcm[rows, cols, 0] / depth[ok], -pcm[rows, cols, 1] / depth[ok]
    fx, cx = _line_fit(x, u, path, "x")
    fy, cy = _line_fit(y, v, path, "y")
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(k, w, h)
    return DepthMap(np.where(ok, depth, 0.0).astype(np.float32), ok, camera, str(path))


def load_case_depth(case_dir: str | os.PathLike, source: str | None = None) -> DepthMap:
    """The ``depth/<source>/`` of a case folder (DESIGN.md layout)."""
    from mirascene.data.cases import read_case

    case = read_case(case_dir, depth_source=source, strict_gt=False)
    if case.depth is None:
        raise ValueError(f"{Path(case_dir) / 'depth'}: the case has no depth source")
    return DepthMap(
        np.where(case.valid, case.depth, 0.0).astype(np.float32),
        case.valid,
        case.camera,
        f"{case_dir}:{case.depth_source}",
    )


def _read_png16(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            arr = np.asarray(im)
    except (OSError, UnidentifiedImageError) as err:
        raise ValueError(f"{path}: not a readable PNG ({err})") from err
    if arr.dtype not in (np.uint16, np.int32, np.uint32) or arr.ndim != 2:
        raise ValueError(f"{path}: a depth PNG must be single-channel 16-bit, got {arr.dtype}")
    return arr.astype(np.float32)


def _line_fit(t: np.ndarray, target: np.ndarray, path: Path, axis: str) -> tuple[float, float]:
    """``target ~ f t + c`` by least squares; the focal length must come out positive."""
    a = np.stack([t, np.ones_like(t)], axis=1)
    (f, c), *_ = np.linalg.lstsq(a, target, rcond=None)
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"{path}: not a pinhole point map (no positive focal length in {axis})")
    return float(f), float(c)


__all__ = ["DepthMap", "load_case_depth", "load_depth", "load_pcm", "load_rgbd", "make_camera"]
