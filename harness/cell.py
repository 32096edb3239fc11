"""One cell: its accuracy run, its first timing round and its row; a later timing round; each here or sandboxed.

:func:`run_cell` runs a cell in this process and returns its row (never raises for a method's or a problem's
failure): the accuracy run (the solve with the trajectory grid and the events of the problem's quantities of
interest, under :func:`gear_harness.solve.guarded_solve`; the metrics of :mod:`gear_harness.metrics` come from it)
and its first timing round (:mod:`gear_harness.timing`). :func:`run_round` is a later timing round.
:func:`run_cell_isolated` and :func:`run_round_isolated` run them in a sandboxed child
(:func:`gear_harness.sandbox.run_in_child`), where a crash, a kill or a hang past the hard limit becomes a row
(:func:`fallback_row`) or a round with a message.
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import time
import warnings
from typing import Any

import numpy as np

from . import metrics, references
from .core import Method, Problem, Reference, Request, Setting, Solution, Status
from .fingerprint import Fingerprints, definition_hashes, reference_identity_of, unbuilt_fingerprint
from .instrument import CallCounter, instrument
from .interpolate import hermite_dense, locate_events
from .options import Cell, RunOptions, resolve_atol
from .prepare import ReferenceFailure, resolve_reference
from .registry import Unavailable, distribution, get_method, get_problem
from .sandbox import death, run_in_child
from .solve import as_number, guarded_solve, short
from .timing import (
    TimingRound,
    first_round_columns,
    limited_threads,
    needs_warm_up,
    pools,
    round_share,
    timed_runs,
)

#: distinct warning messages kept in a row
MAX_WARNINGS = 5


def row_base(cell: Cell) -> dict[str, Any]:
    """The identity of a cell's row: what every row has, whatever happened to the cell."""
    return {
        "key": cell.key,
        "problem": cell.problem,
        "params": json.dumps(dict(cell.params), sort_keys=True, default=str),
        "method": cell.method,
        "setting": cell.setting.label,
        "rtol": cell.setting.rtol,
        "atol": cell.setting.atol,
        "h": cell.setting.h,
        "method_distribution": _distribution("method", cell.method),
        "problem_distribution": _distribution("problem", cell.problem),
        "host": socket.gethostname(),  # the machine of the process that made the row: its timings are that one's
    }


def _distribution(kind: str, name: str) -> str | None:
    """The plugin distribution and version that registered ``name`` (``None``: registered at run time)."""
    try:
        return distribution(kind, name)
    except Exception:  # noqa: BLE001 - provenance is never a reason to lose a row
        return None


def _events_without_method(problem: Problem, solution: Solution, grid: np.ndarray) -> tuple[Solution, str]:
    """The events of the quantities of interest, for a method that does not locate them: on its dense
    output when it has one (``"dense"``), else on a cubic Hermite fit through the grid values
    (``"grid"``: then the QoI error measures that fit as much as the method)."""
    if solution.y_eval is None or not np.all(np.isfinite(solution.y_eval)):
        return solution, "none"
    if solution.dense is not None:
        dense, source = solution.dense, "dense"
    else:
        slopes = np.array([problem.rhs(t, y) for t, y in zip(grid, solution.y_eval)])
        dense, source = hermite_dense(grid, solution.y_eval, slopes), "grid"
    t_events, y_events = locate_events(tuple(q.event for q in problem.qoi), grid, solution.y_eval, dense)
    return dataclasses.replace(solution, t_events=t_events, y_events=y_events), source


def run_cell(cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None = None) -> dict[str, Any]:
    """Run one cell in this process and return its row (never raises for a method's or a problem's failure):
    its accuracy run and its first timing round (:func:`gear_harness.timing.round_share`), with the BLAS and
    OpenMP pools held at ``options.thread_limit`` threads (:func:`gear_harness.timing.limited_threads`).

    ``reference_failure``: the reference of the cell's problem could not be computed (by
    :func:`gear_harness.prepare.prepare_references`): the cell is solved and timed, its errors are not measured,
    and the row says why (``reference_status``, ``reference_message``)."""
    with limited_threads(options.thread_limit):
        return _run_cell(cell, options, reference_failure)


