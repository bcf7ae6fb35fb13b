"""The stage cache under a trained-model predictor: a rerun into the same cache with another
depth or another checkpoint recomputes what that input reaches and gives what a run without a
cache gives; nothing stale is loaded."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from test_predictor_seeds import write_checkpoint

from mirascene.depth import DepthMap, make_camera
from mirascene.reconstruction.pipeline import ReconstructionConfig, Reconstructor, SceneInput
from mirascene.reconstruction.predict import load_predictor
from mirascene.reconstruction.stages import STAGES, stage_keys

H, W = 48, 64
CONFIG = ReconstructionConfig(ccm_resolution=32)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """``a`` and ``b``: the same config, other weights."""
    root = tmp_path_factory.mktemp("ckpts")
    return {"a": write_checkpoint(root / "a", 1, 2), "b": write_checkpoint(root / "b", 3, 2)}


def _depth(far: float, tilt: float) -> DepthMap:
    """A plane seen at a slant: ``far`` metres on the left, ``far + tilt`` on the right."""
    d = (far + np.linspace(0.0, tilt, W, dtype=np.float32))[None].repeat(H, 0)
    d[:, :2] = 0.0  # a strip without depth
    return DepthMap(d, d > 0, make_camera(W, H, fov_deg=60), "test")


def _scene(depth: DepthMap) -> SceneInput:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    masks = np.zeros((2, H, W), bool)
    masks[0, 8:30, 6:28] = True
    masks[1, 20:44, 34:60] = True
    return SceneInput(image, masks, depth)


def _computed(rec) -> dict:
    return {s: rec.stages[s]["computed"] for s in STAGES}


def _same(x, y) -> None:
    """Two reconstructions agree on everything they hand on."""
    np.testing.assert_array_equal(x.ccms, y.ccms)
    np.testing.assert_array_equal(x.ccm_valid, y.ccm_valid)
    assert len(x.objects) == len(y.objects)
    for a, b in zip(x.objects, y.objects):
        assert (a.status, a.message, a.correspondences) == (b.status, b.message, b.correspondences)
        np.testing.assert_allclose(a.fit.transform.matrix, b.fit.transform.matrix, atol=1e-9)
        np.testing.assert_array_equal(a.fit.inliers, b.fit.inliers)
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)


def test_the_depth_reaches_the_keys_of_correspond_and_after():
    near, far = _scene(_depth(1.5, 0.6)), _scene(_depth(2.5, 0.6))
    a, b = stage_keys(near, CONFIG, "fp"), stage_keys(far, CONFIG, "fp")
    assert a["crop"] == b["crop"]  # the crop reads the image and the masks only
    for stage in ("correspond", "align", "mesh"):
        assert all(x != y for x, y in zip(a[stage], b[stage])), stage
    assert stage_keys(_scene(_depth(1.5, 0.6)), CONFIG, "fp") == a  # and nothing else varies


def test_a_changed_depth_is_recomputed_not_loaded(checkpoints, tmp_path):
    predictor = load_predictor(checkpoints["a"], seed=2, device="cpu")
    cached = Reconstructor(predictor, CONFIG, cache_dir=tmp_path / "stages")
    first = cached(_scene(_depth(1.5, 0.6)))
    assert _computed(first) == {s: [0, 1] for s in STAGES}
    assert _computed(cached(_scene(_depth(1.5, 0.6)))) == {s: [] for s in STAGES}

    # farther and less slanted: another shape of the points, not only another scale
    scene = _scene(_depth(2.5, 0.2))
    second = cached(scene)
    for stage in ("correspond", "align", "mesh"):
        assert second.stages[stage]["computed"] == [0, 1], stage
    assert second.stages["crop"]["computed"] == []
    _same(second, Reconstructor(predictor, CONFIG)(scene))  # as a run without a cache
    for a, b in zip(first.objects, second.objects):  # and the poses did move
        moved = np.abs(a.fit.transform.matrix - b.fit.transform.matrix).max()
        assert moved > 1e-3, a.index


def test_another_checkpoint_into_the_same_cache_predicts_again(checkpoints, tmp_path):
    scene = _scene(_depth(1.5, 0.6))
    a = load_predictor(checkpoints["a"], seed=2, device="cpu")
    b = load_predictor(checkpoints["b"], seed=2, device="cpu")
    first = Reconstructor(a, CONFIG, cache_dir=tmp_path / "stages")(scene)
    second = Reconstructor(b, CONFIG, cache_dir=tmp_path / "stages")(scene)
    assert second.stages["crop"]["computed"] == []
    for stage in STAGES[1:]:
        assert second.stages[stage]["computed"] == [0, 1], stage
    _same(second, Reconstructor(b, CONFIG)(scene))
    assert np.abs(first.ccms - second.ccms).max() > 1e-3
    # the same weights from another folder are the same predictor: everything loads
    shutil.copytree(checkpoints["a"], tmp_path / "copy")
    copy = load_predictor(tmp_path / "copy", seed=2, device="cpu")
    third = Reconstructor(copy, CONFIG, cache_dir=tmp_path / "stages2")
    third(scene)
    assert _computed(Reconstructor(a, CONFIG, cache_dir=tmp_path / "stages2")(scene)) == {
        s: [] for s in STAGES
    }
