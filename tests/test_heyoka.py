"""The ``heyoka`` method: the conformance kit, accuracy against the pendulum's exact solution, what it refuses,
and its set-up (compilation) recorded apart from the integration (``setup_s``). Skipped without heyoka,
except in CI, where heyoka must be installed (scripts/bootstrap.sh installs the extra)."""

import numpy as np
import pytest
from conftest import method_or_skip

import gear_harness.methods.heyoka_taylor as heyoka_taylor
from gear_harness.core import ExactReference, Problem, Request, Setting, Status
from gear_harness.metrics import trajectory_grid
from gear_harness.registry import get_problem
from gear_harness.runner import Cell, RunOptions, run_cell
from gear_harness.testing import check_method, oscillator, registered


@pytest.fixture
def method():
    """A fresh instance (an empty cache of compiled integrators), once heyoka is known to load."""
    method_or_skip("heyoka")
    return heyoka_taylor.HeyokaTaylor()


@pytest.fixture
def compilations(monkeypatch):
    """The number of integrators compiled (calls of heyoka_taylor.compile_integrator) so far."""
    calls = []
    original = heyoka_taylor.compile_integrator

    def counted(*args, **kw):
        calls.append(args)
        return original(*args, **kw)

    monkeypatch.setattr(heyoka_taylor, "compile_integrator", counted)
    return calls


def trajectory_error(problem, solution):
    grid = trajectory_grid(problem)
    return float(np.max(np.abs(solution.y_eval - problem.reference.values(grid))))


def test_it_passes_the_conformance_kit(method):
    check_method(method)


def test_the_registered_method_passes_the_conformance_kit():
    check_method(method_or_skip("heyoka"))


def test_it_reaches_the_pendulums_exact_solution_and_its_error_falls_with_tol(method):
    problem = get_problem("pendulum")
    grid = trajectory_grid(problem)
    errors = {}
    for tol in (1e-6, 1e-9, 1e-12, 1e-15):
        solution = method.solve(problem, Request(rtol=tol, t_eval=grid))
        assert solution.status is Status.OK, solution.message
        errors[tol] = trajectory_error(problem, solution)
    assert errors[1e-15] < 1e-12, errors
    assert errors[1e-6] > errors[1e-9] > errors[1e-12] >= errors[1e-15] / 10, errors
    assert all(error < 1e3 * tol for tol, error in errors.items()), errors


def test_the_dense_output_is_the_methods_own(method):
    problem = get_problem("pendulum")
    solution = method.solve(problem, Request(rtol=1e-14, t_eval=trajectory_grid(problem)))
    times = np.random.default_rng(2).uniform(problem.t0, problem.t_end, 50)
    dense = np.array([solution.dense(t) for t in times])
    assert np.max(np.abs(dense - problem.reference.values(times))) < 1e-12


def test_the_exact_dead_zone_is_unsupported_with_the_reason(method):
    reason = method.unsupported_reason(get_problem("gear-pair", backlash="exact"))
    assert reason and "symbolic form" in reason and "switches" in reason
    assert method.unsupported_reason(get_problem("gear-pair")) is None


def test_the_exact_dead_zone_in_a_run_is_an_unsupported_row():
    method_or_skip("heyoka")
    row = run_cell(Cell("gear-pair", (("backlash", "exact"),), "heyoka", Setting(rtol=1e-6)),
                   RunOptions(repeats=1, time_budget=0.1, isolate=False))
    assert row["status"] == "unsupported" and "not smooth" in row["message"]


def test_without_heyoka_it_is_unavailable_with_the_install_hint(monkeypatch):
    monkeypatch.setattr(heyoka_taylor, "hy", None)
    monkeypatch.setattr(heyoka_taylor, "_IMPORT_ERROR", ModuleNotFoundError("No module named 'heyoka'"))
    reason = heyoka_taylor.HeyokaTaylor().availability()
    assert "pip install 'gear-harness[heyoka]'" in reason and "heyoka" in reason


def test_a_rhs_without_a_symbolic_form_is_traced_and_a_branch_is_caught(method):
    base = oscillator()
    assert base.symbolic is None
    solution = method.solve(base, Request(rtol=1e-12, t_eval=trajectory_grid(base)))
    assert solution.status is Status.OK and trajectory_error(base, solution) < 1e-10

    branching = Problem(name="branching", rhs=lambda t, y: np.array([y[1], -y[0] if y[1] else 5.0]),
                        y0=base.y0, t_span=base.t_span, description="d", citation="c")
    solution = method.solve(branching, Request(rtol=1e-8))
    assert solution.status is Status.FAILED and "branches" in solution.message


def test_a_symbolic_form_that_is_not_the_rhs_fails_the_solve(method):
    base = get_problem("pendulum")
    wrong = Problem(name="wrong", rhs=base.rhs, y0=base.y0, t_span=base.t_span,
                    symbolic=lambda ops, t, y: [y[1], ops.sin(y[0])])
    solution = method.solve(wrong, Request(rtol=1e-8))
    assert solution.status is Status.FAILED and "disagrees" in solution.message


