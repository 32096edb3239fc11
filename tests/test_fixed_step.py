"""Observed orders of the fixed-step methods and the step grid."""

import numpy as np
import pytest

from gear_harness.core import Request
from gear_harness.methods.fixed_step import step_grid
from gear_harness.registry import get_method
from gear_harness.testing import oscillator


def observed_order(method, steps):
    problem = oscillator()
    errors = []
    for h in steps:
        solution = method.solve(problem, Request(h=h))
        errors.append(np.max(np.abs(solution.y_final - problem.reference.final())))
    slope, _ = np.polyfit(np.log(steps), np.log(errors), 1)
    return slope


@pytest.mark.parametrize("name, order", [("euler", 1), ("rk4", 4)])
def test_observed_order(name, order):
    steps = np.array([0.02, 0.01, 0.005, 0.0025]) if order > 1 else np.array([0.004, 0.002, 0.001, 0.0005])
    assert abs(observed_order(get_method(name), steps) - order) <= 0.15


def test_step_grid_ends_at_t_end_and_shortens_the_last_step():
    ts = step_grid(0.0, 1.0, 0.3)
    assert ts[-1] == 1.0 and np.allclose(np.diff(ts)[:-1], 0.3) and 0 < ts[-1] - ts[-2] <= 0.3
    assert step_grid(0.0, 1.0, 0.1).size == 11  # a whole number of steps is not padded by rounding


def test_fixed_step_reports_the_step_count_and_rejects_bad_h():
    solution = get_method("rk4").solve(oscillator(), Request(h=0.01))
    assert solution.counters.nsteps == 200 and solution.counters.nreject == 0
    bad = get_method("euler").solve(oscillator(), Request(h=-1.0))
    assert bad.status == "failed" and "h=-1" in bad.message


def test_max_steps_is_enforced():
    solution = get_method("euler").solve(oscillator(), Request(h=1e-3, max_steps=10))
    assert solution.status == "failed" and "max_steps=10" in solution.message
