"""Runner isolation, timing records, the store's resume, and counters compared with the backends."""

import json
import os
import signal
import sqlite3
import statistics
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import gear_harness
from gear_harness.core import Capabilities, Method, Setting, Solution, Status
from gear_harness.registry import register_method, unregister
from gear_harness.runner import Cell, Matrix, RunOptions, run_cell, run_matrix
from gear_harness.store import SchemaError, Store


class Misbehaving(Method):
    """A method that fails in a chosen way."""

    capabilities = Capabilities(adaptive=True)
    description = "misbehaves on purpose (tests)"

    def __init__(self, name, how):
        self.name, self.how = name, how

    def solve(self, problem, request):
        if self.how == "raise":
            raise ZeroDivisionError("deliberate")
        if self.how == "nan":
            return Solution(status=Status.OK, t_final=problem.t_end, y_final=np.full(problem.n, np.nan))
        if self.how == "spin":  # loops calling the rhs forever
            while True:
                problem.rhs(problem.t0, problem.y0)
        if self.how == "sleep":  # hangs without calling the rhs
            time.sleep(60)
        if self.how == "crash":  # the process dies as a C extension's crash would kill it
            os._exit(3)
        raise AssertionError(self.how)


@pytest.fixture
def misbehaving():
    names = []
    for how in ("raise", "nan", "spin", "sleep", "crash"):
        register_method(Misbehaving(f"bad-{how}", how), replace=True)
        names.append(f"bad-{how}")
    yield names
    for name in names:
        unregister("method", name)


def test_each_failure_becomes_a_row_and_the_run_goes_on(misbehaving, db):
    options = RunOptions(repeats=1, time_budget=0.1, time_limit=1.0)
    frame = run_matrix(Matrix(["pendulum"], misbehaving + ["scipy-rk45"], rtols=[1e-6]), db=db, options=options)
    status = dict(zip(frame["method"], frame["status"]))
    message = dict(zip(frame["method"], frame["message"]))
    assert status == {"bad-raise": "failed", "bad-nan": "diverged", "bad-spin": "timeout",
                      "bad-sleep": "timeout", "bad-crash": "failed", "scipy-rk45": "ok"}
    assert "ZeroDivisionError: deliberate" in message["bad-raise"]
    assert "exit code 3" in message["bad-crash"]


def test_unsupported_and_unavailable_are_rows(db):
    class NeedsSecondOrder(Method):
        name = "needs-2nd"
        capabilities = Capabilities(adaptive=True, needs_second_order=True)
        description = "test"

        def solve(self, problem, request):
            raise AssertionError("must not be called")

    class Missing(NeedsSecondOrder):
        name = "missing-lib"
        capabilities = Capabilities(adaptive=True)

        def availability(self):
            return "libfoo is not installed; pip install foo"

    register_method(NeedsSecondOrder(), replace=True)
    register_method(Missing(), replace=True)
    try:
        problem = gear_harness.Problem(name="no-2nd", rhs=lambda t, y: -y, y0=[1.0], t_span=(0, 1), description="d",
                                  citation="c")
        gear_harness.register_problem(problem, replace=True)
        rows = {m: run_cell(Cell("no-2nd", (), m, Setting(rtol=1e-6)), RunOptions())
                for m in ("needs-2nd", "missing-lib")}
    finally:
        for kind, name in (("method", "needs-2nd"), ("method", "missing-lib"), ("problem", "no-2nd")):
            unregister(kind, name)
    assert rows["needs-2nd"]["status"] == "unsupported" and "second-order" in rows["needs-2nd"]["message"]
    assert rows["missing-lib"]["status"] == "unavailable" and "pip install foo" in rows["missing-lib"]["message"]


def test_timing_records_median_min_iqr_and_repeats(db):
    frame = gear_harness.run(["pendulum"], ["scipy-rk45"], rtol=[1e-6], repeats=4, time_budget=5.0, db=db)
    row = frame.iloc[0]
    assert row["repeats"] == 4 and row["timer"] == "perf_counter"
    assert 0 < row["wall_min"] <= row["wall_median"] and row["wall_iqr"] >= 0 and row["cpu_median"] > 0
    walls = json.loads(row["wall_samples"])  # every sample, in the order taken: the statistics are theirs
    assert len(walls) == 4 and row["wall_median"] == statistics.median(walls) and row["wall_min"] == min(walls)
    assert row["rounds"] == row["rounds_planned"] == 1 and row["thread_limit"] == row["blas_threads"] == 1


