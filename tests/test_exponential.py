"""The exponential methods for the paper's "instantaneous linear algorithm" and "state space method" (with
ETDRK4 and with ETD2RK): contract, φ-function kernel, observed orders, exactness on linear problems, the
limits A → 0, the pendulum's closed-form linearized step, Table 1's magnitude, stiff stability and counters."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from gear_harness.core import ExactReference, Problem, Request, Setting, Status
from gear_harness.methods.exponential import (
    EXPM_MULTIPLY_FROM,
    MAX_N_INSTANTANEOUS_LINEAR,
    MAX_N_STATE_SPACE,
    StateSpace,
    instantaneous_linear,
    phi_matrices,
    state_space,
    state_space_etd2,
)
from gear_harness.methods.fixed_step import rk4
from gear_harness.registry import get_method, get_problem
from gear_harness.runner import Cell, RunOptions, run_cell
from gear_harness.testing import check_method, oscillator

METHODS = [instantaneous_linear, state_space, state_space_etd2]


def final_error(method, problem, h):
    solution = method.solve(problem, Request(h=h))
    assert solution.status is Status.OK, solution.message
    return float(np.max(np.abs(solution.y_final - problem.reference.final())))


@pytest.mark.parametrize("method", METHODS, ids=lambda m: m.name)
def test_conformance(method):
    check_method(method)


@pytest.mark.parametrize("z", [-3.0, 0.5, 2.0])
def test_phi_matrices_match_the_closed_forms(z):
    phi = [float(m[0, 0]) for m in phi_matrices(np.array([[z]]), 3)]
    expected = [math.exp(z), math.expm1(z) / z, (math.expm1(z) - z) / z**2, (math.expm1(z) - z - z * z / 2) / z**3]
    assert np.allclose(phi, expected, rtol=1e-13, atol=0)


def test_phi_matrices_do_not_cancel_for_a_tiny_argument():
    z = 1e-9  # the closed forms lose every digit here; φ_k(z) = 1/k! + z/(k+1)! + O(z²)
    phi = [float(m[0, 0]) for m in phi_matrices(np.array([[z]]), 3)]
    expected = [1 / math.factorial(k) + z / math.factorial(k + 1) for k in range(4)]
    assert np.allclose(phi, expected, rtol=1e-14, atol=0)


def test_phi_matrices_satisfy_the_recurrence_for_a_nonnormal_matrix():
    Z = np.array([[-1.0, 30.0], [0.0, -2.0]])
    E, phi1, phi2, _ = phi_matrices(Z, 3)
    identity = np.eye(2)
    assert np.allclose(E, scipy.linalg.expm(Z), rtol=1e-13, atol=1e-14)
    assert np.allclose(Z @ phi1, E - identity, rtol=1e-12, atol=1e-13)  # φ1(Z) Z = e^Z − I
    assert np.allclose(Z @ phi2, phi1 - identity, rtol=1e-12, atol=1e-13)  # φ2(Z) Z = φ1(Z) − I


# pendulum at a large amplitude (θmax ≈ 1.85 rad: strongly nonlinear) and the non-autonomous Prothero-Robinson
# equation at λ = -1 (a method that dropped ∂f/∂t, or took g at the wrong stage times, loses order there)
ORDER_PROBLEMS = [("pendulum", {"rate": 5.0, "t_end": 2.0}), ("prothero-robinson", {"lam": -1.0, "t_end": 2.0})]
STEPS = {2: np.array([0.04, 0.02, 0.01, 0.005]), 4: np.array([0.1, 0.05, 0.025, 0.0125])}


@pytest.mark.parametrize("method", METHODS, ids=lambda m: m.name)
@pytest.mark.parametrize("problem_name, params", ORDER_PROBLEMS, ids=[p for p, _ in ORDER_PROBLEMS])
def test_observed_order(method, problem_name, params):
    problem = get_problem(problem_name, **params)
    order = method.capabilities.order
    steps = STEPS[order]
    errors = [final_error(method, problem, h) for h in steps]
    slope, _ = np.polyfit(np.log(steps), np.log(errors), 1)
    assert abs(slope - order) <= 0.3, f"{method.name} on {problem_name}: slope {slope:.3f}, errors {errors}"


def test_the_state_space_schemes_by_name_and_order():
    assert (state_space.name, state_space.capabilities.order) == ("state-space", 4)
    assert (state_space_etd2.name, state_space_etd2.capabilities.order) == ("state-space-etd2", 2)
    assert get_method("state-space") is state_space and get_method("state-space-etd2") is state_space_etd2
    with pytest.raises(ValueError, match="'etdrk4', 'etd2rk', got 'etd3'"):
        StateSpace("etd3")


def cosine_field() -> Problem:
    """y' = cos y, y(0) = 0: J(0, y0) = −sin 0 = 0, so A = 0 and g = f."""
    return Problem(name="check-cosine", rhs=lambda t, y: np.cos(y), jac=lambda t, y: np.diag(-np.sin(y)),
                   y0=np.zeros(1), t_span=(0.0, 2.0))


