"""Hashing of definitions: a short hash of code and data that is the same in every process.

:func:`definition_hash` is what a :attr:`~gear_harness.core.Problem.fingerprint` and a
:attr:`~gear_harness.core.Method.fingerprint` are made of (what they are for, and how a stored row is
judged current with them, is in :mod:`gear_harness.fingerprint`). This module imports nothing of
gear_harness: it sits below the core.

How code is hashed
------------------
A callable or class contributes the source text of the module that defines it and of every module of
the same top-level package that this module imports, directly or not: its *module closure*
(:func:`module_closure`). The closure is read from the source files, never from what this process has
imported, so a fingerprint is the same in every process whatever was imported before:

- the imports are read with :mod:`ast` from the whole file, inside functions too: ``import a.b`` uses
  ``a.b``; ``from a import b`` uses the module ``a.b`` when there is one, else ``a``; relative imports are
  resolved against the importing module's package;
- a module is found without importing anything: the top-level package by
  :func:`importlib.util.find_spec`, its submodules by the path finder on the package's search locations;
  its text is read from the file the spec names;
- modules of other top-level packages (``gear_harness`` for a plugin, ``numpy``, ``scipy``) are left out: a
  method that depends on a library's version says so in its ``version``; the harness's own
  ``gear_harness.methods`` and ``gear_harness.problems`` count as packages of their own (:data:`UNITS`);
- imports made at run time by name (``importlib.import_module``, entry points) are not seen, nor is a
  package's ``__init__`` when only a submodule of it is imported.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.machinery
import importlib.util
import inspect
import sys
import types
from dataclasses import dataclass
from typing import Any

#: subpackages of gear_harness hashed as packages of their own: a built-in method's fingerprint covers the
#: modules of ``gear_harness.methods`` it imports, not the harness's core, report or command line (as a
#: plugin's does not), so that editing the harness does not make every stored row stale
UNITS = ("gear_harness.methods", "gear_harness.problems")


def unit_of(name: str) -> str:
    """The package within which the closure of module ``name`` is followed (see :data:`UNITS`)."""
    for unit in UNITS:
        if name == unit or name.startswith(unit + "."):
            return unit
    return name.partition(".")[0]


@dataclass(frozen=True)
class ModuleFile:
    """A module as found on disk: its dotted name, the file its spec names (``None`` when it has none)
    and whether it is a package (then relative imports in it are resolved against itself)."""

    name: str
    path: str | None
    is_package: bool

    @property
    def top(self) -> str:
        """The package whose modules share a closure: the top-level package, except that the harness's
        own methods and problems (:data:`UNITS`) are packages of their own."""
        return unit_of(self.name)

    @property
    def package(self) -> str:
        return self.name if self.is_package else self.name.rpartition(".")[0]


def _as_module_file(spec: importlib.machinery.ModuleSpec, name: str) -> ModuleFile:
    return ModuleFile(name, spec.origin if spec.has_location else None, spec.submodule_search_locations is not None)


def _mapped(name: str, locations: list[str]) -> importlib.machinery.ModuleSpec | None:
    """A submodule the path finder does not see in its parent's folders, found by the other finders of
    ``sys.meta_path`` (an editable install maps ``gear_harness.methods`` to the folder ``methods/``)."""
    for finder in sys.meta_path:
        if finder is importlib.machinery.PathFinder or not hasattr(finder, "find_spec"):
            continue
        try:
            spec = finder.find_spec(name, locations)
        except (ImportError, ValueError, TypeError):
            continue
        if spec is not None and spec.origin not in (None, "built-in", "frozen"):
            return spec
    return None


@functools.cache
def _locate(name: str) -> ModuleFile | None:
    """The module ``name`` found without importing anything, or ``None`` when there is none."""
    top, *rest = name.split(".")
    try:
        spec = importlib.util.find_spec(top)
        for depth in range(1, len(rest) + 1):
            if spec is None or spec.submodule_search_locations is None:
                return None
            dotted = ".".join([top, *rest[:depth]])
            locations = list(spec.submodule_search_locations)
            spec = importlib.machinery.PathFinder.find_spec(dotted, locations) or _mapped(dotted, locations)
    except (ImportError, ValueError):  # ValueError: a module in sys.modules without a spec (__main__)
        return None
    return None if spec is None else _as_module_file(spec, name)


def _root(module: types.ModuleType) -> ModuleFile:
    """Where ``module`` (already imported) was read from: by its spec, or ``__file__`` for a script."""
    spec = getattr(module, "__spec__", None)
    if spec is not None:
        return _as_module_file(spec, spec.name)
    return ModuleFile(module.__name__, getattr(module, "__file__", None), hasattr(module, "__path__"))


@functools.cache
def _source(module: ModuleFile) -> str:
    """The module's source text; a hash of the file for a compiled one; its name when it has no file."""
    if module.path is None:
        return module.name
    try:
        with open(module.path, "rb") as handle:
            data = handle.read()
    except OSError:
        return module.name
    if module.path.endswith(".py"):
        return importlib.util.decode_source(data)
    return f"{module.name}: {hashlib.sha256(data).hexdigest()}"


def _imports(module: ModuleFile) -> list[tuple[str, str | None]]:
    """The modules ``module``'s source imports, as ``(name, fallback)``: ``from a import b`` gives
    ``("a.b", "a")`` (``a.b`` if it is a module, else ``a``), ``import a.b`` gives ``("a.b", None)``."""
    if module.path is None or not module.path.endswith(".py"):
        return []
    try:
        tree = ast.parse(_source(module))
    except (SyntaxError, ValueError):
        return []
    found: list[tuple[str, str | None]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                try:
                    base = importlib.util.resolve_name("." * node.level + base, module.package)
                except (ImportError, ValueError):  # beyond the top-level package: Python refuses it too
                    continue
            found += [(base, None) if alias.name == "*" else (f"{base}.{alias.name}", base) for alias in node.names]
    return found


@functools.cache
def _closure(root: ModuleFile) -> tuple[ModuleFile, ...]:
    seen = {root.name: root}
    todo = [root]
    while todo:
        for name, fallback in _imports(todo.pop()):
            for candidate in (name, fallback):
                if candidate is None or unit_of(candidate) != root.top:
                    continue
                used = seen.get(candidate) or _locate(candidate)
                if used is not None:
                    if used.name not in seen:
                        seen[used.name] = used
                        todo.append(used)
                    break
    return tuple(seen[name] for name in sorted(seen))


def module_closure(module: types.ModuleType) -> tuple[ModuleFile, ...]:
    """``module`` and every module of its own top-level package that it imports, directly or not, sorted
    by name; read from the source files alone (see the module docstring). Cached per process."""
    return _closure(_root(module))


def _source_of(obj: Any) -> str:
    """The source text of the module closure of the module that defines ``obj`` (a function, bound
    method or class)."""
    target = getattr(obj, "__func__", obj)
    target = getattr(target, "__wrapped__", target)
    module = inspect.getmodule(target) or inspect.getmodule(type(target))
    if module is None:
        return repr(target)
    return "\n".join(_source(m) for m in module_closure(module))


def definition_hash(*parts: Any) -> str:
    """A short hash of code and data: callables and classes contribute their module closure's source,
    anything else its ``repr``."""
    digest = hashlib.sha256()
    for part in parts:
        if callable(part) or inspect.isclass(part):
            digest.update(_source_of(part).encode())
        else:
            digest.update(repr(part).encode())
        digest.update(b"\x00")
    return digest.hexdigest()[:16]
