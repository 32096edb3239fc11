"""The conformance kit for plugin authors: the contract checks our own tests run on the built-ins.

::

    from gear_harness.testing import check_method, check_problem
    check_method(MyMethod())        # raises AssertionError naming the broken promise
    check_problem(my_problem)

:func:`check_method` solves small problems with known solutions (shape of outputs, counters, status on
failure, accuracy, events, the shape of an adaptive step's error estimate, the stated order: see
:func:`check_order`); :func:`check_problem` checks a problem's data (shapes, Jacobian against finite
differences, the reference, the suggested tolerances, the second-order form).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math

import numpy as np
import scipy.sparse

from .cell import run_cell
from .core import (
    Event,
    ExactReference,
    Method,
    Problem,
    ProblemFactory,
    Request,
    SecondOrderForm,
    Setting,
    Solution,
    Status,
)
from .instrument import CallCounter, instrument
from .metrics import trajectory_grid
from .options import Cell, RunOptions

COUNTER_NAMES = ("nfev", "njev", "nlu", "nsteps", "nreject", "nfev_backend")

#: the observed order must lie within this of the stated one (:func:`check_order`)
ORDER_SLACK = 0.5
#: the step ladder of the fixed-step order check, on :func:`rotation` over [0, 2]: 10, 20, 40 and 80 steps
ORDER_STEPS = (0.2, 0.1, 0.05, 0.025)
#: errors of the fixed-step order check below this are left out: on a solution of size 1 they are rounding,
#: or the inner tolerance of an implicit method's iteration (``gear-k6`` levels off near 6e-10), not its order
ORDER_FLOOR_FIXED = 1e-9
#: the tolerance ladder of the adaptive order check (atol = rtol), on the oscillator over [0, 10]
ORDER_RTOLS = (1e-6, 1e-8, 1e-10)
#: the span of the adaptive order check: long enough that the controller takes many steps (DOP853, order 8,
#: takes 10 at rtol 1e-6), so that the first step's choice and the last, shortened step weigh little
ORDER_SPAN = 10.0
#: errors of the adaptive order check below this are left out (rounding accumulates to ~1e-13 here)
ORDER_FLOOR_ADAPTIVE = 1e-12
#: the adaptive ladder stops after its second solve or any later one of at least this many steps: the
#: asymptotic regime is reached, the tighter tolerances would only add cost (Radau IIA takes 78, 242, 761 steps)
ORDER_ENOUGH_STEPS = 150


def oscillator() -> Problem:
    """y'' = −y, y(0) = 1, y'(0) = 0 on [0, 2]: y = cos t. A smooth, nonstiff check problem."""
    return Problem(
        name="check-oscillator",
        rhs=lambda t, y: np.array([y[1], -y[0]]),
        jac=lambda t, y: np.array([[0.0, 1.0], [-1.0, 0.0]]),
        y0=np.array([1.0, 0.0]),
        t_span=(0.0, 2.0),
        reference=ExactReference(lambda t: np.column_stack([np.cos(t), -np.sin(t)]), 2.0, "y = cos t"),
        second_order=SecondOrderForm(accel=lambda t, x, v: -x, n_dof=1),
        description="harmonic oscillator (conformance check)",
        atol_for=lambda rtol: rtol,
    )


def rotation() -> Problem:
    """The oscillator's solution, y = (cos t, −sin t) on [0, 2], through a nonlinear right-hand side:
    y' = ω(y) (y₁, −y₀) with ω(y) = (1 + y₀² + y₁²)/2, which is 1 on the solution (|y| = 1 is kept by the
    exact flow). Smooth, nonstiff, with an exact solution, and not linear: exponential integrators are exact
    on the linear oscillator, not on this, so their order shows (:func:`check_order`)."""
    def rhs(t, y):
        w = 0.5 * (1.0 + y[0] ** 2 + y[1] ** 2)
        return np.array([w * y[1], -w * y[0]])

    def jac(t, y):
        w = 0.5 * (1.0 + y[0] ** 2 + y[1] ** 2)
        return np.array([[y[0] * y[1], w + y[1] ** 2], [-w - y[0] ** 2, -y[0] * y[1]]])

    return Problem(
        name="check-rotation",
        rhs=rhs,
        jac=jac,
        y0=np.array([1.0, 0.0]),
        t_span=(0.0, 2.0),
        reference=ExactReference(lambda t: np.column_stack([np.cos(t), -np.sin(t)]), 2.0, "y = (cos t, -sin t)"),
        description="nonlinear rotation with the oscillator's solution (conformance check of the order)",
        symbolic=lambda ops, t, y: [0.5 * (1.0 + y[0] ** 2 + y[1] ** 2) * y[1],
                                    -0.5 * (1.0 + y[0] ** 2 + y[1] ** 2) * y[0]],
    )