def test_with_a_zero_matrix_the_schemes_are_rk4_and_heun():
    problem, h = cosine_field(), 0.1
    y = problem.y0
    for _ in range(20):  # Heun's method, the explicit trapezoid
        predictor = y + h * np.cos(y)
        y = y + 0.5 * h * (np.cos(y) + np.cos(predictor))
    assert np.allclose(state_space_etd2.solve(problem, Request(h=h)).y_final, y, rtol=1e-13, atol=0)
    assert np.allclose(state_space.solve(problem, Request(h=h)).y_final, rk4.solve(problem, Request(h=h)).y_final,
                       rtol=1e-13, atol=0)


def test_the_order_2_state_space_reading_of_table_1():
    """Table 1's row at h = 0.001: the peak-angle error as the study computes it (through the runner, the peak
    located by the method's events). ETD2RK gives 9.4e-8 % (the paper prints 7.3e-7 %, our order-4 reading is
    more than five decades below it). The audit's 4.7e-7 % is Cox & Matthews' multistep ETD2 (their eq. 6), not ETD2RK.
    The peak is at t ≈ 0.5 s, so a span of 1 s gives the same figure as the paper's 10 s."""
    row = run_cell(Cell("pendulum", (("t_end", 1.0),), "state-space-etd2", Setting(h=1e-3)),
                   RunOptions(repeats=1, time_budget=0.01, isolate=False))
    assert row["status"] == "ok" and row["qoi_source"] == "method"
    assert 9.4e-8 / 3 <= row["peak_angle_pct_err"] <= 9.4e-8 * 3


def linear_problem(A: np.ndarray, y0: np.ndarray, t_end: float) -> Problem:
    """y' = A y on [0, t_end] with its analytic Jacobian and the exact solution e^{tA} y0."""
    return Problem(
        name="check-linear",
        rhs=lambda t, y: A @ y,
        jac=lambda t, y: A,
        y0=y0,
        t_span=(0.0, t_end),
        reference=ExactReference(lambda t: np.array([scipy.linalg.expm(s * A) @ y0 for s in t]), t_end, "e^{tA} y0"),
        description="y' = A y",
    )


