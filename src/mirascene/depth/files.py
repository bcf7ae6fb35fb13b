"""Depth from files: depth maps, RGB-D pairs, ready point maps and case folders.

Every loader returns a :class:`DepthMap` (depth ``d > 0`` along -Z, its validity and the camera)
whose PCM follows docs/conventions.md: ``X = (u - cx) d / fx``, ``Y = -(v - cy) d / fy``, ``Z =
-d``.
Bad input raises ``ValueError`` naming the file and the problem.

Every depth read goes through :func:`sanitize_depth`: a pixel is valid when it is marked valid
(by its file, or a case folder's ``valid_mask.npy``), finite and ``> 0``, and not a far outlier,
``d > FAR_DEPTH_FACTOR * Q_99(d)`` (see :data:`FAR_DEPTH_FACTOR`); the far outliers are counted
in :attr:`DepthMap.far_pixels`. A map with no valid pixel left is an error.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from mirascene.formats.images import open_image, read_image
from mirascene.geometry.camera import depth_valid_mask, unproject_depth
from mirascene.geometry.types import PinholeCamera

FAR_DEPTH_PERCENTILE = 99.0
"""Percentile ``q`` of the valid depths that the far-outlier limit scales (the far wall)."""
FAR_DEPTH_FACTOR = 4.0
"""Depths above ``FAR_DEPTH_FACTOR`` times the :data:`FAR_DEPTH_PERCENTILE` of the valid depths
are flagged invalid: sentinels such as 65535 mm in a room a few metres deep. Fewer than
``100 - q`` percent of the pixels can be flagged, so a real far background that fills more
than 1% of the image is never cut."""
DEPTH_FORMATS = (".npy", ".png")
"""Depth file formats :func:`load_depth` reads; ``scale`` applies to both."""
DEFAULT_DEPTH_SCALE = {".npy": 1.0, ".png": 1e-3}
"""Metres per stored unit when no scale is given: ``.npy`` holds metres, 16-bit PNG millimetres."""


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
    far_pixels: int = 0
    """Pixels flagged invalid on reading as far outliers (see :func:`sanitize_depth`)."""

    @cached_property
    def pcm(self) -> np.ndarray:
        """``(H, W, 3)`` float32 OpenGL camera-frame points; 0 where invalid. Computed once per
        depth map (every object's predict and oracle stage reads it) and read-only."""
        pts = unproject_depth(np.where(self.valid, self.depth, np.nan), self.camera.intrinsics)
        pcm = np.where(self.valid[..., None], pts, 0.0).astype(np.float32)
        pcm.flags.writeable = False
        return pcm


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
        if not path.is_file():
            raise ValueError(f"{path}: no such intrinsics file")
        if path.suffix.lower() == ".npy":
            k = _read_npy(path, "intrinsics")
        else:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # an empty file
                    k = np.loadtxt(path, ndmin=2)
            except (OSError, ValueError) as err:
                raise ValueError(f"{path}: cannot read intrinsics ({err})") from err
        where = f"{path}: "
    else:
        where = ""
    try:
        k = np.asarray(k, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}intrinsics must be a finite 3 x 3 matrix ({err})") from err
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
    scale: float | None = None,
    size: tuple[int, int] | None = None,
) -> DepthMap:
    """A depth map from ``.npy`` (numeric ``(H, W)``, distance along -Z) or a 16-bit PNG
    (integers, 0 marks invalid): ``d = scale * stored``, in metres.

    Args:
        scale: metres per stored unit, for every format; default
            :data:`DEFAULT_DEPTH_SCALE` (1 for ``.npy`` metres, 1e-3 for PNG millimetres).
        size: expected ``(H, W)`` (that of the image); a mismatch is an error.

    The map is checked by :func:`sanitize_depth` (NaN, inf, ``<= 0`` and far outliers are
    invalid; none valid is an error).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such depth file")
    suffix = path.suffix.lower()
    if suffix not in DEPTH_FORMATS:
        raise ValueError(f"{path}: unsupported depth format {path.suffix!r} (use .npy or .png)")
    scale = _as_scale(DEFAULT_DEPTH_SCALE[suffix] if scale is None else scale, path)
    stored = _read_npy(path, "depth") if suffix == ".npy" else _read_png16(path)
    if stored.ndim == 3 and stored.shape[2] == 1:
        stored = stored[..., 0]
    if stored.ndim != 2 or min(stored.shape) < 1:
        raise ValueError(f"{path}: depth must be an (H, W) map, got shape {stored.shape}")
    if size is not None and stored.shape != tuple(size):
        raise ValueError(f"{path}: depth is {stored.shape}, the image is {tuple(size)}")
    with np.errstate(over="ignore", invalid="ignore"):
        depth = (stored.astype(np.float64) * scale).astype(np.float32)
    depth, valid, far = sanitize_depth(depth, None, path)
    h, w = depth.shape
    camera = make_camera(w, h, fov_deg, intrinsics)
    return DepthMap(depth, valid, camera, str(path), far_pixels=far)


def sanitize_depth(
    depth: np.ndarray, valid: np.ndarray | None, where: str | os.PathLike
) -> tuple[np.ndarray, np.ndarray, int]:
    """``(depth, valid, far)``: the depth as float32 with 0 where invalid, its validity and the
    number of far outliers flagged.

    ``valid' = valid & isfinite(d) & (d > 0) & (d <= FAR_DEPTH_FACTOR * Q_q(d))``, with ``Q_q``
    the :data:`FAR_DEPTH_PERCENTILE` of the depths that pass the first three tests (``valid``
    None: all pixels are marked valid). NaN or inf marked valid is made invalid, never kept.

    Raises:
        ValueError: naming ``where``, when no pixel is valid.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        depth = np.asarray(depth).astype(np.float32, copy=False)
    ok = depth_valid_mask(depth)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    if not ok.any():
        marked = "" if valid is None else " among the pixels marked valid"
        raise ValueError(f"{where}: no valid depth (all values are NaN, inf or <= 0{marked})")
    limit = FAR_DEPTH_FACTOR * float(np.percentile(depth[ok], FAR_DEPTH_PERCENTILE))
    far = ok & (depth > limit)
    ok &= ~far
    return np.where(ok, depth, 0.0).astype(np.float32), ok, int(far.sum())


