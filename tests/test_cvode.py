"""The CVODE wrapper: the binding's self-check, counters as mapped in methods/cvode.py, the Krylov linear
solvers, events, failures. Never skipped in CI."""

import dataclasses

import numpy as np
import pytest
from conftest import IN_CI, method_or_skip, usable_or_skip

import gear_harness.methods.cvode as cvode
from gear_harness import references
from gear_harness.core import Event, Problem, Request, Setting, Status
from gear_harness.instrument import CallCounter, instrument
from gear_harness.metrics import err_final, trajectory_grid
from gear_harness.problems.brusselator import brusselator_2d
from gear_harness.registry import get_problem
from gear_harness.runner import Cell, RunOptions, run_cell

#: every CVODE method the module defines
CVODE_METHODS = [m for m in vars(cvode).values() if isinstance(m, cvode.CVODE)]
KRYLOV_METHODS = [m for m in CVODE_METHODS if m.linear_solver is not None and m.linear_solver.krylov]


def scikits_ode():
    if cvode._ode is None:
        if IN_CI:
            pytest.fail(f"scikits.odes is not importable in CI: {cvode._IMPORT_ERROR}")
        pytest.skip(f"scikits.odes is not importable: {cvode._IMPORT_ERROR}")
    return cvode._ode


@pytest.fixture(params=CVODE_METHODS, ids=lambda m: m.name)
def any_cvode(request):
    return usable_or_skip(request.param)


@pytest.fixture(params=KRYLOV_METHODS, ids=lambda m: m.name)
def krylov(request):
    return usable_or_skip(request.param)


def solve_counted(method, problem, **kw):
    counter = CallCounter()
    solution, info = method.solve_with_info(instrument(problem, counter), Request(**kw))
    return solution, counter, info


# ---------------------------------------------------------------------------------------------
# The self-check of the binding
# ---------------------------------------------------------------------------------------------

#: what the self-check calls each simulated rounding (names as in methods.cvode.check_binding)
JACOBIAN, RTOL, ATOL = "the analytic Jacobian's entries", "scalar rtol", "scalar atol"


def rounding_binding(ode, rounds):
    """``ode`` as a binding that hands CVODE the values named in ``rounds`` rounded to float32, as
    scikits.odes 2.7.0 from PyPI does (its ``ctypedef float sunrealtype``)."""

    def make(kind, rhs, **options):
        for key, what in (("rtol", RTOL), ("atol", ATOL)):
            if what in rounds and np.ndim(options[key]) == 0:
                options[key] = float(np.float32(options[key]))
        jacfn = options.get("jacfn")
        if JACOBIAN in rounds and jacfn is not None:

            def rounded_jacfn(t, y, fy, J):
                flag = jacfn(t, y, fy, J)
                J[:, :] = J.astype(np.float32)
                return flag

            options["jacfn"] = rounded_jacfn
        return ode(kind, rhs, **options)

    return make


@pytest.mark.parametrize("rounds", [{JACOBIAN}, {RTOL}, {ATOL}, {JACOBIAN, RTOL, ATOL}],
                         ids=["jacobian", "rtol", "atol", "all"])
def test_the_self_check_names_what_a_rounding_binding_rounds(rounds):
    ode = scikits_ode()
    check = cvode.check_binding(rounding_binding(ode, rounds))
    # exactly the simulated roundings, and whatever the installed binding rounds itself (nothing, in CI)
    assert set(check.rounded) == rounds | set(cvode.binding_check(ode).rounded) and check.error is None
    message = check.refusal()
    assert all(what in message for what in rounds) and "float32" in message and "make install-cvode" in message


def test_a_rounding_binding_makes_every_cvode_method_unavailable(monkeypatch):
    monkeypatch.setattr(cvode, "_ode", rounding_binding(scikits_ode(), {JACOBIAN, RTOL, ATOL}))
    for method in CVODE_METHODS:
        reason = method.availability()
        assert reason and JACOBIAN in reason and "ctypedef double sunrealtype" in reason, method.name
    row = run_cell(Cell("pendulum", (), "cvode-bdf", Setting(rtol=1e-6)),
                   RunOptions(repeats=1, time_budget=0.1, time_limit=30.0, isolate=False))
    assert row["status"] == "unavailable" and "single precision" in row["message"]
    # called directly, past the registry and the runner, it refuses too: never a silently rounded answer
    for method in CVODE_METHODS:
        solution = method.solve(get_problem("pendulum"), Request(rtol=1e-6, atol=1e-8))
        assert solution.status == "unavailable" and "float32" in solution.message, method.name


