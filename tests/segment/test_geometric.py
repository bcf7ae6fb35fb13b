"""The geometric segmenter on ray-cast scenes (the renderer's instance masks are the
reference), and its connected components against a slow breadth-first search."""

from collections import deque

import numpy as np
import pytest
import trimesh

from mirascene.assets.types import PosedObject
from mirascene.depth import DepthMap
from mirascene.evaluate.matching import match_masks
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render import render
from mirascene.render.environment import ground_plane, level_camera_pose
from mirascene.segment import GeometricConfig, GeometricSegmenter
from mirascene.segment.geometric import border_score, depth_components


def _scene(boxes, size=96, pitch=0.45):
    """Boxes ``(x, y, side)`` standing on a Z-up floor, seen by a level camera at height 1.6:
    ``(image, DepthMap, visible masks)``."""
    w2c = level_camera_pose(1.6, pitch).matrix
    camera = PinholeCamera.from_fov(np.deg2rad(60), size, size)
    objects = []
    for x, y, side in boxes:
        world = np.eye(4)
        world[:3, 3] = (x, y, side / 2)
        objects.append(
            PosedObject(trimesh.creation.box((side,) * 3), Sim3.from_matrix(w2c @ world))
        )
    floor = PosedObject(ground_plane(size=60.0), Sim3.from_matrix(w2c))
    res = render(objects, camera, environment=[floor], amodal=False)
    valid = np.isfinite(res.depth) & (res.depth > 0)
    depth = DepthMap(np.where(valid, res.depth, 0).astype(np.float32), valid, camera, "render")
    image = np.clip(res.rgb * 255, 0, 255).astype(np.uint8)
    return image, depth, res.masks


def test_two_separated_boxes_give_two_masks():
    image, depth, truth = _scene([(-0.9, 4.0, 0.7), (0.8, 4.6, 0.8)])
    assert truth.sum((1, 2)).min() > 150  # both well visible
    seg = GeometricSegmenter()(image, depth)
    assert seg.count == 2 and seg.masks.shape == (2, *image.shape[:2])
    assert not (seg.masks[0] & seg.masks[1]).any()
    m = match_masks(seg.masks, truth)
    assert None not in m.gt_to_pred and min(m.matched_iou) > 0.9
    assert np.all((seg.scores > 0) & (seg.scores <= 1))


@pytest.mark.parametrize("pitch", [0.3, 0.7])
def test_a_plane_alone_gives_no_mask(pitch):
    image, depth, _ = _scene([], pitch=pitch)
    assert depth.valid.mean() > 0.3
    assert GeometricSegmenter()(image, depth).count == 0


def test_a_box_behind_another_is_cut_at_the_depth_jump():
    """Overlapping in the image, far apart in depth: two instances (not the merged blob)."""
    image, depth, truth = _scene([(0.0, 3.2, 0.6), (0.25, 5.5, 1.2)])
    assert truth.sum((1, 2)).min() > 100
    seg = GeometricSegmenter()(image, depth)
    m = match_masks(seg.masks, truth)
    assert None not in m.gt_to_pred and min(m.matched_iou) > 0.85


def test_small_fragments_are_dropped():
    image, depth, truth = _scene([(-0.9, 4.0, 0.7), (1.5, 9.0, 0.12)])
    small = int(truth[1].sum())
    assert 0 < small < 20
    seg = GeometricSegmenter(GeometricConfig(min_pixels=small + 1, min_area=1e-6))(image, depth)
    assert seg.count == 1 and match_masks(seg.masks, truth[:1]).matched_iou[0] > 0.9


def _bfs_components(depth, fg, jump):
    """Slow reference: breadth-first search over 4-neighbours with the same joining rule."""
    h, w = depth.shape
    labels = np.full((h, w), -1)
    n = 0
    for i in range(h):
        for j in range(w):
            if not fg[i, j] or labels[i, j] >= 0:
                continue
            labels[i, j], queue = n, deque([(i, j)])
            while queue:
                a, b = queue.popleft()
                for c, d in ((a + 1, b), (a - 1, b), (a, b + 1), (a, b - 1)):
                    if 0 <= c < h and 0 <= d < w and fg[c, d] and labels[c, d] < 0:
                        da, db = depth[a, b], depth[c, d]
                        if abs(da - db) <= jump * min(da, db):
                            labels[c, d] = n
                            queue.append((c, d))
            n += 1
    return labels, n


def test_components_match_a_breadth_first_search():
    rng = np.random.default_rng(5)
    depth = rng.choice([2.0, 2.05, 3.0, 5.0], size=(23, 31)) * rng.uniform(0.99, 1.01, (23, 31))
    fg = rng.random((23, 31)) > 0.25
    labels, n = depth_components(depth, fg, 0.04)
    ref, n_ref = _bfs_components(depth, fg, 0.04)
    assert n == n_ref
    assert ((labels >= 0) == fg).all()
    pairs = {(a, b) for a, b in zip(labels[fg], ref[fg])}  # a bijection between the labelings
    assert len(pairs) == n == len({a for a, _ in pairs}) == len({b for _, b in pairs})


def test_border_score():
    masks = np.zeros((2, 10, 10), bool)
    masks[0, 3:6, 3:6] = True  # inside: no boundary pixel on the frame
    masks[1, 0:4, 0:4] = True  # corner: boundary pixels rows/cols 0 and 3 -> 7 of 7 + 6 ...
    boundary = masks[1] & ~np.pad(
        masks[1, 1:-1, 1:-1]
        & masks[1, :-2, 1:-1]
        & masks[1, 2:, 1:-1]
        & masks[1, 1:-1, :-2]
        & masks[1, 1:-1, 2:],
        1,
    )
    on_frame = boundary[0].sum() + boundary[:, 0].sum() - boundary[0, 0]
    expected = 1 - on_frame / boundary.sum()
    assert border_score(masks) == pytest.approx([1.0, expected])
