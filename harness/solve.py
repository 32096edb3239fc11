"""The guarded solve: one call of a method that never raises, under a time limit, checked against the contract.

:func:`guarded_solve` arms the cell's alarm (:func:`armed`, a ``SIGALRM`` backstop behind the counting wrapper's
deadline, :mod:`gear_harness.instrument`), calls :meth:`gear_harness.core.Method.solve`, and turns what can go
wrong into a failed :class:`~gear_harness.core.Solution`: an exception (with where it was raised), a time-out (also
one a foreign solver turned into an error of its own), a memory limit reached, a non-finite state, and a breach of
the method contract (:func:`contract_breach`, :func:`counter_breach`). :func:`limited` is the same alarm as a
guard of a reference's solves. :func:`short` is how a message is stored in a row.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .core import Counters, Method, Problem, Request, Solution, Status
from .instrument import CallCounter, CellTimeout, ProblemBreach
from .sandbox import memory_limit, memory_text
from .text import clean_text

if TYPE_CHECKING:
    from .references import Guard

#: the longest message kept in a row (a plugin may return megabytes)
MAX_MESSAGE = 2000
#: a complex state is taken as real when no imaginary part exceeds this fraction of the largest magnitude
IMAGINARY_TOLERANCE = 1e-14


def short(message: object) -> str:
    """A message as stored: clean text (:func:`gear_harness.text.clean_text`), at most :data:`MAX_MESSAGE`
    characters."""
    text = clean_text(message if isinstance(message, str) else str(message))
    if len(text) > MAX_MESSAGE:
        text = text[:MAX_MESSAGE] + f" … ({len(text) - MAX_MESSAGE} more characters)"
    return text


class _Alarm:
    """Raises :class:`CellTimeout` in the main thread after a number of seconds, and remembers that it
    did (a foreign solver may swallow the exception raised inside its right-hand side callback)."""

    fired = False

    def start(self, seconds: float) -> None:
        self.fired = False
        signal.signal(signal.SIGALRM, self._ring)
        signal.setitimer(signal.ITIMER_REAL, seconds)

    def stop(self) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)

    def _ring(self, signum, frame):
        self.fired = True
        raise CellTimeout("time limit reached")


_ALARM = _Alarm()


@contextlib.contextmanager
def armed(seconds: float):
    """The block under the cell's alarm, ``seconds`` from now: armed in the main thread only (signals are
    delivered there), the alarm's ``fired`` reset first and read after the block;
    disarmed on leaving the block, however it is left."""
    use_alarm = threading.current_thread() is threading.main_thread()
    _ALARM.fired = False
    if use_alarm:
        _ALARM.start(seconds)
    try:
        yield
    finally:
        if use_alarm:
            _ALARM.stop()


def timed_out(limit: float, counters: Counters = Counters()) -> Solution:
    """The failed solution of a solve stopped after ``limit`` seconds."""
    return Solution.failure(Status.TIMEOUT, f"time limit of {limit:g} s reached", counters=counters)


def guarded_solve(method: Method, problem: Problem, counter: CallCounter, request: Request, limit: float) -> Solution:
    """One solve that never raises: exceptions, time-outs, NaNs and breaches of the method contract
    (:func:`contract_breach`) become a failed Solution."""
    counter.reset(deadline=time.perf_counter() + limit)
    y0_before = np.array(problem.y0, copy=True)
    try:
        with armed(limit + 1.0):  # the counter's deadline stops it first; the alarm is the backstop
            solution = method.solve(problem, request)
    except CellTimeout:
        return timed_out(limit)
    except Exception as exc:  # noqa: BLE001 - a failing method is a row, never a crash
        if isinstance(counter.error, ProblemBreach):
            return problem_breach(counter.error)
        cause = counter.error or exc
        # the alarm may ring inside a C extension's callback, which turns it into another exception (Cython:
        # "SystemError: … returned a result with an exception set"): the cell timed out all the same
        if isinstance(cause, CellTimeout) or _ALARM.fired:
            return timed_out(limit)
        where = traceback.extract_tb(cause.__traceback__)[-1] if cause.__traceback__ else None
        at = f" (at {os.path.basename(where.filename)}:{where.lineno})" if where else ""
        limit_bytes = memory_limit()
        if isinstance(cause, MemoryError) and limit_bytes:
            return Solution.failure(Status.FAILED, f"memory limit of {memory_text(limit_bytes)} reached: "
                                                   f"MemoryError: {cause}{at}")
        return Solution.failure(Status.FAILED, f"{type(cause).__name__}: {cause}{at}")
    if isinstance(counter.error, CellTimeout) or _ALARM.fired:
        counters = solution.counters if isinstance(solution, Solution) and isinstance(solution.counters, Counters) \
            else Counters()
        return timed_out(limit, counters)
    if isinstance(counter.error, ProblemBreach):  # whatever the method made of it (it may have gone on)
        return problem_breach(counter.error)
    if isinstance(solution, Solution) and solution.message is None:  # taken as no message
        solution = dataclasses.replace(solution, message="")
    if (isinstance(solution, Solution) and solution.status is Status.OK and solution.y_final is not None
            and _non_finite(solution.y_final)):
        return dataclasses.replace(solution, status=Status.DIVERGED, message="non-finite state")
    if (isinstance(solution, Solution) and isinstance(solution.status, Status) and solution.status is not Status.OK
            and counter.error is not None and isinstance(solution.message, str) and not solution.message.strip()):
        # the backend swallowed the exception its right-hand side callback raised: that is the message
        solution = dataclasses.replace(solution, message=f"{type(counter.error).__name__}: {counter.error}")
    broken = contract_breach(problem, request, solution, y0_before)
    if broken:
        counters = solution.counters if isinstance(solution, Solution) and isinstance(solution.counters, Counters) \
            and not counter_breach(solution.counters) else Counters()
        return Solution.failure(Status.FAILED, f"{method.name} broke its contract: {broken}", counters=counters)
    return real_states(solution)


def problem_breach(breach: ProblemBreach) -> Solution:
    """The failed solution of a solve stopped because the problem's functions broke its contract (``breach``
    names the problem and how)."""
    return Solution.failure(Status.FAILED, f"the problem broke its contract: {breach}")


def real_states(solution: Solution) -> Solution:
    """``solution`` with a complex ``y_final``/``y_eval`` whose imaginary parts are negligible (which
    :func:`contract_breach` lets pass) as their real parts, so that the metrics measure what was computed."""
    changes = {name: np.real(value) for name in ("y_final", "y_eval")
               if isinstance(value := getattr(solution, name), np.ndarray) and np.iscomplexobj(value)}
    return dataclasses.replace(solution, **changes) if changes else solution


def as_number(value: Any) -> float:
    """``value`` as a float, NaN when it is not a number (``t_final`` of a failure may be anything)."""
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _non_finite(values: Any) -> bool:
    try:
        return not bool(np.all(np.isfinite(np.asarray(values))))  # complex too, without a cast
    except (TypeError, ValueError):
        return False  # not numbers: the contract check says so


def counter_breach(counters: Any) -> str | None:
    """What is wrong with a solution's counters (each ``None`` or an integer ≥ 0), or ``None``."""
    if not isinstance(counters, Counters):
        return f"counters are a {type(counters).__name__}, not a gear_harness.Counters"
    for name, value in counters.as_dict().items():
        if value is None:
            continue
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            return f"counter {name}={value!r} is not an integer (a counter it cannot give is None)"
        if value < 0:
            return f"counter {name}={value!r} is negative"
    return None


