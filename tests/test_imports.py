"""The module graph of ``src/mirascene``: no import cycle (every import, the ones inside
functions too) and the layering (lower layers never import higher ones).

The same check from a shell: ``pytest tests/test_imports.py``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "mirascene"

GEOMETRY_MAY_IMPORT_TODAY = {"mirascene.config": "AlignConfig, CorrespondenceConfig"}
"""What ``mirascene.geometry`` imports today beyond its own modules and ``mirascene.types``:
the alignment configs, which issue 17's layout change moves to the geometry layer. Delete an
entry once geometry no longer needs it; nothing may be added."""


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
    assert len(graph) > 50 and "mirascene.cli" in graph
    # an import inside a function, and a module-level one
    assert "mirascene.alignment_demo" in graph["mirascene.commands.align_demo"]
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


def _imports_under(graph, package: str) -> dict[str, set[str]]:
    return {m: deps for m, deps in graph.items() if m == package or m.startswith(package + ".")}


def test_geometry_imports_only_geometry_and_types(graph):
    allowed = {"mirascene.types", *GEOMETRY_MAY_IMPORT_TODAY}
    bad = {
        (m, d)
        for m, deps in _imports_under(graph, "mirascene.geometry").items()
        for d in deps
        if d not in allowed and not d.startswith("mirascene.geometry")
    }
    assert not bad, f"geometry imports higher layers: {sorted(bad)}"


@pytest.mark.parametrize(
    "low, high",
    [
        ("mirascene.model", "mirascene.train"),
        ("mirascene.model", "mirascene.predict"),
        ("mirascene.model", "mirascene.commands"),
        ("mirascene.model", "mirascene.cli"),
        ("mirascene.predict", "mirascene.train"),
        ("mirascene.train", "mirascene.commands"),
        ("mirascene.train", "mirascene.cli"),
    ],
)
def test_lower_layers_never_import_higher_ones(graph, low, high):
    bad = {
        (m, d)
        for m, deps in _imports_under(graph, low).items()
        for d in deps
        if d == high or d.startswith(high + ".")
    }
    assert not bad, f"{low} imports {high}: {sorted(bad)}"