def test_harness_counts_nfev_and_compares_with_the_backend(db):
    frame = gear_harness.run(["pendulum"], ["scipy-rk45", "scipy-bdf", "rk4"], rtol=[1e-6], h=[0.01], db=db, repeats=1)
    rows = frame.set_index("method")
    # SciPy counts every call of fun, so the two counts agree exactly
    assert rows.loc["scipy-rk45", "nfev"] == rows.loc["scipy-rk45", "nfev_backend"] > 0
    assert rows.loc["scipy-bdf", "nfev"] == rows.loc["scipy-bdf", "nfev_backend"]
    # rk4: 4 stages a step plus the slope at the final point (used by the dense output)
    assert rows.loc["rk4", "nfev"] == 4 * 1000 + 1 and rows.loc["rk4", "nsteps"] == 1000
    assert np.isnan(rows.loc["scipy-rk45", "nreject"])  # solve_ivp does not report it: None, not 0


def test_resume_skips_finished_cells_and_force_reruns(db):
    matrix = Matrix(["pendulum"], ["scipy-rk45", "rk4"], rtols=[1e-4, 1e-6], steps=[0.01])
    options = RunOptions(repeats=1, time_budget=0.1)
    first = run_matrix(matrix, db=db, options=options)
    again = run_matrix(matrix, db=db, options=options)
    assert len(first) == len(again) == 3
    assert list(again["finished"]) == list(first["finished"]) and set(again["run_id"]) == set(first["run_id"])
    forced = run_matrix(matrix, db=db, options=options, force=True)
    assert set(forced["run_id"]).isdisjoint(set(first["run_id"]))
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM results").fetchone()[0] == 3


def test_a_changed_method_definition_marks_rows_stale(db):
    class Versioned(Method):
        name = "versioned"
        capabilities = Capabilities(adaptive=True)
        description = "test"

        def solve(self, problem, request):
            return gear_harness.get_method("scipy-rk45").solve(problem, request)

    method = Versioned()
    register_method(method, replace=True)
    try:
        options = RunOptions(repeats=1, time_budget=0.1)
        matrix = Matrix(["pendulum"], ["versioned"], rtols=[1e-6])
        first = run_matrix(matrix, db=db, options=options)
        method.version = "2"
        second = run_matrix(matrix, db=db, options=options)
    finally:
        unregister("method", "versioned")
    assert second.iloc[0]["run_id"] != first.iloc[0]["run_id"]


def test_schema_version_is_checked(db):
    Store(db).close()
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE meta SET value='999' WHERE key='schema_version'")
    with pytest.raises(SchemaError, match="schema version 999"):
        Store(db)


SLOW_PLUGIN = textwrap.dedent(
    """
    import sys, time
    import gear_harness
    from gear_harness.core import Capabilities, Method

    class Slow(Method):
        name = "slow"
        capabilities = Capabilities(adaptive=True)
        description = "solves, slowly"
        def solve(self, problem, request):
            time.sleep(0.4)
            return gear_harness.get_method("scipy-rk45").solve(problem, request)

    gear_harness.register_method(Slow(), replace=True)
    RTOLS = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    if __name__ == "__main__":
        gear_harness.run(["pendulum"], ["slow"], rtol=RTOLS, repeats=1, time_budget=0.01, db=sys.argv[1])
    """
)


def test_a_run_killed_outright_loses_only_cells_in_flight(tmp_path, db):
    script = tmp_path / "slow_plugin.py"
    script.write_text(SLOW_PLUGIN)
    proc = subprocess.Popen([sys.executable, str(script), db], start_new_session=True)
    deadline = time.time() + 60
    stored = 0
    while time.time() < deadline and stored < 2:
        time.sleep(0.1)
        try:
            with sqlite3.connect(db) as conn:
                stored = conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        except sqlite3.OperationalError:
            pass
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 2 <= stored < 6
    sys.path.insert(0, str(tmp_path))
    try:
        import slow_plugin

        before = Store(db).finished()
        frame = gear_harness.run(["pendulum"], ["slow"], rtol=slow_plugin.RTOLS, repeats=1, time_budget=0.01, db=db)
    finally:
        sys.path.remove(str(tmp_path))
        unregister("method", "slow")
    assert len(frame) == 6 and frame["key"].is_unique and (frame["status"] == "ok").all()
    kept = frame[frame["key"].isin(before)]
    assert len(kept) >= 2 and (kept["run_id"] == min(frame["run_id"])).all()
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM results").fetchone()[0] == 6


def test_parallel_jobs_give_the_same_cells(db):
    frame = gear_harness.run(["pendulum"], ["scipy-rk45", "rk4", "euler"], rtol=[1e-6], h=[0.01], jobs=2, db=db,
                             repeats=1)
    assert sorted(frame["method"]) == ["euler", "rk4", "scipy-rk45"] and (frame["status"] == "ok").all()


def test_invalid_numbers_are_named():
    for kwargs, words in (({"rtol": [0.0]}, "rtol=0.0"), ({"rtol": [float("nan")]}, "rtol=nan"),
                          ({"h": [-1e-3]}, "h=-0.001"), ({"repeats": 0}, "repeats=0")):
        with pytest.raises(ValueError, match=words):
            gear_harness.run(["pendulum"], ["rk4"], **kwargs)


