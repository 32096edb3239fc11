"""The handwritten Gear method (``gear``, ``gear-adams``): its kernels alone, then whole solves.

Layers: the Nordsieck kernels against exact values; the constant-step equivalence with the k-step
formulas; tolerance proportionality; agreement with CVODE on the stiff test set; counter budgets;
Jacobian forms (analytic, differences, sparse); clean failures.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.sparse
from conftest import method_or_skip
from scipy.integrate import solve_ivp

from gear_harness.core import ExactReference, Problem, Request, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.methods import nordsieck as nk
from gear_harness.methods.gear import GearAdams, GearBDF, gear, gear_adams
from gear_harness.methods.gear_k import gear_coefficients
from gear_harness.methods.gear_linsys import fd_jacobian_sparse, group_columns
from gear_harness.methods.nordsieck import fd_jacobian_dense
from gear_harness.metrics import err_final
from gear_harness.registry import get_method, get_problem

STIFF_SET = ("vdpol", "rober", "hires", "orego", "pollu")


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


def test_bdf_l_vectors_are_the_products_of_one_plus_x_over_i():
    assert nk.bdf_l_exact(1) == [1, 1]
    assert nk.bdf_l_exact(2) == [1, Fraction(3, 2), Fraction(1, 2)]
    assert nk.bdf_l_exact(3) == [1, Fraction(11, 6), 1, Fraction(1, 6)]
    for q in range(1, 6):
        l = nk.bdf_l_exact(q)
        # Λ(−i) = 0 for i = 1..q: the corrected history still interpolates y_{n−1} … y_{n−q}
        assert all(sum(c * (-i) ** j for j, c in enumerate(l)) == 0 for i in range(1, q + 1))


def test_adams_l_vectors_keep_y_and_the_past_slopes():
    assert nk.adams_l_exact(1) == [1, 1]
    assert nk.adams_l_exact(2) == [1, 2, 1]  # trapezoidal rule: gamma = h/2
    for q in range(1, 13):
        l = nk.adams_l_exact(q)
        assert sum(c * (-1) ** j for j, c in enumerate(l)) == 0  # Λ(−1) = 0
        for i in range(1, q):  # Λ'(−i) = 0
            assert sum(j * c * (-i) ** (j - 1) for j, c in enumerate(l) if j) == 0


def test_adams_error_constants_are_the_textbook_gammas():
    assert [nk.adams_moulton_gamma_star(j) for j in range(7)] == [
        1, Fraction(-1, 2), Fraction(-1, 12), Fraction(-1, 24), Fraction(-19, 720), Fraction(-3, 160),
        Fraction(-863, 60480),
    ]
    assert [nk.adams_bashforth_gamma(j) for j in range(6)] == [
        1, Fraction(1, 2), Fraction(5, 12), Fraction(3, 8), Fraction(251, 720), Fraction(95, 288),
    ]


def _global_error_constant(k: int) -> Fraction:
    """|C_{k+1}| / σ(1) of the k-step formula of eq. 18 from its order conditions (HNW I, III.2):
    Σ α_j y_{n+j} = h Σ β_j f_{n+j} with α_k = 1, α_{k−i} = c_i, β_k = g."""
    c, g = gear_coefficients(k)
    alpha = {k: Fraction(1), **{k - i: ci for i, ci in enumerate(c, start=1)}}
    c_next = (sum(a * j ** (k + 1) for j, a in alpha.items()) - (k + 1) * g * k**k) / math.factorial(k + 1)
    return abs(c_next) / g


@pytest.mark.parametrize("q", range(1, 6))
def test_bdf_test_quantities_are_the_error_constants_of_the_k_step_formulas(q):
    """What a step of BDF-q adds to the global error is C_{q+1}/σ(1) h^{q+1} y^{(q+1)} (= 1/(q+1)), and
    acor ≈ h^{q+1} y^{(q+1)}: tq is that constant; likewise for the estimates at q−1 (from zn[q] =
    h^q y^(q)/q!) and q+1 (from the change of acor, ≈ h^{q+2} y^{(q+2)})."""
    _, g = gear_coefficients(q)
    coef = nk.coefficients(nk.Family.BDF, q)
    assert coef.tq == pytest.approx(float(_global_error_constant(q)), rel=1e-15)
    assert coef.tq_up == pytest.approx(float(_global_error_constant(q + 1)), rel=1e-15)
    assert coef.gamma_factor == pytest.approx(float(g), rel=1e-15)
    if q > 1:
        assert coef.tq_down == pytest.approx(float(_global_error_constant(q - 1)) * math.factorial(q), rel=1e-15)


def test_coefficients_known_values_at_order_one():
    bdf, adams = nk.coefficients(nk.Family.BDF, 1), nk.coefficients(nk.Family.ADAMS, 1)
    assert (bdf.tq, bdf.tq_up, bdf.increase) == pytest.approx((0.5, 1 / 3, 0.5))
    assert (adams.tq, adams.tq_up) == pytest.approx((0.5, 1 / 12))
    with pytest.raises(ValueError):
        nk.coefficients(nk.Family.BDF, 6)


def _taylor_history(poly: np.polynomial.Polynomial, t: float, h: float, q: int) -> np.ndarray:
    return np.array([[poly.deriv(j)(t) * h**j / math.factorial(j)] for j in range(q + 1)])


def test_predict_is_the_taylor_shift_and_leaves_the_history_alone():
    poly = np.polynomial.Polynomial([0.3, -1.0, 2.0, 0.5, -0.25])
    zn = _taylor_history(poly, 0.7, 0.1, 4)
    before = zn.copy()
    out = np.empty_like(zn)
    nk.predict(zn, 4, out)
    assert np.allclose(out, _taylor_history(poly, 0.8, 0.1, 4), rtol=1e-13, atol=1e-15)
    assert np.array_equal(zn, before)


def test_rescale_changes_the_step_the_history_is_scaled_to():
    poly = np.polynomial.Polynomial([1.0, 2.0, -3.0, 0.5])
    zn = _taylor_history(poly, 0.2, 0.1, 3)
    nk.rescale(zn, 3, 0.37)
    assert np.allclose(zn, _taylor_history(poly, 0.2, 0.037, 3), rtol=1e-14)


def test_evaluate_is_the_history_polynomial():
    poly = np.polynomial.Polynomial([1.0, 2.0, -3.0, 0.5])
    zn = _taylor_history(poly, 1.0, 0.5, 3)
    x = np.array([-1.0, -0.3, 0.0])
    assert np.allclose(nk.evaluate(zn, x)[0], poly(1.0 + 0.5 * x), rtol=1e-14)
    assert nk.evaluate(zn, -1.0).shape == (1,)
    assert nk.evaluate(zn, 0.0)[0] == zn[0, 0]


def test_correct_adds_l_times_acor():
    zp = np.arange(6.0).reshape(3, 2)
    out = np.empty((4, 2))
    nk.correct(zp, 2, np.array([1.0, 1.5, 0.5]), np.array([2.0, -2.0]), out)
    assert np.array_equal(out[:3], zp + np.outer([1.0, 1.5, 0.5], [2.0, -2.0]))


def test_weighted_norms_and_step_ratio():
    ewt = nk.error_weights(np.array([1.0, -2.0]), 1e-3, np.array([1e-6, 1e-3]))
    assert np.allclose(ewt, [1 / (1e-3 + 1e-6), 1 / (2e-3 + 1e-3)])
    assert nk.wrms_norm(np.array([3.0, 4.0]), np.array([1.0, 1.0])) == pytest.approx(math.sqrt(12.5))
    assert nk.wrms_norm(np.array([3j, 4.0]), np.array([1.0, 1.0])) == pytest.approx(math.sqrt(12.5))
    assert nk.step_ratio(1.0 / 6.0, 2, 6.0, 0.0) == pytest.approx(1.0)
    assert nk.step_ratio(0.0, 3, 6.0, 1e-6) == pytest.approx(1e6)


def test_history_growth_when_h_shrinks_at_every_step():
    """At eta = 1 the radius is that of the constant-step formula's parasitic roots at h = 0 (zero for
    Adams); when h shrinks at every step it exceeds 1 for Adams at q ≥ 8 only."""
    adams = [nk.coefficients(nk.Family.ADAMS, q) for q in range(1, 13)]
    bdf = [nk.coefficients(nk.Family.BDF, q) for q in range(1, 6)]
    assert all(nk.history_growth(c.l, 1.0) < 0.06 for c in adams)
    assert nk.history_growth(bdf[1].l, 1.0) == pytest.approx(1 / 3)  # BDF2: the root 1/3
    assert [c.damped_when_h_shrinks for c in adams] == [True] * 7 + [False] * 5
    assert all(c.damped_when_h_shrinks for c in bdf)
    assert nk.history_growth(adams[7].l, 0.83) == pytest.approx(1.035, abs=2e-3)


@pytest.mark.parametrize("q", range(1, 6))
def test_constant_step_nordsieck_bdf_is_the_k_step_formula(q):
    """With a constant step, one Nordsieck step (predict, solve for acor, correct) gives the same
    y_{n+1} as eq. 18 of the paper on the values the history interpolates (y' = λy, solved exactly)."""
    lam, h = -0.7, 0.05
    ts = h * np.arange(q + 1)
    ys = np.exp(lam * ts) * (1 + 1e-3 * np.sin(7 * ts))  # any values: the formulas are linear
    # the BDF history at t_q interpolates ys; its slope at t_q is h f_q by eq. 17 (the BDF condition)
    poly = np.polynomial.Polynomial.fit(ts, ys, q, domain=[ts[0], ts[-1]], window=[ts[0], ts[-1]])
    zn = _taylor_history(poly, ts[-1], h, q)
    coef = nk.coefficients(nk.Family.BDF, q)
    zp = np.empty_like(zn)
    nk.predict(zn, q, zp)
    gamma = h * coef.gamma_factor
    # acor = gamma λ (y_pred + acor) − zp[1]/l1  →  linear in acor
    acor = (gamma * lam * zp[0] - zp[1] * coef.gamma_factor) / (1 - gamma * lam)
    y_next = zp[0] + acor
    c, g = gear_coefficients(q)
    past = ys[::-1]
    expected = (-sum(float(ci) * past[i] for i, ci in enumerate(c))) / (1 - h * float(g) * lam)
    assert y_next[0] == pytest.approx(expected[()] if np.ndim(expected) else expected, rel=1e-11)


def test_group_columns_and_sparse_differences():
    n = 30
    pattern = scipy.sparse.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(n, n), format="csc")
    groups = group_columns(pattern)
    assert len(groups) == 3
    dense = pattern.toarray() != 0
    for group in groups:
        assert dense[:, group].sum(axis=1).max() <= 1

    def fun(t, y):
        out = -2 * y**3
        out[1:] += y[:-1]
        out[:-1] += np.sin(y[1:])
        return out

    y = np.linspace(0.1, 1.0, n)
    f = fun(0.0, y)
    inc = np.full(n, 1e-7)
    J_sparse = fd_jacobian_sparse(fun, 0.0, y, f, inc, pattern, groups)
    J_dense = fd_jacobian_dense(fun, 0.0, y, f, inc)
    assert np.allclose(J_sparse.toarray(), J_dense, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Whole solves
# ---------------------------------------------------------------------------------------------


def _counted_solve(method, problem, **request):
    counter = CallCounter()
    solution = method.solve(instrument(problem, counter), Request(**request))
    return solution, counter


def prothero_robinson(lam: float = -1.0e4) -> Problem:
    """y1' = λ (y1 − cos t) − sin t (y1 = cos t), y2' = −y2 + y1 y3, y3' = −y3 (slow, smooth): stiff."""

    def rhs(t, y):
        return np.array([lam * (y[0] - math.cos(t)) - math.sin(t), -y[1] + y[0] * y[2], -y[2]])

    def jac(t, y):
        return np.array([[lam, 0.0, 0.0], [y[2], -1.0, y[0]], [0.0, 0.0, -1.0]])

    def exact(t):
        t = np.asarray(t, dtype=float)
        # y3 = e^{−t}; y2' + y2 = cos t e^{−t}  →  y2 = e^{−t} (1 + sin t)
        return np.column_stack([np.cos(t), np.exp(-t) * (1 + np.sin(t)), np.exp(-t)])

    return Problem(
        name="prothero-robinson-test",
        rhs=rhs,
        jac=jac,
        y0=exact([0.0])[0],
        t_span=(0.0, 10.0),
        reference=ExactReference(exact, 10.0, "exact"),
        stiff=True,
    )


@pytest.mark.parametrize("method", [gear, gear_adams], ids=lambda m: m.name)
def test_tolerance_proportionality(method):
    """The slope of log(error) against log(rtol) is near 1 (between 0.7 and 1.3)."""
    problem = prothero_robinson(lam=-1.0e4 if method is gear else -1.0)
    rtols = np.logspace(-4, -10, 7)
    errors = []
    for rtol in rtols:
        solution = method.solve(problem, Request(rtol=rtol, atol=rtol * 1e-2))
        assert solution.status is Status.OK, solution.message
        errors.append(np.max(np.abs(solution.y_final - problem.reference.final())))
    slope = np.polyfit(np.log(rtols), np.log(errors), 1)[0]
    assert 0.7 <= slope <= 1.3, f"slope {slope:.3f}, errors {errors}"


#: where CVODE itself fails (flag -3, error-test failures) at the suggested atol without an output grid, as the
#: C driver of tests/test_cvode_fidelity.py does too (measured: orego, rtol 1e-4, t = 0 -> 360 in one output)
CVODE_FAILS = {("orego", 1e-4)}


@pytest.mark.parametrize("name", STIFF_SET)
@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-8])
def test_stiff_accuracy_and_work_match_cvode(name, rtol):
    """On the stiff test set: err_final within 10× of cvode-bdf's, and nsteps/nfev at most 1.5× its; where
    CVODE fails honestly (``CVODE_FAILS``), gear must still succeed."""
    cvode = method_or_skip("cvode-bdf")
    problem = get_problem(name)
    atol = problem.suggested_atol(rtol)
    ref = problem.reference.final()
    ours, our_calls = _counted_solve(gear, problem, rtol=rtol, atol=atol)
    theirs, their_calls = _counted_solve(cvode, problem, rtol=rtol, atol=atol)
    assert ours.status is Status.OK, ours.message
    if (name, rtol) in CVODE_FAILS:
        assert theirs.status is Status.FAILED and "flag -3" in theirs.message, theirs.message
        return
    assert theirs.status is Status.OK, theirs.message
    assert err_final(ours.y_final, ref) <= 10 * err_final(theirs.y_final, ref)
    assert ours.counters.nsteps <= 1.5 * theirs.counters.nsteps
    assert our_calls.nfev <= 1.5 * their_calls.nfev


