"""Regression tests for the engine review: each test breaks if its finding comes back."""

import numpy as np
import pytest
from conftest import method_or_skip

import gear_harness
from gear_harness.core import Capabilities, Event, Method, QuantityOfInterest, Request, Setting, Solution, Status
from gear_harness.methods.fixed_step import RK4
from gear_harness.registry import get_method, register_method
from gear_harness.runner import Cell, Matrix, RunOptions, run_cell, run_matrix
from gear_harness.store import Store
from gear_harness.testing import registered

FAST = RunOptions(repeats=1, time_budget=0.05, time_limit=30.0)


def test_specs_that_resolve_to_the_same_parameters_are_one_cell():
    matrix = Matrix(["pendulum", "pendulum:rate=0.3", "pendulum:rate=3e-1"], ["rk4"], steps=[0.01])
    assert len(matrix.cells()) == 1


def test_a_method_hash_covers_the_modules_it_builds_on():
    import gear_harness.methods.gear_k
    from gear_harness.hashing import module_closure

    names = {m.name for m in module_closure(gear_harness.methods.gear_k)}
    assert {"gear_harness.methods.gear_k", "gear_harness.methods.fixed_step"} <= names


class Shaped(Method):
    capabilities = Capabilities(adaptive=True)
    description = "returns a solution of the wrong shape"

    def __init__(self, name, how):
        self.name, self.how = name, how

    def solve(self, problem, request):
        good = get_method("scipy-rk45").solve(problem, request)
        if self.how == "transposed":
            return Solution(status=Status.OK, t_final=good.t_final, y_final=good.y_final, y_eval=good.y_eval.T)
        return Solution(status=Status.OK, t_final=good.t_final, y_final=good.y_final, y_eval=good.y_eval[:1])


@pytest.mark.parametrize("how", ["transposed", "one-row"])
def test_a_solution_of_the_wrong_shape_is_a_failed_row(how):
    with registered(Shaped(f"shaped-{how}", how)):
        row = run_cell(Cell("pendulum", (), f"shaped-{how}", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "failed" and "broke its contract: y_eval has shape" in row["message"]


def test_a_metrics_failure_keeps_the_solved_row():
    problem = gear_harness.get_problem("pendulum")
    zero_exact = QuantityOfInterest("start", Event("theta_zero", lambda t, y: y[0], -1.0), lambda t, y: t, exact=0.0)
    import dataclasses

    with registered(dataclasses.replace(problem, name="pendulum-q0", qoi=(zero_exact,))):
        row = run_cell(Cell("pendulum-q0", (), "scipy-rk45", Setting(rtol=1e-6)), FAST)
    assert row["status"] == "ok" and row["wall_median"] > 0 and np.isnan(row["start_pct_err"])


class Crash(Method):
    name = "crash-once"
    capabilities = Capabilities(adaptive=True)
    description = "kills its process"

    def solve(self, problem, request):
        import os

        os._exit(9)


def test_a_crashed_cell_is_finished_and_not_rerun_on_resume(db):
    with registered(Crash()):
        matrix = Matrix(["pendulum"], ["crash-once"], rtols=[1e-6])
        first = run_matrix(matrix, db=db, options=FAST)
        second = run_matrix(matrix, db=db, options=FAST)
    assert first.iloc[0]["status"] == "failed" and "exit code 9" in first.iloc[0]["message"]
    assert second.iloc[0]["run_id"] == first.iloc[0]["run_id"]


def test_cvode_finds_an_event_that_depends_on_time_only():
    method = method_or_skip("cvode-bdf")
    solution = method.solve(gear_harness.get_problem("pendulum"),
                            Request(rtol=1e-8, atol=1e-10, events=(Event("t=1", lambda t, y: t - 1.0, 1.0),)))
    assert np.allclose(solution.t_events[0], [1.0])


class NoEvents(Method):
    name = "rk45-no-events"
    capabilities = Capabilities(adaptive=True)
    description = "scipy-rk45 without the events trait"

    def solve(self, problem, request):
        return get_method("scipy-rk45").solve(problem, request)


def test_qoi_of_a_method_without_events_uses_its_dense_output():
    with registered(NoEvents()):
        row = run_cell(Cell("pendulum", (), "rk45-no-events", Setting(rtol=1e-8)), FAST)
        with_events = run_cell(Cell("pendulum", (), "scipy-rk45", Setting(rtol=1e-8)), FAST)
    assert row["qoi_source"] == "dense" and with_events["qoi_source"] == "method"
    assert row["peak_angle_pct_err"] == pytest.approx(with_events["peak_angle_pct_err"], rel=1e-3)


def test_cvode_enforces_max_steps_over_the_whole_run():
    method = method_or_skip("cvode-adams")
    grid = np.linspace(0, 10, 101)
    solution = method.solve(gear_harness.get_problem("pendulum"), Request(rtol=1e-10, atol=1e-12, t_eval=grid,
                                                                     max_steps=100))
    assert solution.status == "failed" and "max_steps=100" in solution.message


def test_scipy_methods_enforce_max_steps():
    solution = get_method("scipy-rk45").solve(gear_harness.get_problem("pendulum"),
                                              Request(rtol=1e-10, atol=1e-12, max_steps=100))
    assert solution.status == "failed" and "max_steps=100" in solution.message


def test_the_conformance_kit_leaves_the_registry_as_it_was():
    from gear_harness.testing import check_method

    before = get_method("rk4")
    check_method(RK4())
    assert get_method("rk4") is before


def test_a_tiny_step_is_refused_before_the_grid_is_laid():
    solution = get_method("rk4").solve(gear_harness.get_problem("pendulum"), Request(h=1e-12))
    assert solution.status == "failed" and "more than max_steps" in solution.message


@pytest.mark.parametrize("name", ["../escape", "a/b", "", "x" * 81])
def test_names_that_would_leave_a_folder_are_refused(name):
    class Named(RK4):
        pass

    Named.name = name
    with pytest.raises(ValueError, match="name must be"):
        register_method(Named())


def test_an_atol_array_through_the_api_is_refused():
    with pytest.raises(ValueError, match="give one number"):
        gear_harness.run(["pendulum"], ["scipy-rk45"], rtol=[1e-6], atol=np.array([1e-8, 1e-8]))


def test_cli_checks_steps_only_for_fixed_step_methods_and_report_names(tmp_path, capsys):
    from gear_harness.cli import main

    db = str(tmp_path / "c.sqlite")
    assert main(["run", "-p", "dahlquist:t_end=0.005", "-m", "scipy-rk45", "--rtol", "1e-6", "--repeats", "1",
                 "--db", db]) == 0
    assert main(["report", "--name", "x", "-p", "pendlum", "--db", db]) == 2
    assert "did you mean pendulum" in capsys.readouterr().err


def test_the_report_leaves_out_stale_rows(tmp_path, db):
    class Versioned(RK4):
        name = "rk4-versioned"

    method = Versioned()
    with registered(method):
        gear_harness.run(["pendulum"], ["rk4-versioned", "scipy-rk45"], rtol=[1e-6], h=[0.01], db=db, repeats=1)
        method.version = "2"
        text = gear_harness.write_report("stale", db=db, results_dir=tmp_path).read_text()
    assert "| rk4-versioned " not in text and "| scipy-rk45 " in text and "stale" in text
    assert len(Store(db).frame()) == 2  # the stale row is kept in the store, only left out of the report