def test_the_installed_binding_passes_the_self_check():
    """In double precision each perturbation of 2^-30 changes CVODE's answer: nothing is reported rounded."""
    method = method_or_skip("cvode-bdf")  # in CI: the self-check must pass
    check = cvode.binding_check(cvode._ode)
    assert check == cvode.BindingCheck(rounded=(), error=None, declared=check.declared)
    assert check.declared in (None, "double") and method.availability() is None


def test_the_self_check_runs_once_per_process():
    ode = scikits_ode()
    calls = []

    def counting(kind, rhs, **options):
        calls.append(options["rtol"])
        return ode(kind, rhs, **options)

    first = cvode.binding_check(counting)
    assert len(calls) == 4  # the probe as given, then with the Jacobian, rtol and atol perturbed
    assert cvode.binding_check(counting) is first and len(calls) == 4


def test_a_binding_that_cannot_solve_the_probe_is_unavailable():
    def broken(kind, rhs, **options):
        raise ImportError("libsundials_cvode.so.6: undefined symbol")

    check = cvode.check_binding(broken)
    assert check.rounded == () and "undefined symbol" in check.error
    assert "could not run" in check.refusal() and "libsundials-dev" in check.refusal()


# ---------------------------------------------------------------------------------------------
# Counters, events and failures of every CVODE method
# ---------------------------------------------------------------------------------------------


def test_counters_map_as_documented(any_cvode):
    problem = get_problem("pendulum")
    solution, counter, info = solve_counted(any_cvode, problem, rtol=1e-8, atol=1e-10)
    c = solution.counters
    assert solution.status == "ok" and c.nsteps == info["NumSteps"] > 100 and c.nreject == info["NumErrTestFails"]
    # the harness sees CVODE's nfe, the difference-quotient Jv products (one rhs call each) and one more:
    # scikits.odes' check call before solving
    assert counter.nfev == c.nfev_backend + info.get("NumJtimesEvals", 0) + 1
    solver = any_cvode.linear_solver
    if any_cvode.lmm == "ADAMS":
        assert c.nlu == 0 and c.njev == 0 and counter.njev == 0  # Adams: fixed point, no Jacobian
    elif solver.krylov and not (solver.preconditioner and problem.jac is not None):
        assert c.nlu == 0 and c.njev == 0 and counter.njev == 0 and info["NumJtimesEvals"] > 0  # matrix-free
    elif solver.krylov:
        assert c.njev == counter.njev == info["NumPrecEvals"] > 0 and c.nlu == info["NumLinSolvSetups"] > c.njev
    else:
        assert c.nlu > 0 and counter.njev > 0  # the analytic Jacobian is passed on and used


def test_bdf_without_an_analytic_jacobian_reports_njev_as_unknown():
    method = method_or_skip("cvode-bdf")
    problem = get_problem("pendulum")
    solution, counter, _ = solve_counted(method, dataclasses.replace(problem, jac=None), rtol=1e-6, atol=1e-8)
    assert solution.status == "ok" and solution.counters.njev is None and counter.njev == 0


def test_events_keep_only_the_requested_direction(any_cvode):
    problem = get_problem("pendulum")
    falling = Event("peak", lambda t, y: y[1], direction=-1.0)
    both = Event("turn", lambda t, y: y[1], direction=0.0)
    solution, _, _ = solve_counted(any_cvode, problem, rtol=1e-10, atol=1e-12, events=(falling, both))
    period = 2.0082433  # 4 K(m) / ω0 for the paper's data
    peaks, turns = solution.t_events
    assert np.allclose(peaks, period / 4 + period * np.arange(len(peaks)), atol=1e-6) and len(peaks) == 5
    assert len(turns) == 10  # peaks and troughs


