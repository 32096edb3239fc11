"""Frequency-response sweeps of the gear pair (eq. 9): up- and down-sweeps of Ω with continuation.

Kahraman & Singh (J. Sound Vib. 142 (1990) 49–75; 146 (1991) 135–156) describe the steady response of
eq. 9 over the mesh frequency ratio Ω = ω_mesh / ω_n: a softening resonance whose up- and down-sweep
branches part (hysteresis, with a jump on each branch), contact loss (single-sided impacts, x < 1 at
times) and back-side impacts (double-sided, x < −1), period doubling and chaos. This module computes
such a sweep point by point, as a Python API (this module solves; the pieces it stands on are their own
modules, whose names it re-exports: the spec and the point in :mod:`~gear_harness.studies.sweep_spec`, the
classification and the jumps in :mod:`~gear_harness.studies.response`, the store in
:mod:`~gear_harness.studies.sweep_store`; each point runs in the engine's sandbox,
:mod:`gear_harness.sandbox`, dispatched as cells are, :mod:`gear_harness.dispatch`):

1. :class:`SweepSpec` says what to sweep: the problem (``"gear-pair"``) and its fixed parameters, the
   swept parameter (Ω by default), its start, stop and step, the direction, the settling and measured
   forcing periods, the method and its tolerances.
2. :func:`run_sweep` solves one problem per parameter value, each from the end state of the previous one
   (continuation), and classifies its measured window (:func:`classify_response`) into a
   :class:`SweepPoint`: amplitude, RMS, mean, min and max of x, the contact regime, the period of the
   response in forcing periods from its Poincaré samples, the samples themselves, the end state.
3. :func:`detect_jumps` compares an up- and a down-sweep: the hysteresis intervals where the branches
   part, and the abrupt changes of amplitude (the jumps) on each branch.
4. :func:`run_sweeps` runs several sweeps side by side (and the points of a sweep without continuation),
   on a pool of child processes or on Dask workers (:mod:`gear_harness.executors`).
5. :class:`SweepStore` keeps the points, one row each as it is finished, with the fingerprints of the
   definitions they were computed with, so that a rerun of the same spec keeps the current ones and
   solves the rest. It is a separate SQLite file (``results/sweeps.sqlite``,
   :func:`sweep_db_beside` the results database) with its own schema version, on the engine's sweep store
   (:mod:`gear_harness.points`: the results store's checks, errors and read-only opening); the results
   store's schema is left as it is, so every harness that reads ``results/harness.sqlite`` still opens it.

Symbols (those of :mod:`gear_harness.problems.gear_pair`): τ dimensionless time, x the dynamic
transmission error over the half backlash b, x' = dx/dτ, Ω the mesh frequency ratio; the forcing period
is T = 2π/Ω (the mesh stiffness k(τ) and the transmission error both vary at Ω).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import hashlib
import inspect
import math
import os
import signal
import socket
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass

import numpy as np

from ..core import Method, Problem, Request, Status
from ..dispatch import CellLost, dispatch, executor_for
from ..instrument import CallCounter, instrument
from ..options import default_memory_limit, resolve_atol
from ..registry import Unavailable, get_method, get_problem
from ..sandbox import begin_run, descendants, interrupted, run_in_child, signal_name
from ..solve import guarded_solve
from ..switching import RESTART_SUFFIX
from .response import (
    ABRUPT_FRACTION,
    DOUBLE_SIDED,
    MAX_PERIOD,
    NO_IMPACT,
    NOT_PERIODIC,
    PERIOD_TOL,
    REL_TOL,
    SINGLE_SIDED,
    AbruptChange,
    Jump,
    ResponseSummary,
    abrupt_changes,
    classify_response,
    contact_regime,
    detect_jumps,
    response_period,
)
from .sweep_spec import (
    DEFAULT_PARAMETER,
    INVALID,
    SweepPoint,
    SweepSpec,
    canonical,
    output_grid,
    sweep_values,
)
from .sweep_store import DEFAULT_SWEEP_DB, SweepStore, sweep_db_beside

#: seconds after which a point run in a child process of its own (:func:`solve_point_isolated`) is killed
POINT_HARD_LIMIT = 900.0

#: the progress callback of the enclosing :func:`sweep_progress` block
_PROGRESS: contextvars.ContextVar[Callable[[int, int], None] | None] = contextvars.ContextVar(
    "gear_harness_sweep_progress", default=None)


@contextlib.contextmanager
def sweep_progress(on_progress: Callable[[int, int], None] | None):
    """Within the block, :func:`run_sweeps` (and so :func:`run_sweep`, and a study that calls them, such as
    :func:`gear_harness.studies.dynamics.run_dynamics`) reports its progress to ``on_progress(done, total)`` when
    it is given no ``on_progress`` of its own; ``None`` reports none. What ``gear-harness dynamics`` shows its
    progress with, without a parameter through every study."""
    token = _PROGRESS.set(on_progress)
    try:
        yield on_progress
    finally:
        _PROGRESS.reset(token)


def current_progress() -> Callable[[int, int], None] | None:
    """The progress callback of the enclosing :func:`sweep_progress` block (None outside one): for a study that
    solves points itself (:func:`solve_point`), to report them as :func:`run_sweeps` does (``(0, total)`` first,
    then ``(done, total)`` after each)."""
    return _PROGRESS.get()


# ---------------------------------------------------------------------------------------------
# Running a sweep
# ---------------------------------------------------------------------------------------------


def _point_problem(spec: SweepSpec, value: float, start: tuple[float, float] | None) -> Problem:
    """The problem of one point: the family at ``value`` with the spec's fixed parameters and periods, from
    ``start`` = (x0, x'0) (None: the problem's own). ``ValueError`` when the factory refuses it."""
    params = {**spec.fixed_params, spec.parameter: value, "settle_periods": spec.settle_periods,
              "periods": spec.measured_periods}
    if start is not None:
        params.update(x0=start[0], v0=start[1])
    return get_problem(spec.problem, **params)


def _point_method(spec: SweepSpec) -> Method | Unavailable:
    """The method a point is solved with: ``spec.method``, or its restarted form ``<method>+restart``
    (:mod:`gear_harness.switching`) with ``restart_at_switches``."""
    return get_method(f"{spec.method}{RESTART_SUFFIX}" if spec.restart_at_switches else spec.method)


def point_fingerprint(problem: Problem, method: Method) -> str:
    """What a point was computed with: the problem's fingerprint (its code, parameters, start state and span),
    the method's, and a hash of the code that classifies its window (:func:`classify_response` and the
    functions it calls, :func:`output_grid`), as ``"<problem>:<method>:<classifier>"``."""
    return f"{problem.fingerprint}:{method.fingerprint}:{_classifier_hash()}"


@functools.lru_cache(maxsize=1)
def _classifier_hash() -> str:
    """A hash of the source of the functions that turn a solution into a point's numbers."""
    text = "".join(inspect.getsource(f) for f in (classify_response, contact_regime, response_period, output_grid))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def current_fingerprint(spec: SweepSpec, point: SweepPoint) -> str:
    """Today's fingerprint of a stored point: its problem rebuilt from its value and start state (the
    previous point's end state when it was continued), and the spec's method; ``""`` when the problem cannot
    be built today (as for an ``"invalid"`` point) or the method is unavailable."""
    return _fingerprint_at(spec, point.value, point.start_state if point.continued else None)[1]