def test_robertson_counter_budget():
    """SciPy's own budget for Robertson (rtol=atol=1e-6 on [0, 1e8]): nfev < 5000, njev < 200; and
    the Jacobian and its LU factors are reused over many steps."""
    def rober(t, y):
        return np.array([-0.04 * y[0] + 1e4 * y[1] * y[2], 0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2,
                         3e7 * y[1] ** 2])

    problem = Problem(name="rober-test", rhs=rober, y0=np.array([1.0, 0.0, 0.0]), t_span=(0.0, 1e8), stiff=True)
    solution, calls = _counted_solve(gear, problem, rtol=1e-6, atol=1e-6)
    assert solution.status is Status.OK
    c = solution.counters
    assert calls.nfev < 5000 and c.njev < 200
    assert c.njev * 10 < c.nsteps and c.nlu * 3 < c.nsteps
    # finite differences: 3 calls per Jacobian, counted by the harness but not in nfev_backend
    assert calls.nfev == c.nfev_backend + problem.n * c.njev


def test_first_step_aims_at_a_hundredth_of_the_tolerance():
    """y' = −y: the estimated error of the first step (order 1) is H0_ERROR = 0.01 of the tolerance,
    not cvHin's 1/4; and that estimate is the step's actual error (h² y''/2 at order 1)."""
    solver = GearBDF(lambda t, y: -y, 0.0, [1.0], 10.0, rtol=1e-3, atol=1e-6)
    solver.step()
    dsm = nk.wrms_norm(solver.acor, solver.ewt) * nk.coefficients(nk.Family.BDF, 1).tq
    assert 0.007 < dsm < 0.013
    actual = abs(solver.y[0] - math.exp(-solver.t)) / (1e-3 * math.exp(-solver.t) + 1e-6)
    assert actual == pytest.approx(dsm, rel=0.05)