def _timing_target(problem: Problem, options: RunOptions) -> tuple[Problem, CallCounter]:
    """What the timing runs solve, and the counter their deadline is kept by: in a cell's own process the problem
    itself (the counting wrapper's overhead would favour methods with few calls; the alarm stops a solve); in
    this process, counted, so that the deadline stops a solve off the main thread, where there is no alarm."""
    counter = CallCounter()
    return (problem if options.isolate else instrument(problem, counter)), counter


def _run_cell(cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None) -> dict[str, Any]:
    row = row_base(cell)
    try:
        method = get_method(cell.method)
    except Exception as exc:  # noqa: BLE001
        return {**row, "status": str(Status.FAILED), "message": short(f"{type(exc).__name__}: {exc}")}
    if not isinstance(method, Unavailable):
        try:
            row.update(method_hash=method.fingerprint, method_description=short(method.description))
        except Exception as exc:  # noqa: BLE001 - a plugin's property that raises costs its own rows only
            return {**row, "status": str(Status.FAILED),
                    "message": short(f"method {cell.method!r}: its fingerprint or description raised "
                                     f"{type(exc).__name__}: {exc}")}
    try:
        problem = get_problem(cell.problem, **dict(cell.params))
    except Exception as exc:  # noqa: BLE001 - a factory that raises costs its own rows only
        return {**row, "problem_hash": unbuilt_fingerprint(cell.problem, cell.params), "status": str(Status.FAILED),
                "message": short(f"problem {cell.problem!r} could not be built: {type(exc).__name__}: {exc}")}
    row["params"] = json.dumps(dict(problem.params), sort_keys=True, default=str)
    row.update(problem_hash=problem.fingerprint, problem_description=short(problem.description),
               problem_citation=short(problem.citation))

    def ended(status: Status, message: str) -> dict[str, Any]:
        """The row of a cell that does not solve; its reference is never computed for it."""
        return {**row, "reference_hash": reference_identity_of(problem), "status": str(status),
                "message": short(message)}

    if isinstance(method, Unavailable):
        return ended(Status.UNAVAILABLE, method.reason)
    try:
        reason = method.availability()
    except Exception as exc:  # noqa: BLE001 - a plugin's hook that raises costs its own rows only
        return ended(Status.FAILED, f"method {cell.method!r}: its availability() raised {type(exc).__name__}: {exc}")
    if reason:
        return ended(Status.UNAVAILABLE, reason)
    try:
        reason = method.unsupported_reason(problem)
    except Exception as exc:  # noqa: BLE001
        return ended(Status.FAILED, f"method {cell.method!r}: its unsupported_reason() raised "
                                    f"{type(exc).__name__}: {exc}")
    if reason:
        return ended(Status.UNSUPPORTED, reason)
    setting = cell.setting
    span = problem.t_end - problem.t0
    if setting.h is not None:
        if not (setting.h > 0 and setting.h <= span):
            return ended(Status.FAILED, f"h={setting.h:g} is not allowed: 0 < h ≤ the span {span:g}")
        if span / setting.h > options.max_steps:
            return ended(Status.FAILED, f"h={setting.h:g} needs {span / setting.h:.3g} steps over the span {span:g}, "
                                        f"more than max_steps={options.max_steps}; allowed: h ≥ "
                                        f"{span / options.max_steps:.3g}")
    # only a cell that will solve resolves its reference (a computed one may take long the first time)
    reference: Reference | None | ReferenceFailure
    reference = reference_failure if reference_failure is not None else resolve_reference(problem, options)
    row["reference_hash"] = (reference.identity if isinstance(reference, references.ComputedReference)
                             else reference_identity_of(problem))
    if isinstance(reference, ReferenceFailure):
        row.update(reference_status=reference.status, reference_message=short(reference.message))
    atol = resolve_atol(problem, setting.rtol, setting.atol)
    row["atol_used"] = json.dumps(np.asarray(atol).tolist()) if atol is not None else None
    row["thread_limit"] = options.thread_limit
    counter = CallCounter()
    counted = instrument(problem, counter)
    grid = metrics.trajectory_grid(problem)
    events = tuple(q.event for q in problem.qoi) if method.capabilities.events else ()
    request = Request(rtol=setting.rtol, atol=atol, h=setting.h, t_eval=grid, events=events,
                      max_steps=options.max_steps)
    w0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:  # a problem's warnings belong in its row
        warnings.simplefilter("always")
        solution = guarded_solve(method, counted, counter, request, options.time_limit)
    row["wall_accuracy"] = time.perf_counter() - w0
    if caught:
        texts = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
        row["warnings"] = short("; ".join(texts[:MAX_WARNINGS]) + (f" (+{len(texts) - MAX_WARNINGS} more)"
                                                                     if len(texts) > MAX_WARNINGS else ""))
    row.update(_counters(solution, counter, method))
    if solution.setup_seconds is not None:  # the method's set-up (compiling, say), not part of wall_median
        row["setup_s"] = as_number(solution.setup_seconds)
    row.update(status=str(solution.status), message=short(solution.message), t_final=as_number(solution.t_final))
    try:  # a failure from here on is the harness's or the reference's, not the method's: keep the row
        if isinstance(reference, ReferenceFailure):
            raise references.ReferenceUnavailable(f"the reference could not be computed: {reference.message}")
        row.update(_accuracy(problem, reference, method, solution, grid, setting, atol))
    except Exception as exc:  # noqa: BLE001
        row["metrics_message"] = short(f"metrics not computed: {type(exc).__name__}: {exc}")
    if solution.status is Status.OK:
        timing_request = Request(rtol=setting.rtol, atol=atol, h=setting.h, max_steps=options.max_steps)
        timed, timed_counter = _timing_target(problem, options)
        # a solve that takes half the budget or more is its own warm-up: the accuracy run has just made it
        warm_up = needs_warm_up(row["wall_accuracy"], options)
        with warnings.catch_warnings():  # the accuracy run has recorded them already
            warnings.simplefilter("ignore")
            timing = timed_runs(method, timed, timed_counter, timing_request, options,
                                round_share(options, options.rounds, 1), warm_up)
        row.update(first_round_columns(timing, options))
    return row