def test_a_span_with_no_event_gives_empty_events_not_an_error(any_cvode):
    problem = get_problem("pendulum:t_end=0.3")  # the first peak is at about 0.5 s
    peak = Event("peak", lambda t, y: y[1], direction=-1.0)
    solution, _, _ = solve_counted(any_cvode, problem, rtol=1e-8, atol=1e-10, events=(peak,))
    assert solution.status.value == "ok"
    assert solution.t_events[0].shape == (0,) and solution.y_events[0].shape == (0, problem.n)


def test_peak_angle_at_rtol_1e_10_is_within_1e_8_relative(any_cvode):
    problem = get_problem("pendulum")
    qoi = problem.qoi[0]
    solution, _, _ = solve_counted(any_cvode, problem, rtol=1e-10, atol=1e-12, events=(qoi.event,),
                                   t_eval=trajectory_grid(problem))
    peak = qoi.value(solution.t_events[0][0], solution.y_events[0][0])
    assert abs(peak - qoi.exact) / qoi.exact < 1e-8


def test_step_limit_is_a_failure_with_cvodes_message(any_cvode):
    solution, _, _ = solve_counted(any_cvode, get_problem("pendulum"), rtol=1e-10, atol=1e-12, max_steps=20)
    assert solution.status == "failed" and "flag -1" in solution.message and solution.t_final < 10.0


# ---------------------------------------------------------------------------------------------
# Large sparse problems: the dense solver's limit and the Krylov solvers
# ---------------------------------------------------------------------------------------------


def test_the_dense_solver_refuses_a_problem_too_large_for_dense_matrices():
    large, small = brusselator_2d(N=64), brusselator_2d(N=16)
    reason = cvode.cvode_bdf.unsupported_reason(large)
    assert "8192 x 8192" in reason and "512 MB" in reason and "cvode-bdf-spgmr" in reason
    assert cvode.cvode_bdf.unsupported_reason(small) is None
    assert all(m.unsupported_reason(large) is None for m in KRYLOV_METHODS)
    usable_or_skip(cvode.cvode_bdf)  # the runner reports an unavailable method as such first


def test_an_unsupported_cell_is_a_row_without_computing_the_reference(monkeypatch):
    """The N = 64 reference takes about a minute: a cell that will not solve must not compute it."""
    usable_or_skip(cvode.cvode_bdf)

    resolved = []
    monkeypatch.setattr(references, "resolve", lambda problem: resolved.append(problem.name))
    row = run_cell(Cell("brusselator-2d", (("N", 64),), "cvode-bdf", Setting(rtol=1e-6)),
                   RunOptions(repeats=1, time_budget=0.1, time_limit=30.0, isolate=False))
    assert row["status"] == "unsupported" and "cvode-bdf-spgmr" in row["message"]
    assert resolved == [], "the reference was resolved for a cell that does not solve"


def test_without_an_analytic_jacobian_the_lu_method_runs_unpreconditioned():
    method = usable_or_skip(cvode.cvode_bdf_spgmr_lu)
    problem = dataclasses.replace(brusselator_2d(N=6), jac=None)
    assert method.unsupported_reason(problem) is None
    solution, counter, info = solve_counted(method, problem, rtol=1e-6, atol=1e-8)
    assert solution.status == "ok" and info["NumPrecSolves"] == 0 and info["NumLinIters"] > 0
    assert solution.counters.njev == solution.counters.nlu == counter.njev == 0


def test_krylov_solvers_agree_with_the_dense_solver_on_a_small_brusselator(krylov):
    dense = usable_or_skip(cvode.cvode_bdf)
    problem = brusselator_2d(N=8)
    request = dict(rtol=1e-9, atol=problem.atol_for(1e-9))
    theirs, _, _ = solve_counted(dense, problem, **request)
    ours, counter, info = solve_counted(krylov, problem, **request)
    assert ours.status == "ok" and err_final(ours.y_final, theirs.y_final) < 1e-6
    assert info["NumLinIters"] > 0 and ours.counters.nsteps < 2 * theirs.counters.nsteps


