"""The adaptive one-step base class: Bogacki–Shampine 3(2) written on it, checked against the contract,
its exact solutions, its order, and SciPy's RK23 (the same pair); Dormand–Prince 5(4) with and without its
own continuous extension, against SciPy's RK45 and the Hermite default."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import RK45, solve_ivp
from scipy.interpolate import CubicHermiteSpline

from gear_harness.core import Event, ExactReference, Problem, Request, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.interpolate import hermite_dense
from gear_harness.methods.adaptive import AdaptiveMethod, rk_extension, select_initial_step
from gear_harness.metrics import err_final, err_traj, trajectory_grid
from gear_harness.testing import check_method, oscillator


class BogackiShampine(AdaptiveMethod):
    """Bogacki & Shampine's 3(2) pair, FSAL, propagating the order-3 solution."""

    name = "bs32"
    order, error_order = 3, 2
    description = "Bogacki-Shampine 3(2), FSAL (example of AdaptiveMethod)"
    citation = "Bogacki & Shampine, Appl. Math. Lett. 2 (1989)"

    def attempt(self, problem, t, y, f, h):
        k2 = problem.rhs(t + h / 2, y + h / 2 * f)
        k3 = problem.rhs(t + 3 * h / 4, y + 3 * h / 4 * k2)
        y_new = y + h * (2 / 9 * f + 1 / 3 * k2 + 4 / 9 * k3)
        k4 = problem.rhs(t + h, y_new)
        return y_new, k4, h * (5 / 72 * f - 1 / 12 * k2 - 1 / 9 * k3 + 1 / 8 * k4)


bs32 = BogackiShampine()


def kepler(eccentricity: float = 0.5) -> Problem:
    """The two-body problem over one period 2π: its end state is its start (DETEST D-type)."""
    e = eccentricity

    def rhs(t, y):
        r3 = (y[0] ** 2 + y[1] ** 2) ** 1.5
        return np.array([y[2], y[3], -y[0] / r3, -y[1] / r3])

    y0 = np.array([1 - e, 0.0, 0.0, math.sqrt((1 + e) / (1 - e))])
    return Problem(name="kepler", rhs=rhs, y0=y0, t_span=(0.0, 2 * math.pi),
                   atol_for=lambda rtol: rtol * 1e-2)


def decay() -> Problem:
    """y' = −y + sin t (non-autonomous), y(0) = 1, with its exact solution."""
    def exact(t):
        return (1.5 * np.exp(-t) + 0.5 * (np.sin(t) - np.cos(t)))[:, None]

    return Problem(name="forced-decay", rhs=lambda t, y: -y + np.sin(t), y0=np.array([1.0]), t_span=(0.0, 5.0),
                   reference=ExactReference(exact, 5.0, "y = 3/2 e^-t + (sin t - cos t)/2"))


def test_the_example_passes_the_conformance_kit():
    check_method(bs32)


def test_capabilities_come_from_the_order():
    caps = bs32.capabilities
    assert caps.adaptive and caps.events and caps.order == 3 and not caps.fixed_step
    assert bs32.estimate_order == 2


def test_error_order_defaults_to_one_below_the_order():
    class Pair54(AdaptiveMethod):
        name, order, description = "p54", 5, "test"

    assert Pair54().estimate_order == 4 and Pair54.capabilities.order == 5


def test_a_method_without_attempt_says_so():
    class NoStep(AdaptiveMethod):
        name, order, description = "no-step", 2, "test"

    with pytest.raises(TypeError, match="attempt"):
        NoStep().solve(decay(), Request(rtol=1e-6))


def test_each_step_of_a_fixed_size_has_order_three():
    """The propagated solution converges with order 3 and the error estimate is O(h^3) (local)."""
    problem = decay()
    hs = 5.0 / np.array([40, 80, 160, 320])
    errors, estimates = [], []
    for h in hs:
        t, y = 0.0, problem.y0.copy()
        while t < 5.0 - 1e-12:
            y, _, err = bs32.attempt(problem, t, y, problem.rhs(t, y), h)
            t += h
        errors.append(abs(y[0] - problem.reference.final()[0]))
        _, _, first = bs32.attempt(problem, 0.0, problem.y0, problem.rhs(0.0, problem.y0), h)
        estimates.append(abs(first[0]))
    assert np.polyfit(np.log(hs), np.log(errors), 1)[0] == pytest.approx(3.0, abs=0.15)
    assert np.polyfit(np.log(hs), np.log(estimates), 1)[0] == pytest.approx(3.0, abs=0.15)


