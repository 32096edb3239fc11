"""The 2-D Brusselator: the vectorized right-hand side against a loop over grid points, the sparse Jacobian,
parameters, and a solve at the default size."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse
from conftest import method_or_skip
from test_testset import assert_jacobian_matches

from gear_harness import references
from gear_harness.core import Request, Status
from gear_harness.metrics import err_final, trajectory_grid
from gear_harness.problems.brusselator import LARGE_REFERENCE, LARGE_REFERENCE_MAX_N, REFERENCE_MAX_N, brusselator_2d
from gear_harness.references import ComputedReferenceSpec
from gear_harness.registry import get_method, get_problem


def _rhs_by_loops(t, state, N, alpha):
    """Hairer & Wanner's equations written point by point, as a check of the vectorized rhs."""
    u = state[: N * N].reshape(N, N)
    v = state[N * N :].reshape(N, N)
    du, dv = np.empty((N, N)), np.empty((N, N))

    def laplacian(w, i, j):
        return N * N * (w[(i + 1) % N, j] + w[i - 1, j] + w[i, (j + 1) % N] + w[i, j - 1] - 4 * w[i, j])

    for i in range(N):
        for j in range(N):
            # the disk (x - 0.3)² + (y - 0.6)² ≤ 0.1² at x = i/N, y = j/N, in exact rationals
            x, y = Fraction(i, N), Fraction(j, N)
            inside = (x - Fraction(3, 10)) ** 2 + (y - Fraction(6, 10)) ** 2 <= Fraction(1, 100)
            source = 5.0 if inside and t >= 1.1 else 0.0
            du[i, j] = 1 + u[i, j] ** 2 * v[i, j] - 4.4 * u[i, j] + alpha * laplacian(u, i, j) + source
            dv[i, j] = 3.4 * u[i, j] - u[i, j] ** 2 * v[i, j] + alpha * laplacian(v, i, j)
    return np.concatenate((du.ravel(), dv.ravel()))


def test_default_size_name_tags_and_initial_values():
    problem = get_problem("brusselator-2d")
    assert problem.name == "brusselator-2d" and problem.n == 2 * 64 * 64 == 8192
    assert {"stiff", "large", "sparse"} <= problem.tags and problem.stiff
    assert problem.params == {"N": 64, "t_end": 11.5, "alpha": 0.1}
    u0, v0 = problem.y0[:4096].reshape(64, 64), problem.y0[4096:].reshape(64, 64)
    y = np.arange(64) / 64
    assert np.allclose(u0[5], 22 * y * (1 - y) ** 1.5) and np.allclose(v0[:, 5], 27 * y * (1 - y) ** 1.5)
    assert problem.reference is LARGE_REFERENCE and "Computed reference (CVODE BDF" in problem.description
    assert "Hairer & Wanner" in problem.citation


@pytest.mark.parametrize("t", [0.5, 1.1, 2.0])
def test_vectorized_rhs_matches_the_loop(t):
    problem = brusselator_2d(N=10, alpha=0.3)
    state = np.random.default_rng(3).uniform(0.2, 4.0, problem.n)
    assert np.allclose(problem.rhs(t, state), _rhs_by_loops(t, state, 10, 0.3), rtol=1e-13, atol=1e-10)


def test_source_is_on_from_t_1_1_inside_the_disk():
    problem = brusselator_2d(N=64)
    jump = problem.rhs(1.1, problem.y0) - problem.rhs(1.0999, problem.y0)
    inside = np.flatnonzero(np.abs(jump) > 1e-9)
    assert np.allclose(jump[inside], 5.0) and inside.max() < 4096  # only u, only by 5
    assert 100 < inside.size < 160  # π 0.1² 64² ≈ 129 grid points