def test_order_rises_to_five_on_a_smooth_problem():
    solver = GearBDF(lambda t, y: np.array([y[1], -y[0]]), 0.0, [1.0, 0.0], 20.0, rtol=1e-10, atol=1e-12)
    orders = set()
    while solver.status == "running":
        solver.step()
        orders.add(solver.order)
    assert orders == {1, 2, 3, 4, 5}
    assert abs(solver.y[0] - math.cos(20.0)) < 1e-7


def test_adams_order_goes_beyond_five():
    solver = GearAdams(lambda t, y: np.array([y[1], -y[0]]), 0.0, [1.0, 0.0], 20.0, rtol=1e-12, atol=1e-14)
    top = 1
    while solver.status == "running":
        solver.step()
        top = max(top, solver.order)
    assert top > 5
    assert abs(solver.y[0] - math.cos(20.0)) < 1e-9


def _van_der_pol(mu: float, t_end: float) -> Problem:
    return Problem(name=f"van-der-pol-{mu:g}", rhs=lambda t, y: np.array([y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]]),
                   y0=np.array([2.0, 0.0]), t_span=(0.0, t_end))


def test_adams_at_high_order_recovers_from_repeated_error_failures():
    """Regression: at q ≥ 8, steps that each failed the error test once and passed with h cut by
    ~0.8 fed on themselves (see :func:`gear_harness.methods.nordsieck.history_growth`) until h underflowed, here at
    t = 0.22 on a smooth, nonstiff van der Pol oscillator. The order q−1 is now weighed at each such
    failure."""
    problem = _van_der_pol(1.0, 10.0)
    solution = gear_adams.solve(problem, Request(rtol=1e-12, atol=1e-14))
    assert solution.status is Status.OK, solution.message
    reference = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="DOP853", rtol=1e-13, atol=1e-15)
    assert np.max(np.abs(solution.y_final - reference.y[:, -1])) < 1e-10


