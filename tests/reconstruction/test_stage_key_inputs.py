"""Each stage's cache key covers the inputs that stage reads itself, not only through the keys
of the stages before it (the contract of :mod:`mirascene.reconstruction.stages`): a predictor
whose prediction ignores the depth may one day key ``predict`` without it, and a ``correspond``,
``mesh`` or ``physics`` result computed from the old depth must still miss.

The reference is the pipeline's code read by hand: ``predict`` (the model crops the point map),
``correspond`` (the PCM), ``mesh`` (vertex colours are occlusion-tested against the depth) and
``physics`` (the floor) read ``scene.depth``; ``crop``, ``paste`` and ``align`` do not.
"""

import numpy as np
import pytest

import mirascene.reconstruction.stages as stages
from mirascene.depth import DepthMap, make_camera
from mirascene.reconstruction.pipeline import ReconstructionConfig, SceneInput

H, W = 32, 40
READS_DEPTH = {"predict", "correspond", "mesh", "physics"}


def _scene(far: float) -> SceneInput:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    masks = np.zeros((2, H, W), bool)
    masks[0, 4:16, 4:18], masks[1, 14:30, 20:38] = True, True
    d = (far + np.linspace(0.0, 0.4, W, dtype=np.float32))[None].repeat(H, 0)
    return SceneInput(image, masks, DepthMap(d, d > 0, make_camera(W, H, fov_deg=60), "t"))


def _own_parts(scene, config, monkeypatch) -> dict[str, list[str]]:
    """Per stage, a digest of the parts of each of its key's ``digest`` calls with the keys of
    other stages blanked out: what the stage's key takes from its own inputs."""
    calls, real = [], stages.digest
    monkeypatch.setattr(stages, "digest", lambda *parts: calls.append(parts) or real(*parts))
    keys = stages.stage_keys(scene, config, "fingerprint")
    monkeypatch.setattr(stages, "digest", real)
    upstream = {k for ks in keys.values() for k in ks}

    def blank(part):
        if isinstance(part, str) and part in upstream:
            return "<key>"
        if isinstance(part, (list, tuple)):
            return [blank(p) for p in part]
        return part

    own: dict[str, list[str]] = {}
    for parts in calls:
        if parts and isinstance(parts[0], str) and parts[0] in stages.STAGES:
            own.setdefault(parts[0], []).append(real(*map(blank, parts)))
    assert set(own) == set(stages.STAGES)  # every stage's key was seen
    return own


@pytest.mark.parametrize("solver", ["ransac", "joint"])
def test_every_stage_that_reads_the_depth_keys_it_itself(monkeypatch, solver):
    config = ReconstructionConfig(ccm_resolution=16, solver=solver)
    near = _own_parts(_scene(1.5), config, monkeypatch)
    far = _own_parts(_scene(2.5), config, monkeypatch)
    for stage in stages.STAGES:
        changed = [a != b for a, b in zip(near[stage], far[stage])]
        if stage in READS_DEPTH:
            assert all(changed), f"{stage}'s own key parts ignore the depth"
        else:  # keyed on the depth only through earlier stages: no needless recomputation
            assert not any(changed), f"{stage}'s own key parts change with the depth"
