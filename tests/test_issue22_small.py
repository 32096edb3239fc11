"""Three small items of issue 22: a wrapped OdeSolver gets ``terminal_events`` (and so ``<name>+restart``); the
report command's refusal comes first and says what differs; a cost table never shows "not reached" for a cost
the method has no value of where it reaches the target."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import RK45, OdeSolver

import gear_harness
from gear_harness.cli import main
from gear_harness.core import Event, Problem, Request, Status
from gear_harness.methods.adapters import OdeSolverMethod, derived_capabilities
from gear_harness.registry import UnknownNameError, get_method
from gear_harness.report_sections import ReportOptions, cost_section
from gear_harness.runner import Matrix, RunOptions, run_matrix
from gear_harness.switching import RestartedMethod
from gear_harness.tables import cost_to_accuracy
from gear_harness.testing import registered

# --- (b) a wrapped OdeSolver can stop at a terminal event, so it can be restarted at the switches ----------------


class Counting(OdeSolverMethod):
    """RK45 through the adapter, counting its solves (one per segment of a restarted solve)."""

    solves = 0

    def solve(self, problem, request):
        Counting.solves += 1
        return super().solve(problem, request)


class EulerNoDense(OdeSolver):
    """A fixed-step Euler without a dense output (no ``_dense_output_impl``)."""

    def __init__(self, fun, t0, y0, t_bound, rtol=1e-3, atol=1e-6, **extraneous):
        super().__init__(fun, t0, y0, t_bound, vectorized=False)

    def _step_impl(self):
        h = min(1e-3, self.t_bound - self.t)
        self.y, self.t = self.y + h * self.fun(self.t, self.y), self.t + h
        return True, None


def oscillator_with_a_switch() -> Problem:
    """x'' = -x from x = 1 at rest on [0, 10] (x = cos t), with a switch at x = 0: three crossings."""
    return Problem("switched-oscillator", lambda t, y: np.array([y[1], -y[0]]), np.array([1.0, 0.0]), (0.0, 10.0),
                   switches=(Event("x = 0", lambda t, y: y[0]),))


def test_a_wrapped_scipy_solver_has_terminal_events_and_its_restarted_form_works():
    wrapped = Counting("wrapped-rk45", RK45, description="RK45 through the adapter (test)")
    assert wrapped.capabilities.terminal_events and derived_capabilities(RK45).terminal_events
    with registered(wrapped):
        restarted = get_method("wrapped-rk45+restart")  # refused (UnknownNameError) before issue 22
        assert isinstance(restarted, RestartedMethod) and restarted.base is wrapped
        Counting.solves = 0
        solution = restarted.solve(oscillator_with_a_switch(), Request(rtol=1e-10, atol=1e-12, max_steps=50_000))
    assert solution.status is Status.OK, solution.message
    assert Counting.solves == 4  # cos t crosses 0 at pi/2, 3 pi/2 and 5 pi/2 on [0, 10]: four segments
    assert solution.t_final == 10.0
    np.testing.assert_allclose(solution.y_final, [math.cos(10.0), -math.sin(10.0)], atol=1e-8)


def test_the_restarted_form_of_a_wrapped_solver_runs_in_the_harness(tmp_path):
    wrapped = OdeSolverMethod("wrapped-rk45", RK45, description="RK45 through the adapter (test)")
    with registered(wrapped), registered(oscillator_with_a_switch()):
        frame = gear_harness.run(["switched-oscillator"], ["wrapped-rk45+restart"], rtol=[1e-8],
                                 db=tmp_path / "r.sqlite", repeats=1, time_budget=0.05)
    row = frame.iloc[0]
    assert row["method"] == "wrapped-rk45+restart" and row["status"] == "ok", row["message"]


def test_a_wrapped_solver_without_dense_output_has_no_terminal_events_and_no_restarted_form():
    plain = OdeSolverMethod("euler-no-dense", EulerNoDense, description="Euler without dense output (test)")
    assert not plain.capabilities.terminal_events and plain.capabilities.events
    with registered(plain), pytest.raises(UnknownNameError, match="terminal_events"):
        get_method("euler-no-dense+restart")


# --- (c) the report command refuses first, saying what differs ------------------------------------------------


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("store") / "q.sqlite"
    run_matrix(Matrix(problems=["dahlquist"], methods=["scipy-rk45"], rtols=(1e-4,)), db=path,
               options=RunOptions(repeats=1, time_budget=0.05))
    return str(path)


def test_the_report_refusal_comes_first_and_says_what_differs(db, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "results" / "s"
    assert main(["report", "--name", "s", "--db", db]) == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    capsys.readouterr()
    assert main(["report", "--name", "s", "--db", db, "--error", "err_final"]) == 1
    out, err = capsys.readouterr()
    assert out == ""  # no "making the query recorded … again" before the refusal
    assert err.startswith("gear-harness: error: this query differs from the one recorded in results/s/report.json: "
                          "error err_final here, each problem's default in the recorded report. ")
    assert "--replace" in err and err.count("\n") == 1
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    # the same query is made again, announced; another one with --replace too
    assert main(["report", "--name", "s", "--db", db]) == 0
    assert "making the query recorded" in capsys.readouterr().out
    assert main(["report", "--name", "s", "--db", db, "--error", "err_final", "--replace"]) == 0
    assert "making the query recorded" in capsys.readouterr().out


# --- (e) no "not reached" beside a cost of the same row -------------------------------------------------------


def rows(method, errors, walls, nfevs, rtols, timing_messages=None):
    n = len(errors)
    return pd.DataFrame({"method": method, "setting": [f"rtol={r:g}" for r in rtols], "status": ["ok"] * n,
                         "rtol": rtols, "h": [np.nan] * n, "err_final": errors, "wall_median": walls,
                         "nfev": nfevs, "timing_message": timing_messages or [None] * n})


#: "untimed" reaches 1e-6 only at rtol=1e-6, whose timing run failed; "short" never reaches it; "uncounted"
#: reaches it only at a setting with no nfev
FRAME = pd.concat([
    rows("untimed", [1e-2, 1e-7], [0.01, np.nan], [100, 1000], [1e-4, 1e-6],
         [None, "a timing run ended with failed: CVODE flag -3"]),
    rows("short", [1e-2, 1e-4], [0.01, 0.02], [100, 200], [1e-2, 1e-4]),
    rows("uncounted", [1e-2, 1e-7], [0.01, 0.03], [100, np.nan], [1e-4, 1e-6]),
], ignore_index=True)


def test_a_target_reached_only_where_a_cost_is_missing_is_not_not_reached():
    table = cost_to_accuracy(FRAME, "err_final", ["wall_median", "nfev"], [1e-6]).set_index("method")
    untimed = table.loc["untimed"]
    assert math.isnan(untimed["wall_median"]) and untimed["unrecorded"] == ["wall_median"]
    assert untimed["how"] == "reached at rtol=1e-06, not timed there"  # was "not reached"
    assert untimed["nfev"] == pytest.approx(10 ** (2 + (math.log10(1e-6) + 2) / (-7 + 2)))  # log-log, 1e-2 → 1e-7
    assert table.loc["short", "how"] == "not reached" and table.loc["short", "unrecorded"] == []
    assert table.loc["uncounted", "unrecorded"] == ["nfev"] and table.loc["uncounted", "rank"] == 1


def test_the_cost_table_says_untimed_not_not_reached():
    lines = cost_section(FRAME, "err_final", ReportOptions(cost=("wall_median", "nfev"), targets=(1e-6,),
                                                           unit=("ms", 1e-3)), "##")
    row = {line.split(" | ")[2]: line for line in lines if line.startswith("| 1e-6 |")}
    assert row["untimed"] == ('| 1e-6 |  | untimed | untimed (see "Not timed") | 631 | '
                              "reached at rtol=1e-06, not timed there |")
    assert row["short"] == "| 1e-6 |  | short | not reached | not reached | not reached |"
    assert row["uncounted"] == ("| 1e-6 | 1 | uncounted | 24.1 | n/a (no nfev where reached) | "
                                "between rtol=0.0001 and rtol=1e-06 |")
