"""The stage cache helpers: keys, the force closure, exact round trips of every stage result,
and a corrupt or mismatched file read as a miss."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from mirascene.geometry import estimate_similarity
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.types import Correspondences, CropBox, ObjectCrop, Sim3
from mirascene.reconstruction.stages import STAGES, StageCache, decode, digest, downstream, encode
from mirascene.reconstruction.types import ObjectPrediction


def test_digest_sees_dtype_shape_values_and_configs():
    a = np.zeros((2, 3), np.float32)
    assert digest(a) == digest(a.copy())
    assert digest(a) != digest(a.astype(np.float64))
    assert digest(a) != digest(a.reshape(3, 2))
    b = a.copy()
    b[1, 2] = 1e-30
    assert digest(a) != digest(b)
    assert digest(AlignConfig()) == digest(AlignConfig())
    assert digest(AlignConfig()) != digest(AlignConfig(alpha=0.03))
    assert digest("ab", "c") != digest("a", "bc")  # parts are length-prefixed
    with pytest.raises(TypeError):
        digest(object())


def test_force_reruns_a_stage_and_all_after_it():
    assert downstream(()) == frozenset()
    assert downstream(["align"]) == {"align", "mesh", "physics"}
    assert downstream(["mesh", "paste"]) == set(STAGES[2:])
    with pytest.raises(ValueError, match="unknown stage"):
        downstream(["assemble"])


def _fit():
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.5, 0.5, (50, 3))
    dst = Sim3(2.0, np.eye(3), np.array([0.1, 0.2, -3.0])).apply(src)
    return estimate_similarity(src, dst)


def _same(a, b):
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    elif isinstance(a, tuple):
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    else:
        fields = getattr(a, "__dataclass_fields__", None)
        if fields:
            for name in fields:
                _same(getattr(a, name), getattr(b, name))
        elif isinstance(a, trimesh.Trimesh):
            _same(np.asarray(a.vertices), np.asarray(b.vertices))
            _same(np.asarray(a.faces), np.asarray(b.faces))
        else:
            assert a == b and type(a) is type(b), (a, b)


def _values():
    rng = np.random.default_rng(1)
    box = CropBox(x0=3.25, y0=-1.5, size=20.1, resolution=8, image_height=32, image_width=40)
    mesh = trimesh.creation.box()
    mesh.visual.vertex_colors = rng.integers(0, 255, (len(mesh.vertices), 4), dtype=np.uint8)
    ccm = rng.normal(size=(8, 8, 3)).astype(np.float32)
    pred = ObjectPrediction(rng.random((4, 4, 4)) > 0.5, ccm, rng.random((8, 8)) > 0.5, mesh)
    pairs = Correspondences(
        rng.integers(0, 30, (5, 2)), rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), 7, 0.1
    )
    return [
        ObjectCrop(rng.random((8, 8, 3), dtype=np.float32), rng.random((8, 8)) > 0.5, box),
        pred,
        ObjectPrediction(pred.occupancy, pred.ccm, pred.ccm_valid, None),
        (rng.normal(size=(6, 5, 3)).astype(np.float32), rng.random((6, 5)) > 0.5),
        pairs,
        Correspondences(np.zeros((0, 2), int), np.zeros((0, 3)), np.zeros((0, 3)), 0, None),
        _fit(),
        mesh,
        None,
        dataclasses.replace(_fit(), hit_iteration_cap=True),
    ]


@pytest.mark.parametrize("index", range(10))
def test_every_stage_result_round_trips_exactly(index):
    value = _values()[index]
    suffix, data = encode("k1", value)
    key, back = decode(data)
    assert key == "k1" and suffix in (".npz", ".json")
    _same(value, back)
    if isinstance(value, ObjectPrediction) and value.mesh is not None:
        _same(
            np.asarray(value.mesh.visual.vertex_colors), np.asarray(back.mesh.visual.vertex_colors)
        )


def test_failures_round_trip_as_their_message():
    suffix, data = encode("k", ValueError("empty mask: no pixels"))
    assert suffix == ".json"
    key, back = decode(data)
    assert key == "k" and isinstance(back, ValueError) and str(back) == "empty mask: no pixels"


def _keys(n, tag="a"):
    return {s: [f"{s}{k}{tag}" for k in range(n)] for s in STAGES}


def test_cache_loads_what_matches_and_recomputes_the_rest(tmp_path):
    calls = []

    def compute(ks):
        calls.append(list(ks))
        return [(np.full((2, 2, 3), k, np.float32), np.ones((2, 2), bool)) for k in ks]

    StageCache(tmp_path, _keys(3))("paste", compute)
    assert calls == [[0, 1, 2]]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["objects"]["001"]["paste"] == {"key": "paste1a", "file": "object_001/paste.npz"}

    cache = StageCache(tmp_path, _keys(3))
    out = cache("paste", compute)
    assert calls == [[0, 1, 2]] and out[2][0][0, 0, 0] == 2
    assert cache.report["paste"]["cached"] == [0, 1, 2] and cache.report["paste"]["computed"] == []

    keys = _keys(3)
    keys["paste"][1] = "changed"
    (tmp_path / "object_002" / "paste.npz").write_bytes(b"PK\x03\x04 truncated")  # corrupt
    cache = StageCache(tmp_path, keys)
    cache("paste", compute)
    assert calls[-1] == [1, 2] and cache.report["paste"]["cached"] == [0]

    cache = StageCache(tmp_path, _keys(3), force=["correspond"])
    cache("paste", compute)
    cache("correspond", lambda ks: [None] * len(ks))
    assert cache.report["paste"]["computed"] == [1]  # key back to the first run's
    assert cache.report["correspond"]["computed"] == [0, 1, 2]


def test_a_file_holding_another_key_is_a_miss(tmp_path):
    StageCache(tmp_path, _keys(2))("crop", lambda ks: [ValueError("x")] * len(ks))
    other = tmp_path / "object_001" / "crop.json"
    other.write_text(json.dumps({"key": "someone else", "type": "none"}))
    cache = StageCache(tmp_path, _keys(2))
    out = cache("crop", lambda ks: [ValueError("y")] * len(ks))
    assert cache.report["crop"]["computed"] == [1] and str(out[0]) == "x"


def test_removed_objects_and_a_corrupt_manifest(tmp_path):
    StageCache(tmp_path, _keys(3))("crop", lambda ks: [None] * len(ks))
    assert (tmp_path / "object_002").is_dir()
    cache = StageCache(tmp_path, _keys(2))
    cache("crop", lambda ks: [None] * len(ks))
    assert cache.report["crop"]["cached"] == [0, 1]
    assert not (tmp_path / "object_002").exists()
    assert set(json.loads((tmp_path / "manifest.json").read_text())["objects"]) == {"000", "001"}
    (tmp_path / "manifest.json").write_text("{ not json")
    cache = StageCache(tmp_path, _keys(2))
    cache("crop", lambda ks: [None] * len(ks))
    assert cache.report["crop"]["computed"] == [0, 1]


def test_no_folder_keeps_nothing():
    cache = StageCache(None, _keys(2))
    cache("mesh", lambda ks: [None] * len(ks))
    assert cache.report["mesh"]["computed"] == [0, 1]
