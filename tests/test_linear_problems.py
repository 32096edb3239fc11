"""Prothero-Robinson and Dahlquist: exact solutions, Jacobians, parameters and their errors."""

import numpy as np
import pytest
import scipy.linalg
from conftest import method_or_skip
from test_testset import assert_jacobian_matches

from gear_harness.core import Request, Status
from gear_harness.metrics import err_final, trajectory_grid
from gear_harness.problems.linear import dahlquist, parse_eigenvalues, prothero_robinson
from gear_harness.registry import get_problem

# ---------------------------------------------------------------------------------------------
# Prothero-Robinson
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lam", [-1.0, -1e4, -1e6])
def test_prothero_robinson_exact_solution_solves_the_equation(lam):
    """y = sin t makes the residual y' - f(t, y) vanish, whatever λ."""
    problem = prothero_robinson(lam=lam)
    t = np.linspace(problem.t0, problem.t_end, 7)
    y = problem.reference.values(t)
    assert y.shape == (7, 1)
    residual = [np.cos(tk) - problem.rhs(tk, yk)[0] for tk, yk in zip(t, y)]
    assert np.max(np.abs(residual)) <= 1e-15 * abs(lam) + 1e-15
    assert problem.y0.shape == (1,) and problem.y0[0] == 0.0
    assert_jacobian_matches(problem, [problem.y0, np.array([0.7])], t=1.3)


def test_prothero_robinson_names_tags_and_params():
    problem = get_problem("prothero-robinson")
    assert problem.name == "prothero-robinson" and problem.params == {"lam": -1e4, "t_end": 10.0}
    assert {"stiff", "exact-reference"} <= problem.tags and problem.stiff
    assert problem.reference.kind == "exact" and "Prothero" in problem.citation
    mild = get_problem("prothero-robinson:lam=-1")
    assert "nonstiff" in mild.tags and not mild.stiff


@pytest.mark.parametrize("bad", ["0", "1e3", "0.0"])
def test_prothero_robinson_rejects_lambda_not_negative(bad):
    with pytest.raises(ValueError, match=rf"lam={float(bad)!r} must be < 0"):
        get_problem(f"prothero-robinson:lam={bad}")


def test_prothero_robinson_rejects_unknown_parameter():
    with pytest.raises(ValueError, match=r"no parameter mu; allowed: lam, t_end"):
        get_problem("prothero-robinson:mu=-1")


def test_radau_solves_prothero_robinson_at_lambda_minus_1e6():
    problem = prothero_robinson(lam=-1e6)
    solution = method_or_skip("scipy-radau").solve(problem, Request(rtol=1e-8, atol=problem.atol_for(1e-8)))
    assert solution.status is Status.OK, solution.message
    assert err_final(solution.y_final, problem.reference.final()) <= 1e-7


# ---------------------------------------------------------------------------------------------
# Dahlquist
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("-1", (-1,)),
        ("-1;-100;-1e4", (-1, -100, -1e4)),
        ("-1 -100", (-1, -100)),
        (" -2+3j ; 5j ", (-2 + 3j, 5j)),
    ],
)
def test_parse_eigenvalues(text, expected):
    assert parse_eigenvalues(text) == tuple(complex(v) for v in expected)


def test_dahlquist_layout_of_real_and_complex_eigenvalues():
    problem = dahlquist(lam="-1;-3+4j;-100")
    assert problem.n == 4 and problem.component_names == ("y1", "re_y2", "im_y2", "y3")
    assert np.array_equal(problem.y0, [1.0, 1.0, 0.0, 1.0])
    assert np.array_equal(
        problem.jac(0.0, problem.y0),
        np.diag([-1.0, 0.0, 0.0, -100.0]) + np.array([[0, 0, 0, 0], [0, -3, -4, 0], [0, 4, -3, 0], [0, 0, 0, 0]]),
    )


@pytest.mark.parametrize("lam", ["-1", "-1;-100;-1e4", "-0.5+20j;-1e3", "7j"])
def test_dahlquist_exact_solution_is_the_matrix_exponential(lam):
    problem = dahlquist(lam=lam)
    J = problem.jac(0.0, problem.y0)
    grid = trajectory_grid(problem)
    expected = np.array([scipy.linalg.expm(J * t) @ problem.y0 for t in grid])
    assert np.allclose(problem.reference.values(grid), expected, rtol=1e-12, atol=1e-14)
    assert np.allclose(problem.reference.final(), expected[-1], rtol=1e-12, atol=1e-14)
    rng = np.random.default_rng(2)
    assert_jacobian_matches(problem, [problem.y0, rng.standard_normal(problem.n)])


def test_dahlquist_params_are_canonical_text():
    """Equal eigenvalues written differently give the same parameters and fingerprint."""
    a, b = dahlquist(lam="-1;-100"), get_problem("dahlquist:lam=-1.0 -1e2")
    assert a.params["lam"] == b.params["lam"] == "-1.0;-100.0"
    assert a.fingerprint == b.fingerprint
    assert dahlquist(lam=[-1, -100]).params["lam"] == "-1.0;-100.0"


def test_dahlquist_stiffness_tags():
    assert "nonstiff" in dahlquist().tags and not dahlquist().stiff
    assert "stiff" in dahlquist(lam="-1;-1e4").tags and dahlquist(lam="-1;-1e4").stiff
    assert "nonstiff" in dahlquist(lam="1000j").tags  # oscillation without decay is not stiffness


@pytest.mark.parametrize(
    ("bad", "shown"),
    [("1", "1.0"), ("-1;2", "2.0"), ("0", "0.0"), ("-1;0.5+1j", "0.5+1j")],
)
def test_dahlquist_rejects_growing_or_zero_eigenvalues(bad, shown):
    with pytest.raises(
        ValueError, match=r"lam=.*eigenvalue\(s\) " + shown.replace("+", r"\+") + r".*allowed: .*Re λ < 0"
    ):
        get_problem(f"dahlquist:lam={bad}")


def test_dahlquist_rejects_infinite_eigenvalues():
    with pytest.raises(ValueError, match=r"eigenvalue\(s\) -inf that are not finite"):
        dahlquist(lam="-1;-inf")


@pytest.mark.parametrize("bad", ["", "abc", "-1;x"])
def test_dahlquist_rejects_unreadable_eigenvalues(bad):
    with pytest.raises(ValueError, match=r"is not a list of eigenvalues.*allowed: one or more numbers"):
        dahlquist(lam=bad)


def test_radau_solves_stiff_dahlquist():
    problem = dahlquist(lam="-1;-2+10j;-1e5")
    solution = method_or_skip("scipy-radau").solve(problem, Request(rtol=1e-10, atol=problem.atol_for(1e-10)))
    assert solution.status is Status.OK, solution.message
    # the e^{-1e5} component underflows to 0 and is not scored; the others are
    assert err_final(solution.y_final, problem.reference.final()) <= 1e-8