def _fingerprint_at(spec: SweepSpec, value: float,
                    start: tuple[float, float] | None) -> tuple[Problem | None, str]:
    """The problem of a point at ``value`` from ``start`` and its :func:`point_fingerprint` today: ``(None,
    "")`` when the problem cannot be built, ``(problem, "")`` when the method is unknown or unavailable."""
    try:
        problem = _point_problem(spec, value, start)
    except (ValueError, KeyError):
        return None, ""
    try:
        method = _point_method(spec)
    except (ValueError, KeyError):
        return problem, ""
    return problem, "" if isinstance(method, Unavailable) else point_fingerprint(problem, method)


def solve_point(spec: SweepSpec, index: int, value: float, start: tuple[float, float] | None) -> SweepPoint:
    """One point: the problem at ``value`` from ``start`` = (x0, x'0) (None: the problem's own x0, v0),
    solved and classified. A problem the factory refuses (a value or the continued state out of its
    range, a span above its MAX_CYCLES) is an ``"invalid"`` point with the factory's message. The solve is the
    runner's guarded call (:func:`gear_harness.solve.guarded_solve`, with :data:`POINT_HARD_LIMIT` seconds), so a
    point is held to the method contract as a cell is: a method that raises, times out or returns a solution that
    breaks the contract (:func:`gear_harness.solve.contract_breach`: not a Solution, ``y_eval`` of another shape,
    not an array of real numbers, …) is a ``"failed"`` point whose message says so; another failed solve
    is a point with the solve's status and message. Never raises for any of them. The warnings of a solve that
    fails are dropped (the point's message says why; the overflows on its way there are noise); those of an ok
    solve are issued again, once each. The point carries its
    :func:`point_fingerprint` and the host that solved it (the caller that stores it adds the commit)."""
    host = socket.gethostname()
    try:
        problem = _point_problem(spec, value, start)
    except ValueError as exc:
        origin = (f"from the previous point's end state x={start[0]!r}, x'={start[1]!r}: " if start is not None
                  else "")
        return SweepPoint(index=index, value=value, status=INVALID, message=f"{origin}{exc}",
                          start_state=tuple(start) if start is not None else (math.nan, math.nan),
                          continued=start is not None, host=host)
    x0, v0 = (float(a) for a in problem.y0)
    try:
        method = _point_method(spec)
    except (ValueError, KeyError) as exc:  # <method>+restart of a method that cannot stop at the switches
        return SweepPoint(index=index, value=value, status=INVALID, start_state=(x0, v0), continued=start is not None,
                          message=f"restart_at_switches: {exc}", host=host)
    if isinstance(method, Unavailable):
        return SweepPoint(index=index, value=value, status=INVALID, start_state=(x0, v0), continued=start is not None,
                          message=f"method {spec.method!r} is unavailable: {method.reason}", host=host)
    period = 2.0 * math.pi / float(problem.params[DEFAULT_PARAMETER])
    # gear-pair says where its window starts; another family's is its last measured periods
    settle_time = float(getattr(problem, "settle_time", problem.t_end - spec.measured_periods * period))
    grid = output_grid(settle_time, problem.t_end, spec.measured_periods, spec.points_per_period)
    atol = resolve_atol(problem, spec.rtol, spec.atol)
    counter = CallCounter()
    common = {"index": index, "value": value, "start_state": (x0, v0), "continued": start is not None,
              "fingerprint": point_fingerprint(problem, method), "host": host}
    request = (Request(h=spec.h, t_eval=grid) if spec.h is not None
               else Request(rtol=spec.rtol, atol=atol, t_eval=grid))
    began = time.perf_counter()
    # the runner's guarded call: exceptions, a time-out, a non-finite state and breaches of the method contract
    # (gear_harness.solve.contract_breach: y_eval not a real array of shape (len(grid), n), …) are a failed
    # solution, as they are a failed cell; an ok solution's y_eval is then real (negligible imaginary parts dropped)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solution = guarded_solve(method, instrument(problem, counter), counter, request, POINT_HARD_LIMIT)
    if solution.status is Status.OK:  # a failed point's message says why; the overflows on its way there are noise
        for w in {(str(w.message), w.category, w.filename, w.lineno): w for w in caught}.values():
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    common.update(nfev=counter.nfev, nsteps=solution.counters.nsteps, wall_s=time.perf_counter() - began)
    if solution.status is not Status.OK:
        return SweepPoint(status=solution.status.value, message=solution.message, **common)
    y = np.asarray(solution.y_eval, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):  # finite states so large that their sums overflow: below
        summary = classify_response(y[:, 0], y[:, 1], spec.points_per_period, tol=spec.period_tol,
                                    max_period=spec.max_period)
    if not all(math.isfinite(getattr(summary, name)) for name in ("amplitude", "rms", "mean")):
        return SweepPoint(status=Status.DIVERGED.value, message=f"the response overflows: |x| reaches "
                          f"{float(np.max(np.abs(y[:, 0]))):.3g}, its mean or RMS is not a finite number", **common)
    return SweepPoint(status=Status.OK.value, message=solution.message, end_state=(float(y[-1, 0]), float(y[-1, 1])),
                      **dataclasses.asdict(summary), **common)


