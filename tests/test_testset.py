"""The IVP Test Set problems: names, shapes, tags and provenance, Jacobians, and the published references.

:func:`assert_jacobian_matches` is shared with the other problem tests.
"""

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse
from conftest import method_or_skip

import gear_harness.problems.testset as testset
from gear_harness.core import Problem, Request, Status
from gear_harness.metrics import err_final
from gear_harness.registry import get_problem

#: name -> (number of unknowns, Fortran file); the dimensions are those of the files' ``prob``
TESTSET = {
    "rober": (3, "rober.f"),
    "hires": (8, "hires.f"),
    "vdpol": (2, "vdpol.f"),
    "vdpolm": (2, "vdpolm.f"),
    "orego": (3, "orego.f"),
    "e5": (4, "e5.f"),
    "pollu": (20, "pollu.f"),
}
#: scipy-radau at this rtol (with the problem's suggested atol) must reach MIN_SCD digits
RADAU_RTOL = 1e-10
MIN_SCD = 9.0


def _fd_jacobian(rhs, t, y, steps):
    """Central differences; exact in exact arithmetic for right-hand sides quadratic in each y_j."""
    columns = []
    for j, h in enumerate(steps):
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        columns.append((np.asarray(rhs(t, yp)) - np.asarray(rhs(t, ym))) / (2.0 * h))
    return np.column_stack(columns)


def assert_jacobian_matches(problem: Problem, points, t=None, rtol=1e-7):
    """``problem.jac`` agrees with central differences of ``problem.rhs`` at each point.

    Each y_j moves by 1e-3 of its own magnitude (or of ``scale``, the largest magnitude of the point,
    when it is 0). Allowed per entry: ``rtol`` relative, plus the rounding error of the difference
    quotient, 1e3 eps (Σ_k |J_ik y_k| + |f_i|) / h_j.
    """
    t = problem.t0 if t is None else t
    for y in points:
        y = np.array(y, dtype=float)
        J = problem.jac(t, y)
        J = J.toarray() if scipy.sparse.issparse(J) else np.asarray(J, dtype=float)
        assert J.shape == (problem.n, problem.n)
        scale = np.max(np.abs(y)) or 1.0
        steps = 1e-3 * np.where(y != 0, np.abs(y), scale)
        fd = _fd_jacobian(problem.rhs, t, y, steps)
        size = np.abs(J) @ np.abs(y) + np.abs(problem.rhs(t, y))
        allowed = rtol * np.abs(J) + 1e3 * np.finfo(float).eps * np.outer(size, 1.0 / steps)
        worst = tuple(int(i) for i in np.unravel_index(np.argmax(np.abs(J - fd) - allowed), J.shape))
        assert np.all(np.abs(J - fd) <= allowed), (
            f"{problem.name}: J{worst} = {J[worst]!r}, finite differences give {fd[worst]!r} at y = {y}"
        )


def _problem(name):
    return getattr(testset, name)


def _sample_points(problem, seed=0):
    """y0 and three random points of the magnitudes of y0 and the published end value (components that
    end below 1e-200 take the largest magnitude instead)."""
    rng = np.random.default_rng(seed)
    magnitude = np.maximum(np.abs(problem.y0), np.abs(problem.reference.final()))
    magnitude = np.where(magnitude > 1e-200, magnitude, np.max(magnitude))
    return [problem.y0] + [magnitude * rng.uniform(0.5, 2.0, problem.n) for _ in range(3)]


@pytest.mark.parametrize("name", TESTSET)
def test_registered_under_its_name(name):
    assert get_problem(name) is _problem(name)
    assert _problem(name).name == name


@pytest.mark.parametrize("name", TESTSET)
def test_shapes_tags_and_provenance(name):
    problem = _problem(name)
    n, fortran = TESTSET[name]
    assert problem.y0.shape == (n,)
    assert problem.reference.final().shape == (n,)
    assert problem.rhs(problem.t0, problem.y0).shape == (n,)
    assert {"stiff", "published-reference"} <= problem.tags and problem.stiff
    assert problem.reference.kind == "published"
    assert fortran in problem.reference.source and "release 2.4" in problem.reference.source
    assert fortran in problem.citation and "Mazzia" in problem.citation
    assert problem.description


