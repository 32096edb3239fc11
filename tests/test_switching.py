"""Terminal events and the restart at the switches (gear_harness.switching), for every method with the
``terminal_events`` trait (parametrized over the registry)."""

import copy
import hashlib
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import method_or_skip
from scipy.integrate import solve_ivp

from gear_harness import references, switching
from gear_harness.core import Capabilities, Counters, Event, Method, Problem, Request, Solution, Status
from gear_harness.hashing import definition_hash
from gear_harness.registry import (
    Unavailable,
    UnknownNameError,
    get_method,
    get_problem,
    methods,
    terminal_event_methods,
)
from gear_harness.switching import RestartedMethod, restarted_solve

TERMINAL = sorted(name for name, method in methods().items()
                  if not isinstance(method, Unavailable) and method.capabilities.terminal_events)

#: the restarted solves at RTOL agree with the reference within AGREEMENT (|x| reaches 1.45, |x'| 0.36);
#: solving straight across the kinks at LOOSE_RTOL misses it by a factor 8 or more for every method
RTOL = 1e-8
AGREEMENT = 2e-5
LOOSE_RTOL = 1e-4
#: the chattering solve: a segment guard and a step budget that end it after bounded work
CHATTER_SEGMENTS = 50
CHATTER_STEPS = 2000
#: how restarted_solve ends a chattering solve (module docstring, items 4 and 5): the segment guard, a later
#: segment's own failure (its message prefixed), or the step budget spent between two segments
CHATTER_ENDINGS = (
    rf"more than {CHATTER_SEGMENTS} segments: the trajectory chatters on a switch \(at t=(?P<t>[^)\s]+)\)",
    r"segment (?P<segment>\d+) \(from t=(?P<t>[^)\s]+)\): .+",
    rf"step limit reached: max_steps={CHATTER_STEPS} over (?P<segment>\d+) segments at t=(?P<t>\S+)",
)


def oscillator(t_end: float = 10.0, switches=()) -> Problem:
    """x'' = -x from x = 1 at rest: x = cos t, x' = -sin t."""
    return Problem("oscillator", lambda t, y: np.array([y[1], -y[0]]), np.array([1.0, 0.0]), (0.0, t_end),
                   switches=switches)


def gear_pair():
    """The exact dead zone over two settling and two measured mesh periods: six crossings of x = 1."""
    return get_problem("gear-pair", backlash="exact", Omega=0.8, settle_periods=2, periods=2)


def request(problem: Problem, rtol: float = RTOL, **kw) -> Request:
    kw.setdefault("max_steps", 50_000)  # the solves here take a few thousand: a wrong restart fails, never hangs
    return Request(rtol=rtol, atol=problem.atol_for(rtol) if problem.name == "gear-pair" else 1e-10, **kw)


@pytest.fixture(autouse=True)
def few_segments(monkeypatch):
    """The gear pair needs 7 segments: a restart that chatters fails here after 100, not after 100 000."""
    monkeypatch.setattr(switching, "MAX_SEGMENTS", 100)


class Recording(Method):
    """``base`` unchanged, recording each call (a segment): its problem, request and solution."""

    def __init__(self, base: Method):
        self.base, self.name, self.capabilities = base, base.name, base.capabilities
        self.calls: list[tuple[Problem, Request, Solution]] = []

    def solve(self, problem, request):
        solution = self.base.solve(problem, request)
        self.calls.append((problem, request, solution))
        return solution


@pytest.fixture(scope="module")
def reference():
    """A computed reference's solve (scipy-dop853 restarted, rtol 1e-13) on the trajectory grid, and the
    times where x crosses 1 or -1 (SciPy's events on a tight solve straight across)."""
    problem = gear_pair()
    grid = np.linspace(problem.t0, problem.t_end, 101)
    values = references.reference_solve(problem, get_method("scipy-dop853"), 1e-13, 1e-15, grid)
    kinks = solve_ivp(problem.rhs, problem.t_span, problem.y0, method="DOP853", rtol=1e-13, atol=1e-15,
                      events=[lambda t, y: y[0] - 1.0, lambda t, y: y[0] + 1.0, lambda t, y: y[1]])
    return grid, values, np.sort(np.concatenate(kinks.t_events[:2])), kinks.t_events[2]