def run_round(cell: Cell, options: RunOptions, planned: int, number: int, warm_up: bool = True) -> TimingRound:
    """Timing round ``number`` (2 to ``planned``) of a cell whose earlier rounds gave an ok row, in this process:
    a warm-up when ``warm_up`` (:func:`gear_harness.timing.later_round_warm_up`), then the round's share of the
    timing runs (:func:`gear_harness.timing.round_share`), with the pools held at ``options.thread_limit`` threads.
    Never raises for a method's or a problem's failure: the round then has a message and no samples."""
    with limited_threads(options.thread_limit):
        try:
            method = get_method(cell.method)
            problem = get_problem(cell.problem, **dict(cell.params))
            setting = cell.setting
            request = Request(rtol=setting.rtol, atol=resolve_atol(problem, setting.rtol, setting.atol),
                              h=setting.h, max_steps=options.max_steps)
        except Exception as exc:  # noqa: BLE001 - a round that cannot start is a message in the row
            return TimingRound(host=socket.gethostname(), message=short(f"{type(exc).__name__}: {exc}"))
        timed, counter = _timing_target(problem, options)
        with warnings.catch_warnings():  # round 1's accuracy run has recorded them
            warnings.simplefilter("ignore")
            return timed_runs(method, timed, counter, request, options, round_share(options, planned, number),
                              warm_up)


def _accuracy(problem: Problem, reference: Reference | None, method: Method, solution: Solution, grid: np.ndarray,
              setting: Setting, atol) -> dict[str, Any]:
    """The metrics of an accuracy run, with where the reference and the quantities of interest come from."""
    out: dict[str, Any] = {}
    if reference is not None:
        out.update(ref_kind=reference.kind, ref_error=reference.error, ref_source=short(reference.source))
    if problem.qoi:
        if method.capabilities.events:
            out["qoi_source"] = "method"
        else:
            solution, out["qoi_source"] = _events_without_method(problem, solution, grid)
    out.update(metrics.accuracy(problem, reference, solution, setting.rtol, atol))
    if "metrics_message" in out:
        out["metrics_message"] = short(out["metrics_message"])
    if reference is not None and math.isfinite(out.get("err_final", math.nan)):
        out["at_reference_accuracy"] = bool(reference.kind != "exact" and out["err_final"] <= reference.error)
    return out


