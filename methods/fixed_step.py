"""Fixed-step methods: explicit Euler and the classical fourth-order Runge–Kutta method.

:class:`FixedStepMethod` is the base of every fixed-step method of the harness (Euler, RK4, and the
multistep Adams and k-step Gear formulas): it lays the step grid ``t_k = t0 + k h`` (the last step
shortened to end at t_end exactly), runs the subclass's :meth:`FixedStepMethod.integrate`, and from
the step history gives dense output (cubic Hermite), the values on ``t_eval`` and the events.

References: Hairer, Nørsett & Wanner, *Solving Ordinary Differential Equations I*, 2nd ed., Springer
1993, sections II.1 (Euler, RK4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status
from gear_harness.interpolate import hermite_dense, locate_events

#: relative slack when deciding whether the span is a whole number of steps (rounding of t_end/h)
GRID_SLACK = 1e-9


def step_count(t0: float, t_end: float, h: float) -> int:
    """The number of steps of :func:`step_grid` (computed without laying the grid)."""
    return max(1, math.ceil((t_end - t0) / h * (1.0 - GRID_SLACK)))


def step_grid(t0: float, t_end: float, h: float) -> np.ndarray:
    """``t0, t0 + h, …`` up to ``t_end``; the last step is shortened so the grid ends at t_end exactly."""
    n = step_count(t0, t_end, h)
    ts = t0 + h * np.arange(n + 1, dtype=float)
    ts[-1] = t_end
    return ts


@dataclass
class StepHistory:
    """The accepted steps of a fixed-step run: ``ys[k] ≈ y(ts[k])``, ``fs[k] = f(ts[k], ys[k])``.

    ``n`` is the number of steps taken (``ys[:n+1]`` are filled); ``message`` is empty on success or says
    why the run stopped early. ``counters`` holds what the method counts beyond nsteps (njev, nlu …).
    """

    ys: np.ndarray
    fs: np.ndarray
    n: int = 0
    message: str = ""
    status: Status = Status.OK
    counters: dict[str, int] = field(default_factory=dict)


class FixedStepMethod(Method):
    """Base of the fixed-step methods. A subclass gives :meth:`integrate`, or just :meth:`advance` for a
    one-step method; both read the problem only through ``problem.rhs`` (and ``problem.jac``)."""

    capabilities = Capabilities(fixed_step=True, events=True)

    def advance(self, problem: Problem, t: float, y: np.ndarray, fy: np.ndarray, h: float) -> np.ndarray:
        """One step from (t, y) with slope ``fy`` to ``t + h`` (one-step methods)."""
        raise TypeError(f"{type(self).__name__} must define advance() (a one-step method) or integrate()")

    def integrate(self, problem: Problem, ts: np.ndarray) -> StepHistory:
        """Fill a :class:`StepHistory` along the grid ``ts``; stop at the first non-finite state."""
        history = StepHistory(ys=np.empty((ts.size, problem.n)), fs=np.empty((ts.size, problem.n)))
        history.ys[0] = problem.y0
        history.fs[0] = problem.rhs(ts[0], history.ys[0])
        for k in range(ts.size - 1):
            y_next = self.advance(problem, ts[k], history.ys[k], history.fs[k], ts[k + 1] - ts[k])
            if not np.all(np.isfinite(y_next)):
                history.status, history.message = Status.DIVERGED, f"non-finite state at t={ts[k + 1]:.6g}"
                return history
            f_next = problem.rhs(ts[k + 1], y_next)
            if not np.all(np.isfinite(f_next)):
                history.status, history.message = Status.DIVERGED, f"non-finite slope at t={ts[k + 1]:.6g}"
                return history
            history.ys[k + 1] = y_next
            history.fs[k + 1] = f_next
            history.n = k + 1
        return history

    def solve(self, problem: Problem, request: Request) -> Solution:
        h = request.h
        if h is None or not (h > 0.0) or not math.isfinite(h):
            return Solution.failure(Status.FAILED, f"{self.name} needs a step h > 0, got h={h!r}")
        n_steps = step_count(problem.t0, problem.t_end, h)
        if n_steps > request.max_steps:
            return Solution.failure(
                Status.FAILED, f"h={h:g} needs {n_steps} steps, more than max_steps={request.max_steps}"
            )
        ts = step_grid(problem.t0, problem.t_end, h)
        history = self.integrate(problem, ts)
        n = history.n
        counters = Counters(nsteps=n, nreject=0, **history.counters)
        t_hist, y_hist, f_hist = ts[: n + 1], history.ys[: n + 1], history.fs[: n + 1]
        dense = hermite_dense(t_hist, y_hist, f_hist) if n >= 1 else None
        y_eval = None
        if request.t_eval is not None:
            y_eval = np.full((len(request.t_eval), problem.n), np.nan)
            if dense is not None:
                inside = np.asarray(request.t_eval) <= t_hist[-1]
                y_eval[inside] = dense(np.asarray(request.t_eval)[inside])
        t_events: tuple[np.ndarray, ...] = ()
        y_events: tuple[np.ndarray, ...] = ()
        if request.events and dense is not None:
            t_events, y_events = locate_events(request.events, t_hist, y_hist, dense)
        return Solution(
            status=history.status,
            message=history.message,
            t_final=float(t_hist[-1]),
            y_final=y_hist[-1].copy(),
            y_eval=y_eval,
            t_events=t_events,
            y_events=y_events,
            counters=counters,
            dense=dense,
        )


class Euler(FixedStepMethod):
    """Explicit Euler: ``y_{k+1} = y_k + h f(t_k, y_k)`` (the paper's eq. 11); order 1."""

    name = "euler"
    capabilities = Capabilities(fixed_step=True, order=1, events=True)
    description = "explicit Euler, fixed step h (order 1)"
    citation = "Hairer, Nørsett & Wanner, Solving ODEs I (1993), sec. II.1; Wang & Wen (2006) eq. 11"

    def advance(self, problem, t, y, fy, h):
        return y + h * fy


class RK4(FixedStepMethod):
    """The classical Runge–Kutta method of order 4 (four stages, Butcher tableau 1/2, 1/2, 1)."""

    name = "rk4"
    capabilities = Capabilities(fixed_step=True, order=4, events=True)
    description = "classical 4th-order Runge-Kutta, fixed step h"
    citation = "Kutta (1901); Hairer, Nørsett & Wanner, Solving ODEs I (1993), sec. II.1, Table 1.2"

    def advance(self, problem, t, y, fy, h):
        f = problem.rhs
        k2 = f(t + 0.5 * h, y + 0.5 * h * fy)
        k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
        k4 = f(t + h, y + h * k3)
        return y + (h / 6.0) * (fy + 2.0 * k2 + 2.0 * k3 + k4)


euler = Euler()
rk4 = RK4()