def _fallback_point(spec: SweepSpec, index: int, value: float, start: tuple[float, float] | None, status: str,
                    message: str) -> SweepPoint:
    """The point of a solve that gave none (its process crashed, hung or raised outside the method): with the
    fingerprint and start state it would have had, so that a rerun judges it as it judges a solved point."""
    problem, fingerprint = _fingerprint_at(spec, value, start)
    if problem is not None:
        start_state = tuple(float(a) for a in problem.y0)
    else:
        start_state = tuple(start) if start is not None else (math.nan, math.nan)
    return SweepPoint(index=index, value=value, status=status, message=message, continued=start is not None,
                      start_state=start_state, fingerprint=fingerprint, host=socket.gethostname())


def solve_point_here(spec: SweepSpec, index: int, value: float, start: tuple[float, float] | None) -> SweepPoint:
    """:func:`solve_point` in this process (a serial sweep), with the processes the point started ended with it
    (those in sessions of their own too, as long as they are still this process's descendants): what a method
    leaves running would outlive the sweep and hold its output open."""
    before = set(descendants(os.getpid()))
    try:
        return solve_point(spec, index, value, start)
    finally:
        for pid in descendants(os.getpid()):
            if pid not in before:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
                with contextlib.suppress(OSError):
                    os.waitpid(pid, os.WNOHANG)


