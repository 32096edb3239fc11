"""Counting the work a method does, stopping it when its time is up, and holding the problem to its contract.

:func:`instrument` returns a copy of a problem whose ``rhs``, ``jac`` and second-order ``accel`` count
their calls and check a deadline. Every method sees only the instrumented problem, so ``nfev`` and
``njev`` are counted the same way for all of them, whatever their backend reports. The same wrappers check
what the problem's functions must not do (:class:`ProblemBreach`): write into their arguments, or return a
Jacobian of another shape than ``(n, n)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from .core import Problem

#: how many right-hand side calls pass between two looks at the clock
CLOCK_EVERY = 32
#: how many right-hand side calls pass between two checks that the call left its arguments as they were (a
#: divisor of :data:`CLOCK_EVERY`: the clock is read on a checked call)
CHECK_EVERY = 8


class CellTimeout(Exception):
    """Raised inside a right-hand side call when the cell's time limit has passed."""


class ProblemBreach(Exception):
    """Raised inside a call of a problem's function that broke the problem's contract
    (:class:`gear_harness.core.Problem`): it wrote into its argument, or its Jacobian has the wrong shape.
    The breach is the problem's, not the method's: the runner's row names it whatever the method made of it."""


@dataclass
class CallCounter:
    """Calls of the problem's functions during one solve, and the first exception one of them raised.

    ``error`` keeps that exception because foreign solvers (CVODE) turn it into an error code or a
    ``SystemError`` of their own; the runner reports the original (a :class:`ProblemBreach` whatever the method
    returned, since a method may catch it and go on).
    """

    nfev: int = 0
    njev: int = 0
    deadline: float = float("inf")
    error: BaseException | None = None

    def reset(self, deadline: float = float("inf")) -> None:
        self.nfev = self.njev = 0
        self.deadline = deadline
        self.error = None


def instrument(problem: Problem, counter: CallCounter) -> Problem:
    """``problem`` with its functions wrapped to count calls in ``counter``, to raise :class:`CellTimeout` once
    ``counter.deadline`` (a ``time.perf_counter`` value) has passed, and to raise :class:`ProblemBreach` when a
    function writes into its arguments or a Jacobian is not of shape ``(n, n)``.

    This is the one counting wrapper of the harness; no method wraps the problem's functions again. Its cost
    per call of ``rhs`` and ``accel`` is one Python frame, an attribute increment and a comparison: at every
    :data:`CHECK_EVERY`-th call only, the wrapper also keeps the bytes of each NumPy array argument and compares
    them after the call (another type, a method's own, is not checked), and at every :data:`CLOCK_EVERY`-th
    reads the clock. A function that writes into its argument at each call is caught at its
    :data:`CHECK_EVERY`-th call; one that writes only now and then may be caught later or not at all. Checking
    every call would cost 0.4 µs a call on the pendulum and 5.5 µs on the 8192-unknown Brusselator, 6 to 9 % of
    a cell (rk4, scipy-rk45); every 8th call costs less than the noise of the measurement (±3 %). ``jac``, rare
    and costly, is checked (and the clock read) at every call. Each wrapper has its function's arity (``*args``
    costs a tuple per call)."""
    rhs, jac = problem.rhs, problem.jac
    name, n = problem.name, problem.n

    def time_up() -> None:
        counter.error = counter.error or CellTimeout("time limit reached")
        raise counter.error

    def record(exc: BaseException) -> None:
        counter.error = counter.error or exc

    def breach(message: str) -> None:
        """Raise the breach, which the counter keeps over any other error (the method may have caught that)."""
        exc = ProblemBreach(message)
        if not isinstance(counter.error, ProblemBreach):
            counter.error = exc
        raise exc

    def wrote(function: str, argument: str) -> None:
        breach(f"the {function} of problem {name!r} wrote into its argument {argument} (a problem's functions "
               "must not change their arguments: they are the method's state)")

    def counted_rhs(t, y):
        counter.nfev += 1
        if counter.nfev % CHECK_EVERY:
            try:
                return rhs(t, y)
            except Exception as exc:
                record(exc)
                raise
        return checked_rhs(t, y)

    def checked_rhs(t, y):
        if counter.nfev % CLOCK_EVERY == 0 and perf_counter() > counter.deadline:
            time_up()
        before = y.tobytes() if type(y) is np.ndarray else None
        try:
            out = rhs(t, y)
        except Exception as exc:
            record(exc)
            raise
        if before is not None and y.tobytes() != before:
            wrote("rhs", "y")
        return out

    def counted_jac(t, y):
        counter.njev += 1
        if perf_counter() > counter.deadline:
            time_up()
        before = y.tobytes() if type(y) is np.ndarray else None
        try:
            out = jac(t, y)
        except Exception as exc:
            record(exc)
            raise
        if before is not None and y.tobytes() != before:
            wrote("jac", "y")
        shape = _shape(out)
        if shape != (n, n):
            breach(f"the jac of problem {name!r} returned a matrix of shape {shape}, expected {(n, n)} (df/dy of "
                   f"its {n} unknowns)")
        return out

    changes = {"rhs": _looks_through(counted_rhs, rhs),
               "jac": _looks_through(counted_jac, jac) if jac is not None else None}
    if problem.second_order is not None:
        accel = problem.second_order.accel

        def counted_accel(t, x, v):
            counter.nfev += 1
            if counter.nfev % CHECK_EVERY:
                try:
                    return accel(t, x, v)
                except Exception as exc:
                    record(exc)
                    raise
            return checked_accel(t, x, v)

        def checked_accel(t, x, v):
            if counter.nfev % CLOCK_EVERY == 0 and perf_counter() > counter.deadline:
                time_up()
            x_before = x.tobytes() if type(x) is np.ndarray else None
            v_before = v.tobytes() if type(v) is np.ndarray else None
            try:
                out = accel(t, x, v)
            except Exception as exc:
                record(exc)
                raise
            if x_before is not None and x.tobytes() != x_before:
                wrote("second-order accel", "x")
            if v_before is not None and v.tobytes() != v_before:
                wrote("second-order accel", "v")
            return out

        changes["second_order"] = dataclasses.replace(problem.second_order, accel=_looks_through(counted_accel, accel))
    return dataclasses.replace(problem, **changes)


def _shape(matrix) -> tuple | None:
    """The shape of a Jacobian (a dense array or a ``scipy.sparse`` matrix); ``None`` when it has none."""
    shape = getattr(matrix, "shape", None)
    if shape is None:
        try:
            shape = np.shape(matrix)
        except Exception:  # noqa: BLE001 - not an array at all: the shape check says so
            return None
    return tuple(shape)


def _looks_through(wrapper, fn):
    wrapper.__wrapped__ = fn  # the definition hash looks through the wrapper
    return wrapper
