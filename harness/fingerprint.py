"""Fingerprints: what makes a stored row current.

A row is *current* when it was computed from the definitions that hold now. Each row stores three
fingerprints (:class:`Fingerprints`), and a row is *stale* when one of them differs from today's:

1. ``problem``: the problem's :attr:`~gear_harness.core.Problem.fingerprint`, a
   :func:`~gear_harness.hashing.definition_hash` of its right-hand side and Jacobian code, name, parameters,
   initial values, span and switches;
2. ``method``: the method's :attr:`~gear_harness.core.Method.fingerprint`, a
   :func:`~gear_harness.hashing.definition_hash` of its class, name, ``version`` and capabilities;
3. ``reference``: the identity of the reference its errors were measured against (see below).

The runner (resume) and the report judge staleness with the same functions of this module,
:func:`definition_hashes` and :func:`changed`, so that a row the report leaves out as stale is one the
rerun it names computes again.

How code is hashed is written in :mod:`gear_harness.hashing` (below the core; :func:`definition_hash` is
importable from here too). This module is above the registry and the references: it builds problems and
methods and reads the reference cache to tell today's fingerprints.

The identity of a reference
---------------------------
``reference`` is a string, made by :mod:`gear_harness.references` (:func:`~gear_harness.references.identity`;
:func:`reference_identity` and :func:`computed_reference_identity` are importable from here too):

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

from collections.abc import Mapping
from typing import Any, NamedTuple

# definition_hash stays importable from here: methods/adapters.py and switching.py import it from this module, and
# their source is part of fingerprints (the adapters' of every method built on them, switching's of every
# "+restart" method), so editing their import lines would mark stored rows stale
from .hashing import definition_hash
from .options import BuildFailure, build_problem, problem_key
from .references import COMPUTED, NO_REFERENCE, computed_reference_identity, reference_identity

__all__ = [
    "COMPUTED", "NO_REFERENCE", "UNBUILT", "UNRECORDED_REFERENCE", "CurrentFingerprints", "Fingerprints", "changed",
    "computed_reference_identity", "definition_hash", "definition_hashes", "method_fingerprint",
    "problem_fingerprints", "reference_identity", "reference_identity_of", "unbuilt_fingerprint",
]

UNRECORDED_REFERENCE = "unrecorded"


# ---------------------------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------------------------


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
    hash (the runner computes missing references first, :func:`gear_harness.prepare.prepare_references`). The
    problem is built by :func:`gear_harness.options.build_problem`: a factory that hangs, crashes or raises
    ``SystemExit`` gives the :func:`unbuilt_fingerprint`, as one that raises."""
    built = build_problem(problem, params)  # a plugin's factory judged in a sandboxed child first
    if isinstance(built, BuildFailure):  # a problem that cannot be built here: see unbuilt_fingerprint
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
    from .references import identity

    try:
        return identity(problem)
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
        self._problems: dict[str, tuple[str | None, str | None]] = {}
        self._methods: dict[str, str | None] = {}

    def __call__(self, problem: str, params: Mapping[str, Any] | Any, method: str) -> Fingerprints:
        key = problem_key(problem, params)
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