def _point_child(conn, spec: SweepSpec, index: int, value: float, start: tuple[float, float] | None) -> None:
    """In the point's sandboxed child: :func:`solve_point`, sent back as JSON."""
    try:
        point = solve_point(spec, index, value, start)
    except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt, MemoryError … in the point
        point = _fallback_point(spec, index, value, start, Status.FAILED.value,
                                f"{type(exc).__name__} raised in the point's process: {exc}")
    conn.send(point.to_json())
    conn.close()


def solve_point_isolated(spec: SweepSpec, index: int, value: float, start: tuple[float, float] | None,
                         hard_limit: float = POINT_HARD_LIMIT, memory_limit: int = 0) -> SweepPoint:
    """:func:`solve_point` in a sandboxed child process (:func:`gear_harness.sandbox.run_in_child`, as a cell runs
    in: the same limits, signals, kill of its process group and record of the children in flight): what
    side-by-side points run (on the local pool's threads or on a Dask worker). ``memory_limit``: bytes of address
    space the child may add (0: none), as a cell's (:class:`gear_harness.options.RunOptions`). A child that gives
    no point within ``hard_limit`` seconds is killed: a ``"timeout"`` point; one that crashes is a ``"failed"``
    point (both with the fingerprint a solved point would have, so that a rerun keeps them as it keeps a failed
    solve); one killed from outside (a kill, the OOM killer) is an ``"interrupted"`` point, which :func:`run_sweeps`
    does not store."""
    kind, payload = run_in_child(_point_child, (spec, index, value, start), hard_limit, memory_limit)
    if kind == "result":
        return SweepPoint.from_json(payload)
    if kind == "timeout":
        return _fallback_point(spec, index, value, start, Status.TIMEOUT.value,
                               f"killed after {hard_limit:g} s (hard limit)")
    if interrupted(payload):
        return _fallback_point(spec, index, value, start, Status.INTERRUPTED.value,
                               f"the point's process was killed by {signal_name(-payload)} from outside; a rerun "
                               "solves it again")
    how = f"crashed with {signal_name(-payload)}" if payload is not None and payload < 0 else f"exited ({payload})"
    return _fallback_point(spec, index, value, start, Status.FAILED.value,
                           f"the point's process {how} without giving a point")


def current_points(spec: SweepSpec, stored: Sequence[SweepPoint]) -> dict[int, SweepPoint]:
    """The stored points of ``spec`` that are current, by index: of the spec's values, with today's
    :func:`current_fingerprint`, and not interrupted. With continuation only the leading run 0, 1, … k of
    such points counts, each started where the one before it ended (the problem's own state after a point
    that was not solved): a point after a stale one started from a state that is no longer the one computed."""
    values = spec.values()
    out: dict[int, SweepPoint] = {}
    for point in sorted(stored, key=lambda p: p.index):
        fits = (0 <= point.index < len(values) and round(point.value, 9) == round(values[point.index], 9)
                and point.status != Status.INTERRUPTED.value and point.fingerprint == current_fingerprint(spec, point))
        if spec.continuation:
            expected = _next_start(out[point.index - 1]) if point.index > 0 and point.index - 1 in out else None
            chained = point.continued == (expected is not None) and (
                expected is None or tuple(point.start_state) == tuple(expected))
            if not fits or point.index != len(out) or not chained:
                break
        if fits:
            out[point.index] = point
    return out


