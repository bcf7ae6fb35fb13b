"""Canonical normalisation: up-axis rotation, centring, uniform scale, visuals kept."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st

from mirascene.assets.normalize import (
    Y_UP_TO_Z_UP,
    canonical_extent_ok,
    normalization_transform,
    normalize_mesh,
    up_rotation,
)


def _marker_mesh() -> trimesh.Trimesh:
    """A thin spike along +Y: vertex 0 at the origin, vertex 1 at +Y (the tip), 2 and 3 near 0."""
    v = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return trimesh.Trimesh(v, f, process=False)


def test_y_up_tip_goes_to_plus_z():
    out = normalize_mesh(_marker_mesh(), margin=0.0, up="y")
    tip = out.vertices[1]
    # the +Y tip is now the highest point, at the top of the box, with x and y at the box centre
    assert tip[2] == pytest.approx(out.vertices[:, 2].max())
    assert tip[2] == pytest.approx(0.5)
    # +Z of the input (vertex 3) goes to -Y: its y is below the origin vertex's y
    assert out.vertices[3, 1] < out.vertices[0, 1]
    assert out.vertices[3, 2] == pytest.approx(out.vertices[0, 2])


def test_rotation_is_proper_and_maps_axes():
    r = up_rotation("y")[:3, :3]
    np.testing.assert_array_equal(r @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_array_equal(r @ [0, 0, 1], [0, -1, 0])
    np.testing.assert_array_equal(r @ [1, 0, 0], [1, 0, 0])
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_array_equal(Y_UP_TO_Z_UP, up_rotation("y"))
    np.testing.assert_array_equal(up_rotation("z"), np.eye(4))
    with pytest.raises(ValueError, match="up axis"):
        up_rotation("x")


@given(
    st.lists(st.floats(0.05, 20.0), min_size=3, max_size=3),
    st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3),
    st.floats(0.0, 0.2),
    st.sampled_from(["y", "z"]),
)
def test_box_fits_canonical_cube(extents, offset, margin, up):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(offset)
    out = normalize_mesh(box, margin=margin, up=up)
    lo, hi = out.bounds
    np.testing.assert_allclose(lo + hi, 0.0, atol=1e-9)
    assert (hi - lo).max() == pytest.approx(1 - 2 * margin, abs=1e-9)
    assert canonical_extent_ok(out, margin)
    # uniform scale: aspect ratios survive (the sorted side lengths are proportional)
    ratio = np.sort(hi - lo) / np.sort(extents)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)


def test_input_not_modified_and_transform_matches():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    box.apply_translation((5.0, 0.0, -1.0))
    before = box.vertices.copy()
    out = normalize_mesh(box, margin=0.1, up="y")
    np.testing.assert_array_equal(box.vertices, before)
    m = normalization_transform(before, margin=0.1, up="y")
    np.testing.assert_allclose(out.vertices, before @ m[:3, :3].T + m[:3, 3], atol=1e-12)


def test_visuals_kept():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    colours = np.tile([10, 200, 30, 255], (len(box.vertices), 1)).astype(np.uint8)
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=colours)
    out = normalize_mesh(box)
    np.testing.assert_array_equal(out.visual.vertex_colors, colours)
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    box.visual = trimesh.visual.TextureVisuals(uv=uv)
    out = normalize_mesh(box)
    np.testing.assert_array_equal(out.visual.uv, uv)


def test_rejects_degenerate_input():
    with pytest.raises(ValueError, match="empty"):
        normalize_mesh(trimesh.Trimesh())
    point = trimesh.Trimesh(np.zeros((3, 3)), [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="zero extent"):
        normalize_mesh(point)
    with pytest.raises(ValueError, match="margin"):
        normalize_mesh(trimesh.creation.box(), margin=0.5)
    assert not canonical_extent_ok(trimesh.creation.box(extents=(2, 1, 1)))
