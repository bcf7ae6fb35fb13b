"""Scene and object GLB round trips (mirascene.formats.glb)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh
from PIL import Image

from mirascene.formats.glb import (
    Y_UP_FROM_Z_UP,
    Z_UP_FROM_Y_UP,
    read_object_glb,
    read_scene_glb,
    write_object_glb,
    write_scene_glb,
    y_up_to_z_up,
    z_up_to_y_up,
)
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import Sim3


def _random_sim3(rng: np.random.Generator) -> Sim3:
    return Sim3(rng.uniform(0.3, 3.0), random_rotation(rng), rng.normal(0, 2, 3))


def _objects(rng: np.random.Generator, k: int = 3) -> list[trimesh.Trimesh]:
    meshes = []
    for i in range(k):
        mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.3 + 0.05 * i)
        mesh.vertices = mesh.vertices + rng.uniform(-0.1, 0.1, mesh.vertices.shape)
        meshes.append(mesh)
    return meshes


def _graph_posed_vertices(path) -> dict[str, np.ndarray]:
    """Camera-frame vertices straight from trimesh's graph, without mirascene's reader."""
    scene = trimesh.load(path, force="scene", process=False)
    out = {}
    for node in scene.graph.nodes_geometry:
        matrix, geom = scene.graph.get(node)
        out[node] = trimesh.transform_points(scene.geometry[geom].vertices, matrix)
    return out


def test_scene_round_trip_meshes_poses_names(tmp_path):
    rng = np.random.default_rng(0)
    meshes, poses = _objects(rng), [_random_sim3(rng) for _ in range(3)]
    path = tmp_path / "scene.glb"
    write_scene_glb(path, meshes, poses)
    objects = read_scene_glb(path)
    assert [o.name for o in objects] == ["object_000", "object_001", "object_002"]
    posed = _graph_posed_vertices(path)
    dumped = trimesh.load(path, force="scene", process=False).dump(concatenate=False)
    assert len(dumped) == 3
    for obj, mesh, pose in zip(objects, meshes, poses):
        np.testing.assert_allclose(obj.mesh.vertices, mesh.vertices, atol=1e-6)
        np.testing.assert_array_equal(obj.mesh.faces, mesh.faces)
        np.testing.assert_allclose(obj.pose.matrix, pose.matrix, atol=1e-6)
        expected = pose.apply(mesh.vertices)
        np.testing.assert_allclose(posed[obj.name], expected, atol=1e-5)
        np.testing.assert_allclose(obj.posed_mesh().vertices, expected, atol=1e-5)
    dumped_sorted = sorted(dumped, key=lambda m: m.metadata["node"])
    for d, mesh, pose in zip(dumped_sorted, meshes, poses):
        np.testing.assert_allclose(d.vertices, pose.apply(mesh.vertices), atol=1e-5)


def test_scene_custom_names_and_vertex_colours(tmp_path):
    rng = np.random.default_rng(1)
    meshes = _objects(rng, 2)
    for mesh in meshes:
        mesh.visual.vertex_colors = rng.integers(0, 256, (len(mesh.vertices), 4), dtype=np.uint8)
    path = tmp_path / "s.glb"
    write_scene_glb(path, meshes, [Sim3.identity(), _random_sim3(rng)], names=["b", "a"])
    objects = read_scene_glb(path, names=["b", "a"])
    for obj, mesh in zip(objects, meshes):
        assert obj.mesh.visual.kind == "vertex"
        np.testing.assert_array_equal(obj.mesh.visual.vertex_colors, mesh.visual.vertex_colors)
    with pytest.raises(ValueError, match="no object_NNN"):
        read_scene_glb(path)  # default discovery only knows object_NNN / geometry_N


def test_face_colours_survive_as_corner_colours(tmp_path):
    mesh = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    face_colours = np.random.default_rng(7).integers(0, 256, (len(mesh.faces), 4), np.uint8)
    mesh.visual.face_colors = face_colours
    path = tmp_path / "s.glb"
    write_scene_glb(path, [mesh], [Sim3.identity()])
    (obj,) = read_scene_glb(path)
    corners = obj.mesh.visual.vertex_colors[obj.mesh.faces]  # (F, 3, 4)
    np.testing.assert_array_equal(corners, np.repeat(face_colours[:, None], 3, axis=1))
    np.testing.assert_allclose(obj.mesh.vertices[obj.mesh.faces], mesh.triangles, atol=1e-6)


def test_unmerged_vertices_survive(tmp_path):
    """trimesh's default load merges coincident vertices; the reader must not."""
    mesh = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    mesh.unmerge_vertices()
    path = tmp_path / "s.glb"
    write_scene_glb(path, [mesh], [Sim3.identity()])
    (obj,) = read_scene_glb(path)
    assert len(obj.mesh.vertices) == len(mesh.vertices) == 36


