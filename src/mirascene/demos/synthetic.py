"""Synthetic objects, poses and correspondences with the paper's error profile.

Used by the alignment demo, the tests and ``benchmarks/align.py``: a procedural object made of
boxes in canonical space, the visible side of its surface as CCM points, a random Sim(3) into
the camera frame, and camera points corrupted by the long-tailed error distribution the paper
measured on BlendSwap (Appendix, Table "Distribution of predicted correspondence errors":
median 0.046, p95 0.395, p99 0.882 for an object of unit diagonal) plus gross outliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirascene.geometry.transforms import random_rotation, rotation_z
from mirascene.geometry.types import Sim3

PAPER_ERROR_QUANTILES = {0.5: 0.046, 0.75: 0.103, 0.9: 0.205, 0.95: 0.395, 0.99: 0.882}
"""Correspondence error quantiles of the paper (object of unit diagonal); mean 0.097."""
PAPER_ERROR_MEDIAN = 0.046
PAPER_ERROR_SIGMA = 1.25
"""Log-normal shape fitted to the quantiles above: ``exp(N(log 0.046, 1.25^2))`` gives p75 0.107,
p90 0.228, p95 0.359, p99 0.846 and mean 0.100."""


@dataclass(frozen=True)
class SyntheticCorrespondences:
    """Pairs ``src -> dst`` with their ground truth."""

    src: np.ndarray
    """``(N, 3)`` canonical points (the CCM values)."""
    dst: np.ndarray
    """``(N, 3)`` corrupted camera points (the PCM values)."""
    pose: Sim3
    """Ground-truth canonical-to-camera transform."""
    outliers: np.ndarray
    """``(N,)`` bool: pairs replaced by gross outliers."""
    boxes: np.ndarray
    """``(B, 2, 3)`` min/max corners of the object's boxes in canonical space."""


def random_box_object(rng: np.random.Generator, parts: int | None = None) -> np.ndarray:
    """A furniture-like object as ``(B, 2, 3)`` axis-aligned boxes inside ``[-0.5, 0.5]^3``:
    a slab on legs or a stack of blocks, rescaled so the longest side spans 0.9."""
    kind = rng.integers(0, 2)
    if kind == 0:  # table / stool: a top and four legs
        w, d, h = rng.uniform(0.4, 1.0), rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0)
        t, leg = rng.uniform(0.04, 0.12) * h, rng.uniform(0.04, 0.12) * min(w, d)
        boxes = [[[-w / 2, -d / 2, h - t], [w / 2, d / 2, h]]]
        for sx in (-1, 1):
            for sy in (-1, 1):
                cx, cy = sx * (w / 2 - leg), sy * (d / 2 - leg)
                boxes.append([[cx - leg, cy - leg, 0.0], [cx + leg, cy + leg, h - t]])
    else:  # cabinet / lamp / shelf: stacked blocks of varying footprint
        z, boxes = 0.0, []
        for _ in range(parts or int(rng.integers(2, 5))):
            w, d, h = rng.uniform(0.15, 1.0), rng.uniform(0.15, 1.0), rng.uniform(0.1, 0.5)
            ox, oy = rng.uniform(-0.2, 0.2, size=2)
            boxes.append([[ox - w / 2, oy - d / 2, z], [ox + w / 2, oy + d / 2, z + h]])
            z += h
    b = np.asarray(boxes, dtype=np.float64)
    lo, hi = b[:, 0].min(0), b[:, 1].max(0)
    return (b - (lo + hi) / 2) * (0.9 / (hi - lo).max())


def sample_box_surface(
    rng: np.random.Generator, boxes: np.ndarray, n: int, view_dir: np.ndarray | None = None
) -> np.ndarray:
    """``(n, 3)`` points uniform by area on the faces of ``boxes``; with ``view_dir`` (canonical
    direction from the camera towards the object) only faces turned to the camera are used."""
    lo, hi = boxes[:, 0], boxes[:, 1]
    size = hi - lo
    faces, areas = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (0, 1):
            normal = np.zeros(3)
            normal[axis] = 1.0 if side else -1.0
            if view_dir is not None and normal @ view_dir >= 0:
                continue
            faces.append((axis, side, u, v))
            areas.append(size[:, u] * size[:, v])
    area = np.stack(areas, 1)  # (B, F)
    flat = rng.choice(area.size, size=n, p=(area / area.sum()).reshape(-1))
    box, face = np.divmod(flat, area.shape[1])
    pts = lo[box] + rng.random((n, 3)) * size[box]
    for f, (axis, side, _, _) in enumerate(faces):
        sel = face == f
        pts[sel, axis] = (hi if side else lo)[box[sel], axis]
    return pts