def contract_breach(problem: Problem, request: Request, solution: Solution, y0_before: np.ndarray) -> str | None:
    """What is wrong with a returned solution, or ``None`` (the contract of :class:`gear_harness.core.Method`).

    A state (``y_final``, ``y_eval``) is a NumPy array of real numbers: a complex one passes only when its
    imaginary parts are negligible (:data:`IMAGINARY_TOLERANCE`; :func:`real_states` then drops them).
    ``setup_seconds`` is ``None`` or a finite number ≥ 0."""
    if not isinstance(solution, Solution):
        return f"solve() returned a {type(solution).__name__}, not a Solution"
    if not isinstance(solution.status, Status):
        return f"status {solution.status!r} is not a gear_harness.Status"
    if not (np.shape(problem.y0) == y0_before.shape and np.array_equal(problem.y0, y0_before, equal_nan=True)):
        return "it wrote into problem.y0 (a method must not change the problem)"
    if not isinstance(solution.message, str):
        return f"message {solution.message!r} is not a str"
    broken = counter_breach(solution.counters) or _setup_breach(solution.setup_seconds)
    if broken:
        return broken
    if solution.status is not Status.OK:
        if not solution.message.strip():
            return f"status {solution.status} with an empty message (a failure must say why)"
        return None
    broken = _state_breach("y_final", solution.y_final, (problem.n,))
    if broken:
        return broken
    if not isinstance(solution.t_final, (int, float, np.floating, np.integer)) or isinstance(solution.t_final, bool):
        return f"t_final={solution.t_final!r} is not a number"
    if not math.isclose(solution.t_final, problem.t_end, rel_tol=1e-12, abs_tol=1e-300):
        return f"status ok but t_final={solution.t_final!r} is not t_end={problem.t_end!r}"
    if request.t_eval is not None:
        broken = _state_breach("y_eval", solution.y_eval, (len(request.t_eval), problem.n))
        if broken:
            return broken
        if not np.all(np.isfinite(solution.y_eval)) and np.all(np.isfinite(solution.y_final)):
            return "status ok but y_eval holds NaN or Inf (a method that diverged must say so)"
    return None