def test_error_shrinks_as_the_third_power_of_the_step_count():
    """Adaptive runs at falling tolerances: log error against log nsteps has slope −3."""
    problem = decay()
    steps, errors = [], []
    for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
        solution = bs32.solve(problem, Request(rtol=rtol, atol=rtol))
        steps.append(solution.counters.nsteps)
        errors.append(abs(solution.y_final[0] - problem.reference.final()[0]))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert -3.5 < slope < -2.5


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-8])
def test_the_tolerance_is_reached(rtol):
    problem = decay()
    grid = np.linspace(0.0, 5.0, 51)
    solution = bs32.solve(problem, Request(rtol=rtol, atol=rtol, t_eval=grid))
    assert solution.status is Status.OK and solution.t_final == 5.0
    error = np.max(np.abs(solution.y_eval - problem.reference.values(grid)))
    assert error < 10 * rtol


@pytest.mark.parametrize("rtol", [1e-4, 1e-7])
def test_it_follows_scipy_rk23_step_for_step(rtol):
    """The same pair, the same controller and the same initial step as SciPy's RK23: the same steps (and
    rejections: the same calls of f), the same error."""
    problem = kepler()
    atol = problem.suggested_atol(rtol)
    counter = CallCounter()
    ours = bs32.solve(instrument(problem, counter), Request(rtol=rtol, atol=atol))
    theirs = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="RK23", rtol=rtol, atol=atol)
    assert ours.status is Status.OK
    assert ours.counters.nsteps == theirs.t.size - 1 and counter.nfev == theirs.nfev
    np.testing.assert_allclose(ours.y_final, theirs.y[:, -1], rtol=1e-9, atol=1e-12)
    our_error = np.max(np.abs(ours.y_final - problem.y0))
    scipy_error = np.max(np.abs(theirs.y[:, -1] - problem.y0))
    assert our_error == pytest.approx(scipy_error, rel=1e-6)


def test_rejected_steps_are_counted_and_cost_work():
    counter = CallCounter()
    problem = instrument(kepler(0.9), counter)  # the close approach forces rejections
    solution = bs32.solve(problem, Request(rtol=1e-6))
    counters = solution.counters
    assert counters.nreject > 0
    # 3 calls per attempt (FSAL), 1 for f0 and 1 for the initial-step estimate
    assert counter.nfev == 3 * (counters.nsteps + counters.nreject) + 2


def test_a_non_fsal_method_gets_its_next_slope_from_the_base():
    class Heun(AdaptiveMethod):
        name, order, error_order, description = "heun21", 2, 1, "test"

        def attempt(self, problem, t, y, f, h):
            k2 = problem.rhs(t + h, y + h * f)
            return y + h / 2 * (f + k2), None, h / 2 * (k2 - f)

    counter = CallCounter()
    solution = Heun().solve(instrument(decay(), counter), Request(rtol=1e-5, atol=1e-5))
    counters = solution.counters
    assert solution.status is Status.OK
    assert counter.nfev == (counters.nsteps + counters.nreject) + counters.nsteps + 2
    assert abs(solution.y_final[0] - decay().reference.final()[0]) < 1e-3


def test_max_steps():
    solution = bs32.solve(decay(), Request(rtol=1e-10, atol=1e-10, max_steps=7))
    assert solution.status is Status.FAILED and "max_steps=7" in solution.message
    assert solution.counters.nsteps == 7 and solution.t_final < 5.0


def test_step_size_underflow_at_a_blow_up():
    problem = Problem(name="blow-up", rhs=lambda t, y: y**2, y0=np.array([1.0]), t_span=(0.0, 2.0))
    solution = bs32.solve(problem, Request(rtol=1e-6, atol=1e-8))
    assert solution.status is Status.FAILED and "step size underflow" in solution.message
    assert 0.99 < solution.t_final < 1.01


