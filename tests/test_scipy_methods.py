"""The solve_ivp wrapper: counters, step count, events, dense output on the grid."""

import numpy as np

from gear_harness.core import Event, Request
from gear_harness.registry import get_method, get_problem
from gear_harness.testing import oscillator


def test_nsteps_is_the_number_of_accepted_steps():
    from scipy.integrate import solve_ivp

    problem = oscillator()
    solution = get_method("scipy-rk45").solve(problem, Request(rtol=1e-6, atol=1e-8))
    direct = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="RK45", rtol=1e-6, atol=1e-8)
    assert solution.counters.nsteps == len(direct.t) - 1 and solution.counters.nfev_backend == direct.nfev
    assert solution.counters.nreject is None


def test_grid_values_come_from_dense_output():
    problem = oscillator()
    grid = np.linspace(0, 2, 101)
    solution = get_method("scipy-dop853").solve(problem, Request(rtol=1e-10, atol=1e-12, t_eval=grid))
    assert np.max(np.abs(solution.y_eval - problem.reference.values(grid))) < 1e-8


def test_lsoda_gets_a_dense_copy_of_a_sparse_jacobian():
    import dataclasses

    import scipy.sparse

    problem = get_problem("pendulum")
    sparse = dataclasses.replace(problem, jac=lambda t, y: scipy.sparse.csr_matrix(problem.jac(t, y)))
    solution = get_method("scipy-lsoda").solve(sparse, Request(rtol=1e-8, atol=1e-10))
    assert solution.status == "ok"


def test_event_direction_is_passed_to_scipy():
    problem = get_problem("pendulum")
    rising = Event("trough", lambda t, y: y[1], direction=1.0)
    solution = get_method("scipy-bdf").solve(problem, Request(rtol=1e-8, atol=1e-10, events=(rising,)))
    assert len(solution.t_events[0]) == 5 and np.all(solution.y_events[0][:, 0] < 0)