def _setup_breach(seconds: Any) -> str | None:
    """What is wrong with ``setup_seconds`` (``None`` or a finite number ≥ 0), or ``None``."""
    if seconds is None:
        return None
    if isinstance(seconds, (bool, np.bool_)) or not isinstance(seconds, (int, float, np.integer, np.floating)):
        return (f"setup_seconds={seconds!r} is a {type(seconds).__name__}, not a number (allowed: a finite number "
                "≥ 0, or None for no set-up)")
    try:
        allowed = math.isfinite(seconds) and seconds >= 0
    except OverflowError:  # an int beyond any float
        allowed = False
    if not allowed:
        return f"setup_seconds={seconds!r} is not allowed (allowed: a finite number ≥ 0, or None for no set-up)"
    return None


def _state_breach(name: str, values: Any, shape: tuple[int, ...]) -> str | None:
    """What is wrong with the state ``values`` (a NumPy array of real numbers of ``shape``), or ``None``; NaN
    and Inf are another check's (:func:`guarded_solve` calls a non-finite ``y_final`` diverged)."""
    if not isinstance(values, np.ndarray):
        return (f"{name} is a {type(values).__name__}, not a NumPy array" if values is not None
                else f"{name} is None, expected an array of shape {shape}")
    if np.shape(values) != shape:
        return f"{name} has shape {np.shape(values)}, expected {shape}"
    kind = values.dtype.kind
    if kind == "c":
        imaginary = float(np.max(np.abs(values.imag), initial=0.0))
        largest = float(np.max(np.abs(values), initial=0.0))
        if not imaginary <= IMAGINARY_TOLERANCE * largest:  # NaN parts are not negligible either
            return (f"{name} is complex with imaginary parts up to {imaginary:.3g} (a state is real; imaginary parts "
                    f"within {IMAGINARY_TOLERANCE:g} of the largest magnitude are dropped)")
    elif kind not in "fiu":
        return f"{name} holds {values.dtype} values, not real numbers"
    return None


def limited(limit: float) -> Guard:
    """A guard (:data:`gear_harness.references.Guard`) that stops a reference solve after ``limit`` seconds."""

    def guard(solve: Callable[[], Solution]) -> Solution:
        try:
            with armed(limit):
                solution = solve()
        except CellTimeout:
            return timed_out(limit)
        except Exception:
            if _ALARM.fired:  # a foreign solver turned the alarm's exception into one of its own
                return timed_out(limit)
            raise
        return timed_out(limit) if _ALARM.fired else solution

    return guard
