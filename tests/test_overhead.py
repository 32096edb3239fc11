"""The harness's one counting wrapper (harness/instrument.py): it counts every call exactly, whatever the
backend, notices the deadline within CLOCK_EVERY calls, and passes the problem's exceptions on (issue 18,
item 5). Its cost is measured by benchmarks/overhead_bench.py, not here."""

import dataclasses

import numpy as np
import pytest
from conftest import method_or_skip

from gear_harness.core import Request, Status
from gear_harness.instrument import CLOCK_EVERY, CallCounter, CellTimeout, instrument
from gear_harness.registry import methods
from gear_harness.testing import oscillator


def plainly_counted(problem):
    """``problem`` with its functions counting their calls in a plain dict (the count to check against)."""
    calls = {"rhs": 0, "jac": 0, "accel": 0}
    rhs, jac, accel = problem.rhs, problem.jac, problem.second_order.accel

    def plain_rhs(t, y):
        calls["rhs"] += 1
        return rhs(t, y)

    def plain_jac(t, y):
        calls["jac"] += 1
        return jac(t, y)

    def plain_accel(t, x, v):
        calls["accel"] += 1
        return accel(t, x, v)

    second_order = dataclasses.replace(problem.second_order, accel=plain_accel)
    return dataclasses.replace(problem, rhs=plain_rhs, jac=plain_jac, second_order=second_order), calls


@pytest.mark.parametrize("name", sorted(methods()))
def test_nfev_and_njev_are_exactly_the_calls_the_method_made(name):
    method = method_or_skip(name)
    problem, calls = plainly_counted(oscillator())
    counter = CallCounter()
    request = Request(rtol=1e-6, atol=1e-8) if method.capabilities.adaptive else Request(h=0.05)
    solution = method.solve(instrument(problem, counter), request)
    assert solution.status is Status.OK, solution.message
    assert counter.nfev == calls["rhs"] + calls["accel"] and counter.njev == calls["jac"]
    if not method.capabilities.compiled_rhs:
        assert counter.nfev > 0


def test_the_deadline_is_noticed_within_clock_every_rhs_calls_and_at_each_jacobian():
    counter = CallCounter()
    problem = instrument(oscillator(), counter)
    y = np.array([1.0, 0.0])
    for _ in range(CLOCK_EVERY - 1):
        problem.rhs(0.0, y)
    counter.deadline = 0.0  # long past
    with pytest.raises(CellTimeout):
        problem.rhs(0.0, y)  # the CLOCK_EVERY-th call looks at the clock
    assert isinstance(counter.error, CellTimeout) and counter.nfev == CLOCK_EVERY
    with pytest.raises(CellTimeout):
        problem.jac(0.0, y)
    assert counter.njev == 1


def test_second_order_calls_count_as_rhs_calls_and_see_the_deadline_too():
    counter = CallCounter()
    accel = instrument(oscillator(), counter).second_order.accel
    x, v = np.array([1.0]), np.array([0.0])
    assert accel(0.0, x, v) == pytest.approx(-x) and counter.nfev == 1
    counter.deadline = 0.0
    with pytest.raises(CellTimeout):
        for _ in range(CLOCK_EVERY):
            accel(0.0, x, v)
    assert counter.nfev == CLOCK_EVERY


def test_the_first_exception_of_a_counted_function_is_kept_and_passed_on():
    def rhs(t, y):
        raise FloatingPointError(f"deliberate at t={t}")

    counter = CallCounter()
    problem = instrument(dataclasses.replace(oscillator(), rhs=rhs), counter)
    for t in (1.0, 2.0):
        with pytest.raises(FloatingPointError, match=f"t={t}"):
            problem.rhs(t, np.zeros(2))
    assert str(counter.error) == "deliberate at t=1.0" and counter.nfev == 2
    counter.reset()
    assert counter.error is None and counter.nfev == counter.njev == 0


def test_the_wrappers_let_the_definition_hash_see_the_functions_they_count():
    problem = oscillator()
    counted = instrument(problem, CallCounter())
    assert counted.rhs.__wrapped__ is problem.rhs and counted.jac.__wrapped__ is problem.jac
    assert counted.second_order.accel.__wrapped__ is problem.second_order.accel
    assert counted.fingerprint == problem.fingerprint
    assert instrument(dataclasses.replace(problem, jac=None), CallCounter()).jac is None
