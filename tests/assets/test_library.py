"""AssetLibrary: families across sources, held-out filters, deterministic sampling, get, cache."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from mirascene.assets import FAMILIES, LICENCES, AssetLibrary, canonical_extent_ok, known_families

HAS_PYBULLET = importlib.util.find_spec("pybullet_data") is not None
needs_pybullet = pytest.mark.skipif(not HAS_PYBULLET, reason="pybullet_data is not installed")


def test_procedural_only_families():
    lib = AssetLibrary(sources=("procedural",))
    assert lib.families == tuple(sorted(FAMILIES))
    assert lib.pybullet_refs == ()


def test_sampling_deterministic_for_a_seed():
    names = []
    for _ in range(2):
        lib = AssetLibrary(seed=5)
        drawn = [lib.sample() for _ in range(12)]
        names.append([a.name for a in drawn])
    assert names[0] == names[1]
    a = AssetLibrary(sources=("procedural",)).sample(np.random.default_rng(3))
    b = AssetLibrary(sources=("procedural",)).sample(np.random.default_rng(3))
    assert a.name == b.name and a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
    c = AssetLibrary(sources=("procedural",)).sample(np.random.default_rng(4))
    assert c.name != a.name


def test_samples_are_canonical_and_licensed():
    lib = AssetLibrary(seed=1)
    for _ in range(10):
        a = lib.sample()
        assert a.family in lib.families
        assert canonical_extent_ok(a.mesh)
        assert a.licence == LICENCES[a.source]


def test_exclude_and_hold_out():
    held = ("chair", "table", "mug")
    train = AssetLibrary(sources=("procedural",), exclude_families=held, seed=0)
    val = AssetLibrary(sources=("procedural",), families=held, seed=0)
    assert not set(train.families) & set(held)
    assert set(val.families) == set(held)
    rng = np.random.default_rng(0)
    assert all(train.sample(rng).family not in held for _ in range(40))
    assert {val.sample(rng).family for _ in range(40)} == set(held)
    with pytest.raises(KeyError):
        train.get("procedural/chair/000001")


def test_uniform_over_families():
    lib = AssetLibrary(sources=("procedural",), families=("box", "bowl"))
    rng = np.random.default_rng(0)
    counts = {"box": 0, "bowl": 0}
    for _ in range(200):
        counts[lib.sample(rng).family] += 1
    assert 70 < counts["box"] < 130  # binomial(200, 0.5): 6 sigma band


def test_family_weights_set_the_draw_frequencies():
    """Weight 3 for box against 1 for bowl: box in 3/4 of the draws (binomial, 6 sigma band);
    a zero weight never draws; bad weights fail with the family named."""
    lib = AssetLibrary(sources=("procedural",), families=("box", "bowl"), family_weights={"box": 3})
    rng = np.random.default_rng(0)
    boxes = sum(lib.sample(rng).family == "box" for _ in range(400))
    assert abs(boxes - 300) < 6 * np.sqrt(400 * 0.75 * 0.25)
    never = AssetLibrary(
        sources=("procedural",), families=("box", "bowl"), family_weights={"bowl": 0}
    )
    assert {never.sample(rng).family for _ in range(50)} == {"box"}
    with pytest.raises(ValueError, match="chair"):
        AssetLibrary(sources=("procedural",), families=("box",), family_weights={"chair": 2})
    with pytest.raises(ValueError, match=">= 0"):
        AssetLibrary(sources=("procedural",), family_weights={"box": -1})
    with pytest.raises(ValueError, match="nothing to draw"):
        AssetLibrary(sources=("procedural",), families=("box",), family_weights={"box": 0})


def test_no_weights_keep_the_seeded_draws():
    """Without weights the draws are those of before the option (integers, not choice)."""
    a = AssetLibrary(sources=("procedural",), seed=5)
    b = AssetLibrary(sources=("procedural",), seed=5, family_weights={})
    rng = np.random.default_rng(7)
    expected = [a.families[int(rng.integers(len(a.families)))] for _ in range(1)]
    assert b.sample(np.random.default_rng(7)).family == expected[0]
    assert [a.sample().name for _ in range(5)] == [b.sample().name for _ in range(5)]


def test_get_procedural_matches_sample():
    lib = AssetLibrary(sources=("procedural",), seed=2)
    a = lib.sample()
    b = lib.get(a.name)
    assert b.name == a.name and b.mesh.vertices.tobytes() == a.mesh.vertices.tobytes()
    with pytest.raises(KeyError):
        lib.get("procedural/table/abc")
    with pytest.raises(KeyError):
        lib.get("nothing")


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown asset sources"):
        AssetLibrary(sources=("objaverse",))
    with pytest.raises(ValueError, match="unknown families"):
        AssetLibrary(exclude_families=("chiar",))
    with pytest.raises(ValueError, match="no asset family left"):
        AssetLibrary(sources=("procedural",), families=("duck",))
    assert "duck" in known_families() and "random_urdf" in known_families()


def test_missing_pybullet_dir(tmp_path):
    lib = AssetLibrary(pybullet_dir=tmp_path)
    assert lib.families == tuple(sorted(FAMILIES))
    assert lib.pybullet_missing is not None


@needs_pybullet
def test_pybullet_families_and_shared_categories():
    lib = AssetLibrary()
    assert {"duck", "teddy", "lego", "random_urdf"} <= set(lib.families)
    assert lib.sources_of("table") == ("procedural", "pybullet")
    assert lib.sources_of("duck") == ("pybullet",)
    held = AssetLibrary(exclude_families=("table",))
    assert not any(r.family == "table" for r in held.pybullet_refs)
    with pytest.raises(KeyError):
        held.get("pybullet/table_square")


@needs_pybullet
def test_pybullet_get_is_cached_and_copied():
    lib = AssetLibrary(families=("duck",))
    a = lib.get("pybullet/duck")
    a.mesh.apply_translation((1.0, 0.0, 0.0))  # a caller moving its copy
    b = lib.get("pybullet/duck")
    assert canonical_extent_ok(b.mesh)
    assert lib._load.cache_info().hits == 1
    assert b.mesh.visual.kind == "texture"
    assert lib.sample().name == "pybullet/duck"
    assert lib.sample().mesh is lib.sample().mesh  # sampling shares the cached mesh
    assert lib.get("pybullet/duck").mesh is not b.mesh  # get() hands out copies


@needs_pybullet
def test_unreadable_asset_is_skipped_and_draws_stay_seeded():
    lib = AssetLibrary(sources=["pybullet"], families=["random_urdf"], seed=5)
    first = lib.sample(np.random.default_rng(3)).name
    broken = AssetLibrary(sources=["pybullet"], families=["random_urdf"], seed=5)
    real_load = broken._load

    def load(ref):
        if ref.name == first:
            raise ValueError(f"{ref.name}: no triangles read")
        return real_load(ref)

    broken._load = load
    with pytest.warns(UserWarning, match="skipping asset"):
        got = broken.sample(np.random.default_rng(3))
    assert got.name != first and first in broken.unreadable
    # the same generator state gives the same replacement again, without a second load try
    assert broken.sample(np.random.default_rng(3)).name == got.name
