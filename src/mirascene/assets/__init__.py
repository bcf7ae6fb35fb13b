"""Object assets in the canonical frame: procedural furniture, pybullet meshes, mesh files.

Every source yields :class:`~mirascene.assets.types.Asset` objects whose mesh is Z-up, centred on
its
bounding box and scaled so its longest side is ``1 - 2 margin`` (docs/conventions.md's canonical
``[-0.5, 0.5]^3``). :class:`AssetLibrary` puts the sources behind one sampler with family
filters for held-out splits.
"""

from mirascene.assets.files import FORMAT_UP, load_mesh_file, read_mesh
from mirascene.assets.library import LICENCES, SOURCES, AssetLibrary, known_families
from mirascene.assets.normalize import (
    Y_UP_TO_Z_UP,
    UpAxis,
    canonical_extent_ok,
    normalization_transform,
    normalize_mesh,
    up_rotation,
)
from mirascene.assets.procedural import FAMILIES, build_parts, make_procedural
from mirascene.assets.pybullet import (
    AssetRef,
    load_asset,
    pybullet_assets,
    pybullet_data_dir,
    pybullet_unavailable_reason,
    urdf_visual_mesh,
)

__all__ = [
    "FAMILIES",
    "FORMAT_UP",
    "LICENCES",
    "SOURCES",
    "Y_UP_TO_Z_UP",
    "AssetLibrary",
    "AssetRef",
    "UpAxis",
    "build_parts",
    "canonical_extent_ok",
    "known_families",
    "load_asset",
    "load_mesh_file",
    "make_procedural",
    "normalization_transform",
    "normalize_mesh",
    "pybullet_assets",
    "pybullet_data_dir",
    "pybullet_unavailable_reason",
    "read_mesh",
    "up_rotation",
    "urdf_visual_mesh",
]
