"""The narutojax package has no import cycles, module-level and function-level imports alike.

The graph is read from the source with ``ast`` (nothing is imported): one node per module of the
package (``narutojax/a/b.py`` -> ``narutojax.a.b``, ``narutojax/a/__init__.py`` -> ``narutojax.a``)
and one edge per import statement anywhere in a module (top level, inside functions, classes,
``try`` or ``if`` blocks; a deferred import still runs, it only runs later), relative imports
resolved against the importing module's package.

What counts as an edge, and so what a cycle is:

- ``import narutojax.a.b`` and ``from narutojax.a import b`` (``b`` a submodule) are edges to the
  submodule ``narutojax.a.b``; ``from narutojax.a import name`` (``name`` not a submodule) is an
  edge to the package ``narutojax.a`` (its ``__init__``); a name the top-level package serves
  lazily (``narutojax._LAZY``, PEP 562) is an edge to the module it comes from.
- The parent packages that Python imports implicitly before a submodule are NOT edges: importing
  ``narutojax.a.b`` first runs ``narutojax/a/__init__.py`` to the end, then ``b``; that order is
  fixed and cannot deadlock. So a package ``__init__`` importing its own submodules is fine, and is
  a cycle only when the submodule (directly or through others) imports the package back
  explicitly, which is the case where ``b`` runs against a half-initialised ``narutojax.a``.
- Imports of modules outside the package are not nodes.

A real cycle is then a cycle of explicit imports between modules of the package: two modules that
each need the other, which is a layering fault even when function-level imports make it work at
run time (``cli`` <-> ``commands``, ``bench`` <-> ``planning.bench`` were such cases).
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "narutojax"
ROOT = Path(__file__).resolve().parent.parent


def package_modules(root: Path = ROOT, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted module name -> source file, for every module of ``package`` under ``root``."""
    modules = {}
    for path in sorted((root / package).rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def is_package(name: str, modules: dict[str, Path]) -> bool:
    """Whether module ``name`` is a package (its source is an ``__init__.py``)."""
    return modules[name].name == "__init__.py"


def lazy_names(modules: dict[str, Path], package: str = PACKAGE) -> dict[str, str]:
    """Public name -> module of the top-level package's lazy (PEP 562) ``_LAZY`` table, if any."""
    tree = ast.parse(modules[package].read_text())
    for node in tree.body:
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == "_LAZY" for t in targets):
                return {name: target[0] for name, target in ast.literal_eval(node.value).items()}
    return {}


def resolve_from(module: str, node: ast.ImportFrom, modules: dict[str, Path]) -> str | None:
    """The absolute module named by a ``from X import ...`` in ``module`` (relative levels resolved)."""
    if not node.level:
        return node.module
    base = module.split(".") if is_package(module, modules) else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str, modules: dict[str, Path], lazy: dict[str, str]) -> set[str]:
    """The package modules ``module`` imports explicitly, anywhere in its source (see the module docstring)."""
    tree = ast.parse(modules[module].read_text(), filename=str(modules[module]))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            source = resolve_from(module, node, modules)
            if source is None:
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                if sub in modules:
                    out.add(sub)
                elif source == PACKAGE and alias.name in lazy:
                    out.add(lazy[alias.name])
                else:
                    out.add(source)
    return {name for name in out if name in modules and name != module}


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the package modules it imports explicitly."""
    modules = package_modules(root)
    lazy = lazy_names(modules)
    return {name: imports_of(name, modules, lazy) for name in modules}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (depth-first search, three colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_graph_sees_function_level_relative_and_lazy_imports():
    graph = import_graph()
    assert "narutojax.commands" in graph["narutojax.cli"]  # inside build_parser and main
    assert "narutojax.planning.goal_search" in graph["narutojax.planning.paper_planner"]  # from .goal_search import
    assert "narutojax.config" in graph["narutojax.loop"]  # from narutojax.config import Config
    assert "narutojax.planning.bench" in graph["narutojax.bench"]  # from narutojax.planning import bench (a submodule)
    assert "narutojax.runner" not in graph["narutojax"]  # importlib in __getattr__ is not an import statement


def test_cycle_finder_and_resolution_rules(tmp_path):
    pkg = tmp_path / PACKAGE
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text('_LAZY = {"run": ("narutojax.b", "run")}\n')
    (pkg / "a.py").write_text("def f():\n    from . import b\n")
    (pkg / "b.py").write_text("from narutojax.sub import thing\n")
    (pkg / "sub" / "__init__.py").write_text("from .leaf import thing\n")
    (pkg / "sub" / "leaf.py").write_text("import os\nthing = 1\n")
    (pkg / "c.py").write_text("from narutojax import run\n")
    graph = import_graph(tmp_path)
    assert graph["narutojax.a"] == {"narutojax.b"}
    assert graph["narutojax.b"] == {"narutojax.sub"}  # a name, not a submodule: the package
    assert graph["narutojax.sub"] == {"narutojax.sub.leaf"}
    assert graph["narutojax.sub.leaf"] == set()  # no implicit edge to the parent package
    assert graph["narutojax.c"] == {"narutojax.b"}  # lazy name -> its module
    assert find_cycle(graph) is None
    (pkg / "sub" / "leaf.py").write_text("thing = 1\n\ndef g():\n    from .. import a\n")  # leaf -> a -> b -> sub -> leaf
    cycle = find_cycle(import_graph(tmp_path))
    assert cycle is not None and cycle[0] == cycle[-1]
    assert set(cycle) == {"narutojax.a", "narutojax.b", "narutojax.sub", "narutojax.sub.leaf"}
