"""The house's layering, read from the source (imports inside functions included), as `house.py` reads it.

- no import circle between the project's modules (a package's ``__init__`` importing its own children is not
  one: that is how a package re-exports);
- no module of harness/, methods/ or problems/ imports another module's private (underscore) name;
- the engine knows nothing of the studies or of the command line: no module of gear_harness outside
  ``gear_harness.studies`` and ``gear_harness.cli`` imports them (the package's ``__init__``, the public API on
  top, and ``__main__`` may);
- the hashing below core imports no module of the project;
- the README's Layout names every module of harness/.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parent.parent


def _modules() -> dict[str, Path]:
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    found: dict[str, Path] = {}
    for package, folder in sorted(dirs.items(), key=lambda item: -len(item[0])):
        for path in (ROOT / folder).rglob("*.py"):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts if p != "__init__"]
            found.setdefault(".".join([package, *parts]), path)
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, str | None, int]]:
    """(module imported, name imported from it or None, line) for every import of a project module in ``path``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names if a.name in MODULES]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                if f"{module}.{alias.name}" in MODULES:
                    out.append((f"{module}.{alias.name}", None, node.lineno))
                elif module in MODULES:
                    out.append((module, alias.name, node.lineno))
    return out


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for name, path in MODULES.items():
        for target, _, _ in _imports(name, path):
            if target == name or (path.name == "__init__.py" and target.startswith(name + ".")):
                continue
            if path.name != "__init__.py" and target == name.rpartition(".")[0]:
                continue  # `from . import x` names the sibling x, recorded above
            graph[name].add(target)
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on, stack, out = set(), [], []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def test_the_graph_is_read():
    graph = _graph()
    assert "gear_harness.core" in graph and "gear_harness.studies.paper" in graph
    assert "gear_harness.core" in graph["gear_harness.registry"]
    assert "gear_harness.hashing" in graph["gear_harness.core"]


def test_the_circle_finder_finds_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    assert _circles(_graph()) == []


def test_no_module_imports_another_modules_private_names():
    private = [f"{path.relative_to(ROOT)}:{line} imports {target}.{imported}"
               for name, path in MODULES.items() for target, imported, line in _imports(name, path)
               if imported and imported.startswith("_") and not imported.startswith("__") and target != name]
    assert private == []


@pytest.mark.parametrize("wing", ["gear_harness.studies", "gear_harness.cli"])
def test_the_engine_does_not_import_the_wings(wing):
    def inside(module: str, package: str) -> bool:
        return module == package or module.startswith(package + ".")

    top = {"gear_harness", "gear_harness.__main__"}  # the public API and `python -m gear_harness`, above all
    engine = [name for name in MODULES if name not in top and not inside(name, "gear_harness.studies")
              and not inside(name, "gear_harness.cli")]
    offending = sorted(f"{name} imports {target}" for name in engine for target, _, _ in _imports(name, MODULES[name])
                       if inside(target, wing))
    assert offending == []


def test_hashing_imports_nothing_of_the_project():
    assert _imports("gear_harness.hashing", MODULES["gear_harness.hashing"]) == []


def test_the_readme_layout_names_every_module_of_the_harness():
    text = (ROOT / "README.md").read_text()
    layout = text[text.index("## Layout"):]
    layout = layout[: layout.find("\n## ", 5)] if "\n## " in layout[5:] else layout
    missing = sorted(name for name, path in MODULES.items()
                     if name.startswith("gear_harness.") and not name.startswith(("gear_harness.methods",
                                                                                  "gear_harness.problems"))
                     and path.stem not in ("__init__", "__main__") and f"`{path.stem}`" not in layout)
    assert missing == []
