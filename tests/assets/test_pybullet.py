"""pybullet_data assets: listing, orientation, URDF assembly, textures and colours."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

pybullet_data = pytest.importorskip("pybullet_data")

from mirascene.assets.normalize import canonical_extent_ok  # noqa: E402
from mirascene.assets.pybullet import (  # noqa: E402
    LICENCE,
    AssetRef,
    load_asset,
    pybullet_assets,
    pybullet_data_dir,
    pybullet_unavailable_reason,
    urdf_visual_mesh,
)

ROOT = Path(pybullet_data.getDataPath())


@pytest.fixture(scope="module")
def refs() -> dict[str, AssetRef]:
    return {r.name: r for r in pybullet_assets()}


def test_data_dir_found_without_pybullet():
    assert pybullet_data_dir() is not None
    assert pybullet_data_dir().resolve() == ROOT.resolve()
    assert pybullet_unavailable_reason() is None


def test_lists_random_blobs(refs):
    blobs = [r for r in refs.values() if r.family == "random_urdf"]
    assert len(blobs) >= 1000
    assert [r.name for r in blobs] == sorted(r.name for r in blobs)
    assert refs["pybullet/random_urdf/000"].path.parent.name == "000"
    assert all(r.path.is_file() and r.licence == LICENCE and r.source == "pybullet" for r in blobs)


def test_lists_named_objects(refs):
    for name in (
        "duck",
        "teddy",
        "lego",
        "mug",
        "bunny",
        "cube",
        "soccerball",
        "kiva_shelf",
        "table",
        "tray",
    ):
        assert f"pybullet/{name}" in refs, name
    assert len(refs) == len(set(refs))
    # collision-only duplicates are skipped when a visual mesh exists
    paths = {r.path.name for r in refs.values()}
    assert not paths & {"duck_vhacd.obj", "lego_vhacd.obj", "mug_col.obj"}


def test_missing_data_dir(tmp_path):
    assert pybullet_assets(tmp_path / "absent") == []
    assert pybullet_assets(tmp_path) == []
    assert "none of the known" in pybullet_unavailable_reason(tmp_path)


def test_not_installed(monkeypatch):
    import mirascene.assets.pybullet as pb

    monkeypatch.setattr(pb.importlib.util, "find_spec", lambda name: None)
    assert pb.pybullet_data_dir() is None
    assert pb.pybullet_assets() == []
    assert "not installed" in pb.pybullet_unavailable_reason()


def test_ref_is_frozen(refs):
    with pytest.raises(dataclasses.FrozenInstanceError):
        refs["pybullet/duck"].name = "x"


def test_duck_textured_and_upright(refs):
    a = load_asset(refs["pybullet/duck"])
    assert a.name == "pybullet/duck" and a.family == "duck" and canonical_extent_ok(a.mesh)
    assert a.mesh.visual.kind == "texture" and a.mesh.visual.material.image is not None
    assert a.mesh.visual.uv.shape == (len(a.mesh.vertices), 2)
    # duck.obj is Y-up (its COLLADA twin says Y_UP): its Y extent becomes the canonical height
    raw = trimesh.load(ROOT / "duck.obj", force="mesh").extents
    assert a.mesh.extents[2] == pytest.approx(raw[1] / raw.max() * 0.96, rel=1e-6)


def test_lego_urdf_rotates_brick_upright(refs):
    a = load_asset(refs["pybullet/lego"])
    raw = trimesh.load(ROOT / "lego" / "lego.obj", force="mesh").extents  # studs along +Y
    np.testing.assert_allclose(a.mesh.extents, raw[[0, 2, 1]] / raw.max() * 0.96, rtol=1e-6)
    # URDF colour rgba (1, 1, 0.4) on an untextured mesh becomes vertex colours
    np.testing.assert_array_equal(
        np.unique(a.mesh.visual.vertex_colors, axis=0), [[255, 255, 102, 255]]
    )


def test_table_assembled_from_urdf(refs):
    a = load_asset(refs["pybullet/table"])
    # table.urdf: a 1.5 x 1 x 0.05 top centred at z = 0.6 over four 0.1 x 0.1 x 0.58 legs
    expected = np.array([1.5, 1.0, 0.625]) / 1.5 * 0.96
    np.testing.assert_allclose(a.mesh.extents, expected, rtol=1e-6)
    assert len(a.mesh.faces) == 5 * 12
    assert a.mesh.visual.kind == "texture"


def test_blob_loads_with_urdf_colour(refs):
    a = load_asset(refs["pybullet/random_urdf/000"])
    assert a.family == "random_urdf" and canonical_extent_ok(a.mesh)
    assert a.mesh.is_watertight
    # 000.urdf material rgba (0.04, 0.07, 0.91)
    np.testing.assert_array_equal(
        np.unique(a.mesh.visual.vertex_colors, axis=0), [[10, 18, 232, 255]]
    )


def test_bad_urdf(tmp_path):
    p = tmp_path / "x.urdf"
    p.write_text("<robot><link")
    with pytest.raises(ValueError, match=r"x\.urdf"):
        urdf_visual_mesh(p)
    mesh = '<geometry><mesh filename="gone.obj"/></geometry>'
    p.write_text(f'<robot><link name="a"><visual>{mesh}</visual></link></robot>')
    with pytest.raises(ValueError, match=r"gone\.obj: no such file"):
        urdf_visual_mesh(p)