@pytest.mark.parametrize("backlash", ["poly7", "exact"])
def test_adams_solves_the_gear_pair_like_cvode_adams(backlash):
    """Regression: gear-adams ended with a step size underflow on the paper's problem at rtol ≤ 1e-8
    (exact backlash: ≤ 1e-6), while CVODE's Adams solved it. Now: error within 10× of its, steps
    within 1.5×."""
    cvode = method_or_skip("cvode-adams")
    problem = get_problem("gear-pair", backlash=backlash)
    reference = cvode.solve(problem, Request(rtol=1e-12, atol=problem.atol_for(1e-12))).y_final
    for rtol in (1e-6, 1e-8):
        request = Request(rtol=rtol, atol=problem.atol_for(rtol))
        ours, theirs = gear_adams.solve(problem, request), cvode.solve(problem, request)
        assert ours.status is Status.OK, ours.message
        assert err_final(ours.y_final, reference) <= 10 * err_final(theirs.y_final, reference)
        assert ours.counters.nsteps <= 1.5 * theirs.counters.nsteps


def test_per_component_tolerances():
    problem = prothero_robinson()
    loose, _ = _counted_solve(gear, problem, rtol=1e-4, atol=1e-6)
    mixed = GearBDF(problem.rhs, 0.0, problem.y0, 10.0, rtol=[1e-4, 1e-9, 1e-4], atol=[1e-6, 1e-12, 1e-6],
                    jac=problem.jac)
    while mixed.status == "running":
        mixed.step()
    exact = problem.reference.final()
    assert abs(mixed.y[1] - exact[1]) < 0.1 * abs(loose.y_final[1] - exact[1])


