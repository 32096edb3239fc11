"""The pendulum's exact solution: energy conservation, an independent solve, the paper's peak angle."""

import math

import numpy as np
from scipy.integrate import solve_ivp

from gear_harness.registry import get_problem


def test_peak_angle_matches_the_paper():
    problem = get_problem("pendulum")
    assert abs(problem.qoi[0].exact - 0.09586819289916) < 1e-14


def test_exact_solution_conserves_energy():
    problem = get_problem("pendulum")
    t = np.linspace(0, 10, 2001)
    theta, rate = problem.reference.values(t).T
    w0_sq = 9.8
    energy = 0.5 * rate**2 + w0_sq * (1 - np.cos(theta))
    assert np.max(np.abs(energy - energy[0])) < 1e-14


def test_exact_solution_agrees_with_an_independent_solve():
    problem = get_problem("pendulum")
    t = np.linspace(0, 10, 101)
    sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="DOP853", rtol=1e-13, atol=1e-15, t_eval=t)
    assert np.max(np.abs(sol.y.T - problem.reference.values(t))) < 1e-10


def test_parameters_change_the_problem_and_are_checked():
    fast = get_problem("pendulum", rate=1.0)
    assert fast.params["rate"] == 1.0 and fast.fingerprint != get_problem("pendulum").fingerprint
    assert math.isclose(fast.qoi[0].exact, 2 * math.asin(1.0 / (2 * math.sqrt(9.8))))
    for bad, words in (({"rate": 100.0}, "over the top"), ({"g": -1.0}, "must be > 0")):
        try:
            get_problem("pendulum", **bad)
        except ValueError as exc:
            assert words in str(exc)
        else:
            raise AssertionError(f"{bad} was accepted")
