"""Adaptive one-step methods: the author writes one step and its error estimate, the base does the rest.

:class:`AdaptiveMethod` gives adaptive one-step methods (embedded Runge–Kutta pairs, extrapolation
steps …) the help :class:`~gear_harness.methods.fixed_step.FixedStepMethod` gives fixed-step ones: the
initial step, the step-size controller, the step limit, the last step landing on t_end, failures as
statuses, dense output over the accepted steps (the pair's own continuous extension when it gives one, else
cubic Hermite interpolation), ``y_eval``, events and the counters. One run, :meth:`AdaptiveMethod.solve`,
reads as::

    start     f0 = f(t0, y0); h from select_initial_step
    repeat until t = t_end
      limit   nsteps = max_steps: failed
      attempt y_new, f_new, err[, stages] = attempt(t, y, f, h)   (h shortened to land on t_end)
      test    ‖err‖ = RMS of err / (atol + rtol max(|y|, |y_new|)) ≤ 1 ?
      reject  h ← h max(FACTOR_MIN, SAFETY ‖err‖^(−1/(error_order+1))); nreject += 1; h too small: failed
      accept  t, y, f ← t + h, y_new, f_new (or f(t + h, y_new)); h grows by at most FACTOR_MAX
              (not at all after a rejection in the same step)

Glossary: ``order`` is the order of the propagated solution (``y_new``), ``error_order`` the order of
the embedded solution the error estimate compares it with (local error estimate O(h^(error_order+1))).
Without local extrapolation the propagated solution is the lower-order one and the two are equal.
``dense_order`` is the order of the dense output: an interpolant u on a step [t, t + h] of order q has
u(t + θh) − y(t + θh) = O(h^(q+1)) for θ in [0, 1], given exact data at t (HNW I, sec. II.6, "dense output").
The default, the cubic Hermite interpolant through y and f at both ends of the step, has local error O(h^4)
(it is exact for cubics): ``dense_order`` 3 (:data:`HERMITE_DENSE_ORDER`). On a pair of order p > 3 the
trajectory error between the steps is then O(h^4), larger than the error at the steps, O(h^p), as the
tolerance falls: a pair that has a continuous extension of its own order should give it (see
:meth:`AdaptiveMethod.continuous_extension`).

References: Hairer, Nørsett & Wanner, *Solving Ordinary Differential Equations I*, 2nd ed., Springer
1993, sec. II.4 (automatic step size control, the initial step); Shampine & Reichelt, SIAM J. Sci.
Comput. 18 (1997) (the same controller in SciPy's ``RK23``/``RK45``); Dormand & Prince, Comput. Math.
Appl. 12A (1986) 1015-1031, and Shampine, Math. Comp. 46 (1986) 135-150 (continuous extensions of embedded
pairs; the order-4 one of the Dormand–Prince 5(4) pair is the one SciPy's ``RK45`` uses).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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
#: the order of the default dense output, the cubic Hermite interpolant of each step (local error O(h^4))
HERMITE_DENSE_ORDER = 3

#: the interpolant of one step: ``u(theta)`` for a 1-D array ``theta`` of values in [0, 1] returns the states
#: at ``t + theta * h``, shape ``(theta.size, n)``
StepInterpolant = Callable[[np.ndarray], np.ndarray]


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
    of them for NaN or Inf when ``nonfinite`` (carried over from earlier steps when none was).
    ``stages``: what the accepted attempt returned for the continuous extension (``None`` when nothing)."""

    status: Status
    message: str
    t: float
    y: np.ndarray
    f: np.ndarray | None
    h_next: float
    nreject: int
    nonfinite: bool
    stages: Any = None


class StepwiseDense:
    """Dense output from the interpolants of the accepted steps: ``dense(t)`` for a scalar t in
    [ts[0], ts[-1]] is the state there (shape (n,)), for an array of times the states (shape (m, n)); NaN
    outside. Step k covers [ts[k], ts[k+1]] (a time at a step point is taken from the later step) and is
    ``u_k((t − starts[k]) / hs[k])``: the step's own interpolant on its whole step, also when the history
    was cut inside it (at a terminal zero)."""

    def __init__(self, ts: np.ndarray, starts: np.ndarray, hs: np.ndarray, pieces: list[StepInterpolant], n: int):
        self.ts, self.starts, self.hs, self.pieces, self.n = ts, starts, hs, pieces, n

    def __call__(self, t):
        times = np.asarray(t, dtype=float)
        flat = np.atleast_1d(times).ravel()
        out = np.full((flat.size, self.n), np.nan)
        inside = (flat >= self.ts[0]) & (flat <= self.ts[-1])
        index = np.clip(np.searchsorted(self.ts, flat, side="right") - 1, 0, len(self.pieces) - 1)
        for k in np.unique(index[inside]):
            rows = inside & (index == k)
            theta = (flat[rows] - self.starts[k]) / self.hs[k]
            out[rows] = np.asarray(self.pieces[k](theta), dtype=float).reshape(theta.size, self.n)
        return out[0] if times.ndim == 0 else out


