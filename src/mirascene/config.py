"""Configuration dataclasses and their named presets.

Each field carries a docstring (the string literal below it); :func:`field_docs` reads them so
that the command line is built from the same text. Presets are plain functions returning a
config: ``paper`` holds the paper's numbers (Appendix, Table "Robust alignment hyperparameters"),
``tiny`` keeps every mechanism at sizes that run on two CPU cores.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
from dataclasses import dataclass
from functools import cache


@dataclass(frozen=True)
class CorrespondenceConfig:
    """How the pairs ``C(u) <-> P(u)`` of one object are selected (paper, Appendix
    "Valid correspondence extraction" and "Depth-edge filtering")."""

    tau_origin: float = 0.02
    """Drop CCM values with ``||C(u)|| <= tau_origin`` (near-origin, low-confidence predictions)."""
    edge_radius: int = 3
    """Radius ``r`` of the ``(2r+1)^2`` window of the relative depth range."""
    tau_edge: float = 0.05
    """Pixels whose relative depth range ``(d_max - d_min) / (|d_mean| + eps)`` exceeds this are
    depth edges."""
    edge_dilation: int = 1
    """Radius (pixels, square) by which the depth-edge mask is dilated; 0 keeps it as is."""
    max_edge_removal: float = 0.7
    """If the edge filter would remove more than this fraction of an object's valid pixels, it is
    relaxed (threshold doubled, then quadrupled) and finally disabled."""
    edge_relax_factors: tuple[float, ...] = (2.0, 4.0)
    """Multipliers of ``tau_edge`` tried in turn when the filter removes too much."""

    def __post_init__(self) -> None:
        _require(self, "tau_origin", self.tau_origin >= 0, "must be >= 0")
        _require(self, "edge_radius", self.edge_radius >= 0, "must be >= 0")
        _require(self, "tau_edge", self.tau_edge > 0, "must be > 0")
        _require(self, "edge_dilation", self.edge_dilation >= 0, "must be >= 0")
        _require(self, "max_edge_removal", 0 <= self.max_edge_removal <= 1, "must be in [0, 1]")
        _require(
            self, "edge_relax_factors", all(f > 0 for f in self.edge_relax_factors), "must be > 0"
        )


@dataclass(frozen=True)
class AlignConfig:
    """Robust similarity alignment (paper, Appendix "Robust Geometric Alignment")."""

    max_points: int = 3000
    """``N_max``: correspondences are uniformly subsampled to at most this many for RANSAC."""
    sample_size: int = 6
    """``m``: correspondences per minimal RANSAC sample."""
    alpha: float = 0.02
    """Adaptive inlier threshold ``delta = alpha * ||max(P) - min(P)||`` over the camera points."""
    success_probability: float = 0.99
    """Early stopping: stop once ``ceil(log(1 - p) / log(1 - w^m))`` hypotheses were scored."""
    max_iterations: int = 20000
    """Hard limit on RANSAC's minimal samples (the paper gives none). A run stops at the
    early-stop bound ``ceil(log(1 - p) / log(1 - w^m))`` of its best inlier ratio ``w`` so far;
    the limit binds only where that asks for more, below ``w = 0.248`` (``m = 6``,
    ``p = 0.99``; the former limit of 1000 bound below 0.41), and the fit then reports
    ``hit_iteration_cap``. Chosen for cost: most samples are rejected unfitted by the edge
    test (:mod:`mirascene.geometry.ransac`), so on the 10-object scene benchmark
    (``benchmarks/scene.py``, bar 100 ms), whose noisy objects all reach the limit, it costs
    about what 1000 hypotheses, all fitted and scored, did."""
    batch_size: int = 125
    """Hypotheses generated and scored together in the first vectorised step; the next step
    takes all that the early-stop bound still asks for (scoring runs in cache-sized blocks)."""
    refinements: int = 5
    """``L``: inlier refit rounds after RANSAC, stopped early once the inlier count stops
    growing."""
    min_inliers: int = 10
    """``n_min``: a fit with fewer inliers is reported as ``insufficient``."""
    irls_iterations: int = 30
    """Maximum IRLS (Huber) reweighting rounds."""
    irls_tolerance: float = 1e-7
    """IRLS stops when the relative change of the Huber cost falls below this."""
    seed: int = 0
    """Random seed of the RANSAC sampler (runs are deterministic for a seed)."""

    def __post_init__(self) -> None:
        _require(self, "sample_size", self.sample_size >= 3, "must be >= 3 (a Sim(3) needs 3)")
        _require(self, "max_points", self.max_points >= self.sample_size, "must be >= sample_size")
        _require(self, "alpha", 0 < self.alpha < float("inf"), "must be a positive number")
        _require(self, "success_probability", 0 < self.success_probability < 1, "must be in (0, 1)")
        _require(self, "max_iterations", self.max_iterations >= 1, "must be >= 1")
        _require(self, "batch_size", self.batch_size >= 1, "must be >= 1")
        _require(self, "refinements", self.refinements >= 0, "must be >= 0")
        _require(self, "min_inliers", self.min_inliers >= 0, "must be >= 0")
        _require(self, "irls_iterations", self.irls_iterations >= 1, "must be >= 1")
        _require(self, "irls_tolerance", self.irls_tolerance >= 0, "must be >= 0")


def _require(config: object, name: str, ok: bool, what: str) -> None:
    """Raise a ValueError naming the config field when a check fails (NaN fails every check)."""
    if not ok:
        value = getattr(config, name)
        raise ValueError(f"{type(config).__name__}.{name} {what}, got {value!r}")


@dataclass(frozen=True)
class DataConfig:
    """The synthetic data engine (paper, Appendix "Data Construction Details", at our scale)."""

    image_size: int = 518
    """Rendered views are ``image_size x image_size`` (the paper's input resize)."""
    ccm_resolution: int = 296
    """``R``: crops (image, mask, CCM target) are ``R x R``."""
    occupancy_resolution: int = 64
    """``N``: canonical occupancy targets are ``N^3`` surface voxels."""
    coord_cube_resolution: int = 32
    """Side of the canonical grid whose scene-space positions are the Coord Cube target."""
    box_factor: float = 1.2
    """Crop side over the longest side of the mask's bounding box."""
    fov_deg: tuple[float, float] = (40.0, 70.0)
    """Range of the horizontal field of view, degrees."""
    elevation_deg: tuple[float, float] = (-10.0, 60.0)
    """Camera elevation above the object's ground plane for object-level views, degrees."""
    distance_margin: tuple[float, float] = (1.15, 1.8)
    """Object views: camera distance over the distance at which the bounding sphere just fits."""
    scene_objects: tuple[int, int] = (2, 8)
    """Scene-level samples hold between these many objects (inclusive)."""
    scene_elevation_deg: tuple[float, float] = (15.0, 50.0)
    """Camera elevation above the ground plane for scene views, degrees."""
    object_size: tuple[float, float] = (0.6, 1.6)
    """Longest side of a placed object in scene units (log-uniform)."""
    min_visible_pixels: int = 64
    """Scene objects with fewer visible pixels are dropped (and the view re-rendered)."""

    def __post_init__(self) -> None:
        _require(self, "image_size", self.image_size >= 16, "must be >= 16")
        _require(self, "ccm_resolution", self.ccm_resolution >= 8, "must be >= 8")
        _require(self, "occupancy_resolution", self.occupancy_resolution >= 4, "must be >= 4")
        _require(self, "coord_cube_resolution", self.coord_cube_resolution >= 2, "must be >= 2")
        _require(self, "box_factor", self.box_factor >= 1.0, "must be >= 1")
        lo, hi = self.scene_objects
        _require(self, "scene_objects", 1 <= lo <= hi, "must be 1 <= min <= max")
        _require(
            self, "fov_deg", 0 < self.fov_deg[0] <= self.fov_deg[1] < 180, "must be in (0, 180)"
        )
        for name in ("elevation_deg", "scene_elevation_deg"):
            lo, hi = getattr(self, name)
            _require(self, name, -90 < lo <= hi < 90, "must be lo <= hi inside (-90, 90)")
        lo, hi = self.distance_margin
        _require(self, "distance_margin", 1 <= lo <= hi, "must be 1 <= lo <= hi")
        lo, hi = self.object_size
        _require(self, "object_size", 0 < lo <= hi < float("inf"), "must be 0 < lo <= hi")
        _require(self, "min_visible_pixels", self.min_visible_pixels >= 1, "must be >= 1")


def data_preset(name: str = "paper") -> DataConfig:
    """``paper``: 518 px views, 296 px crops, 64^3 occupancy; ``tiny``: 128, 32, 32^3 (the
    ``tiny`` model's CCM resolution)."""
    _check_preset(name)
    if name == "tiny":
        return DataConfig(
            image_size=128, ccm_resolution=32, occupancy_resolution=32, min_visible_pixels=16
        )
    return DataConfig()


def align_preset(name: str = "paper") -> AlignConfig:
    """``paper`` and ``tiny`` share the paper's alignment numbers: alignment is cheap."""
    _check_preset(name)
    return AlignConfig()


def correspondence_preset(name: str = "paper") -> CorrespondenceConfig:
    _check_preset(name)
    return CorrespondenceConfig()


PRESETS = ("paper", "tiny")


def _check_preset(name: str) -> None:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring of every field of dataclass ``cls`` (the string literal after the field),
    read from its source; a field without one maps to ``""``."""
    docs = {f.name: "" for f in dataclasses.fields(cls)}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return docs
    body = tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.replace("``", "").split())
    return docs
