"""The paper's fixed-step k-step Gear formula (``gear-k``): its coefficient tables exactly, its
observed order by regression, its start, the shortened last step, stiff stability and failures."""

from __future__ import annotations

import math
from fractions import Fraction as F

import numpy as np
import pytest

from gear_harness.core import Event, ExactReference, Problem, Request, Status
from gear_harness.methods.gear_k import (
    DEFAULT_K,
    MAX_K,
    GearK,
    equal_step_formula,
    gear_coefficients,
    gear_k,
    gear_tilde_coefficients,
    lagrange_derivative_weights,
    lagrange_value_weights,
    unequal_step_formula,
)
from gear_harness.registry import get_method, get_problem, methods

#: eq. 18 on an equal grid, as tabulated for the BDF (Gear 1971, Table 11.1; Hairer & Wanner II, III.1):
#: x_m + Σ c_{k,i} x_{m−i} = h g_k f_m
BDF_TABLE = {
    1: ((F(-1),), F(1)),
    2: ((F(-4, 3), F(1, 3)), F(2, 3)),
    3: ((F(-18, 11), F(9, 11), F(-2, 11)), F(6, 11)),
    4: ((F(-48, 25), F(36, 25), F(-16, 25), F(3, 25)), F(12, 25)),
    5: ((F(-300, 137), F(300, 137), F(-200, 137), F(75, 137), F(-12, 137)), F(60, 137)),
    6: ((F(-120, 49), F(150, 49), F(-400, 147), F(75, 49), F(-24, 49), F(10, 147)), F(20, 49)),
}


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_eq18_coefficients_are_the_exact_bdf_table(k):
    assert gear_coefficients(k) == BDF_TABLE[k]


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_eq17_closed_form_is_the_lagrange_construction(k):
    """c~_{k,i} = h l_i'(t_m) of eq. 15–17, computed from the Lagrange basis in exact arithmetic."""
    nodes = [F(-i) for i in range(k + 1)]
    assert tuple(lagrange_derivative_weights(nodes)) == gear_tilde_coefficients(k)


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_formula_is_exact_for_polynomials_of_degree_k(k):
    c, g = gear_coefficients(k)
    for degree in range(k + 1):
        x = [F(-i) ** degree for i in range(k + 1)]  # x(t) = t^degree at t_m = 0, h = 1
        derivative = degree * F(0) ** (degree - 1) if degree else F(0)
        assert x[0] + sum(ci * xi for ci, xi in zip(c, x[1:])) == g * derivative


def test_unequal_formula_reduces_to_the_equal_one():
    h = 0.1
    for k in range(1, MAX_K + 1):
        equal = equal_step_formula(k, k + 1)
        past = 1.0 - h * np.arange(1, k + 2)
        unequal = unequal_step_formula(1.0, past, h, k, k + 1)
        assert np.allclose(unequal.c, equal.c, rtol=1e-12) and unequal.g == pytest.approx(equal.g, rel=1e-12)
        assert np.allclose(unequal.p, equal.p, rtol=1e-12)


def test_predictor_weights_extrapolate_polynomials():
    weights = lagrange_value_weights([F(-1), F(-2), F(-3)], F(0))
    assert weights == [3, -3, 1]


def smooth_problem(t_end: float) -> Problem:
    """y1'' = −y1 (y1 = cos t) and y3' = −y3² (y3 = 1/(1+t)): smooth, nonlinear in y3."""

    def exact(t):
        t = np.asarray(t, dtype=float)
        return np.column_stack([np.cos(t), -np.sin(t), 1.0 / (1.0 + t)])

    return Problem(
        name="smooth-test",
        rhs=lambda t, y: np.array([y[1], -y[0], -y[2] ** 2]),
        jac=lambda t, y: np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -2.0 * y[2]]]),
        y0=np.array([1.0, 0.0, 1.0]),
        t_span=(0.0, t_end),
        reference=ExactReference(exact, t_end, "exact"),
    )


def observed_order(method, problem, steps):
    errors = []
    for h in steps:
        solution = method.solve(problem, Request(h=h))
        assert solution.status is Status.OK, solution.message
        errors.append(np.max(np.abs(solution.y_final - problem.reference.final())))
    return np.polyfit(np.log(steps), np.log(errors), 1)[0]