def rk_extension(y: np.ndarray, h: float, stages: np.ndarray, P: np.ndarray) -> StepInterpolant:
    """The continuous extension of a Runge–Kutta step ``u(θ) = y + h Σ_i b_i(θ) k_i`` with the weights
    ``b_i(θ) = Σ_j P[i, j] θ^(j+1)`` (the convention of SciPy's ``RK45.P``): ``stages`` are the stage
    derivatives k_i, shape (s, n), and ``P`` has shape (s, q), q the polynomial degree."""
    Q = np.asarray(stages).T @ np.asarray(P)  # (n, q)

    def u(theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        powers = np.cumprod(np.repeat(theta[:, None], Q.shape[1], axis=1), axis=1)  # θ, θ², …
        return y + h * powers @ Q.T

    return u


class AdaptiveMethod(Method):
    """Base of adaptive one-step methods.

    Contract for a subclass:

    1. It sets ``name``, ``description``, ``citation`` and the integer class attributes ``order`` (of the
       propagated solution) and ``error_order`` (of the embedded one; ``order − 1`` when not given).
       ``capabilities`` default to ``Capabilities(adaptive=True, order=order, events=True,
       terminal_events=True)``.
    2. It defines :meth:`attempt`, one step from ``(t, y)`` with slope ``f = f(t, y)`` and size ``h``,
       returning ``(y_new, f_new, err)`` or ``(y_new, f_new, err, stages)``: the new state, ``f(t + h,
       y_new)`` when the step computed it anyway (FSAL pairs; it is then reused as the next step's ``f``) or
       ``None``, the local error estimate, unscaled, **of the shape of y** (one entry per component: a scalar
       or any other shape is refused with ``ValueError`` naming both shapes), and optionally ``stages``,
       whatever its continuous extension needs (typically the stage derivatives, shape (s, n)). It evaluates
       the problem only through ``problem.rhs`` (and ``problem.jac``) and keeps no state between calls.
    3. Optionally, the pair's own dense output: :meth:`continuous_extension` returns the interpolant of an
       accepted step from what :meth:`attempt` returned, and the class declares its order as the integer
       ``dense_order`` (required when it defines the method: a ``TypeError`` at class creation otherwise).
       Without it the dense output is the cubic Hermite interpolant, ``dense_order`` 3
       (:data:`HERMITE_DENSE_ORDER`: local error O(h^4)). ``dense_order`` is an attribute of every
       instance, for the kit and the reports to read.

    The base then does, for each solve: ``atol`` is ``request.atol`` or ``problem.suggested_atol(rtol)``;
    the first step by :func:`select_initial_step`; the controller of the module docstring (rejections
    in ``nreject``); at most ``request.max_steps`` accepted steps (then ``failed``, naming max_steps and
    t); ``failed`` with a message when h falls below MIN_STEP_ULPS spacings of t; a non-finite attempt is
    rejected like a too-large error, and when h underflows after such a rejection the status is
    ``diverged``. With ``t_eval`` or events, the accepted steps are kept and give ``Solution.dense``
    (the steps' continuous extensions, a :class:`StepwiseDense`, or without them the cubic Hermite spline
    through ``y`` and ``f`` at the step points), ``y_eval`` and the events; with a terminal event each
    accepted step is searched on its interpolant and the solve stops at the first zero (status ``ok``,
    see :class:`~gear_harness.core.Method`, item 4). Counters:
    ``nsteps``, ``nreject``; ``nfev`` is the harness's; the others are ``None``.
    """

    order: int
    error_order: int | None = None
    #: the order of the dense output (see the module docstring): 3 for the default cubic Hermite interpolant
    dense_order: int = HERMITE_DENSE_ORDER

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if isinstance(getattr(cls, "order", None), int) and "capabilities" not in vars(cls):
            cls.capabilities = Capabilities(adaptive=True, order=cls.order, events=True, terminal_events=True)
        if cls.has_extension() and not any("dense_order" in vars(c) for c in cls.__mro__ if c is not AdaptiveMethod):
            raise TypeError(f"{cls.__name__} defines continuous_extension: declare the order of that interpolant "
                            "as the integer class attribute dense_order (the default, 3, is the cubic Hermite's)")

    @classmethod
    def has_extension(cls) -> bool:
        """Whether the class gives its own :meth:`continuous_extension` (else the dense output is Hermite)."""
        return cls.continuous_extension is not AdaptiveMethod.continuous_extension

    @property
    def estimate_order(self) -> int:
        """The order q of the embedded solution (``error_order``, else ``order − 1``): the controller
        exponent is −1/(q+1)."""
        return self.order - 1 if self.error_order is None else self.error_order

    def attempt(self, problem: Problem, t: float, y: np.ndarray, f: np.ndarray,
                h: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray] | tuple[Any, ...]:
        """One step of size ``h`` from ``(t, y)`` with ``f = f(t, y)``: ``(y_new, f_new or None, err)``, or
        ``(y_new, f_new or None, err, stages)`` for :meth:`continuous_extension`."""
        raise TypeError(f"{type(self).__name__} must define attempt(problem, t, y, f, h)")

    def continuous_extension(self, t: float, h: float, y: np.ndarray, f: np.ndarray, y_new: np.ndarray,
                             f_new: np.ndarray, stages: Any) -> StepInterpolant:
        """The interpolant of the accepted step from ``(t, y)`` with ``f = f(t, y)`` to ``(t + h, y_new)``
        with ``f_new = f(t + h, y_new)``, from the ``stages`` :meth:`attempt` returned (``None`` when it
        returned three items): a function ``u(theta)`` of a 1-D array of θ in [0, 1] giving the states at
        ``t + θh``, shape (θ.size, n), with ``u(0) = y`` and ``u(1) = y_new``, of order ``dense_order``.

        This default is the cubic Hermite interpolant through ``(y, f)`` and ``(y_new, f_new)`` (order 3,
        :data:`HERMITE_DENSE_ORDER`); a class that keeps it gets the same values from one
        ``scipy.interpolate.CubicHermiteSpline`` over all its steps. Override it, and set ``dense_order``,
        to give the pair's own; :func:`rk_extension` builds one for a Runge–Kutta pair from its
        interpolation weights."""
        step = hermite_dense(np.array([0.0, 1.0]), np.array([y, y_new]), h * np.array([f, f_new]))
        return step

    def _attempt(self, problem: Problem, t: float, y: np.ndarray, f: np.ndarray, h: float):
        """:meth:`attempt`, its error estimate checked for the state's shape: (y_new, f_new, err, stages)."""
        result = self.attempt(problem, t, y, f, h)
        if not isinstance(result, tuple) or len(result) not in (3, 4):
            got = f"a tuple of {len(result)}" if isinstance(result, tuple) else type(result).__name__
            raise TypeError(f"{self.name}: attempt must return (y_new, f_new, err) or (y_new, f_new, err, stages), "
                            f"got {got}")
        y_new, f_new, err = result[:3]
        if np.shape(err) != np.shape(y):
            raise ValueError(f"{self.name}: attempt returned an error estimate of shape {np.shape(err)}; it must have "
                             f"the state's shape {np.shape(y)}, one unscaled estimate per component")
        return y_new, f_new, err, (result[3] if len(result) == 4 else None)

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
            y_new, f_new, err, stages = self._attempt(problem, t, y, f, h)
            err_norm = control.error_norm(y, y_new, err)
            finite = math.isfinite(err_norm) and bool(np.all(np.isfinite(y_new)))
            if finite and err_norm <= 1.0:
                h_next = h * control.factor(err_norm, rejected)
                return Step(Status.OK, "", t_new, y_new, f_new, h_next, nreject, nonfinite, stages)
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

    @staticmethod
    def _terminal_zero_on(request: Request, ts: list, ys: list, start: float, h: float,
                          piece: StepInterpolant) -> TerminalZero | None:
        """The first zero of a terminal event in the last accepted step, on the step's own interpolant
        ``piece``; when there is one the history is cut there (its last point becomes the zero; the step's
        interpolant stays the same function of t)."""
        n = ys[-1].size
        step = StepwiseDense(np.array([start, start + h]), np.array([start]), np.array([h]), [piece], n)
        stop = first_terminal_zero(request.events, ts[-2], ys[-2], ts[-1], ys[-1], step)
        if stop is not None:
            ts[-1], ys[-1] = stop.t, stop.y
        return stop

    def solve(self, problem: Problem, request: Request) -> Solution:
        if request.rtol is None:
            return Solution.failure(Status.FAILED, f"{self.name} needs rtol")
        atol = request.atol if request.atol is not None else problem.suggested_atol(request.rtol)
        control = Controller(request.rtol, atol, -1.0 / (self.estimate_order + 1))
        keep = request.t_eval is not None or bool(request.events)
        terminal = any(event.terminal for event in request.events)
        extension = keep and self.has_extension()
        t, y = problem.t0, np.array(problem.y0, dtype=float)
        f = problem.rhs(t, y)
        ts, ys, fs = [t], [y], [f]
        starts: list[float] = []
        hs: list[float] = []
        pieces: list[StepInterpolant] = []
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
            t_old, y_old, f_old = t, y, f
            t, y, h = step.t, step.y, step.h_next
            f = step.f if step.f is not None else problem.rhs(t, y)
            nsteps += 1
            if keep:
                ts.append(t)
                ys.append(y)
                fs.append(f)
            if extension:
                starts.append(t_old)
                hs.append(t - t_old)
                pieces.append(self.continuous_extension(t_old, t - t_old, y_old, f_old, y, f, step.stages))
            if terminal:
                if extension:
                    stop = self._terminal_zero_on(request, ts, ys, starts[-1], hs[-1], pieces[-1])
                else:
                    stop = self._terminal_zero(request, ts, ys, fs)
                if stop is not None:
                    t, y = stop.t, stop.y
                    break
        counters = Counters(nsteps=nsteps, nreject=nreject)
        dense = None
        if keep and len(ts) > 1:
            dense = (StepwiseDense(np.array(ts), np.array(starts), np.array(hs), pieces, y.size) if extension
                     else hermite_dense(np.array(ts), np.array(ys), np.array(fs)))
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
