"""What every layer's configs share: field checks, the preset names, field docstrings.

Each layer owns its configs (``mirascene.geometry.config``, ``mirascene.data.config``,
``mirascene.model.config``, ``mirascene.train.config``, ...). Each field carries a docstring
(the string literal below it); :func:`field_docs` reads them so that the command line is built
from the same text. Presets are plain functions returning a config: ``paper`` holds the paper's
numbers, ``tiny`` keeps every mechanism at sizes that run on two CPU cores.

:class:`Shard` (``--shard i/n``) splits a list of work items over independent processes: item
``j`` belongs to shard ``j mod n``; every item is processed from its own seed, so the union of
the shards' outputs is the same as one unsharded run, whatever scheduler starts them.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
from dataclasses import dataclass
from functools import cache


def require(config: object, name: str, ok: bool, what: str) -> None:
    """Raise a ValueError naming the config field when a check fails (NaN fails every check)."""
    if not ok:
        value = getattr(config, name)
        raise ValueError(f"{type(config).__name__}.{name} {what}, got {value!r}")


PRESETS = ("paper", "tiny")


def check_preset(name: str) -> None:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")


MAX_SEED = 2**63 - 1
"""Largest seed accepted anywhere (``--seed``): seeds are integers in ``[0, 2**63 - 1]``."""
MAX_SAMPLING_STEPS = 1000
"""Most Euler steps a flow sampler may be asked for (``--steps``; the shipped model uses 25)."""


def check_int_range(value: object, low: int, high: int, what: str) -> int:
    """``value`` when it is an integer (not a bool) in ``[low, high]``, else a one-line
    ``ValueError`` naming ``what`` (e.g. ``--seed``) and the range."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{what} must be an integer in [{low}, {high}], got {value!r}")
    return value


def check_seed(seed: object, what: str = "seed") -> int:
    """``seed`` when it is an integer in ``[0, MAX_SEED]``, else a ``ValueError`` naming
    ``what``."""
    if isinstance(seed, int) and not isinstance(seed, bool) and seed > MAX_SEED:
        raise ValueError(f"{what} must be an integer in [0, 2**63 - 1], got {seed}")
    return check_int_range(seed, 0, MAX_SEED, what)


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring of every field of dataclass ``cls`` (the string literal after the field),
    read from its source; a field without one maps to ``""``."""
    docs = {f.name: "" for f in dataclasses.fields(cls)}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return docs
    body = tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.replace("``", "").split())
    return docs


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` (0-based)."""

    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if not (self.count >= 1 and 0 <= self.index < self.count):
            raise ValueError(f"shard must be i/n with 0 <= i < n, got {self.index}/{self.count}")

    @staticmethod
    def parse(text: str) -> Shard:
        """``"i/n"`` -> ``Shard(i, n)``; a clear ``ValueError`` otherwise."""
        try:
            i, n = (int(p) for p in text.split("/"))
        except ValueError:
            raise ValueError(f"shard must look like i/n (e.g. 0/4), got {text!r}") from None
        return Shard(i, n)

    def items(self, total: int) -> range:
        """The item numbers of this shard among ``range(total)``."""
        return range(self.index, total, self.count)

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"