def run_sweep(spec: SweepSpec, *, db: SweepStore | str | os.PathLike | None = None,
              on_point: Callable[[SweepPoint], None] | None = None, jobs: int = 1,
              executor: Executor | None = None,
              on_progress: Callable[[int, int], None] | None = None) -> list[SweepPoint]:
    """The points of ``spec``, in sweep order, with continuation (unless ``spec.continuation`` is off).

    1. :func:`sweep_values` checks the spec against the registry (``ValueError``/``RuntimeError`` before
       any solve).
    2. The first point starts from the problem's x0, x'0; each next one from the previous point's end
       state (x, x') at τ_end. Every point's time starts at τ = 0 with the forcing's phase 0, and its span
       is settle + measured whole forcing periods, so the state at τ_end of one point has the forcing
       phase 0 of the next: the continuation is consistent. (Only the mesh terms are in phase: an external
       load F_aT at Ω_T ≠ Ω restarts its phase at each point.) Without continuation every point starts
       from the problem's x0, x'0.
    3. Each point's problem is ``get_problem(spec.problem, <parameter>=value, x0=…, v0=…,
       settle_periods=…, periods=…, **fixed)``, solved by ``get_method(spec.method).solve(problem,
       Request(rtol, atol or problem.atol_for(rtol), t_eval=grid))``, grid as in :func:`output_grid`
       (with ``restart_at_switches``, by ``<method>+restart``, :mod:`gear_harness.switching`).
    4. A point that fails (the factory refuses it, e.g. an end state beyond the problem's STATE_LIMIT, or
       the solve fails) is kept, with its status and message; the next point starts again from the
       problem's x0, x'0, and the sweep goes on.
    5. ``db`` (a :class:`SweepStore` or the path of one): each point is stored as it is finished; a rerun of
       the same spec keeps the stored points that are current (:func:`current_points`) and solves the rest.
       ``on_point`` is called with each new point after it is stored (an exception there stops the sweep,
       with the points so far stored).
    ``jobs``/``executor``/``on_progress``: as for :func:`run_sweeps` (which this is, for one spec).
    """
    each = None if on_point is None else (lambda _spec, point: on_point(point))
    return run_sweeps([spec], db=db, on_point=each, jobs=jobs, executor=executor, on_progress=on_progress)[0]


@dataclass(frozen=True)
class Unfinished:
    """A sweep of :func:`run_sweeps` that ended without all its points: ``spec``, why it stopped (``reason``: a
    point lost with its worker, a point's process killed from outside, a failure of the executor), and the indices
    of the points it does not have (``missing``, in sweep order) of its ``total``. Its points so far are stored;
    a rerun of the same spec keeps them and solves the missing ones. Nothing is to be concluded from it that needs
    the whole branch (where an up- and a down-sweep part)."""

    spec: SweepSpec
    reason: str
    missing: tuple[int, ...]
    total: int

    def missing_text(self) -> str:
        """``"point 2 (Omega 0.74)"``, ``"points 2–10 (Omega 0.44 … 0.6)"``, ``"points 1, 4–5 (Omega 0.42, …)"``."""
        values = self.spec.values()
        runs: list[list[int]] = []
        for index in self.missing:
            if runs and index == runs[-1][-1] + 1:
                runs[-1].append(index)
            else:
                runs.append([index])
        indices = ", ".join(f"{run[0]}" if len(run) == 1 else f"{run[0]}–{run[-1]}" for run in runs)
        shown = [f"{values[i]:g}" for i in self.missing]
        if len(runs) == 1 and len(shown) > 1:
            shown_text = f"{shown[0]} … {shown[-1]}"
        elif len(shown) > 6:
            shown_text = f"{', '.join(shown[:3])} … {shown[-1]}"
        else:
            shown_text = ", ".join(shown)
        noun = "point" if len(self.missing) == 1 else "points"
        return f"{noun} {indices} ({self.spec.parameter} {shown_text})"

    def describe(self) -> str:
        """One line: which sweep, how many of its points it has, why it stopped and which points it misses."""
        spec = self.spec
        return (f"sweep {spec.direction} {spec.parameter} {spec.start:g} → {spec.stop:g} ({spec.method}) stopped "
                f"after {self.total - len(self.missing)} of {self.total} points ({self.reason}); missing: "
                f"{self.missing_text()}")


