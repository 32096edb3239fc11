"""The Taylor series method: its jets against known series, its coefficients against the pendulum's exact
solution, its observed order, and how it fails (stiff problems, unsupported operations)."""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import binom

from gear_harness.core import Problem, Request, Setting, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.methods.fixed_step import rk4
from gear_harness.methods.taylor import (
    MATH_FUNCTIONS,
    Jet,
    TaylorMethod,
    UnsupportedOperation,
    horner,
    jet_aware_math,
    series_div,
    series_exp,
    series_log,
    series_mul,
    series_pow,
    series_sin_cos,
    series_sqrt,
    series_tanh,
    taylor,
    taylor_2,
    taylor_coefficients,
)
from gear_harness.registry import get_method, get_problem
from gear_harness.runner import Cell, RunOptions, run_cell
from gear_harness.testing import check_method, oscillator

L = 9  # coefficients 0 … 8
K = np.arange(L)
FACTORIAL = np.array([math.factorial(k) for k in K], dtype=float)


def s_plus(value: float) -> np.ndarray:
    """The series of ``value + s``."""
    return Jet.variable(value, L).c


# ---------------------------------------------------------------------------------------------
# kernels and jets against known series
# ---------------------------------------------------------------------------------------------


def test_exp_sin_cos_of_s():
    np.testing.assert_allclose(series_exp(s_plus(0.0)), 1.0 / FACTORIAL, rtol=1e-15)
    sin, cos = series_sin_cos(s_plus(0.0))
    np.testing.assert_allclose(sin, [0, 1, 0, -1 / 6, 0, 1 / 120, 0, -1 / 5040, 0], atol=1e-17)
    np.testing.assert_allclose(cos, [1, 0, -1 / 2, 0, 1 / 24, 0, -1 / 720, 0, 1 / 40320], atol=1e-17)


def test_sin_cos_at_a_point_are_the_shifted_series():
    # sin(a + s) = Σ sin^(k)(a) s^k / k!, and sin^(k)(a) = sin(a + k π/2)
    a = 0.7
    sin, cos = series_sin_cos(s_plus(a))
    np.testing.assert_allclose(sin, np.sin(a + K * np.pi / 2) / FACTORIAL, rtol=1e-13, atol=1e-17)
    np.testing.assert_allclose(cos, np.cos(a + K * np.pi / 2) / FACTORIAL, rtol=1e-13, atol=1e-17)


def test_geometric_series_by_division():
    one, s = np.eye(L)[0], np.eye(L)[1]
    np.testing.assert_allclose(series_div(one, one - s), np.ones(L), rtol=1e-15)
    # 1 / (1 - s)^2 = Σ (k + 1) s^k
    np.testing.assert_allclose(series_div(one, series_mul(one - s, one - s)), K + 1.0, rtol=1e-14)
    # 1 / (1 - s) with the denominator built as a jet
    np.testing.assert_allclose((1.0 / (1.0 - Jet.variable(0.0, L))).c, np.ones(L), rtol=1e-15)


def test_log_sqrt_and_real_powers_of_one_plus_s():
    u = s_plus(1.0)
    expected_log = np.r_[0.0, [(-1.0) ** (k + 1) / k for k in K[1:]]]
    np.testing.assert_allclose(series_log(u), expected_log, rtol=1e-14)
    np.testing.assert_allclose(series_sqrt(u), binom(0.5, K), rtol=1e-14)
    np.testing.assert_allclose(series_pow(u, 0.3), binom(0.3, K), rtol=1e-13)
    np.testing.assert_allclose(series_pow(u, -2), (-1.0) ** K * (K + 1), rtol=1e-14)


def test_integer_power_of_a_series_that_starts_at_zero():
    # y2**2 with y2(t_n) = 0 (ROBER's start): the real-power recurrence would divide by zero
    np.testing.assert_array_equal(series_pow(s_plus(0.0), 3), np.eye(L)[3])
    np.testing.assert_array_equal((Jet.variable(0.0, L) ** 2).c, np.eye(L)[2])


