"""Object assets in the canonical frame: procedural furniture, pybullet meshes, mesh files.

Every source yields :class:`~mirascene.assets.types.Asset` objects whose mesh is Z-up, centred on
its
bounding box and scaled so its longest side is ``1 - 2 margin`` (docs/conventions.md's canonical
``[-0.5, 0.5]^3``). :class:`AssetLibrary` puts the sources behind one sampler with family
filters for held-out splits.
"""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "files": (
            "FORMAT_UP",
            "load_mesh_file",
            "read_mesh",
        ),
        "library": (
            "LICENCES",
            "SOURCES",
            "AssetLibrary",
            "known_families",
        ),
        "normalize": (
            "Y_UP_TO_Z_UP",
            "UpAxis",
            "canonical_extent_ok",
            "normalization_transform",
            "normalize_mesh",
            "up_rotation",
        ),
        "procedural": (
            "FAMILIES",
            "build_parts",
            "make_procedural",
        ),
        "pybullet": (
            "AssetRef",
            "load_asset",
            "pybullet_assets",
            "pybullet_data_dir",
            "pybullet_unavailable_reason",
            "urdf_visual_mesh",
        ),
    },
)
