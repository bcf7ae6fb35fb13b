"""One interface over the asset sources, with family filters for held-out splits.

A library groups assets by family across sources: the procedural families
(:data:`mirascene.assets.procedural.FAMILIES`, an unbounded supply per family, one asset per seed)
and the pybullet meshes (:func:`mirascene.assets.pybullet.pybullet_assets`). Families with the
same name in both sources (``table``, ``shelf``, ``mug``) are one family, so a held-out category
is held out everywhere::

    train = AssetLibrary(exclude_families=("chair", "duck"))
    val = AssetLibrary(families=("chair", "duck"))

Sampling is hierarchical: a family uniformly, then a source among those that have the family,
then an asset of that source uniformly (a procedural asset with a fresh seed drawn from the
generator).
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Iterable, Mapping

import numpy as np

from mirascene.assets import files, procedural, pybullet
from mirascene.assets.pybullet import AssetRef, load_asset, pybullet_assets
from mirascene.assets.types import Asset

SOURCES: tuple[str, ...] = ("procedural", "pybullet")
"""Sources a library can draw from."""

LICENCES: dict[str, str] = {
    "procedural": procedural.LICENCE,
    "pybullet": pybullet.LICENCE,
    "file": files.FILE_LICENCE,
}
"""Source -> licence text of the assets it yields."""

PROCEDURAL_SEEDS = 1_000_000
"""Procedural seeds drawn by :meth:`AssetLibrary.sample` lie in ``[0, PROCEDURAL_SEEDS)``."""


def known_families() -> frozenset[str]:
    """Every family any source can provide (whether or not pybullet_data is installed)."""
    named = {family for _, family, _ in pybullet.NAMED_OBJECTS}
    return frozenset(procedural.FAMILIES) | named | {pybullet.RANDOM_FAMILY}


class AssetLibrary:
    """Assets of the chosen sources and families, sampled reproducibly.

    Args:
        sources: any of :data:`SOURCES`.
        families: keep only these families (None keeps all).
        exclude_families: drop these families (applied after ``families``).
        seed: seeds the generator :meth:`sample` uses when none is passed.
        margin: canonical normalisation margin of every asset.
        cache_size: loaded pybullet meshes kept in an LRU cache.
        pybullet_dir: a ``pybullet_data`` directory; None finds the installed one.
        family_weights: relative draw weight of named families in :meth:`sample` (the others
            weigh 1); None or empty draws every family equally (the seeded draws of before).

    Raises:
        ValueError: for an unknown source or family name (a typo in a held-out list would
            otherwise leak the family), or when no family is left.
    """

    def __init__(
        self,
        sources: Iterable[str] = SOURCES,
        families: Iterable[str] | None = None,
        exclude_families: Iterable[str] = (),
        seed: int = 0,
        margin: float = 0.02,
        cache_size: int = 256,
        pybullet_dir: str | os.PathLike | None = None,
        family_weights: Mapping[str, float] | None = None,
    ) -> None:
        self.sources = tuple(sources)
        unknown = sorted(set(self.sources) - set(SOURCES))
        if unknown:
            raise ValueError(f"unknown asset sources {unknown}; known: {list(SOURCES)}")
        wanted = None if families is None else set(families)
        excluded = set(exclude_families)
        bad = sorted(((wanted or set()) | excluded) - known_families())
        if bad:
            raise ValueError(f"unknown families {bad}; known: {sorted(known_families())}")
        self.margin = float(margin)
        self.pybullet_missing: str | None = None
        """Why no pybullet assets are listed, when pybullet was asked for and is unavailable."""

        members: dict[str, dict[str, list[AssetRef] | None]] = {}
        if "procedural" in self.sources:
            for fam in procedural.FAMILIES:
                members.setdefault(fam, {})["procedural"] = None
        if "pybullet" in self.sources:
            refs = pybullet_assets(pybullet_dir)
            if not refs:
                self.pybullet_missing = pybullet.pybullet_unavailable_reason(pybullet_dir)
            for ref in refs:
                members.setdefault(ref.family, {}).setdefault("pybullet", []).append(ref)
        keep = {
            fam: by_source
            for fam, by_source in members.items()
            if (wanted is None or fam in wanted) and fam not in excluded
        }
        if not keep:
            why = f" ({self.pybullet_missing})" if self.pybullet_missing else ""
            raise ValueError(f"no asset family left after filtering{why}")
        self._members = keep
        self.families: tuple[str, ...] = tuple(sorted(keep))
        """The families of this library, sorted."""
        weights = dict(family_weights or {})
        stray = sorted(set(weights) - set(self.families))
        if stray:
            raise ValueError(f"family weights for families not in this library: {stray}")
        if not all(w >= 0 and np.isfinite(w) for w in weights.values()):
            raise ValueError(f"family weights must be finite and >= 0, got {weights}")
        self.family_weights: dict[str, float] = {k: float(v) for k, v in sorted(weights.items())}
        """The draw weights given (families not named weigh 1)."""
        p = np.array([self.family_weights.get(f, 1.0) for f in self.families])
        if weights and not p.sum() > 0:
            raise ValueError("family weights leave nothing to draw")
        self._family_p = p / p.sum() if weights else None
        self._refs = {r.name: r for by in keep.values() for r in by.get("pybullet") or ()}
        self._load = functools.lru_cache(maxsize=cache_size)(self._load_uncached)
        self._rng = np.random.default_rng(seed)
        self.unreadable: dict[str, str] = {}
        """Assets skipped by :meth:`sample` because their file could not be read, and why."""

    @property
    def pybullet_refs(self) -> tuple[AssetRef, ...]:
        """The pybullet assets this library can return."""
        return tuple(self._refs.values())

    def sources_of(self, family: str) -> tuple[str, ...]:
        """The sources that provide ``family`` here, sorted."""
        return tuple(sorted(self._members[family]))

    def _load_uncached(self, ref: AssetRef) -> Asset:
        return load_asset(ref, margin=self.margin)

    def _pybullet(self, ref: AssetRef, copy: bool = False) -> Asset:
        """The cached asset, shared by :meth:`sample` (the data engine never moves a mesh, and
        sharing keeps the Embree scene the renderer caches on it) and copied by :meth:`get`
        (callers may edit what they ask for by name)."""
        a = self._load(ref)
        return Asset(a.name, a.family, a.source, a.licence, a.mesh.copy()) if copy else a

    def sample(self, rng: np.random.Generator | None = None) -> Asset:
        """One asset: a family uniformly (or by :attr:`family_weights`), a source of it
        uniformly, then an asset uniformly.
        A mesh file that cannot be read is skipped (recorded in :attr:`unreadable`, with a
        warning) and the draw goes on from the same generator, so the sequence stays seeded.

        Args:
            rng: the generator to draw from; None uses the library's own (seeded by ``seed``).
        """
        g = self._rng if rng is None else rng
        for _ in range(1000):
            if self._family_p is None:
                family = self.families[int(g.integers(len(self.families)))]
            else:
                family = self.families[int(g.choice(len(self.families), p=self._family_p))]
            by_source = self._members[family]
            source = sorted(by_source)[int(g.integers(len(by_source)))]
            if source == "procedural":
                seed = int(g.integers(PROCEDURAL_SEEDS))
                return procedural.make_procedural(family, seed, margin=self.margin)
            refs = by_source[source]
            ref = refs[int(g.integers(len(refs)))]
            if ref.name in self.unreadable:
                continue
            try:
                return self._pybullet(ref)
            except ValueError as err:  # e.g. one of pybullet_data's empty random_urdf meshes
                self.unreadable[ref.name] = str(err)
                warnings.warn(f"skipping asset {ref.name}: {err}", stacklevel=2)
        raise ValueError("no readable asset found in 1000 draws")

    def get(self, name: str) -> Asset:
        """The asset called ``name`` (``procedural/<family>/<seed>`` or a pybullet name).

        Raises:
            KeyError: when the name is malformed or not in this library (e.g. its family is
                excluded).
        """
        parts = name.split("/")
        if len(parts) == 3 and parts[0] == "procedural":
            family, seed = parts[1], parts[2]
            if "procedural" not in self._members.get(family, {}) or not seed.isdigit():
                raise KeyError(f"{name!r} is not a procedural asset of this library")
            return procedural.make_procedural(family, int(seed), margin=self.margin)
        if name in self._refs:
            return self._pybullet(self._refs[name], copy=True)
        raise KeyError(f"no asset {name!r} in this library (families: {', '.join(self.families)})")

    def __repr__(self) -> str:
        return f"AssetLibrary(sources={self.sources}, families={len(self.families)})"


__all__ = ["LICENCES", "PROCEDURAL_SEEDS", "SOURCES", "AssetLibrary", "known_families"]
