"""The weights-free segmenter: objects standing on a floor or a table, from depth alone.

    points P (H, W, 3) of the depth map (the PCM), depth d (H, W)
      -> supporting plane   n . x + o = 0, robust fit (:func:`mirascene.geometry.plane.fit_plane`)
                            on all valid points, inliers at |n . x + o| < plane_threshold * med(d)
      -> height             h(u) = n . P(u) + o (> 0 on the camera's side, above the floor)
      -> core / fringe      core(u) = h(u) > core_height * d(u), fringe(u) = h(u) > fringe_height
                            * d(u) (core within fringe)
      -> components         4-connected components of the fringe pixels, neighbours u ~ v joined
                            when |d(u) - d(v)| <= depth_jump * min(d(u), d(v))
      -> merge          a fragment smaller than merge_area times a neighbouring component, across
                        a boundary whose smallest relative depth jump is < merge_jump, joins it
                        (a face seen at a grazing angle: the top of a box)
      -> filter             keep a component with >= max(min_area * H * W, min_pixels) core
                            pixels and at most max_area * H * W pixels
      -> refine             add the holes a mask encloses that are off the plane or have no depth

Scores: the fraction of a mask's boundary pixels that are not on the image border (1 for an
object seen whole; lower for one cut by the frame, whose mask is partial).

Limits (by construction):

- Objects that touch in the image at similar depth (side by side on the floor, one leaning on
  another) merge into one instance: nothing in depth separates them.
- Thin parts (a lamp's stem, chair legs) may break off at a depth jump or fall under the core
  height and be lost or become fragments (dropped under ``min_area``).
- Parts of an object within ``fringe_height * d`` of the plane (its very base) are not in its mask.
- Anything that is not the dominant plane counts as an object: a second large plane (a wall) is
  only dropped when larger than ``max_area`` of the image.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mirascene.depth import DepthMap
from mirascene.geometry.plane import fit_plane
from mirascene.segment.config import GeometricConfig
from mirascene.segment.types import Segmentation


class GeometricSegmenter:
    """``GeometricSegmenter(config)(image, depth) -> Segmentation`` (module docstring)."""

    method = "geometric"

    def __init__(self, config: GeometricConfig | None = None) -> None:
        self.config = config or GeometricConfig()

    def fingerprint(self) -> str:
        from dataclasses import asdict

        return f"geometric:{sorted(asdict(self.config).items())}"

    def __call__(self, image: np.ndarray, depth: DepthMap) -> Segmentation:
        cfg = self.config
        h, w = depth.depth.shape
        d = np.asarray(depth.depth, dtype=np.float64)
        valid = np.asarray(depth.valid, bool) & np.isfinite(d) & (d > 0)
        if not valid.any():
            return Segmentation.empty(h, w, self.method)
        height = support_height(np.asarray(depth.pcm, np.float64), d, valid, cfg)
        rel = np.where(valid, height / np.where(valid, d, 1.0), -np.inf)
        core, fringe = rel > cfg.core_height, rel > cfg.fringe_height
        labels, count = depth_components(d, fringe, cfg.depth_jump)
        if count == 0:
            return Segmentation.empty(h, w, self.method)
        labels, count = merge_fragments(labels, count, d, cfg.merge_area, cfg.merge_jump)
        idx = labels[fringe]
        area = np.bincount(idx, minlength=count)
        core_area = np.bincount(labels[core], minlength=count)
        min_core = max(cfg.min_area * h * w, cfg.min_pixels)
        keep = np.flatnonzero((core_area >= min_core) & (area <= cfg.max_area * h * w))
        masks = [labels == k for k in keep]
        if cfg.fill_holes:
            masks = _fill_holes(masks, valid, rel > cfg.fringe_height)
        if not masks:
            return Segmentation.empty(h, w, self.method)
        masks = np.stack(masks)
        scores = border_score(masks)
        order = np.lexsort((-masks.sum((1, 2)), -scores))  # by score, then by area
        return Segmentation(masks[order], scores[order], self.method)


def support_height(
    points: np.ndarray, depth: np.ndarray, valid: np.ndarray, config: GeometricConfig
) -> np.ndarray:
    """``(H, W)`` signed height ``n . P(u) + o`` of every pixel above the supporting plane, the
    robust plane of the valid points of ``points (H, W, 3)`` (positive on the camera's side);
    ``+inf`` everywhere valid when no plane can be fitted (then every pixel is off the plane)."""
    threshold = config.plane_threshold * float(np.median(depth[valid]))
    fit = fit_plane(points[valid], threshold, iterations=config.plane_iterations, seed=config.seed)
    if not fit.ok:
        return np.where(valid, np.inf, 0.0)
    return np.where(valid, fit.signed_distance(points), 0.0)


def depth_components(
    depth: np.ndarray, foreground: np.ndarray, jump: float
) -> tuple[np.ndarray, int]:
    """Connected components of the ``foreground (H, W)`` pixels, 4-neighbours ``u, v`` joined
    when ``|d(u) - d(v)| <= jump * min(d(u), d(v))``.

    Returns ``(labels, count)``: ``labels (H, W)`` int in ``[0, count)`` on the foreground, -1
    elsewhere.
    """
    h, w = depth.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols = [], []
    for a, b in (
        (np.s_[:, :-1], np.s_[:, 1:]),  # right neighbour
        (np.s_[:-1, :], np.s_[1:, :]),  # lower neighbour
    ):
        da, db = depth[a], depth[b]
        join = foreground[a] & foreground[b] & (np.abs(da - db) <= jump * np.minimum(da, db))
        rows.append(index[a][join])
        cols.append(index[b][join])
    fg = index[foreground]
    rows.append(fg)  # self loops: every foreground pixel is a node of its own component
    cols.append(fg)
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(h * w, h * w))
    _, comp = connected_components(graph, directed=False)
    labels = np.full(h * w, -1, np.int64)
    _, labels[fg] = np.unique(comp[fg], return_inverse=True)  # renumber 0 .. count-1
    labels = labels.reshape(h, w)
    return labels, int(labels.max()) + 1 if fg.size else 0


def merge_fragments(
    labels: np.ndarray, count: int, depth: np.ndarray, area_ratio: float, jump: float
) -> tuple[np.ndarray, int]:
    """``(labels, count)`` with every component ``c`` (smallest first) merged into its largest
    4-adjacent component ``n`` when ``|c| < area_ratio |n|`` and the smallest relative depth
    jump ``|d(u) - d(v)| / min(d(u), d(v))`` over their shared boundary is below ``jump``;
    labels renumbered ``0 .. count-1``."""
    pairs = []
    for a, b in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):
        la, lb = labels[a], labels[b]
        edge = (la >= 0) & (lb >= 0) & (la != lb)
        da, db = depth[a][edge], depth[b][edge]
        rel = np.abs(da - db) / np.minimum(da, db)
        lo, hi = np.minimum(la[edge], lb[edge]), np.maximum(la[edge], lb[edge])
        pairs.append(np.stack([lo, hi, rel], 1)[rel < jump])
    close = np.concatenate(pairs) if pairs else np.zeros((0, 3))
    if not len(close):
        return labels, count
    neighbours: dict[int, set[int]] = {}
    for lo, hi in {(int(x), int(y)) for x, y, _ in close}:
        neighbours.setdefault(lo, set()).add(hi)
        neighbours.setdefault(hi, set()).add(lo)
    area = np.bincount(labels[labels >= 0], minlength=count).astype(np.int64)
    parent = np.arange(count)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    for c in np.argsort(area, kind="stable"):
        c = root(int(c))
        roots = {root(n) for n in neighbours.get(int(c), ())} - {c}
        if not roots:
            continue
        n = max(roots, key=lambda r: area[r])
        if area[c] < area_ratio * area[n]:
            parent[c] = n
            area[n] += area[c]
            for m in neighbours.pop(int(c), ()):
                neighbours.setdefault(n, set()).add(m)
    roots = np.array([root(i) for i in range(count)])
    _, new = np.unique(roots, return_inverse=True)
    out = np.where(labels >= 0, new[np.maximum(labels, 0)], -1)
    return out, int(new.max()) + 1


def border_score(masks: np.ndarray) -> np.ndarray:
    """``(K,)`` fraction of each mask's boundary pixels (mask pixels with a 4-neighbour outside
    it) that do not lie on the image border; 0 for an empty mask."""
    masks = np.asarray(masks, bool)
    inner = np.zeros_like(masks)
    inner[:, 1:-1, 1:-1] = (
        masks[:, 1:-1, 1:-1]
        & masks[:, :-2, 1:-1]
        & masks[:, 2:, 1:-1]
        & masks[:, 1:-1, :-2]
        & masks[:, 1:-1, 2:]
    )
    boundary = masks & ~inner
    frame = np.zeros(masks.shape[1:], bool)
    frame[[0, -1], :] = frame[:, [0, -1]] = True
    total = boundary.sum((1, 2))
    on_frame = (boundary & frame).sum((1, 2))
    return np.where(total > 0, 1.0 - on_frame / np.maximum(total, 1), 0.0)


def _fill_holes(masks: list, valid: np.ndarray, off_plane: np.ndarray) -> list:
    """Each mask with its enclosed holes added where they have no depth or lie off the plane,
    never taking pixels of another mask."""
    taken = np.zeros(valid.shape, bool)
    for m in masks:
        taken |= m
    fillable = (~valid | off_plane) & ~taken
    return [m | (ndimage.binary_fill_holes(m) & fillable) for m in masks]


__all__ = [
    "GeometricSegmenter",
    "border_score",
    "depth_components",
    "merge_fragments",
    "support_height",
]
