"""The fixed-step Adams–Bashforth–Moulton PECE method (``adams``): coefficients, observed order k."""

from __future__ import annotations

from fractions import Fraction as F

import numpy as np
import pytest
from test_gear_k import STEPS, observed_order, smooth_problem

from gear_harness.core import Problem, Request, Status
from gear_harness.methods.adams import (
    DEFAULT_K,
    MAX_K,
    AdamsPECE,
    adams,
    adams_bashforth_weights,
    adams_moulton_weights,
)
from gear_harness.registry import get_method

#: Hairer, Nørsett & Wanner I, Tables III.1.1 and III.1.2
AB = {
    1: [F(1)],
    2: [F(3, 2), F(-1, 2)],
    3: [F(23, 12), F(-16, 12), F(5, 12)],
    4: [F(55, 24), F(-59, 24), F(37, 24), F(-9, 24)],
    5: [F(1901, 720), F(-2774, 720), F(2616, 720), F(-1274, 720), F(251, 720)],
}
AM = {
    1: [F(1)],
    2: [F(1, 2), F(1, 2)],
    3: [F(5, 12), F(8, 12), F(-1, 12)],
    4: [F(9, 24), F(19, 24), F(-5, 24), F(1, 24)],
    5: [F(251, 720), F(646, 720), F(-264, 720), F(106, 720), F(-19, 720)],
}


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_weights_are_the_exact_tables(k):
    assert adams_bashforth_weights(k) == AB[k]
    assert adams_moulton_weights(k) == AM[k]


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_observed_order_is_k(k):
    t_end, numbers = STEPS[k]
    assert abs(observed_order(AdamsPECE(k), smooth_problem(t_end), t_end / np.array(numbers)) - k) <= 0.2


def test_two_evaluations_per_step():
    solution = AdamsPECE(4).solve(smooth_problem(2.0), Request(h=0.01))
    c = solution.counters
    assert solution.status is Status.OK and c.nsteps == 200
    start = DEFAULT_K - 1
    assert c.nfev_backend == 1 + (3 + 1) * start + 2 * (200 - start)  # f0, the RK4 start, then P-E-C-E


def test_divergence_is_reported():
    problem = Problem(name="stiff", rhs=lambda t, y: -1e5 * y, y0=np.array([1.0]), t_span=(0.0, 1.0))
    with np.errstate(over="ignore", invalid="ignore"):
        solution = adams.solve(problem, Request(h=0.01))
    assert solution.status is Status.DIVERGED and "non-finite" in solution.message


def test_registry_and_traits():
    assert get_method("adams") is adams and adams.k == DEFAULT_K == 4
    assert adams.capabilities.fixed_step and adams.capabilities.order == 4 and not adams.capabilities.implicit
    with pytest.raises(ValueError):
        AdamsPECE(6)