@dataclass
class _Cursor:
    """Where one sweep of :func:`run_sweeps` stands: its points so far by index, the indices still to solve
    (in sweep order), the points in flight, and whether it was stopped (a point lost with its worker)."""

    spec: SweepSpec
    values: tuple[float, ...]
    points: dict[int, SweepPoint]
    todo: list[int]
    in_flight: int = 0
    stopped: str = ""

    def ready(self) -> bool:
        if self.stopped or not self.todo:
            return False
        return not self.spec.continuation or self.in_flight == 0

    def start_of(self, index: int) -> tuple[float, float] | None:
        if not self.spec.continuation or index == 0:
            return None
        return _next_start(self.points[index - 1])


def run_sweeps(specs: Sequence[SweepSpec], *, db: SweepStore | str | os.PathLike | None = None,
               on_point: Callable[[SweepSpec, SweepPoint], None] | None = None, jobs: int = 1,
               executor: Executor | None = None, hard_limit: float = POINT_HARD_LIMIT,
               memory_limit: int | None = None,
               on_unfinished: Callable[[Unfinished], None] | None = None,
               on_progress: Callable[[int, int], None] | None = None) -> list[list[SweepPoint]]:
    """The points of several sweeps, each in sweep order (one list per spec, as :func:`run_sweep` gives it),
    run side by side.

    What is independent runs at once, up to ``jobs`` points in flight: the sweeps (directions, models,
    parameter values) run side by side, and within a sweep without continuation every point; a sweep with
    continuation has one point in flight at a time, since each starts from the previous one's end state.
    Where they run: with one job and no ``executor``, here, one after the other (:func:`solve_point_here`: what
    a point starts ends with it; the points are the same
    whichever way they ran, bar ``wall_s`` and ``host``); with ``jobs > 1``, each point in a child process
    of its own (:func:`solve_point_isolated`) on a pool of ``jobs`` threads; with an ``executor``
    (:mod:`gear_harness.executors`: Dask), as one task per point on its workers. Every point is stored here
    as it comes back, with this checkout's commit, so that a lost worker loses only its points in flight:
    a sweep whose point was lost (or interrupted) stops, the others go on, and a rerun resumes it.
    A call of the executor that fails otherwise (not the method: :func:`solve_point` makes a failing method a
    point) stops its sweep the same way. A sweep that ends without all its points is an :class:`Unfinished`, given
    to ``on_unfinished`` when there is one and a warning (its :meth:`Unfinished.describe`) otherwise; its list then
    holds the points it has. The continued sweeps get the free slots
    first (each is a chain, the longest path of the run). ``hard_limit``/``memory_limit``: the seconds and bytes
    of address space a point's child process may take (``memory_limit`` None: the runner's default for
    ``jobs`` cells, :func:`gear_harness.options.default_memory_limit`; 0: none; not applied to points run
    here, serially). ``on_point(spec, point)`` is called with each new point after it is stored (``spec`` as
    :func:`canonical` makes it). ``on_progress(done, total)`` (default: the one of an enclosing
    :func:`sweep_progress` block, if any): ``total`` the points this call solves (those of every spec not stored
    and current already), called once with ``done`` 0 before the first solve, then after each point is stored
    and given to ``on_point`` (a sweep that stops early leaves ``done`` short of ``total``). All specs are checked
    (:func:`sweep_values`) before any solve; a spec given twice is run once.
    """
    if not (isinstance(jobs, int) and not isinstance(jobs, bool) and jobs >= 1):
        raise ValueError(f"jobs={jobs!r} must be an integer ≥ 1")
    from ..provenance import git_commit

    specs = [canonical(spec) for spec in specs]
    for spec in specs:
        sweep_values(spec)
    begin_run()
    store = SweepStore(db) if isinstance(db, (str, os.PathLike)) else db
    commit = git_commit() or ""
    cursors: dict[str, _Cursor] = {}
    for spec in specs:
        if spec.key not in cursors:
            stored = current_points(spec, store.points(spec)) if store is not None else {}
            values = spec.values()
            cursors[spec.key] = _Cursor(spec, values, stored, [i for i in range(len(values)) if i not in stored])
    if on_progress is None:
        on_progress = _PROGRESS.get()
    total = sum(len(cursor.todo) for cursor in cursors.values())
    done = [0]
    executor, own = executor_for(jobs, executor)
    work = solve_point_here if own and jobs == 1 else solve_point_isolated
    if memory_limit is None:
        memory_limit = default_memory_limit(jobs) or 0
    extra = () if work is solve_point_here else (hard_limit, memory_limit)
    # the continued sweeps first: each is a chain of points, one at a time
    order = sorted(cursors.values(), key=lambda cursor: not cursor.spec.continuation)
    def next_job():
        """The next point that may start: of the first sweep in ``order`` that is ready."""
        for cursor in order:
            if cursor.ready():
                index = cursor.todo.pop(0)
                cursor.in_flight += 1
                args = (cursor.spec, index, cursor.values[index], cursor.start_of(index), *extra)
                return work, args, (cursor, index)
        return None

    def on_done(tag: tuple[_Cursor, int], future: Future) -> None:
        """Store an ended point, or stop its sweep when the point was lost or interrupted."""
        cursor, index = tag
        cursor.in_flight -= 1
        try:
            point = future.result()
        except CellLost as exc:
            cursor.stopped = f"point {index} lost: {exc}"
            return
        except Exception as exc:  # noqa: BLE001 - the executor (or the harness) failed, not the method
            cursor.stopped = f"point {index}: the executor failed: {type(exc).__name__}: {exc}"
            return
        if point.status == Status.INTERRUPTED.value:
            cursor.stopped = f"point {index}: {point.message}"
            return
        point = dataclasses.replace(point, commit=commit)
        if store is not None:
            store.put(cursor.spec, point)
        cursor.points[index] = point
        if on_point is not None:
            on_point(cursor.spec, point)
        done[0] += 1
        if on_progress is not None:
            on_progress(done[0], total)

    if on_progress is not None:
        on_progress(0, total)
    try:
        dispatch(next_job, on_done, jobs, executor, own)
    finally:
        if store is not None and store is not db:
            store.close()
    for cursor in cursors.values():
        missing = tuple(i for i in range(len(cursor.values)) if i not in cursor.points)
        if not missing:
            continue
        unfinished = Unfinished(cursor.spec, cursor.stopped or "not every point was run", missing, len(cursor.values))
        if on_unfinished is not None:
            on_unfinished(unfinished)
        else:
            warnings.warn(f"{unfinished.describe()}; run it again to resume", stacklevel=2)
    return [[cursors[spec.key].points[i] for i in sorted(cursors[spec.key].points)] for spec in specs]


def _next_start(point: SweepPoint) -> tuple[float, float] | None:
    """Where the point after ``point`` starts: its end state, or the problem's own (None) after a failure."""
    return point.end_state if point.ok else None


__all__ = [
    "ABRUPT_FRACTION", "DEFAULT_SWEEP_DB", "DOUBLE_SIDED", "INVALID", "MAX_PERIOD", "NOT_PERIODIC", "NO_IMPACT",
    "PERIOD_TOL", "POINT_HARD_LIMIT", "REL_TOL", "RESTART_SUFFIX", "SINGLE_SIDED", "AbruptChange", "Jump",
    "ResponseSummary", "SweepPoint", "SweepSpec", "SweepStore", "Unfinished", "abrupt_changes", "canonical",
    "classify_response", "contact_regime", "current_fingerprint", "current_points", "current_progress",
    "detect_jumps", "output_grid", "point_fingerprint", "response_period", "run_sweep", "run_sweeps", "solve_point",
    "solve_point_here", "solve_point_isolated", "sweep_db_beside", "sweep_progress", "sweep_values",
]