def test_the_lu_preconditioner_makes_gmres_converge_in_about_one_iteration():
    """P = I − γJ is (nearly) the Newton matrix: about one GMRES iteration per linear solve (each solve
    applies P⁻¹ once, plus once per iteration). Measured 1.14 on this grid; with P = I it is 2.4, with the
    diagonal of I − γJ 2.1."""
    problem = brusselator_2d(N=16)
    method = usable_or_skip(cvode.cvode_bdf_spgmr_lu)
    _, _, info = solve_counted(method, problem, rtol=1e-6, atol=problem.atol_for(1e-6))
    solves = info["NumPrecSolves"] - info["NumLinIters"]
    assert solves > 100 and info["NumLinIters"] <= 1.3 * solves


class _Flag:
    def __init__(self):
        self.value = None


def test_the_preconditioner_reuses_j_when_cvode_allows_and_refactors_for_each_gamma():
    calls = []
    J = np.array([[-2.0, 1.0], [0.0, -3.0]])
    pre = cvode.SparseLUPreconditioner(lambda t, y: calls.append(t) or J, 2, [])
    r, z, jcur = np.array([1.0, 2.0]), np.zeros(2), _Flag()
    for jok, gamma in ((False, 0.1), (True, 0.5)):
        assert pre.setup(0.0, np.zeros(2), jok, jcur, gamma) == 0 and jcur.value is (not jok)
        assert pre.solve(0.0, np.zeros(2), r, z, gamma, 0.0, 1) == 0
        np.testing.assert_allclose((np.eye(2) - gamma * J) @ z, r, rtol=1e-14)
    assert calls == [0.0]  # J was evaluated once, for the setup with jok false


def test_a_singular_newton_matrix_is_a_recoverable_preconditioner_failure():
    raised = []
    pre = cvode.SparseLUPreconditioner(lambda t, y: 2.0 * np.eye(2), 2, raised)
    assert pre.setup(0.0, np.zeros(2), False, _Flag(), 0.5) == 1 and not raised  # I − 0.5·2I = 0


def test_an_exception_in_the_jacobian_stops_the_preconditioned_solve_with_its_message():
    problem = brusselator_2d(N=6)

    def jac(t, y):
        if t > 1.0:
            raise ValueError("deliberate failure in jac")
        return problem.jac(t, y)

    solution, _, _ = solve_counted(usable_or_skip(cvode.cvode_bdf_spgmr_lu), dataclasses.replace(problem, jac=jac),
                                   rtol=1e-6, atol=1e-8)
    assert solution.status == "failed" and "deliberate failure in jac" in solution.message
    assert 1.0 < solution.t_final < problem.t_end


# ---------------------------------------------------------------------------------------------
# Non-finite slopes: a diverged row after bounded work, tested off the hot path
# ---------------------------------------------------------------------------------------------


def decay_until(t_bad: float, value: float) -> Problem:
    """y' = −y, whose slope is ``value`` (NaN or Inf) for t > ``t_bad``."""
    return Problem(name="bad-slope", rhs=lambda t, y: np.full(1, value) if t > t_bad else -y, y0=[1.0],
                   t_span=(0.0, 2.0))


@pytest.mark.parametrize("value", [np.nan, np.inf], ids=["nan", "inf"])
def test_a_non_finite_slope_is_diverged_after_bounded_work(any_cvode, value):
    """Without a test of the slopes CVODE creeps up to t = 0.5 until its step limit (10^6 here)."""
    solution, counter, _ = solve_counted(any_cvode, decay_until(0.5, value), rtol=1e-6, atol=1e-8,
                                         t_eval=np.linspace(0.0, 2.0, 21))
    assert solution.status is Status.DIVERGED and "NonFiniteSlope" in solution.message
    t_named = float(solution.message.rsplit("t=", 1)[1])
    assert solution.t_final <= 0.5 < t_named < 1.0 and counter.nfev < 1000


def test_a_slope_that_overflows_where_the_steps_no_longer_move_t_is_diverged(any_cvode):
    """y' = y², y(0) = 1 blows up at t = 1: CVODE's steps shrink until t stalls, and the slope overflows."""
    problem = Problem(name="blow-up", rhs=lambda t, y: y**2, y0=[1.0], t_span=(0.0, 2.0))
    with np.errstate(over="ignore", invalid="ignore"):
        solution, counter, _ = solve_counted(any_cvode, problem, rtol=1e-6, atol=1e-8)
    assert solution.status is Status.DIVERGED and "NonFiniteSlope" in solution.message
    assert 0.999 < solution.t_final < 1.0 and counter.nfev < 100_000


