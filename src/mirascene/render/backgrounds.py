"""Backgrounds: what a pixel shows when its ray hits nothing.

A :class:`Background` is a small frozen description (kind, colours, seed, scale) that draws an
``(H, W, 3)`` image on demand, so a dataset record can store it and redraw it exactly:

- ``plain``: one colour;
- ``gradient``: ``colors[0]`` at the top row centre to ``colors[1]`` at the bottom, linear in
  the row coordinate ``y = (i + 0.5) / H``;
- ``noise``: fractal value noise (Perlin, "An image synthesizer", SIGGRAPH 1985, with a value
  lattice instead of gradients): seeded uniform values on a square lattice of cell size
  ``scale`` (a fraction of the image width; values hashed from the seed and the lattice
  point), quintic-smoothstep interpolated, three octaves of halving size and amplitude,
  normalised by the amplitude sum, contrast-stretched x2 about 0.5 and clipped to ``[0, 1]``,
  and used to mix the two colours;
- ``checker``: squares of side ``scale`` (fraction of the width) alternating the two colours.

Lattice coordinates are in units of the image width, so a background looks the same at every
resolution (up to sampling).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["Background", "BackgroundKind"]

BackgroundKind = Literal["plain", "gradient", "noise", "checker"]
Color = tuple[float, float, float]

_OCTAVES = 3
_CONTRAST = 2.0


def _color(c: Sequence[float] | np.ndarray) -> Color:
    a = np.asarray(c, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all((a >= 0) & (a <= 1)):
        raise ValueError(f"a colour is three numbers in [0, 1], got {c!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


def _fade(t: np.ndarray) -> np.ndarray:
    """Quintic smoothstep ``6t^5 - 15t^4 + 10t^3`` (C2 at the lattice points)."""
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def _lattice(seed: int, octave: int, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """Uniform ``[0, 1)`` value at integer lattice points: a splitmix64 hash of
    ``(seed, octave, ix, iy)``, so the lattice does not depend on the image size."""
    base = (int(seed) * 0x9E3779B97F4A7C15 + int(octave) * 0xBF58476D1CE4E5B9) % 2**64
    h = ix.astype(np.uint64) * np.uint64(0x94D049BB133111EB)  # arrays wrap modulo 2^64
    h += iy.astype(np.uint64) * np.uint64(0xD6E8FEB86659FD93)
    h += np.uint64(base)
    h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    h = h ^ (h >> np.uint64(31))
    return (h >> np.uint64(11)).astype(np.float64) / float(2**53)


def _value_noise(seed: int, octave: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Value noise at lattice coordinates ``x (W,)``, ``y (H,)`` (both >= 0) -> ``(H, W)``."""
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = _fade(x - x0)[None, :], _fade(y - y0)[:, None]
    gx, gy = np.meshgrid(np.arange(x0.max() + 2), np.arange(y0.max() + 2))
    lattice = _lattice(seed, octave, gx, gy)
    a = lattice[np.ix_(y0, x0)]
    b = lattice[np.ix_(y0, x0 + 1)]
    c = lattice[np.ix_(y0 + 1, x0)]
    d = lattice[np.ix_(y0 + 1, x0 + 1)]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


@dataclass(frozen=True)
class Background:
    """A procedural background; build with :meth:`plain`, :meth:`gradient`, :meth:`noise`,
    :meth:`checker` or :meth:`random`, draw with :meth:`image`."""

    kind: BackgroundKind
    colors: tuple[Color, ...]
    """One colour (plain) or two (the others), RGB in ``[0, 1]``."""
    seed: int = 0
    """Seed of the noise lattice (noise only)."""
    scale: float = 0.1
    """Lattice cell / checker square size as a fraction of the image width."""

    def __post_init__(self) -> None:
        if self.kind not in ("plain", "gradient", "noise", "checker"):
            raise ValueError(f"unknown background kind {self.kind!r}")
        colors = tuple(_color(c) for c in self.colors)
        if len(colors) != (1 if self.kind == "plain" else 2):
            raise ValueError(f"a {self.kind} background takes {len(colors)} colours")
        object.__setattr__(self, "colors", colors)
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be a positive number, got {self.scale}")

    @staticmethod
    def plain(color: Sequence[float]) -> Background:
        return Background("plain", (_color(color),))

    @staticmethod
    def gradient(top: Sequence[float], bottom: Sequence[float]) -> Background:
        return Background("gradient", (_color(top), _color(bottom)))

    @staticmethod
    def noise(
        seed: int,
        scale: float = 0.1,
        colors: tuple[Sequence[float], Sequence[float]] | None = None,
    ) -> Background:
        """Value noise; without ``colors`` two colours are drawn from ``seed``."""
        if colors is None:
            colors = tuple(np.random.default_rng([int(seed), 1]).random((2, 3)))
        return Background("noise", tuple(_color(c) for c in colors), int(seed), float(scale))

    @staticmethod
    def checker(a: Sequence[float], b: Sequence[float], scale: float = 0.1) -> Background:
        return Background("checker", (_color(a), _color(b)), 0, float(scale))

    @staticmethod
    def random(rng: np.random.Generator) -> Background:
        """A random kind (uniform) with uniform random colours, seed and scale in [0.03, 0.3]."""
        kind = ("plain", "gradient", "noise", "checker")[int(rng.integers(4))]
        colors = tuple(tuple(float(x) for x in c) for c in rng.random((2, 3)))
        seed = int(rng.integers(2**31))
        scale = float(np.exp(rng.uniform(np.log(0.03), np.log(0.3))))
        return Background(kind, colors[:1] if kind == "plain" else colors, seed, scale)

    def image(self, height: int, width: int) -> np.ndarray:
        """``(H, W, 3)`` float32 in ``[0, 1]``, deterministic in the fields and the size."""
        if height < 1 or width < 1:
            raise ValueError(f"image size must be >= 1, got {height} x {width}")
        first = np.asarray(self.colors[0])
        if self.kind == "plain":
            return np.broadcast_to(first, (height, width, 3)).astype(np.float32)
        second = np.asarray(self.colors[1])
        x = (np.arange(width) + 0.5) / width
        y = (np.arange(height) + 0.5) / width  # width units: square cells
        if self.kind == "gradient":
            mix = np.broadcast_to(((np.arange(height) + 0.5) / height)[:, None], (height, width))
        elif self.kind == "checker":
            cx, cy = np.floor(x / self.scale).astype(np.int64), np.floor(y / self.scale)
            mix = ((cy.astype(np.int64)[:, None] + cx[None, :]) % 2).astype(np.float64)
        else:
            mix, amp = np.zeros((height, width)), 1.0
            for octave in range(_OCTAVES):
                cell = self.scale / 2**octave
                mix += amp * _value_noise(self.seed, octave, x / cell, y / cell)
                amp /= 2
            total = 2.0 - 2.0 ** (1 - _OCTAVES)  # sum of the amplitudes
            mix = np.clip(0.5 + _CONTRAST * (mix / total - 0.5), 0.0, 1.0)
        out = first * (1 - mix[..., None]) + second * mix[..., None]
        return out.astype(np.float32)