#: (t_end, numbers of steps) where each order is asymptotic and above roundoff (errors 1e-3 … 1e-11)
STEPS = {
    1: (2.0, [400, 800, 1600, 3200]),
    2: (2.0, [100, 200, 400, 800]),
    3: (4.0, [100, 200, 400, 800]),
    4: (4.0, [50, 100, 200, 400]),
    5: (10.0, [50, 71, 100, 141]),
    6: (10.0, [50, 71, 100, 141]),
}


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_observed_order_is_k(k):
    t_end, numbers = STEPS[k]
    assert abs(observed_order(GearK(k), smooth_problem(t_end), t_end / np.array(numbers)) - k) <= 0.2


def test_observed_order_with_a_shortened_last_step():
    problem = smooth_problem(4.0)
    steps = 4.0 / np.array([101.5, 203.5, 407.5, 815.5])  # never a whole number of steps
    assert abs(observed_order(GearK(4), problem, steps) - 4) <= 0.2


def test_jacobian_and_lu_are_reused():
    solution = GearK(3).solve(smooth_problem(4.0), Request(h=0.01))
    c = solution.counters
    assert c.nsteps == 400
    assert c.njev <= 5 and c.nlu <= 3 * 3 + 3  # the start factors for each substep size, then once
    assert c.nfev_backend < 3 * c.nsteps


def test_finite_difference_jacobian_when_none_is_given():
    base = smooth_problem(2.0)
    problem = Problem(name="smooth-fd", rhs=base.rhs, y0=base.y0, t_span=base.t_span, reference=base.reference)
    solution = GearK(4).solve(problem, Request(h=0.01))
    assert solution.status is Status.OK and solution.counters.njev >= 1
    assert np.max(np.abs(solution.y_final - base.reference.final())) < 1e-7


@pytest.mark.parametrize("k", range(1, MAX_K + 1))
def test_stiff_decay_is_stable(k):
    """y' = −1e6 (y − cos t) − sin t with h = 0.01 (hλ = −1e4): the formulas are stable on the negative axis."""
    lam = -1e6
    problem = Problem(name="stiff-pr", rhs=lambda t, y: lam * (y - np.cos(t)) - np.sin(t),
                      jac=lambda t, y: np.array([[lam]]), y0=np.array([1.0]), t_span=(0.0, 2.0))
    solution = GearK(k).solve(problem, Request(h=0.01))
    assert solution.status is Status.OK
    assert abs(solution.y_final[0] - math.cos(2.0)) < 1e-5


def test_the_paper_table_1_row():
    """The pendulum at h = 0.001: the peak angle to about 1e-8 percent, as Table 1's GEAR row prints."""
    problem = get_problem("pendulum")
    qoi = problem.qoi[0]
    solution = gear_k.solve(problem, Request(h=1e-3, events=(qoi.event,)))
    assert solution.status is Status.OK
    peak = qoi.value(solution.t_events[0][0], solution.y_events[0][0])
    assert abs(peak - qoi.exact) / qoi.exact * 100 < 1e-6


def test_singular_iteration_matrix_fails_cleanly():
    problem = Problem(name="singular", rhs=lambda t, y: -y, jac=lambda t, y: np.full((2, 2), 1e200),
                      y0=np.array([1.0, 1.0]), t_span=(0.0, 1.0))
    solution = GearK(3).solve(problem, Request(h=0.01))
    assert solution.status is Status.FAILED
    assert "singular" in solution.message and solution.t_final == 0.0


def test_events_and_t_eval():
    problem = smooth_problem(4.0)
    grid = np.linspace(0.0, 4.0, 41)
    event = Event("y1-zero", lambda t, y: y[0], direction=-1.0)
    solution = gear_k.solve(problem, Request(h=0.01, t_eval=grid, events=(event,)))
    assert np.max(np.abs(solution.y_eval - problem.reference.values(grid))) < 1e-6
    assert np.allclose(solution.t_events[0], [math.pi / 2], atol=1e-6)


def test_registry_and_traits():
    assert get_method("gear-k") is gear_k and gear_k.name == "gear-k" and gear_k.k == DEFAULT_K
    # gear-k4 is another name for gear-k, not a second registration (a run over every method has one row for it)
    assert get_method(f"gear-k{DEFAULT_K}") is gear_k and f"gear-k{DEFAULT_K}" not in methods()
    assert {f"gear-k{k}" for k in range(1, MAX_K + 1) if k != DEFAULT_K} <= set(methods())
    caps = gear_k.capabilities
    assert caps.fixed_step and caps.order == DEFAULT_K and caps.implicit and caps.uses_jacobian and caps.events
    assert GearK(6).capabilities.order == 6 and GearK(6).name == "gear-k6"
    with pytest.raises(ValueError):
        GearK(7)
