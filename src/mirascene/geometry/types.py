"""The geometry layer's hand-offs: similarity transforms and fits, crop boxes, correspondences,
the pinhole camera.

Arrays are NumPy arrays; shapes are given per field. Conventions (canonical Z-up in
[-0.5, 0.5]^3, OpenGL camera frame, pixel centres at +0.5) are those of docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

FitStatus = Literal["ok", "insufficient", "degenerate"]
"""Outcome of a similarity fit: ``ok``; ``insufficient`` (too few finite correspondences or
inliers); ``degenerate`` (the points do not determine a rotation, e.g. all collinear)."""


@dataclass(frozen=True, eq=False)
class Sim3:
    """A similarity transform ``p_cam = s R p_can + t`` (column vectors).

    Attributes:
        scale: ``s > 0``.
        rotation: ``(3, 3)`` rotation matrix, ``det = +1``.
        translation: ``(3,)``.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64))
        object.__setattr__(self, "translation", np.asarray(self.translation, dtype=np.float64))
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"Sim3 scale must be a positive number, got {self.scale}")
        if self.rotation.shape != (3, 3) or self.translation.shape != (3,):
            raise ValueError(
                f"Sim3 needs a (3, 3) rotation and a (3,) translation, got "
                f"{self.rotation.shape} and {self.translation.shape}"
            )

    @property
    def matrix(self) -> np.ndarray:
        """The ``(4, 4)`` homogeneous matrix ``[[s R, t], [0, 1]]``."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` canonical points to the camera frame."""
        return points @ (self.scale * self.rotation.T) + self.translation

    def inverse(self) -> Sim3:
        """The camera-to-canonical transform."""
        rt = self.rotation.T
        return Sim3(1.0 / self.scale, rt, -(rt @ self.translation) / self.scale)

    @staticmethod
    def identity() -> Sim3:
        return Sim3(1.0, np.eye(3), np.zeros(3))

    @staticmethod
    def from_matrix(matrix: np.ndarray, atol: float = 1e-6) -> Sim3:
        """Split a ``(4, 4)`` similarity matrix; the scale is ``det(sR)^(1/3)``.

        Raises:
            ValueError: when ``det <= 0`` or the upper block is not ``s R`` with ``R``
                orthonormal to ``atol`` (a shear or anisotropic scale).
        """
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise ValueError(f"expected a finite (4, 4) matrix, got shape {m.shape}")
        a = m[:3, :3]
        s = float(np.cbrt(np.linalg.det(a)))
        if not s > 0:
            raise ValueError("matrix is not an orientation-preserving similarity (det <= 0)")
        r = a / s
        if np.abs(r @ r.T - np.eye(3)).max() > atol:
            raise ValueError("matrix is not a similarity: its 3 x 3 block is not s R")
        return Sim3(s, r, m[:3, 3].copy())


@dataclass(frozen=True)
class ResidualStats:
    """Residuals ``r_i = ||dst_i - (s R src_i + t)||`` of a fit over all finite pairs."""

    mean: float
    median: float
    p90: float
    max: float
    inlier_rmse: float
    """Root mean square residual over the inliers only (0 when there are none)."""


@dataclass(frozen=True)
class SimilarityFit:
    """Result of :func:`mirascene.geometry.estimate_similarity` (``dst ~ s R src + t``).

    The transform fields are always finite: a failed fit carries the best estimate it had, or
    the identity, and says so in ``status``.
    """

    transform: Sim3
    inliers: np.ndarray
    """``(N,)`` bool over the input pairs; non-finite pairs are never inliers."""
    inlier_ratio: float
    """Inliers over finite pairs (0 when there are none)."""
    residuals: ResidualStats
    threshold: float
    """Inlier threshold ``delta`` used (absolute, in ``dst`` units)."""
    iterations: int
    """RANSAC minimal samples drawn (each fitted and scored, or rejected unfitted by the edge
    test), or IRLS iterations; 0 for plain Umeyama."""
    refinements: int
    """Inlier refit rounds run after RANSAC."""
    status: FitStatus
    method: str
    hit_iteration_cap: bool = False
    """RANSAC stopped at ``AlignConfig.max_iterations`` while the early-stop bound asked for
    more samples, so the success probability is below ``success_probability``."""

    @property
    def scale(self) -> float:
        return self.transform.scale

    @property
    def rotation(self) -> np.ndarray:
        return self.transform.rotation

    @property
    def translation(self) -> np.ndarray:
        return self.transform.translation

    @property
    def matrix(self) -> np.ndarray:
        return self.transform.matrix

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        """JSON-ready summary (the per-object entry of ``poses.json``)."""
        return {
            "matrix": self.matrix.tolist(),
            "scale": self.scale,
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "inliers": int(self.inliers.sum()),
            "inlier_ratio": self.inlier_ratio,
            "threshold": self.threshold,
            "residuals": asdict(self.residuals),
            "iterations": self.iterations,
            "refinements": self.refinements,
            "status": self.status,
            "method": self.method,
        }