def random_pose(
    rng: np.random.Generator,
    scale_range: tuple[float, float] = (0.5, 2.0),
    distance_range: tuple[float, float] = (2.0, 6.0),
    up: np.ndarray | None = None,
) -> Sim3:
    """A random Sim(3) that puts the canonical cube in front of an OpenGL camera.

    The rotation is uniform on SO(3), or ``up @ Rz(theta)`` with uniform ``theta`` when an
    ``up`` rotation is given; the scale is log-uniform; the centre lies at a random distance
    along a direction within 20 degrees of the optical axis (-Z).
    """
    if up is None:
        rot = random_rotation(rng)
    else:
        rot = up @ rotation_z(rng.uniform(0, 2 * np.pi))
    scale = float(np.exp(rng.uniform(*np.log(scale_range))))
    dist = rng.uniform(*distance_range) * scale
    ang = np.deg2rad(20) * np.sqrt(rng.random())
    phi = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.sin(ang) * np.cos(phi), np.sin(ang) * np.sin(phi), -np.cos(ang)])
    return Sim3(scale, rot, dist * direction)


def paper_like_errors(rng: np.random.Generator, n: int, diagonal: float = 1.0) -> np.ndarray:
    """``(n, 3)`` error vectors: isotropic directions, log-normal lengths with the paper's
    median and tail (see ``PAPER_ERROR_SIGMA``), in units of the object's diagonal."""
    length = np.exp(np.log(PAPER_ERROR_MEDIAN) + PAPER_ERROR_SIGMA * rng.standard_normal(n))
    direction = rng.standard_normal((n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return direction * (length * diagonal)[:, None]


def synthesize_correspondences(
    rng: np.random.Generator,
    n: int = 3000,
    outlier_ratio: float = 0.3,
    noise: str | float = "paper",
    pose: Sim3 | None = None,
    boxes: np.ndarray | None = None,
) -> SyntheticCorrespondences:
    """Correspondences of one object seen by a camera.

    ``src`` samples the camera-facing surface of a random box object; ``dst = s R src + t + e``
    with ``e`` from :func:`paper_like_errors` (``noise="paper"``), isotropic Gaussian of that
    standard deviation per axis (a float, in object diagonals), or none (``0.0``). A fraction
    ``outlier_ratio`` of ``dst`` is replaced by points uniform in the object's camera-space
    bounding box enlarged twice about its centre.
    """
    boxes = random_box_object(rng) if boxes is None else boxes
    pose = random_pose(rng) if pose is None else pose
    # Camera looks along the ray to the object centre; in canonical coordinates that is R^T t.
    view = pose.rotation.T @ pose.translation
    src = sample_box_surface(rng, boxes, n, view_dir=view / np.linalg.norm(view))
    clean = pose.apply(src)
    lo, hi = clean.min(0), clean.max(0)
    diagonal = float(np.linalg.norm(hi - lo))
    if noise == "paper":
        err = paper_like_errors(rng, n, diagonal)
    else:
        err = rng.standard_normal((n, 3)) * float(noise) * diagonal
    dst = clean + err
    outliers = rng.random(n) < outlier_ratio
    centre, extent = (lo + hi) / 2, (hi - lo)
    dst[outliers] = centre + (rng.random((int(outliers.sum()), 3)) - 0.5) * 2 * extent
    return SyntheticCorrespondences(src, dst, pose, outliers, boxes)


@dataclass(frozen=True)
class SyntheticScene:
    """Full-image maps of several posed box objects, z-buffered, as the pipeline sees them."""

    intrinsics: np.ndarray
    """``(3, 3)`` pinhole intrinsics."""
    depth: np.ndarray
    """``(H, W)`` depth ``d = -Z`` (objects in front of a background plane)."""
    pcm: np.ndarray
    """``(H, W, 3)`` point map, the unprojected depth."""
    ccms: np.ndarray
    """``(K, H, W, 3)`` canonical coordinates seen at each pixel, zero elsewhere."""
    masks: np.ndarray
    """``(K, H, W)`` bool visible masks."""
    poses: tuple[Sim3, ...]
    boxes: tuple[np.ndarray, ...]


def synthesize_scene(
    rng: np.random.Generator,
    objects: int = 10,
    size: int = 518,
    fov_deg: float = 60.0,
    samples_per_pixel: float = 6.0,
    ccm_noise: str | float = 0.0,
) -> SyntheticScene:
    """A ``size x size`` view of ``objects`` random box objects sharing an up direction, spread
    over the view in front of a background plane, rendered by z-buffered point splatting.

    Each visible pixel holds the nearest surface sample; its PCM value is the unprojection of
    that sample's depth at the pixel centre (so the CCM / PCM pair is exact up to sub-pixel
    position). ``ccm_noise`` corrupts the CCM with :func:`paper_like_errors` (``"paper"``, in
    canonical units for the cube's diagonal) or a Gaussian sigma.
    """
    from mirascene.geometry.camera import intrinsics_from_fov, project_points, unproject_depth

    k_mat = intrinsics_from_fov(np.deg2rad(fov_deg), size, size)
    up = _tilt(rng, 15) @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # canonical Z -> +Y
    grid = int(np.ceil(np.sqrt(objects)))
    far = 7.0
    depth = np.full((size, size), far)
    owner = np.full((size, size), -1)
    surface = np.zeros((size, size, 3))
    poses, boxes = [], []
    tan = np.tan(np.deg2rad(fov_deg) / 2)
    for k in range(objects):
        b = random_box_object(rng)
        dist = rng.uniform(3.0, 6.0)
        gx, gy = (k % grid + 0.5) / grid * 2 - 1, (k // grid + 0.5) / grid * 2 - 1
        centre = np.array([gx * 0.8 * tan * dist, -gy * 0.8 * tan * dist, -dist])
        scale = rng.uniform(0.8, 1.4) * 2 * tan * dist / grid
        pose = Sim3(scale, up @ rotation_z(rng.uniform(0, 2 * np.pi)), centre)
        area = size * size * (scale / (2 * tan * dist)) ** 2
        pts = sample_box_surface(rng, b, int(area * samples_per_pixel * 3) + 1000)
        cam = pose.apply(pts)
        proj = project_points(cam, k_mat)
        col, row = np.floor(proj.uv[:, 0]).astype(int), np.floor(proj.uv[:, 1]).astype(int)
        keep = proj.in_front & (row >= 0) & (row < size) & (col >= 0) & (col < size)
        row, col, d, pts = row[keep], col[keep], proj.depth[keep], pts[keep]
        flat = row * size + col
        order = np.lexsort((d, flat))  # nearest sample first within each pixel
        first = np.unique(flat[order], return_index=True)[1]
        sel = order[first]
        flat, d = flat[sel], d[sel]
        nearer = d < depth.reshape(-1)[flat]
        flat, d, pts = flat[nearer], d[nearer], pts[sel][nearer]
        depth.reshape(-1)[flat] = d
        owner.reshape(-1)[flat] = k
        surface.reshape(-1, 3)[flat] = pts
        poses.append(pose)
        boxes.append(b)
    masks = owner[None] == np.arange(objects)[:, None, None]
    ccms = np.where(masks[..., None], surface[None], 0.0)
    if ccm_noise == "paper" or ccm_noise:
        n = int(masks.sum())
        err = (
            paper_like_errors(rng, n, np.sqrt(3.0))
            if ccm_noise == "paper"
            else rng.standard_normal((n, 3)) * float(ccm_noise)
        )
        ccms[masks] += err
    return SyntheticScene(
        k_mat, depth, unproject_depth(depth, k_mat), ccms, masks, tuple(poses), tuple(boxes)
    )


def _tilt(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A rotation by at most ``max_deg`` about a random horizontal axis (camera pitch/roll)."""
    from mirascene.geometry.transforms import axis_angle_to_matrix

    phi = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(phi), 0.0, np.sin(phi)])
    return axis_angle_to_matrix(axis * np.deg2rad(rng.uniform(0, max_deg)))


__all__ = [
    "PAPER_ERROR_MEDIAN",
    "PAPER_ERROR_QUANTILES",
    "PAPER_ERROR_SIGMA",
    "SyntheticCorrespondences",
    "SyntheticScene",
    "paper_like_errors",
    "random_box_object",
    "random_pose",
    "sample_box_surface",
    "synthesize_correspondences",
    "synthesize_scene",
]