@pytest.mark.parametrize("t", [0.5, 2.0])
def test_sparse_jacobian_matches_finite_differences_and_sparsity(t):
    problem = brusselator_2d(N=6)
    J = problem.jac(t, problem.y0)
    assert isinstance(J, scipy.sparse.csr_matrix) or J.format == "csr"
    rng = np.random.default_rng(4)
    assert_jacobian_matches(problem, [problem.y0, rng.uniform(0.2, 4.0, problem.n)], t=t)
    pattern = problem.jac_sparsity.toarray() != 0
    assert np.all(pattern[J.toarray() != 0])
    assert pattern.sum() == 2 * 36 * 5 + 2 * 36  # two 5-point Laplacians, two coupling diagonals


@pytest.mark.parametrize(("params", "message"), [({"N": 3}, r"N=3 must be >= 5"), ({"alpha": 0}, r"alpha=0.0 must")])
def test_bad_parameters(params, message):
    with pytest.raises(ValueError, match=message):
        brusselator_2d(**params)
    with pytest.raises(ValueError, match=r"no parameter grid; allowed: N, t_end, alpha"):
        brusselator_2d(grid=8)


def test_small_grids_carry_a_computed_reference(tmp_path, monkeypatch):
    """Up to REFERENCE_MAX_N; at N = 8 it takes about 4 s, and Radau and CVODE agree to 1e-9."""
    assert brusselator_2d(N=REFERENCE_MAX_N).reference == ComputedReferenceSpec()
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path))
    problem = brusselator_2d(N=8)
    ref = references.resolve(problem)
    assert ref.solvers[0] == ("scipy-radau", 1e-13)
    assert ref.values(trajectory_grid(problem)).shape == (101, 128)
    if len(ref.solvers) == 2:
        assert ref.error < 1e-8


def test_large_grids_up_to_n_64_carry_the_large_problem_reference_and_larger_ones_none():
    assert brusselator_2d(N=REFERENCE_MAX_N + 1).reference is LARGE_REFERENCE
    assert brusselator_2d(N=LARGE_REFERENCE_MAX_N).reference is LARGE_REFERENCE
    beyond = brusselator_2d(N=LARGE_REFERENCE_MAX_N + 1)
    assert beyond.reference is None and "No reference above N = 64" in beyond.description
    # two solvers that never form a dense n x n matrix, at a tolerance far below the benchmark's
    for name, rtol in LARGE_REFERENCE.solvers:
        method = get_method(name)
        assert method.capabilities.sparse_jacobian and method.unsupported_reason(beyond) is None and rtol <= 1e-11


def test_the_large_problem_reference_solvers_agree_with_the_small_grid_reference(tmp_path, monkeypatch):
    """On a grid small enough for both references (N = 6, about 2 s), the large-problem solvers reproduce the
    default reference (Radau at 1e-13) to far better than the tolerances the benchmark runs."""
    method_or_skip("cvode-bdf-spgmr-lu")  # the large reference takes its values from it
    monkeypatch.setenv(references.CACHE_ENV, str(tmp_path))
    problem = brusselator_2d(N=6)
    large = references.computed_reference(problem, LARGE_REFERENCE)
    small = references.computed_reference(problem, ComputedReferenceSpec(solvers=(("scipy-radau", 1e-13),)))
    assert large.solvers == LARGE_REFERENCE.solvers  # both solved it
    assert large.error < 1e-8 and err_final(large.final(), small.final()) < 1e-9
    assert "agreed with the values to 6.9e-10" in large.source


@pytest.mark.slow
def test_scipy_bdf_solves_the_default_size_with_its_sparse_jacobian():
    """SciPy BDF with the sparse Jacobian at rtol 1e-6 (about 11 s on the 2-core test machine; the time is
    measured by the benchmark, not asserted here)."""
    problem = get_problem("brusselator-2d")
    solution = method_or_skip("scipy-bdf").solve(problem, Request(rtol=1e-6, atol=problem.atol_for(1e-6)))
    assert solution.status is Status.OK, solution.message
    assert np.all(np.isfinite(solution.y_final)) and 0 < solution.y_final.min() and solution.y_final.max() < 10