def _long_oscillator() -> Problem:
    """:func:`oscillator` over [0, ORDER_SPAN]."""
    base = oscillator()
    return Problem(name=base.name, rhs=base.rhs, jac=base.jac, y0=base.y0, t_span=(0.0, ORDER_SPAN),
                   reference=ExactReference(lambda t: np.column_stack([np.cos(t), -np.sin(t)]), ORDER_SPAN,
                                            "y = cos t"),
                   second_order=base.second_order, description=base.description, atol_for=base.atol_for)


@dataclasses.dataclass(frozen=True)
class ObservedOrder:
    """What :func:`check_order` measured: the ``stated`` order (``None`` when the method states none), the
    ``order`` observed (NaN when none was), the ``measure`` x of the slope (``"h"``: the step of a fixed-step
    method; ``"mean step"`` or ``"span / nfev"``: of an adaptive one), the two ``points`` ``(x, error)`` the
    slope was taken between, and the ``reason`` the order was not checked ("" when it was)."""

    stated: int | None
    order: float
    measure: str
    points: tuple[tuple[float, float], ...]
    reason: str = ""


def check_order(method: Method) -> ObservedOrder:
    """Check that ``method`` converges with the order it states, ``capabilities.order``: the observed order
    must be within ORDER_SLACK (0.5) of it; AssertionError naming both otherwise.

    The observed order is the slope of log(error) against log(x), where the error is the max-norm error of
    ``y_final`` against the exact solution and x is

    - for a ``fixed_step`` method, the step h, on the nonlinear :func:`rotation` over [0, 2] with h = 0.2,
      0.1, 0.05, 0.025 (ORDER_STEPS), errors below ORDER_FLOOR_FIXED (1e-9) left out;
    - for an ``adaptive`` method (not also fixed-step), the mean step span / nsteps, on the linear
      :func:`oscillator` over [0, 10] at rtol = atol = 1e-6, 1e-8, 1e-10 (ORDER_RTOLS; the ladder stops
      after the second solve, or a later one, of ORDER_ENOUGH_STEPS, 150, steps or more), errors below
      ORDER_FLOOR_ADAPTIVE (1e-12) left out; ``nsteps`` is the method's count of accepted steps, or the
      harness's ``nfev`` when the method reports none (then x is span / nfev, proportional to the mean step
      for a method with a fixed number of stages). On this problem the local error's norm is the same all
      along the orbit, so the controller takes steps of nearly one size and the global error behaves as
      C·(mean step)^p. (The error against the tolerance would not do: with local extrapolation it is
      proportional to the tolerance whatever the order.)

    The slope is taken between the two points of smallest x that are left, the most nearly asymptotic
    pair; the larger x are there for when the smallest falls below the floor.

    A method that needs a second-order form, or refuses the rotation (``unsupported_reason``), is checked
    on the oscillator over [0, 2] instead. A solve that does not end ``ok`` is left out (a step too large
    for the method's stability, a tolerance it refuses). Not checked (the reason in the result): a method
    that states no ``order`` (a variable-order method, which states only ``max_order``, or one that states
    nothing), and one with fewer than two errors at or above the floor (for instance one exact on the
    problem). Cost: four fixed-step solves of 10 to 80 steps, or two or three adaptive ones (320 steps in
    all for the 5th-order Radau IIA, 370 for RK45, 57 for the 8th-order DOP853).
    """
    caps = method.capabilities
    stated = caps.order
    if not isinstance(stated, int) or isinstance(stated, bool) or stated < 1:
        why = f"states max_order={caps.max_order}, no fixed order" if caps.max_order else "states no order"
        return ObservedOrder(None, math.nan, "", (), f"{method.name} {why}: not checked")
    if caps.fixed_step:
        problem, measure = rotation(), "h"
        if caps.needs_second_order or method.unsupported_reason(problem) is not None:
            problem = oscillator()
        exact = problem.reference.final()
        points = []
        for h in ORDER_STEPS:
            solution = method.solve(problem, Request(h=h))
            if solution.status is Status.OK:  # a step too large for the method is left out
                points.append((h, float(np.max(np.abs(np.asarray(solution.y_final) - exact)))))
        floor = ORDER_FLOOR_FIXED
    else:
        problem, measure = _long_oscillator(), "mean step"
        exact = problem.reference.final()
        points = []
        for rtol in ORDER_RTOLS:
            counter = CallCounter()
            solution = method.solve(instrument(problem, counter), Request(rtol=rtol, atol=rtol))
            if solution.status is not Status.OK:  # a tolerance the method refuses is left out
                continue
            steps = solution.counters.nsteps
            if not steps:
                steps, measure = counter.nfev, "span / nfev"
            points.append((ORDER_SPAN / steps, float(np.max(np.abs(np.asarray(solution.y_final) - exact)))))
            if len(points) >= 2 and steps >= ORDER_ENOUGH_STEPS:
                break
        floor = ORDER_FLOOR_ADAPTIVE
    kept = [(x, e) for x, e in sorted(points, reverse=True) if e >= floor][-2:]
    if len(kept) < 2:
        return ObservedOrder(stated, math.nan, measure, tuple(kept),
                             f"{method.name}: fewer than two errors above the floor, {points}: not checked")
    (x0, e0), (x1, e1) = kept
    observed = math.log(e0 / e1) / math.log(x0 / x1)
    table = ", ".join(f"{measure}={p[0]:.3g}: {p[1]:.3g}" for p in kept)
    assert abs(observed - stated) <= ORDER_SLACK, (
        f"{method.name}: states order {stated} but converges with order {observed:.2f} on {problem.name} "
        f"(errors {table}; the kit allows ±{ORDER_SLACK})"
    )
    return ObservedOrder(stated, observed, measure, tuple(kept))


