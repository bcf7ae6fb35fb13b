"""Procedural families: each builds, is deterministic, varies with the seed, is canonical."""

from __future__ import annotations

import numpy as np
import pytest

from mirascene.assets.normalize import canonical_extent_ok
from mirascene.assets.procedural import FAMILIES, LICENCE, build_parts, make_procedural

SEEDS = (0, 1, 7)


def test_at_least_twelve_families():
    assert len(FAMILIES) >= 12
    assert list(FAMILIES) == sorted(set(FAMILIES))


@pytest.mark.parametrize("family", FAMILIES)
def test_family_builds_canonical(family):
    for seed in SEEDS:
        a = make_procedural(family, seed)
        assert a.name == f"procedural/{family}/{seed:06d}"
        assert (a.family, a.source, a.licence) == (family, "procedural", LICENCE)
        lo, hi = a.mesh.bounds
        np.testing.assert_allclose(lo + hi, 0.0, atol=1e-9)
        assert (hi - lo).max() == pytest.approx(0.96, abs=1e-9)
        assert np.abs(a.mesh.vertices).max() <= 0.5
        assert canonical_extent_ok(a.mesh, 0.02)
        assert len(a.mesh.faces) > 0 and np.isfinite(a.mesh.vertices).all()


@pytest.mark.parametrize("family", FAMILIES)
def test_family_deterministic_and_seed_dependent(family):
    a, b = make_procedural(family, 3), make_procedural(family, 3)
    assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.mesh.visual.vertex_colors, b.mesh.visual.vertex_colors)
    others = [make_procedural(family, s).mesh for s in (4, 5, 6)]
    assert all(
        m.vertices.shape != a.mesh.vertices.shape or not np.allclose(m.vertices, a.mesh.vertices)
        for m in others
    )


@pytest.mark.parametrize("family", FAMILIES)
def test_parts_closed_outward_and_coloured(family):
    parts = build_parts(family, 11)
    assert len(parts) >= 1
    for mesh, rgba in parts:
        # every primitive is closed with outward-facing triangles: positive enclosed volume
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0
        assert rgba.dtype == np.uint8 and rgba.shape == (4,) and rgba[3] == 255
    asset = make_procedural(family, 11)
    colours = asset.mesh.visual.vertex_colors
    assert colours.shape == (len(asset.mesh.vertices), 4)
    # each part's vertices carry its colour, in part order
    expected = np.concatenate([np.tile(c, (len(m.vertices), 1)) for m, c in parts])
    np.testing.assert_array_equal(colours, expected)


def test_renders_not_uniform():
    # most families mix materials (legs vs top, cap vs bottle), so colours differ across parts
    mixed = [
        f
        for f in FAMILIES
        if len(np.unique(make_procedural(f, 5).mesh.visual.vertex_colors, axis=0)) > 1
    ]
    assert len(mixed) >= len(FAMILIES) - 4


def test_furniture_stands_on_its_base():
    # Z-up: tables, chairs, shelves rest on the floor plane z = min and are taller than a slab
    for family in ("table", "chair", "shelf", "lamp", "bottle"):
        m = make_procedural(family, 2).mesh
        assert m.extents[2] > 0.2
        low = m.vertices[:, 2] < m.bounds[0, 2] + 1e-6
        assert low.sum() >= 3  # a flat contact, not a single point


def test_unknown_family_and_bad_seed():
    with pytest.raises(ValueError, match="unknown procedural family"):
        make_procedural("spaceship", 0)
    with pytest.raises(ValueError, match="seed"):
        make_procedural("table", -1)
