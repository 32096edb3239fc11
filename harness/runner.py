"""Running the matrix problems × methods × settings: every cell, round by round, into the store.

A *cell* is one (problem with its parameters, method, setting) (:mod:`gear_harness.options`). For each cell the
runner does

1. an **accuracy run**: the solve with ``t_eval`` (the trajectory grid) and the events of the problem's
   quantities of interest; the metrics of :mod:`gear_harness.metrics` come from it (:mod:`gear_harness.cell`);
2. **timing runs** with error computation off (no grid, no events): one warm-up, then repeats until
   ``repeats`` runs or ``time_budget`` seconds, whichever comes first (at least one); median, minimum
   and interquartile range of the wall time (``time.perf_counter``) and the median CPU time
   (``time.process_time``) are recorded with the repeat count and every sample (``wall_samples``,
   ``cpu_samples``). The garbage collector is off while a run is timed, and the BLAS and OpenMP pools
   are held at ``thread_limit`` threads (one by default) in every solve of the cell (:mod:`gear_harness.timing`).

With ``rounds`` R > 1 the timing is interleaved over the matrix, as asv does: round 1 is the cell's run
above with its share of the repeats and the budget (:func:`gear_harness.timing.round_share`); once every cell has
had its round 1, round 2 times again each cell whose row is ok, in the same order, each in a process of its own
(a warm-up unless the solve is long, :func:`gear_harness.timing.later_round_warm_up`, then its share), and so on
to round R. A change of load on the machine then falls on the samples of every cell alike, instead of on the
cells that happened to run during it. Each round's samples are added to the row
(:func:`gear_harness.timing.add_round`), which is handed on (stored) after every round, so a finished round is
never lost; a later round that fails keeps the row with a ``timing_message``.

Every cell is isolated: by default it runs in a sandboxed child process (:mod:`gear_harness.sandbox`), so an
exception, a NaN, a step limit, a time limit or even a crash of a C extension becomes a row with a status and a
message, and the run goes on. The cells are dispatched through a ``concurrent.futures.Executor``
(:mod:`gear_harness.dispatch`: serial by default, the best for timing; ``jobs > 1`` runs that many cells at
once), so another engine can be plugged in (:mod:`gear_harness.executors`: Dask distributed). Computed references
are prepared first (:mod:`gear_harness.prepare`).

This module holds :func:`execute` (the cells round by round over an executor) and :func:`run_matrix` (the whole
run, with the store); it re-exports the run model and the names the command line and the API take from it.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Executor, Future
from typing import Any

from .cell import fallback_row, run_cell, run_cell_isolated, run_round, run_round_isolated
from .core import Status
from .dispatch import CellLost, current_executor, dispatch, executor_for, use_executor
from .fingerprint import Fingerprints, changed, method_fingerprint, reference_identity_of, unbuilt_fingerprint
from .options import (
    MIN_MEMORY_LIMIT,
    BuiltProblems,
    Cell,
    Matrix,
    RunOptions,
    default_memory_limit,
    physical_memory,
    problem_key,
    with_memory_limit,
)
from .prepare import ReferenceFailure, prepare_references
from .sandbox import MAX_WAIT, begin_run
from .timing import TimingRound, add_round, later_round_warm_up, rounds_left

__all__ = [
    "MAX_WAIT", "MIN_MEMORY_LIMIT", "Cell", "CellLost", "Matrix", "RunOptions", "default_memory_limit", "execute",
    "physical_memory", "prepare_references", "problem_key", "run_cell", "run_matrix", "use_executor",
    "with_memory_limit",
]


def execute(
    cells: Iterable[Cell],
    options: RunOptions,
    on_row: Callable[[dict[str, Any]], None],
    jobs: int = 1,
    executor: Executor | None = None,
    progress: bool = True,
    claim: Callable[[Cell], bool] | None = None,
    reference_failures: dict[str, ReferenceFailure] | None = None,
    partial: Mapping[str, dict[str, Any]] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> None:
    """Run ``cells`` round by round and hand a cell's row to ``on_row`` as soon as each of its rounds is done.

    Round 1 of a cell is its run (:func:`gear_harness.cell.run_cell`); rounds 2 to ``options.rounds`` time again
    each cell whose row is ok (:func:`gear_harness.cell.run_round`, :func:`gear_harness.timing.add_round`), and
    every round goes through the cells in their order before the next begins (a cell's next round waits for its
    last). ``on_row`` is called after every round with the whole row so far (a store replaces the older one).
    ``partial``: the rows, by key, of cells whose first rounds were done by an earlier run
    (:func:`gear_harness.timing.rounds_left`): they take only the rounds they still have to run, their own
    ``rounds_planned``. A later round that is interrupted leaves the row as it was (a resumed run goes on).

    At most ``jobs`` cell rounds are in flight at once (:func:`gear_harness.dispatch.dispatch`); ``executor``
    defaults to the one of :func:`gear_harness.dispatch.use_executor`, else
    :class:`~gear_harness.dispatch.SerialExecutor` for one job and a thread pool (each thread waiting on its cell's
    child process) for more. A cell the executor lost (:class:`~gear_harness.dispatch.CellLost`) gets an
    *interrupted* row. ``claim(cell)``, when given, is asked just before each round of a cell starts; a cell it
    refuses (another run holds it, or has finished it) is skipped from there on. ``reference_failures``:
    :func:`gear_harness.prepare.prepare_references`' failures, by :func:`gear_harness.options.problem_key`.
    ``on_progress(done, total)`` is called as each cell round ends or is passed over, ``total`` the cell rounds
    planned.
    """
    from tqdm import tqdm

    cells = list(cells)
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs={jobs!r} must be an integer ≥ 1")
    begin_run()
    options = with_memory_limit(options, jobs)
    failures = reference_failures or {}
    rows: dict[str, dict[str, Any]] = dict(partial or {})
    executor, own = executor_for(jobs, executor if executor is not None else current_executor())
    work, timing_work = (run_cell_isolated, run_round_isolated) if options.isolate else (run_cell, run_round)
    span = {cell.key: (range(1, options.rounds + 1) if cell.key not in rows else
                       range(rows[cell.key]["rounds"] + 1, rows[cell.key]["rounds_planned"] + 1)) for cell in cells}
    last = max((numbers.stop - 1 for numbers in span.values()), default=0)
    queue = deque((cell, number) for number in range(1, last + 1) for cell in cells if number in span[cell.key])
    total = len(queue)
    bar = tqdm(total=total, unit="cell" if options.rounds == 1 and not rows else "round", delay=1.0,
               disable=not progress or None, dynamic_ncols=True)
    busy: set[str] = set()
    ended = 0

    def passed() -> None:
        nonlocal ended
        ended += 1
        bar.update()
        if on_progress is not None:
            on_progress(ended, total)

    def next_job():
        """The next cell round due (a cell's round waits for its last; a round not due is passed over)."""
        while queue and queue[0][0].key not in busy:
            cell, number = queue.popleft()
            row = rows.get(cell.key)
            due = row is None if number == 1 else row is not None and row.get("rounds") == number - 1 \
                and rounds_left(row) > 0
            if not due or (claim is not None and not claim(cell)):
                passed()
                continue
            bar.set_postfix_str(f"{cell.problem} {cell.method} {cell.setting.label}"
                                + (f" round {number}" if number > 1 else ""), refresh=False)
            busy.add(cell.key)
            if number == 1:
                return work, (cell, options, failures.get(cell.problem_key)), (cell, number)
            return timing_work, (cell, options, row["rounds_planned"], number,
                                 later_round_warm_up(row, options)), (cell, number)
        return None

    def on_done(tag: tuple[Cell, int], future: Future) -> None:
        cell, number = tag
        busy.discard(cell.key)
        row = _first_round(cell, future) if number == 1 else _later_round(rows[cell.key], future, number)
        if row is not None:
            rows[cell.key] = row
            on_row(row)
        passed()

    try:
        dispatch(next_job, on_done, jobs, executor, own)
    finally:
        bar.close()


def _first_round(cell: Cell, future: Future) -> dict[str, Any]:
    """The row of a cell's round 1 (its run), however the executor ended it."""
    try:
        return future.result()
    except CellLost as exc:
        return fallback_row(cell, Status.INTERRUPTED, f"interrupted: {exc}; a resumed run runs it again")
    except Exception as exc:  # noqa: BLE001 - an executor failure is still a row
        return fallback_row(cell, Status.FAILED, f"the executor failed: {type(exc).__name__}: {exc}")


def _later_round(row: dict[str, Any], future: Future, number: int) -> dict[str, Any] | None:
    """``row`` with the timing round ``number`` the executor ended added (:func:`gear_harness.timing.add_round`);
    ``None`` when the round was interrupted (the row stays as it was, with the rounds it holds)."""
    try:
        timing = future.result()
    except CellLost:
        return None
    except Exception as exc:  # noqa: BLE001 - an executor failure is a message in the row
        timing = TimingRound(message=f"the executor failed: {type(exc).__name__}: {exc}")
    return None if timing.interrupted else add_round(row, timing, number)


def current_fingerprints(cells: Iterable[Cell], built: BuiltProblems) -> dict[str, Fingerprints]:
    """Today's fingerprints of each cell, by key, from the run's problems as built once (``built``) and each method
    fingerprinted once; the reference's identity is read from the cache, never computed. A problem that cannot be
    built has its :func:`gear_harness.fingerprint.unbuilt_fingerprint` and no reference identity."""
    methods: dict[str, str | None] = {}
    problems: dict[str, tuple[str | None, str | None]] = {}
    out: dict[str, Fingerprints] = {}
    for cell in cells:
        if cell.problem_key not in problems:
            problem = built.get(cell.problem, cell.params)
            problems[cell.problem_key] = ((problem.fingerprint, reference_identity_of(problem)) if problem is not None
                                          else (unbuilt_fingerprint(cell.problem, cell.params), None))
        if cell.method not in methods:
            methods[cell.method] = method_fingerprint(cell.method)
        problem_hash, reference = problems[cell.problem_key]
        out[cell.key] = Fingerprints(problem_hash, methods[cell.method], reference)
    return out


def run_matrix(
    matrix: Matrix,
    db: str | os.PathLike | None = None,
    options: RunOptions = RunOptions(),
    jobs: int = 1,
    force: bool = False,
    executor: Executor | None = None,
    progress: bool = True,
    on_progress: Callable[[int, int], None] | None = None,
):
    """Run every cell of ``matrix`` not yet finished in the store at ``db`` and return the DataFrame of
    all the matrix's rows (old and new). Each row is committed as each of its rounds ends; ``force`` reruns
    finished cells. A finished cell that is stale (its problem, method or reference changed since, see
    :mod:`gear_harness.fingerprint`) is rerun, and so is one whose status is retried (unavailable, interrupted).
    A current ok row whose timing rounds were cut short (an interrupted run, :func:`gear_harness.timing.rounds_left`)
    takes only the rounds it has left, interleaved with the cells run now: its earlier samples are kept, never taken
    again.

    What the run did is in the frame's ``attrs``: ``"ran"`` the keys of the cells run now (or timed again),
    ``"skipped"`` those already finished (not rerun), ``"held"`` those another run held or finished meanwhile
    (a refused claim). ``on_progress(done, total)``, when given, is called as each cell round to run ends (or
    is refused), ``total`` the number of cell rounds planned (the number of cells with one round).

    Each problem is built once in this process (:class:`gear_harness.options.BuiltProblems`, under the cells' time
    and memory limits, :func:`gear_harness.options.build_problem`) for the cells, the references and the
    fingerprints; each cell builds its own in its process. The cells of a problem whose factory hung, crashed or
    raised ``SystemExit`` or the like are not run: their rows have its status and message. Computed references
    missing from the cache are computed first, each in its own process
    (:func:`gear_harness.prepare.prepare_references`). Each cell is claimed in the store just before each of its
    rounds starts (:meth:`gear_harness.store.Store.claim`): a concurrent run on the same database skips the cells
    this one holds or has finished, and takes over those whose owner died."""
    from .provenance import provenance
    from .store import DEFAULT_DB, RETRY_STATUSES, Store

    built = BuiltProblems(options.time_limit, with_memory_limit(options, 1).memory_limit or 0)
    cells = matrix.cells(built)
    begin_run()
    with Store(db or DEFAULT_DB) as store:
        failures = prepare_references(cells, options, built)
        # after the references: a reference is part of what makes a stored row current (read from the cache)
        current = current_fingerprints(cells, built)
        done = store.finished()
        todo = []
        for cell in cells:
            stored = done.get(cell.key)
            if force or stored is None or stored[1] in RETRY_STATUSES or _is_stale(stored[0], current[cell.key]):
                todo.append(cell)
        todo_keys = {c.key for c in todo}
        # a problem whose factory hung, crashed or raised SystemExit & co. here: its cells are not run (each would
        # do it again), they get its failure as their rows
        broken = {c.key: failure for c in todo if (failure := built.failure(c.problem, c.params)) is not None
                  and failure.fatal}
        kept_ok = [c.key for c in cells if c.key not in todo_keys and done[c.key][1] == str(Status.OK)]
        partial = {key: row for key, row in store.rows(kept_ok).items() if rounds_left(row) > 0}
        since = store.last_run_id()
        run_id = store.start_run(provenance())
        ran: dict[str, None] = {}
        held: list[str] = []

        def put(row: dict[str, Any]) -> None:
            store.put(row, run_id)
            ran[row.get("key")] = None

        def claim(cell: Cell) -> bool:
            if store.claim(cell.key, run_id, since):
                return True
            if cell.key not in ran:  # a later round refused: the cell ran here all the same
                held.append(cell.key)
            return False

        try:
            for cell in todo:
                if cell.key in broken and claim(cell):
                    put(fallback_row(cell, Status(broken[cell.key].status), broken[cell.key].message))
            execute([c for c in cells if (c.key in todo_keys or c.key in partial) and c.key not in broken], options,
                    put, jobs=jobs,
                    executor=executor, progress=progress, claim=claim, reference_failures=failures,
                    partial=partial, on_progress=on_progress)
        except BaseException:
            try:  # a claim left behind is taken over later anyway: never mask the first error
                store.release(run_id)
            except Exception:  # noqa: BLE001
                pass
            raise
        store.release(run_id)
        frame = store.frame(keys=[c.key for c in cells])
        frame.attrs["ran"] = list(ran)
        frame.attrs["held"] = held
        frame.attrs["skipped"] = [c.key for c in cells if c.key not in todo_keys and c.key not in ran
                                  and c.key not in held]
        return frame


def _is_stale(stored: Fingerprints, current: Fingerprints) -> bool:
    """True when the stored row was computed from other definitions than the current ones, or when the
    problem or the method cannot be built here (the cell runs again and its row says why)."""
    return current.problem is None or current.method is None or bool(changed(stored, current))
