"""mirascene: single-image compositional 3D scene reconstruction through pixel-aligned
Canonical Coordinate Maps (Mira-Scene)."""

__version__ = "0.1.0"