def load_rgbd(
    color: str | os.PathLike, depth: str | os.PathLike, **kwargs
) -> tuple[np.ndarray, DepthMap]:
    """An RGB-D pair: the colour image ``(H, W, 3)`` uint8 and its aligned depth (see
    :func:`load_depth` for the keyword arguments)."""
    rgb = read_image(color)
    return rgb, load_depth(depth, size=rgb.shape[:2], **kwargs)


def load_pcm(path: str | os.PathLike, valid: np.ndarray | None = None) -> DepthMap:
    """A ready point map ``(H, W, 3)`` (OpenGL camera frame, ``.npy``): depth is ``-Z`` and the
    intrinsics are recovered by least squares from ``u - cx = fx X / -Z`` and
    ``v - cy = fy (-Y) / -Z`` over the valid pixels (exact for a pinhole point map)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such point map file")
    pcm = _read_npy(path, "point map").astype(np.float64)
    if pcm.ndim != 3 or pcm.shape[2] != 3:
        raise ValueError(f"{path}: a point map must be (H, W, 3), got shape {pcm.shape}")
    if valid is not None and np.shape(valid) != pcm.shape[:2]:
        raise ValueError(f"{path}: valid mask is {np.shape(valid)}, the map {pcm.shape[:2]}")
    with np.errstate(invalid="ignore"):
        depth = np.where(np.isfinite(pcm).all(-1), -pcm[..., 2], np.nan)
    _, ok, far = sanitize_depth(depth, valid, path)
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
    depth = np.where(ok, depth, 0.0).astype(np.float32)
    return DepthMap(depth, ok, camera, str(path), far_pixels=far)


def load_case_depth(case_dir: str | os.PathLike, source: str | None = None) -> DepthMap:
    """The ``depth/<source>/`` of a case folder (docs/conventions.md layout), checked by
    :func:`sanitize_depth` like a ``--depth`` file: its ``valid_mask.npy`` marks the pixels
    that may be valid, NaN / inf / ``<= 0`` and far outliers among them are made invalid, and
    none left is an error. The ground truth (``gt/``) is not read."""
    from mirascene.formats.cases import read_case

    case = read_case(case_dir, depth_source=source, gt=False)
    if case.depth is None:
        raise ValueError(f"{Path(case_dir) / 'depth'}: the case has no depth source")
    where = Path(case_dir) / "depth" / str(case.depth_source) / "depth.npy"
    depth, valid, far = sanitize_depth(case.depth, case.valid, where)
    source_name = f"{case_dir}:{case.depth_source}"
    return DepthMap(depth, valid, case.camera, source_name, far_pixels=far)


def _as_scale(scale, path: Path) -> float:
    try:
        value = float(scale)
    except (TypeError, ValueError):
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{path}: depth scale must be a positive number, got {scale!r}")
    return value


def _read_npy(path: Path, what: str) -> np.ndarray:
    """A numeric array from a ``.npy`` file (no pickles), any decoding error named."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"{path}: not a readable .npy {what} ({err or 'empty file'})") from err
    if not isinstance(arr, np.ndarray):  # an .npz archive under a .npy name
        arr.close()
        raise ValueError(f"{path}: not a readable .npy {what} (an .npz archive)")
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{path}: {what} must be numeric, got dtype {arr.dtype}")
    return arr


def _read_png16(path: Path) -> np.ndarray:
    img = open_image(path)
    try:
        arr = np.asarray(img)
    finally:
        img.close()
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


__all__ = [
    "DEFAULT_DEPTH_SCALE",
    "DEPTH_FORMATS",
    "FAR_DEPTH_FACTOR",
    "FAR_DEPTH_PERCENTILE",
    "DepthMap",
    "load_case_depth",
    "load_depth",
    "load_pcm",
    "load_rgbd",
    "make_camera",
    "sanitize_depth",
]