def check_error_estimate(method: Method) -> None:
    """For a :class:`~gear_harness.methods.adaptive.AdaptiveMethod`: one ``attempt`` on the oscillator must
    return an error estimate of the state's shape (one unscaled entry per component), not a scalar or a
    norm; other methods have no step to check."""
    from gear_harness.methods.adaptive import AdaptiveMethod

    if not isinstance(method, AdaptiveMethod):
        return
    problem = oscillator()
    y = np.array(problem.y0, dtype=float)
    result = method.attempt(problem, problem.t0, y, problem.rhs(problem.t0, y), 0.1)
    assert isinstance(result, tuple) and len(result) in (3, 4), (
        f"{method.name}: attempt must return (y_new, f_new, err) or (y_new, f_new, err, stages), got {result!r}")
    err = result[2]
    assert np.shape(err) == y.shape, (
        f"{method.name}: attempt returned an error estimate of shape {np.shape(err)} ({type(err).__name__}); "
        f"it must have the state's shape {y.shape}: one unscaled estimate per component, not a norm"
    )


def _failing(kind: str) -> Problem:
    base = oscillator()

    def rhs(t, y):
        if t > 0.5:
            if kind == "raise":
                raise FloatingPointError("deliberate failure in rhs (conformance check)")
            return np.array([np.nan, np.nan])
        return base.rhs(t, y)

    # the full pattern: a method that needs a declared Jacobian pattern (a band or sparse direct solver) runs too
    return Problem(name=f"check-{kind}", rhs=rhs, y0=base.y0, t_span=base.t_span, second_order=None,
                   reference=base.reference, jac_sparsity=np.ones((2, 2)))


def _request_for(method: Method, t_eval: np.ndarray | None, events=()) -> Request:
    caps = method.capabilities
    if caps.adaptive:
        return Request(rtol=1e-6, atol=1e-8, t_eval=t_eval, events=events)
    return Request(h=1e-3, t_eval=t_eval, events=events)


def _check_counters(method: Method, solution: Solution) -> None:
    for name in COUNTER_NAMES:
        value = getattr(solution.counters, name)
        assert value is None or (isinstance(value, (int, np.integer)) and value >= 0), (
            f"{method.name}: counter {name}={value!r} must be None or an integer ≥ 0"
        )


