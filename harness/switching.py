"""Restarting a solve at the switches of a problem, for any method that can stop at an event.

A problem's ``switches`` (:attr:`~gear_harness.core.Problem.switches`) are the surfaces g(t, y) = 0 where
its right-hand side has a kink or a jump. A method that steps across one carries the kink in the
history its step-size control and its multistep formulas are built on, and loses order there.
:func:`restarted_solve` integrates such a problem in segments instead, as the computed references do
(:mod:`gear_harness.references`, item 4):

1. Each segment is a copy of the problem (``dataclasses.replace``: the same, instrumented, ``rhs`` and
   ``jac``, parameters, switches and any attributes of a subclass) that starts at the state where the
   last one stopped, solved by ``method`` with the switches as terminal events
   (:class:`~gear_harness.core.Event` ``terminal=True``, the ``terminal_events`` trait) and the request's
   own events after them. It stops at the first crossing of a switch.
2. The direction rule: after crossing switch i, the next segment watches switch i only in the direction
   in which g can come back to 0, the sign of g just before the crossing (the opposite of the direction
   watched when it was watched one way; else on the segment's dense output half-way through it, or at its
   start when it has none); the zero it stopped at sits at the new start. The other switches are watched
   in their own ``direction``.
3. Stitching: ``y_eval`` on ``request.t_eval`` from each segment's rows on its own part of the grid (a
   segment is asked only for the times from its start on); the request's own events, their zeros
   concatenated across segments; ``dense`` piecewise over the segments' when every segment gives one;
   ``setup_seconds`` the first segment's (a method's set-up is paid once).
4. Counters are the sums over the segments; a counter any segment reports as ``None`` stays ``None``.
   ``request.max_steps`` is a budget for all segments together (each segment gets what is left; with a
   method that reports no ``nsteps`` each segment gets all of it).
5. A failed segment gives a Solution with its status, its message prefixed with the segment and the time
   it started at, the state where it stopped and the output so far. More than :data:`MAX_SEGMENTS` segments
   (a trajectory that chatters on a switch) give status ``failed``, never a hang.
6. A problem without switches is just ``method.solve(problem, request)``; a method without the
   ``terminal_events`` trait cannot be restarted: ``ValueError`` naming it and the methods that can.

:class:`RestartedMethod` is the same as a method; the registry gives it as ``"<name>+restart"``
(:func:`gear_harness.registry.get_method`) without listing it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from pathlib import Path

import numpy as np

from .core import Counters, Event, Method, Problem, Request, Solution, Status
from .fingerprint import definition_hash

#: the most segments one solve may take (a trajectory chattering on a switch), as for the references
MAX_SEGMENTS = 100_000
#: the suffix of a restarted method's name
RESTART_SUFFIX = "+restart"


def restarted_solve(method: Method, problem: Problem, request: Request) -> Solution:
    """Solve ``problem`` with ``method``, restarting at each crossing of ``problem.switches`` (see the
    module docstring for the segments, the direction rule, the stitching and the counters)."""
    if not problem.switches:
        return method.solve(problem, request)
    if not method.capabilities.terminal_events:
        raise ValueError(not_restartable(method.name))
    switches, own = problem.switches, tuple(request.events)
    t_eval = None if request.t_eval is None else np.asarray(request.t_eval, dtype=float)
    stitched = _Stitched(problem.n, t_eval, len(own))
    directions = [e.direction for e in switches]
    t, y = problem.t0, np.array(problem.y0, dtype=float)
    for segment in range(1, MAX_SEGMENTS + 1):
        steps_left = request.max_steps - (stitched.counters.nsteps or 0)
        if steps_left <= 0:
            return stitched.solution(Status.FAILED, f"step limit reached: max_steps={request.max_steps} over "
                                     f"{segment - 1} segments at t={t:.8g}", t, y)
        watched = tuple(Event(e.name, e.fun, d, terminal=True) for e, d in zip(switches, directions))
        part = dataclasses.replace(problem, y0=y, t_span=(t, problem.t_end))
        grid = None if t_eval is None else t_eval >= t
        asked = dataclasses.replace(request, events=watched + own, max_steps=steps_left,
                                    t_eval=None if grid is None or not grid.any() else t_eval[grid])
        solution = method.solve(part, asked)
        stitched.add(solution, grid, t, len(switches))
        # a failure that does not say where it stopped is taken to have stopped where it started
        t_stop = float(solution.t_final) if math.isfinite(solution.t_final) else t
        y_stop = y if solution.y_final is None else np.array(solution.y_final, dtype=float)
        if solution.status is not Status.OK:
            return stitched.solution(solution.status, f"segment {segment} (from t={t:.8g}): {solution.message}",
                                     t_stop, y_stop)
        hit = _stopping_event(watched + own, solution, t_stop)
        if t_stop >= problem.t_end or (hit is not None and hit >= len(switches)):
            # the end, or one of the request's own events, when one is terminal: the solve ends there
            return stitched.solution(Status.OK, "", t_stop, y_stop)
        if hit is None:  # stopped short with nothing to restart at: a broken stop, not a result
            return stitched.solution(Status.FAILED, f"segment {segment} (from t={t:.8g}) stopped at t={t_stop:.8g}, "
                                     f"before t_end={problem.t_end:.8g}, at no terminal event: {method.name} broke "
                                     "the terminal-event contract", t_stop, y_stop)
        directions = [e.direction for e in switches]
        directions[hit] = _side_before(watched[hit], t, y, t_stop, solution) or directions[hit]
        t, y = t_stop, y_stop
    return stitched.solution(Status.FAILED, f"more than {MAX_SEGMENTS} segments: the trajectory chatters on a "
                             f"switch (at t={t:.8g})", t, y)


def _stopping_event(events: tuple[Event, ...], solution: Solution, t_stop: float) -> int | None:
    """The index of the terminal event a segment stopped at: the terminal event whose last zero is
    ``t_final`` (the contract, :class:`~gear_harness.core.Method` item 4); ``None`` when none is (the
    segment reached t_end)."""
    for index, (event, times) in enumerate(zip(events, solution.t_events)):
        if event.terminal and len(times) and float(times[-1]) == t_stop:
            return index
    return None


def _side_before(switch: Event, t0: float, y0: np.ndarray, t_hit: float, solution: Solution) -> float:
    """The sign of the switch's g just before the segment crossed it. Watched in one direction, the zero
    kept was a crossing that way, so g came from the other side. Watched both ways: half-way through the
    segment on its dense output, else at its start (no zero of that switch lies between, or the segment
    would have stopped there, and the start is not on it: after a crossing it is watched one way); 0 when
    neither tells."""
    if switch.direction:
        return -float(np.sign(switch.direction))
    if solution.dense is not None:
        middle = 0.5 * (t0 + t_hit)
        return float(np.sign(switch.fun(middle, np.asarray(solution.dense(middle), dtype=float))))
    return float(np.sign(switch.fun(t0, y0)))


class _Stitched:
    """The output of the segments so far: ``y_eval`` rows, the request's own events, counters, dense."""

    def __init__(self, n: int, t_eval: np.ndarray | None, n_events: int):
        self.n, self.t_eval = n, t_eval
        self.y_eval = None if t_eval is None else np.full((t_eval.size, n), np.nan)
        self.t_events: list[list[np.ndarray]] = [[] for _ in range(n_events)]
        self.y_events: list[list[np.ndarray]] = [[] for _ in range(n_events)]
        self.counters = Counters(nfev=0, njev=0, nlu=0, nsteps=0, nreject=0, nfev_backend=0)
        self.pieces: list[tuple[float, object]] | None = []
        self.setup_seconds: float | None = None
        self.segments = 0

    def add(self, solution: Solution, grid: np.ndarray | None, t0: float, n_switches: int) -> None:
        self.segments += 1
        if self.segments == 1:
            self.setup_seconds = solution.setup_seconds
        self.counters = Counters(**{name: None if total is None or value is None else total + value
                                    for (name, total), value in zip(self.counters.as_dict().items(),
                                                                    solution.counters.as_dict().values())})
        if self.y_eval is not None and grid is not None and grid.any() and solution.y_eval is not None:
            rows = np.flatnonzero(grid)
            reached = self.t_eval[rows] <= solution.t_final
            self.y_eval[rows[reached]] = np.asarray(solution.y_eval, dtype=float)[reached]
        for k in range(len(self.t_events)):
            if n_switches + k < len(solution.t_events):
                self.t_events[k].append(np.asarray(solution.t_events[n_switches + k], dtype=float))
                self.y_events[k].append(np.asarray(solution.y_events[n_switches + k], dtype=float).reshape(-1, self.n))
        if self.pieces is not None:
            self.pieces = None if solution.dense is None else self.pieces + [(t0, solution.dense)]

    def solution(self, status: Status, message: str, t_final: float, y_final: np.ndarray | None) -> Solution:
        t_events = tuple(np.concatenate(parts) if parts else np.array([]) for parts in self.t_events)
        y_events = tuple(np.concatenate(parts) if parts else np.empty((0, self.n)) for parts in self.y_events)
        dense = _PiecewiseDense(self.pieces) if self.pieces else None
        return Solution(status=status, message=message, t_final=t_final, y_final=y_final, y_eval=self.y_eval,
                        t_events=t_events, y_events=y_events, counters=self.counters, dense=dense,
                        setup_seconds=self.setup_seconds)