def test_a_nan_slope_is_diverged_after_bounded_work():
    def rhs(t, y):
        return np.array([np.nan]) if t > 0.5 else -y

    counter = CallCounter()
    solution = bs32.solve(instrument(Problem(name="nan", rhs=rhs, y0=[1.0], t_span=(0.0, 1.0)), counter),
                          Request(rtol=1e-6, atol=1e-8))
    assert solution.status is Status.DIVERGED and "non-finite" in solution.message
    assert solution.t_final <= 0.5 and np.all(np.isfinite(solution.y_final)) and counter.nfev < 1000


def test_the_last_step_lands_on_t_end_exactly():
    problem = Problem(name="line", rhs=lambda t, y: np.ones(1), y0=[0.0], t_span=(0.0, 0.1 * 3))
    solution = bs32.solve(problem, Request(rtol=1e-6))
    assert solution.t_final == problem.t_end
    assert solution.y_final[0] == pytest.approx(problem.t_end, rel=1e-14)


def test_dense_output_and_events():
    problem = oscillator()
    grid = np.linspace(0.0, 2.0, 21)
    event = Event("y_zero", lambda t, y: y[0], direction=-1.0)
    solution = bs32.solve(problem, Request(rtol=1e-8, atol=1e-10, t_eval=grid, events=(event,)))
    assert np.allclose(solution.dense(grid), solution.y_eval)
    assert np.max(np.abs(solution.y_eval - problem.reference.values(grid))) < 1e-6
    assert solution.t_events[0] == pytest.approx([math.pi / 2], abs=1e-7)
    assert solution.y_events[0].shape == (1, 2)
    timing = bs32.solve(problem, Request(rtol=1e-8, atol=1e-10))
    assert timing.dense is None and timing.y_eval is None and timing.counters == solution.counters


def test_initial_step_matches_scipy():
    from scipy.integrate._ivp.common import select_initial_step as scipy_select

    problem = kepler()
    f0 = problem.rhs(0.0, problem.y0)
    ours = select_initial_step(problem, 0.0, problem.y0, f0, 2, 1e-6, 1e-8)
    theirs = scipy_select(problem.rhs, 0.0, problem.y0, problem.t_end, np.inf, f0, 1, 2, 1e-6, 1e-8)
    assert ours == pytest.approx(theirs, rel=1e-12)


# --- the pair's own continuous extension (issue 22) -------------------------------------------------------


class DormandPrinceHermite(AdaptiveMethod):
    """Dormand & Prince's 5(4) pair, FSAL, with SciPy ``RK45``'s coefficients and the default Hermite dense output."""

    name, order, error_order = "dp54-hermite", 5, 4
    description = "Dormand-Prince 5(4), FSAL, cubic Hermite dense output (test)"
    citation = "Dormand & Prince, J. Comput. Appl. Math. 6 (1980) 19-26"

    def attempt(self, problem, t, y, f, h):
        K = np.empty((7, y.size))
        K[0] = f
        for i in range(1, 6):
            K[i] = problem.rhs(t + RK45.C[i] * h, y + h * RK45.A[i, :i] @ K[:i])
        y_new = y + h * RK45.B @ K[:6]
        K[6] = problem.rhs(t + h, y_new)
        return y_new, K[6], h * RK45.E @ K, K


class DormandPrince(DormandPrinceHermite):
    """The same pair with its own continuous extension of order 4 (Shampine 1986; SciPy's ``RK45.P``)."""

    name, dense_order = "dp54", 4
    description = "Dormand-Prince 5(4), FSAL, its order-4 continuous extension (test)"

    def continuous_extension(self, t, h, y, f, y_new, f_new, stages):
        return rk_extension(y, h, stages, RK45.P)


def _trajectory_ratio(method, problem, rtol):
    """err_traj / err_final (the harness's metrics) of ``method`` on ``problem`` at rtol = atol."""
    grid = trajectory_grid(problem)
    solution = method.solve(problem, Request(rtol=rtol, atol=rtol, t_eval=grid))
    exact = problem.reference.values(grid)
    return err_traj(solution.y_eval, exact), err_final(solution.y_final, exact[-1])


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_the_pairs_own_extension_keeps_the_trajectory_error_at_the_final_error(rtol):
    """On the oscillator the order-4 extension's trajectory error is the error at the steps (measured: ratio
    0.91 at rtol 1e-6, 0.95 at 1e-8); the Hermite cubic's is 18 and 44 times larger (its O(h^4) between
    the steps against the 5th-order pair's error at them)."""
    problem = oscillator()
    traj, final = _trajectory_ratio(DormandPrince(), problem, rtol)
    hermite_traj, hermite_final = _trajectory_ratio(DormandPrinceHermite(), problem, rtol)
    assert hermite_final == final  # the same steps: only the dense output differs
    assert traj < 1.5 * final
    assert hermite_traj > 10 * hermite_final


