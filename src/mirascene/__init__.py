"""mirascene: single-image compositional 3D scene reconstruction through pixel-aligned
Canonical Coordinate Maps (Mira-Scene).

The root package holds the version and :func:`lazy_exports`, which every package's
``__init__`` uses (PEP 562): a package's public names are imported on first use, so that
importing one light submodule (a config, a type) does not import the package's heavy ones
(torch, trimesh, scipy); ``mira-scene --help`` builds every command's options from config
dataclasses and so imports those modules only (tests/test_imports.py)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping


def lazy_exports(
    package: str, exports: Mapping[str, tuple[str, ...]]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package`` whose public names live in its
    submodules: ``exports`` maps a submodule's name to the names it provides.

    A name is imported from ``package.<submodule>`` the first time it is read and then stored
    in the package, so later reads are plain attribute reads. An unknown name raises
    ``AttributeError`` as a module would. No name may equal a submodule's name (importing
    the submodule binds that name to the module).
    """
    owner = {name: module for module, names in exports.items() for name in names}
    clash = sorted(set(owner) & set(exports))
    if clash:  # importing the submodule would rebind the name to the module
        raise ValueError(f"{package}: exported names equal to submodule names: {clash}")

    def __getattr__(name: str) -> object:
        module = owner.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(owner) | set(vars(sys.modules[package])))

    return __getattr__, __dir__, sorted(owner)


__version__ = "0.1.0"