def test_every_method_the_scipy_references_use_can_restart():
    assert {"scipy-dop853", "scipy-radau", "cvode-bdf", "gear", "gear-adams"} <= set(TERMINAL)
    assert "rk4" not in TERMINAL and "euler" not in TERMINAL  # a restart would change their step grid


# ---------------------------------------------------------------------------------------------
# (a) a terminal event stops the solve at its zero
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TERMINAL)
def test_a_terminal_event_stops_the_solve_at_its_first_kept_zero(name):
    method = method_or_skip(name)
    problem = oscillator()
    grid = np.linspace(0.0, 10.0, 41)
    # x = cos t falls through 0 at π/2 (not kept: direction +1) and rises through it at 3π/2
    events = (Event("x_rises", lambda t, y: y[0], direction=1.0, terminal=True), Event("turn", lambda t, y: y[1]))
    solution = method.solve(problem, request(problem, t_eval=grid, events=events))
    zero = 1.5 * math.pi
    assert solution.status is Status.OK, solution.message
    assert solution.t_final == pytest.approx(zero, abs=1e-6)
    assert solution.t_events[0][-1] == solution.t_final and len(solution.t_events[0]) == 1
    np.testing.assert_allclose(solution.y_final, [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(solution.y_events[0][-1], solution.y_final, atol=1e-12)
    past = grid > solution.t_final
    assert np.isnan(solution.y_eval[past]).all()
    np.testing.assert_allclose(solution.y_eval[~past], np.column_stack([np.cos(grid[~past]), -np.sin(grid[~past])]),
                               atol=1e-6)
    # the other event's zeros up to t_final are there (SciPy also reports the one at t0), none beyond
    turns = solution.t_events[1][solution.t_events[1] > 0.0]
    np.testing.assert_allclose(turns, [math.pi], atol=1e-6)


@pytest.mark.parametrize("name", TERMINAL)
def test_a_non_terminal_event_does_not_stop_the_solve(name):
    method = method_or_skip(name)
    problem = oscillator()
    solution = method.solve(problem, request(problem, events=(Event("x_rises", lambda t, y: y[0], direction=1.0),)))
    assert solution.status is Status.OK and solution.t_final == problem.t_end
    np.testing.assert_allclose(solution.t_events[0], [1.5 * math.pi], atol=1e-6)


# ---------------------------------------------------------------------------------------------
# (b) restarted_solve on the gear pair with the exact dead zone
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TERMINAL)
def test_restarted_solve_agrees_with_the_references_restarted_solve(name, reference):
    method = method_or_skip(name)
    grid, values, _, turns = reference
    problem = gear_pair()
    turn = (Event("turn", lambda t, y: y[1]),)
    solution = restarted_solve(method, problem, request(problem, t_eval=grid, events=turn))
    assert solution.status is Status.OK, solution.message
    assert solution.t_final == problem.t_end and np.isfinite(solution.y_eval).all()
    assert np.max(np.abs(solution.y_eval - values.y_eval)) <= AGREEMENT
    assert np.max(np.abs(solution.y_final - values.y_final)) <= AGREEMENT
    # the request's own events, concatenated over the segments (SciPy's also report x' = 0 at t0)
    found = solution.t_events[0][solution.t_events[0] > problem.t0]
    np.testing.assert_allclose(found, turns[turns > problem.t0], atol=1e-4)
    assert solution.y_events[0].shape == (len(solution.t_events[0]), 2)


def test_stepping_across_the_kinks_at_a_loose_tolerance_misses_the_agreement(reference):
    """The bound of the test above discriminates: without the restarts, at LOOSE_RTOL, it is not met."""
    grid, values, _, _ = reference
    problem = gear_pair()
    for name in ("scipy-rk45", "scipy-dop853", "gear"):
        plain = get_method(name).solve(problem, request(problem, rtol=LOOSE_RTOL, t_eval=grid))
        assert np.max(np.abs(plain.y_eval - values.y_eval)) > 5 * AGREEMENT, name


@pytest.mark.parametrize("name", TERMINAL)
def test_each_segment_starts_at_a_crossing_watching_the_way_back(name, reference):
    recording = Recording(method_or_skip(name))
    _, _, crossings, _ = reference
    problem = gear_pair()
    budget = 100_000
    solution = restarted_solve(recording, problem, request(problem, t_eval=np.linspace(0.0, problem.t_end, 101),
                                                           max_steps=budget))
    assert solution.status is Status.OK, solution.message
    assert len(recording.calls) == 1 + len(crossings) == 7
    first, *later = recording.calls
    assert first[0].t0 == problem.t0 and np.array_equal(first[0].y0, problem.y0)
    used = 0
    for (_, _, stopped), (part, asked, _), crossing in zip(recording.calls, later, crossings):
        used += stopped.counters.nsteps
        # a copy of the problem (its class, rhs and extra attributes) from where the last segment stopped
        assert type(part) is type(problem) and part.rhs is problem.rhs and part.settle_time == problem.settle_time
        assert part.t_span == (stopped.t_final, problem.t_end) and np.array_equal(part.y0, stopped.y_final)
        assert part.t0 == pytest.approx(crossing, abs=1e-4) and abs(abs(part.y0[0]) - 1.0) < 1e-8
        # the switch it starts on is watched only in the direction g = x ∓ 1 comes back: against x' there
        on = int(np.argmin([abs(e.fun(part.t0, part.y0)) for e in problem.switches]))
        assert all(e.terminal for e in asked.events)
        assert asked.events[on].direction == -np.sign(part.y0[1])
        assert all(asked.events[k].direction == problem.switches[k].direction for k in range(2) if k != on)
        assert asked.max_steps == budget - used  # max_steps is a budget over the segments
        assert asked.t_eval.min() >= part.t0
    totals = {field: [call[2].counters.as_dict()[field] for call in recording.calls] for field in Counters().as_dict()}
    for field, values in totals.items():
        expected = None if any(v is None for v in values) else sum(values)
        assert getattr(solution.counters, field) == expected, field


def test_a_failed_segment_gives_its_failure_with_where_and_the_output_so_far():
    base = get_method("scipy-dop853")

    class FailsSecond(Recording):
        def solve(self, problem, request):
            if self.calls:
                return Solution.failure(Status.FAILED, "boom", Counters(nsteps=3), t_final=problem.t0 + 0.1,
                                        y_final=np.array(problem.y0))
            return super().solve(problem, request)

    problem = gear_pair()
    grid = np.linspace(problem.t0, problem.t_end, 101)
    failing = FailsSecond(base)
    solution = restarted_solve(failing, problem, request(problem, t_eval=grid))
    start = failing.calls[0][2].t_final
    assert solution.status is Status.FAILED
    assert solution.message == f"segment 2 (from t={start:.8g}): boom"
    assert solution.t_final == start + 0.1
    assert np.isfinite(solution.y_eval[grid <= start]).all() and np.isnan(solution.y_eval[grid > start + 0.1]).all()
    assert solution.counters.nsteps == failing.calls[0][2].counters.nsteps + 3


def test_the_step_budget_is_shared_by_the_segments():
    problem = gear_pair()
    solution = restarted_solve(get_method("scipy-dop853"), problem, request(problem, max_steps=30))
    assert solution.status is Status.FAILED and "max_steps" in solution.message
    assert solution.t_final < problem.t_end and solution.counters.nsteps <= 30


def test_a_problem_without_switches_is_solved_as_it_is():
    method, problem = get_method("scipy-dop853"), oscillator()
    direct = method.solve(problem, request(problem))
    restarted = restarted_solve(method, problem, request(problem))
    assert np.array_equal(direct.y_final, restarted.y_final) and direct.counters == restarted.counters


def test_a_method_without_the_trait_cannot_be_restarted():
    with pytest.raises(ValueError, match=r"'rk4'.*terminal_events.*scipy-dop853"):
        restarted_solve(get_method("rk4"), gear_pair(), Request(h=0.01))
    with pytest.raises(ValueError, match="rk4"):
        RestartedMethod(get_method("rk4"))


# ---------------------------------------------------------------------------------------------
# (c) "<name>+restart" in the registry
# ---------------------------------------------------------------------------------------------


def test_the_registry_gives_a_restarted_method_by_name():
    wrapped = get_method("cvode-bdf+restart")
    base = get_method("cvode-bdf")
    if isinstance(base, Unavailable) or base.availability():
        assert isinstance(wrapped, Unavailable) or wrapped.availability()
        pytest.skip("cvode-bdf is unavailable here")
    assert isinstance(wrapped, RestartedMethod) and wrapped.base is base
    assert get_method("cvode-bdf+restart") is wrapped  # kept: every lookup gives the same object
    assert wrapped.name == "cvode-bdf+restart" and wrapped.capabilities == base.capabilities
    assert "restarted at every crossing" in wrapped.description
    problem = gear_pair()
    asked = request(problem, rtol=1e-6)
    solved = wrapped.solve(problem, asked)
    assert solved.status is Status.OK
    np.testing.assert_array_equal(solved.y_final, restarted_solve(base, problem, asked).y_final)
    assert "cvode-bdf+restart" not in methods() and not any(name.endswith("+restart") for name in methods())


def test_a_restarted_methods_fingerprint_follows_its_base_and_this_module():
    base = get_method("scipy-dop853")
    wrapped = get_method("scipy-dop853+restart")
    assert wrapped.fingerprint != base.fingerprint
    changed = copy.copy(base)
    changed.version = base.version + "-changed"
    assert changed.fingerprint != base.fingerprint
    assert RestartedMethod(changed).fingerprint != wrapped.fingerprint
    assert RestartedMethod(copy.copy(base)).fingerprint == wrapped.fingerprint
    # the code hashed with it is this module's own source, not the harness modules it imports (an edit of the
    # registry or the core leaves restarted rows current); a change to the module's source changes it
    assert wrapped.fingerprint == definition_hash(wrapped.name, base.fingerprint, switching._own_source_hash())
    assert switching._own_source_hash() == hashlib.sha256(Path(switching.__file__).read_bytes()).hexdigest()[:16]


def test_a_change_to_the_switching_module_changes_a_restarted_fingerprint(monkeypatch):
    wrapped = get_method("scipy-dop853+restart")
    before = wrapped.fingerprint
    monkeypatch.setattr(switching, "_own_source_hash", lambda: "0" * 16)
    assert wrapped.fingerprint != before


def test_the_registry_refuses_to_restart_a_method_without_the_trait():
    with pytest.raises(UnknownNameError) as refused:
        get_method("rk4+restart")
    message = str(refused.value)
    assert "terminal_events" in message and all(name in message for name in terminal_event_methods())
    assert terminal_event_methods() == TERMINAL
    with pytest.raises(UnknownNameError, match="no-such-method"):
        get_method("no-such-method+restart")


# ---------------------------------------------------------------------------------------------
# (d) the chattering guard
# ---------------------------------------------------------------------------------------------


def test_more_than_max_segments_is_a_failure(monkeypatch):
    monkeypatch.setattr(switching, "MAX_SEGMENTS", 3)
    problem = oscillator(t_end=20.0, switches=(Event("x", lambda t, y: y[0]),))  # six crossings
    solution = restarted_solve(get_method("scipy-dop853"), problem, request(problem))
    assert solution.status is Status.FAILED and "more than 3 segments" in solution.message
    assert "chatters" in solution.message and solution.t_final == pytest.approx(2.5 * math.pi, abs=1e-6)


@pytest.mark.parametrize("name", TERMINAL)
def test_a_trajectory_chattering_on_a_switch_fails_and_returns(name, monkeypatch):
    """y' = -sign(y) reaches y = 0 at t = 0.1 and then crosses it back and forth without end: each method
    ends in a failed Solution after the first segment stopped at the switch (the segment guard, the step
    budget, or the method's own failure in a later segment), its output on the grid up to where it stopped
    and NaN past it. Where exactly the event search lands (a few ulps either side of 0.1, with the CPU and
    the BLAS) decides only whether the grid point 0.1 is reached, so that is not asserted."""
    method = method_or_skip(name)
    monkeypatch.setattr(switching, "MAX_SEGMENTS", CHATTER_SEGMENTS)
    problem = Problem("chatter", lambda t, y: -np.sign(y), np.array([0.1]), (0.0, 1.0),
                      switches=(Event("zero", lambda t, y: y[0]),))
    t_eval = np.linspace(0.0, 1.0, 11)
    solution = restarted_solve(method, problem, Request(rtol=1e-6, atol=1e-9, t_eval=t_eval,
                                                        max_steps=CHATTER_STEPS))
    assert solution.status is Status.FAILED
    assert solution.t_final == pytest.approx(0.1, abs=1e-3)
    ending = next(filter(None, (re.fullmatch(form, solution.message, re.DOTALL) for form in CHATTER_ENDINGS)), None)
    assert ending is not None, solution.message
    assert float(ending["t"]) == pytest.approx(0.1, abs=1e-3)  # it failed at the switch, not on the way to it
    assert int(ending.groupdict().get("segment", CHATTER_SEGMENTS)) >= 2  # the first segment stopped there
    reached = t_eval <= solution.t_final
    assert reached[0] and np.isfinite(solution.y_eval[reached]).all() and np.isnan(solution.y_eval[~reached]).all()
    assert solution.y_eval[reached, 0] == pytest.approx(np.maximum(0.1 - t_eval[reached], 0.0), abs=1e-6)


# -- the runner option: `gear-harness run --restart-at-switches` -----------------------------------------


def test_run_with_restart_at_switches_runs_each_method_beside_its_restarted_form(tmp_path, capsys):
    from gear_harness import cli
    from gear_harness.store import Store

    db = str(tmp_path / "r.sqlite")
    argv = ["run", "-p", "gear-pair:backlash=exact,settle_periods=2,periods=2", "-p", "pendulum:t_end=1",
            "-m", "scipy-dop853", "-m", "rk4", "--rtol", "1e-6", "--h", "0.05", "--repeats", "1",
            "--time-budget", "0.05", "--restart-at-switches", "--db", db]
    assert cli.main(argv) == 0
    with Store(db) as store:
        frame = store.frame()
    methods = sorted(set(frame["method"]))
    assert methods == ["rk4", "scipy-dop853", "scipy-dop853+restart"]  # rk4 cannot stop at an event: no form
    rows = {(r.problem.split(":")[0], r.method): r for r in frame.itertuples()}
    plain, restarted = rows[("gear-pair", "scipy-dop853")], rows[("gear-pair", "scipy-dop853+restart")]
    assert plain.status == restarted.status == "ok" and plain.nfev != restarted.nfev
    assert plain.method_hash != restarted.method_hash
    # the pendulum has no switches: its restarted row says why it is not run, instead of repeating the plain one
    assert rows[("pendulum", "scipy-dop853+restart")].status == "unsupported"
    assert "no switches" in rows[("pendulum", "scipy-dop853+restart")].message
    # only methods that cannot stop at an event: refused, naming the ones that can
    assert cli.main([*argv[:5], "-m", "rk4", "--h", "0.05", "--restart-at-switches", "--db", db]) == 2
    assert "terminal_events" in capsys.readouterr().err


def test_a_segment_that_stops_short_at_no_terminal_event_is_a_failure_not_a_result():
    """A method that claims the trait but stops before t_end without a terminal zero breaks the contract: the
    restarted solve fails, naming it, instead of returning a truncated solution as ok."""

    class StopsShort(Method):
        name = "stops-short"
        capabilities = Capabilities(adaptive=True, events=True, terminal_events=True)

        def solve(self, problem, request):
            t_stop = 0.5 * (problem.t0 + problem.t_end)
            return Solution(status=Status.OK, t_final=t_stop, y_final=np.array(problem.y0, dtype=float),
                            t_events=tuple(np.empty(0) for _ in request.events),
                            y_events=tuple(np.empty((0, problem.n)) for _ in request.events))

    problem = get_problem("gear-pair", backlash="exact", settle_periods=2, periods=2)
    solution = restarted_solve(StopsShort(), problem, Request(rtol=1e-6, atol=1e-8))
    assert solution.status is Status.FAILED
    assert "stops-short broke the terminal-event contract" in solution.message