def test_tanh_of_s():
    expected = [0, 1, 0, -1 / 3, 0, 2 / 15, 0, -17 / 315, 0]
    np.testing.assert_allclose(series_tanh(s_plus(0.0)), expected, atol=1e-16)


def test_products_of_series():
    np.testing.assert_allclose(series_mul(series_exp(s_plus(0.0)), series_exp(s_plus(0.0))), 2.0**K / FACTORIAL)
    # sin² + cos² = 1 exactly as series
    sin, cos = series_sin_cos(s_plus(1.3))
    np.testing.assert_allclose(series_mul(sin, sin) + series_mul(cos, cos), np.eye(L)[0], atol=1e-15)


def test_numpy_dispatch_matches_the_methods():
    x = Jet.variable(0.4, L)
    np.testing.assert_array_equal(np.sin(x).c, x.sin().c)
    np.testing.assert_array_equal(np.exp(x).c, series_exp(x.c))
    np.testing.assert_allclose((np.float64(3.0) * x).c, 3.0 * x.c)
    np.testing.assert_allclose((2.0**x).c, np.exp(x * math.log(2.0)).c)
    arr = np.empty(2, dtype=object)
    arr[0], arr[1] = x, 2.0 * x
    # an object array: NumPy calls the elements' own sin(); a float array times a jet goes element by element
    np.testing.assert_array_equal(np.sin(arr)[1].c, (2.0 * x).sin().c)
    product = np.array([1.0, -1.0]) * x
    np.testing.assert_allclose(product[1].c, -x.c)
    np.testing.assert_allclose(np.sum(np.stack([x, x])).c, 2.0 * x.c)


def test_comparisons_use_the_value():
    x = Jet.variable(-2.0, 3)
    assert x < -1.0 and abs(x) > 1.5 and max(x, -3.0) is x
    np.testing.assert_array_equal(abs(x).c, [2.0, -1.0, 0.0])


def test_float_conversion_is_refused():
    with pytest.raises(UnsupportedOperation, match="float"):
        float(Jet.variable(1.0, 3))


# ---------------------------------------------------------------------------------------------
# the method's coefficients and step
# ---------------------------------------------------------------------------------------------


def test_pendulum_coefficients_match_the_exact_solution():
    # the Taylor coefficients of the exact θ(t), θ'(t) (Jacobi elliptic functions) at t*, from a degree-16
    # Chebyshev fit on [t* - 0.3, t* + 0.3]: good to ~1e-9 of the largest for the first seven
    problem = get_problem("pendulum")
    t_star, order = 0.8, 6
    y_star = problem.reference.values(np.array([t_star]))[0]
    coefficients = taylor_coefficients(problem.rhs, t_star, y_star, order)
    s = 0.3 * np.cos(np.pi * (np.arange(60) + 0.5) / 60)
    exact = problem.reference.values(t_star + s)
    for i in range(2):
        fitted = np.polynomial.Chebyshev.fit(s, exact[:, i], 16).convert(kind=np.polynomial.Polynomial).coef
        scale = np.abs(fitted[: order + 1]).max()
        np.testing.assert_allclose(coefficients[:, i], fitted[: order + 1], atol=1e-8 * scale)


def test_horner_sums_the_series():
    coefficients = np.array([[1.0, 2.0], [3.0, 0.0], [5.0, -1.0]])
    np.testing.assert_allclose(horner(coefficients, 0.5), [1 + 1.5 + 1.25, 2.0 - 0.25])


def test_conformance():
    check_method(taylor)


def test_names_orders_and_the_rhs_call_count():
    assert (taylor.name, taylor.capabilities.order) == ("taylor", 4)
    assert (taylor_2.name, taylor_2.capabilities.order) == ("taylor-2", 2)
    assert get_method("taylor") is taylor and get_method("taylor-2") is taylor_2
    assert (TaylorMethod(8).name, TaylorMethod(8).capabilities.order) == ("taylor-8", 8)
    with pytest.raises(ValueError):
        TaylorMethod(0)
    counter = CallCounter()
    solution = TaylorMethod(3).solve(instrument(oscillator(), counter), Request(h=0.1))
    # p calls per step on jets, one on floats for the last slope
    assert solution.counters.nsteps == 20 and counter.nfev == 3 * 20 + 1