@dataclass(frozen=True)
class JointFit:
    """Result of the joint shared-up solver (:func:`mirascene.geometry.estimate_joint_similarity`).

    Every jointly fitted rotation has the form ``R_k = R_up @ Rz(theta_k)``: canonical +Z goes to
    the common camera-space direction ``up`` and each object keeps its own angle about it.
    Objects whose independent fit failed are passed through unchanged.
    """

    fits: tuple[SimilarityFit, ...]
    up: np.ndarray
    """``(3,)`` unit vector, the shared up direction in the camera frame."""
    angles: np.ndarray
    """``(K,)`` in-plane angles ``theta_k`` in radians; NaN for objects left out (failed fit)."""
    objective: float
    """Final value of the up-direction objective (sum of per-object normalised costs)."""
    status: FitStatus


@dataclass(frozen=True)
class CropBox:
    """A square crop window and its resize, the record that makes paste-back exact.

    The window covers the continuous image region ``[x0, x0 + size] x [y0, y0 + size]`` (pixel
    edges at integers, so pixel ``(i, j)`` covers ``[j, j+1] x [i, i+1]``); crop pixel ``(a, b)``
    has its centre at image point ``(x0 + (b + 0.5) * scale, y0 + (a + 0.5) * scale)``.
    """

    x0: float
    y0: float
    size: float
    resolution: int
    image_height: int
    image_width: int

    def __post_init__(self) -> None:
        if not (np.isfinite(self.x0) and np.isfinite(self.y0)):
            raise ValueError(f"crop origin must be finite, got ({self.x0}, {self.y0})")
        if not (np.isfinite(self.size) and self.size > 0):
            raise ValueError(f"crop size must be a positive number, got {self.size}")
        if self.resolution < 1 or self.image_height < 1 or self.image_width < 1:
            raise ValueError(
                f"crop resolution and image size must be >= 1, got {self.resolution}, "
                f"{self.image_height} x {self.image_width}"
            )

    @property
    def scale(self) -> float:
        """Image pixels per crop pixel."""
        return self.size / self.resolution

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> CropBox:
        return CropBox(
            x0=float(d["x0"]),
            y0=float(d["y0"]),
            size=float(d["size"]),
            resolution=int(d["resolution"]),
            image_height=int(d["image_height"]),
            image_width=int(d["image_width"]),
        )


@dataclass(frozen=True)
class ObjectCrop:
    """One object's model input in crop space (stage ``crop``)."""

    image: np.ndarray
    """``(R, R, 3)`` float32 RGB in [0, 1], zero outside the image."""
    mask: np.ndarray
    """``(R, R)`` bool object mask."""
    box: CropBox


@dataclass(frozen=True)
class Correspondences:
    """The pairs ``C(u) <-> P(u)`` of one object (stage ``correspond``)."""

    pixels: np.ndarray
    """``(N, 2)`` int ``(row, col)`` of each pair in the full image."""
    canonical: np.ndarray
    """``(N, 3)`` CCM values ``C(u)``, canonical object frame."""
    camera: np.ndarray
    """``(N, 3)`` PCM values ``P(u)``, OpenGL camera frame."""
    candidates: int
    """Size of Omega before the depth-edge filter."""
    edge_threshold: float | None
    """``tau_edge`` actually applied (relaxed if needed); None when the filter was disabled."""

    def __len__(self) -> int:
        return int(self.pixels.shape[0])


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera in the OpenGL convention of DESIGN.md (pixel centres at +0.5)."""

    intrinsics: np.ndarray
    """``(3, 3)`` ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels."""
    width: int
    height: int

    def __post_init__(self) -> None:
        k = np.asarray(self.intrinsics, dtype=np.float64)
        object.__setattr__(self, "intrinsics", k)
        if k.shape != (3, 3) or not (k[0, 0] > 0 and k[1, 1] > 0):
            raise ValueError(f"intrinsics must be (3, 3) with fx, fy > 0, got {k.tolist()}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be >= 1, got {self.width} x {self.height}")

    @staticmethod
    def from_fov(fov_x: float, width: int, height: int) -> PinholeCamera:
        """``fx = fy = (W / 2) / tan(fov_x / 2)``, ``c = (W / 2, H / 2)``; ``fov_x`` in radians."""
        from mirascene.geometry.camera import intrinsics_from_fov

        return PinholeCamera(intrinsics_from_fov(fov_x, width, height), int(width), int(height))

    @property
    def fov_x(self) -> float:
        """Horizontal field of view in radians."""
        return float(2 * np.arctan(self.width / (2 * self.intrinsics[0, 0])))

    def to_dict(self) -> dict:
        return {"intrinsics": self.intrinsics.tolist(), "width": self.width, "height": self.height}
