"""Scale-and-shift alignment of relative depth (monocular models) to a metric reference."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScaleShift:
    """``aligned = scale * pred + shift``, fitted on ``pixels`` pairs with this ``rmse``."""

    scale: float
    shift: float
    rmse: float
    pixels: int

    def apply(self, pred: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(pred) + self.shift


def fit_scale_shift(
    pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None, trim: float = 0.0
) -> ScaleShift:
    """Least squares ``argmin_{a, b} sum_i (a p_i + b - d_i)^2`` over finite pixels in ``mask``
    (closed form: ``a = cov(p, d) / var(p)``, ``b = mean(d) - a mean(p)``, as MiDaS aligns
    relative depth). With ``trim > 0`` the fit is repeated once without the ``trim`` fraction of
    largest residuals.

    Raises:
        ValueError: different shapes, fewer than two usable pixels, or a constant prediction.
    """
    p, d = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    if p.shape != d.shape:
        raise ValueError(f"prediction {p.shape} and target {d.shape} differ in shape")
    ok = np.isfinite(p) & np.isfinite(d)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    p, d = p[ok], d[ok]
    if len(p) < 2 or np.ptp(p) == 0:
        raise ValueError("scale-and-shift alignment needs two or more distinct depth values")
    a, b = _fit(p, d)
    if trim > 0:
        r = np.abs(a * p + b - d)
        keep = r <= np.quantile(r, 1.0 - trim)
        if keep.sum() >= 2 and np.ptp(p[keep]) > 0:
            p, d = p[keep], d[keep]
            a, b = _fit(p, d)
    rmse = float(np.sqrt(np.mean((a * p + b - d) ** 2)))
    return ScaleShift(float(a), float(b), rmse, len(p))


def _fit(p: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    mp, md = p.mean(), d.mean()
    a = float(((p - mp) * (d - md)).sum() / ((p - mp) ** 2).sum())
    return a, float(md - a * mp)


__all__ = ["ScaleShift", "fit_scale_shift"]