class _PiecewiseDense:
    """``dense(t)`` over the segments: each time from the segment it falls in (the later one at a restart
    time, where both give the same state); a scalar gives shape (n,), an array (len(t), n)."""

    def __init__(self, pieces: list[tuple[float, object]]):
        self.starts = np.array([start for start, _ in pieces])
        self.denses = [dense for _, dense in pieces]

    def __call__(self, t):
        times = np.atleast_1d(np.asarray(t, dtype=float))
        which = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, len(self.denses) - 1)
        values = np.array([np.asarray(self.denses[k](s), dtype=float) for k, s in zip(which, times)])
        return values if np.ndim(t) else values[0]


def not_restartable(name: str) -> str:
    """Why the method ``name`` has no restarted form, with the methods that have one."""
    from .registry import terminal_event_methods

    return (f"method {name!r} cannot stop at an event (it has no terminal_events trait), so it cannot restart at "
            f"the switches; methods that can: {', '.join(terminal_event_methods()) or 'none'}")


class RestartedMethod(Method):
    """``base`` restarted at the switches of each problem (:func:`restarted_solve`): named
    ``"<base>+restart"``, with the base's capabilities, citation and version; its availability and what
    it does not fit are the base's, and it does not fit a problem without switches. Its fingerprint combines
    the base's with this module's own source, so that a change to either marks its rows stale. ``ValueError``
    when ``base`` lacks the ``terminal_events`` trait."""

    def __init__(self, base: Method):
        if not base.capabilities.terminal_events:
            raise ValueError(not_restartable(base.name))
        self.base = base
        self.name = f"{base.name}{RESTART_SUFFIX}"
        self.capabilities = base.capabilities
        self.description = (f"{base.description}; restarted at every crossing of the problem's switches (the kinks "
                            "of its right-hand side), so that no step carries a kink")
        self.citation = base.citation
        self.version = base.version

    def solve(self, problem: Problem, request: Request) -> Solution:
        return restarted_solve(self.base, problem, request)

    def availability(self) -> str | None:
        return self.base.availability()

    def unsupported_reason(self, problem: Problem) -> str | None:
        """The base's reason, or, for a problem without switches, that there is nothing to restart at (the
        restarted form would be the base itself, a row computed twice)."""
        if not problem.switches:
            return (f"{problem.name} has no switches (no kink in its right-hand side): {self.name} would be "
                    f"{self.base.name} itself")
        return self.base.unsupported_reason(problem)

    @property
    def fingerprint(self) -> str:
        """The base's fingerprint with a hash of this module's own source (not of the harness modules it
        imports: as a built-in method's covers its own package, an edit of the registry or the core must not
        make every restarted row stale)."""
        return definition_hash(self.name, self.base.fingerprint, _own_source_hash())


@functools.lru_cache(maxsize=1)
def _own_source_hash() -> str:
    """A hash of this module's source file, read from disk."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]