def _diffusion(n: int, sparse: bool) -> Problem:
    """u_t = u_xx − u³ on (0, 1), Dirichlet zero, n interior points: stiff, with a tridiagonal J."""
    dx = 1.0 / (n + 1)
    lap = scipy.sparse.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n), format="csc") / dx**2
    x = dx * np.arange(1, n + 1)

    def rhs(t, u):
        return lap @ u - u**3

    def jac(t, u):
        J = lap - scipy.sparse.diags(3 * u**2, format="csc")
        return J if sparse else J.toarray()

    return Problem(name=f"diffusion-{'sparse' if sparse else 'dense'}", rhs=rhs, jac=jac,
                   y0=np.sin(np.pi * x) + 0.5 * np.sin(3 * np.pi * x), t_span=(0.0, 0.2), stiff=True,
                   jac_sparsity=lap != 0)


def test_sparse_jacobian_uses_sparse_lu_and_agrees_with_dense():
    dense, _ = _counted_solve(gear, _diffusion(60, sparse=False), rtol=1e-7, atol=1e-10)
    sparse, _ = _counted_solve(gear, _diffusion(60, sparse=True), rtol=1e-7, atol=1e-10)
    assert dense.status is sparse.status is Status.OK
    assert np.allclose(dense.y_final, sparse.y_final, rtol=1e-9, atol=1e-12)
    assert dense.counters.nsteps == sparse.counters.nsteps
    solver = GearBDF(_diffusion(60, True).rhs, 0.0, _diffusion(60, True).y0, 0.2, jac=_diffusion(60, True).jac)
    solver.step()
    assert solver.linsys.sparse and solver.linsys.lu.__class__.__name__ == "SuperLU"


