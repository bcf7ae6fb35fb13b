"""The Hungarian matching of predicted to ground-truth masks against a brute-force search over
every assignment, on hand-made masks (a swapped order, one extra prediction)."""

import itertools

import numpy as np
import pytest

from mirascene.evaluate.matching import MATCH_IOU, mask_iou_matrix, match_masks


def _rect(h, w, r0, r1, c0, c1):
    m = np.zeros((h, w), bool)
    m[r0:r1, c0:c1] = True
    return m


def _brute_force(iou, threshold):
    """Slow reference: every injective assignment of the smaller side into the larger one, the
    one of largest summed IoU (first found on ties), pairs below ``threshold`` then dropped."""
    p, g = iou.shape
    best, best_sum = None, -1.0
    if p >= g:
        for perm in itertools.permutations(range(p), g):
            s = sum(iou[perm[j], j] for j in range(g))
            if s > best_sum + 1e-12:
                best, best_sum = {j: perm[j] for j in range(g)}, s
    else:
        for perm in itertools.permutations(range(g), p):
            s = sum(iou[i, perm[i]] for i in range(p))
            if s > best_sum + 1e-12:
                best, best_sum = {perm[i]: i for i in range(p)}, s
    return tuple(best[j] if j in best and iou[best[j], j] >= threshold else None for j in range(g))


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.fixture
def case():
    """Three GT rectangles; predictions: the GT shapes a little off, in the order 2, 0, 1, and
    one extra prediction elsewhere."""
    h, w = 40, 60
    gt = np.stack(
        [_rect(h, w, 2, 12, 2, 20), _rect(h, w, 15, 30, 5, 15), _rect(h, w, 5, 35, 30, 45)]
    )
    pred = np.stack(
        [
            _rect(h, w, 6, 35, 31, 46),  # GT 2, shifted
            _rect(h, w, 2, 13, 3, 20),  # GT 0
            _rect(h, w, 16, 30, 5, 16),  # GT 1
            _rect(h, w, 30, 38, 50, 58),  # touches nothing: a false positive
        ]
    )
    return pred, gt


def test_iou_matrix_is_the_pairwise_iou(case):
    pred, gt = case
    iou = mask_iou_matrix(pred, gt)
    ref = np.array([[_iou(a, b) for b in gt] for a in pred])
    assert iou.shape == (4, 3) and np.allclose(iou, ref)
    assert mask_iou_matrix(np.zeros((1, 4, 4), bool), np.zeros((1, 4, 4), bool))[0, 0] == 0.0


def test_swapped_order_and_an_extra_prediction(case):
    pred, gt = case
    m = match_masks(pred, gt)
    iou = mask_iou_matrix(pred, gt)
    assert m.gt_to_pred == _brute_force(iou, MATCH_IOU) == (1, 2, 0)
    assert m.false_positives == (3,)
    assert m.matched_iou == pytest.approx(
        [_iou(pred[1], gt[0]), _iou(pred[2], gt[1]), _iou(pred[0], gt[2])]
    )
    doc = m.to_dict()
    assert doc["gt_to_pred"] == [1, 2, 0] and doc["false_positives"] == [3]


def test_a_missing_prediction_leaves_its_gt_unmatched(case):
    pred, gt = case
    m = match_masks(pred[[0, 3]], gt)  # GT 0 and 1 have no prediction any more
    assert m.gt_to_pred == (None, None, 0) and m.false_positives == (1,)


def test_no_prediction_at_all(case):
    _, gt = case
    m = match_masks(np.zeros((0, *gt.shape[1:]), bool), gt)
    assert m.gt_to_pred == (None, None, None) and m.false_positives == ()
    assert m.iou.shape == (0, 3) and m.matched_iou == ()
    assert match_masks(gt, np.zeros((0, *gt.shape[1:]), bool)).false_positives == (0, 1, 2)


def test_threshold_drops_weak_pairs(case):
    pred, gt = case
    iou = mask_iou_matrix(pred, gt)
    weakest = min(iou[1, 0], iou[2, 1], iou[0, 2])
    m = match_masks(pred, gt, threshold=weakest + 1e-9)
    assert None in m.gt_to_pred and len(m.false_positives) == 2
    assert m.gt_to_pred == _brute_force(iou, weakest + 1e-9)


def _random_boxes(rng, n, h=24, w=24):
    out = []
    for _ in range(n):
        r, c = np.sort(rng.integers(0, h, 2)), np.sort(rng.integers(0, w, 2))
        out.append(_rect(h, w, r[0], r[1] + 4, c[0], c[1] + 4))
    return np.stack(out)


def _total(iou, assignment):
    return sum(iou[q, j] for j, q in enumerate(assignment) if q is not None)


def test_random_overlapping_masks_agree_with_brute_force():
    """Overlapping random boxes (several plausible pairs per object): the summed IoU of the
    assignment equals the brute-force optimum, one-to-one."""
    rng = np.random.default_rng(11)
    for trial in range(30):
        pred = _random_boxes(rng, rng.integers(1, 6))
        gt = _random_boxes(rng, rng.integers(1, 6))
        iou = mask_iou_matrix(pred, gt)
        m = match_masks(pred, gt, threshold=0.0)
        ref = _brute_force(iou, 0.0)
        assert _total(iou, m.gt_to_pred) == pytest.approx(_total(iou, ref)), trial
        used = [q for q in m.gt_to_pred if q is not None]
        assert len(used) == len(set(used))


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="mask matching"):
        match_masks(np.zeros((1, 4, 4), bool), np.zeros((1, 4, 5), bool))