def nonnormal_stable_matrix(n: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    return -2.0 * np.eye(n) + rng.standard_normal((n, n)) / math.sqrt(n) + np.diag(np.full(n - 1, 3.0), 1)


@pytest.mark.parametrize("method", METHODS, ids=lambda m: m.name)
@pytest.mark.parametrize("problem", [
    get_problem("dahlquist", lam="-1;-50;-2+15j", t_end=3.0),
    linear_problem(nonnormal_stable_matrix(EXPM_MULTIPLY_FROM + 16), np.linspace(1.0, -1.0, EXPM_MULTIPLY_FROM + 16),
                   3.0),
], ids=["dahlquist", "nonnormal-80"])
@pytest.mark.parametrize("h", [0.37, 1.3])  # 3/h is not whole: the shortened last step is exact too
def test_exact_on_a_linear_constant_coefficient_problem(method, problem, h):
    scale = float(np.max(np.abs(problem.y0)))
    assert final_error(method, problem, h) <= 1e-12 * scale


def closed_form_linearized_pendulum(theta, rate, w0_sq, h):
    """One step of θ'' + ω0² cos θn (θ − θn) + ω0² sin θn = 0 from (θn, θ'n), solved by hand (cos θn > 0):
    θ = θn − tan θn + u with u'' + Ω² u = 0, Ω² = ω0² cos θn, u(0) = tan θn, u'(0) = θ'n."""
    omega = math.sqrt(w0_sq * math.cos(theta))
    u0 = math.tan(theta)
    c, s = math.cos(omega * h), math.sin(omega * h)
    return theta - u0 + u0 * c + rate / omega * s, -u0 * omega * s + rate * c


@pytest.mark.parametrize("rate", [0.3, 4.0])  # the paper's swing (θmax ≈ 0.096) and θmax ≈ 1.39 rad < π/2
def test_instantaneous_linear_is_the_closed_form_linearized_pendulum_step(rate):
    problem = get_problem("pendulum", rate=rate, t_end=1.0)
    w0_sq = problem.params["g"] / problem.params["length"]
    h = 0.01
    theta, theta_dot = problem.y0
    for _ in range(100):
        theta, theta_dot = closed_form_linearized_pendulum(theta, theta_dot, w0_sq, h)
    solution = instantaneous_linear.solve(problem, Request(h=h))
    assert np.allclose(solution.y_final, [theta, theta_dot], rtol=1e-12, atol=1e-14)


def test_all_stay_stable_far_beyond_the_explicit_limit():
    lam = -1e6
    problem = get_problem("prothero-robinson", lam=lam, t_end=10.0)
    h = 0.1  # h |λ| = 1e5; explicit RK4 is stable only for h |λ| ≲ 2.8
    with np.errstate(over="ignore", invalid="ignore"):
        assert get_method("rk4").solve(problem, Request(h=h)).status is not Status.OK
    # the linearization in t leaves the chord error of g = sin t behind, O(h²) whatever λ
    assert final_error(instantaneous_linear, problem, h) <= h**2
    # e^{hA} carries all of λ; ETDRK4 integrates the smooth remainder g(t) = −λ sin t + cos t
    assert final_error(state_space, problem, h) <= 1e-8
    # ETD2RK takes g linear on the step: the last 1/|λ| of it, the only part e^{hA} does not damp, leaves
    # ≈ h |g''| / (2 λ²) ≈ h / (2 |λ|) (2.6e-8 here)
    assert final_error(state_space_etd2, problem, h) <= h / abs(lam)


def test_counters_and_the_finite_difference_jacobian():
    problem = dataclasses.replace(oscillator(), jac=None)
    exact = problem.reference.final()
    for method, njev in ((instantaneous_linear, 200), (state_space, 1), (state_space_etd2, 1)):
        solution = method.solve(problem, Request(h=0.01))
        assert solution.counters.njev == njev and solution.counters.nsteps == 200
        assert solution.counters.nlu is None
        with_jac = method.solve(oscillator(), Request(h=0.01))
        assert np.allclose(solution.y_final, with_jac.y_final, rtol=0, atol=1e-6)
        assert np.max(np.abs(solution.y_final - exact)) < 1e-4


@pytest.mark.parametrize("method, limit", [(instantaneous_linear, MAX_N_INSTANTANEOUS_LINEAR),
                                           (state_space, MAX_N_STATE_SPACE), (state_space_etd2, MAX_N_STATE_SPACE)],
                         ids=lambda x: getattr(x, "name", x))
def test_large_systems_are_refused_with_a_reason(method, limit):
    def sized(n):
        return Problem(name="check-large", rhs=lambda t, y: -y, y0=np.ones(n), t_span=(0.0, 1.0))

    assert method.unsupported_reason(sized(limit)) is None
    reason = method.unsupported_reason(sized(limit + 1))
    assert reason and f"n = {limit + 1}" in reason and f"n = {limit}" in reason


# per distinct step: ETDRK4 φ0…φ3 at hA and φ0, φ1 at hA/2; ETD2RK φ0…φ2 at hA
@pytest.mark.parametrize("method, phi_orders", [(state_space, [3, 1]), (state_space_etd2, [2])],
                         ids=["state-space", "state-space-etd2"])
def test_state_space_forms_its_phi_matrices_once_per_step_size(monkeypatch, method, phi_orders):
    import gear_harness.methods.exponential as exponential

    calls = []
    original = exponential.phi_matrices
    monkeypatch.setattr(exponential, "phi_matrices", lambda Z, p: calls.append(p) or original(Z, p))
    problem = get_problem("pendulum")  # [0, 10]: 10 000 steps at h = 1e-3, 28 at h = 0.37 (the last one shorter)
    for h, sets in ((1e-3, 1), (0.37, 2)):
        calls.clear()
        method.solve(problem, Request(h=h))
        assert calls == phi_orders * sets


@pytest.mark.parametrize("method", METHODS, ids=lambda m: m.name)
def test_a_sparse_jacobian_gives_the_same_steps_as_the_dense_one(method):
    import scipy.sparse

    dense = oscillator()
    sparse = dataclasses.replace(dense, jac=lambda t, y: scipy.sparse.csr_matrix(dense.jac(t, y)))
    assert np.array_equal(method.solve(sparse, Request(h=0.05)).y_final, method.solve(dense, Request(h=0.05)).y_final)