def check_method(method: Method) -> None:
    """Check ``method`` against the contract of :class:`gear_harness.core.Method`; raise AssertionError if not.

    Beside the solves of the oscillator (see the README, "What a method must do"): the error estimate of an
    adaptive step has the state's shape (:func:`check_error_estimate`), and the method converges with the
    order it states (:func:`check_order`)."""
    assert isinstance(method, Method), f"{method!r} is not a gear_harness.Method"
    assert isinstance(method.name, str) and method.name, "a method needs a non-empty name"
    caps = method.capabilities
    assert caps.adaptive or caps.fixed_step, f"{method.name}: a method must be adaptive or fixed_step (or both)"
    assert method.description, f"{method.name}: give a description"
    assert isinstance(method.citation, str) and method.citation.strip(), \
        f"{method.name}: give a citation (where the method comes from: a paper, a book, a library)"
    reason = method.availability()
    assert reason is None, f"{method.name} is unavailable here: {reason}"
    check_error_estimate(method)

    problem = oscillator()
    counter = CallCounter()
    counted = instrument(problem, counter)
    grid = trajectory_grid(problem)
    event = Event("y_zero", lambda t, y: y[0], direction=-1.0)
    events = (event,) if caps.events else ()
    solution = method.solve(counted, _request_for(method, grid, events))
    assert isinstance(solution, Solution), f"{method.name}.solve returned {type(solution).__name__}, not a Solution"
    assert solution.status is Status.OK, f"{method.name} failed on the oscillator: {solution.message}"
    assert solution.y_final is not None and np.shape(solution.y_final) == (2,), (
        f"{method.name}: y_final has shape {np.shape(solution.y_final)}, expected (2,)"
    )
    assert math.isclose(solution.t_final, problem.t_end, rel_tol=1e-12), (
        f"{method.name}: t_final={solution.t_final} but t_end={problem.t_end}"
    )
    assert solution.y_eval is not None and np.shape(solution.y_eval) == (grid.size, 2), (
        f"{method.name}: y_eval has shape {np.shape(solution.y_eval)}, expected ({grid.size}, 2)"
    )
    _check_counters(method, solution)
    assert counter.nfev > 0, f"{method.name} never called problem.rhs (or the second-order accel)"
    exact = problem.reference.values(grid)
    error = float(np.max(np.abs(solution.y_eval - exact)))
    assert error < 1e-2, f"{method.name}: error {error:.3g} on the oscillator at rtol=1e-6 / h=1e-3 is too large"
    assert np.max(np.abs(solution.y_final - problem.reference.final())) < 1e-2, f"{method.name}: y_final is off"
    if caps.events:
        assert len(solution.t_events) == 1, f"{method.name}: expected one array of event times per event"
        found = np.asarray(solution.t_events[0])
        assert found.size == 1 and abs(found[0] - math.pi / 2) < 1e-3, (
            f"{method.name}: the zero of cos t falling in [0, 2] is π/2, found {found}"
        )

    timing = method.solve(counted, _request_for(method, None))
    assert timing.status is Status.OK and timing.y_final is not None, f"{method.name}: a solve without t_eval failed"

    for kind, allowed in (("raise", {Status.FAILED}), ("nan", {Status.FAILED, Status.DIVERGED})):
        row = _run_row(method, _failing(kind))
        assert row["status"] in {str(s) for s in allowed}, (
            f"{method.name}: a right-hand side that {'raises' if kind == 'raise' else 'returns NaN'} gave status "
            f"{row['status']!r} (message {row.get('message')!r}), expected one of {sorted(map(str, allowed))}"
        )
        assert row.get("message"), f"{method.name}: a failure must come with a message"

    check_order(method)


def _run_row(method: Method, problem: Problem) -> dict:
    """The runner's row for ``method`` on ``problem``, both registered for the call only (whatever was
    registered under their names before is put back afterwards)."""
    setting = Setting(rtol=1e-6, atol=1e-8) if method.capabilities.adaptive else Setting(h=1e-3)
    with registered(problem), registered(method):
        return run_cell(Cell(problem.name, (), method.name, setting),
                        RunOptions(repeats=1, time_budget=0.1, time_limit=30.0))


@contextlib.contextmanager
def registered(obj: Method | Problem | ProblemFactory):
    """``obj`` (a method or a problem) registered under its name while the block runs; whatever was
    registered under that name before is put back afterwards. For tests and notebooks::

        with registered(MyMethod()):
            gear_harness.run(["pendulum"], ["my-method"])
    """
    from . import registry

    kind = "method" if isinstance(obj, Method) else "problem"
    table = registry.methods() if kind == "method" else registry.problems()
    previous = table.get(obj.name)
    register = registry.register_method if kind == "method" else registry.register_problem
    register(obj, replace=True)
    try:
        yield
    finally:
        registry.unregister(kind, obj.name)
        if previous is not None:
            registry.restore(kind, obj.name, previous)