def test_params_are_result_columns(db):
    frame = gear_harness.run(["pendulum:rate=0.5"], ["scipy-dop853"], rtol=[1e-8], db=db, repeats=1)
    assert json.loads(frame.iloc[0]["params"])["rate"] == 0.5
    assert frame.iloc[0]["peak_angle_pct_err"] < 1e-4


def test_the_default_memory_limit_is_never_below_the_least_allowed(monkeypatch):
    from gear_harness import options

    monkeypatch.setattr(options, "physical_memory", lambda: 8 * 2**30)  # where default_memory_limit looks it up
    assert options.default_memory_limit(jobs=8) == options.MIN_MEMORY_LIMIT
    assert options.with_memory_limit(RunOptions(), jobs=8).memory_limit == options.MIN_MEMORY_LIMIT


class FailsWithout(Method):
    """Fails with a message but no t_final, or succeeds with message None (sloppy but honest plugins)."""

    capabilities = Capabilities(adaptive=True)
    description = "sloppy on purpose (tests)"

    def __init__(self, name, how):
        self.name, self.how = name, how

    def solve(self, problem, request):
        if self.how == "no-t-final":
            return Solution(status=Status.FAILED, t_final=None, message="step size too small")
        from scipy.integrate import solve_ivp

        sol = solve_ivp(problem.rhs, problem.t_span, problem.y0, rtol=request.rtol, atol=request.atol,
                        t_eval=request.t_eval)
        return Solution(status=Status.OK, t_final=float(sol.t[-1]), y_final=sol.y[:, -1], y_eval=sol.y.T,
                        message=None)


@pytest.mark.parametrize("how", ["no-t-final", "message-none"])
def test_a_sloppy_but_honest_result_keeps_its_status_and_message(how):
    method = FailsWithout(f"sloppy-{how}", how)
    register_method(method, replace=True)
    try:
        row = run_cell(Cell("dahlquist", (), method.name, Setting(rtol=1e-6)),
                       RunOptions(repeats=1, time_budget=0.05, isolate=False))
    finally:
        unregister("method", method.name)
    if how == "no-t-final":
        assert row["status"] == "failed" and row["message"] == "step size too small" and np.isnan(row["t_final"])
    else:
        assert row["status"] == "ok" and row["message"] == ""


def test_a_reference_solve_whose_alarm_a_solver_turned_into_its_own_error_is_a_timeout():
    from gear_harness.instrument import CellTimeout
    from gear_harness.solve import limited

    def solve():  # what a C solver does with an exception raised in its callback
        try:
            time.sleep(2.0)
        except CellTimeout:
            raise SystemError("returned a result with an exception set") from None

    assert limited(0.05)(solve).status is Status.TIMEOUT


class _AlarmInCallback(Method):
    """Works outside the counted rhs (as a C extension computing a Jacobian would) and turns any exception
    raised meanwhile into a SystemError, as Cython does when a signal handler raises inside its callback."""

    name = "alarm-in-callback"
    capabilities = Capabilities(adaptive=True)
    description = "test double"
    citation = "none"

    def solve(self, problem, request):
        problem.rhs(problem.t0, problem.y0)
        try:
            while True:
                sum(range(1000))
        except BaseException:
            raise SystemError("<method-wrapper> returned a result with an exception set") from None


def test_a_time_out_that_a_c_callback_turns_into_another_error_is_still_a_time_out():
    """Found on the Brusselator with dense CVODE: the alarm rang inside the binding's Jacobian callback and
    the row said "failed: SystemError" instead of "timeout"."""
    from gear_harness.core import Request
    from gear_harness.instrument import CallCounter, instrument
    from gear_harness.registry import get_problem
    from gear_harness.solve import guarded_solve

    counter = CallCounter()
    problem = instrument(get_problem("pendulum"), counter)
    solution = guarded_solve(_AlarmInCallback(), problem, counter, Request(rtol=1e-6, atol=1e-8), limit=0.2)
    assert solution.status is Status.TIMEOUT, solution.message
    assert "time limit" in solution.message


def test_an_interrupted_run_starts_no_more_children_until_the_next_run_begins():
    """A thread of an interrupted run that was about to fork starts nothing (its cell is *interrupted*, run again on
    resume), so that no child escapes the kill of the children in flight; the next run forks again."""
    from gear_harness import sandbox
    from gear_harness.cell import run_cell_isolated

    def child(conn):
        conn.send("ran")
        conn.close()

    try:
        sandbox.kill_live_children()
        assert sandbox.run_in_child(child, (), 10.0) == ("died", -signal.SIGINT)
        cell = Matrix(problems=["dahlquist"], methods=["rk4"], steps=(0.1,)).cells()[0]
        row = run_cell_isolated(cell, RunOptions(repeats=1, time_budget=0.05))
        assert row["status"] == "interrupted" and "SIGINT" in row["message"]
    finally:
        sandbox.begin_run()
    assert sandbox.run_in_child(child, (), 10.0) == ("result", "ran")
