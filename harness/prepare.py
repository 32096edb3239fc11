"""Preparing a run's references: the computed references missing from the cache, made once before the cells.

:func:`prepare_references` computes (and caches) each problem's computed reference in a sandboxed child of its
own (:func:`gear_harness.sandbox.run_in_child`) under the cells' limits, so that a reference that crashes, hangs
or fails costs only the errors of its cells: its :class:`ReferenceFailure` is handed to them. A cell resolves its
reference itself through :func:`resolve_reference`, each solve under the run's ``time_limit``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from . import references
from .core import Problem, Reference, Status
from .options import BuiltProblems, Cell, RunOptions, with_memory_limit
from .sandbox import MAX_WAIT, interrupted, run_in_child, signal_name
from .solve import limited, short


@dataclass(frozen=True)
class ReferenceFailure:
    """Why a problem's computed reference could not be made (``status``: ``failed`` or ``timeout``)."""

    status: str
    message: str


def resolve_reference(problem: Problem, options: RunOptions) -> Reference | None | ReferenceFailure:
    """The reference of ``problem`` (computed and cached when it is a computed one missing from the cache,
    each solve under ``time_limit``), or the :class:`ReferenceFailure` that says why there is none: a
    ``timeout`` when the run's limits stopped it (:class:`gear_harness.references.ReferenceLimited`)."""
    try:
        return references.resolve(problem, guard=limited(options.time_limit))
    except Exception as exc:  # noqa: BLE001 - the rows say why they have no errors
        status = Status.TIMEOUT if isinstance(exc, references.ReferenceLimited) else Status.FAILED
        return ReferenceFailure(str(status), short(f"{type(exc).__name__}: {exc}"))


def _reference_child(conn, problem: Problem, options: RunOptions) -> None:
    """In the child: resolve the reference of ``problem`` (the parent's, inherited through the fork)."""
    try:
        outcome = resolve_reference(problem, options)
        message = (outcome.status, outcome.message) if isinstance(outcome, ReferenceFailure) else ("ok", "")
    except BaseException as exc:  # noqa: BLE001 - whatever a reference does, the run goes on
        message = (str(Status.FAILED), short(f"{type(exc).__name__}: {exc}"))
    conn.send((*message, references.uncached()))  # a reference the cache could not take, for the parent
    conn.close()


def reference_hard_limit(problem: Problem, options: RunOptions) -> float:
    """Seconds a reference's process may take: ``time_limit`` per solver it lists, and a margin."""
    solvers = getattr(problem.reference, "solvers", ()) or ((None, None),)
    return min(MAX_WAIT, options.time_limit * len(solvers) + 30.0)


def prepare_references(cells: Iterable[Cell], options: RunOptions,
                       built: BuiltProblems | None = None) -> dict[str, ReferenceFailure]:
    """Compute (and cache) the computed reference of each problem of ``cells`` not yet in the cache, each in
    its own child process under the cells' limits (``time_limit`` per solve, the memory limit), so that a
    reference that crashes, hangs or fails costs only the errors of its cells. Returns the failures by
    :func:`gear_harness.options.problem_key`; the cells of those problems are still solved and timed. ``built``:
    the run's problems, built once (by default built here)."""
    failures: dict[str, ReferenceFailure] = {}
    seen: set[str] = set()
    options = with_memory_limit(options, 1)
    built = built if built is not None else BuiltProblems(options.time_limit, options.memory_limit or 0)
    for cell in cells:
        key = cell.problem_key
        if key in seen:
            continue
        seen.add(key)
        problem = built.get(cell.problem, cell.params)
        try:
            if problem is None or references.is_cached(problem):
                continue
        except Exception:  # noqa: BLE001 - the cells' own rows say why the problem cannot be judged
            continue
        if not options.isolate:
            outcome = resolve_reference(problem, options)
            if isinstance(outcome, ReferenceFailure):
                failures[key] = outcome
            continue
        limit = reference_hard_limit(problem, options)
        kind, payload = run_in_child(_reference_child, (problem, options), limit,
                                     options.memory_limit or 0)
        if kind == "result":
            status, message, computed = payload
            references.adopt(computed)  # the cells forked from here use it instead of computing it again
            if status != "ok":
                failures[key] = ReferenceFailure(status, message)
        elif kind == "timeout":
            failures[key] = ReferenceFailure(str(Status.TIMEOUT), f"the reference's process was killed after "
                                                                  f"{limit:g} s (hard limit)")
        else:
            how = (f"was killed by {signal_name(-payload)}" if payload is not None and payload < 0
                   else f"exited with code {payload}")
            message = f"the reference's process {how} before it finished"
            if interrupted(payload):
                failures[key] = ReferenceFailure(str(Status.INTERRUPTED), message)  # tried again next run
                continue
            failures[key] = ReferenceFailure(str(Status.FAILED), message)
            try:  # a crash is the problem's or its solvers': a resumed run does not crash again
                references.record_failure(problem, message)
            except OSError:
                pass
    return failures