@pytest.mark.parametrize("which", ["pendulum", "nan-slope"])
def test_nfev_is_exactly_the_number_of_rhs_calls_also_when_the_slope_fails(any_cvode, which):
    problem = get_problem("pendulum") if which == "pendulum" else decay_until(0.5, np.nan)
    calls = []
    rhs = problem.rhs
    plain = dataclasses.replace(problem, rhs=lambda t, y: calls.append(t) or rhs(t, y))
    solution, counter, _ = solve_counted(any_cvode, plain, rtol=1e-8, atol=1e-10)
    assert solution.status is (Status.OK if which == "pendulum" else Status.DIVERGED)
    assert counter.nfev == len(calls) > 20


def test_the_slopes_are_tested_for_finiteness_a_few_times_per_solve_not_at_every_call(monkeypatch):
    method = method_or_skip("cvode-bdf")
    tests = []
    isfinite = np.isfinite
    monkeypatch.setattr(np, "isfinite", lambda x: tests.append(1) or isfinite(x))
    solution, counter, _ = solve_counted(method, get_problem("pendulum"), rtol=1e-8, atol=1e-10)
    assert solution.status is Status.OK and counter.nfev > 500
    assert len(tests) < counter.nfev / 4  # one every FINITE_CHECK_EVERY calls, and one per retried step


def test_the_callback_tests_the_slopes_every_finite_check_every_calls_and_then_does_no_more_work():
    calls = []
    raised = []

    def rhs(t, y):
        calls.append(t)
        return np.full(1, np.nan) if t > 0.5 else -y

    rhs_inplace, _ = cvode.slope_callback(rhs, raised)
    every = cvode.FINITE_CHECK_EVERY
    times = np.linspace(0.0, 1.0, every)
    flags = [rhs_inplace(t, np.ones(1), np.zeros(1)) for t in times]
    assert flags == [0] * (every - 1) + [-1] and len(calls) == every - 1  # the slope at times[-2] is tested
    assert isinstance(raised[0], cvode.NonFiniteSlope) and f"t={times[-2]:.6g}" in str(raised[0])
    assert rhs_inplace(0.1, np.ones(1), np.zeros(1)) == -1 and len(calls) == every - 1 and len(raised) == 1


def test_the_callback_stops_a_run_whose_t_stalls_on_a_non_finite_slope_within_finite_check_every_calls():
    raised = []
    rhs_inplace, _ = cvode.slope_callback(lambda t, y: np.full(1, np.inf), raised)
    flags = [rhs_inplace(1.0, np.ones(1), np.zeros(1)) for _ in range(cvode.FINITE_CHECK_EVERY)]
    assert flags == [0] * (cvode.FINITE_CHECK_EVERY - 1) + [-1] and "t=1" in str(raised[0])


def test_after_a_failure_the_last_slope_says_whether_it_was_non_finite():
    raised = []
    rhs_inplace, check_last_slope = cvode.slope_callback(lambda t, y: np.log(y), raised)
    assert check_last_slope() is True  # no call yet
    rhs_inplace(0.0, np.ones(1), np.zeros(1))
    assert check_last_slope() is True and not raised
    with np.errstate(divide="ignore"):
        assert rhs_inplace(0.25, np.zeros(1), np.zeros(1)) == 0  # log 0 = -inf, not tested at this call
    assert check_last_slope() is False and isinstance(raised[0], cvode.NonFiniteSlope) and "t=0.25" in str(raised[0])


def test_an_exception_in_the_rhs_stops_the_solve_with_its_message(any_cvode):
    def rhs(t, y):
        if t > 1.0:
            raise ValueError("deliberate failure in rhs")
        return -y

    problem = Problem(name="raises", rhs=rhs, y0=[1.0], t_span=(0.0, 2.0))
    solution, _, _ = solve_counted(any_cvode, problem, rtol=1e-6, atol=1e-8)
    assert solution.status is Status.FAILED and "ValueError: deliberate failure in rhs" in solution.message
