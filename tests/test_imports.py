"""The module graph of ``src/mirascene``: no import cycle (every import, the ones inside
functions too) and the layering (lower layers never import higher ones).

The same check from a shell: ``pytest tests/test_imports.py``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "mirascene"

LAYERS = (
    ("mirascene.geometry",),
    ("mirascene.config", "mirascene.formats"),
    ("mirascene.vis",),
    ("mirascene.assets",),
    ("mirascene.render",),
    ("mirascene.data", "mirascene.depth"),
    ("mirascene.segment", "mirascene.physics"),
    ("mirascene.evaluate",),
    ("mirascene.model",),
    ("mirascene.train",),
    ("mirascene.reconstruction",),
    ("mirascene.demos",),
    ("mirascene.cli",),
)
"""The packages from the bottom of the data flow to the top: a module may import its own
package, its layer's other packages only where listed in :data:`SIDEWAYS`, and any lower layer;
never a higher one."""

SIDEWAYS = {("mirascene.formats", "mirascene.config"), ("mirascene.depth", "mirascene.data")}
"""Imports between packages of one layer that are allowed (the other direction is not)."""


def module_files(src: Path = SRC) -> dict[str, Path]:
    """Dotted module name -> file of every module under ``src/mirascene``."""
    mods = {}
    for path in sorted((src / PACKAGE).rglob("*.py")):
        parts = path.relative_to(src).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def imported_names(module: str, path: Path) -> set[str]:
    """Every dotted name ``module`` imports anywhere in its file (module level, in functions,
    under ``if``/``try``), relative imports resolved; ``from a import b`` yields ``a`` and
    ``a.b``. Imports under ``if TYPE_CHECKING:`` count too: a cycle through them is still a
    layering fault."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project modules it imports (a name resolves to its longest module prefix;
    a module's own parent packages are not edges: importing ``a.b`` runs ``a`` first anyway)."""
    graph = {}
    for module, path in mods.items():
        deps = set()
        for name in imported_names(module, path):
            while name and name not in mods:
                name = name.rpartition(".")[0]
            if name and name != module and not module.startswith(name + "."):
                deps.add(name)
        graph[module] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[a, b, ..., a]``, or ``None`` (iterative depth-first
    search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, ()))))
    return None


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph(module_files())


def test_the_checker_sees_the_package_and_every_kind_of_import(graph):
    assert len(graph) > 50 and "mirascene.cli.app" in graph
    # an import inside a function, and a module-level one
    assert "mirascene.demos.alignment" in graph["mirascene.cli.align_demo"]
    assert "mirascene.model.checkpoint" in graph["mirascene.model.vae"]


def test_find_cycle_reports_a_cycle_and_passes_a_dag():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": {"x"}}) == ["x", "x"]


def test_imported_names_resolves_relative_and_lazy_imports(tmp_path):
    pkg = tmp_path / PACKAGE / "sub"
    pkg.mkdir(parents=True)
    (tmp_path / PACKAGE / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "m.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import n\n"
        "from ..top import thing\n"
        "if TYPE_CHECKING:\n    import mirascene.hidden\n"
        "def f():\n    import mirascene.lazy\n"
    )
    names = imported_names("mirascene.sub.m", pkg / "m.py")
    expected = {"mirascene.sub.n", "mirascene.top.thing", "mirascene.lazy", "mirascene.hidden"}
    assert expected <= names


def test_no_import_cycle_between_modules(graph):
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def layer_of(module: str) -> tuple[int, str]:
    """``(layer index, package)`` of a module of :data:`LAYERS`."""
    for i, packages in enumerate(LAYERS):
        for package in packages:
            if module == package or module.startswith(package + "."):
                return i, package
    raise KeyError(module)


def test_every_module_has_a_layer(graph):
    missing = []
    for module in graph:
        if module == PACKAGE:
            continue
        try:
            layer_of(module)
        except KeyError:
            missing.append(module)
    assert not missing, f"modules outside every layer of LAYERS: {missing}"


def test_the_top_level_holds_only_packages_and_the_config_base():
    top = sorted(p.name for p in (SRC / PACKAGE).glob("*.py"))
    assert top == ["__init__.py", "config.py"]


def test_geometry_imports_nothing_of_the_project_but_itself(graph):
    bad = {
        (m, d)
        for m, deps in graph.items()
        if m.startswith("mirascene.geometry")
        for d in deps
        if not d.startswith("mirascene.geometry")
    }
    assert not bad, f"geometry imports other layers: {sorted(bad)}"


def test_lower_layers_never_import_higher_ones(graph):
    bad = []
    for module, deps in graph.items():
        if module == PACKAGE:
            continue
        low, low_pkg = layer_of(module)
        for dep in deps:
            high, high_pkg = layer_of(dep)
            if high > low or (
                high == low and low_pkg != high_pkg and (low_pkg, high_pkg) not in SIDEWAYS
            ):
                bad.append(f"{module} -> {dep}")
    assert not bad, "imports up the layers:\n" + "\n".join(sorted(bad))


def test_the_layer_check_catches_an_upward_import():
    graph = {"mirascene.model.vae": {"mirascene.train.loop"}, "mirascene.train.loop": set()}
    with pytest.raises(
        AssertionError, match=re.escape("mirascene.model.vae -> mirascene.train.loop")
    ):
        test_lower_layers_never_import_higher_ones(graph)


PACKAGES_WITH_EXPORTS = sorted(
    m for m, p in module_files().items() if p.name == "__init__.py" and m.count(".") == 1
)


@pytest.mark.parametrize("package", PACKAGES_WITH_EXPORTS)
def test_every_public_name_resolves_to_its_submodules_object(package):
    import importlib

    pkg = importlib.import_module(package)
    for name in getattr(pkg, "__all__", ()):
        value = getattr(pkg, name)
        owner = importlib.import_module(value.__module__) if hasattr(value, "__module__") else None
        # a class or function is the very object its defining module holds
        if owner is not None and callable(value) and owner.__name__.startswith(package):
            assert getattr(owner, value.__name__) is value, f"{package}.{name}"
        assert name in dir(pkg)


def test_lazy_exports_reject_unknown_names_and_names_of_submodules():
    from mirascene import lazy_exports

    getattr_, _, all_ = lazy_exports("mirascene.geometry", {"align": ("residuals",)})
    assert all_ == ["residuals"]
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        getattr_("nothing")
    from mirascene.geometry.align import residuals

    assert getattr_("residuals") is residuals
    with pytest.raises(ValueError, match="submodule names"):
        lazy_exports("mirascene.evaluate", {"robust_icp": ("robust_icp",)})


def test_the_help_imports_no_model_or_mesh_library():
    """``mira-scene --help`` and every command's parser are built without torch, trimesh,
    scipy or open3d (their options come from config modules that import none of them)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from mirascene.cli.app import build_parser\n"
        "parser = build_parser()\n"
        "for sub in parser._subparsers._group_actions[0].choices.values():\n"
        "    sub.format_help()\n"
        "heavy = ('torch', 'trimesh', 'scipy', 'open3d', 'transformers')\n"
        "print(' '.join(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"the parser imported {out.stdout.strip()}"
