"""Gaps in the runner's contract checks (issue 20, item 11): each breach is a failed row that names it.

Plugin methods here wrap ``scipy-rk45`` and spoil one part of its solution; plugin problems spoil the pendulum.
"""

import dataclasses
import math
import time

import numpy as np
import pytest
from conftest import method_or_skip

import gear_harness
from gear_harness import instrument as instrumented
from gear_harness.core import Capabilities, Method, PublishedReference, Setting, Solution, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.registry import get_method
from gear_harness.runner import Cell, RunOptions, run_cell
from gear_harness.testing import registered

FAST = RunOptions(repeats=1, time_budget=0.05, time_limit=30.0, isolate=False)


class Spoiled(Method):
    """``scipy-rk45``'s solution with one part spoiled as ``how`` says."""

    capabilities = Capabilities(adaptive=True)
    description = "returns a spoiled solution (a test double)"
    citation = "none (a test double)"

    def __init__(self, how, value=None):
        self.name, self.how, self.value = f"spoiled-{how}", how, value

    def solve(self, problem, request):
        good = get_method("scipy-rk45").solve(problem, request)
        y_final, y_eval, extra = good.y_final, good.y_eval, {}
        if self.how == "complex":
            y_final, y_eval = y_final + self.value * 1j, y_eval + self.value * 1j
        elif self.how == "list":
            y_final = [float(v) for v in y_final]
        elif self.how == "str":
            y_final = np.array([str(v) for v in y_final])
        elif self.how == "setup":
            extra["setup_seconds"] = self.value
        return Solution(status=Status.OK, t_final=good.t_final, y_final=y_final, y_eval=y_eval,
                        counters=good.counters, **extra)


def _row(method, problem="pendulum"):
    with registered(method):
        return run_cell(Cell(problem, (), method.name, Setting(rtol=1e-6)), FAST)


def test_a_complex_state_with_an_imaginary_part_is_a_breach():
    row = _row(Spoiled("complex", 1e3))
    assert row["status"] == "failed", row
    assert "broke its contract" in row["message"] and "imaginary" in row["message"], row["message"]


def test_a_complex_state_with_no_imaginary_part_stays_ok_and_is_measured():
    reference = _row(get_method("scipy-rk45"))
    row = _row(Spoiled("complex", 0.0))
    assert row["status"] == "ok", row["message"]
    assert row["err_final"] == reference["err_final"] and "warnings" not in row, row.get("warnings")


@pytest.mark.parametrize("how", ["list", "str"])
def test_a_final_state_that_is_not_an_array_of_numbers_is_a_breach(how):
    row = _row(Spoiled(how))
    assert row["status"] == "failed", row
    assert "broke its contract" in row["message"] and "y_final" in row["message"], row["message"]
    assert "metrics_message" not in row


@pytest.mark.parametrize("value", [-5, "fast", math.nan, math.inf, True])
def test_setup_seconds_must_be_a_finite_number_at_least_zero(value):
    row = _row(Spoiled("setup", value))
    assert row["status"] == "failed", row
    assert "broke its contract" in row["message"] and "setup_seconds" in row["message"], row["message"]
    assert "setup_s" not in row


@pytest.mark.parametrize("value", [0, 0.25, None])
def test_a_good_setup_seconds_is_kept(value):
    row = _row(Spoiled("setup", value))
    assert row["status"] == "ok", row["message"]
    assert row.get("setup_s") == value


def _pendulum_with(name, **changes):
    return dataclasses.replace(gear_harness.get_problem("pendulum"), name=name, **changes)


def _writes_into_y(rhs):
    def spoiled(t, y):
        out = rhs(t, y)
        y[0] += 1e-3  # a side effect on the method's state
        return out

    return spoiled


@pytest.mark.parametrize("method", ["gear", "scipy-rk45", "rk4", "cvode-bdf"])
def test_an_rhs_that_writes_into_its_input_is_flagged(method):
    base = gear_harness.get_problem("pendulum")
    problem = _pendulum_with("pendulum-writes-y", rhs=_writes_into_y(base.rhs))
    m = method_or_skip(method)
    with registered(problem):
        setting = Setting(h=0.01) if m.capabilities.fixed_step and not m.capabilities.adaptive else Setting(rtol=1e-6)
        row = run_cell(Cell(problem.name, (), method, setting), FAST)
    assert row["status"] == "failed", row
    assert "rhs" in row["message"] and "wrote into" in row["message"], row["message"]


