"""References a result's error is measured against: exact, published, or computed.

:func:`resolve` turns what a problem declares in ``Problem.reference`` into a
:class:`~gear_harness.core.Reference` the metrics can use. Exact and published references pass through
unchanged. A :class:`ComputedReferenceSpec` is solved, once, and becomes a :class:`ComputedReference`.

How a computed reference is made:

1. The spec lists ``(method name, rtol)`` pairs in order of preference. Methods that are not
   registered or cannot run here are skipped; of the rest, the first that reaches ``t_end`` gives
   the reference values, the next that does gives the error estimate. Every skip and failure is
   written into the reference's ``source``.
2. Each is solved through the registry, ``get_method(name).solve(problem, Request(rtol=rtol,
   atol=spec.atol_scale * problem.atol_for(rtol), t_eval=grid))``, on the trajectory grid of
   :func:`gear_harness.metrics.trajectory_grid` (101 times).
3. ``error`` is the two solutions' disagreement at ``t_end`` in the ``err_final`` sense (max-norm
   relative, components with |ref| < 1e-200 skipped); ``grid_error`` their disagreement on the grid
   in the ``err_traj`` sense. With only one usable solver both are NaN (unknown).
4. A problem with ``switches`` (surfaces where its right-hand side has a kink) is integrated in
   segments: each solver is solved in its restarted form ``"<name>+restart"``
   (:func:`gear_harness.switching.restarted_solve`, through the registry), which stops at the first crossing
   of a switch and restarts from the state there, so that no step carries the kink in its history. After
   crossing switch i, the next segment watches switch i only in the direction in which it can come back
   (its zero sits at the segment's start). Only the SciPy methods (``scipy-*``, those with a ``solver``)
   compute such a reference; the others are skipped with a note. :func:`reference_solve` is one such solve.
5. The result is cached as a NumPy ``.npz`` file (no pickle) in ``$GEAR_HARNESS_CACHE/references``
   (default ``results/.cache/references``, relative to the working directory), under a key made of
   the problem's fingerprint, the spec's solvers and atol scale, the fingerprints of the usable methods
   and :data:`CACHE_FORMAT`, written atomically (:mod:`gear_harness.atomic`: whole or not at all, no temporary
   file left) with a checksum of its arrays (:data:`CHECKSUM_FIELD`). A changed problem, parameter or method is
   computed afresh. A file is verified when it is read (:func:`cache_mismatch`): readable in full, computed for
   this problem (its ``problem_fingerprint``), arrays of the shapes the problem gives (the trajectory grid, ``n``
   unknowns), finite values, and its checksum when it has one (files written before the checksum have none); one
   that fails is not used, a warning line names it and the reason (once per process), and it is recomputed and
   replaced. A reference the cache cannot take (a read-only folder, a full disk, a file where the folder should
   be) is used all the same, kept in this process (:func:`uncached`, :func:`adopt`), and its ``source`` and a
   warning line say that it is not cached.
6. Its identity, stored with every row measured against it (see :mod:`gear_harness.fingerprint`), is the cache
   key and a hash of the stored arrays (:func:`identity`): rows measured against another reference are stale.
   The identities of all references (exact, published, computed, none) are made here
   (:func:`reference_identity`, :func:`computed_reference_identity`); their format is written in
   :mod:`gear_harness.fingerprint`, which judges them.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import metrics
from .atomic import write_atomic
from .core import Method, Problem, Reference, Request, Solution, Status
from .hashing import definition_hash
from .registry import Unavailable, UnknownNameError, get_method

#: the environment variable naming the cache root; references go to its ``references`` folder
CACHE_ENV = "GEAR_HARNESS_CACHE"
DEFAULT_CACHE_ROOT = Path("results") / ".cache"
#: bump when the stored layout or the way a reference is computed changes: old files become stale
CACHE_FORMAT = 1
#: stiff default: an implicit Runge-Kutta and a BDF code, two different families of methods
DEFAULT_SOLVERS: tuple[tuple[str, float], ...] = (("scipy-radau", 1e-13), ("cvode-bdf", 1e-12))
#: a grid matches the stored one when no time differs by more than this fraction of the span
GRID_MATCH = 1e-12
#: cache files are readable by all, like the results next to them (a temporary file starts as 0600)
CACHE_FILE_MODE = 0o644
#: the data arrays of a cache file (``problem_fingerprint`` records what it was computed from); their hash is the
#: reference's data hash (:func:`identity`)
DATA_FIELDS = ("t", "y", "y_end", "error", "grid_error", "solvers", "notes", "problem_fingerprint")
#: the array beside them holding that hash, to tell an edited or damaged file (not part of the data hash itself,
#: so that the identities of files written before it stay as they were; such files are read without it)
CHECKSUM_FIELD = "data_hash"
#: the arrays of a cache file
STORED_FIELDS = (*DATA_FIELDS, CHECKSUM_FIELD)
#: the registered form of a method restarted at the switches (``gear_harness.switching.RESTART_SUFFIX``; this
#: module reaches it through the registry, as the switching module stands above the fingerprints)
RESTARTED = "+restart"
#: the identity of no reference, and the kind of a computed one (see :mod:`gear_harness.fingerprint`)
NO_REFERENCE = "none"
COMPUTED = "computed"


class ReferenceUnavailable(RuntimeError):
    """No solver of a :class:`ComputedReferenceSpec` could compute the reference; the message says why."""


class ReferenceLimited(ReferenceUnavailable):
    """A solve of the reference was stopped by the caller's limits (time, memory): the reference is not
    what its spec asks for, and is neither used nor cached; with larger limits it can be computed."""


#: the suffix of a cache file recording that a reference cannot be computed (see :func:`record_failure`)
FAILURE_SUFFIX = ".failed.txt"

#: references computed in this process that the cache could not take, by cache file: ``(arrays, why)``; a
#: process forked after they were computed (a cell) inherits them
_UNCACHED: dict[str, tuple[dict[str, np.ndarray], str]] = {}
#: the warnings said in this process (and in the one it was forked from, before the fork), each said once
_WARNED: set[str] = set()


def _warn(message: str) -> None:
    """Say ``message`` on stderr as one warning line, once per process."""
    if message in _WARNED:
        return
    _WARNED.add(message)
    print(f"gear-harness: warning: {message}", file=sys.stderr, flush=True)


@dataclass(frozen=True)
class ComputedReferenceSpec:
    """How to compute a problem's reference; put it in ``Problem.reference``.

    ``solvers``: ``(method name, rtol)`` pairs in order of preference (see the module docstring);
    for a smooth nonstiff problem, for instance ``(("scipy-dop853", 1e-13), ("scipy-radau", 1e-12))``.
    ``atol_scale``: each solver's atol is ``atol_scale * problem.atol_for(rtol)``.
    ``source``: a note on the choice, appended to the reference's ``source``.
    """

    solvers: tuple[tuple[str, float], ...] = DEFAULT_SOLVERS
    atol_scale: float = 1.0
    source: str = ""

    def __post_init__(self) -> None:
        if not self.solvers:
            raise ValueError("a computed reference needs at least one (method name, rtol) pair")
        for pair in self.solvers:
            if not (len(pair) == 2 and isinstance(pair[0], str) and isinstance(pair[1], (int, float)) and pair[1] > 0):
                raise ValueError(f"bad solver {pair!r}: expected (method name, rtol > 0)")
        object.__setattr__(self, "solvers", tuple((name, float(rtol)) for name, rtol in self.solvers))
        if not self.atol_scale > 0:
            raise ValueError(f"atol_scale={self.atol_scale!r} must be > 0")


@dataclass(frozen=True, eq=False)
class ComputedReference:
    """A reference computed by solving the problem (see the module docstring); a :class:`Reference`.

    ``t``/``y``: the trajectory grid and the values there (shape ``(101, n)``); ``y_end``: the value at
    ``t_end``; ``error``/``grid_error``: the disagreement of the two solvers at ``t_end`` and on the grid
    (NaN when only one ran); ``solvers``: the ``(method name, rtol)`` pairs used, the first gave the values;
    ``identity``: its cache key and the hash of its data (see :func:`identity`).
    """

    t: np.ndarray
    y: np.ndarray
    y_end: np.ndarray
    error: float
    grid_error: float
    solvers: tuple[tuple[str, float], ...]
    source: str
    identity: str
    kind: str = "computed"

    def final(self) -> np.ndarray:
        return self.y_end.copy()

    def values(self, t: np.ndarray) -> np.ndarray | None:
        """The values at ``t`` when ``t`` is the stored grid; ``None`` for any other times (no interpolation)."""
        t = np.asarray(t, dtype=float)
        span = self.t[-1] - self.t[0]
        if t.shape != self.t.shape or np.max(np.abs(t - self.t)) > GRID_MATCH * span:
            return None
        return self.y.copy()


#: how a reference's solve is run: ``guard(solve)`` calls ``solve()`` (which returns a Solution) under the
#: caller's limits and returns its Solution, or a failed one (the runner's guard enforces the time limit)
Guard = Callable[[Callable[[], Solution]], Solution]


def resolve(problem: Problem, guard: Guard | None = None) -> Reference | None:
    """The reference of ``problem`` ready for use, or ``None`` when it has none.

    A :class:`ComputedReferenceSpec` is computed (or read from the cache); that can take a while, and
    raises :class:`ReferenceUnavailable` when no listed solver succeeds. Each of its solves goes through
    ``guard`` when one is given (see :data:`Guard`).
    """
    if isinstance(problem.reference, ComputedReferenceSpec):
        return computed_reference(problem, problem.reference, guard)
    return problem.reference


def is_cached(problem: Problem) -> bool:
    """True when ``problem`` needs no computing to resolve: its reference is not a computed one, or the
    computed one is in the cache."""
    spec = problem.reference
    if not isinstance(spec, ComputedReferenceSpec):
        return True
    _, path, _, _ = _cache_entry(problem, spec)
    return _kept(path, problem) is not None or _load(path, problem) is not None or _failure_path(path).exists()


def _failure_path(path: Path) -> Path:
    return path.with_name(path.stem + FAILURE_SUFFIX)


def record_failure(problem: Problem, message: str) -> None:
    """Record in the cache that ``problem``'s computed reference cannot be computed with today's definitions
    (its solvers failed, or crashed the process computing it), so that a resumed run does not try again: the
    record has the cache key of the reference, so a changed problem or method tries afresh. Failures caused by
    the caller's limits (:class:`ReferenceLimited`) are never recorded. ``OSError`` when the cache cannot take
    the record (no temporary file is left)."""
    spec = problem.reference
    if not isinstance(spec, ComputedReferenceSpec):
        return
    _, path, _, _ = _cache_entry(problem, spec)
    target = _failure_path(path)

    def write(temp: Path) -> None:
        temp.write_text(message, encoding="utf-8")
        os.chmod(temp, CACHE_FILE_MODE)

    _write_cache_file(target, write)


def cache_dir() -> Path:
    """Where computed references are cached: ``$GEAR_HARNESS_CACHE/references`` or ``results/.cache/references``."""
    root = os.environ.get(CACHE_ENV)
    return (Path(root) if root else DEFAULT_CACHE_ROOT) / "references"


def computed_reference_identity(cache_key: str, data_hash: str = "") -> str:
    """The identity of a computed reference; ``data_hash`` empty when its data are not known here."""
    return f"{COMPUTED}:{cache_key}:{data_hash}"


def reference_identity(reference: Reference | None) -> str:
    """The identity of a declared (not computed) reference, or of none (the format is in
    :mod:`gear_harness.fingerprint`)."""
    if reference is None:
        return NO_REFERENCE
    final = [float(v) for v in reference.final()]
    return f"{reference.kind}:" + definition_hash(reference.kind, reference.source, final, float(reference.error),
                                                  getattr(reference, "solution", None))


def identity(problem: Problem) -> str:
    """The identity of the reference ``resolve(problem)`` gives (the format is in :mod:`gear_harness.fingerprint`),
    never computing it. For a computed reference: its cache key and the hash of its cached data; a reference
    missing from the cache (or one that cannot be computed) has an empty data hash.
    """
    spec = problem.reference
    if not isinstance(spec, ComputedReferenceSpec):
        return reference_identity(spec)
    key, path, _, _ = _cache_entry(problem, spec)
    kept = _kept(path, problem)
    stored = kept[0] if kept is not None else _load(path, problem)
    return computed_reference_identity(key, _data_hash(stored) if stored is not None else "")


def computed_reference(problem: Problem, spec: ComputedReferenceSpec, guard: Guard | None = None) -> ComputedReference:
    """The reference ``spec`` describes for ``problem``, read from :func:`cache_dir` or computed (each solve
    through ``guard``, see :data:`Guard`) and stored there."""
    key, path, usable, notes = _cache_entry(problem, spec)
    kept = _kept(path, problem)
    if kept is not None:
        stored, why = kept
        return _as_reference(stored, spec, computed_reference_identity(key, _data_hash(stored)), why)
    stored = _load(path, problem)
    if stored is None:
        failed = _failure_path(path)
        if failed.exists():
            raise ReferenceUnavailable(failed.read_text(encoding="utf-8", errors="replace")
                                       + f" (recorded in {failed}; delete it to try again)")
        try:
            stored = _compute(problem, spec, usable, notes, guard)
        except ReferenceLimited:
            raise
        except ReferenceUnavailable as exc:
            try:
                record_failure(problem, str(exc))
            except OSError as written:
                _warn(f"the failure of the reference of {problem.name!r} could not be recorded in {failed} "
                      f"({type(written).__name__}: {written}); a later run tries it again")
            raise
        try:
            _save(path, stored)
        except OSError as exc:
            why = f"{type(exc).__name__}: {exc}"
            _warn(f"the reference of {problem.name!r} could not be written to the cache {path} ({why}); it is used "
                  "for this run only, not cached")
            _UNCACHED[str(path)] = (stored, why)
            return _as_reference(stored, spec, computed_reference_identity(key, _data_hash(stored)), why)
    return _as_reference(stored, spec, computed_reference_identity(key, _data_hash(stored)))


def uncached() -> dict[str, tuple[dict[str, np.ndarray], str]]:
    """The computed references this process keeps because the cache could not take them (computed here or
    :func:`adopt`-ed), by cache file: their arrays and why the cache could not take them. For a child process
    that computed a reference for its parent, to hand back (:func:`adopt` there)."""
    return dict(_UNCACHED)


def adopt(entries: Mapping[str, tuple[Mapping[str, np.ndarray], str]]) -> int:
    """Keep in this process the computed references another process made and the cache could not take
    (``entries`` from :func:`uncached` there), so that this process and the cells it forks use them instead of
    computing them again. An entry that is not of that form, or whose file this process already keeps, is left
    out; each is verified against its problem when it is used (:func:`cache_mismatch`). Returns how many were
    kept."""
    kept = 0
    for path, entry in dict(entries).items():
        try:
            stored, why = entry
            fields = {name: np.asarray(stored[name]) for name in DATA_FIELDS}
            _data_hash(fields)
        except Exception:  # noqa: BLE001 - not what uncached() gives: left out
            continue
        if isinstance(path, str) and isinstance(why, str) and path not in _UNCACHED:
            _UNCACHED[path] = (fields, why)
            kept += 1
    return kept


def _kept(path: Path, problem: Problem) -> tuple[dict[str, np.ndarray], str] | None:
    """The arrays this process keeps for the cache file ``path`` (the cache could not take them) and why, when
    they fit ``problem``; ``None`` otherwise."""
    entry = _UNCACHED.get(str(path))
    try:
        fits = entry is None or cache_mismatch(entry[0], problem) is None
    except Exception:  # noqa: BLE001 - arrays of an unforeseen kind
        fits = False
    if not fits:
        del _UNCACHED[str(path)]  # not this problem's after all: computed afresh
        return None
    return entry


def _cache_entry(problem: Problem, spec: ComputedReferenceSpec) -> tuple[str, Path, list[tuple[Method, float]],
                                                                           list[str]]:
    """The cache key of ``spec``'s reference for ``problem``, its cache file, and the usable methods with
    notes on the skipped ones."""
    usable, notes = usable_methods(spec)
    key = definition_hash(
        problem.fingerprint,
        CACHE_FORMAT,
        metrics.TRAJECTORY_INTERVALS,
        spec.solvers,
        spec.atol_scale,
        [(method.name, method.fingerprint, rtol) for method, rtol in usable],
    )
    return key, cache_dir() / f"{problem.name}-{key}.npz", usable, notes


def _data_hash(stored: dict[str, np.ndarray]) -> str:
    """A hash of the stored arrays (their names, types, shapes and bytes), the same before and after a
    round trip through the cache file."""
    digest = hashlib.sha256()
    for name in DATA_FIELDS:
        array = np.asarray(stored[name])
        digest.update(f"{name}:{array.dtype.str}:{array.shape}:".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()[:16]


def usable_methods(spec: ComputedReferenceSpec) -> tuple[list[tuple[Method, float]], list[str]]:
    """The methods of ``spec.solvers`` that can run here, each with its rtol, in the spec's order, and a note on
    each one skipped (not registered, or unavailable)."""
    usable: list[tuple[Method, float]] = []
    notes: list[str] = []
    for name, rtol in spec.solvers:
        try:
            method = get_method(name)
        except UnknownNameError:
            notes.append(f"{name} skipped: not registered")
            continue
        reason = method.reason if isinstance(method, Unavailable) else method.availability()
        if reason:
            notes.append(f"{name} skipped: unavailable ({reason})")
            continue
        usable.append((method, float(rtol)))
    return usable, notes


def _compute(
    problem: Problem, spec: ComputedReferenceSpec, usable: list[tuple[Method, float]], notes: list[str],
    guard: Guard | None = None,
) -> dict[str, np.ndarray]:
    grid = metrics.trajectory_grid(problem)
    runs: list[tuple[str, float, np.ndarray, np.ndarray]] = []
    limited: list[str] = []  # solves stopped by the caller's limits, not by the problem
    for method, rtol in usable:
        if len(runs) == 2:
            break
        atol = spec.atol_scale * np.asarray(problem.atol_for(rtol), dtype=float)
        if problem.switches and not hasattr(method, "solver"):
            notes.append(f"{method.name} skipped: it cannot stop at the switches to restart there")
            continue
        def attempt(method=method, rtol=rtol, atol=atol) -> Solution:
            return reference_solve(problem, method, rtol, atol, grid)

        try:
            solution = guard(attempt) if guard is not None else attempt()
        except MemoryError as exc:
            limited.append(f"{method.name} at rtol {rtol:g} ran out of memory: MemoryError: {exc}")
            continue
        except Exception as exc:  # noqa: BLE001 - a method that raises is one that failed
            notes.append(f"{method.name} at rtol {rtol:g} failed: {type(exc).__name__}: {exc}")
            continue
        if solution.status is Status.TIMEOUT:
            limited.append(f"{method.name} at rtol {rtol:g}: {solution.message}")
            continue
        usable_result = (
            solution.status is Status.OK
            and solution.y_eval is not None
            and solution.y_final is not None
            and np.all(np.isfinite(solution.y_eval))
            and np.all(np.isfinite(solution.y_final))
        )
        if not usable_result:
            notes.append(f"{method.name} at rtol {rtol:g} failed (status {solution.status}): {solution.message}")
            continue
        runs.append((method.name, rtol, np.asarray(solution.y_eval, dtype=float), np.asarray(solution.y_final)))
    if limited:
        raise ReferenceLimited(
            f"the reference of {problem.name!r} was stopped by this run's limits ({'; '.join(limited)}); it is "
            "neither used nor cached: a run with a larger --time-limit (or --memory-limit) computes it"
        )
    if not runs:
        raise ReferenceUnavailable(
            f"no solver could compute the reference of {problem.name!r}: "
            + ("; ".join(notes) or "none of " + ", ".join(n for n, _ in spec.solvers) + " is usable")
        )
    (name, rtol, y, y_end), *second = runs
    if second:
        other_name, other_rtol, other_y, other_end = second[0]
        error = metrics.err_final(other_end, y_end)
        grid_error = metrics.err_traj(other_y, y)
        solvers = [f"{name}@{rtol!r}", f"{other_name}@{other_rtol!r}"]
    else:
        error = grid_error = math.nan
        notes.append("no second solver succeeded: the error is unknown")
        solvers = [f"{name}@{rtol!r}"]
    return {
        "t": grid,
        "y": y,
        "y_end": y_end,
        "error": np.float64(error),
        "grid_error": np.float64(grid_error),
        "solvers": np.array(solvers, dtype=str),
        "notes": np.array(notes, dtype=str),
        "problem_fingerprint": np.array(problem.fingerprint),
    }


def reference_solve(problem: Problem, method: Method, rtol: float, atol, t_eval: np.ndarray) -> Solution:
    """One solve of a computed reference (the module docstring, items 2 and 4): ``method`` at ``rtol`` and
    ``atol`` (resolved) with the values on ``t_eval``; for a problem with switches, its restarted form
    ``"<name>+restart"`` (the caller checks that ``method`` is one that computes such a reference)."""
    request = Request(rtol=rtol, atol=atol, t_eval=t_eval)
    if problem.switches:
        return get_method(method.name + RESTARTED).solve(problem, request)
    return method.solve(problem, request)


def _save(path: Path, stored: dict[str, np.ndarray]) -> None:
    """Write the arrays and their checksum atomically (:func:`gear_harness.atomic.write_atomic`), so that a
    parallel reader never sees half a file and a failure leaves no temporary file; ``OSError`` when the cache
    cannot take it."""

    def write(temp: Path) -> None:
        with open(temp, "wb") as handle:
            np.savez(handle, **stored, **{CHECKSUM_FIELD: np.array(_data_hash(stored))})
        os.chmod(temp, CACHE_FILE_MODE)

    _write_cache_file(path, write)


def _write_cache_file(path: Path, write: Callable[[Path], None]) -> None:
    """Make the cache file ``path`` with ``write(temporary_path)``, atomically, its folder made when missing;
    ``OSError`` when the cache cannot take it, a target that cannot take a file (``ValueError``:
    :class:`gear_harness.atomic.TargetError`, a folder where the file goes) included."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        write_atomic(path, write)
    except ValueError as exc:
        raise OSError(str(exc)) from exc


