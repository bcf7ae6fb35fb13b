"""Mesh files: OBJ / PLY / STL / GLB round trips and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from mirascene.assets.files import FORMAT_UP, load_mesh_file, read_mesh
from mirascene.assets.normalize import normalize_mesh

FORMATS = ("obj", "ply", "stl", "glb")


def _box() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(0.4, 1.0, 2.5))
    box.apply_translation((3.0, -1.0, 0.5))
    return box


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_same_bounds(tmp_path, fmt):
    box = _box()
    path = tmp_path / f"box.{fmt}"
    box.export(path)
    raw = read_mesh(path)
    np.testing.assert_allclose(raw.bounds, box.bounds, atol=1e-6)
    asset = load_mesh_file(path, up="z", family="crate")
    expected = normalize_mesh(box, up="z").bounds
    np.testing.assert_allclose(asset.mesh.bounds, expected, atol=1e-6)
    assert (asset.name, asset.family, asset.source) == ("file/box", "crate", "file")
    # Y-up reading: the input's long +Z side becomes the -Y extent, its Y side becomes height
    y_up = load_mesh_file(path, up="y")
    np.testing.assert_allclose(y_up.mesh.extents, asset.mesh.extents[[0, 2, 1]], atol=1e-6)


def test_default_up_follows_format(tmp_path):
    box = _box()
    for fmt in FORMATS:
        box.export(tmp_path / f"b.{fmt}")
        ext = load_mesh_file(tmp_path / f"b.{fmt}").mesh.extents
        # the input's longest side is Z: it stays vertical for Z-up formats, lies along Y else
        axis = 2 if FORMAT_UP[f".{fmt}"] == "z" else 1
        assert int(np.argmax(ext)) == axis, fmt


def test_scene_is_concatenated(tmp_path):
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.icosphere(radius=0.5)
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(
        b, node_name="b", transform=trimesh.transformations.translation_matrix((3, 0, 0))
    )
    path = tmp_path / "scene.glb"
    scene.export(path)
    mesh = read_mesh(path)
    assert len(mesh.faces) == len(a.faces) + len(b.faces)
    np.testing.assert_allclose(mesh.bounds, [[-0.5, -0.5, -0.5], [3.5, 0.5, 0.5]], atol=1e-6)


def test_vertex_colours_kept(tmp_path):
    box = _box()
    box.visual.vertex_colors = np.tile([200, 30, 40, 255], (len(box.vertices), 1))
    box.export(tmp_path / "c.ply")
    asset = load_mesh_file(tmp_path / "c.ply")
    np.testing.assert_array_equal(
        np.unique(asset.mesh.visual.vertex_colors, axis=0), [[200, 30, 40, 255]]
    )


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"nope\.obj: no such file"):
        load_mesh_file(tmp_path / "nope.obj")


def test_unknown_extension(tmp_path):
    p = tmp_path / "mesh.fbx"
    p.write_bytes(b"x")
    with pytest.raises(ValueError, match=r"mesh\.fbx: unsupported mesh format '\.fbx'"):
        load_mesh_file(p)


@pytest.mark.parametrize("fmt", FORMATS)
def test_empty_file(tmp_path, fmt):
    p = tmp_path / f"empty.{fmt}"
    p.write_bytes(b"")
    with pytest.raises(ValueError, match=rf"empty\.{fmt}"):
        load_mesh_file(p)


@pytest.mark.parametrize("fmt", ("glb", "stl", "ply"))
def test_corrupt_file(tmp_path, fmt):
    p = tmp_path / f"bad.{fmt}"
    p.write_bytes(b"\x00\xff garbage " * 37)
    with pytest.raises(ValueError, match=rf"bad\.{fmt}"):
        load_mesh_file(p)


def test_point_cloud_rejected(tmp_path):
    p = tmp_path / "points.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(p)
    with pytest.raises(ValueError, match=r"points\.ply"):
        load_mesh_file(p)
