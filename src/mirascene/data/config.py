"""The synthetic data engine's config and its presets."""

from __future__ import annotations

from dataclasses import dataclass

from mirascene.config import check_preset, require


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
        require(self, "image_size", self.image_size >= 16, "must be >= 16")
        require(self, "ccm_resolution", self.ccm_resolution >= 8, "must be >= 8")
        require(self, "occupancy_resolution", self.occupancy_resolution >= 4, "must be >= 4")
        require(self, "coord_cube_resolution", self.coord_cube_resolution >= 2, "must be >= 2")
        require(self, "box_factor", self.box_factor >= 1.0, "must be >= 1")
        lo, hi = self.scene_objects
        require(self, "scene_objects", 1 <= lo <= hi, "must be 1 <= min <= max")
        require(
            self, "fov_deg", 0 < self.fov_deg[0] <= self.fov_deg[1] < 180, "must be in (0, 180)"
        )
        for name in ("elevation_deg", "scene_elevation_deg"):
            lo, hi = getattr(self, name)
            require(self, name, -90 < lo <= hi < 90, "must be lo <= hi inside (-90, 90)")
        lo, hi = self.distance_margin
        require(self, "distance_margin", 1 <= lo <= hi, "must be 1 <= lo <= hi")
        lo, hi = self.object_size
        require(self, "object_size", 0 < lo <= hi < float("inf"), "must be 0 < lo <= hi")
        require(self, "min_visible_pixels", self.min_visible_pixels >= 1, "must be >= 1")


def data_preset(name: str = "paper") -> DataConfig:
    """``paper``: 518 px views, 296 px crops, 64^3 occupancy; ``tiny``: 128, 32, 32^3 (the
    ``tiny`` model's CCM resolution)."""
    check_preset(name)
    if name == "tiny":
        return DataConfig(
            image_size=128, ccm_resolution=32, occupancy_resolution=32, min_visible_pixels=16
        )
    return DataConfig()