def test_the_extension_gives_scipy_rk45s_dense_output():
    """The same pair, controller and extension as SciPy's RK45: the same steps and the same values between them."""
    problem = kepler()
    grid = np.linspace(0.0, problem.t_end, 37)
    counter = CallCounter()
    ours = DormandPrince().solve(instrument(problem, counter), Request(rtol=1e-7, atol=1e-9, t_eval=grid))
    theirs = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="RK45", rtol=1e-7, atol=1e-9, t_eval=grid)
    assert ours.status is Status.OK and counter.nfev == theirs.nfev
    np.testing.assert_allclose(ours.y_eval, theirs.y.T, rtol=1e-9, atol=1e-11)
    assert np.allclose(ours.dense(grid), ours.y_eval) and ours.dense(grid[5]).shape == (4,)
    assert np.all(np.isnan(ours.dense(np.array([-1.0, problem.t_end + 1.0]))))


def test_the_dense_order_is_declared():
    assert DormandPrinceHermite().dense_order == 3 == bs32.dense_order
    assert DormandPrince().dense_order == 4
    assert DormandPrince.has_extension() and not DormandPrinceHermite.has_extension()


def test_an_extension_without_its_order_is_refused_when_the_class_is_made():
    with pytest.raises(TypeError, match="dense_order"):
        class Undeclared(DormandPrinceHermite):
            def continuous_extension(self, t, h, y, f, y_new, f_new, stages):
                return rk_extension(y, h, stages, RK45.P)


def test_without_an_extension_the_dense_output_is_the_hermite_spline_as_before():
    """A pair that gives no extension keeps the one spline over all steps (its rows do not change), and the
    default continuous_extension is that spline's piece on one step."""
    problem = oscillator()
    grid = trajectory_grid(problem)
    solution = bs32.solve(problem, Request(rtol=1e-6, atol=1e-8, t_eval=grid))
    assert isinstance(solution.dense, CubicHermiteSpline)
    y, f = problem.y0, problem.rhs(0.0, problem.y0)
    y_new, f_new, _ = bs32.attempt(problem, 0.0, y, f, 0.1)
    piece = bs32.continuous_extension(0.0, 0.1, y, f, y_new, f_new, None)
    spline = hermite_dense(np.array([0.0, 0.1]), np.array([y, y_new]), np.array([f, f_new]))
    np.testing.assert_allclose(piece(np.array([0.0, 0.3, 1.0])), spline(np.array([0.0, 0.03, 0.1])), atol=1e-15)


def test_terminal_and_other_events_are_located_on_the_extension():
    """y = (cos t, −sin t): sin t = 1/2 at π/6 (recorded), cos t = 1/2 at π/3 (terminal: the solve stops)."""
    problem = oscillator()
    passing = Event("sin_half", lambda t, y: y[1] + 0.5, direction=-1.0)
    stop = Event("cos_half", lambda t, y: y[0] - 0.5, direction=-1.0, terminal=True)
    solution = DormandPrince().solve(problem, Request(rtol=1e-10, atol=1e-10, events=(passing, stop)))
    assert solution.status is Status.OK
    assert solution.t_events[0] == pytest.approx([math.pi / 6], abs=1e-9)
    assert solution.t_final == pytest.approx(math.pi / 3, abs=1e-9)
    assert solution.t_events[1] == pytest.approx([solution.t_final], abs=1e-15)
    np.testing.assert_allclose(solution.y_final, [0.5, -math.sqrt(3) / 2], atol=1e-9)


def test_an_error_estimate_of_the_wrong_shape_is_refused_with_both_shapes():
    class NormOnly(BogackiShampine):
        name = "bs32-norm"

        def attempt(self, problem, t, y, f, h):
            y_new, f_new, err = super().attempt(problem, t, y, f, h)
            return y_new, f_new, float(np.linalg.norm(err))

    with pytest.raises(ValueError, match=r"error estimate of shape \(\).*state's shape \(2,\)"):
        NormOnly().solve(oscillator(), Request(rtol=1e-6))
