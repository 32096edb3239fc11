"""Fingerprints: what makes a stored row current.

A row is *current* when it was computed from the definitions that hold now. Each row stores three
fingerprints (:class:`Fingerprints`), and a row is *stale* when one of them differs from today's:

1. ``problem``: the problem's :attr:`~gear_harness.core.Problem.fingerprint`, a :func:`definition_hash` of its
   right-hand side and Jacobian code, name, parameters, initial values, span and switches;
2. ``method``: the method's :attr:`~gear_harness.core.Method.fingerprint`, a :func:`definition_hash` of its class,
   name, ``version`` and capabilities;
3. ``reference``: the identity of the reference its errors were measured against (see below).

The runner (resume) and the report judge staleness with the same functions of this module,
:func:`definition_hashes` and :func:`changed`, so that a row the report leaves out as stale is one the
rerun it names computes again.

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

The identity of a reference
---------------------------
``reference`` is a string (:func:`reference_identity`):

- ``"none"``: the problem has no reference;
- ``"exact:<hash>"``, ``"published:<hash>"`` (any other declared kind likewise): a hash of the reference's
  kind, source, final values and error, and of the code of its exact solution. The problem fingerprint
  covers such a reference only when it is defined in the problem's own module; this covers it wherever
  it is defined;
- ``"computed:<cache key>:<data hash>"``: the reference's cache key (the problem fingerprint, the spec and
  the fingerprints of the methods that compute it, see :mod:`gear_harness.references`) and a hash of the data
  stored in the cache. A method upgrade (a SciPy version is part of the SciPy methods' fingerprints)
  changes the key; a reference recomputed with other results changes the data hash. Either marks the
  rows measured against the old reference as stale. With no data (the reference cannot be computed
  here, or a report, which never computes, finds it missing from the cache) the data hash is empty and
  only the key is compared;
- ``"unrecorded"``: a row stored before references were recorded (store schema version 1). Such a row is
  current when today's reference is not a computed one (the problem fingerprint covered exact and
  published references then), and stale when it is (it may have been measured against any computed
  reference).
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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

NO_REFERENCE = "none"
UNRECORDED_REFERENCE = "unrecorded"
COMPUTED = "computed"


# ---------------------------------------------------------------------------------------------
# Hashing of definitions
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------------------------


def computed_reference_identity(cache_key: str, data_hash: str = "") -> str:
    """The identity of a computed reference; ``data_hash`` empty when its data are not known here."""
    return f"{COMPUTED}:{cache_key}:{data_hash}"


def reference_identity(reference: Any) -> str:
    """The identity of a declared (not computed) reference, or of none (see the module docstring)."""
    if reference is None:
        return NO_REFERENCE
    final = [float(v) for v in reference.final()]
    return f"{reference.kind}:" + definition_hash(reference.kind, reference.source, final, float(reference.error),
                                                  getattr(reference, "solution", None))


def _reference_current(stored: str | None, current: str) -> bool:
    if stored == current:
        return True
    if stored == UNRECORDED_REFERENCE:
        return not current.startswith(COMPUTED + ":")
    if current.startswith(COMPUTED + ":") and current.endswith(":"):  # today's data unknown: compare the keys
        return isinstance(stored, str) and stored.startswith(current)
    return False


# ---------------------------------------------------------------------------------------------
# The fingerprints of a cell
# ---------------------------------------------------------------------------------------------


class Fingerprints(NamedTuple):
    """The fingerprints of one cell's definitions; ``None`` for one that cannot be determined here (a
    problem that cannot be built, a method that cannot be loaded, a reference that fails to resolve)."""

    problem: str | None
    method: str | None
    reference: str | None


def problem_fingerprints(problem: str, params: Any) -> tuple[str | None, str | None]:
    """The fingerprint of a problem (its name and parameters, a mapping or ``(key, value)`` pairs) and the
    identity of its reference. Nothing is solved: a computed reference missing from the cache has no data
    hash (the runner computes missing references first, :func:`gear_harness.runner.prepare_references`)."""
    from .registry import get_problem

    try:
        built = get_problem(problem, **dict(params))
    except Exception:  # noqa: BLE001 - a problem that cannot be built here: see unbuilt_fingerprint
        return unbuilt_fingerprint(problem, params), None
    return built.fingerprint, reference_identity_of(built)


#: the prefix of the fingerprint of a problem whose factory raised (see :func:`unbuilt_fingerprint`)
UNBUILT = "unbuilt"


def unbuilt_fingerprint(problem: str, params: Any) -> str | None:
    """The fingerprint of a problem whose factory is registered but raises when it builds these parameters:
    ``"unbuilt:<hash>"`` of the factory's code (its module closure), its name and the parameters. A failure
    row stored with it stays current while the factory is unchanged (a resumed run does not build it again
    and again) and becomes stale when the factory is changed. ``None`` when the name is not registered or
    its plugin cannot be loaded (such a cell is run again)."""
    from .registry import Unavailable, get_problem_factory

    try:
        factory = get_problem_factory(problem)
    except Exception:  # noqa: BLE001
        return None
    if isinstance(factory, Unavailable):
        return None
    try:
        values = sorted(factory.values(**dict(params)).items())
    except Exception:  # noqa: BLE001 - parameters that no longer validate: judged by their text
        values = sorted((str(k), str(v)) for k, v in dict(params).items())
    return f"{UNBUILT}:" + definition_hash(UNBUILT, factory.name, factory.build, values)


def reference_identity_of(problem: Any) -> str | None:
    """The identity of the reference of ``problem`` (a built :class:`~gear_harness.core.Problem`), read from the
    definitions and the reference cache, never computed; ``None`` when it cannot be told, which
    :func:`changed` does not judge."""
    from . import references

    try:
        return references.identity(problem)
    except Exception:  # noqa: BLE001 - an unknown reference identity is not judged
        return None


def method_fingerprint(method: str) -> str | None:
    """The fingerprint of the registered method ``method``; ``None`` when it is unknown or cannot be loaded."""
    from .registry import Unavailable, get_method

    try:
        found = get_method(method)
    except Exception:  # noqa: BLE001
        return None
    return None if isinstance(found, Unavailable) else found.fingerprint


class CurrentFingerprints:
    """Today's fingerprints of cells, for one run or one report: each problem (with its parameters) and
    each method is built and fingerprinted once, however many cells share it. Nothing is solved."""

    def __init__(self) -> None:
        self._problems: dict[tuple[str, tuple], tuple[str | None, str | None]] = {}
        self._methods: dict[str, str | None] = {}

    def __call__(self, problem: str, params: Mapping[str, Any] | Any, method: str) -> Fingerprints:
        key = (problem, tuple(sorted(dict(params).items())))
        if key not in self._problems:
            self._problems[key] = problem_fingerprints(problem, params)
        if method not in self._methods:
            self._methods[method] = method_fingerprint(method)
        problem_hash, reference = self._problems[key]
        return Fingerprints(problem_hash, self._methods[method], reference)


def definition_hashes(problem: str, params: Mapping[str, Any] | Any, method: str) -> Fingerprints:
    """The current fingerprints of one cell: of its problem, its method and its reference. Only definitions
    and the reference cache are read. For many cells, :class:`CurrentFingerprints`."""
    return CurrentFingerprints()(problem, params, method)


def changed(stored: Fingerprints, current: Fingerprints) -> list[str]:
    """The parts (``"problem"``, ``"method"``, ``"reference"``) in which a stored row's fingerprints differ
    from today's; a part that cannot be determined today is not judged."""
    parts = []
    if current.problem is not None and stored.problem != current.problem:
        parts.append("problem")
    if current.method is not None and stored.method != current.method:
        parts.append("method")
    if current.reference is not None and not _reference_current(stored.reference, current.reference):
        parts.append("reference")
    return parts