def _load(path: Path, problem: Problem) -> dict[str, np.ndarray] | None:
    """The stored arrays, verified against ``problem`` (:func:`cache_mismatch`), or ``None`` when there is no
    file, or it cannot be read in full or does not fit (then a warning line names the file and why)."""
    try:
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            stored = {name: data[name] for name in DATA_FIELDS}
            checksum = str(data[CHECKSUM_FIELD]) if CHECKSUM_FIELD in data.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        reason = f"it cannot be read in full ({type(exc).__name__}: {exc})"
    else:
        try:
            reason = cache_mismatch(stored, problem, checksum)
        except Exception as exc:  # noqa: BLE001 - arrays of an unforeseen kind: not this problem's reference
            reason = f"its arrays cannot be checked ({type(exc).__name__}: {exc})"
    if reason is not None:
        _warn(f"the cached reference {path} is not used: {reason}; the reference is recomputed")
        return None
    return stored


def cache_mismatch(stored: dict[str, np.ndarray], problem: Problem, checksum: str | None = None) -> str | None:
    """Why the arrays of a cache file cannot be ``problem``'s computed reference, or ``None``: computed for
    another problem (its ``problem_fingerprint``), arrays of other types or shapes than the problem gives
    (``t`` its trajectory grid, ``y`` of shape ``(len(t), n)``, ``y_end`` of ``(n,)``), values that are not
    finite, error estimates that are neither NaN (unknown) nor a finite number ≥ 0, unreadable solvers, or
    arrays that do not match ``checksum`` (edited or damaged; ``None``: the file has none)."""
    fingerprint = str(stored["problem_fingerprint"])
    if fingerprint != problem.fingerprint:
        return (f"it was computed for another problem (problem fingerprint {fingerprint[:40]!r}, this problem's is "
                f"{problem.fingerprint!r})")
    grid = metrics.trajectory_grid(problem)
    shapes = {"t": grid.shape, "y": (grid.size, problem.n), "y_end": (problem.n,), "error": (), "grid_error": ()}
    for name, shape in shapes.items():
        array = stored[name]
        if array.dtype.kind != "f":
            return f"its {name} holds {array.dtype} values, not floats"
        if array.shape != shape:
            return f"its {name} has shape {array.shape}, expected {shape} for this problem"
    for name in ("t", "y", "y_end"):
        if not np.all(np.isfinite(stored[name])):
            return f"its {name} is not finite (NaN or Inf)"
    for name in ("error", "grid_error"):
        value = float(stored[name])
        if not (math.isnan(value) or (math.isfinite(value) and value >= 0)):
            return f"its {name}={value!r} is neither unknown (NaN) nor a finite number ≥ 0"
    span = problem.t_end - problem.t0
    if np.max(np.abs(stored["t"] - grid)) > GRID_MATCH * span:
        return "its time grid t is not this problem's trajectory grid"
    for name in ("solvers", "notes"):
        if stored[name].dtype.kind != "U" or stored[name].ndim != 1:
            return f"its {name} is not a list of text"
    try:
        solvers = [float(text.rsplit("@", 1)[1]) for text in stored["solvers"].tolist()]
    except (IndexError, ValueError):
        return f"its solvers {stored['solvers'].tolist()!r} are not of the form name@rtol"
    if not 1 <= len(solvers) <= 2:
        return f"it names {len(solvers)} solvers, expected 1 or 2"
    if checksum is not None and checksum != _data_hash(stored):
        return "its arrays do not match the checksum stored with them (the file was edited or damaged)"
    return None


def _as_reference(stored: dict[str, np.ndarray], spec: ComputedReferenceSpec, identity: str,
                  not_cached: str | None = None) -> ComputedReference:
    """The reference the arrays give; ``not_cached``: why the cache could not take them (said in its source)."""
    solvers = tuple((text.rsplit("@", 1)[0], float(text.rsplit("@", 1)[1])) for text in stored["solvers"].tolist())
    parts = [f"computed with {solvers[0][0]} at rtol {solvers[0][1]:g} (values)"]
    if len(solvers) > 1:
        parts[0] += f", {solvers[1][0]} at rtol {solvers[1][1]:g} (error estimate)"
    parts += stored["notes"].tolist()
    if spec.source:
        parts.append(spec.source)
    if not_cached is not None:
        parts.append(f"not cached ({not_cached})")
    return ComputedReference(
        t=stored["t"],
        y=stored["y"],
        y_end=stored["y_end"],
        error=float(stored["error"]),
        grid_error=float(stored["grid_error"]),
        solvers=solvers,
        source="; ".join(parts),
        identity=identity,
    )