def test_the_step_limit_is_a_failure_with_the_steps_taken(method):
    solution = method.solve(get_problem("pendulum"), Request(rtol=1e-10, max_steps=5))
    assert solution.status is Status.FAILED and "step limit" in solution.message
    assert solution.counters.nsteps == 5 and solution.t_final < 10.0


def test_counters_say_what_heyoka_knows(method):
    solution = method.solve(get_problem("pendulum"), Request(rtol=1e-10))
    counters = solution.counters
    assert counters.nsteps > 0 and counters.nreject == 0
    assert counters.nfev is None and counters.njev is None and counters.nlu is None


def test_the_integrator_is_compiled_once_and_results_do_not_depend_on_call_order(method, compilations):
    pendulum, gear_pair = get_problem("pendulum"), get_problem("gear-pair")
    first = method.solve(pendulum, Request(rtol=1e-10, t_eval=trajectory_grid(pendulum)))
    method.solve(gear_pair, Request(rtol=1e-8))
    method.solve(pendulum, Request(rtol=1e-6))
    again = method.solve(pendulum, Request(rtol=1e-10, t_eval=trajectory_grid(pendulum)))
    assert len(compilations) == 3  # pendulum at 1e-10 and 1e-6, the gear pair at 1e-8
    assert np.array_equal(first.y_eval, again.y_eval) and np.array_equal(first.y_final, again.y_final)
    assert first.counters == again.counters
    assert first.setup_seconds == again.setup_seconds > 0


def test_the_runner_records_setup_s_and_its_timed_runs_do_not_compile(compilations):
    method_or_skip("heyoka")
    fresh = heyoka_taylor.HeyokaTaylor()
    with registered(fresh):
        row = run_cell(Cell("pendulum", (), "heyoka", Setting(rtol=1e-10)),
                       RunOptions(repeats=3, time_budget=0.5, isolate=False))
    assert row["status"] == "ok", row.get("message")
    assert row["setup_s"] > 0 and row["repeats"] >= 1
    # one compilation, in the accuracy run: the warm-up and the timed runs reuse it
    assert len(compilations) == 1
    # heyoka never calls rhs while it steps (our checks of the form do): the compiled_rhs trait stores no nfev
    assert row["nsteps"] > 0 and row["nfev"] is None


def test_a_problem_built_from_the_same_form_shares_the_compiled_integrator(method, compilations):
    """The runner's timed runs see the problem without the counting wrapper: the same symbolic form."""
    from gear_harness.instrument import CallCounter, instrument

    problem = get_problem("pendulum")
    method.solve(instrument(problem, CallCounter()), Request(rtol=1e-9))
    method.solve(problem, Request(rtol=1e-9))
    assert len(compilations) == 1


def test_an_exact_reference_problem_with_a_span_not_at_zero(method):
    """The integrator starts from the problem's own t0 (the time-dependent gear-pair terms depend on it)."""
    lam = -0.5
    problem = Problem(name="shifted", rhs=lambda t, y: lam * y + np.cos(t), y0=[1.0], t_span=(2.0, 5.0),
                      symbolic=lambda ops, t, y: [lam * y[0] + ops.cos(t)],
                      reference=ExactReference(lambda t: _shifted_exact(t, lam), 5.0, "variation of constants"))
    solution = method.solve(problem, Request(rtol=1e-13, t_eval=trajectory_grid(problem)))
    assert solution.status is Status.OK and trajectory_error(problem, solution) < 1e-11


def _shifted_exact(t, lam):
    """y' = lam y + cos t, y(2) = 1."""
    t = np.asarray(t, dtype=float)
    particular = lambda s: (lam * (-np.cos(s)) + np.sin(s)) / (1 + lam * lam)  # noqa: E731
    c = 1.0 - particular(2.0)
    return (c * np.exp(lam * (t - 2.0)) + particular(t)).reshape(-1, 1)


def test_its_tolerance_is_the_smaller_of_rtol_and_atol(method):
    """heyoka's control is absolute where |y| ≤ 1: held to atol = 1e-2 rtol as the other methods are, it
    must integrate exactly as at rtol = atol, and not as at rtol alone."""
    problem = get_problem("pendulum")
    grid = trajectory_grid(problem)
    with_atol = method.solve(problem, Request(rtol=1e-6, atol=1e-8, t_eval=grid))
    at_atol = method.solve(problem, Request(rtol=1e-8, t_eval=grid))
    rtol_only = method.solve(problem, Request(rtol=1e-6, t_eval=grid))
    assert np.array_equal(with_atol.y_eval, at_atol.y_eval)
    # a higher Taylor order at the tighter tolerance: its steps may be fewer, but its error is smaller
    assert not np.array_equal(with_atol.y_eval, rtol_only.y_eval)
    assert trajectory_error(problem, with_atol) < trajectory_error(problem, rtol_only) / 10