def test_a_jacobian_that_writes_into_its_input_is_flagged():
    base = gear_harness.get_problem("pendulum")
    problem = _pendulum_with("pendulum-jac-writes-y", jac=_writes_into_y(base.jac))
    with registered(problem):
        row = run_cell(Cell(problem.name, (), "scipy-bdf", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "failed" and "jac" in row["message"] and "wrote into" in row["message"], row


def test_a_write_is_caught_within_check_every_calls_and_kept_over_other_errors():
    base = gear_harness.get_problem("pendulum")
    counter = CallCounter()
    counted = instrument(_pendulum_with("pendulum-writes-y", rhs=_writes_into_y(base.rhs)), counter)
    counter.error = ValueError("an earlier error the method caught and went on")
    y = np.array(base.y0)
    with pytest.raises(instrumented.ProblemBreach, match="rhs of problem .pendulum-writes-y. wrote into its argument"):
        for _ in range(instrumented.CHECK_EVERY):
            counted.rhs(0.0, y)
    assert counter.nfev == instrumented.CHECK_EVERY and isinstance(counter.error, instrumented.ProblemBreach)


def test_a_second_order_accel_that_writes_into_its_input_is_caught():
    base = gear_harness.get_problem("pendulum")
    accel = base.second_order.accel

    def spoiled(t, x, v):
        out = accel(t, x, v)
        v[0] = 0.0
        return out

    second = dataclasses.replace(base.second_order, accel=spoiled)
    counter = CallCounter()
    counted = instrument(_pendulum_with("pendulum-writes-v", second_order=second), counter)
    with pytest.raises(instrumented.ProblemBreach, match="accel .* wrote into its argument v"):
        for _ in range(instrumented.CHECK_EVERY):
            counted.second_order.accel(0.0, np.array([0.1]), np.array([0.2]))


def test_a_function_that_leaves_its_input_alone_is_not_flagged():
    base = gear_harness.get_problem("pendulum")
    counter = CallCounter()
    counted = instrument(base, counter)
    y = np.array(base.y0)
    for _ in range(4 * instrumented.CHECK_EVERY):
        counted.rhs(0.0, y)
    counted.jac(0.0, y)
    assert counter.error is None and counter.nfev == 4 * instrumented.CHECK_EVERY


def test_the_write_check_costs_little_per_call():
    """The check is on the hot path: on the cheapest rhs (the pendulum's, about a microsecond) the counting
    wrapper with it must stay within a few times the bare call."""
    problem = gear_harness.get_problem("pendulum")
    counted = instrument(problem, CallCounter())
    y = np.array(problem.y0)

    def per_call(fn, n=20000):
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n):
                fn(0.1, y)
            best = min(best, time.perf_counter() - t0)
        return best / n

    assert per_call(counted.rhs) < 4 * per_call(problem.rhs) + 2e-6


@pytest.mark.parametrize("shape", [(2,), (3, 3), (1, 2)])
@pytest.mark.parametrize("method", ["cvode-bdf", "scipy-bdf", "gear"])
def test_a_jacobian_of_the_wrong_shape_is_an_error_naming_the_shape(method, shape):
    method_or_skip(method)
    problem = _pendulum_with("pendulum-bad-jac", jac=lambda t, y: np.zeros(shape))
    with registered(problem):
        row = run_cell(Cell(problem.name, (), method, Setting(rtol=1e-6)), FAST)
    assert row["status"] == "failed", row
    assert "(2, 2)" in row["message"] and str(shape) in row["message"], row["message"]


@pytest.mark.parametrize("method", ["cvode-bdf", "cvode-bdf-spgmr-lu"])
def test_cvode_checks_the_jacobians_shape_when_called_directly(method):
    cvode = method_or_skip(method)
    problem = _pendulum_with("pendulum-bad-jac", jac=lambda t, y: np.zeros(2))
    solution = cvode.solve(problem, gear_harness.Request(rtol=1e-6, atol=1e-8))
    assert solution.status is Status.FAILED and "(2, 2)" in solution.message and "(2,)" in solution.message


@pytest.mark.parametrize("y_end", [(math.nan, 1.0), (math.nan, math.nan), (math.inf, 1.0)])
def test_a_reference_that_is_not_finite_gives_nan_with_a_reason(y_end):
    problem = _pendulum_with("pendulum-nan-reference", reference=PublishedReference(y_end, "a test"), qoi=())
    with registered(problem):
        row = run_cell(Cell(problem.name, (), "scipy-rk45", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "ok"
    assert math.isnan(row["err_final"]) and math.isnan(row["scd"]), row
    assert "reference" in row["metrics_message"] and "not finite" in row["metrics_message"], row["metrics_message"]