@pytest.mark.parametrize("name", TESTSET)
def test_suggested_atol_is_positive_and_scales_with_rtol(name):
    problem = _problem(name)
    for rtol in (1e-4, 1e-10):
        atol = np.asarray(problem.atol_for(rtol), dtype=float)
        assert atol.shape in {(), (problem.n,)} and np.all(atol > 0)
    assert np.allclose(np.asarray(problem.atol_for(1e-4)), 1e6 * np.asarray(problem.atol_for(1e-10)))


@pytest.mark.parametrize("name", TESTSET)
def test_jacobian_matches_finite_differences(name):
    problem = _problem(name)
    assert_jacobian_matches(problem, _sample_points(problem))


def test_the_jacobian_check_catches_a_wrong_entry():
    """The check above can fail: change one small entry of POLLU's Jacobian by 1e-5 of itself."""
    pollu = testset.pollu

    def wrong_jac(t, y):
        J = pollu.jac(t, y)
        J[15, 3] *= 1 + 1e-5  # dfdy(16, 4) = k16
        return J

    with pytest.raises(AssertionError, match=r"J\(15, 3\)"):
        assert_jacobian_matches(dataclasses.replace(pollu, jac=wrong_jac), [pollu.y0])


@pytest.mark.parametrize("name", [n for n in TESTSET if n != "e5"])
def test_radau_reaches_the_published_reference(name):
    """SciPy's Radau at rtol 1e-10 with the suggested atol: at least 9 significant correct digits."""
    problem = _problem(name)
    solution = method_or_skip("scipy-radau").solve(problem, Request(rtol=RADAU_RTOL, atol=problem.atol_for(RADAU_RTOL)))
    assert solution.status is Status.OK, solution.message
    scd = -math.log10(err_final(solution.y_final, problem.reference.final()))
    assert scd >= MIN_SCD, f"{name}: scd {scd:.2f} < {MIN_SCD}"


def test_e5_reaches_what_double_precision_allows():
    """E5's y2, y3 are limited by rounding (see its description): Radau gets within 10x the reference's own
    error, about 3 digits, and no further."""
    problem = testset.e5
    solution = method_or_skip("scipy-radau").solve(problem, Request(rtol=RADAU_RTOL, atol=problem.atol_for(RADAU_RTOL)))
    assert solution.status is Status.OK, solution.message
    assert np.all(solution.y_final[1:3] > 0)
    assert err_final(solution.y_final, problem.reference.final()) <= 10 * problem.reference.error


def test_e5_invariant_and_the_published_error():
    """f2 - f3 - f4 = 0, so y2 - y3 - y4 stays 0; the published end values miss it, which sets their error."""
    rng = np.random.default_rng(1)
    for y in [testset.e5.y0, *(rng.uniform(0, 1e-3, 4) for _ in range(3))]:
        f = testset.e5.rhs(0.0, y)
        assert abs(f[1] - f[2] - f[3]) <= 1e-15 * np.max(np.abs(f))
    y1, y2, y3, y4 = testset.e5.reference.final()
    assert y2 - y3 - y4 == pytest.approx(1.284e-25, rel=1e-3)
    assert testset.e5.reference.error == pytest.approx((y2 - y3 - y4) / (y2 + y3))
    assert all(_problem(name).reference.error == 0.0 for name in TESTSET if name != "e5")


def test_vdpol_and_vdpolm_published_values_describe_the_same_orbit():
    """vdpolm is vdpol in unscaled time t' = 1000 t: y1 agrees and y2 is 1000 times smaller (to 14 digits)."""
    y_scaled, y_unscaled = testset.vdpol.reference.final(), testset.vdpolm.reference.final()
    assert y_unscaled[0] == pytest.approx(y_scaled[0], rel=1e-13)
    assert 1e3 * y_unscaled[1] == pytest.approx(y_scaled[1], rel=1e-13)