def _fd_jacobian(rhs, t: float, y: np.ndarray) -> np.ndarray:
    f0 = np.asarray(rhs(t, y), dtype=float)
    J = np.empty((f0.size, y.size))
    for j in range(y.size):
        step = 1e-7 * max(1.0, abs(y[j]))
        yp, ym = y.copy(), y.copy()
        yp[j] += step
        ym[j] -= step
        J[:, j] = (np.asarray(rhs(t, yp)) - np.asarray(rhs(t, ym))) / (2 * step)
    return J


def check_problem(problem: Problem | ProblemFactory, jacobian_rtol: float = 1e-5) -> None:
    """Check a problem's data against the contract of :class:`gear_harness.core.Problem`; of a factory, its member
    built with the factory's ``quick_params`` (its default member when it declares none)."""
    if isinstance(problem, ProblemFactory):
        problem = problem(**problem.quick_params)
    assert isinstance(problem, Problem), f"{problem!r} is not a gear_harness.Problem"
    name = problem.name
    assert name and isinstance(name, str), "a problem needs a non-empty name"
    y0 = problem.y0
    assert np.all(np.isfinite(y0)), f"{name}: y0 has non-finite entries"
    assert problem.description and problem.citation, f"{name}: give a description and a citation"
    assert all(isinstance(t, str) for t in problem.tags), f"{name}: tags must be strings"
    json.dumps(dict(problem.params))  # parameters become result columns: they must be plain values
    y_in = y0.copy()
    f0 = np.asarray(problem.rhs(problem.t0, y_in))
    assert f0.shape == y0.shape, f"{name}: rhs returned shape {f0.shape}, expected {y0.shape}"
    assert np.all(np.isfinite(f0)), f"{name}: rhs(t0, y0) is not finite"
    assert np.array_equal(y_in, y0), f"{name}: rhs changed its input y"
    if problem.jac is not None and problem.n <= 400:
        rng = np.random.default_rng(7)
        for y in (y0, y0 * (1 + 0.01 * rng.standard_normal(y0.size)) + 1e-3 * rng.standard_normal(y0.size)):
            J = problem.jac(problem.t0, y)
            J = J.toarray() if scipy.sparse.issparse(J) else np.asarray(J)
            assert J.shape == (problem.n, problem.n), f"{name}: jac has shape {J.shape}"
            fd = _fd_jacobian(problem.rhs, problem.t0, np.array(y, dtype=float))
            scale = np.max(np.abs(fd)) + 1e-300
            assert np.max(np.abs(J - fd)) <= jacobian_rtol * scale + 1e-8, (
                f"{name}: the analytic Jacobian differs from finite differences by {np.max(np.abs(J - fd)):.3g}"
            )
    for rtol in (1e-4, 1e-8):
        atol = np.asarray(problem.suggested_atol(rtol), dtype=float)
        assert atol.shape in {(), y0.shape} and np.all(atol > 0), (
            f"{name}: atol_for({rtol}) must be a positive scalar or one value per component, got {atol!r}"
        )
    if problem.reference is not None:
        from .references import resolve

        ref = resolve(problem)
        final = np.asarray(ref.final())
        assert final.shape == y0.shape and np.all(np.isfinite(final)), f"{name}: reference final() is not usable"
        values = ref.values(trajectory_grid(problem))
        if values is not None:
            assert np.shape(values) == (101, problem.n), f"{name}: reference values(grid) has shape {np.shape(values)}"
            assert np.allclose(values[0], y0, rtol=1e-10, atol=1e-12), f"{name}: the reference does not start at y0"
    if problem.second_order is not None:
        so = problem.second_order
        x, v = y0[: so.n_dof], y0[so.n_dof:]
        assert 2 * so.n_dof == problem.n, f"{name}: second-order form has n_dof={so.n_dof} for n={problem.n}"
        expected = np.concatenate([v, np.asarray(so.accel(problem.t0, x, v), dtype=float)])
        assert np.allclose(expected, f0, rtol=1e-12, atol=1e-14), f"{name}: second-order accel disagrees with rhs"
    for qoi in problem.qoi:
        value = qoi.event.fun(problem.t0, y0)
        assert np.isscalar(value) or np.ndim(value) == 0, f"{name}: event {qoi.event.name} must return a scalar"
    assert problem.fingerprint == problem.fingerprint, f"{name}: the fingerprint is not stable"
