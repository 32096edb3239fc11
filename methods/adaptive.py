"""Adaptive one-step methods: the author writes one step and its error estimate, the base does the rest.

:class:`AdaptiveMethod` gives adaptive one-step methods (embedded Runge–Kutta pairs, extrapolation
steps …) the help :class:`~gear_harness.methods.fixed_step.FixedStepMethod` gives fixed-step ones: the
initial step, the step-size controller, the step limit, the last step landing on t_end, failures as
statuses, dense output by cubic Hermite interpolation over the accepted steps, ``y_eval``, events and
the counters. One run, :meth:`AdaptiveMethod.solve`, reads as::

    start     f0 = f(t0, y0); h from select_initial_step
    repeat until t = t_end
      limit   nsteps = max_steps: failed
      attempt y_new, f_new, err = attempt(t, y, f, h)   (h shortened to land on t_end)
      test    ‖err‖ = RMS of err / (atol + rtol max(|y|, |y_new|)) ≤ 1 ?
      reject  h ← h max(FACTOR_MIN, SAFETY ‖err‖^(−1/(error_order+1))); nreject += 1; h too small: failed
      accept  t, y, f ← t + h, y_new, f_new (or f(t + h, y_new)); h grows by at most FACTOR_MAX
              (not at all after a rejection in the same step)

Glossary: ``order`` is the order of the propagated solution (``y_new``), ``error_order`` the order of
the embedded solution the error estimate compares it with (local error estimate O(h^(error_order+1))).
Without local extrapolation the propagated solution is the lower-order one and the two are equal.

References: Hairer, Nørsett & Wanner, *Solving Ordinary Differential Equations I*, 2nd ed., Springer
1993, sec. II.4 (automatic step size control, the initial step); Shampine & Reichelt, SIAM J. Sci.
Comput. 18 (1997) (the same controller in SciPy's ``RK23``/``RK45``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate._ivp.common import select_initial_step as select_step

from gear_harness.core import Capabilities, Counters, Method, Problem, Request, Solution, Status
from gear_harness.interpolate import TerminalZero, first_terminal_zero, hermite_dense

from .adapters import trajectory_outputs
from .nordsieck import error_weights, wrms_norm

#: the step-size controller (HNW I, II.4, eq. 4.13): h_new = h min(FACTOR_MAX, max(FACTOR_MIN, SAFETY ‖err‖^(−1/(q+1))))
SAFETY = 0.9
FACTOR_MIN = 0.2
FACTOR_MAX = 10.0
#: a step below this many spacings of floating-point numbers at t is a step-size underflow (as in SciPy)
MIN_STEP_ULPS = 10.0


def select_initial_step(problem: Problem, t0: float, y0: np.ndarray, f0: np.ndarray, error_order: int,
                        rtol: float, atol) -> float:
    """The first step by Hairer, Nørsett & Wanner I, sec. II.4 ("starting step size"), as SciPy's solvers
    choose it (``scipy.integrate._ivp.common.select_initial_step``): a step h0 from the sizes of y0 and f0,
    a trial Euler step to estimate y'', and h1 such that the local error of order ``error_order`` is a
    hundredth of the tolerance; the smaller of 100 h0 and h1, within the span. Costs one call of
    ``problem.rhs``."""
    span = problem.t_end - t0
    h = select_step(problem.rhs, t0, y0, problem.t_end, np.inf, f0, 1.0, error_order, rtol, atol)
    # a non-finite f (NaN, overflow) leaves no estimate: start small, the first attempts then fail cleanly
    return h if math.isfinite(h) and h > 0.0 else 1e-6 * span


@dataclass(frozen=True)
class Controller:
    """The standard controller (HNW I, II.4): the error norm and the step factor it gives."""

    rtol: float
    atol: float | np.ndarray
    exponent: float  #: −1/(q+1), q the order of the embedded solution

    def error_norm(self, y: np.ndarray, y_new: np.ndarray, err: np.ndarray) -> float:
        """RMS of ``err / (atol + rtol max(|y|, |y_new|))``: at most 1 passes."""
        return wrms_norm(err, error_weights(np.maximum(np.abs(y), np.abs(y_new)), self.rtol, self.atol))

    def factor(self, err_norm: float, rejected: bool) -> float:
        """The ratio of the next step to this one: SAFETY ‖err‖^exponent within [FACTOR_MIN, FACTOR_MAX],
        at most 1 once a step has been rejected (an accepted step after a rejection does not grow)."""
        factor = FACTOR_MAX if err_norm == 0.0 else SAFETY * err_norm**self.exponent
        return min(1.0 if rejected else FACTOR_MAX, max(FACTOR_MIN, factor))


@dataclass(frozen=True)
class Step:
    """The outcome of one step: the accepted (t, y, f or None) and the next h, or a failure (status,
    message) with the state where it happened; ``nreject`` attempts were rejected on the way, the last
    of them for NaN or Inf when ``nonfinite`` (carried over from earlier steps when none was)."""

    status: Status
    message: str
    t: float
    y: np.ndarray
    f: np.ndarray | None
    h_next: float
    nreject: int
    nonfinite: bool


class AdaptiveMethod(Method):
    """Base of adaptive one-step methods.

    Contract for a subclass:

    1. It sets ``name``, ``description``, ``citation`` and the integer class attributes ``order`` (of the
       propagated solution) and ``error_order`` (of the embedded one; ``order − 1`` when not given).
       ``capabilities`` default to ``Capabilities(adaptive=True, order=order, events=True,
       terminal_events=True)``.
    2. It defines :meth:`attempt`, one step from ``(t, y)`` with slope ``f = f(t, y)`` and size ``h``,
       returning ``(y_new, f_new, err)``: the new state, ``f(t + h, y_new)`` when the step computed it
       anyway (FSAL pairs; it is then reused as the next step's ``f``) or ``None``, and the local error
       estimate (a vector of the shape of y). It evaluates the problem only through ``problem.rhs`` (and
       ``problem.jac``) and keeps no state between calls.

    The base then does, for each solve: ``atol`` is ``request.atol`` or ``problem.suggested_atol(rtol)``;
    the first step by :func:`select_initial_step`; the controller of the module docstring (rejections
    in ``nreject``); at most ``request.max_steps`` accepted steps (then ``failed``, naming max_steps and
    t); ``failed`` with a message when h falls below MIN_STEP_ULPS spacings of t; a non-finite attempt is
    rejected like a too-large error, and when h underflows after such a rejection the status is
    ``diverged``. With ``t_eval`` or events, the accepted steps are kept and give ``Solution.dense``
    (cubic Hermite through ``y`` and ``f`` at the step points), ``y_eval`` and the events; with a terminal
    event each accepted step is searched on its cubic and the solve stops at the first zero (status ``ok``,
    see :class:`~gear_harness.core.Method`, item 4). Counters:
    ``nsteps``, ``nreject``; ``nfev`` is the harness's; the others are ``None``.
    """

    order: int
    error_order: int | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if isinstance(getattr(cls, "order", None), int) and "capabilities" not in vars(cls):
            cls.capabilities = Capabilities(adaptive=True, order=cls.order, events=True, terminal_events=True)

    @property
    def estimate_order(self) -> int:
        """The order q of the embedded solution (``error_order``, else ``order − 1``): the controller
        exponent is −1/(q+1)."""
        return self.order - 1 if self.error_order is None else self.error_order

    def attempt(self, problem: Problem, t: float, y: np.ndarray, f: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """One step of size ``h`` from ``(t, y)`` with ``f = f(t, y)``: ``(y_new, f_new or None, err)``."""
        raise TypeError(f"{type(self).__name__} must define attempt(problem, t, y, f, h)")

    def _step(self, problem: Problem, control: Controller, t: float, y: np.ndarray, f: np.ndarray,
              h: float, nonfinite: bool) -> Step:
        """Attempts from (t, y) until one passes the error test (h shortened to land on t_end), or h
        underflows; a non-finite attempt is rejected with the smallest factor. ``nonfinite``: the last
        rejection so far was for NaN or Inf (then an underflow is a divergence)."""
        rejected = False
        nreject = 0
        while h >= MIN_STEP_ULPS * (math.nextafter(t, math.inf) - t):
            t_new = min(t + h, problem.t_end)
            h = t_new - t
            y_new, f_new, err = self.attempt(problem, t, y, f, h)
            err_norm = control.error_norm(y, y_new, err)
            finite = math.isfinite(err_norm) and bool(np.all(np.isfinite(y_new)))
            if finite and err_norm <= 1.0:
                h_next = h * control.factor(err_norm, rejected)
                return Step(Status.OK, "", t_new, y_new, f_new, h_next, nreject, nonfinite)
            nreject += 1
            rejected, nonfinite = True, not finite
            h *= FACTOR_MIN if nonfinite else control.factor(err_norm, rejected)
        cause = "non-finite values in the step: " if nonfinite else ""
        return Step(Status.DIVERGED if nonfinite else Status.FAILED,
                    f"{cause}step size underflow: h={h:.3g} at t={t:.8g}", t, y, None, h, nreject, nonfinite)

    @staticmethod
    def _terminal_zero(request: Request, ts: list, ys: list, fs: list) -> TerminalZero | None:
        """The first zero of a terminal event in the last accepted step, on its cubic Hermite interpolant;
        when there is one the history is cut there: its last point becomes the zero, with the cubic's slope
        (on the shortened step the cubic through those ends is the same cubic)."""
        step = hermite_dense(np.array(ts[-2:]), np.array(ys[-2:]), np.array(fs[-2:]))
        stop = first_terminal_zero(request.events, ts[-2], ys[-2], ts[-1], ys[-1], step)
        if stop is not None:
            ts[-1], ys[-1], fs[-1] = stop.t, stop.y, step.derivative()(stop.t)
        return stop

    def solve(self, problem: Problem, request: Request) -> Solution:
        if request.rtol is None:
            return Solution.failure(Status.FAILED, f"{self.name} needs rtol")
        atol = request.atol if request.atol is not None else problem.suggested_atol(request.rtol)
        control = Controller(request.rtol, atol, -1.0 / (self.estimate_order + 1))
        keep = request.t_eval is not None or bool(request.events)
        terminal = any(event.terminal for event in request.events)
        t, y = problem.t0, np.array(problem.y0, dtype=float)
        f = problem.rhs(t, y)
        ts, ys, fs = [t], [y], [f]
        h = select_initial_step(problem, t, y, f, self.estimate_order, request.rtol, atol)
        nsteps = nreject = 0
        status, message, nonfinite, stop = Status.OK, "", False, None
        while t < problem.t_end:
            if nsteps >= request.max_steps:
                status, message = Status.FAILED, f"step limit reached: max_steps={request.max_steps} at t={t:.8g}"
                break
            step = self._step(problem, control, t, y, f, h, nonfinite)
            nreject, nonfinite = nreject + step.nreject, step.nonfinite
            if step.status is not Status.OK:
                status, message = step.status, step.message
                break
            t, y, h = step.t, step.y, step.h_next
            f = step.f if step.f is not None else problem.rhs(t, y)
            nsteps += 1
            if keep:
                ts.append(t)
                ys.append(y)
                fs.append(f)
            if terminal:
                stop = self._terminal_zero(request, ts, ys, fs)
                if stop is not None:
                    t, y = stop.t, stop.y
                    break
        counters = Counters(nsteps=nsteps, nreject=nreject)
        dense = hermite_dense(np.array(ts), np.array(ys), np.array(fs)) if keep and len(ts) > 1 else None
        y_eval, t_events, y_events = trajectory_outputs(problem, request, np.array(ts), np.array(ys), dense, stop)
        return Solution(
            status=status,
            message=message,
            t_final=float(t),
            y_final=y.copy(),
            y_eval=y_eval,
            t_events=t_events,
            y_events=y_events,
            counters=counters,
            dense=dense,
        )
