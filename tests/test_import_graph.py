"""The project's import graph, read from the source: no module imports itself back through
others, and the packages' arrows point the way DESIGN.md draws them.

The graph is built from each file's module-level imports (class bodies and module-level ``if``
and ``try`` blocks included, ``if TYPE_CHECKING:`` blocks left out): those run when the module is
imported. An import inside a function runs when the function is called; it is deferred on
purpose (torch, for a command that may not need it) and makes no cycle at import time, so the
cycle check leaves it out, while the packages' arrows hold for every import (those for type
annotations included).
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "cell", "robots", "faults", "predictor", "missions", "logs")

BELOW = {
    "missions": {"cell"},
    "cell": {"robots", "faults", "predictor", "logs"},
    "robots": set(),
    "faults": set(),
    "predictor": set(),
    "logs": {"predictor"},
    "common": set(),
}
"""DESIGN.md's arrows: ``missions -> cell -> {robots, faults, predictor, logs}``; every package
may import ``common``, which imports none of them. Beside them, ``logs -> predictor``: a log's LP
export (``logs.export``) writes the UCI LP format that ``predictor.datasets`` reads and writes, and
a run's detection figures (``logs.detection``) use the pure scoring of ``predictor.service.scoring``."""

NEVER = {"predictor": {"pybullet", "pybullet_data", "pybullet_utils", "cell"}}
"""Top-level names a package never imports, at any depth: ``predictor`` sees arrays and stream
names, so it can run beside a real robot."""


def _reachable(package: str) -> set[str]:
    out, todo = set(), [package]
    while todo:
        for q in BELOW[todo.pop()]:
            if q not in out:
                out.add(q)
                todo.append(q)
    return out


ALLOWED = {p: _reachable(p) | {"common", p} for p in BELOW}
"""What each package may import: what lies below it, ``common``, and itself."""


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the project's packages: dotted name -> file."""
    out = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(body: list[ast.stmt], deferred: bool) -> list[ast.Import | ast.ImportFrom]:
    """The import statements of ``body`` that run at import time (and, with ``deferred``, those in
    functions and under ``if TYPE_CHECKING:`` too)."""
    out: list[ast.Import | ast.ImportFrom] = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if deferred:
                out += [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
        elif isinstance(node, ast.If) and _is_type_checking(node.test) and not deferred:
            out += _imports(node.orelse, deferred)
        else:  # class bodies, if, try, with, for, match: their statements run at import time
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.stmt):
                    out += _imports([child], deferred)
                elif isinstance(child, (ast.ExceptHandler, ast.match_case)):
                    out += _imports(child.body, deferred)
    return out


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool) -> list[str]:
    """Dotted names ``node`` imports: for ``from a import b``, ``a.b`` when that may be a module
    and ``a`` for what its ``__init__`` defines (the caller keeps the names that are modules)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        base = importer.split(".") if is_package else importer.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        module = ".".join(base + ([node.module] if node.module else []))
    else:
        module = node.module or ""
    return [module, *(f"{module}.{alias.name}" for alias in node.names)]


def import_graph(deferred: bool = False, root: Path = ROOT) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(project graph, outside names): each module's project modules imported, and the top-level
    names of everything else it imports.

    An edge to ``a.b.c`` also stands for ``a`` and ``a.b`` (importing it runs their ``__init__``),
    except for the importer's own packages, which are being imported already when it runs; a
    ``from a import name`` that names no module depends on ``a`` itself."""
    files = module_files(root)
    graph: dict[str, set[str]] = {}
    outside: dict[str, set[str]] = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_package = path.name == "__init__.py"
        own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 2)}
        edges: set[str] = set()
        others: set[str] = set()
        for node in _imports(tree.body, deferred):
            targets = _targets(node, name, is_package)
            if isinstance(node, ast.ImportFrom):
                module, names = targets[0], targets[1:]
                modules = [n for n in names if n in files]
                if len(modules) < len(names):  # some name is defined by the module's own code
                    modules.append(module)
            else:
                modules = targets
            for target in modules:
                top = target.split(".")[0]
                if top not in PACKAGES:
                    others.add(top)
                    continue
                parts = target.split(".")
                for i in range(1, len(parts) + 1):
                    prefix = ".".join(parts[:i])
                    explicit = i == len(parts)
                    if prefix in files and prefix != name and (explicit or prefix not in own):
                        edges.add(prefix)
        graph[name] = edges
        outside[name] = others
    return graph, outside


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (its nodes, the first repeated at the end), or None."""
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        return list(reversed(exc.args[1]))
    return None


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The modules' graph folded onto their top-level packages (no self-edges)."""
    out: dict[str, set[str]] = {p: set() for p in PACKAGES}
    for src, targets in graph.items():
        a = src.split(".")[0]
        out[a] |= {t.split(".")[0] for t in targets} - {a}
    return out


def test_no_module_imports_itself_back():
    graph, _ = import_graph()
    assert len(graph) > 50, "the graph should hold every module of the project"
    found = cycle(graph)
    assert found is None, "an import cycle: " + " -> ".join(found)


@pytest.mark.parametrize("deferred", [False, True], ids=["module-level", "every-import"])
def test_packages_import_only_what_lies_below_them(deferred):
    graph, outside = import_graph(deferred=deferred)
    against = sorted(f"{src} imports {t}" for src, targets in graph.items() for t in targets
                     if t.split(".")[0] not in ALLOWED[src.split(".")[0]])
    assert not against, "against DESIGN.md's arrows:\n" + "\n".join(against)
    assert cycle(package_graph(graph)) is None
    banned = sorted(f"{src} imports {t}" for src, names in outside.items() for t in names
                    if t in NEVER.get(src.split(".")[0], ()))
    banned += sorted(f"{src} imports {t}" for src, targets in graph.items() for t in targets
                     if t.split(".")[0] in NEVER.get(src.split(".")[0], ()))
    assert not banned, "\n".join(banned)


def test_the_graph_sees_a_cycle_and_an_arrow_against_the_design(tmp_path):
    """The checks themselves: a cycle through a package's ``__init__`` and a relative import,
    and ``faults`` importing a robot, are found; an import inside a function is not a cycle."""
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "predictor" / "service").mkdir()
    (tmp_path / "predictor" / "service" / "__init__.py").write_text("from predictor.maskers import register\n")
    (tmp_path / "predictor" / "maskers.py").write_text("register = 1\nfrom . import service  # noqa\n")
    (tmp_path / "faults" / "scenes.py").write_text("import robots.arm\n")
    (tmp_path / "robots" / "arm.py").write_text("def late():\n    import faults.scenes\n")
    graph, _ = import_graph(root=tmp_path)
    assert set(cycle(graph)) == {"predictor.maskers", "predictor.service"}
    assert graph["faults.scenes"] == {"robots", "robots.arm"} and graph["robots.arm"] == set()
    assert "robots" not in ALLOWED["faults"] and "cell" not in ALLOWED["predictor"]
    assert import_graph(deferred=True, root=tmp_path)[0]["robots.arm"] == {"faults", "faults.scenes"}