def test_texture_survives(tmp_path):
    rng = np.random.default_rng(2)
    mesh = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    texture = Image.fromarray(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8))
    uv = rng.random((len(mesh.vertices), 2))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=texture)
    path = tmp_path / "s.glb"
    write_scene_glb(path, [mesh], [_random_sim3(rng)])
    (obj,) = read_scene_glb(path)
    assert obj.mesh.visual.kind == "texture"
    np.testing.assert_allclose(obj.mesh.visual.uv, uv, atol=1e-6)
    got = np.asarray(obj.mesh.visual.material.baseColorTexture.convert("RGB"))
    np.testing.assert_array_equal(got, np.asarray(texture))


def test_z_up_to_y_up_axes_and_exact_inverse():
    np.testing.assert_array_equal(Y_UP_FROM_Z_UP[:3, :3] @ [0, 0, 1], [0, 1, 0])
    np.testing.assert_array_equal(Y_UP_FROM_Z_UP[:3, :3] @ [0, 1, 0], [0, 0, -1])
    np.testing.assert_array_equal(Y_UP_FROM_Z_UP[:3, :3] @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_array_equal(Z_UP_FROM_Y_UP @ Y_UP_FROM_Z_UP, np.eye(4))
    assert np.isclose(np.linalg.det(Y_UP_FROM_Z_UP), 1.0)
    rng = np.random.default_rng(3)
    mesh = _objects(rng, 1)[0]
    y_up = z_up_to_y_up(mesh)
    x, y, z = mesh.vertices.T
    np.testing.assert_array_equal(y_up.vertices, np.stack([x, z, -y], axis=1))
    np.testing.assert_array_equal(y_up_to_z_up(y_up).vertices, mesh.vertices)
    np.testing.assert_array_equal(y_up_to_z_up(y_up).faces, mesh.faces)
    unit = trimesh.Trimesh([[0, 0, 1], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    np.testing.assert_array_equal(z_up_to_y_up(unit).vertices[0], [0, 1, 0])


def test_object_glb_round_trip_and_y_up_on_disk(tmp_path):
    rng = np.random.default_rng(4)
    mesh = _objects(rng, 1)[0]
    mesh.visual.vertex_colors = rng.integers(0, 256, (len(mesh.vertices), 4), dtype=np.uint8)
    path = tmp_path / "objects" / "000.glb"
    write_object_glb(path, mesh)
    back = read_object_glb(path)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.visual.vertex_colors, mesh.visual.vertex_colors)
    raw = trimesh.load(path, force="mesh", process=False)  # what any glTF viewer sees
    np.testing.assert_allclose(raw.vertices[:, 1], mesh.vertices[:, 2], atol=1e-6)


@pytest.mark.parametrize("reader", [read_scene_glb, read_object_glb])
def test_corrupted_or_missing_glb_names_the_file(tmp_path, reader):
    path = tmp_path / "broken_scene.glb"
    path.write_bytes(np.random.default_rng(5).bytes(2048))
    with pytest.raises(ValueError, match=r"broken_scene\.glb"):
        reader(path)
    with pytest.raises(ValueError, match=r"absent\.glb"):
        reader(tmp_path / "absent.glb")


def _edit_glb_json(data: bytes, edit) -> bytes:
    """Rewrite the JSON chunk of a GLB (header 12 bytes, then chunk length + type + data)."""
    length = struct.unpack("<I", data[12:16])[0]
    gltf = json.loads(data[20 : 20 + length])
    edit(gltf)
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I", len(text)) + b"JSON" + text + data[20 + length :]
    return data[:8] + struct.pack("<I", 12 + len(body)) + body


def test_non_similarity_node_is_an_error_unless_baked(tmp_path):
    mesh = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    path = tmp_path / "stretched.glb"
    write_scene_glb(path, [mesh], [Sim3.identity()])

    def stretch(gltf):
        gltf["nodes"][0]["matrix"] = [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, -3, 1]

    path.write_bytes(_edit_glb_json(path.read_bytes(), stretch))
    with pytest.raises(ValueError, match=r"stretched\.glb.*object_000.*not a similarity"):
        read_scene_glb(path)
    (obj,) = read_scene_glb(path, strict=False)
    np.testing.assert_array_equal(obj.pose.matrix, np.eye(4))
    np.testing.assert_allclose(obj.mesh.bounds[:, 0], [-0.5, 0.5], atol=1e-6)


def test_nested_multi_primitive_node(tmp_path):
    """A parent transform and a two-primitive mesh (trimesh splits it into child nodes)."""
    a = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.2)
    pose = _random_sim3(np.random.default_rng(6))
    path = tmp_path / "two.glb"
    write_scene_glb(path, [a, b], [pose, Sim3.identity()])

    def merge_and_nest(gltf):
        gltf["meshes"][0]["primitives"] += gltf["meshes"][1]["primitives"]
        gltf["meshes"] = gltf["meshes"][:1]
        root = {"name": "root", "children": [1], "translation": [0.0, 5.0, 0.0]}
        gltf["nodes"] = [root, gltf["nodes"][0]]
        gltf["scenes"] = [{"nodes": [0]}]

    path.write_bytes(_edit_glb_json(path.read_bytes(), merge_and_nest))
    (obj,) = read_scene_glb(path)
    assert obj.name == "object_000"
    assert len(obj.mesh.vertices) == len(a.vertices) + len(b.vertices)
    shifted = pose.matrix.copy()
    shifted[1, 3] += 5.0
    np.testing.assert_allclose(obj.pose.matrix, shifted, atol=1e-6)


def test_write_scene_rejects_bad_input(tmp_path):
    mesh = trimesh.creation.box()
    with pytest.raises(ValueError, match="at least one"):
        write_scene_glb(tmp_path / "a.glb", [], [])
    with pytest.raises(ValueError, match="poses"):
        write_scene_glb(tmp_path / "a.glb", [mesh], [])
    with pytest.raises(ValueError, match="unique"):
        write_scene_glb(tmp_path / "a.glb", [mesh, mesh], [Sim3.identity()] * 2, ["x", "x"])
    assert not (tmp_path / "a.glb").exists()


def test_release_style_names_and_extra_nodes(tmp_path):
    """Geometry names unlike node names, geometry_N nodes, and a non-object node."""
    scene = trimesh.Scene()
    pose = _random_sim3(np.random.default_rng(8))
    scene.add_geometry(
        trimesh.creation.box(), node_name="geometry_1", geom_name="mesh_b", transform=pose.matrix
    )
    scene.add_geometry(trimesh.creation.icosphere(), node_name="geometry_0", geom_name="mesh_a")
    scene.add_geometry(trimesh.creation.box(extents=(5, 5, 0.1)), node_name="floor")
    path = tmp_path / "pred.glb"
    scene.export(path)
    objects = read_scene_glb(path)
    assert [o.name for o in objects] == ["geometry_0", "geometry_1"]
    assert len(objects[1].mesh.vertices) == 8
    np.testing.assert_allclose(objects[1].pose.matrix, pose.matrix, atol=1e-9)
