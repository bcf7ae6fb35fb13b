"""The geometry layer's configs: correspondence filters and the robust alignment, with presets.

``paper`` holds the paper's numbers (Appendix, Table "Robust alignment hyperparameters"),
``tiny`` the same mechanisms at sizes that run on two CPU cores. Each field's docstring is its
``--help`` text (:func:`mirascene.config.field_docs`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CorrespondenceConfig:
    """How the pairs ``C(u) <-> P(u)`` of one object are selected (paper, Appendix
    "Valid correspondence extraction" and "Depth-edge filtering")."""

    tau_origin: float = 0.02
    """Drop CCM values with ``||C(u)|| <= tau_origin`` (near-origin, low-confidence predictions)."""
    edge_radius: int = 3
    """Radius ``r`` of the ``(2r+1)^2`` window of the relative depth range."""
    tau_edge: float = 0.05
    """Pixels whose relative depth range ``(d_max - d_min) / (|d_mean| + eps)`` exceeds this are
    depth edges."""
    edge_dilation: int = 1
    """Radius (pixels, square) by which the depth-edge mask is dilated; 0 keeps it as is."""
    max_edge_removal: float = 0.7
    """If the edge filter would remove more than this fraction of an object's valid pixels, it is
    relaxed (threshold doubled, then quadrupled) and finally disabled."""
    edge_relax_factors: tuple[float, ...] = (2.0, 4.0)
    """Multipliers of ``tau_edge`` tried in turn when the filter removes too much."""

    def __post_init__(self) -> None:
        _require(self, "tau_origin", self.tau_origin >= 0, "must be >= 0")
        _require(self, "edge_radius", self.edge_radius >= 0, "must be >= 0")
        _require(self, "tau_edge", self.tau_edge > 0, "must be > 0")
        _require(self, "edge_dilation", self.edge_dilation >= 0, "must be >= 0")
        _require(self, "max_edge_removal", 0 <= self.max_edge_removal <= 1, "must be in [0, 1]")
        _require(
            self, "edge_relax_factors", all(f > 0 for f in self.edge_relax_factors), "must be > 0"
        )


@dataclass(frozen=True)
class AlignConfig:
    """Robust similarity alignment (paper, Appendix "Robust Geometric Alignment")."""

    max_points: int = 3000
    """``N_max``: correspondences are uniformly subsampled to at most this many for RANSAC."""
    sample_size: int = 6
    """``m``: correspondences per minimal RANSAC sample."""
    alpha: float = 0.02
    """Adaptive inlier threshold ``delta = alpha * ||max(P) - min(P)||`` over the camera points."""
    success_probability: float = 0.99
    """Early stopping: stop once ``ceil(log(1 - p) / log(1 - w^m))`` hypotheses were scored."""
    max_iterations: int = 20000
    """Hard limit on RANSAC's minimal samples (the paper gives none). A run stops at the
    early-stop bound ``ceil(log(1 - p) / log(1 - w^m))`` of its best inlier ratio ``w`` so far;
    the limit binds only where that asks for more, below ``w = 0.248`` (``m = 6``,
    ``p = 0.99``; the former limit of 1000 bound below 0.41), and the fit then reports
    ``hit_iteration_cap``. Chosen for cost: most samples are rejected unfitted by the edge
    test (:mod:`mirascene.geometry.ransac`), so on the 10-object scene benchmark
    (``benchmarks/scene.py``, bar 100 ms), whose noisy objects all reach the limit, it costs
    about what 1000 hypotheses, all fitted and scored, did."""
    batch_size: int = 125
    """Hypotheses generated and scored together in the first vectorised step; the next step
    takes all that the early-stop bound still asks for (scoring runs in cache-sized blocks)."""
    refinements: int = 5
    """``L``: inlier refit rounds after RANSAC, stopped early once the inlier count stops
    growing."""
    min_inliers: int = 10
    """``n_min``: a fit with fewer inliers is reported as ``insufficient``."""
    irls_iterations: int = 30
    """Maximum IRLS (Huber) reweighting rounds."""
    irls_tolerance: float = 1e-7
    """IRLS stops when the relative change of the Huber cost falls below this."""
    seed: int = 0
    """Random seed of the RANSAC sampler (runs are deterministic for a seed)."""

    def __post_init__(self) -> None:
        _require(self, "sample_size", self.sample_size >= 3, "must be >= 3 (a Sim(3) needs 3)")
        _require(self, "max_points", self.max_points >= self.sample_size, "must be >= sample_size")
        _require(self, "alpha", 0 < self.alpha < float("inf"), "must be a positive number")
        _require(self, "success_probability", 0 < self.success_probability < 1, "must be in (0, 1)")
        _require(self, "max_iterations", self.max_iterations >= 1, "must be >= 1")
        _require(self, "batch_size", self.batch_size >= 1, "must be >= 1")
        _require(self, "refinements", self.refinements >= 0, "must be >= 0")
        _require(self, "min_inliers", self.min_inliers >= 0, "must be >= 0")
        _require(self, "irls_iterations", self.irls_iterations >= 1, "must be >= 1")
        _require(self, "irls_tolerance", self.irls_tolerance >= 0, "must be >= 0")


def _require(config: object, name: str, ok: bool, what: str) -> None:
    """Raise a ValueError naming the config field when a check fails (NaN fails every check)."""
    if not ok:
        value = getattr(config, name)
        raise ValueError(f"{type(config).__name__}.{name} {what}, got {value!r}")


def align_preset(name: str = "paper") -> AlignConfig:
    """``paper`` and ``tiny`` share the paper's alignment numbers: alignment is cheap."""
    _check_preset(name)
    return AlignConfig()


def correspondence_preset(name: str = "paper") -> CorrespondenceConfig:
    _check_preset(name)
    return CorrespondenceConfig()


_PRESETS = ("paper", "tiny")


def _check_preset(name: str) -> None:
    if name not in _PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(_PRESETS)}")