def test_finite_differences_on_a_sparsity_pattern():
    """Without jac but with jac_sparsity: 3 calls per Jacobian (tridiagonal), none counted in nfev_backend."""
    problem = _diffusion(60, sparse=True)
    fd_problem = Problem(name="diffusion-fd", rhs=problem.rhs, y0=problem.y0, t_span=problem.t_span,
                         jac_sparsity=problem.jac_sparsity, stiff=True)
    analytic, _ = _counted_solve(gear, problem, rtol=1e-7, atol=1e-10)
    by_groups, calls = _counted_solve(gear, fd_problem, rtol=1e-7, atol=1e-10)
    assert by_groups.status is Status.OK
    assert np.allclose(by_groups.y_final, analytic.y_final, rtol=1e-6, atol=1e-9)
    assert calls.nfev == by_groups.counters.nfev_backend + 3 * by_groups.counters.njev


def test_t_eval_dense_and_events_through_the_method():
    problem = prothero_robinson(lam=-50.0)
    from gear_harness.core import Event

    grid = np.linspace(0.0, 10.0, 101)
    event = Event("y1-zero-falling", lambda t, y: y[0], direction=-1.0)
    solution = gear.solve(problem, Request(rtol=1e-8, atol=1e-10, t_eval=grid, events=(event,)))
    assert solution.status is Status.OK
    assert np.max(np.abs(solution.y_eval - problem.reference.values(grid))) < 1e-6
    # cos t falls through zero at π/2 and 5π/2 in [0, 10]
    assert np.allclose(solution.t_events[0], [math.pi / 2, 5 * math.pi / 2], atol=1e-6)
    assert solution.y_events[0].shape == (2, 3)
    assert np.allclose(solution.dense(grid), solution.y_eval)


# ---------------------------------------------------------------------------------------------
# Failures are clean
# ---------------------------------------------------------------------------------------------


def test_singular_iteration_matrix_fails_with_its_name():
    """J = 1e200 · ones makes I − γJ exactly singular in floating point for every reachable h."""
    problem = Problem(name="singular", rhs=lambda t, y: -y, jac=lambda t, y: np.full((2, 2), 1e200),
                      y0=np.array([1.0, 1.0]), t_span=(0.0, 1.0))
    solution = gear.solve(problem, Request(rtol=1e-6, atol=1e-8))
    assert solution.status is Status.FAILED
    assert "singular" in solution.message


def test_step_size_underflow_at_a_blow_up():
    """y' = y² from y(0) = 1 blows up at t = 1: the step size underflows before t_end = 2, after bounded work
    (measured: 1922 calls of f for gear, 1221 for gear-adams)."""
    problem = Problem(name="blow-up", rhs=lambda t, y: y**2, jac=lambda t, y: np.diag(2 * y),
                      y0=np.array([1.0]), t_span=(0.0, 2.0))
    for method in (gear, gear_adams):
        solution, calls = _counted_solve(method, problem, rtol=1e-6, atol=1e-8)
        assert solution.status is Status.FAILED
        assert "step size underflow" in solution.message
        assert 0.99 < solution.t_final < 1.0
        assert calls.nfev < 10_000, method.name


def test_step_limit():
    solution = gear.solve(prothero_robinson(), Request(rtol=1e-8, atol=1e-10, max_steps=25))
    assert solution.status is Status.FAILED
    assert "max_steps=25" in solution.message
    assert solution.counters.nsteps == 25 and solution.t_final < 10.0


def test_nan_right_hand_side_fails_after_bounded_work():
    def rhs(t, y):
        return np.array([np.nan]) if t > 0.5 else -y

    solution, calls = _counted_solve(gear, Problem(name="nan", rhs=rhs, y0=np.array([1.0]), t_span=(0.0, 1.0)),
                                     rtol=1e-6, atol=1e-8)
    assert solution.status is Status.FAILED
    assert "non-finite" in solution.message  # the cause is named even when the step size ran out first
    assert solution.t_final <= 0.5 and calls.nfev < 1000


def test_rtol_is_required():
    solution = gear.solve(prothero_robinson(), Request(h=0.1))
    assert solution.status is Status.FAILED and "rtol" in solution.message


def test_registered_objects():
    assert get_method("gear") is gear and get_method("gear-adams") is gear_adams
    assert gear.capabilities.max_order == 5 and gear.capabilities.sparse_jacobian
    assert gear_adams.capabilities.max_order == 12 and not gear_adams.capabilities.uses_jacobian