def _counters(solution: Solution, counter: CallCounter, method: Method | None = None) -> dict[str, Any]:
    """Our counters: nfev from the harness's wrapper (none for a method that evaluates the problem through
    its own compiled form: the ``compiled_rhs`` trait); njev from it when the analytic Jacobian was used."""
    c = solution.counters.as_dict()
    compiled = bool(getattr(getattr(method, "capabilities", None), "compiled_rhs", False))
    c["nfev"] = None if compiled else counter.nfev
    if counter.njev > 0:
        c["njev"] = counter.njev
    return c


# ---------------------------------------------------------------------------------------------
# The cell in a sandboxed child
# ---------------------------------------------------------------------------------------------


def _child(conn, cell: Cell, options: RunOptions, reference_failure: ReferenceFailure | None) -> None:
    """In the child: the row of ``cell`` as JSON text, and the references it computed that the cache could not
    take (:func:`gear_harness.references.uncached`), for the parent to keep for the cells after it."""
    inherited = set(references.uncached())
    try:
        row = run_cell(cell, options, reference_failure)
    except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt … raised by a plugin
        row = fallback_row(cell, Status.FAILED, f"{type(exc).__name__} raised in the cell: {exc}")
    try:
        text = json.dumps(row, default=_jsonable)
    except Exception as exc:  # noqa: BLE001 - a value that cannot be stored
        text = json.dumps(fallback_row(cell, Status.FAILED, f"the cell's row cannot be stored: {exc}"))
    computed = {path: entry for path, entry in references.uncached().items() if path not in inherited}
    conn.send((text, computed))
    conn.close()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def fallback_row(cell: Cell, status: Status, message: str) -> dict[str, Any]:
    """The row of a cell that gave no row of its own (its process died or was killed, or the executor
    failed), with its fingerprints, so that a resumed run judges it like any other row: finished and
    current, unless its status is one that is retried (see :data:`gear_harness.store.RETRY_STATUSES`). The
    reference is read from the cache, never computed here."""
    try:
        current = definition_hashes(cell.problem, cell.params, cell.method)
    except Exception:  # noqa: BLE001
        current = Fingerprints(None, None, None)
    return {**row_base(cell), "status": str(status), "message": short(message), "problem_hash": current.problem,
            "method_hash": current.method, "reference_hash": current.reference}


def run_cell_isolated(cell: Cell, options: RunOptions,
                      reference_failure: ReferenceFailure | None = None) -> dict[str, Any]:
    """Run one cell in a sandboxed child process; a crash, a kill or a hang past the hard limit becomes a row.
    A reference the child computed and the cache could not take is kept here for the cells after it
    (:func:`gear_harness.references.adopt`): they are forked from this process and do not compute it again."""
    pools()  # found here, once, for the children to inherit
    kind, payload = run_in_child(_child, (cell, options, reference_failure), options.hard_limit,
                                 options.memory_limit or 0)
    if kind == "result":
        text, computed = payload
        references.adopt(computed)
        return json.loads(text)
    if kind == "timeout":
        return fallback_row(cell, Status.TIMEOUT, f"killed after {options.hard_limit:g} s (hard limit)")
    return fallback_row(cell, *death(payload, options.memory_limit or 0))


def _round_child(conn, cell: Cell, options: RunOptions, planned: int, number: int, warm_up: bool) -> None:
    try:
        timing = run_round(cell, options, planned, number, warm_up)
    except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt … raised by a plugin
        timing = TimingRound(host=socket.gethostname(), message=short(f"{type(exc).__name__} raised: {exc}"))
    conn.send(timing)
    conn.close()


def run_round_isolated(cell: Cell, options: RunOptions, planned: int, number: int,
                       warm_up: bool = True) -> TimingRound:
    """:func:`run_round` in a sandboxed child process; a crash or a hang past the hard limit is a round with a
    message, a kill from outside an interrupted round."""
    pools()  # found here, once, for the children to inherit
    kind, payload = run_in_child(_round_child, (cell, options, planned, number, warm_up), options.hard_limit,
                                 options.memory_limit or 0)
    if kind == "result":
        return payload
    if kind == "timeout":
        return TimingRound(message=f"killed after {options.hard_limit:g} s (hard limit)")
    status, message = death(payload, options.memory_limit or 0)
    return TimingRound(message=message, interrupted=status is Status.INTERRUPTED)
