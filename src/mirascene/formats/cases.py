"""Scene case folders in the official release's layout (docs/conventions.md, "On-disk formats").

::

    CASE/input/scene.png                   RGB image (an alpha channel is dropped on reading)
    CASE/input/mask_000.png ...            8-bit 0/255 masks, numbered contiguously from 000
    CASE/depth/<source>/depth.npy          (H, W) float32 depth d > 0 along -Z
    CASE/depth/<source>/camera_pts_map.npy (H, W, 3) float32 PCM, OpenGL camera frame
    CASE/depth/<source>/valid_mask.npy     (H, W) bool
    CASE/depth/<source>/intrinsics.npy     (3, 3) float (written as float64)
    CASE/depth/<source>/fov_x_rad.txt      horizontal field of view in radians
    CASE/gt/scene_camera.glb               nodes object_000 ... (see mirascene.formats.glb)
    CASE/gt/camera.json                    {"H", "W", "fov_x", "fov_y", "c2w"}
    CASE/gt/occlusion.json                 per object 1 - visible / amodal pixels (optional)

Atomicity: :func:`write_case` writes the whole folder under a hidden temporary name beside
``CASE`` (``.CASE.<random>.tmp``) and renames it into place as the last step, so ``CASE`` either
does not exist or is complete; an interrupted write never leaves a case that reads as complete.
(A marker file cannot serve, because the release's own benchmark cases carry none.) A process
killed mid-write may leave the hidden folder behind; :func:`find_cases` skips hidden folders.

The release's cases may lack ``depth/`` or ``gt/``; :func:`read_case` then returns None for
those parts. Depth marked valid but NaN, inf or ``<= 0`` reads as invalid; the depth is checked
like a ``--depth`` file where it is used (:func:`mirascene.depth.load_case_depth`). Ground truth
is read only when asked for (``gt=True``, the default), so a corrupt ``gt/`` cannot block a
model-only run (``gt=False``).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.formats.glb import SceneObject, read_scene_glb, write_scene_glb
from mirascene.formats.images import read_image, read_mask
from mirascene.formats.occlusion import OCCLUSION_FILE, check_rates, occlusion_json, read_occlusion
from mirascene.geometry.camera import intrinsics_from_fov
from mirascene.geometry.types import PinholeCamera

__all__ = ["DEPTH_FILES", "CaseData", "find_cases", "read_case", "write_case"]

DEPTH_FILES = (
    "depth.npy",
    "camera_pts_map.npy",
    "valid_mask.npy",
    "intrinsics.npy",
    "fov_x_rad.txt",
)
"""Files of one ``depth/<source>/`` folder; all are required when the folder exists."""
_MASK_NAME = re.compile(r"^mask_(\d{3,})\.png$")
_SOURCE_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")


@dataclass(frozen=True, eq=False)
class CaseData:
    """One scene case: the model input, an optional depth source and optional ground truth.

    Arrays are coerced to the dtypes below; shapes are checked against the image ``(H, W)``.
    """

    image: np.ndarray
    """``(H, W, 3)`` uint8 RGB."""
    masks: np.ndarray
    """``(K, H, W)`` bool visible-object masks, ``K >= 1``; object ``k`` is ``mask_{k:03d}``."""
    depth: np.ndarray | None
    """``(H, W)`` float32 depth ``d > 0`` along -Z (NaN / 0 where unknown), or None."""
    pcm: np.ndarray | None
    """``(H, W, 3)`` float32 camera-frame point map (OpenGL), or None (exactly when depth is)."""
    valid: np.ndarray | None
    """``(H, W)`` bool validity of depth / PCM, or None (exactly when depth is)."""
    camera: PinholeCamera | None
    """Intrinsics of the depth source, else of ``gt/camera.json``; None when neither exists."""
    objects: list[SceneObject] | None = None
    """Ground truth: ``K`` canonical meshes with canonical-to-camera poses, in mask order."""
    c2w: np.ndarray | None = None
    """``(4, 4)`` float64 camera-to-world matrix of the ground truth, or None."""
    depth_source: str | None = "gt"
    """Name of the ``depth/<source>/`` folder; None when the case has no depth."""
    occlusion: tuple[float, ...] | None = None
    """Ground truth: per object ``1 - visible / amodal`` pixels (``gt/occlusion.json``,
    :mod:`mirascene.formats.occlusion`); None when the case has no such file."""

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)
        image, masks = np.asarray(self.image), np.asarray(self.masks)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
        h, w = image.shape[:2]
        if masks.ndim != 3 or masks.shape[1:] != (h, w) or masks.shape[0] < 1:
            raise ValueError(f"masks must be (K >= 1, {h}, {w}), got {masks.shape}")
        set_("image", image)
        set_("masks", masks.astype(bool, copy=False))
        arrays = {"depth": ((h, w), np.float32), "pcm": ((h, w, 3), np.float32)}
        arrays["valid"] = ((h, w), bool)
        present = [getattr(self, name) is not None for name in arrays]
        if any(present) != all(present):
            raise ValueError("depth, pcm and valid must be given together (or all be None)")
        for name, (shape, dtype) in arrays.items() if all(present) else ():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"{name} must be {shape} like the image, got {arr.shape}")
            set_(name, arr.astype(dtype, copy=False))
        if not all(present):
            set_("depth_source", None)
        elif self.camera is None:
            raise ValueError("a case with depth needs its camera")
        elif not _SOURCE_NAME.match(str(self.depth_source)):
            raise ValueError(f"depth_source must be a folder name, got {self.depth_source!r}")
        if self.camera is not None and (self.camera.width, self.camera.height) != (w, h):
            raise ValueError(
                f"camera is {self.camera.width} x {self.camera.height}, image is {w} x {h}"
            )
        if self.objects is not None:
            set_("objects", list(self.objects))
            if len(self.objects) != masks.shape[0]:
                raise ValueError(f"{len(self.objects)} GT objects for {masks.shape[0]} masks")
        if self.occlusion is not None:
            set_("occlusion", check_rates(self.occlusion, "occlusion"))
            if len(self.occlusion) != masks.shape[0]:
                got = f"{len(self.occlusion)} occlusion rates for {masks.shape[0]} masks"
                raise ValueError(got)
        if self.c2w is not None:
            if self.camera is None:
                raise ValueError("c2w needs a camera (gt/camera.json holds H, W, fov_x, fov_y)")
            c2w = np.asarray(self.c2w, dtype=np.float64)
            if c2w.shape != (4, 4) or not np.isfinite(c2w).all():
                raise ValueError(f"c2w must be a finite (4, 4) matrix, got shape {c2w.shape}")
            set_("c2w", c2w)

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def num_objects(self) -> int:
        return int(self.masks.shape[0])

    @property
    def has_gt(self) -> bool:
        """Whether the case carries ground truth (objects or a camera pose)."""
        return self.objects is not None or self.c2w is not None


def write_case(root: str | os.PathLike, case: CaseData, overwrite: bool = True) -> None:
    """Write ``case`` as the folder ``root``, atomically (see the module docstring).

    Args:
        root: the case folder to create.
        case: what to write; ``depth/`` is written when it has depth, ``gt/scene_camera.glb``
            when it has objects, ``gt/camera.json`` when it has a camera and either ground
            truth or ``gt`` / no depth (an estimated camera is no ground truth).
        overwrite: replace an existing case folder (swapped out by renames, then deleted).

    Raises:
        FileExistsError: ``root`` exists and ``overwrite`` is False, or ``root`` is a
            non-empty folder that is not a case (no ``input/scene.png``): never deleted.
    """
    root = Path(root)
    if root.exists():
        if not overwrite:
            raise FileExistsError(f"{root}: case folder exists (pass overwrite=True)")
        if not root.is_dir() or (any(root.iterdir()) and not (root / "input/scene.png").is_file()):
            raise FileExistsError(f"{root}: exists and is not a case folder; not replacing it")
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.with_name(f".{root.name}.{uuid.uuid4().hex}.tmp")
    tmp.mkdir()  # not mkdtemp: its 0o700 mode would stick to the renamed case folder
    try:
        _write_files(tmp, case)
        if root.exists():
            old = root.with_name(f".{root.name}.{uuid.uuid4().hex}.old")
            os.replace(root, old)
            os.replace(tmp, root)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def read_case(
    root: str | os.PathLike,
    depth_source: str | None = None,
    strict_gt: bool = True,
    gt: bool = True,
) -> CaseData:
    """Read and validate a case folder.

    Args:
        root: the case folder.
        depth_source: which ``depth/<source>/`` to read; default ``gt`` if present, else the
            only source present, else none (depth, pcm, valid None).
        strict_gt: passed to :func:`mirascene.formats.glb.read_scene_glb` as ``strict``.
        gt: read the ground truth (``gt/scene_camera.glb`` and the ``c2w`` of
            ``gt/camera.json``). False leaves ``objects`` and ``c2w`` None and reads neither
            file, except ``gt/camera.json`` for the camera of a case without depth.

    Raises:
        ValueError: naming the offending file, for a missing file, an unreadable PNG / NPY /
            GLB / JSON, image and mask or depth sizes that differ, a mask with values other
            than {0, 255} or {0, 1}, masks not numbered ``000 .. K-1``, bad shapes, or a GT
            scene whose object count differs from the masks'.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: no such case folder")
    image = read_image(root / "input" / "scene.png")
    h, w = image.shape[:2]
    masks = np.stack([read_mask(p, (h, w)) for p in _mask_paths(root / "input")])

    depth = pcm = valid = camera = None
    source = _choose_depth_source(root / "depth", depth_source)
    if source is not None:
        folder = root / "depth" / source
        for name in DEPTH_FILES:
            if not (folder / name).is_file():
                raise ValueError(f"{folder / name}: missing (depth source {source!r})")
        depth = _read_npy(folder / "depth.npy", (h, w), "float")
        pcm = _read_npy(folder / "camera_pts_map.npy", (h, w, 3), "float")
        valid = _read_npy(folder / "valid_mask.npy", (h, w), "bool")
        with np.errstate(invalid="ignore"):
            valid = valid & np.isfinite(depth) & (depth > 0) & np.isfinite(pcm).all(-1)
        k = _read_npy(folder / "intrinsics.npy", (3, 3), "float")
        _read_fov(folder / "fov_x_rad.txt")  # checked only: K is the camera's definition
        try:
            camera = PinholeCamera(k, w, h)
        except ValueError as err:
            raise ValueError(f"{folder / 'intrinsics.npy'}: {err}") from err

    objects = c2w = None
    gt_dir = root / "gt"
    if (gt_dir / "camera.json").is_file() and (gt or camera is None):
        gt_camera, c2w = _read_camera_json(gt_dir / "camera.json", (h, w))
        camera = camera if camera is not None else gt_camera
        c2w = c2w if gt else None
    if gt and (gt_dir / "scene_camera.glb").is_file():
        objects = read_scene_glb(gt_dir / "scene_camera.glb", strict=strict_gt)
        if len(objects) != len(masks):
            raise ValueError(
                f"{gt_dir / 'scene_camera.glb'}: {len(objects)} objects but {len(masks)} masks "
                f"in {root / 'input'}"
            )
    occlusion = read_occlusion(gt_dir / OCCLUSION_FILE, len(masks)) if gt else None
    return CaseData(image, masks, depth, pcm, valid, camera, objects, c2w, source, occlusion)


