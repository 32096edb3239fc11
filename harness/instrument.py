"""Counting the work a method does, and stopping it when its time is up.

:func:`instrument` returns a copy of a problem whose ``rhs``, ``jac`` and second-order ``accel`` count
their calls and check a deadline. Every method sees only the instrumented problem, so ``nfev`` and
``njev`` are counted the same way for all of them, whatever their backend reports.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from time import perf_counter

from .core import Problem

#: how many right-hand side calls pass between two looks at the clock
CLOCK_EVERY = 32


class CellTimeout(Exception):
    """Raised inside a right-hand side call when the cell's time limit has passed."""


@dataclass
class CallCounter:
    """Calls of the problem's functions during one solve, and the first exception one of them raised.

    ``error`` keeps that exception because foreign solvers (CVODE) turn it into an error code or a
    ``SystemError`` of their own; the runner reports the original.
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
    """``problem`` with its functions wrapped to count calls in ``counter`` and to raise
    :class:`CellTimeout` once ``counter.deadline`` (a ``time.perf_counter`` value) has passed.

    This is the one counting wrapper of the harness; no method wraps the problem's functions again. Its cost
    per call is one Python frame, an attribute increment and a comparison: the clock is read at every
    :data:`CLOCK_EVERY`-th call of ``rhs`` and ``accel`` (at every call of ``jac``, which is rare and costly),
    and each wrapper has its function's arity (``*args`` costs a tuple per call)."""
    rhs, jac = problem.rhs, problem.jac

    def time_up() -> None:
        counter.error = counter.error or CellTimeout("time limit reached")
        raise counter.error

    def record(exc: BaseException) -> None:
        counter.error = counter.error or exc

    def counted_rhs(t, y):
        counter.nfev += 1
        if counter.nfev % CLOCK_EVERY == 0 and perf_counter() > counter.deadline:
            time_up()
        try:
            return rhs(t, y)
        except Exception as exc:
            record(exc)
            raise

    def counted_jac(t, y):
        counter.njev += 1
        if perf_counter() > counter.deadline:
            time_up()
        try:
            return jac(t, y)
        except Exception as exc:
            record(exc)
            raise

    changes = {"rhs": _looks_through(counted_rhs, rhs),
               "jac": _looks_through(counted_jac, jac) if jac is not None else None}
    if problem.second_order is not None:
        accel = problem.second_order.accel

        def counted_accel(t, x, v):
            counter.nfev += 1
            if counter.nfev % CLOCK_EVERY == 0 and perf_counter() > counter.deadline:
                time_up()
            try:
                return accel(t, x, v)
            except Exception as exc:
                record(exc)
                raise

        changes["second_order"] = dataclasses.replace(problem.second_order, accel=_looks_through(counted_accel, accel))
    return dataclasses.replace(problem, **changes)


def _looks_through(wrapper, fn):
    wrapper.__wrapped__ = fn  # the definition hash looks through the wrapper
    return wrapper
