"""The alignment demo: synthetic objects, paper-like correspondences, every solver side by side.

Until the end-to-end pipeline lands, ``mira-scene demo`` runs this: for each trial a random box
object, a random Sim(3), correspondences with the paper's long-tailed error profile and gross
outliers; each solver recovers the pose and is scored against the truth. A second part builds
scenes whose objects share one up direction and compares the per-object solver with the joint
shared-up solver. The same trial runners feed ``benchmarks/align.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from mirascene.demos.synthetic import (
    SyntheticCorrespondences,
    random_pose,
    synthesize_correspondences,
)
from mirascene.evaluate.metrics import PoseError, pose_error
from mirascene.geometry.align import estimate_similarity
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.joint import estimate_joint_similarity
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import Sim3, SimilarityFit
from mirascene.vis.tables import markdown_table

Solver = Callable[[np.ndarray, np.ndarray], "SimilarityFit | Sim3"]


@dataclass(frozen=True)
class TrialResult:
    """One solver on one object of one trial."""

    method: str
    trial: int
    error: PoseError
    seconds: float
    inlier_ratio: float
    """Fraction of pairs within the solver's threshold (NaN when the solver has none)."""


def default_solvers(config: AlignConfig | None = None) -> dict[str, Solver]:
    """The project's three solvers with a shared config."""
    cfg = config or AlignConfig()

    def make(method: str) -> Solver:
        return lambda src, dst: estimate_similarity(src, dst, method, config=cfg)  # type: ignore[arg-type]

    return {m: make(m) for m in ("umeyama", "ransac", "irls")}


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """``(8 B, 3)`` corners of ``(B, 2, 3)`` boxes."""
    idx = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
    return np.stack([boxes[:, idx[:, k], k] for k in range(3)], axis=-1).reshape(-1, 3)


def _timed(solver: Solver, src: np.ndarray, dst: np.ndarray) -> tuple[Sim3, float, float]:
    t0 = time.perf_counter()
    out = solver(src, dst)
    dt = time.perf_counter() - t0
    if isinstance(out, SimilarityFit):
        return out.transform, dt, out.inlier_ratio
    return out, dt, float("nan")


def make_object_cases(
    trials: int, points: int, outlier_ratio: float, noise: str | float, seed: int
) -> list[SyntheticCorrespondences]:
    """The synthetic single-object cases of a run, seeded per trial."""
    return [
        synthesize_correspondences(np.random.default_rng([seed, k]), points, outlier_ratio, noise)
        for k in range(trials)
    ]


def single_object_trials(
    cases: Sequence[SyntheticCorrespondences], solvers: Mapping[str, Solver]
) -> list[TrialResult]:
    """Every solver on every case; errors against each case's ground truth."""
    out = []
    for k, case in enumerate(cases):
        corners = box_corners(case.boxes)
        for name, solver in solvers.items():
            est, dt, ratio = _timed(solver, case.src, case.dst)
            out.append(TrialResult(name, k, pose_error(est, case.pose, corners), dt, ratio))
    return out


def shared_up_trials(
    trials: int,
    objects: int,
    points: int,
    outlier_ratio: float,
    noise: str | float,
    seed: int,
    config: AlignConfig | None = None,
) -> list[TrialResult]:
    """Scenes of ``objects`` objects sharing one up direction: per-object RANSAC against the
    joint shared-up solver (which starts from the same RANSAC fits; its time includes them)."""
    cfg = config or AlignConfig()
    out = []
    for k in range(trials):
        rng = np.random.default_rng([seed, 10_000 + k])
        up = random_rotation(rng)
        cases = [
            synthesize_correspondences(
                rng, points, outlier_ratio, noise, pose=random_pose(rng, up=up)
            )
            for _ in range(objects)
        ]
        t0 = time.perf_counter()
        fits = [estimate_similarity(c.src, c.dst, "ransac", config=cfg) for c in cases]
        t_ind = time.perf_counter() - t0
        joint = estimate_joint_similarity(
            [c.src for c in cases], [c.dst for c in cases], initial=fits, config=cfg
        )
        t_joint = time.perf_counter() - t0
        for c, f, j in zip(cases, fits, joint.fits):
            corners = box_corners(c.boxes)
            out.append(
                TrialResult(
                    "ransac (per object)",
                    k,
                    pose_error(f.transform, c.pose, corners),
                    t_ind / objects,
                    f.inlier_ratio,
                )
            )
            out.append(
                TrialResult(
                    "joint shared-up (incl. RANSAC init)",
                    k,
                    pose_error(j.transform, c.pose, corners),
                    t_joint / objects,
                    j.inlier_ratio,
                )
            )
    return out


def summarize(results: Sequence[TrialResult]) -> list[dict]:
    """Median of every error, the time and the inlier ratio, per method (first-seen order)."""
    rows = []
    for method in dict.fromkeys(r.method for r in results):
        rs = [r for r in results if r.method == method]
        err = {k: float(np.median([asdict(r.error)[k] for r in rs])) for k in asdict(rs[0].error)}
        rows.append(
            {
                "method": method,
                "n": len(rs),
                **err,
                "mean_box_iou": float(np.mean([r.error.box_iou for r in rs])),
                "median_ms": 1e3 * float(np.median([r.seconds for r in rs])),
                "inlier_ratio": float(np.median([r.inlier_ratio for r in rs])),
            }
        )
    return rows


COLUMNS = (
    ("method", "method", "{}"),
    ("rotation_deg", "rot err (deg)", "{:.3f}"),
    ("scale_rel", "scale err", "{:.2%}"),
    ("translation_rel", "trans err (diag)", "{:.4f}"),
    ("mean_box_iou", "box 3D-IoU", "{:.4f}"),
    ("inlier_ratio", "inliers", "{:.3f}"),
    ("median_ms", "time (ms)", "{:.2f}"),
)


def format_table(rows: Sequence[Mapping], columns=COLUMNS) -> str:
    """A Markdown table of summary rows (medians, mean 3D-IoU)."""
    return markdown_table(rows, columns)


def run_alignment_demo(
    trials: int = 20,
    points: int = 3000,
    outlier_ratio: float = 0.3,
    noise: str | float = "paper",
    objects: int = 6,
    seed: int = 0,
    config: AlignConfig | None = None,
) -> dict:
    """Run both parts of the demo and return their summary rows."""
    cases = make_object_cases(trials, points, outlier_ratio, noise, seed)
    single = summarize(single_object_trials(cases, default_solvers(config)))
    joint = summarize(
        shared_up_trials(
            max(trials // 4, 1), objects, max(points // 10, 50), outlier_ratio, noise, seed, config
        )
    )
    return {"single_object": single, "shared_up": joint}


__all__ = [
    "COLUMNS",
    "TrialResult",
    "box_corners",
    "default_solvers",
    "format_table",
    "make_object_cases",
    "run_alignment_demo",
    "shared_up_trials",
    "single_object_trials",
    "summarize",
]