def find_cases(parent: str | os.PathLike) -> list[Path]:
    """Case folders directly under ``parent`` (those holding ``input/scene.png``), sorted by
    name; hidden folders (unfinished writes) are skipped."""
    parent = Path(parent)
    if not parent.is_dir():
        raise ValueError(f"{parent}: no such folder")
    return sorted(
        p
        for p in parent.iterdir()
        if p.is_dir() and not p.name.startswith(".") and (p / "input" / "scene.png").is_file()
    )


def _mask_paths(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise ValueError(f"{folder}: missing input folder")
    numbered = {}
    for p in folder.iterdir():
        m = _MASK_NAME.match(p.name)
        if m:
            numbered[int(m.group(1))] = p
    if 0 not in numbered:
        raise ValueError(f"{folder / 'mask_000.png'}: missing (a case needs at least one mask)")
    expected = [f"mask_{i:03d}.png" for i in range(len(numbered))]
    found = sorted(p.name for p in numbered.values())
    if found != sorted(expected):
        gaps = sorted(set(expected) - set(found))
        raise ValueError(
            f"{folder}: masks are not numbered contiguously from mask_000.png "
            f"(found {found}; missing {gaps})"
        )
    return [numbered[i] for i in range(len(numbered))]


def _choose_depth_source(folder: Path, requested: str | None) -> str | None:
    found = folder.iterdir() if folder.is_dir() else ()
    sources = sorted(p.name for p in found if p.is_dir() and not p.name.startswith("."))
    if requested is not None:
        if requested not in sources:
            raise ValueError(f"{folder / requested}: missing depth source (have {sources})")
        return requested
    if "gt" in sources:
        return "gt"
    if len(sources) > 1:
        raise ValueError(f"{folder}: several depth sources {sources}; choose one")
    return sources[0] if sources else None


def _write_files(root: Path, case: CaseData) -> None:
    """Write every file of ``case`` under ``root``; ``gt/camera.json`` last."""

    def png(path: Path, array: np.ndarray) -> None:
        write_bytes_atomic(path, _encode(lambda f: Image.fromarray(array).save(f, format="PNG")))

    def npy(path: Path, array: np.ndarray) -> None:
        write_bytes_atomic(path, _encode(lambda f: np.save(f, array, allow_pickle=False)))

    png(root / "input" / "scene.png", case.image)
    for k, mask in enumerate(case.masks):
        png(root / "input" / f"mask_{k:03d}.png", mask.astype(np.uint8) * 255)
    if case.depth is not None:
        folder = root / "depth" / str(case.depth_source)
        npy(folder / "depth.npy", case.depth)
        npy(folder / "camera_pts_map.npy", case.pcm)
        npy(folder / "valid_mask.npy", case.valid)
        npy(folder / "intrinsics.npy", case.camera.intrinsics)  # float64: exact round trip
        write_text_atomic(folder / "fov_x_rad.txt", f"{case.camera.fov_x!r}\n")
    if case.objects is not None:
        write_scene_glb(
            root / "gt" / "scene_camera.glb",
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
        )  # nodes object_000 ... in mask order, whatever the objects' own names
    if case.occlusion is not None:
        write_text_atomic(root / "gt" / OCCLUSION_FILE, occlusion_json(case.occlusion))
    if case.camera is not None and (case.has_gt or case.depth_source in ("gt", None)):
        k = case.camera.intrinsics
        record = {
            "H": case.height,
            "W": case.width,
            "fov_x": case.camera.fov_x,
            "fov_y": float(2 * np.arctan(case.height / (2 * k[1, 1]))),
        }
        if case.c2w is not None:
            record["c2w"] = case.c2w.tolist()
        write_text_atomic(root / "gt" / "camera.json", json.dumps(record, indent=2))


def _encode(save) -> bytes:
    buf = io.BytesIO()
    save(buf)
    return buf.getvalue()


def _read_npy(path: Path, shape: tuple[int, ...], kind: str) -> np.ndarray:
    """Load ``path`` (no pickles) and check its shape; ``kind`` is ``float`` (to float32,
    or float64 for ``(3, 3)`` intrinsics) or ``bool`` (bool, or integers 0/1)."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise ValueError(f"{path}: corrupted or unreadable .npy ({err})") from err
    if not isinstance(arr, np.ndarray) or arr.shape != shape:
        got = getattr(arr, "shape", type(arr).__name__)
        raise ValueError(f"{path}: shape {got}, expected {shape} (the image size)")
    if kind == "bool":
        if arr.dtype != bool:
            if arr.dtype.kind not in "iu" or not np.isin(arr, (0, 1)).all():
                raise ValueError(f"{path}: expected a bool mask, got {arr.dtype} values")
            arr = arr.astype(bool)
        return arr
    if arr.dtype.kind != "f":
        raise ValueError(f"{path}: expected floats, got dtype {arr.dtype}")
    return arr.astype(np.float64 if shape == (3, 3) else np.float32, copy=False)


def _read_fov(path: Path) -> float:
    try:
        value = float(path.read_text(encoding="utf-8").strip())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"{path}: expected one number ({err})") from err
    if not 0 < value < np.pi:
        raise ValueError(f"{path}: fov_x {value} not in (0, pi) radians")
    return value


def _read_camera_json(path: Path, size: tuple[int, int]) -> tuple[PinholeCamera, np.ndarray | None]:
    """Camera (``fx`` from ``fov_x``, ``fy`` from ``fov_y``, centre ``(W/2, H/2)``) and ``c2w``;
    ``H``, ``W`` must be JSON integers and ``fov_x``, ``fov_y`` numbers (else an error naming
    the key)."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"{path}: not a camera record with H, W, fov_x, fov_y ({err})") from err
    if not isinstance(record, dict) or not {"H", "W", "fov_x", "fov_y"} <= record.keys():
        got = sorted(record) if isinstance(record, dict) else type(record).__name__
        raise ValueError(f"{path}: not a camera record with H, W, fov_x, fov_y (got {got})")
    h, w = (_json_number(path, record, key, integer=True) for key in ("H", "W"))
    fov_x, fov_y = (_json_number(path, record, key) for key in ("fov_x", "fov_y"))
    try:
        c2w = None if record.get("c2w") is None else np.asarray(record["c2w"], dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:
        raise ValueError(f"{path}: c2w must be a finite 4 x 4 matrix ({err})") from err
    if (h, w) != size:
        raise ValueError(f"{path}: camera is {w} x {h}, image is {size[1]} x {size[0]}")
    if not (0 < fov_x < np.pi and 0 < fov_y < np.pi):
        raise ValueError(f"{path}: fov_x {fov_x}, fov_y {fov_y} not in (0, pi) radians")
    if c2w is not None and (c2w.shape != (4, 4) or not np.isfinite(c2w).all()):
        raise ValueError(f"{path}: c2w must be a finite 4 x 4 matrix, got shape {c2w.shape}")
    k = intrinsics_from_fov(fov_x, w, h)
    k[1, 1] = h / (2 * np.tan(fov_y / 2))
    return PinholeCamera(k, w, h), c2w


def _json_number(path: Path, record: dict, key: str, integer: bool = False) -> float | int:
    """``record[key]`` as a finite number (an integer when ``integer``; booleans refused)."""
    value = record[key]
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (not integer or float(value).is_integer())
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{path}: {key} must be {kind}, got {value!r}")
    return int(value) if integer else float(value)