@pytest.mark.parametrize("order", [2, 4, 6])
def test_observed_order_on_the_pendulum(order):
    problem = get_problem("pendulum")
    steps = np.array([0.04, 0.02, 0.01])
    errors = [np.max(np.abs(TaylorMethod(order).solve(problem, Request(h=h)).y_final - problem.reference.final()))
              for h in steps]
    slope, _ = np.polyfit(np.log(steps), np.log(errors), 1)
    assert abs(slope - order) <= 0.3


def test_the_order_2_reading_of_table_1():
    """Table 1's Taylor row at h = 0.001: the peak-angle error as the study computes it (through the runner, the
    peak located by the method's events) is the audit's 2.3e-7 % at order 2 (the paper prints 9.4e-7 %; order 4
    is more than five decades below it). The peak is at t ≈ 0.5 s, so a span of 1 s gives the same figure as 10 s."""
    row = run_cell(Cell("pendulum", (("t_end", 1.0),), "taylor-2", Setting(h=1e-3)),
                   RunOptions(repeats=1, time_budget=0.01, isolate=False))
    assert row["status"] == "ok" and row["qoi_source"] == "method"
    assert 2.3e-7 / 3 <= row["peak_angle_pct_err"] <= 2.3e-7 * 3


def test_math_module_is_restored_and_unchanged_for_floats():
    originals = {name: getattr(math, name) for name in MATH_FUNCTIONS}
    taylor.solve(get_problem("pendulum"), Request(h=0.5))
    assert {name: getattr(math, name) for name in MATH_FUNCTIONS} == originals  # each one, by identity
    assert all(getattr(math, name) is f for name, f in originals.items())
    with jet_aware_math():
        assert math.sin(0.5) == originals["sin"](0.5) and math.sqrt(2.0) == originals["sqrt"](2.0)
        assert math.log(3.0) == originals["log"](3.0) and math.fabs(-1.5) == 1.5


# ---------------------------------------------------------------------------------------------
# the gear pair, stiff problems, unsupported operations
# ---------------------------------------------------------------------------------------------


def test_gear_pair_poly7_error_comparable_to_rk4():
    problem = get_problem("gear-pair:backlash=poly7,settle_periods=2,periods=2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="DOP853", rtol=1e-13, atol=1e-13)
        errors = {m.name: np.max(np.abs(m.solve(problem, Request(h=0.2)).y_final - reference.y[:, -1]))
                  for m in (taylor, rk4)}
    assert errors["taylor"] < 3.0 * errors["rk4"] and errors["rk4"] < 3.0 * errors["taylor"]


@pytest.mark.parametrize("name, t_end, h", [("rober", 10.0, 0.01), ("e5", 1e3, 0.1)])
def test_stiff_problem_diverges_instead_of_crashing(name, t_end, h):
    # h |λ| far outside the method's (bounded) stability region once the fast transient has formed
    problem = dataclasses.replace(get_problem(name), t_span=(0.0, t_end))
    solution = taylor.solve(problem, Request(h=h))
    assert solution.status is Status.DIVERGED and "non-finite" in solution.message
    assert solution.counters.nsteps < 10


def _fills_a_float_array(t, y):
    out = np.empty(2)
    out[0], out[1] = y[1], -y[0]
    return out


def _problem(rhs) -> Problem:
    return Problem(name="unsupported-rhs", rhs=rhs, y0=np.array([0.5, 0.1]), t_span=(0.0, 1.0))


@pytest.mark.parametrize(
    "rhs, named",
    [
        (lambda t, y: np.array([np.arctan(y[0]), y[1]]), "numpy.arctan"),
        (lambda t, y: np.arctan(y), "arctan"),
        (lambda t, y: np.array([np.sinh(t), y[0]]), "numpy.sinh"),
        (lambda t, y: np.array([math.atan(y[0]), y[1]]), "float"),
        (_fills_a_float_array, "float"),
    ],
)
def test_unsupported_operation_is_a_failed_solution_naming_it(rhs, named):
    solution = taylor.solve(_problem(rhs), Request(h=0.1))
    assert solution.status is Status.FAILED and named in solution.message
