"""Occlusion buckets: the paper's boundaries, and bucket means against a plain loop over the
objects (failed objects at their worst-case values, objects without a rate left out)."""

from __future__ import annotations

import math

import numpy as np

from mirascene.evaluate.occlusion import BUCKETS, bucket_of, summarize_by_occlusion, with_occlusion
from mirascene.evaluate.protocol import METRICS, ObjectResult, SceneResult


def test_bucket_boundaries():
    assert [bucket_of(x) for x in (0.0, 0.1999, 0.2, 0.6, 0.6001, 1.0)] == [
        "< 0.2",
        "< 0.2",
        "0.2-0.6",
        "0.2-0.6",
        "> 0.6",
        "> 0.6",
    ]
    assert bucket_of(float("nan")) is None


def _object(rng, k, placed=True):
    values = {m: float(rng.uniform(0, 1)) for m in METRICS}
    if not placed:
        values |= {"fscore": 0.0, "cd": 2.0}
    return ObjectResult(index=k, name=f"object_{k:03d}", placed=placed, **values)


def test_bucket_means_against_a_loop():
    rng = np.random.default_rng(0)
    rates = [[0.05, 0.3, 0.9], [0.2, 0.61, float("nan")]]
    scenes = []
    for j, rs in enumerate(rates):
        objs = tuple(_object(rng, k, placed=(j, k) != (1, 1)) for k in range(len(rs)))
        scenes.append(with_occlusion(SceneResult(f"s{j}", j, objs), rs))
    scenes.append(SceneResult("s2", 2, (_object(rng, 0),)))  # a case without occlusion.json
    scenes.append(SceneResult("broken", 3, error="unreadable"))
    got = {b.bucket: b for b in summarize_by_occlusion(scenes, METRICS)}
    assert list(got) == list(BUCKETS)
    for bucket in BUCKETS:
        members = [
            o
            for s in scenes[:2]
            for o in s.objects
            if not math.isnan(o.occlusion) and bucket_of(o.occlusion) == bucket
        ]
        assert got[bucket].objects == len(members)
        assert got[bucket].placed == sum(o.placed for o in members)
        for m in METRICS:
            assert got[bucket].means[m] == sum(getattr(o, m) for o in members) / len(members)
    assert (got["> 0.6"].objects, got["> 0.6"].placed) == (2, 1)  # 0.9 and the failed 0.61
    assert summarize_by_occlusion(scenes[2:], METRICS) == ()
