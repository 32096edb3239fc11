"""The OdeSolver adapter: a third-party-style solver wrapped in one line passes the conformance kit and
runs in the harness; SciPy's own solvers wrapped by it agree with ``solve_ivp`` to the bit; its
failures, options, step limit, events and Jacobian passing."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse
from scipy.integrate import LSODA, RK45, DenseOutput, OdeSolver, Radau, solve_ivp

import gear_harness
from gear_harness.core import Capabilities, Event, Problem, Request, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.methods.adapters import OdeSolverMethod, constructor_parameters, derived_capabilities
from gear_harness.methods.gear import GearAdams, GearBDF, gear, gear_adams
from gear_harness.registry import get_problem
from gear_harness.testing import check_method, oscillator, registered

# ---------------------------------------------------------------------------------------------
# A third-party solver, written as SciPy asks (``_step_impl``, ``_dense_output_impl``)
# ---------------------------------------------------------------------------------------------


class Linear(DenseOutput):
    def __init__(self, t_old, t, y_old, y):
        super().__init__(t_old, t)
        self.y_old, self.y = y_old, y

    def _call_impl(self, t):
        x = (t - self.t_old) / (self.t - self.t_old)
        return np.multiply.outer(self.y_old, 1 - x) + np.multiply.outer(self.y, x)


class HeunEuler(OdeSolver):
    """Heun's method with Euler's as the embedded one: an adaptive 2(1) pair in ten lines."""

    order = 2

    def __init__(self, fun, t0, y0, t_bound, rtol=1e-3, atol=1e-6, first_step=1e-3, **extraneous):
        super().__init__(fun, t0, y0, t_bound, vectorized=False)
        if not first_step > 0:
            raise ValueError(f"first_step must be positive, got {first_step}")
        self.rtol, self.atol, self.h_abs, self.f, self.nreject = rtol, atol, first_step, self.fun(t0, self.y), 0

    def _step_impl(self):
        while True:
            h = min(self.h_abs, self.t_bound - self.t)
            k2 = self.fun(self.t + h, self.y + h * self.f)
            y_new = self.y + h / 2 * (self.f + k2)
            err = np.linalg.norm(h / 2 * (k2 - self.f) / (self.atol + self.rtol * np.abs(y_new))) / self.n**0.5
            self.h_abs = h * min(5.0, max(0.2, 0.9 / max(err, 1e-10) ** 0.5))
            if err <= 1.0:
                self.y_old, self.y, self.t, self.f = self.y, y_new, self.t + h, k2
                return True, None
            self.nreject += 1
            if self.h_abs < 1e-14 * max(1.0, abs(self.t)):
                return False, f"HeunEuler: step size too small at t={self.t:.6g}"

    def _dense_output_impl(self):
        return Linear(self.t_old, self.t, self.y_old, self.y)


heun_euler = OdeSolverMethod("heun-euler", HeunEuler, description="Heun-Euler 2(1) (test plugin)", citation="test")


def decay(n: int = 3) -> Problem:
    return Problem(name="decay", rhs=lambda t, y: -np.arange(1.0, n + 1) * y, y0=np.ones(n), t_span=(0.0, 2.0),
                   jac=lambda t, y: -np.diag(np.arange(1.0, n + 1)))


def van_der_pol(mu: float = 10.0) -> Problem:
    return Problem(
        name="vdp", rhs=lambda t, y: np.array([y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]]),
        jac=lambda t, y: np.array([[0.0, 1.0], [-2 * mu * y[0] * y[1] - 1.0, mu * (1 - y[0] ** 2)]]),
        y0=np.array([2.0, 0.0]), t_span=(0.0, 20.0), stiff=True,
    )


# ---------------------------------------------------------------------------------------------
# One line makes a method
# ---------------------------------------------------------------------------------------------


def test_a_wrapped_third_party_solver_passes_the_conformance_kit():
    check_method(heun_euler)


def test_capabilities_are_derived_from_the_class():
    caps = heun_euler.capabilities
    assert caps == Capabilities(adaptive=True, order=2, events=True, terminal_events=True)
    radau = derived_capabilities(Radau, order=5)
    assert radau.uses_jacobian and radau.implicit and radau.sparse_jacobian and radau.order == 5
    assert derived_capabilities(RK45).order == 5 and not derived_capabilities(RK45).uses_jacobian
    lsoda = derived_capabilities(LSODA)
    assert lsoda.uses_jacobian and not lsoda.sparse_jacobian and lsoda.order is None
    given = Capabilities(adaptive=True, max_order=3)
    assert OdeSolverMethod("x", Radau, description="d", capabilities=given).capabilities is given


def test_constructor_parameters_follow_forwarded_options():
    class Forwarding(Radau):
        def __init__(self, fun, t0, y0, t_bound, **options):
            super().__init__(fun, t0, y0, t_bound, **options)

    assert {"jac", "jac_sparsity"} <= constructor_parameters(Forwarding)
    assert "jac" not in constructor_parameters(RK45)  # swallowed by **extraneous, not accepted
    assert "jac" not in constructor_parameters(HeunEuler)
    assert "jac" in constructor_parameters(GearAdams)


def test_the_adapter_refuses_what_it_cannot_wrap():
    with pytest.raises(TypeError, match="OdeSolver"):
        OdeSolverMethod("bad", solve_ivp, description="d")
    with pytest.raises(ValueError, match="rtol"):
        OdeSolverMethod("bad", RK45, description="d", options={"rtol": 1e-3})


def test_the_fingerprint_covers_solver_and_options():
    base = OdeSolverMethod("fp", RK45, description="d")
    assert base.fingerprint == OdeSolverMethod("fp", RK45, description="d").fingerprint
    assert base.fingerprint != OdeSolverMethod("fp", HeunEuler, description="d").fingerprint
    assert base.fingerprint != OdeSolverMethod("fp", RK45, description="d", options={"max_step": 0.1}).fingerprint
    assert base.fingerprint != OdeSolverMethod("fp", RK45, description="d", version="2").fingerprint


def test_a_wrapped_solver_runs_in_the_harness(db):
    direct = heun_euler.solve(get_problem("pendulum"), Request(rtol=1e-4, atol=1e-6))
    with registered(heun_euler):
        frame = gear_harness.run(["pendulum"], ["heun-euler"], rtol=[1e-4], atol=1e-6, db=db, repeats=1,
                                 time_budget=0.1)
    row = frame.iloc[0]
    assert row["status"] == "ok", row["message"]
    assert row["nsteps"] == direct.counters.nsteps > 0
    assert row["nreject"] == direct.counters.nreject
    assert row["nfev_backend"] == direct.counters.nfev_backend == row["nfev"]
    assert row["njev"] == 0 and row["nlu"] == 0


# ---------------------------------------------------------------------------------------------
# SciPy's solvers through the adapter are solve_ivp, step for step
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "solver, problem, options",
    [(RK45, oscillator, {}), (RK45, oscillator, {"first_step": 1e-3, "max_step": 0.05}), (Radau, van_der_pol, {})],
    ids=["rk45", "rk45-options", "radau"],
)
def test_scipy_solvers_agree_with_solve_ivp(solver, problem, options):
    problem = problem()
    method = OdeSolverMethod(f"adapted-{solver.__name__}", solver, description="d", options=options)
    counter = CallCounter()
    ours = method.solve(instrument(problem, counter), Request(rtol=1e-6, atol=1e-8))
    jac = {"jac": problem.jac} if method.capabilities.uses_jacobian else {}
    sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method=solver, rtol=1e-6, atol=1e-8, **jac, **options)
    assert ours.status is Status.OK and sol.status == 0
    c = ours.counters
    assert (c.nfev_backend, c.njev, c.nlu, c.nsteps) == (sol.nfev, sol.njev, sol.nlu, sol.t.size - 1)
    assert counter.nfev == sol.nfev and counter.njev == (sol.njev if jac else 0)
    assert c.nreject is None  # SciPy's solvers do not count rejections
    np.testing.assert_array_equal(ours.y_final, sol.y[:, -1])
    if solver is Radau:
        assert c.njev > 0 and c.nlu > 0


def test_t_eval_and_events_agree_with_solve_ivp():
    problem = Problem(name="osc", rhs=oscillator().rhs, y0=[1.0, 0.0], t_span=(0.0, 10.0))
    event = Event("falling", lambda t, y: y[0], direction=-1.0)
    grid = np.linspace(0.0, 10.0, 41)
    method = OdeSolverMethod("rk45", RK45, description="d")
    ours = method.solve(problem, Request(rtol=1e-8, atol=1e-10, t_eval=grid, events=(event,)))
    scipy_event = lambda t, y: y[0]  # noqa: E731
    scipy_event.direction = -1.0
    sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="RK45", rtol=1e-8, atol=1e-10,
                    dense_output=True, events=scipy_event)
    np.testing.assert_allclose(ours.y_eval, sol.sol(grid).T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ours.t_events[0], [math.pi / 2, 5 * math.pi / 2], atol=1e-7)
    np.testing.assert_allclose(ours.t_events[0], sol.t_events[0], atol=1e-12)
    assert ours.y_events[0].shape == (2, 2)
    np.testing.assert_allclose(ours.dense(grid), ours.y_eval)
    plain = method.solve(problem, Request(rtol=1e-8, atol=1e-10))
    assert plain.dense is None and plain.y_eval is None and plain.counters == ours.counters


# ---------------------------------------------------------------------------------------------
# Limits and failures
# ---------------------------------------------------------------------------------------------


def test_max_steps_is_honoured():
    problem = oscillator()
    method = OdeSolverMethod("rk45", RK45, description="d")
    solution = method.solve(problem, Request(rtol=1e-8, atol=1e-10, max_steps=5))
    sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="RK45", rtol=1e-8, atol=1e-10)
    assert solution.status is Status.FAILED
    assert "max_steps=5" in solution.message and f"t={sol.t[5]:.8g}" in solution.message
    assert solution.counters.nsteps == 5 and solution.t_final == sol.t[5]


def test_a_failing_step_gives_its_message():
    class GivesUp(HeunEuler):
        def _step_impl(self):
            if self.t > 0.5:
                return False, "the flux capacitor ran dry"
            return super()._step_impl()

    method = OdeSolverMethod("gives-up", GivesUp, description="d")
    solution = method.solve(decay(), Request(rtol=1e-5))
    assert solution.status is Status.FAILED and solution.message == "the flux capacitor ran dry"
    assert 0.5 < solution.t_final < 2.0 and solution.counters.nsteps > 0


def test_a_non_finite_state_is_diverged():
    class Reckless(HeunEuler):  # accepts every step
        def _step_impl(self):
            h = min(self.h_abs, self.t_bound - self.t)
            self.y_old, self.y, self.t = self.y, self.y + h * self.fun(self.t, self.y), self.t + h
            return True, None

    problem = Problem(name="nan", rhs=lambda t, y: np.array([np.nan]) if t > 0.5 else -y, y0=[1.0],
                      t_span=(0.0, 1.0))
    solution = OdeSolverMethod("reckless", Reckless, description="d").solve(problem, Request(rtol=1e-3))
    assert solution.status is Status.DIVERGED and "non-finite" in solution.message


@pytest.mark.parametrize("options, expected", [({"max_step": -1.0}, "max_step"), ({"first_step": 5.0}, "first_step")])
def test_a_bad_constructor_option_is_a_failure_row(options, expected):
    method = OdeSolverMethod("bad-option", Radau, description="d", options=options)
    solution = method.solve(decay(), Request(rtol=1e-6))
    assert solution.status is Status.FAILED and expected in solution.message
    assert "Radau could not be set up: ValueError" in solution.message


def test_an_option_the_solver_does_not_name_is_refused_when_the_method_is_made():
    with pytest.raises(ValueError, match="takes no option bogus"):
        OdeSolverMethod("bad-option", Radau, description="d", options={"bogus": 1})


def test_a_bad_option_of_a_third_party_solver_is_a_failure_row_in_the_runner(db):
    method = OdeSolverMethod("heun-bad", HeunEuler, description="d", options={"first_step": -1.0})
    with registered(method):
        frame = gear_harness.run(["pendulum"], ["heun-bad"], rtol=[1e-4], db=db, repeats=1, time_budget=0.1)
    assert frame.iloc[0]["status"] == "failed" and "first_step must be positive" in frame.iloc[0]["message"]


def test_rtol_is_required():
    solution = heun_euler.solve(decay(), Request(h=0.1))
    assert solution.status is Status.FAILED and "rtol" in solution.message


# ---------------------------------------------------------------------------------------------
# The Jacobian is passed only when the solver takes it and the traits say so
# ---------------------------------------------------------------------------------------------


class Recording(HeunEuler):
    """Names jac and jac_sparsity; remembers what it was given (and what fell into **extraneous)."""

    seen: list[dict] = []

    def __init__(self, fun, t0, y0, t_bound, jac=None, jac_sparsity=None, **options):
        Recording.seen.append({"jac": jac, "jac_sparsity": jac_sparsity})
        super().__init__(fun, t0, y0, t_bound, **options)


class Swallowing(HeunEuler):
    seen: list[dict] = []

    def __init__(self, fun, t0, y0, t_bound, **options):
        Swallowing.seen.append(dict(options))
        super().__init__(fun, t0, y0, t_bound, **options)


def test_jac_is_passed_when_the_constructor_names_it():
    Recording.seen.clear()
    method = OdeSolverMethod("recording", Recording, description="d")
    assert method.capabilities.uses_jacobian and method.capabilities.sparse_jacobian
    problem = decay()
    method.solve(problem, Request(rtol=1e-4))
    assert Recording.seen[-1]["jac"] is problem.jac and Recording.seen[-1]["jac_sparsity"] is None
    pattern = scipy.sparse.eye(3, format="csc")
    no_jac = Problem(name="sparse", rhs=problem.rhs, y0=problem.y0, t_span=problem.t_span, jac_sparsity=pattern)
    method.solve(no_jac, Request(rtol=1e-4))
    assert Recording.seen[-1]["jac"] is None and Recording.seen[-1]["jac_sparsity"] is pattern


def test_jac_is_not_passed_when_the_traits_say_no():
    Recording.seen.clear()
    method = OdeSolverMethod("recording", Recording, description="d", capabilities=Capabilities(adaptive=True))
    method.solve(decay(), Request(rtol=1e-4))
    assert Recording.seen == [{"jac": None, "jac_sparsity": None}]


def test_jac_is_not_passed_into_a_catch_all():
    Swallowing.seen.clear()
    forced = Capabilities(adaptive=True, uses_jacobian=True)
    OdeSolverMethod("swallowing", Swallowing, description="d", capabilities=forced).solve(decay(), Request(rtol=1e-4))
    assert Swallowing.seen and all("jac" not in seen and "jac_sparsity" not in seen for seen in Swallowing.seen)
    assert set(Swallowing.seen[-1]) == {"rtol", "atol"}


def test_atol_defaults_to_the_problems_suggestion():
    Swallowing.seen.clear()
    problem = Problem(name="p", rhs=lambda t, y: -y, y0=[1.0], t_span=(0.0, 1.0), atol_for=lambda rtol: rtol / 7)
    OdeSolverMethod("swallowing", Swallowing, description="d").solve(problem, Request(rtol=1e-4))
    assert Swallowing.seen[-1] == {"rtol": 1e-4, "atol": pytest.approx(1e-4 / 7)}


# ---------------------------------------------------------------------------------------------
# Gear is the adapter's first user
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method, solver_class", [(gear, GearBDF), (gear_adams, GearAdams)], ids=["bdf", "adams"])
def test_gear_counts_are_the_solvers_own(method, solver_class):
    """The adapter's nsteps equals GearBDF.nsteps; nreject, njev, nlu, nfev are the solver's."""
    problem = van_der_pol(5.0)
    solution = method.solve(problem, Request(rtol=1e-6, atol=1e-8))
    options = {"jac": problem.jac} if method.capabilities.uses_jacobian else {}
    solver = solver_class(problem.rhs, problem.t0, problem.y0, problem.t_end, rtol=1e-6, atol=1e-8, **options)
    while solver.status == "running":
        solver.step()
    c = solution.counters
    assert (c.nsteps, c.nreject, c.njev, c.nlu, c.nfev_backend) == (
        solver.nsteps, solver.nreject, solver.njev, solver.nlu, solver.nfev)
    assert c.nreject > 0
    np.testing.assert_array_equal(solution.y_final, solver.y)
    assert isinstance(method, OdeSolverMethod) and method.citation.startswith("Gear")
